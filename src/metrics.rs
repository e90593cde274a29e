//! Image error metrics, per channel-averaged pixel (RGB):
//! - RMSE = √(mean (a − b)²);
//! - relMSE = mean (a − b)² / (b² + ε), ε = 1e-2 (Rousselle et al. 2011's relative MSE,
//!   robust where the reference is dark);
//! - mean relative error = mean |a − b| / (|b| + ε), ε = 1e-2 (the issues' "mean
//!   relative error");
//! - maximum absolute error; PSNR = 20·log10(peak / RMSE) with `peak` the reference's
//!   largest value.
//!
//! Non-finite values in either image are counted and excluded from the means.
//!
//! Flicker of an image sequence I_t against a reference sequence R_t of the same camera
//! move: the mean absolute frame-to-frame change left after removing the reference's,
//! mean_{t,p} |(I_t − I_{t−1}) − (R_t − R_{t−1})|, over the reference's mean value, so
//! that the camera's own motion does not count and a steady error does not either.

use glam::Vec3;

pub const EPSILON: f64 = 1e-2;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorMetrics {
    pub rmse: f64,
    pub relmse: f64,
    pub mean_relative: f64,
    pub max_abs: f64,
    pub psnr: f64,
    /// Mean of the test image over the reference's (per-channel average): bias check.
    pub mean_ratio: f64,
    pub non_finite: u64,
    pub pixels: u64,
}

/// Metrics of `test` against `reference` (same length).
pub fn compare(test: &[Vec3], reference: &[Vec3]) -> ErrorMetrics {
    assert_eq!(test.len(), reference.len(), "images differ in size");
    let (mut se, mut rel, mut mre, mut max_abs, mut peak) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let (mut sum_t, mut sum_r) = (0.0f64, 0.0f64);
    let (mut n, mut bad) = (0u64, 0u64);
    for (a, b) in test.iter().zip(reference) {
        if !(a.is_finite() && b.is_finite()) {
            bad += 1;
            continue;
        }
        n += 1;
        for c in 0..3 {
            let (x, y) = (f64::from(a[c]), f64::from(b[c]));
            let d = x - y;
            se += d * d;
            rel += d * d / (y * y + EPSILON);
            mre += d.abs() / (y.abs() + EPSILON);
            max_abs = max_abs.max(d.abs());
            peak = peak.max(y.abs());
            sum_t += x;
            sum_r += y;
        }
    }
    let samples = (3 * n.max(1)) as f64;
    let rmse = (se / samples).sqrt();
    ErrorMetrics {
        rmse,
        relmse: rel / samples,
        mean_relative: mre / samples,
        max_abs,
        psnr: if rmse > 0.0 && peak > 0.0 { 20.0 * (peak / rmse).log10() } else { f64::INFINITY },
        mean_ratio: if sum_r != 0.0 { sum_t / sum_r } else { f64::NAN },
        non_finite: bad,
        pixels: n,
    }
}

/// Flicker of `frames` against `reference` (module doc): 0 when every frame-to-frame
/// change matches the reference's. Needs two frames or more, all of one size.
pub fn flicker(frames: &[Vec<Vec3>], reference: &[Vec<Vec3>]) -> f64 {
    assert_eq!(frames.len(), reference.len(), "sequences differ in length");
    let (mut change, mut mean, mut n) = (0.0f64, 0.0f64, 0u64);
    for t in 1..frames.len() {
        let (a, b, ra, rb) = (&frames[t - 1], &frames[t], &reference[t - 1], &reference[t]);
        assert!(a.len() == b.len() && ra.len() == a.len() && rb.len() == a.len(), "frames differ in size");
        for p in 0..a.len() {
            for c in 0..3 {
                let d = f64::from(b[p][c] - a[p][c]) - f64::from(rb[p][c] - ra[p][c]);
                if d.is_finite() {
                    change += d.abs();
                    mean += f64::from(rb[p][c]).abs();
                    n += 1;
                }
            }
        }
    }
    if n == 0 || mean == 0.0 { 0.0 } else { change / mean }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flicker_ignores_motion_and_steady_error_and_counts_what_changes() {
        let reference: Vec<Vec<Vec3>> = (0..4).map(|t| vec![Vec3::splat(1.0 + t as f32), Vec3::splat(2.0)]).collect();
        // A steady offset on the moving reference: no flicker (up to rounding).
        let offset: Vec<Vec<Vec3>> =
            reference.iter().map(|f| f.iter().map(|v| *v + Vec3::splat(0.25)).collect()).collect();
        assert!(flicker(&offset, &reference) < 1e-7);
        // A scaled sequence changes more than the reference does.
        let scaled: Vec<Vec<Vec3>> = reference.iter().map(|f| f.iter().map(|v| *v * 1.1).collect()).collect();
        assert!(flicker(&scaled, &reference) > 0.01);
        // Alternating ±0.1 on one pixel of two: |Δ| = 0.2 at each of 3 steps, 1 of 2 pixels.
        let alternating: Vec<Vec<Vec3>> = reference
            .iter()
            .enumerate()
            .map(|(t, f)| vec![f[0] + Vec3::splat(if t % 2 == 0 { 0.1 } else { -0.1 }), f[1]])
            .collect();
        let mean_ref: f64 = reference[1..].iter().map(|f| f64::from(f[0].x + f[1].x)).sum::<f64>() / 6.0;
        let want = 0.2 / 2.0 / mean_ref;
        assert!((flicker(&alternating, &reference) - want).abs() < 1e-6);
    }

    #[test]
    fn known_values() {
        let r = vec![Vec3::splat(1.0), Vec3::splat(0.5)];
        let t = vec![Vec3::splat(1.1), Vec3::splat(0.5)];
        let m = compare(&t, &r);
        assert!((m.rmse - (0.01f64 / 2.0).sqrt()).abs() < 1e-6);
        assert!((m.max_abs - 0.1).abs() < 1e-6);
        assert!((m.mean_relative - 0.5 * 0.1 / 1.01).abs() < 1e-6);
        assert!((m.mean_ratio - 1.6 / 1.5).abs() < 1e-6);
        assert_eq!(compare(&r, &r).rmse, 0.0);
        let nan = vec![Vec3::splat(f32::NAN), Vec3::splat(0.5)];
        assert_eq!(compare(&nan, &r).non_finite, 1);
    }
}
