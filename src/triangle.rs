//! Triangle geometry: area, geometric normal, barycentric interpolation, and the test
//! that decides which input triangles are degenerate.

use glam::{Vec2, Vec3};

/// Twice-area vector `(v1 − v0) × (v2 − v0)`, computed in f64 so that long thin or far
/// from origin triangles keep their area (f32 cancellation loses it at 1e5 offsets).
#[inline]
pub fn cross_f64(v: &[Vec3; 3]) -> [f64; 3] {
    let a = [
        f64::from(v[1].x) - f64::from(v[0].x),
        f64::from(v[1].y) - f64::from(v[0].y),
        f64::from(v[1].z) - f64::from(v[0].z),
    ];
    let b = [
        f64::from(v[2].x) - f64::from(v[0].x),
        f64::from(v[2].y) - f64::from(v[0].y),
        f64::from(v[2].z) - f64::from(v[0].z),
    ];
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Area of the triangle, in f64.
#[inline]
pub fn area(v: &[Vec3; 3]) -> f64 {
    let c = cross_f64(v);
    0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
}

/// Unit geometric normal following the winding (counter-clockwise seen from the front),
/// or `None` when the triangle has no area.
#[inline]
pub fn geometric_normal(v: &[Vec3; 3]) -> Option<Vec3> {
    let c = cross_f64(v);
    let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    (len > 0.0 && len.is_finite()).then(|| Vec3::new((c[0] / len) as f32, (c[1] / len) as f32, (c[2] / len) as f32))
}

/// Which triangles repeat an earlier one: the same three vertex positions in the same
/// cyclic order (so the same winding; the two faces of a zero-thickness sheet, wound
/// oppositely, are not duplicates). A face given twice would be sampled twice and shine
/// twice in the point cloud, where a ray tracer sees one surface. Exact comparison: a
/// face re-triangulated differently or moved by a rounding is not caught.
pub fn duplicates(positions: &[[Vec3; 3]]) -> Vec<bool> {
    // +0.0 folds −0.0 into 0.0, which compare equal as coordinates.
    let bits = |v: Vec3| [(v.x + 0.0).to_bits(), (v.y + 0.0).to_bits(), (v.z + 0.0).to_bits()];
    let mut seen = std::collections::HashSet::with_capacity(positions.len());
    positions
        .iter()
        .map(|t| {
            let b = t.map(bits);
            // Rotate the smallest vertex first, keeping the cyclic order.
            let first = (0..3).min_by_key(|&k| b[k]).unwrap_or(0);
            let key = [b[first], b[(first + 1) % 3], b[(first + 2) % 3]];
            !seen.insert(key)
        })
        .collect()
}

/// A triangle is degenerate when its area is zero or tiny against its longest edge
/// squared: such slivers have no usable normal and sampling them only adds noise.
pub fn is_degenerate(v: &[Vec3; 3]) -> bool {
    if !v.iter().all(|p| p.is_finite()) {
        return true;
    }
    let longest = (0..3).map(|i| f64::from(v[i].distance_squared(v[(i + 1) % 3]))).fold(0.0, f64::max);
    let twice_area = 2.0 * area(v);
    !(longest > 0.0 && twice_area > 1e-12 * longest)
}

/// `b0·v0 + b1·v1 + (1 − b0 − b1)·v2` for barycentrics `b = (b0, b1)`.
#[inline]
pub fn interpolate(v: &[Vec3; 3], b: Vec2) -> Vec3 {
    b.x * v[0] + b.y * v[1] + (1.0 - b.x - b.y) * v[2]
}

/// Same as [`interpolate`] for 2D attributes (texture coordinates).
#[inline]
pub fn interpolate2(v: &[Vec2; 3], b: Vec2) -> Vec2 {
    b.x * v[0] + b.y * v[1] + (1.0 - b.x - b.y) * v[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_right_triangle() {
        let t = [Vec3::ZERO, Vec3::X, Vec3::Y];
        assert_eq!(area(&t), 0.5);
        assert_eq!(geometric_normal(&t), Some(Vec3::Z));
        assert!(!is_degenerate(&t));
        assert_eq!(interpolate(&t, Vec2::new(1.0, 0.0)), Vec3::ZERO);
        assert_eq!(interpolate(&t, Vec2::new(0.0, 0.0)), Vec3::Y);
    }

    #[test]
    fn degenerate_triangles_are_detected() {
        let collinear = [Vec3::ZERO, Vec3::X, 2.0 * Vec3::X];
        let point = [Vec3::ONE; 3];
        let nan = [Vec3::ZERO, Vec3::X, Vec3::new(f32::NAN, 0.0, 0.0)];
        let sliver = [Vec3::ZERO, Vec3::X * 1e3, Vec3::new(500.0, 1e-12, 0.0)];
        for t in [collinear, point, nan, sliver] {
            assert!(is_degenerate(&t), "{t:?}");
        }
        assert_eq!(geometric_normal(&point), None);
    }

    #[test]
    fn area_survives_a_large_offset() {
        // 1e5 from the origin f32 positions are quantised to 1/128, so a 0.1 triangle's
        // stored edges are 0.1015625 long; the f64 cross product keeps exactly that area
        // (f32 arithmetic would cancel to a multiple of 2^-14).
        let o = Vec3::splat(1e5);
        let t = [o, o + Vec3::X * 0.1, o + Vec3::Y * 0.1];
        let a = area(&t);
        let stored = 0.5 * 0.101_562_5f64 * 0.101_562_5;
        assert!((a - stored).abs() < 1e-12, "{a}");
        assert!(!is_degenerate(&t));
    }

    #[test]
    fn duplicates_are_the_same_vertices_in_the_same_cyclic_order() {
        let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z);
        let tris = [
            [a, b, c],
            [b, c, a],        // the first, rotated: a duplicate
            [a, c, b],        // the other winding: the back face of a sheet, kept
            [a, b, d],        // another triangle
            [-0.0 * b, b, c], // −0.0 is 0.0: a duplicate of the first
            [a, b, d],        // a duplicate of the fourth
        ];
        assert_eq!(duplicates(&tris), [false, true, false, false, true, true]);
    }
}
