//! Rendering one shot: primary visibility, direct light by ray tracing, indirect light
//! from the point hierarchy, and the layers a compositor wants.
//!
//! Per pixel, `spp` samples are traced through the pinhole camera. At each hit (the
//! receiver) the outgoing radiance is Le + ρ/π·(E_direct + E_indirect): emission for
//! emitters seen from their emitting side, direct irradiance from
//! [`crate::direct_light`] (the same code as bake-direct), and indirect irradiance from
//! a microbuffer gather ([`crate::gather`]) over the tree, whose surfels carry the
//! baked direct light: together one indirect bounce (Mitsuba's `max_depth = 3`).
//!
//! Gathering is the expensive part, so a pixel gathers once for its first sample's
//! receiver, and later samples reuse that result when they land on the same surface
//! (normals within 18°, points within 1.5 pixel footprints); samples on another surface
//! (silhouettes) gather their own. One-sided surfaces seen from behind are black, as
//! Mitsuba's `diffuse` is. Every quantity is finite: misses give the sky's radiance.
//!
//! Pixels are independent (their own random stream from the seed and their
//! coordinates), rendered in 16×16 tiles in parallel: the same bytes on any thread count.

use crate::Rgb;
use crate::camera::{Camera, Filter, sample_position};
use crate::direct_light::{self, LightSet, Receiver, SampleCounts, Scratch};
use crate::gather::{self, GatherParams, GatherStats, GatherTree};
use crate::material::{Material, MaterialKind};
use crate::microbuffer::{Layout, Microbuffer};
use crate::progress::Progress;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::f32::consts::PI;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderParams {
    pub spp: u32,
    pub filter: Filter,
    /// Shadow rays per light per sample.
    pub light: SampleCounts,
    pub gather: GatherParams,
    pub seed: u64,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            spp: 4,
            filter: Filter::Box,
            light: SampleCounts { light: 4, sky: 16 },
            gather: GatherParams::default(),
            seed: 1,
        }
    }
}

/// What the renderer reads.
pub struct SceneRefs<'a> {
    pub caster: &'a RayCaster<'a>,
    pub lights: &'a LightSet,
    pub materials: &'a [Material],
    /// The point hierarchy, arranged for gathering; `None` renders direct light only.
    pub tree: Option<&'a GatherTree<'a>>,
}

/// Image layers, row-major from the top-left.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub beauty: Vec<Rgb>,
    /// Emission plus directly lit reflection.
    pub direct: Vec<Rgb>,
    /// Light from one indirect bounce.
    pub indirect: Vec<Rgb>,
    pub albedo: Vec<Rgb>,
    /// World-space shading normal (zero where nothing was hit).
    pub normal: Vec<Vec3>,
    /// Depth along the view axis (zero where nothing was hit).
    pub depth: Vec<f32>,
    /// Cosine-weighted open fraction of the hemisphere (1 where nothing was hit).
    pub ao: Vec<f32>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderStats {
    pub gather: GatherStats,
    pub samples: u64,
    pub shadow_rays: u64,
    /// Seconds of thread time spent gathering, and in the rest of shading.
    pub gather_thread_s: f64,
    pub shade_thread_s: f64,
}

impl RenderStats {
    fn add(&mut self, o: &RenderStats) {
        self.gather.add(&o.gather);
        self.samples += o.samples;
        self.shadow_rays += o.shadow_rays;
        self.gather_thread_s += o.gather_thread_s;
        self.shade_thread_s += o.shade_thread_s;
    }
}

/// One pixel's layers.
#[derive(Clone, Copy, Default)]
struct Pixel {
    beauty: Rgb,
    direct: Rgb,
    indirect: Rgb,
    albedo: Rgb,
    normal: Vec3,
    depth: f32,
    ao: f32,
}

/// A receiver already gathered in this pixel.
#[derive(Clone, Copy)]
struct Gathered {
    position: Vec3,
    normal: Vec3,
    irradiance: Rgb,
    ao: f32,
}

struct Worker {
    layout: Layout,
    mb: Microbuffer,
    scratch: Scratch,
    arrivals: Vec<direct_light::Arrival>,
    gathered: Vec<Gathered>,
    stats: RenderStats,
}

impl Worker {
    fn new(params: &RenderParams) -> Self {
        let res = params.gather.resolution;
        Worker {
            layout: Layout::new(res),
            mb: Microbuffer::new(res),
            scratch: Scratch::default(),
            arrivals: Vec::new(),
            gathered: Vec::new(),
            stats: RenderStats::default(),
        }
    }
}

/// Diffuse reflectance the renderer shades a material with (its diffuse part).
fn diffuse_albedo(m: &Material) -> Rgb {
    match m.kind {
        MaterialKind::Diffuse | MaterialKind::Glossy { .. } => m.diffuse,
        _ => Rgb::ZERO,
    }
}

const TILE: u32 = 16;

/// Renders `camera`'s view of `scene`.
pub fn render(
    scene: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    progress: &dyn Progress,
) -> (Frame, RenderStats) {
    let (w, h) = (camera.width, camera.height);
    let tiles_x = w.div_ceil(TILE);
    let tiles: Vec<(u32, u32)> = (0..h.div_ceil(TILE)).flat_map(|ty| (0..tiles_x).map(move |tx| (tx, ty))).collect();
    progress.phase("render", u64::from(w) * u64::from(h));
    let results: Vec<(Vec<Pixel>, RenderStats)> = tiles
        .par_iter()
        .map_init(
            || Worker::new(params),
            |worker, &(tx, ty)| {
                let before = worker.stats;
                let mut pixels = Vec::with_capacity((TILE * TILE) as usize);
                for y in ty * TILE..((ty + 1) * TILE).min(h) {
                    for x in tx * TILE..((tx + 1) * TILE).min(w) {
                        pixels.push(shade_pixel(scene, camera, params, worker, x, y));
                    }
                }
                progress.advance(pixels.len() as u64);
                let mut delta = worker.stats;
                delta.gather = GatherStats {
                    receivers: delta.gather.receivers - before.gather.receivers,
                    nodes_visited: delta.gather.nodes_visited - before.gather.nodes_visited,
                    max_nodes_visited: delta.gather.max_nodes_visited,
                    cluster_splats: delta.gather.cluster_splats - before.gather.cluster_splats,
                    disk_splats: delta.gather.disk_splats - before.gather.disk_splats,
                    exact_disks: delta.gather.exact_disks - before.gather.exact_disks,
                };
                delta.samples -= before.samples;
                delta.shadow_rays -= before.shadow_rays;
                delta.gather_thread_s -= before.gather_thread_s;
                delta.shade_thread_s -= before.shade_thread_s;
                (pixels, delta)
            },
        )
        .collect();

    let n = (w * h) as usize;
    let mut f = Frame {
        width: w,
        height: h,
        beauty: vec![Rgb::ZERO; n],
        direct: vec![Rgb::ZERO; n],
        indirect: vec![Rgb::ZERO; n],
        albedo: vec![Rgb::ZERO; n],
        normal: vec![Vec3::ZERO; n],
        depth: vec![0.0; n],
        ao: vec![1.0; n],
    };
    let mut stats = RenderStats::default();
    for ((tx, ty), (pixels, s)) in tiles.iter().zip(results) {
        stats.add(&s);
        let mut k = 0;
        for y in ty * TILE..((ty + 1) * TILE).min(h) {
            for x in tx * TILE..((tx + 1) * TILE).min(w) {
                let i = (y * w + x) as usize;
                let p = pixels[k];
                k += 1;
                f.beauty[i] = p.beauty;
                f.direct[i] = p.direct;
                f.indirect[i] = p.indirect;
                f.albedo[i] = p.albedo;
                f.normal[i] = p.normal;
                f.depth[i] = p.depth;
                f.ao[i] = p.ao;
            }
        }
    }
    (f, stats)
}

fn shade_pixel(scene: &SceneRefs<'_>, camera: &Camera, params: &RenderParams, w: &mut Worker, x: u32, y: u32) -> Pixel {
    let started = Instant::now();
    let mut gather_s = 0.0;
    let mut rng = Pcg32::for_item(params.seed, &[u64::from(x), u64::from(y)]);
    let shift = Vec2::new(rng.next_f32(), rng.next_f32());
    w.gathered.clear();
    let mut sum = Pixel::default();
    let spp = params.spp.max(1);
    for k in 0..spp {
        let pos = sample_position(params.filter, x, y, k, shift, &mut rng);
        let dir = camera.direction(pos.x, pos.y);
        w.stats.samples += 1;
        let Some(hit) = scene.caster.surface_hit(camera.eye, dir) else {
            sum.beauty += scene.lights.sky;
            sum.direct += scene.lights.sky;
            sum.ao += 1.0;
            continue;
        };
        let material = &scene.materials[hit.material as usize];
        sum.depth += camera.depth(hit.position);
        sum.normal += hit.shading;
        if !hit.front && !material.two_sided {
            // One-sided surface seen from behind: black, and closed.
            continue;
        }
        let albedo = diffuse_albedo(material);
        sum.albedo += albedo;
        let emitted = if material.is_emissive() { material.emission } else { Rgb::ZERO };
        let receiver = Receiver { position: hit.position, normal: hit.shading, geometric: hit.geometric };
        let rays_before = w.scratch.shadow_rays;
        w.arrivals.clear();
        let e_direct = if albedo.max_element() > 0.0 {
            direct_light::irradiance(
                scene.caster,
                scene.lights,
                &receiver,
                params.light,
                &mut rng,
                &mut w.scratch,
                &mut w.arrivals,
            )
        } else {
            Rgb::ZERO
        };
        w.stats.shadow_rays += w.scratch.shadow_rays - rays_before;
        let (e_indirect, ao) = match scene.tree {
            Some(tree) => {
                // A pixel's footprint on the surface, stretched by the incidence.
                let incidence = hit.shading.dot(-dir).abs().max(0.1);
                let footprint = 1.5 * hit.t * camera.pixel_angle() / incidence;
                let reuse = w.gathered.iter().find(|g| {
                    g.normal.dot(hit.shading) > 0.95
                        && g.position.distance_squared(hit.position) < footprint * footprint
                });
                match reuse {
                    Some(g) => (g.irradiance, g.ao),
                    None => {
                        let t0 = Instant::now();
                        let i = gather::gather(
                            tree,
                            &w.layout,
                            &mut w.mb,
                            hit.position,
                            hit.shading,
                            &params.gather,
                            &mut w.stats.gather,
                        );
                        gather_s += t0.elapsed().as_secs_f64();
                        w.gathered.push(Gathered {
                            position: hit.position,
                            normal: hit.shading,
                            irradiance: i.irradiance,
                            ao: i.ambient,
                        });
                        (i.irradiance, i.ambient)
                    }
                }
            }
            None => (Rgb::ZERO, 1.0),
        };
        let direct = emitted + albedo * e_direct / PI;
        let indirect = albedo * e_indirect / PI;
        sum.direct += direct;
        sum.indirect += indirect;
        sum.beauty += direct + indirect;
        sum.ao += ao;
    }
    let inv = 1.0 / spp as f32;
    let n = sum.normal.normalize_or_zero();
    w.stats.gather_thread_s += gather_s;
    w.stats.shade_thread_s += started.elapsed().as_secs_f64() - gather_s;
    Pixel {
        beauty: sum.beauty * inv,
        direct: sum.direct * inv,
        indirect: sum.indirect * inv,
        albedo: sum.albedo * inv,
        normal: n,
        depth: sum.depth * inv,
        ao: sum.ao * inv,
    }
}

/// The microbuffer of the receiver seen through the centre of pixel (x, y), for
/// inspection; `None` when that ray hits nothing or there is no tree.
pub fn microbuffer_at(
    scene: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    x: u32,
    y: u32,
) -> Option<(Microbuffer, Layout)> {
    let tree = scene.tree?;
    let dir = camera.direction(x as f32 + 0.5, y as f32 + 0.5);
    let hit = scene.caster.surface_hit(camera.eye, dir)?;
    let layout = Layout::new(params.gather.resolution);
    let mut mb = Microbuffer::new(params.gather.resolution);
    gather::gather(tree, &layout, &mut mb, hit.position, hit.shading, &params.gather, &mut GatherStats::default());
    Some((mb, layout))
}
