//! BSDF evaluation and sampling for the reference path tracer (and any stage that needs
//! a material's full reflectance). Directions are in the local shading frame (z = n).
//!
//! - `diffuse`: ρ/π, cosine-weighted sampling.
//! - `glossy` Phong: ρ_d/π + ρ_s·(n+2)/(2π)·cosⁿα, α the angle to the mirror direction
//!   (Lafortune and Willems 1994's normalised modified Phong); the lobe is sampled with
//!   pdf (n+1)/(2π)·cosⁿα about the mirror direction.
//! - `glossy` GGX: ρ_d/π + ρ_s·D(h)G(i,o)/(4 cosθᵢ cosθₒ) (Walter et al. 2007, eqs. 20, 33,
//!   34 with Smith's separable G); half vectors sampled ∝ D(h)cosθ_h.
//! - `mirror`: perfect specular reflection tinted by ρ_s.
//! - `conductor`: Fresnel conductor reflectance (exact for complex IOR η + ik,
//!   pbrt-v4 §9.5.3) on a smooth surface, or on GGX microfacets when rough.
//! - `dielectric`: smooth glass: Fresnel-weighted choice of reflection and refraction
//!   (refracted radiance scaled by 1/η² for radiance transport, pbrt-v4 §9.5.2).
//!
//! A glossy sample chooses its lobe with probability proportional to the lobes'
//! luminance weights; evaluation and pdf always include both lobes, so MIS stays valid.

use crate::Rgb;
use crate::material::{Lobe, Material, MaterialKind};
use crate::sampling::square_to_cosine_hemisphere;
use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_1_PI, PI};

/// What the BSDF needs of a material at one surface point: its kind and its diffuse and
/// specular reflectances (the diffuse one possibly from a texture, [`crate::texture`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bsdf {
    pub kind: MaterialKind,
    pub diffuse: Rgb,
    pub specular: Rgb,
}

impl Bsdf {
    /// The material's BSDF with its untextured reflectances.
    pub fn of(m: &Material) -> Bsdf {
        Bsdf { kind: m.kind, diffuse: m.diffuse, specular: m.specular }
    }
}

/// A sampled direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub wi: Vec3,
    /// f·|cosθᵢ|/pdf.
    pub weight: Rgb,
    /// Solid-angle pdf (meaningless for delta samples).
    pub pdf: f32,
    pub delta: bool,
}

fn luminance(c: Rgb) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

fn reflect(w: Vec3) -> Vec3 {
    Vec3::new(-w.x, -w.y, w.z)
}

/// Whether the material has a finite-valued BSDF part (can be evaluated for NEE).
pub fn has_smooth_part(m: &Bsdf) -> bool {
    match m.kind {
        MaterialKind::Diffuse | MaterialKind::Glossy { .. } => true,
        MaterialKind::Conductor { roughness, .. } => roughness > 0.0,
        MaterialKind::Mirror | MaterialKind::Dielectric { .. } => false,
    }
}

fn ggx_d(alpha: f32, h: Vec3) -> f32 {
    let c2 = h.z * h.z;
    if c2 <= 0.0 {
        return 0.0;
    }
    let a2 = alpha * alpha;
    let t = c2 * (a2 - 1.0) + 1.0;
    a2 / (PI * t * t)
}

fn ggx_g1(alpha: f32, w: Vec3) -> f32 {
    let c2 = w.z * w.z;
    if c2 <= 0.0 {
        return 0.0;
    }
    let tan2 = (1.0 - c2).max(0.0) / c2;
    2.0 / (1.0 + (1.0 + alpha * alpha * tan2).sqrt())
}

/// Fresnel reflectance of a conductor for unpolarised light (pbrt-v4 eq. 9.xx, the
/// complex form), per channel.
pub fn fresnel_conductor(cos_i: f32, eta: Rgb, k: Rgb) -> Rgb {
    let c = cos_i.clamp(0.0, 1.0);
    let f = |eta: f32, k: f32| {
        let c2 = c * c;
        let s2 = 1.0 - c2;
        let e2 = eta * eta;
        let k2 = k * k;
        let t0 = e2 - k2 - s2;
        let a2b2 = (t0 * t0 + 4.0 * e2 * k2).max(0.0).sqrt();
        let t1 = a2b2 + c2;
        let a = (0.5 * (a2b2 + t0)).max(0.0).sqrt();
        let t2 = 2.0 * c * a;
        let rs = (t1 - t2) / (t1 + t2);
        let t3 = c2 * a2b2 + s2 * s2;
        let t4 = t2 * s2;
        let rp = rs * (t3 - t4) / (t3 + t4);
        (0.5 * (rp + rs)).clamp(0.0, 1.0)
    };
    Rgb::new(f(eta.x, k.x), f(eta.y, k.y), f(eta.z, k.z))
}

/// Fresnel reflectance of a dielectric interface, `cos_i` on the incident side,
/// `eta` = n_transmitted / n_incident.
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let c = cos_i.clamp(0.0, 1.0);
    let s2 = (1.0 - c * c) / (eta * eta);
    if s2 >= 1.0 {
        return 1.0;
    }
    let ct = (1.0 - s2).sqrt();
    let rs = (c - eta * ct) / (c + eta * ct);
    let rp = (eta * c - ct) / (eta * c + ct);
    0.5 * (rs * rs + rp * rp)
}

/// The specular-lobe weight of a glossy or rough conductor material toward `h`.
fn microfacet_f(m: &Bsdf, alpha: f32, wo: Vec3, wi: Vec3) -> Rgb {
    let h = (wo + wi).normalize_or_zero();
    if h == Vec3::ZERO || wo.z <= 0.0 || wi.z <= 0.0 {
        return Rgb::ZERO;
    }
    let dg = ggx_d(alpha, h) * ggx_g1(alpha, wo) * ggx_g1(alpha, wi) / (4.0 * wo.z * wi.z);
    let tint = match m.kind {
        MaterialKind::Conductor { eta, k, .. } => fresnel_conductor(wi.dot(h), eta, k),
        _ => m.specular,
    };
    tint * dg
}

fn phong_lobe(exponent: f32, wo: Vec3, wi: Vec3) -> f32 {
    let c = reflect(wo).dot(wi);
    if c <= 0.0 { 0.0 } else { c.powf(exponent) }
}

/// Probability of sampling the specular lobe of a glossy material.
fn specular_choice(m: &Bsdf) -> f32 {
    let (d, s) = (luminance(m.diffuse), luminance(m.specular));
    if d + s <= 0.0 { 0.5 } else { s / (d + s) }
}

/// f(wo, wi) and the sampling pdf of wi, both for the non-delta part. Directions in the
/// shading frame; reflection only (both in the upper hemisphere).
pub fn eval(m: &Bsdf, wo: Vec3, wi: Vec3) -> (Rgb, f32) {
    if wo.z <= 0.0 || wi.z <= 0.0 {
        return (Rgb::ZERO, 0.0);
    }
    match m.kind {
        MaterialKind::Diffuse => (m.diffuse * FRAC_1_PI, wi.z * FRAC_1_PI),
        MaterialKind::Glossy { lobe } => {
            let ps = specular_choice(m);
            let (fs, pdf_s) = match lobe {
                Lobe::Phong { exponent } => {
                    let l = phong_lobe(exponent, wo, wi);
                    (m.specular * (exponent + 2.0) / (2.0 * PI) * l, (exponent + 1.0) / (2.0 * PI) * l)
                }
                Lobe::Ggx { roughness } => {
                    let h = (wo + wi).normalize();
                    let pdf = ggx_d(roughness, h) * h.z / (4.0 * wo.dot(h)).max(1e-20);
                    (microfacet_f(m, roughness, wo, wi), pdf)
                }
            };
            (m.diffuse * FRAC_1_PI + fs, (1.0 - ps) * wi.z * FRAC_1_PI + ps * pdf_s)
        }
        MaterialKind::Conductor { roughness, .. } if roughness > 0.0 => {
            let h = (wo + wi).normalize();
            let pdf = ggx_d(roughness, h) * h.z / (4.0 * wo.dot(h)).max(1e-20);
            (microfacet_f(m, roughness, wo, wi), pdf)
        }
        _ => (Rgb::ZERO, 0.0),
    }
}

/// GGX half vector ∝ D(h)cosθ_h from `u`.
fn sample_ggx_half(alpha: f32, u: Vec2) -> Vec3 {
    let tan2 = alpha * alpha * u.x / (1.0 - u.x).max(1e-12);
    let cos = 1.0 / (1.0 + tan2).sqrt();
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(sin * phi.cos(), sin * phi.sin(), cos)
}

/// Phong lobe direction about the mirror direction of `wo`.
fn sample_phong(exponent: f32, wo: Vec3, u: Vec2) -> Vec3 {
    let cos = u.x.powf(1.0 / (exponent + 1.0));
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    let local = Vec3::new(sin * phi.cos(), sin * phi.sin(), cos);
    crate::sampling::to_world(local, reflect(wo))
}

/// Samples an incident direction for outgoing `wo` (shading frame). `u` and `choice` are
/// uniform in [0,1). `None` when the sample carries no light (absorbed, below surface).
pub fn sample(m: &Bsdf, wo: Vec3, u: Vec2, choice: f32) -> Option<Sample> {
    match m.kind {
        MaterialKind::Mirror => {
            (wo.z > 0.0).then(|| Sample { wi: reflect(wo), weight: m.specular, pdf: 1.0, delta: true })
        }
        MaterialKind::Conductor { eta, k, roughness } if roughness <= 0.0 => (wo.z > 0.0).then(|| Sample {
            wi: reflect(wo),
            weight: fresnel_conductor(wo.z, eta, k),
            pdf: 1.0,
            delta: true,
        }),
        MaterialKind::Dielectric { ior } => {
            // wo on the side given by its z sign; eta across the interface.
            let entering = wo.z > 0.0;
            let eta = if entering { ior } else { 1.0 / ior };
            let cos_o = wo.z.abs();
            let f = fresnel_dielectric(cos_o, eta);
            if choice < f {
                Some(Sample { wi: Vec3::new(-wo.x, -wo.y, wo.z), weight: Rgb::ONE, pdf: f, delta: true })
            } else {
                let s2 = (1.0 - cos_o * cos_o) / (eta * eta);
                let ct = (1.0 - s2).max(0.0).sqrt();
                let wi = Vec3::new(-wo.x / eta, -wo.y / eta, if entering { -ct } else { ct });
                Some(Sample { wi, weight: Rgb::splat(1.0 / (eta * eta)), pdf: 1.0 - f, delta: true })
            }
        }
        _ => {
            if wo.z <= 0.0 {
                return None;
            }
            let wi = match m.kind {
                MaterialKind::Diffuse => square_to_cosine_hemisphere(u),
                MaterialKind::Glossy { lobe } => {
                    if choice < specular_choice(m) {
                        match lobe {
                            Lobe::Phong { exponent } => sample_phong(exponent, wo, u),
                            Lobe::Ggx { roughness } => {
                                let h = sample_ggx_half(roughness, u);
                                2.0 * wo.dot(h) * h - wo
                            }
                        }
                    } else {
                        square_to_cosine_hemisphere(u)
                    }
                }
                MaterialKind::Conductor { roughness, .. } => {
                    let h = sample_ggx_half(roughness, u);
                    2.0 * wo.dot(h) * h - wo
                }
                _ => return None,
            };
            if wi.z <= 0.0 {
                return None;
            }
            let (f, pdf) = eval(m, wo, wi);
            if !(pdf > 0.0) {
                return None;
            }
            Some(Sample { wi, weight: f * wi.z / pdf, pdf, delta: false })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    fn material(kind: MaterialKind, diffuse: f32, specular: f32) -> Bsdf {
        Bsdf { kind, diffuse: Rgb::splat(diffuse), specular: Rgb::splat(specular) }
    }

    /// ∫ f cos dωᵢ by sampling the BSDF, and by uniform hemisphere sampling of eval.
    fn albedo_both_ways(m: &Bsdf, wo: Vec3) -> (f32, f32) {
        let mut rng = Pcg32::new(3, 9);
        let n = 400_000;
        let (mut by_sampling, mut by_uniform) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            if let Some(s) = sample(m, wo, u, rng.next_f32()) {
                by_sampling += f64::from(s.weight.x);
            }
            let z = rng.next_f32();
            let phi = 2.0 * PI * rng.next_f32();
            let r = (1.0 - z * z).sqrt();
            let wi = Vec3::new(r * phi.cos(), r * phi.sin(), z);
            by_uniform += f64::from(eval(m, wo, wi).0.x * wi.z * 2.0 * PI);
        }
        ((by_sampling / f64::from(n)) as f32, (by_uniform / f64::from(n)) as f32)
    }

    #[test]
    fn sampling_weights_agree_with_evaluation() {
        let wo = Vec3::new(0.3, -0.2, 0.9).normalize();
        for m in [
            material(MaterialKind::Diffuse, 0.7, 0.0),
            material(MaterialKind::Glossy { lobe: Lobe::Phong { exponent: 20.0 } }, 0.3, 0.5),
            material(MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: 0.3 } }, 0.3, 0.5),
        ] {
            let (a, b) = albedo_both_ways(&m, wo);
            assert!((a - b).abs() < 0.02 * b.max(0.05), "{:?}: sampled {a} vs integrated {b}", m.kind);
        }
        let d = material(MaterialKind::Diffuse, 0.7, 0.0);
        assert!((albedo_both_ways(&d, wo).0 - 0.7).abs() < 1e-5, "cosine sampling gives ρ exactly");
    }

    #[test]
    fn normalised_phong_conserves_energy_at_normal_incidence() {
        // The normalised lobe reflects at most ρ_s; near normal incidence almost all of it.
        for exponent in [10.0f32, 1000.0] {
            let m = material(MaterialKind::Glossy { lobe: Lobe::Phong { exponent } }, 0.0, 0.8);
            let (a, _) = albedo_both_ways(&m, Vec3::Z);
            assert!(a <= 0.8 + 1e-3 && a > 0.7, "n {exponent}: {a}");
        }
    }

    #[test]
    fn specular_kinds_and_fresnel_limits() {
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let s = sample(&material(MaterialKind::Mirror, 0.0, 0.9), wo, Vec2::ZERO, 0.0).unwrap();
        assert!(s.delta && (s.wi - Vec3::new(-0.6, 0.0, 0.8)).length() < 1e-6 && s.weight == Rgb::splat(0.9));
        // Dielectric: normal incidence reflectance ((n-1)/(n+1))²; total internal reflection.
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-6);
        assert_eq!(fresnel_dielectric(0.1, 1.0 / 1.5), 1.0);
        // Conductor with k = 0 reduces to the dielectric formula.
        let c = fresnel_conductor(0.7, Rgb::splat(1.5), Rgb::ZERO);
        assert!((c.x - fresnel_dielectric(0.7, 1.5)).abs() < 1e-5, "{c}");
        // Refraction obeys Snell's law.
        let glass = material(MaterialKind::Dielectric { ior: 1.5 }, 0.0, 0.0);
        let t = sample(&glass, wo, Vec2::ZERO, 0.99).unwrap();
        let sin_t = (t.wi.x * t.wi.x + t.wi.y * t.wi.y).sqrt();
        assert!(t.wi.z < 0.0 && (sin_t * 1.5 - 0.6).abs() < 1e-5);
    }
}
