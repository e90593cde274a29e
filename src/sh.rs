//! Real spherical harmonics of bands 0–2 (9 coefficients), as Christensen 2008 §3 uses
//! them for clusters of surfels, with the constants of Sloan 2008 ("Stupid Spherical
//! Harmonics Tricks", appendix A2): Y₀₀ = 0.282095, Y₁ₘ = 0.488603·{y, z, x},
//! Y₂₋₂ = 1.092548·xy, Y₂₋₁ = 1.092548·yz, Y₂₀ = 0.315392·(3z² − 1), Y₂₁ = 1.092548·xz,
//! Y₂₂ = 0.546274·(x² − y²).
//!
//! A disk of area A and normal n seen from direction ω has projected area
//! A·max(0, n·ω), a clamped cosine lobe; by the Funk–Hecke theorem its coefficients are
//! A·Âₗ·Yₗₘ(n) with Â₀ = π, Â₁ = 2π/3, Â₂ = π/4 (Ramamoorthi and Hanrahan 2001, eq. 8).
//! Three bands reproduce the lobe as A·(0.09375 + 0.5c + 0.46875c²), c = n·ω, against
//! the exact A·max(0, c): the error is at most 0.094·A, at grazing (c = 0); toward n it
//! is +0.0625·A, at 58° from n −0.040·A, and behind the disk the value rings down to
//! −0.040·A at 122°. Evaluations are clamped at zero; no window is applied, because
//! Sloan's windows cut the ringing only by widening the lobe, which moves projected area
//! toward grazing directions where a cluster's shape matters most.

use glam::Vec3;

pub const COEFFS: usize = 9;
pub type Sh9 = [f32; COEFFS];

/// Clamped-cosine convolution constants per band.
pub const A_HAT: [f32; 3] = [std::f32::consts::PI, 2.0 * std::f32::consts::PI / 3.0, std::f32::consts::PI / 4.0];

/// The 9 basis functions at unit direction `d`.
#[inline]
pub fn basis(d: Vec3) -> Sh9 {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// Band of coefficient `i`.
#[inline]
const fn band(i: usize) -> usize {
    match i {
        0 => 0,
        1..=3 => 1,
        _ => 2,
    }
}

/// Coefficients of `area · max(0, normal·ω)`.
#[inline]
pub fn projected_disk(normal: Vec3, area: f32) -> Sh9 {
    let y = basis(normal);
    std::array::from_fn(|i| area * A_HAT[band(i)] * y[i])
}

/// Σ cᵢ Yᵢ(d), unclamped.
#[inline]
pub fn eval(c: &Sh9, d: Vec3) -> f32 {
    let y = basis(d);
    c.iter().zip(y.iter()).map(|(a, b)| a * b).sum()
}

/// RGB coefficients (27 floats: 9 for red, 9 for green, 9 for blue) evaluated at `d`.
#[inline]
pub fn eval_rgb(c: &[f32; 27], d: Vec3) -> Vec3 {
    let y = basis(d);
    let dot = |k: usize| c[k * 9..k * 9 + 9].iter().zip(y.iter()).map(|(a, b)| a * b).sum::<f32>();
    Vec3::new(dot(0), dot(1), dot(2))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn directions(n: usize) -> Vec<Vec3> {
        // Fibonacci sphere: n nearly uniform directions.
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - z * z).sqrt();
                let phi = golden * i as f32;
                Vec3::new(r * phi.cos(), r * phi.sin(), z)
            })
            .collect()
    }

    #[test]
    fn basis_is_orthonormal() {
        // Quadrature over 20000 directions: ∫ Yᵢ Yⱼ dω = δᵢⱼ.
        let dirs = directions(20_000);
        let w = 4.0 * std::f32::consts::PI / dirs.len() as f32;
        for i in 0..9 {
            for j in 0..9 {
                let s: f32 = dirs.iter().map(|d| basis(*d)[i] * basis(*d)[j] * w).sum();
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((s - expected).abs() < 2e-3, "<Y{i}, Y{j}> = {s}");
            }
        }
    }

    #[test]
    fn one_disk_within_the_three_band_limit_over_200_directions() {
        let n = Vec3::new(0.3, -0.5, 0.81).normalize();
        let area = 2.5;
        let c = projected_disk(n, area);
        let mut worst = 0.0f32;
        let mut most_negative = 0.0f32;
        for d in directions(200) {
            let exact = area * n.dot(d).max(0.0);
            let got = eval(&c, d);
            worst = worst.max((got - exact).abs());
            most_negative = most_negative.min(got);
        }
        // Documented limits: |error| <= 0.094 A (at grazing), ringing down to -0.040 A.
        assert!(worst <= 0.0938 * area, "worst error {worst}");
        assert!(most_negative >= -0.0397 * area && most_negative < -0.03 * area, "{most_negative}");
        assert!((eval(&c, n) - 1.0625 * area).abs() < 1e-4);
    }

    #[test]
    fn rgb_evaluation_matches_per_channel() {
        let n = Vec3::Y;
        let s = projected_disk(n, 1.0);
        let mut c = [0.0f32; 27];
        for k in 0..9 {
            c[k] = 0.5 * s[k];
            c[9 + k] = 2.0 * s[k];
            c[18 + k] = 0.0;
        }
        let d = Vec3::new(0.2, 0.9, 0.1).normalize();
        let rgb = eval_rgb(&c, d);
        assert!((rgb.x - 0.5 * eval(&s, d)).abs() < 1e-6 && (rgb.y - 2.0 * eval(&s, d)).abs() < 1e-6 && rgb.z == 0.0);
    }
}
