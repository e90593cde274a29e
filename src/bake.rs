//! Baking direct light into the point cloud: for every surfel, the direct irradiance
//! from every light ([`crate::direct_light`]) and what later stages need from it.
//!
//! Per surfel:
//! - `irradiance` E: direct irradiance on the surfel's front side (RGB).
//! - `radiance`: the view-independent outgoing radiance, ρE/π for diffuse surfels and
//!   for the diffuse part of glossy ones, 0 for purely specular ones.
//! - `emission`: the emitted radiance Le of emitter surfels, kept apart so that gather,
//!   which traces direct light itself, never counts emission twice.
//!
//! Non-diffuse surfels (glossy, mirror, conductor, dielectric) cannot be described by
//! one radiance: their outgoing radiance depends on where the light comes from. For them
//! the bake keeps the **incident direct light as one lobe per light**: the mean arrival
//! direction (for a polygon, the direction of Lambert's vector irradiance), the
//! irradiance it contributes with visibility, and the solid angle the light subtends.
//! encode-wavelets evaluates the BRDF against these lobes (a light of solid angle Ω as a
//! uniform cone of that size about the direction) to get outgoing radiance in any
//! direction. The lobes are stored sparsely: only non-diffuse surfels have them.

use crate::Rgb;
use crate::direct_light::{self, Arrival, LightSet, Receiver, SampleCounts, Scratch};
use crate::material::Material;
use crate::progress::Progress;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::surfelize::Surfels;
use glam::Vec3;
use rayon::prelude::*;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BakeParams {
    pub counts: SampleCounts,
    pub seed: u64,
}

impl Default for BakeParams {
    fn default() -> Self {
        BakeParams { counts: SampleCounts { light: 16, sky: 64 }, seed: 1 }
    }
}

/// Incident direct light of the non-diffuse surfels, as lobes (see the module doc).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IncidentLobes {
    /// Index of each non-diffuse surfel, ascending.
    pub surfel: Vec<u32>,
    /// `start[k]..start[k + 1]` are the lobes of `surfel[k]` (length `surfel.len() + 1`).
    pub start: Vec<u32>,
    pub light: Vec<u32>,
    pub direction: Vec<Vec3>,
    pub irradiance: Vec<Rgb>,
    pub solid_angle: Vec<f32>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct DirectColumns {
    pub irradiance: Vec<Rgb>,
    pub radiance: Vec<Rgb>,
    /// Present when some surfel emits.
    pub emission: Option<Vec<Rgb>>,
    /// Present when some surfel is not diffuse.
    pub lobes: Option<IncidentLobes>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BakeStats {
    pub surfels: u64,
    pub lights: u64,
    pub shadow_rays: u64,
}

/// Surfels per parallel work item (and per progress step).
const CHUNK: usize = 2048;

/// Bakes direct light into `surfels`. `geometric` gives each scene triangle's geometric
/// normal (ray origins are offset along it). Deterministic for a seed, whatever the
/// thread count.
pub fn bake_direct(
    caster: &RayCaster<'_>,
    lights: &LightSet,
    surfels: Surfels<'_>,
    materials: &[Material],
    params: &BakeParams,
    progress: &dyn Progress,
) -> (DirectColumns, BakeStats) {
    let n = surfels.len();
    let tris = caster.triangles();
    progress.phase("bake", n as u64);
    type Chunk = (Vec<Rgb>, Vec<Rgb>, Vec<(u32, Vec<Arrival>)>, u64);
    let chunks: Vec<Chunk> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(n);
            let mut scratch = Scratch::default();
            let mut arrivals = Vec::new();
            let mut irr = Vec::with_capacity(range.len());
            let mut rad = Vec::with_capacity(range.len());
            let mut lobes = Vec::new();
            for i in range.clone() {
                let material = &materials[surfels.material[i] as usize];
                let t = surfels.triangle[i] as usize;
                let normal = surfels.normal[i];
                let geometric = crate::triangle::geometric_normal(&tris.positions[t]).unwrap_or(normal);
                let receiver = Receiver { position: surfels.position[i], normal, geometric };
                let mut rng = Pcg32::for_item(params.seed, &[i as u64]);
                arrivals.clear();
                let e = direct_light::irradiance(
                    caster,
                    lights,
                    &receiver,
                    params.counts,
                    &mut rng,
                    &mut scratch,
                    &mut arrivals,
                );
                irr.push(e);
                let diffuse_part = match material.kind {
                    crate::material::MaterialKind::Diffuse | crate::material::MaterialKind::Glossy { .. } => {
                        surfels.reflectance[i] * e / std::f32::consts::PI
                    }
                    _ => Rgb::ZERO,
                };
                rad.push(diffuse_part);
                if !material.is_diffuse() {
                    lobes.push((i as u32, arrivals.clone()));
                }
            }
            progress.advance(range.len() as u64);
            (irr, rad, lobes, scratch.shadow_rays)
        })
        .collect();

    let mut out =
        DirectColumns { irradiance: Vec::with_capacity(n), radiance: Vec::with_capacity(n), ..Default::default() };
    let mut lobes = IncidentLobes { start: vec![0], ..Default::default() };
    let mut shadow_rays = 0;
    for (irr, rad, l, rays) in chunks {
        shadow_rays += rays;
        out.irradiance.extend(irr);
        out.radiance.extend(rad);
        for (s, arrivals) in l {
            lobes.surfel.push(s);
            for a in arrivals {
                lobes.light.push(a.light);
                lobes.direction.push(a.direction);
                lobes.irradiance.push(a.irradiance);
                lobes.solid_angle.push(a.solid_angle);
            }
            lobes.start.push(lobes.light.len() as u32);
        }
    }
    if materials.iter().any(|m| !m.is_diffuse()) && !lobes.surfel.is_empty() {
        out.lobes = Some(lobes);
    }
    if surfels.material.iter().any(|&m| materials[m as usize].is_emissive()) {
        out.emission = Some(surfels.material.par_iter().map(|&m| materials[m as usize].emission).collect());
    }
    let stats = BakeStats { surfels: n as u64, lights: lights.len() as u64, shadow_rays };
    (out, stats)
}
