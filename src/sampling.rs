//! Sample sequences and warps from the unit square.
//!
//! - The R2 sequence (Roberts 2018, "The Unreasonable Effectiveness of Quasirandom
//!   Sequences"): a 2D Kronecker sequence with the plastic number, the lowest-discrepancy
//!   additive recurrence known; with a random Cranley–Patterson shift per item it gives
//!   stratified points for any count, not only powers of two.
//! - Square → triangle: the low-distortion map of Heitz 2019 ("A Low-Distortion Map
//!   Between Triangle and Square"), which keeps the stratification of the square points
//!   (the classic √u map squeezes strata near one vertex).
//! - Square → disk by Shirley and Chiu's concentric map (1997), and from there
//!   cosine-weighted hemisphere directions (Malley's method, pbrt-v4 §A.5.3); uniform
//!   directions in a cone (pbrt-v4 §A.5.4).
//! - Orthonormal bases from one unit vector without branches on its sign (Duff et al.
//!   2017, "Building an Orthonormal Basis, Revisited").

use glam::{Vec2, Vec3};

/// 1/g and 1/g² for the plastic number g (g³ = g + 1).
const R2_ALPHA: [f64; 2] = [0.754_877_666_246_692_8, 0.569_840_290_998_053_3];

/// Point `i` of the R2 sequence shifted by `shift` (each component in [0, 1)).
#[inline]
pub fn r2(i: u64, shift: Vec2) -> Vec2 {
    let fi = i as f64;
    let x = (f64::from(shift.x) + fi * R2_ALPHA[0]).fract();
    let y = (f64::from(shift.y) + fi * R2_ALPHA[1]).fract();
    Vec2::new(x as f32, y as f32).min(Vec2::splat(1.0 - f32::EPSILON / 2.0))
}

/// Maps `u` in [0,1)² to barycentric coordinates `(b0, b1)` of a point uniformly
/// distributed over a triangle (`b2 = 1 − b0 − b1`), by Heitz 2019, listing 1.
#[inline]
pub fn square_to_triangle(u: Vec2) -> Vec2 {
    if u.y > u.x {
        let b0 = 0.5 * u.x;
        Vec2::new(b0, u.y - b0)
    } else {
        let b1 = 0.5 * u.y;
        Vec2::new(u.x - b1, b1)
    }
}

/// Concentric map of `u` in [0,1)² onto the unit disk.
#[inline]
pub fn square_to_disk(u: Vec2) -> Vec2 {
    let o = 2.0 * u - Vec2::ONE;
    if o.x == 0.0 && o.y == 0.0 {
        return Vec2::ZERO;
    }
    let (r, theta) = if o.x.abs() > o.y.abs() {
        (o.x, std::f32::consts::FRAC_PI_4 * (o.y / o.x))
    } else {
        (o.y, std::f32::consts::FRAC_PI_2 - std::f32::consts::FRAC_PI_4 * (o.x / o.y))
    };
    r * Vec2::new(theta.cos(), theta.sin())
}

/// Cosine-weighted direction about +z (pdf cosθ/π).
#[inline]
pub fn square_to_cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = square_to_disk(u);
    Vec3::new(d.x, d.y, (1.0 - d.length_squared()).max(0.0).sqrt())
}

/// Uniform direction in the cone of half-angle acos(`cos_max`) about +z.
#[inline]
pub fn square_to_cone(u: Vec2, cos_max: f32) -> Vec3 {
    let cos = 1.0 - u.x * (1.0 - cos_max);
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let phi = std::f32::consts::TAU * u.y;
    Vec3::new(sin * phi.cos(), sin * phi.sin(), cos)
}

/// Two unit vectors completing `n` (unit) to a right-handed orthonormal basis.
#[inline]
pub fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), Vec3::new(b, sign + n.y * n.y * a, -n.y))
}

/// `local` (z along `n`) expressed in world space.
#[inline]
pub fn to_world(local: Vec3, n: Vec3) -> Vec3 {
    let (t, b) = orthonormal_basis(n);
    local.x * t + local.y * b + local.z * n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_hemisphere_has_the_cosine_mean() {
        // E[cosθ] under pdf cosθ/π is 2/3; every direction is in the upper hemisphere.
        let n = 100;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let d =
                    square_to_cosine_hemisphere(Vec2::new((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32));
                assert!((d.length() - 1.0).abs() < 1e-5 && d.z >= 0.0);
                sum += d.z;
            }
        }
        let mean = sum / (n * n) as f32;
        assert!((mean - 2.0 / 3.0).abs() < 1e-3, "{mean}");
    }

    #[test]
    fn cone_directions_stay_in_the_cone() {
        for i in 0..50 {
            for j in 0..50 {
                let d = square_to_cone(Vec2::new(i as f32 / 50.0, j as f32 / 50.0), 0.9);
                assert!(d.z >= 0.9 - 1e-6 && (d.length() - 1.0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn bases_are_orthonormal_for_every_normal() {
        for n in
            [Vec3::Z, -Vec3::Z, Vec3::X, Vec3::new(0.3, -0.5, 0.8).normalize(), Vec3::new(1e-7, 0.0, -1.0).normalize()]
        {
            let (t, b) = orthonormal_basis(n);
            assert!(t.dot(b).abs() < 1e-5 && t.dot(n).abs() < 1e-5 && b.dot(n).abs() < 1e-5);
            assert!((t.length() - 1.0).abs() < 1e-5 && (b.length() - 1.0).abs() < 1e-5);
            assert!((t.cross(b) - n).length() < 1e-5, "right-handed for {n}");
        }
    }

    #[test]
    fn r2_points_stay_in_the_unit_square_and_fill_it_evenly() {
        // Each cell of a 10x10 grid gets 10 of 1000 points, within the sequence's
        // discrepancy (a uniform random set would vary by about ±3 per cell).
        let mut counts = [0u32; 100];
        for i in 0..1000 {
            let p = r2(i, Vec2::new(0.3, 0.7));
            assert!(p.x >= 0.0 && p.x < 1.0 && p.y >= 0.0 && p.y < 1.0);
            counts[(p.y * 10.0) as usize * 10 + (p.x * 10.0) as usize] += 1;
        }
        assert!(counts.iter().all(|&c| (7..=13).contains(&c)), "{counts:?}");
    }

    #[test]
    fn triangle_map_is_inside_and_area_preserving() {
        // The map is measure preserving: the barycentric mean of a uniform grid of
        // square points is the centroid (1/3, 1/3).
        let n = 200;
        let mut mean = Vec2::ZERO;
        for i in 0..n {
            for j in 0..n {
                let u = Vec2::new((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                let b = square_to_triangle(u);
                assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 + 1e-6, "{b}");
                mean += b;
            }
        }
        mean /= (n * n) as f32;
        assert!((mean - Vec2::splat(1.0 / 3.0)).length() < 1e-3, "{mean}");
    }
}
