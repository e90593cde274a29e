//! Axis-aligned bounding boxes over `glam::Vec3`.
//!
//! An empty box has `min = +inf`, `max = -inf`, so growing it by any point gives that
//! point; every query below is defined (and documented) for the empty box.

use glam::Vec3;

/// An axis-aligned box; `min <= max` per axis unless empty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl Aabb {
    /// The box that contains nothing; the identity of [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb { min: Vec3::INFINITY, max: Vec3::NEG_INFINITY };

    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Vec3>) -> Self {
        points.into_iter().fold(Self::EMPTY, |b, p| b.grown(*p))
    }

    #[must_use]
    pub fn grown(self, p: Vec3) -> Self {
        Aabb { min: self.min.min(p), max: self.max.max(p) }
    }

    #[must_use]
    pub fn union(self, other: Aabb) -> Self {
        Aabb { min: self.min.min(other.min), max: self.max.max(other.max) }
    }

    pub fn is_empty(&self) -> bool {
        !(self.min.cmple(self.max).all())
    }

    /// `max - min`, or zero for the empty box.
    pub fn extent(&self) -> Vec3 {
        if self.is_empty() { Vec3::ZERO } else { self.max - self.min }
    }

    /// Centre of the box, or the origin for the empty box.
    pub fn center(&self) -> Vec3 {
        if self.is_empty() { Vec3::ZERO } else { 0.5 * (self.min + self.max) }
    }

    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_box_grows_to_a_point_and_unions_as_identity() {
        assert!(Aabb::EMPTY.is_empty());
        assert_eq!(Aabb::EMPTY.extent(), Vec3::ZERO);
        let p = Vec3::new(1.0, -2.0, 3.0);
        let b = Aabb::EMPTY.grown(p);
        assert!(!b.is_empty());
        assert_eq!(b.min, p);
        assert_eq!(b.max, p);
        assert_eq!(Aabb::EMPTY.union(b), b);
        assert!(b.contains(p));
    }

    #[test]
    fn from_points_bounds_every_point() {
        let pts = [Vec3::new(0.0, 1.0, 2.0), Vec3::new(-1.0, 5.0, 0.5), Vec3::new(3.0, 0.0, 1.0)];
        let b = Aabb::from_points(&pts);
        assert_eq!(b.min, Vec3::new(-1.0, 0.0, 0.5));
        assert_eq!(b.max, Vec3::new(3.0, 5.0, 2.0));
        assert!(pts.iter().all(|p| b.contains(*p)));
        assert_eq!(b.center(), Vec3::new(1.0, 2.5, 1.25));
    }
}
