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
//! (silhouettes) gather their own. Indirect light is smooth over most of an image, so by
//! default ([`RenderParams::interpolation`]) only the receivers of every 4th pixel in x
//! and y are gathered first ([`RenderParams::interpolation_spacing`]); then, halving the
//! spacing down to 1, a receiver between done
//! neighbours on its own surface takes their mean when they agree within a tolerance
//! (20 %), and is gathered otherwise (contact shadows, edges, small items). It is the
//! screen-space form of irradiance
//! interpolation (Ward, Rubinstein and Clear, "A Ray Tracing Solution for Diffuse
//! Interreflection", SIGGRAPH 1988), with the neighbours' agreement as the error test.
//! One-sided surfaces seen from behind are black, as Mitsuba's `diffuse` is. Every
//! quantity is finite: misses give the sky's radiance.
//!
//! Each pixel has its own random stream (from the seed and its coordinates), and the
//! 16×16 tiles, rendered in parallel, are independent of each other (clusters and
//! interpolation stay within a tile): the same bytes on any thread count.

use crate::Rgb;
use crate::camera::{Camera, Filter, sample_position};
use crate::direct_light::{self, LightSet, Receiver, SampleCounts, Scratch};
use crate::factorized::{self, FactorParams, FactorStats, KeptCut, ReceiverPoint};
use crate::gather::{self, GatherParams, GatherStats, GatherTree};
use crate::material::{Material, MaterialKind};
use crate::microbuffer::{Integral, Layout, Microbuffer, SphereBuffer};
use crate::progress::Progress;
use crate::raycast::RayCaster;
use crate::rng::Pcg32;
use crate::texture::{Shading, Texture};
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
    /// Factorized gathering ([`crate::factorized`], the default); `None` gathers every
    /// receiver alone.
    pub factorized: Option<FactorParams>,
    /// Interpolated gathering: receivers between gathered neighbours on the same surface
    /// whose irradiances agree within this relative tolerance (and ambient occlusions
    /// within it absolutely) take their mean instead of gathering
    /// ([`gather_receivers`]); `None` gathers every receiver.
    pub interpolation: Option<f32>,
    /// Pixel spacing of the receivers interpolation gathers first (4 by default): the
    /// others are refined in log2(spacing) passes.
    pub interpolation_spacing: InterpolationSpacing,
    pub seed: u64,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            spp: 4,
            filter: Filter::Box,
            light: SampleCounts { light: 4, sky: 16 },
            gather: GatherParams::default(),
            factorized: Some(FactorParams::default()),
            interpolation: Some(DEFAULT_INTERPOLATION_TOLERANCE),
            interpolation_spacing: InterpolationSpacing::DEFAULT,
            seed: 1,
        }
    }
}

/// The default tolerance of interpolated gathering. On the Cornell box (512², 4 spp) it
/// gathers 0.38 receivers per pixel against 0.47 at 0.05, 1.18× faster at the same mean
/// relative error (1.88 % against 1.89 %), with less flicker on a camera pan (128²,
/// 1 spp: 0.0405 against 0.0418 at a spacing of 2; 0.0418 against 0.0426 at the spacing
/// of 4, `make bench` of 2026-12-21) and the same light at the box–floor contacts; on
/// Sponza's atrium (640×360) 1.06× faster at the same error. The error stays put up to
/// 0.3: where neighbours differ by a fifth, their mean is still the linear interpolation
/// of a smooth change, and contacts and edges fail the same-surface test first. (Measured
/// with a spacing of 2; at 4, 0.05 is no exacter than 0.2 either.)
pub const DEFAULT_INTERPOLATION_TOLERANCE: f32 = 0.2;

/// What the renderer reads.
pub struct SceneRefs<'a> {
    pub caster: &'a RayCaster<'a>,
    pub lights: &'a LightSet,
    pub materials: &'a [Material],
    /// The textures the materials name ([`crate::texture`]).
    pub textures: &'a [Texture<'a>],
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
    pub factorized: FactorStats,
    pub samples: u64,
    pub shadow_rays: u64,
    /// Receivers that took their neighbours' mean instead of gathering.
    pub interpolated: u64,
    /// Seconds of thread time spent gathering, and in the rest of shading.
    pub gather_thread_s: f64,
    pub shade_thread_s: f64,
}

impl RenderStats {
    fn add(&mut self, o: &RenderStats) {
        self.gather.add(&o.gather);
        self.factorized.add(&o.factorized);
        self.samples += o.samples;
        self.shadow_rays += o.shadow_rays;
        self.interpolated += o.interpolated;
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

/// One camera sample after primary visibility and direct light, waiting for its
/// receiver's indirect light.
#[derive(Clone, Copy)]
struct PendingSample {
    /// Index of its pixel in the tile.
    pixel: u32,
    albedo: Rgb,
    /// Index into the tile's receivers.
    receiver: u32,
}

struct Worker {
    layout: Layout,
    mb: Microbuffer,
    shared: SphereBuffer,
    frontier: Vec<u32>,
    scratch: Scratch,
    arrivals: Vec<direct_light::Arrival>,
    receivers: Vec<ReceiverPoint>,
    /// Per receiver: its pixel's footprint on its surface (the reuse distance).
    footprints: Vec<f32>,
    /// Per pixel of the tile: its first receiver, or `u32::MAX`.
    first_of_pixel: Vec<u32>,
    /// The receivers to gather now, and their points.
    to_gather: Vec<u32>,
    gather_points: Vec<ReceiverPoint>,
    pending: Vec<PendingSample>,
    results: Vec<Integral>,
    cluster_results: Vec<Integral>,
    /// The tile's cluster cuts kept for later passes (the first `cuts_kept` of them; the
    /// rest are allocations to reuse), and the receivers left to cluster.
    cuts: Vec<KeptCut>,
    cuts_kept: usize,
    unjoined: Vec<u32>,
    stats: RenderStats,
}

impl Worker {
    fn new(params: &RenderParams) -> Self {
        let res = params.gather.resolution;
        Worker {
            layout: Layout::new(res),
            mb: Microbuffer::new(res),
            shared: SphereBuffer::new(res),
            frontier: Vec::new(),
            scratch: Scratch::default(),
            arrivals: Vec::new(),
            receivers: Vec::new(),
            footprints: Vec::new(),
            first_of_pixel: Vec::new(),
            to_gather: Vec::new(),
            gather_points: Vec::new(),
            pending: Vec::new(),
            results: Vec::new(),
            cluster_results: Vec::new(),
            cuts: Vec::new(),
            cuts_kept: 0,
            unjoined: Vec::new(),
            stats: RenderStats::default(),
        }
    }
}

/// Diffuse reflectance the renderer shades a material with at `uv` (its diffuse part,
/// textured where the material has a texture).
fn diffuse_albedo(shading: &Shading<'_>, m: &Material, uv: glam::Vec2) -> Rgb {
    match m.kind {
        MaterialKind::Diffuse | MaterialKind::Glossy { .. } => shading.diffuse(m, uv),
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
                let (x0, y0) = (tx * TILE, ty * TILE);
                let pixels = render_tile(scene, camera, params, worker, x0, y0, (x0 + TILE).min(w), (y0 + TILE).min(h));
                progress.advance(pixels.len() as u64);
                (pixels, std::mem::take(&mut worker.stats))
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

/// Renders the pixels [x0, x1) × [y0, y1), row-major: every sample's primary hit and
/// direct light first, then the indirect light of the tile's receivers (gathered alone
/// or in clusters when factorized, or interpolated: [`gather_receivers`]), then the
/// layers.
#[allow(clippy::too_many_arguments)]
fn render_tile(
    scene: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    w: &mut Worker,
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
) -> Vec<Pixel> {
    let started = Instant::now();
    w.receivers.clear();
    w.footprints.clear();
    w.pending.clear();
    let mut pixels = vec![Pixel::default(); ((x1 - x0) * (y1 - y0)) as usize];
    let spp = params.spp.max(1);
    let mut index = 0u32;
    for y in y0..y1 {
        for x in x0..x1 {
            let px = &mut pixels[index as usize];
            let mut rng = Pcg32::for_item(params.seed, &[u64::from(x), u64::from(y)]);
            let shift = Vec2::new(rng.next_f32(), rng.next_f32());
            let light_shift = Vec2::new(rng.next_f32(), rng.next_f32());
            let pixel_first = w.receivers.len() as u32;
            for k in 0..spp {
                let pos = sample_position(params.filter, x, y, k, shift, &mut rng);
                let dir = camera.direction(pos.x, pos.y);
                w.stats.samples += 1;
                let Some(hit) = scene.caster.surface_hit(camera.eye, dir) else {
                    px.beauty += scene.lights.sky;
                    px.direct += scene.lights.sky;
                    px.ao += 1.0;
                    continue;
                };
                let material = &scene.materials[hit.material as usize];
                px.depth += camera.depth(hit.position);
                px.normal += hit.shading;
                if !hit.front && !material.two_sided {
                    // One-sided surface seen from behind: black, and closed.
                    continue;
                }
                let albedo = diffuse_albedo(&Shading::new(scene.materials, scene.textures), material, hit.uv);
                px.albedo += albedo;
                let emitted = if material.is_emissive() { material.emission } else { Rgb::ZERO };
                let receiver = Receiver { position: hit.position, normal: hit.shading, geometric: hit.geometric };
                let rays_before = w.scratch.shadow_rays;
                w.arrivals.clear();
                let e_direct = if albedo.max_element() > 0.0 {
                    direct_light::irradiance_in(
                        scene.caster,
                        scene.lights,
                        &receiver,
                        params.light,
                        Some(direct_light::PixelSequence { shift: light_shift, sample: k }),
                        &mut rng,
                        &mut w.scratch,
                        &mut w.arrivals,
                    )
                } else {
                    Rgb::ZERO
                };
                w.stats.shadow_rays += w.scratch.shadow_rays - rays_before;
                let direct = emitted + albedo * e_direct / PI;
                px.direct += direct;
                px.beauty += direct;
                if scene.tree.is_none() {
                    px.ao += 1.0;
                    continue;
                }
                // Gathering is the expensive part: a later sample of the pixel on the same
                // surface (normals within 18°, within 1.5 pixel footprints, stretched by
                // the incidence) reuses an earlier sample's receiver.
                let incidence = hit.shading.dot(-dir).abs().max(0.1);
                let footprint = 1.5 * hit.t * camera.pixel_angle() / incidence;
                let reuse = (pixel_first..w.receivers.len() as u32)
                    .find(|&r| on_same_surface(&w.receivers[r as usize], hit.position, hit.shading, footprint));
                let receiver = reuse.unwrap_or_else(|| {
                    w.receivers.push(ReceiverPoint {
                        position: hit.position,
                        normal: hit.shading,
                        view_distance: 0.0,
                        pixel: glam::UVec2::new(x - x0, y - y0),
                    });
                    w.footprints.push(footprint);
                    w.receivers.len() as u32 - 1
                });
                w.pending.push(PendingSample { pixel: index, albedo, receiver });
            }
            index += 1;
        }
    }

    let gather_started = Instant::now();
    if let Some(tree) = scene.tree {
        gather_receivers(scene, tree, params, w, glam::UVec2::new(x1 - x0, y1 - y0));
    }
    let gather_s = gather_started.elapsed().as_secs_f64();
    for p in &w.pending {
        let i = &w.results[p.receiver as usize];
        let px = &mut pixels[p.pixel as usize];
        let indirect = p.albedo * i.irradiance / PI;
        px.indirect += indirect;
        px.beauty += indirect;
        px.ao += i.ambient;
    }
    let inv = 1.0 / spp as f32;
    for px in &mut pixels {
        *px = Pixel {
            beauty: px.beauty * inv,
            direct: px.direct * inv,
            indirect: px.indirect * inv,
            albedo: px.albedo * inv,
            normal: px.normal.normalize_or_zero(),
            depth: px.depth * inv,
            ao: px.ao * inv,
        };
    }
    w.stats.gather_thread_s += gather_s;
    w.stats.shade_thread_s += started.elapsed().as_secs_f64() - gather_s;
    pixels
}

/// Whether receiver `g` lies on the surface through `position` with unit `normal`, as
/// far as reusing its indirect light goes: normals within 18°, within `reach`.
#[inline]
fn on_same_surface(g: &ReceiverPoint, position: Vec3, normal: Vec3, reach: f32) -> bool {
    g.normal.dot(normal) > 0.95 && g.position.distance_squared(position) < reach * reach
}

/// Largest factorized cluster in interpolated gathering's passes ([`gather_receivers`]).
pub const INTERPOLATED_MAX_RECEIVERS: usize = 8;

/// Pixel spacing of the receivers interpolated gathering does first: a power of two
/// from 2 to a tile's width (2, 4, 8 or 16 while a tile is 16 wide:
/// [`InterpolationSpacing::choices`]), so that every refinement pass halves it.
/// Checked when made, so that a render never meets a spacing it cannot refine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InterpolationSpacing(u32);

/// A pixel spacing that is not a power of two from 2 to a tile's width.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("interpolation spacing {0} is not one of {choices} (pixels)", choices = InterpolationSpacing::choices())]
pub struct InvalidSpacing(pub u32);

impl InterpolationSpacing {
    /// Every 4th pixel in x and y, refined in two passes (spacing 2, then 1).
    pub const DEFAULT: InterpolationSpacing = InterpolationSpacing(4);

    pub fn new(pixels: u32) -> Result<Self, InvalidSpacing> {
        if pixels.is_power_of_two() && (2..=TILE).contains(&pixels) {
            Ok(InterpolationSpacing(pixels))
        } else {
            Err(InvalidSpacing(pixels))
        }
    }

    pub fn pixels(self) -> u32 {
        self.0
    }

    /// The spacings [`InterpolationSpacing::new`] accepts, for messages: "2, 4, 8, 16"
    /// while a tile is 16 pixels wide, following [`TILE`] if it changes.
    pub fn choices() -> String {
        let spacings: Vec<String> = (1..=TILE.ilog2()).map(|k| (1u32 << k).to_string()).collect();
        spacings.join(", ")
    }
}

impl std::fmt::Display for InterpolationSpacing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// Parses a spacing in pixels (command lines).
impl std::str::FromStr for InterpolationSpacing {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let n = s.trim().parse::<u32>().map_err(|_| format!("`{s}` is not one of {} (pixels)", Self::choices()))?;
        InterpolationSpacing::new(n).map_err(|e| e.to_string())
    }
}

/// The refinement pass in which coordinate `c` of a tile `n` pixels long gets its value:
/// 0 for multiples of `spacing` and the tile's last pixel (gathered first), else the
/// pass whose half step h = spacing / 2^pass divides `c` (its neighbours c − h and
/// c + h, clamped to the last pixel, are then of earlier passes).
#[inline]
fn refinement_pass(c: u32, n: u32, spacing: u32) -> u32 {
    if c.is_multiple_of(spacing) || c + 1 == n {
        return 0;
    }
    let mut pass = 1;
    let mut step = spacing / 2;
    while !c.is_multiple_of(step) {
        step /= 2;
        pass += 1;
    }
    pass
}

/// Fills `w.results` (indexed like `w.receivers`) with the indirect light of every
/// receiver of the tile (`size` pixels): gathered, or interpolated.
///
/// With interpolation, the first receivers of every `spacing`th pixel in x and y
/// ([`RenderParams::interpolation_spacing`], 4 by default) and along the tile's last row
/// and column are gathered first, with every
/// second receiver of a pixel (silhouettes). Then, pass by pass, the pixels halfway
/// between those done (two, or four on the diagonals, h pixels away) take their mean
/// when all of them lie on the pixel's surface (normals within 18°, within 2h
/// footprints, on its tangent plane) and their irradiance and ambient agree within the
/// tolerance; the others (contact shadows, edges, small items) are gathered before the
/// next pass. Where indirect light is smooth, which is most of an image, one receiver in
/// spacing² carries it (Ward and Heckbert's irradiance caching in screen space,
/// refined hierarchically as a quadtree of pixels). When factorized, the passes share
/// the tile's cluster cuts: a receiver inside a cut of an earlier pass joins it
/// ([`factorized::KeptCut`]).
fn gather_receivers(
    scene: &SceneRefs<'_>,
    tree: &GatherTree<'_>,
    params: &RenderParams,
    w: &mut Worker,
    size: glam::UVec2,
) {
    let n = w.receivers.len();
    w.results.clear();
    w.results.resize(n, Integral::default());
    w.to_gather.clear();
    w.cuts_kept = 0;
    let Some(tolerance) = params.interpolation else {
        w.to_gather.extend(0..n as u32);
        gather_subset(scene, tree, params, w, false);
        return;
    };
    // The receivers each pass gathers are scattered (a sixteenth of the pixels, then
    // the few that fail), so a cluster of 32 of them would span a whole tile, up to the
    // parallax bound: clusters of at most 8 add half the error in the same time (Cornell
    // box, 4 spp: 1.83 % against 1.95 %, 1.33 s against 1.36 s).
    let params = &RenderParams {
        factorized: params
            .factorized
            .map(|f| FactorParams { max_receivers: f.max_receivers.min(INTERPOLATED_MAX_RECEIVERS), ..f }),
        ..*params
    };
    let (tw, th) = (size.x, size.y);
    w.first_of_pixel.clear();
    w.first_of_pixel.resize((tw * th) as usize, u32::MAX);
    for (i, r) in w.receivers.iter().enumerate() {
        let p = (r.pixel.y * tw + r.pixel.x) as usize;
        if w.first_of_pixel[p] == u32::MAX {
            w.first_of_pixel[p] = i as u32;
        }
    }
    let spacing = params.interpolation_spacing.pixels();
    let pass_of = |x: u32, y: u32| refinement_pass(x, tw, spacing).max(refinement_pass(y, th, spacing));
    for (i, r) in w.receivers.iter().enumerate() {
        let first = w.first_of_pixel[(r.pixel.y * tw + r.pixel.x) as usize] == i as u32;
        if !first || pass_of(r.pixel.x, r.pixel.y) == 0 {
            w.to_gather.push(i as u32);
        }
    }
    gather_subset(scene, tree, params, w, true);

    let passes = spacing.trailing_zeros();
    for pass in 1..=passes {
        let h = spacing >> pass;
        w.to_gather.clear();
        for i in 0..n {
            let r = w.receivers[i];
            let (x, y) = (r.pixel.x, r.pixel.y);
            let (px, py) = (refinement_pass(x, tw, spacing), refinement_pass(y, th, spacing));
            if w.first_of_pixel[(y * tw + x) as usize] != i as u32 || px.max(py) != pass {
                continue;
            }
            // Along a coordinate of this pass, the neighbours h away; else the pixel's own.
            let around = |c: u32, p: u32, n: u32| if p == pass { [c - h, (c + h).min(n - 1)] } else { [c, c] };
            let footprint = w.footprints[i];
            let reach = 2.0 * h as f32 * footprint;
            let off_plane = 0.25 * h as f32 * footprint;
            match neighbour_mean(w, i, around(x, px, tw), around(y, py, th), tw, reach, off_plane, tolerance) {
                Some(mean) => {
                    w.results[i] = mean;
                    w.stats.interpolated += 1;
                }
                None => w.to_gather.push(i as u32),
            }
        }
        // The last pass's cuts would serve no later receiver.
        gather_subset(scene, tree, params, w, pass < passes);
    }
}

/// The mean of the results at the first receivers of the pixels `xs × ys` of a tile
/// `tw` pixels wide (a repeated coordinate counts once), when every one of them lies
/// on receiver `i`'s surface (within `reach`, and within `off_plane` of its tangent
/// plane) and their irradiance (relatively) and ambient (absolutely) agree within
/// `tolerance`; `None` otherwise.
#[allow(clippy::too_many_arguments)]
fn neighbour_mean(
    w: &Worker,
    i: usize,
    xs: [u32; 2],
    ys: [u32; 2],
    tw: u32,
    reach: f32,
    off_plane: f32,
    tolerance: f32,
) -> Option<Integral> {
    let r = &w.receivers[i];
    let (mut sum, mut lo, mut hi, mut count) = (Integral::default(), Integral::default(), Integral::default(), 0);
    for (k, &ny) in ys.iter().enumerate() {
        for (l, &nx) in xs.iter().enumerate() {
            if (k == 1 && ys[0] == ys[1]) || (l == 1 && xs[0] == xs[1]) {
                continue;
            }
            let a = w.first_of_pixel[(ny * tw + nx) as usize];
            if a == u32::MAX {
                return None;
            }
            let g = &w.receivers[a as usize];
            if !(on_same_surface(g, r.position, r.normal, reach)
                && r.normal.dot(g.position - r.position).abs() < off_plane)
            {
                return None;
            }
            let got = w.results[a as usize];
            if count == 0 {
                (lo, hi) = (got, got);
            } else {
                lo = Integral { irradiance: lo.irradiance.min(got.irradiance), ambient: lo.ambient.min(got.ambient) };
                hi = Integral { irradiance: hi.irradiance.max(got.irradiance), ambient: hi.ambient.max(got.ambient) };
            }
            sum.irradiance += got.irradiance;
            sum.ambient += got.ambient;
            count += 1;
        }
    }
    let agree = count > 0
        && ((hi.irradiance - lo.irradiance).max_element() <= tolerance * hi.irradiance.max_element())
        && hi.ambient - lo.ambient <= tolerance;
    agree.then(|| {
        let inv = 1.0 / count as f32;
        Integral { irradiance: sum.irradiance * inv, ambient: sum.ambient * inv }
    })
}

/// Most bytes of kept cluster cuts per worker ([`KeptCut`]): a cut's two R×R buffers
/// take [`SphereBuffer::bytes`], 640·R² (160 kB at R 16; and 20·R² of scratch once cut),
/// so a tile keeps up to 32 cuts at R 16 (it makes about 9), 2 at R 64, and always at
/// least one.
const KEPT_CUT_BYTES: usize = 5 << 20;

/// Gathers the receivers `w.to_gather` names into their places in `w.results`: each
/// alone, or in clusters when factorized. A receiver inside one of the tile's kept cuts
/// (made by earlier passes of interpolated gathering) joins it; with `keep_cuts`, the
/// cuts made here are kept for the next passes, but for those of a single receiver and
/// those beyond the [`KEPT_CUT_BYTES`] cap.
fn gather_subset(scene: &SceneRefs<'_>, tree: &GatherTree<'_>, params: &RenderParams, w: &mut Worker, keep_cuts: bool) {
    let Some(factor) = params.factorized else {
        for &i in &w.to_gather {
            let p = &w.receivers[i as usize];
            w.results[i as usize] =
                gather::gather(tree, &w.layout, &mut w.mb, p.position, p.normal, &params.gather, &mut w.stats.gather);
        }
        return;
    };
    let res = params.gather.resolution;
    let most_kept = if keep_cuts { (KEPT_CUT_BYTES / SphereBuffer::bytes(res)).max(1) } else { 0 };
    w.unjoined.clear();
    for &i in &w.to_gather {
        let p = &w.receivers[i as usize];
        let Some(k) = factorized::admitting_cut(&w.cuts[..w.cuts_kept], p.position, p.normal) else {
            w.unjoined.push(i);
            continue;
        };
        let cut = &w.cuts[k];
        w.results[i as usize] = factorized::gather_member(
            tree,
            &w.layout,
            &cut.shared,
            &mut w.mb,
            &cut.frontier,
            p.position,
            p.normal,
            &params.gather,
            &mut w.stats.gather,
        );
        w.stats.factorized.receivers += 1;
        w.stats.factorized.joined += 1;
    }
    // The distance of what each receiver sees, along its normal (the similarity scale).
    let cap = scene.caster.scene_radius() * 2.0;
    w.gather_points.clear();
    for &i in &w.unjoined {
        let mut p = w.receivers[i as usize];
        let origin = crate::raycast::offset_ray_origin(p.position, p.normal);
        p.view_distance = scene.caster.closest_hit(origin, p.normal, cap).map_or(cap, |h| h.t);
        w.gather_points.push(p);
    }
    for cluster in factorized::cluster_receivers(&w.gather_points, &factor) {
        // A cut of one receiver admits no other (its radius is 0): not worth keeping.
        let keep = cluster.members.len() > 1 && w.cuts_kept < most_kept;
        if keep && w.cuts.len() == w.cuts_kept {
            w.cuts.push(KeptCut::new(res));
        }
        let (shared, frontier) = if keep {
            let cut = &mut w.cuts[w.cuts_kept];
            cut.bounds = cluster.bounds;
            (&mut cut.shared, &mut cut.frontier)
        } else {
            (&mut w.shared, &mut w.frontier)
        };
        factorized::gather_cluster(
            tree,
            &w.layout,
            shared,
            &mut w.mb,
            frontier,
            &w.gather_points,
            &cluster,
            &params.gather,
            &factor,
            &mut w.stats.gather,
            &mut w.stats.factorized,
            &mut w.cluster_results,
        );
        w.cuts_kept += usize::from(keep);
        for (&m, i) in cluster.members.iter().zip(&w.cluster_results) {
            w.results[w.unjoined[m as usize] as usize] = *i;
        }
    }
}

/// The microbuffer of the receiver seen through the centre of pixel (x, y), for
/// inspection, with that receiver's ray-cast truth ([`true_microbuffer`]); `None` when
/// that ray hits nothing or there is no tree.
pub fn microbuffer_at(
    scene: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    x: u32,
    y: u32,
) -> Option<(Microbuffer, Layout, Vec<Rgb>)> {
    let tree = scene.tree?;
    let dir = camera.direction(x as f32 + 0.5, y as f32 + 0.5);
    let hit = scene.caster.surface_hit(camera.eye, dir)?;
    let layout = Layout::new(params.gather.resolution);
    let mut mb = Microbuffer::new(params.gather.resolution);
    gather::gather(tree, &layout, &mut mb, hit.position, hit.shading, &params.gather, &mut GatherStats::default());
    let truth = true_microbuffer(scene, &mb, params, TRUTH_RAYS_PER_TEXEL);
    Some((mb, layout, truth))
}

/// The irradiance a receiver's microbuffer `mb` gathers and the one its ray-cast view
/// `truth` ([`microbuffer_at`]) gives, each the cosine-weighted sum over the texels.
pub fn irradiances(mb: &mut Microbuffer, layout: &Layout, truth: &[Rgb]) -> (Rgb, Rgb) {
    let ray_cast = truth.iter().zip(&layout.cos_weight).map(|(&l, &w)| l * w).sum();
    (mb.integrate(layout).irradiance, ray_cast)
}

/// One pixel of an [`audit`]: the irradiance the receiver seen through the pixel's
/// centre gathers, beside what ray casting finds for it ([`true_microbuffer`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AuditSample {
    pub pixel: (u32, u32),
    /// The receiver: where the pixel's centre sees a surface, and its shading normal.
    pub position: Vec3,
    pub normal: Vec3,
    pub gathered: Rgb,
    pub ray_cast: Rgb,
}

/// Columns and rows of the grid [`audit_pixels`] takes for `n` over `camera`'s image:
/// `n` each way, but no more than the image has pixels (a finer grid would repeat them).
pub fn audit_grid(camera: &Camera, n: u32) -> (u32, u32) {
    (n.min(camera.width).max(1), n.min(camera.height).max(1))
}

/// The pixels containing the cell centres of the [`audit_grid`] over `camera`'s image,
/// row by row, each pixel once: an image narrower or lower than `n` pixels gets one
/// column or row per pixel.
pub fn audit_pixels(camera: &Camera, n: u32) -> Vec<(u32, u32)> {
    let (columns, rows) = audit_grid(camera, n);
    // (2i + 1)·size / 2k rises by size/k ≥ 1 per cell: no pixel twice.
    let cells =
        |k: u32, size: u32| (0..k).map(move |i| ((2 * u64::from(i) + 1) * u64::from(size) / (2 * u64::from(k))) as u32);
    cells(rows, camera.height).flat_map(|y| cells(columns, camera.width).map(move |x| (x, y))).collect()
}

/// Gathering checked against ray casting over a shot: for each pixel of `pixels`, the
/// receiver its centre sees is gathered alone ([`gather::gather`], the classical gather
/// that factorized and interpolated gathering approximate, with `params.gather`'s
/// settings) and its hemisphere is ray cast against the scene's exact one-bounce
/// radiance ([`true_microbuffer`]), in parallel. The ratio of the two irradiances is the
/// gather's own error, free of a path tracer's noise: where light goes missing (or
/// leaks) in the microbuffer, and how much. Pixels that see no surface are left out, and
/// without a tree there is nothing to check: the result is then empty. In pixel order
/// whatever the thread count; `progress` advances by one per pixel.
pub fn audit(
    scene: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    pixels: &[(u32, u32)],
    progress: &dyn Progress,
) -> Vec<AuditSample> {
    progress.phase("audit", pixels.len() as u64);
    pixels
        .par_iter()
        .filter_map(|&(x, y)| {
            let found = microbuffer_at(scene, camera, params, x, y);
            progress.advance(1);
            let (mut mb, layout, truth) = found?;
            let (gathered, ray_cast) = irradiances(&mut mb, &layout, &truth);
            Some(AuditSample { pixel: (x, y), position: mb.origin(), normal: mb.normal(), gathered, ray_cast })
        })
        .collect()
}

/// Rays per texel side of [`true_microbuffer`] (8×8 per texel).
const TRUTH_RAYS_PER_TEXEL: u32 = 8;

/// What `mb`'s receiver sees per texel, by ray casting instead of splatting: the mean,
/// over k×k stratified directions in each texel, of the reflected direct radiance
/// ρ/π·E at the first surface hit (what the surfels were baked with; emission and the
/// backs of one-sided surfaces are black, as in the buffer). Indexed like the buffer,
/// so that texel by texel it shows where gathering gains or loses light.
pub fn true_microbuffer(scene: &SceneRefs<'_>, mb: &Microbuffer, params: &RenderParams, k: u32) -> Vec<Rgb> {
    use crate::microbuffer::square_to_hemisphere;
    let res = mb.res;
    let origin = crate::raycast::offset_ray_origin(mb.origin(), mb.normal());
    let shading = Shading::new(scene.materials, scene.textures);
    let mut scratch = Scratch::default();
    let mut arrivals = Vec::new();
    (0..res * res)
        .map(|t| {
            let mut rng = Pcg32::for_item(params.seed, &[t as u64]);
            let (i, j) = ((t % res) as f32, (t / res) as f32);
            let mut sum = Rgb::ZERO;
            for a in 0..k {
                for b in 0..k {
                    let u = Vec2::new(
                        (i + (a as f32 + rng.next_f32()) / k as f32) / res as f32,
                        (j + (b as f32 + rng.next_f32()) / k as f32) / res as f32,
                    );
                    let dir = mb.to_world(square_to_hemisphere(u));
                    let Some(hit) = scene.caster.surface_hit(origin, dir) else { continue };
                    let material = &scene.materials[hit.material as usize];
                    if !hit.front && !material.two_sided {
                        continue;
                    }
                    let albedo = diffuse_albedo(&shading, material, hit.uv);
                    if albedo.max_element() <= 0.0 {
                        continue;
                    }
                    let receiver = Receiver { position: hit.position, normal: hit.shading, geometric: hit.geometric };
                    arrivals.clear();
                    let e = direct_light::irradiance(
                        scene.caster,
                        scene.lights,
                        &receiver,
                        params.light,
                        &mut rng,
                        &mut scratch,
                        &mut arrivals,
                    );
                    sum += albedo * e / PI;
                }
            }
            sum / (k * k) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{InterpolationSpacing, InvalidSpacing, refinement_pass};

    #[test]
    fn an_interpolation_spacing_is_a_power_of_two_from_2_to_16() {
        for n in [2, 4, 8, 16] {
            assert_eq!(InterpolationSpacing::new(n).map(InterpolationSpacing::pixels), Ok(n));
        }
        for n in [0, 1, 3, 6, 32, u32::MAX] {
            assert_eq!(InterpolationSpacing::new(n), Err(InvalidSpacing(n)));
        }
        assert_eq!(InterpolationSpacing::DEFAULT.pixels(), 4);
        assert_eq!("8".parse::<InterpolationSpacing>().map(InterpolationSpacing::pixels), Ok(8));
        assert!("x".parse::<InterpolationSpacing>().is_err() && "6".parse::<InterpolationSpacing>().is_err());
        // The message lists exactly what `new` accepts.
        assert_eq!(InterpolationSpacing::choices(), "2, 4, 8, 16");
        assert_eq!(InvalidSpacing(6).to_string(), "interpolation spacing 6 is not one of 2, 4, 8, 16 (pixels)");
        assert_eq!("x".parse::<InterpolationSpacing>(), Err("`x` is not one of 2, 4, 8, 16 (pixels)".to_owned()));
        assert_eq!(InterpolationSpacing::DEFAULT.to_string().parse(), Ok(InterpolationSpacing::DEFAULT));
    }

    #[test]
    fn refinement_passes_form_a_quadtree_whose_neighbours_come_first() {
        // A 16-pixel tile at spacing 4: multiples of 4 and the last pixel first, then
        // the odd multiples of 2, then the odd pixels.
        let passes: Vec<u32> = (0..16).map(|c| refinement_pass(c, 16, 4)).collect();
        assert_eq!(passes, [0, 2, 1, 2, 0, 2, 1, 2, 0, 2, 1, 2, 0, 2, 1, 0]);
        // Spacing 2 is the plain every-other-pixel scheme; spacing 16 needs four passes.
        assert_eq!((0..6).map(|c| refinement_pass(c, 6, 2)).collect::<Vec<_>>(), [0, 1, 0, 1, 0, 0]);
        assert_eq!(refinement_pass(1, 16, 16), 4);
        // Whatever the tile width and spacing, a coordinate's neighbours h away (clamped
        // to the last pixel) belong to earlier passes, and none lies before 0.
        for spacing in [2u32, 4, 8, 16] {
            for n in 1..40u32 {
                for c in 0..n {
                    let pass = refinement_pass(c, n, spacing);
                    if pass == 0 {
                        continue;
                    }
                    let h = spacing >> pass;
                    assert!(h >= 1 && c >= h, "c {c} n {n} spacing {spacing}");
                    for nb in [c - h, (c + h).min(n - 1)] {
                        assert!(refinement_pass(nb, n, spacing) < pass, "c {c} → {nb}, n {n}, spacing {spacing}");
                    }
                }
            }
        }
    }
}
