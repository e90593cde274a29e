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

/// Area counted twice by coincident faces: the total over pairs of triangles that lie
/// in one plane, face the same way and overlap, of their overlap's area (a face given
/// twice with different triangulations, which [`duplicates`] cannot see). Faces that
/// face opposite ways are two surfaces (a zero-thickness wall, or two solids touching:
/// [`contact_pairs`]) and are not counted.
pub fn coincident_overlap(positions: &[[Vec3; 3]]) -> f64 {
    plane_overlaps(positions).iter().filter(|o| o.same_facing).map(|o| o.area).sum()
}

/// The pairs of triangles that lie in one plane, face opposite ways and overlap: the
/// two sides of a zero-thickness wall, or two solids touching (a box's bottom on the
/// floor, where neither face can ever be seen), sorted by (later, earlier).
pub fn contact_pairs(positions: &[[Vec3; 3]]) -> Vec<PlaneOverlap> {
    plane_overlaps(positions).into_iter().filter(|o| !o.same_facing).collect()
}

/// Two triangles of one plane that overlap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneOverlap {
    pub later: u32,
    pub earlier: u32,
    /// Area of the overlap.
    pub area: f64,
    /// Whether the two face the same way (one face given twice) or opposite ways.
    pub same_facing: bool,
}

/// Every pair of triangles that lie in one plane (either facing) and overlap by more
/// than rounding. Planes match to 1e-4 in the normal and 1e-6 of the scene's extent in
/// offset. Triangles of one plane are swept along an axis, so that only pairs whose
/// bounds overlap are clipped against each other (Sutherland–Hodgman, exact for convex
/// polygons); with three or more layers the pairs overcount.
pub fn plane_overlaps(positions: &[[Vec3; 3]]) -> Vec<PlaneOverlap> {
    use std::collections::HashMap;
    let extent = positions
        .iter()
        .flatten()
        .filter(|p| p.is_finite())
        .fold(0.0f64, |m, p| m.max(f64::from(p.abs().max_element())))
        .max(f64::MIN_POSITIVE);
    // A plane and its flip share one key (the first non-zero normal component made
    // positive); each triangle remembers which way it faces.
    let mut planes: HashMap<[i64; 4], Vec<(usize, bool)>> = HashMap::new();
    for (t, v) in positions.iter().enumerate() {
        if is_degenerate(v) {
            continue;
        }
        let d = |k: usize| v[k].as_dvec3();
        let n = (d(1) - d(0)).cross(d(2) - d(0)).normalize();
        let offset = n.dot(d(0)) / extent;
        let key = [
            (n.x * 1e4).round() as i64,
            (n.y * 1e4).round() as i64,
            (n.z * 1e4).round() as i64,
            (offset * 1e6).round() as i64,
        ];
        let leading = key[..3].iter().copied().find(|&c| c != 0).unwrap_or(0);
        let up = leading >= 0;
        planes.entry(if up { key } else { key.map(|c| -c) }).or_default().push((t, up));
    }
    let mut pairs = Vec::new();
    for (key, tris) in planes.iter().filter(|(_, t)| t.len() > 1) {
        // Project onto the plane of the two axes the normal leans on least.
        let n = glam::DVec3::new(key[0] as f64, key[1] as f64, key[2] as f64);
        let drop = if n.x.abs() >= n.y.abs() && n.x.abs() >= n.z.abs() {
            0
        } else if n.y.abs() >= n.z.abs() {
            1
        } else {
            2
        };
        let (a, b) = ((drop + 1) % 3, (drop + 2) % 3);
        let scale = n.length() / n[drop].abs();
        let flat: Vec<[[f64; 2]; 3]> =
            tris.iter().map(|&(t, _)| positions[t].map(|p| [f64::from(p[a]), f64::from(p[b])])).collect();
        let range = |q: &[[f64; 2]; 3], k: usize| {
            (
                q.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min),
                q.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let bounds: Vec<_> = flat.iter().map(|q| (range(q, 0), range(q, 1))).collect();
        let mut order: Vec<usize> = (0..flat.len()).collect();
        order.sort_by(|&i, &j| bounds[i].0.0.total_cmp(&bounds[j].0.0));
        for (k, &i) in order.iter().enumerate() {
            let (xi, yi) = bounds[i];
            for &j in &order[k + 1..] {
                let (xj, yj) = bounds[j];
                if xj.0 >= xi.1 {
                    break;
                }
                if yj.0 >= yi.1 || yi.0 >= yj.1 {
                    continue;
                }
                let shared = convex_overlap_area(&flat[i], &flat[j]);
                // Neighbours sharing an edge meet in a line: rounding, not area.
                if shared > 1e-9 * polygon_area(&flat[i]).abs().max(polygon_area(&flat[j]).abs()) {
                    let ((ti, up_i), (tj, up_j)) = (tris[i], tris[j]);
                    let (ti, tj) = (ti as u32, tj as u32);
                    pairs.push(PlaneOverlap {
                        later: ti.max(tj),
                        earlier: ti.min(tj),
                        area: shared * scale,
                        same_facing: up_i == up_j,
                    });
                }
            }
        }
    }
    pairs.sort_by_key(|p| (p.later, p.earlier));
    pairs
}

/// Whether `p`, a point in the plane of triangle `v`, lies inside it (edges included).
pub fn contains_coplanar(v: &[Vec3; 3], p: Vec3) -> bool {
    let n = (v[1] - v[0]).cross(v[2] - v[0]);
    (0..3).all(|k| (v[(k + 1) % 3] - v[k]).cross(p - v[k]).dot(n) >= 0.0)
}

fn polygon_area(p: &[[f64; 2]]) -> f64 {
    (0..p.len())
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

/// Area of the intersection of two triangles in the plane (either winding).
fn convex_overlap_area(t: &[[f64; 2]; 3], u: &[[f64; 2]; 3]) -> f64 {
    let ccw = |q: &[[f64; 2]; 3]| if polygon_area(q) < 0.0 { [q[0], q[2], q[1]] } else { *q };
    let (t, u) = (ccw(t), ccw(u));
    let mut poly: Vec<[f64; 2]> = t.to_vec();
    for e in 0..3 {
        let (a, b) = (u[e], u[(e + 1) % 3]);
        let side = |p: [f64; 2]| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        let mut next = Vec::with_capacity(poly.len() + 3);
        for i in 0..poly.len() {
            let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                next.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let w = sp / (sp - sq);
                next.push([p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1])]);
            }
        }
        poly = next;
        if poly.len() < 3 {
            return 0.0;
        }
    }
    polygon_area(&poly).abs()
}

#[cfg(test)]
mod tests {

    #[test]
    fn coincident_faces_count_their_overlap_once() {
        let v = |x: f32, z: f32| Vec3::new(x, -1.0, z);
        // A 2×2 floor as two triangles, and again as four fanned from its centre.
        let quad = [[v(-1.0, -1.0), v(-1.0, 1.0), v(1.0, 1.0)], [v(-1.0, -1.0), v(1.0, 1.0), v(1.0, -1.0)]];
        let c = v(0.0, 0.0);
        let fan = [
            [c, v(-1.0, -1.0), v(-1.0, 1.0)],
            [c, v(-1.0, 1.0), v(1.0, 1.0)],
            [c, v(1.0, 1.0), v(1.0, -1.0)],
            [c, v(1.0, -1.0), v(-1.0, -1.0)],
        ];
        let both: Vec<[Vec3; 3]> = quad.iter().chain(&fan).copied().collect();
        assert!(coincident_overlap(&quad).abs() < 1e-9, "a mesh's own neighbours do not overlap");
        assert!(coincident_overlap(&fan).abs() < 1e-9);
        assert!((coincident_overlap(&both) - 4.0).abs() < 1e-6, "{}", coincident_overlap(&both));
        // Half of it again, tilted planes alike: the overlap is half the area.
        let tilt = |p: Vec3| Vec3::new(p.x, p.y + 0.3 * p.x + 0.2 * p.z, p.z);
        let half = [[v(0.0, -1.0), v(0.0, 1.0), v(1.0, 1.0)], [v(0.0, -1.0), v(1.0, 1.0), v(1.0, -1.0)]];
        let tilted: Vec<[Vec3; 3]> = quad.iter().chain(&half).map(|t| t.map(tilt)).collect();
        let area_half: f64 = half.iter().map(|t| area(&t.map(tilt))).sum();
        assert!((coincident_overlap(&tilted) - area_half).abs() < 1e-3 * area_half, "{}", coincident_overlap(&tilted));
        // The same face turned the other way is the other side of a thin wall.
        let back: Vec<[Vec3; 3]> =
            quad.iter().chain(quad.iter().map(|t| [t[0], t[2], t[1]]).collect::<Vec<_>>().iter()).copied().collect();
        assert!(coincident_overlap(&back).abs() < 1e-9);
        // ... which contact_pairs reports, tilted planes alike.
        let contacts = contact_pairs(&back);
        assert!((contacts.iter().map(|o| o.area).sum::<f64>() - 4.0).abs() < 1e-6, "{contacts:?}");
        assert!(contacts.iter().all(|o| !o.same_facing && o.later >= 2 && o.earlier < 2));
        assert!(contact_pairs(&both).is_empty(), "faces facing alike are no contact");
        let flipped_half: Vec<[Vec3; 3]> =
            quad.iter().map(|t| t.map(tilt)).chain(half.iter().map(|t| [t[0], t[2], t[1]].map(tilt))).collect();
        let area: f64 = contact_pairs(&flipped_half).iter().map(|o| o.area).sum();
        assert!((area - area_half).abs() < 1e-3 * area_half, "{area}");
        assert!(coincident_overlap(&flipped_half).abs() < 1e-9);
    }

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
