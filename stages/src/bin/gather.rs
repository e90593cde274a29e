//! `gather DIR --shots shots.toml`: renders the shots of a scene from its bake. Reads
//! `DIR/scene.pbgi` and `DIR/tree.pbgi`; writes `DIR/SHOT.exr` (layers beauty, direct,
//! indirect, ao, albedo, normal, depth), `DIR/SHOT.png` and `DIR/SHOT.stats.json`.
//! With `--audit N` it renders nothing and checks gathering against ray casting at N×N
//! pixels instead (`DIR/SHOT.audit.json`).

use anyhow::{Context, bail};
use clap::Parser;
use pbgi::camera::{Camera, Filter};
use pbgi::direct_light::LightSet;
use pbgi::render::{self, Frame, InterpolationSpacing, RenderParams, SceneRefs};
use pbgi_formats::image_io::{self, ChannelImage};
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::shots::{PixelFilter, ShotDesc, ShotsDesc};
use pbgi_formats::tree_archive::TreeArchive;
use pbgi_stages::cli::{self, CommonArgs, ReadArgs, Ui};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

const STAGE: &str = "gather";

/// Render shots with point-based indirect illumination.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder holding scene.pbgi and tree.pbgi (out/SCENE); renders go there too.
    dir: PathBuf,
    /// The shots file (scenes/SCENE/shots.toml).
    #[arg(long)]
    shots: PathBuf,
    /// Render only these shots (repeatable) [default: all].
    #[arg(long = "shot", value_name = "NAME")]
    only: Vec<String>,
    /// Output folder [default: DIR].
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// Maximal solid angle (sr) under which a tree node is splatted as one cluster.
    #[arg(long, value_name = "SR", value_parser = |s: &str| cli::f32_in(s, 1e-6, 6.3))]
    max_solid_angle: Option<f32>,
    /// Microbuffer resolution R (R×R texels over the hemisphere).
    #[arg(long, value_name = "R", value_parser = clap::value_parser!(u32).range(2..=256))]
    resolution: Option<u32>,
    /// Disks subtending more than this (sr) are rasterised exactly.
    #[arg(long, value_name = "SR", value_parser = |s: &str| cli::f32_in(s, 0.0, 6.3))]
    near_field: Option<f32>,
    /// Factorized gathering with this parallax tolerance ε (radians): receivers that see
    /// alike share one traversal and one far-field microbuffer. Larger is faster
    /// [default: scene.toml's `factorized`, else 0.2].
    #[arg(long, value_name = "EPS", conflicts_with = "per_receiver", value_parser = |s: &str| cli::f32_in(s, 1e-4, 1.0))]
    factorized: Option<f32>,
    /// Gather every receiver alone (overrides scene.toml's `factorized`); with
    /// `--no-interpolation` too, the classical gather.
    #[arg(long)]
    per_receiver: bool,
    /// Interpolated gathering with this tolerance: a receiver between gathered
    /// neighbours on its surface takes their mean when their irradiance agrees within
    /// this fraction (0.2: 20 %). Smaller is exacter and slower [default: scene.toml's
    /// `interpolation`, else 0.2].
    #[arg(long, value_name = "TOL", conflicts_with = "no_interpolation", value_parser = |s: &str| cli::f32_in(s, 0.0, 1.0))]
    interpolation: Option<f32>,
    /// Gather every receiver, interpolating none.
    #[arg(long)]
    no_interpolation: bool,
    // The help lists the spacings from `InterpolationSpacing::choices()`, which follows
    // the tile size, rather than a literal.
    #[arg(long, value_name = "N", default_value_t = InterpolationSpacing::DEFAULT, help = format!(
        "Pixel spacing of the receivers interpolation gathers first, refined by halves ({}). Larger is faster where light is smooth",
        InterpolationSpacing::choices()
    ))]
    interpolation_spacing: InterpolationSpacing,
    /// Samples per pixel (overrides the shot's spp).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=65536))]
    spp: Option<u32>,
    /// Shadow rays per polygonal light per sample.
    #[arg(long, value_name = "N")]
    light_samples: Option<u32>,
    /// Sky rays per sample.
    #[arg(long, value_name = "N")]
    sky_samples: Option<u32>,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Direct light only (no tree needed).
    #[arg(long)]
    no_indirect: bool,
    /// Also write the microbuffer of pixel X,Y's receiver as SHOT.mb-X-Y.exr/.png (with
    /// each texel's layers before compositing: front, second and behind energies and
    /// coverages, second_depth, second_nested), and beside it what that receiver sees by
    /// ray casting (SHOT.mb-X-Y.truth.exr/.png, with the difference as diff.RGB), and
    /// print both irradiances.
    #[arg(long, value_name = "X,Y")]
    microbuffer: Option<String>,
    /// Instead of rendering, check gathering against ray casting at the centres of N×N
    /// pixels: each one's receiver gathered alone (the classical gather, which factorized
    /// and interpolated gathering approximate) beside its hemisphere ray cast against the
    /// exact one-bounce light. Prints the ratio of the two irradiances (sums, median, 10th
    /// and 90th percentiles) and the pixels missing most light (to look at with
    /// --microbuffer X,Y); writes SHOT.audit.json.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=64),
          conflicts_with_all = ["microbuffer", "reference", "reference_if_fits", "no_indirect", "spp",
              "factorized", "per_receiver", "interpolation", "no_interpolation", "interpolation_spacing", "exposure"])]
    audit: Option<u32>,
    /// Compare the beauty layer with this EXR and record the error beside the run time.
    #[arg(long, value_name = "REF.exr")]
    reference: Option<PathBuf>,
    /// As --reference, but only when REF.exr fits the shot (its SHOT.ref.json beside it
    /// says the shot's size, gather's max_depth 3 and at least 64 spp); otherwise a warning and
    /// no comparison (what `make render` passes).
    #[arg(long, value_name = "REF.exr", conflicts_with = "reference")]
    reference_if_fits: Option<PathBuf>,
    /// Exposure of the PNG preview (a factor on radiance, 1e-6 to 1e6).
    #[arg(long, default_value_t = 1.0, value_parser = |s: &str| cli::f32_in(s, 1e-6, 1e6))]
    exposure: f32,
    #[command(flatten)]
    read: ReadArgs,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::run(STAGE, || body(args))
}

fn body(args: Args) -> anyhow::Result<()> {
    let ui = Ui::new(STAGE, &args.common)?;
    let opts = args.read.open_options();
    let load = Instant::now();
    let shots = ShotsDesc::load(&args.shots)?;
    let selected = shots.select(&args.only)?;
    let microbuffer = args.microbuffer.as_deref().map(parse_pixel).transpose()?;
    let scene = SceneArchive::open(&args.dir.join("scene.pbgi"), &opts)?;
    let tree = if args.no_indirect {
        None
    } else {
        let t = TreeArchive::open(&args.dir.join("tree.pbgi"), &opts)?;
        t.require_scene(&scene)?;
        Some(t)
    };
    let caster = scene.ray_caster();
    let lights = LightSet::collect(scene.triangles(), &scene.materials, &scene.lights);
    if lights.is_empty() {
        ui.warn(format!("{}: the scene has no lights; the render is black", args.dir.join("scene.pbgi").display()));
    }
    let tree_view = tree.as_ref().map(|t| t.view());
    let gather_tree = tree_view.as_ref().map(pbgi::gather::GatherTree::new);
    let textures = scene.texture_views();
    let refs = SceneRefs {
        caster: &caster,
        lights: &lights,
        materials: &scene.materials,
        textures: &textures,
        tree: gather_tree.as_ref(),
    };
    let load_s = load.elapsed().as_secs_f64();
    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());

    let reference = args.reference.as_ref().map(|p| image_io::read_exr(p).map(|img| (p.clone(), img))).transpose()?;
    for shot in selected {
        // The reference's beauty, checked against the shot before rendering, so that a
        // mismatch leaves no output behind.
        let reference_rgb = match (&reference, &args.reference_if_fits) {
            (Some((path, img)), _) => Some(reference_beauty(path, img, shot)?),
            (None, Some(path)) => {
                let fits = pbgi_stages::report::reference_fits(
                    path,
                    (shot.width, shot.height),
                    cli::GATHER_MAX_DEPTH,
                    MIN_REFERENCE_SPP,
                    true,
                )
                .map_err(anyhow::Error::msg)
                .and_then(|_| image_io::read_exr(path).map_err(anyhow::Error::from))
                .and_then(|img| reference_beauty(path, &img, shot));
                match fits {
                    Ok(rgb) => Some(rgb),
                    Err(e) => {
                        ui.warn(format!("shot {}: not compared with a reference: {e:#}", shot.name));
                        None
                    }
                }
            }
            (None, None) => None,
        };
        let params = render_params(&args, &scene, shot);
        let camera = Camera::look_at(shot.eye, shot.target, shot.up, shot.fov_degrees, shot.width, shot.height);
        if let Some(n) = args.audit {
            write_audit(&refs, &camera, &params, n, &out, &shot.name, &ui)?;
            continue;
        }
        let progress = ui.progress();
        let started = Instant::now();
        let (frame, stats) = render::render(&refs, &camera, &params, &progress);
        let render_s = started.elapsed().as_secs_f64();
        drop(progress);

        let exr = out.join(format!("{}.exr", shot.name));
        if frame.beauty.iter().any(|c| !c.is_finite()) {
            bail!(
                "shot {}: the render has non-finite pixels, not written to {} (a bug: please report it with the scene)",
                shot.name,
                exr.display()
            );
        }
        let write = Instant::now();
        let png = out.join(format!("{}.png", shot.name));
        let (exr_written, png_written) = rayon::join(
            || image_io::write_exr_half(&exr, &layers(&frame), HALF_LAYERS),
            || image_io::write_png(&png, frame.width as usize, frame.height as usize, &frame.beauty, args.exposure),
        );
        exr_written?;
        png_written?;
        if let Some((x, y)) = microbuffer {
            write_microbuffer(&refs, &camera, &params, x, y, &out, &shot.name, &ui)?;
        }
        let write_s = write.elapsed().as_secs_f64();

        let error = reference_rgb.as_ref().map(|rgb| pbgi::metrics::compare(&frame.beauty, rgb));
        let g = &stats.gather;
        let receivers = g.receivers.max(1) as f64;
        let splats_per_s = g.splats() as f64 / (stats.gather_thread_s / rayon::current_num_threads() as f64).max(1e-9);
        let pixels = f64::from(frame.width) * f64::from(frame.height);
        let mut parameters = gather_parameters(&params);
        parameters["filter"] = json!(format!("{:?}", params.filter));
        parameters["indirect"] = json!(tree.is_some());
        parameters["interpolation"] = json!(params.interpolation);
        parameters["interpolation_spacing"] = json!(params.interpolation_spacing.pixels());
        let mut report = json!({
            "shot": shot.name,
            "width": frame.width, "height": frame.height, "spp": params.spp,
            "parameters": parameters,
            "seconds": { "load": load_s, "render": render_s, "write": write_s,
                         "gather_thread": stats.gather_thread_s, "shade_thread": stats.shade_thread_s },
            "threads": rayon::current_num_threads(),
            "receivers": g.receivers,
            "receivers_per_pixel": g.receivers as f64 / pixels,
            "interpolated_receivers": stats.interpolated,
            "nodes_visited_per_receiver": { "mean": g.nodes_visited as f64 / receivers, "max": g.max_nodes_visited },
            "splats": { "cluster": g.cluster_splats, "disk": g.disk_splats, "exact_disk": g.exact_disks, "total": g.splats() },
            "splats_per_second": splats_per_s,
            "factorized": params.factorized.map(|f| json!({
                "parallax": f.parallax,
                "max_receivers": f.max_receivers,
                "normal_bucket_spread_degrees": pbgi::factorized::MAX_BUCKET_SPREAD_DEGREES,
                "clusters": stats.factorized.clusters,
                // Members: the receivers that joined a kept cut are counted apart.
                "receivers_per_cluster": stats.factorized.members_per_cluster(),
                "cut_nodes_per_cluster": stats.factorized.cut_nodes as f64 / stats.factorized.clusters.max(1) as f64,
                "shared_splats": stats.factorized.shared_splats,
                "per_receiver_splats": g.splats(),
                "frontier_nodes_per_cluster": stats.factorized.frontier_nodes as f64 / stats.factorized.clusters.max(1) as f64,
                "joined_receivers": stats.factorized.joined,
            })),
            "primary_samples": stats.samples,
            "shadow_rays": stats.shadow_rays,
        });
        if let Some(e) = &error {
            report["error"] = json!({
                "reference": args.reference.as_ref().or(args.reference_if_fits.as_ref()).map(|p| p.display().to_string()),
                "rmse": e.rmse, "relmse": e.relmse, "mean_relative": e.mean_relative,
                "max_abs": e.max_abs, "psnr": e.psnr, "mean_ratio": e.mean_ratio,
            });
        }
        let stats_path = out.join(format!("{}.stats.json", shot.name));
        cli::write_text_atomic(&stats_path, &serde_json::to_string_pretty(&report)?)?;
        let error_text = error.map_or(String::new(), |e| {
            format!(", error vs reference: mean relative {:.2} %, RMSE {:.5}", 100.0 * e.mean_relative, e.rmse)
        });
        ui.summary(format!(
            "{} {}x{} spp {}: {:.2} s ({:.2} receivers/pixel, {:.0} nodes/receiver, {:.1} M splats/s){error_text} -> {}",
            shot.name,
            frame.width,
            frame.height,
            params.spp,
            render_s,
            g.receivers as f64 / pixels,
            g.nodes_visited as f64 / receivers,
            splats_per_s / 1e6,
            exr.display()
        ));
    }
    Ok(())
}

/// The gathering settings a render's stats and an audit record.
fn gather_parameters(params: &RenderParams) -> serde_json::Value {
    json!({
        "max_solid_angle": params.gather.max_solid_angle,
        "resolution": params.gather.resolution,
        "near_field": params.gather.near_field,
        "light_samples": params.light.light,
        "sky_samples": params.light.sky,
        "seed": params.seed,
    })
}

/// `--audit N`: gathering against ray casting at N×N pixel centres of one shot, summed
/// up on stdout and pixel by pixel in SHOT.audit.json (each pixel's receiver position
/// and normal, and the two irradiances).
fn write_audit(
    refs: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    n: u32,
    out: &Path,
    shot: &str,
    ui: &Ui,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let pixels = render::audit_pixels(camera, n);
    let samples = {
        let progress = ui.progress();
        render::audit(refs, camera, params, &pixels, &progress)
    };
    let seconds = started.elapsed().as_secs_f64();
    if let Some(s) = samples.iter().find(|s| !(s.gathered.is_finite() && s.ray_cast.is_finite())) {
        bail!(
            "shot {shot}: the audit of pixel {},{} is not finite (gathered {}, ray-cast {}), nothing written \
             (a bug: please report it with the scene)",
            s.pixel.0,
            s.pixel.1,
            s.gathered,
            s.ray_cast
        );
    }
    if samples.is_empty() {
        ui.warn(format!(
            "shot {shot}: none of the {} audited pixels sees a surface (check the shot's eye and target)",
            pixels.len()
        ));
    }
    // Each receiver's gathered and ray-cast irradiance as one level (the channels' mean).
    let level = |c: glam::Vec3| f64::from(c.element_sum()) / 3.0;
    let levels: Vec<(&render::AuditSample, f64, f64)> =
        samples.iter().map(|s| (s, level(s.gathered), level(s.ray_cast))).collect();
    let (gathered, ray_cast): (f64, f64) = levels.iter().fold((0.0, 0.0), |(g, r), &(_, sg, sr)| (g + sg, r + sr));
    let ratio_of_sums = (ray_cast > 0.0).then(|| gathered / ray_cast);
    // Per-receiver ratios where ray casting finds light; a dark receiver has none.
    let mut ratios: Vec<f64> = levels.iter().filter(|l| l.2 > 0.0).map(|&(_, g, r)| g / r).collect();
    ratios.sort_by(f64::total_cmp);
    let quantile = |q: f64| ratios.get((q * (ratios.len().max(1) - 1) as f64).round() as usize).copied();
    let (median, p10, p90) = (quantile(0.5), quantile(0.1), quantile(0.9));
    let mut missing: Vec<&(&render::AuditSample, f64, f64)> = levels.iter().filter(|l| l.2 > l.1).collect();
    missing.sort_by(|a, b| (b.2 - b.1).total_cmp(&(a.2 - a.1)));
    let rgb = |c: glam::Vec3| [c.x, c.y, c.z];
    let (columns, rows) = render::audit_grid(camera, n);
    let report = json!({
        "shot": shot,
        "grid": [columns, rows],
        "receivers": samples.len(),
        "unlit_receivers": samples.len() - ratios.len(),
        "parameters": gather_parameters(params),
        "ratio_of_sums": ratio_of_sums,
        "median_ratio": median, "p10_ratio": p10, "p90_ratio": p90,
        "seconds": seconds,
        "threads": rayon::current_num_threads(),
        "samples": samples.iter().map(|s| json!({
            "pixel": [s.pixel.0, s.pixel.1], "position": rgb(s.position), "normal": rgb(s.normal),
            "gathered": rgb(s.gathered), "ray_cast": rgb(s.ray_cast),
        })).collect::<Vec<_>>(),
    });
    let path = out.join(format!("{shot}.audit.json"));
    std::fs::create_dir_all(out).with_context(|| format!("cannot create the output folder {}", out.display()))?;
    cli::write_text_atomic(&path, &serde_json::to_string_pretty(&report)?)?;
    let ratio = |r: Option<f64>| r.map_or_else(|| "n/a".to_owned(), |r| format!("{r:.3}"));
    let worst: Vec<String> =
        missing.iter().take(3).map(|&&(s, g, r)| format!("{},{} ({g:.3} of {r:.3})", s.pixel.0, s.pixel.1)).collect();
    let missing_text = if worst.is_empty() {
        "no pixel missing light".to_owned()
    } else {
        format!("most missing at {}", worst.join(", "))
    };
    // Receivers ray casting finds unlit have no ratio; what they gather is a leak.
    let unlit: Vec<f64> = levels.iter().filter(|l| l.2 <= 0.0).map(|l| l.1).collect();
    let unlit_text = match unlit.len() {
        0 => String::new(),
        k => format!(
            "; {k} unlit by ray casting, gathering {:.3e} there on average",
            unlit.iter().sum::<f64>() / k as f64
        ),
    };
    ui.summary(format!(
        "{shot} audit, {} receivers at {columns}x{} pixels in {seconds:.1} s: gathered / ray-cast irradiance {} \
         (sums), median {}, 10th to 90th percentile {} to {}; {missing_text}{unlit_text} -> {}",
        samples.len(),
        rows,
        ratio(ratio_of_sums),
        ratio(median),
        ratio(p10),
        ratio(p90),
        path.display()
    ));
    Ok(())
}

/// Fewest samples per pixel of a reference `--reference-if-fits` compares with (the
/// path tracer's default): fewer, and its own noise would be most of the error.
const MIN_REFERENCE_SPP: u32 = 64;

/// The beauty layer of reference `img` (read from `path`) when it is the size of `shot`.
fn reference_beauty(
    path: &std::path::Path,
    img: &image_io::ChannelImage,
    shot: &pbgi_formats::shots::ShotDesc,
) -> anyhow::Result<Vec<glam::Vec3>> {
    if img.width != shot.width as usize || img.height != shot.height as usize {
        bail!(
            "{}: is {}x{}, the shot {} is {}x{}",
            path.display(),
            img.width,
            img.height,
            shot.name,
            shot.width,
            shot.height
        );
    }
    let layer = if img.channel("beauty.R").is_some() { "beauty" } else { "" };
    Ok(img.rgb(path, layer)?)
}

fn render_params(args: &Args, scene: &SceneArchive, shot: &ShotDesc) -> RenderParams {
    let g = &scene.gather;
    let mut p = RenderParams {
        spp: args.spp.unwrap_or(shot.spp),
        filter: match shot.filter {
            PixelFilter::Box => Filter::Box,
            PixelFilter::Gaussian => Filter::Gaussian { sigma: 0.5, radius: 2.0 },
        },
        light: pbgi::direct_light::SampleCounts { light: g.light_samples, sky: g.sky_samples },
        gather: g.params,
        factorized: g.factorized.map(|parallax| pbgi::factorized::FactorParams { parallax, ..Default::default() }),
        interpolation: if args.no_interpolation { None } else { args.interpolation.or(g.interpolation) },
        interpolation_spacing: args.interpolation_spacing,
        seed: args.seed,
    };
    if let Some(v) = args.max_solid_angle {
        p.gather.max_solid_angle = v;
    }
    if let Some(v) = args.resolution {
        p.gather.resolution = v as usize;
    }
    if let Some(v) = args.near_field {
        p.gather.near_field = v;
    }
    if let Some(eps) = args.factorized {
        p.factorized = Some(pbgi::factorized::FactorParams { parallax: eps, ..Default::default() });
    }
    if args.per_receiver {
        p.factorized = None;
    }
    if let Some(v) = args.light_samples {
        p.light.light = v;
    }
    if let Some(v) = args.sky_samples {
        p.light.sky = v;
    }
    p
}

fn parse_pixel(s: &str) -> anyhow::Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (x, y) = s.split_once(',')?;
        Some((x.trim().parse().ok()?, y.trim().parse().ok()?))
    };
    parse().with_context(|| format!("--microbuffer {s:?}: expected X,Y pixel coordinates, e.g. 256,300"))
}

/// Channels `NAME.R`, `NAME.G`, `NAME.B` of `v` (bare `R, G, B` for an empty name).
fn rgb_channels(name: &str, v: &[glam::Vec3]) -> Vec<(String, Vec<f32>)> {
    ["R", "G", "B"]
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let key = if name.is_empty() { (*c).to_owned() } else { format!("{name}.{c}") };
            (key, v.iter().map(|p| p[k]).collect())
        })
        .collect()
}

/// Utility layers stored as half floats (the shading layers and depth stay 32-bit).
const HALF_LAYERS: &[&str] = &["albedo", "normal", "ao"];

/// The frame as EXR channels: `beauty.R` … plus bare `R, G, B` (the beauty) for viewers.
fn layers(f: &Frame) -> ChannelImage {
    let mut channels = Vec::new();
    for (name, v) in [("", &f.beauty), ("beauty", &f.beauty), ("direct", &f.direct), ("indirect", &f.indirect)] {
        channels.extend(rgb_channels(name, v));
    }
    channels.extend(rgb_channels("albedo", &f.albedo));
    for (k, c) in ["X", "Y", "Z"].iter().enumerate() {
        channels.push((format!("normal.{c}"), f.normal.iter().map(|p| p[k]).collect()));
    }
    channels.push(("depth.Z".to_owned(), f.depth.clone()));
    channels.push(("ao.Y".to_owned(), f.ao.clone()));
    ChannelImage { width: f.width as usize, height: f.height as usize, channels }
}

/// `at(t)` for each texel t of an R×R microbuffer, in image order: rows from the top
/// (v flipped), so that the image's up is +v of the map.
fn rows<T>(res: usize, at: impl Fn(usize) -> T) -> Vec<T> {
    (0..res * res).map(|i| at((res - 1 - i / res) * res + i % res)).collect()
}

#[allow(clippy::too_many_arguments)]
fn write_microbuffer(
    refs: &SceneRefs<'_>,
    camera: &Camera,
    params: &RenderParams,
    x: u32,
    y: u32,
    out: &Path,
    shot: &str,
    ui: &Ui,
) -> anyhow::Result<()> {
    if x >= camera.width || y >= camera.height {
        bail!("--microbuffer {x},{y} is outside the {}x{} image of shot {shot}", camera.width, camera.height);
    }
    let Some((mut mb, layout, truth)) = render::microbuffer_at(refs, camera, params, x, y) else {
        bail!("--microbuffer {x},{y}: that pixel of shot {shot} sees no surface (or there is no tree)");
    };
    let res = mb.res;
    // What the receiver sees per texel: the nearest surface and what shows through it.
    let rad = rows(res, |t| mb.texel_energy(t));
    let cover = rows(res, |t| mb.texel_cover(t));
    // Each layer as kept before compositing (energies Σ coverage·radiance), to see why a
    // texel holds what it does: a leak is light in `behind`, `hidden` or `second` that
    // the layers in front leave open.
    let layers = |t: usize| &mb.texels[t];
    let finite = |d: f32| if d.is_finite() { d } else { 0.0 };
    let img = ChannelImage {
        width: res,
        height: res,
        channels: [
            rgb_channels("", &rad),
            vec![("coverage.Y".into(), cover)],
            vec![("depth.Z".into(), rows(res, |t| finite(layers(t).depth)))],
            rgb_channels("front", &rows(res, |t| layers(t).radiance)),
            vec![("front_coverage.Y".into(), rows(res, |t| layers(t).coverage))],
            rgb_channels("second", &rows(res, |t| layers(t).radiance2)),
            vec![("second_coverage.Y".into(), rows(res, |t| layers(t).coverage2))],
            vec![("second_depth.Z".into(), rows(res, |t| finite(layers(t).depth2)))],
            vec![("second_nested.Y".into(), rows(res, |t| f32::from(u8::from(mb.second_is_nested(t)))))],
            rgb_channels("behind", &rows(res, |t| layers(t).behind)),
            vec![("behind_coverage.Y".into(), rows(res, |t| layers(t).behind_cover))],
            rgb_channels("hidden", &rows(res, |t| layers(t).hidden)),
            vec![("hidden_coverage.Y".into(), rows(res, |t| layers(t).hidden_cover))],
        ]
        .concat(),
    };
    let stem = format!("{shot}.mb-{x}-{y}");
    image_io::write_exr(&out.join(format!("{stem}.exr")), &img)?;
    image_io::write_png(&out.join(format!("{stem}.png")), res, res, &rad, 1.0)?;
    // The same receiver's view by ray casting, and the difference, texel by texel.
    let seen = rows(res, |t| truth[t]);
    let diff: Vec<glam::Vec3> = rad.iter().zip(&seen).map(|(a, b)| *a - *b).collect();
    let truth_img = ChannelImage {
        width: res,
        height: res,
        channels: [rgb_channels("", &seen), rgb_channels("diff", &diff)].concat(),
    };
    image_io::write_exr(&out.join(format!("{stem}.truth.exr")), &truth_img)?;
    image_io::write_png(&out.join(format!("{stem}.truth.png")), res, res, &seen, 1.0)?;
    let (got, want) = render::irradiances(&mut mb, &layout, &truth);
    // A receiver that ray casting finds unlit (a dark room behind a wall) has no ratio:
    // dividing by the smallest float printed a 37-digit number for the leak.
    let ratio = match want.element_sum() {
        w if w > 0.0 => format!("ratio {:.4}", got.element_sum() / w),
        _ => "no ratio: ray casting sees no light".to_owned(),
    };
    ui.summary(format!(
        "microbuffer {x},{y}: gathered irradiance {:.4} {:.4} {:.4}, ray-cast {:.4} {:.4} {:.4} ({ratio}) -> {stem}.exr, {stem}.truth.exr",
        got.x, got.y, got.z, want.x, want.y, want.z,
    ));
    Ok(())
}
