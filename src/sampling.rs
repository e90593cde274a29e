//! Sample sequences and warps from the unit square.
//!
//! - The R2 sequence (Roberts 2018, "The Unreasonable Effectiveness of Quasirandom
//!   Sequences"): a 2D Kronecker sequence with the plastic number, the lowest-discrepancy
//!   additive recurrence known; with a random Cranley–Patterson shift per item it gives
//!   stratified points for any count, not only powers of two.
//! - Square → triangle: the low-distortion map of Heitz 2019 ("A Low-Distortion Map
//!   Between Triangle and Square"), which keeps the stratification of the square points
//!   (the classic √u map squeezes strata near one vertex).

use glam::Vec2;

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

#[cfg(test)]
mod tests {
    use super::*;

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
