//! `pbgi-reference DIR --shots shots.toml`: the ground truth. An unbiased path tracer
//! (`pbgi::path_tracer`) over `DIR/scene.pbgi` with the same materials, lights and
//! cameras as gather; writes `DIR/SHOT.ref.exr` and `DIR/SHOT.ref.json`.

use anyhow::{Context, bail};
use clap::Parser;
use pbgi::camera::Camera;
use pbgi::direct_light::LightSet;
use pbgi::path_tracer::{self, LightSampler, PixelSum, TraceParams, Tracer};
use pbgi_formats::image_io::{self, ChannelImage};
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::shots::ShotsDesc;
use pbgi_stages::cli::{self, CommonArgs, ReadArgs, Ui};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

const STAGE: &str = "pbgi-reference";

/// Path-traced reference images (next-event estimation with MIS, Russian roulette).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder holding scene.pbgi (out/SCENE); images go there too.
    dir: PathBuf,
    /// The shots file (scenes/SCENE/shots.toml).
    #[arg(long)]
    shots: PathBuf,
    /// Render only these shots (repeatable) [default: all].
    #[arg(long = "shot", value_name = "NAME")]
    only: Vec<String>,
    /// Samples per pixel (default 64 unless --seconds is given).
    #[arg(long)]
    spp: Option<u32>,
    /// Render passes until this many seconds have gone by (per shot).
    #[arg(long, value_parser = |s: &str| cli::f64_in(s, 1e-3, 1e7))]
    seconds: Option<f64>,
    /// Samples per pixel per pass.
    #[arg(long, default_value_t = 8)]
    pass_spp: u32,
    /// Longest path in segments, as Mitsuba's max_depth: 2 direct light, 3 one indirect
    /// bounce (what gather computes), -1 unlimited.
    #[arg(long, default_value_t = cli::GATHER_MAX_DEPTH, allow_negative_numbers = true)]
    max_depth: i32,
    /// Override the image size (keeps the shot's field of view).
    #[arg(long, value_name = "W,H")]
    size: Option<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder [default: DIR].
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// Name of the output files: NAME.exr/.json [default: SHOT.ref].
    #[arg(long)]
    name: Option<String>,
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
    let max_depth = cli::max_depth(args.max_depth)?;
    if args.pass_spp == 0 {
        bail!("--pass-spp must be at least 1");
    }
    let shots = ShotsDesc::load(&args.shots)?;
    let selected = shots.select(&args.only)?;
    let size = args.size.as_deref().map(cli::parse_size).transpose()?;
    let scene = SceneArchive::open(&args.dir.join("scene.pbgi"), &args.read.open_options())?;
    let caster = scene.ray_caster();
    let lights = LightSet::collect(scene.triangles(), &scene.materials, &scene.lights);
    let b = &scene.info;
    let radius = 0.5 * (glam::Vec3::from_array(b.bounds_max) - glam::Vec3::from_array(b.bounds_min)).length();
    let params = TraceParams { max_depth, seed: args.seed };
    let textures = scene.texture_views();
    let tracer = Tracer {
        caster: &caster,
        materials: &scene.materials,
        textures: &textures,
        sampler: LightSampler::new(&lights, &caster, radius.max(1e-6)),
        params,
    };
    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());
    for shot in selected {
        let (w, h) = size.unwrap_or((shot.width, shot.height));
        let camera = Camera::look_at(shot.eye, shot.target, shot.up, shot.fov_degrees, w, h);
        let target = args.spp.unwrap_or(if args.seconds.is_some() { u32::MAX } else { 64 });
        let mut sums = vec![PixelSum::default(); (w * h) as usize];
        let started = Instant::now();
        let progress = ui.progress();
        pbgi::progress::Progress::phase(&progress, "passes", u64::from(target.min(1 << 20)));
        let mut done = 0u32;
        while done < target {
            if args.seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) && done > 0 {
                break;
            }
            let n = args.pass_spp.min(target - done);
            path_tracer::render_pass(&tracer, &camera, done, n, &mut sums);
            done += n;
            pbgi::progress::Progress::advance(&progress, u64::from(n));
        }
        drop(progress);
        let seconds = started.elapsed().as_secs_f64();
        let name = args.name.clone().unwrap_or_else(|| format!("{}.ref", shot.name));
        let exr = out.join(format!("{name}.exr"));
        image_io::write_exr(&exr, &layers(&sums, w, h, done))?;
        let report = json!({
            "shot": shot.name, "width": w, "height": h, "spp": done, "seconds": seconds,
            "max_depth": args.max_depth, "seed": args.seed, "threads": rayon::current_num_threads(),
            "samples_per_second": f64::from(done) * f64::from(w) * f64::from(h) / seconds.max(1e-9),
        });
        let json_path = out.join(format!("{name}.json"));
        std::fs::write(&json_path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("cannot write {}", json_path.display()))?;
        ui.summary(format!(
            "{} {w}x{h}: {done} spp, max_depth {}, in {seconds:.1} s -> {}",
            shot.name,
            args.max_depth,
            exr.display()
        ));
    }
    Ok(())
}

fn layers(sums: &[PixelSum], w: u32, h: u32, spp: u32) -> ChannelImage {
    let inv = 1.0 / spp.max(1) as f32;
    let mut channels = Vec::new();
    let mut rgb = |name: &str, f: &dyn Fn(&PixelSum) -> glam::Vec3| {
        for (k, c) in ["R", "G", "B"].iter().enumerate() {
            let key = if name.is_empty() { (*c).to_owned() } else { format!("{name}.{c}") };
            channels.push((key, sums.iter().map(|s| f(s)[k] * inv).collect()));
        }
    };
    rgb("", &|s| s.beauty);
    rgb("beauty", &|s| s.beauty);
    rgb("direct", &|s| s.direct);
    rgb("indirect", &|s| s.indirect);
    rgb("albedo", &|s| s.albedo);
    for (k, c) in ["X", "Y", "Z"].iter().enumerate() {
        channels.push((format!("normal.{c}"), sums.iter().map(|s| s.normal.normalize_or_zero()[k]).collect()));
    }
    channels.push(("depth.Z".to_owned(), sums.iter().map(|s| s.depth * inv).collect()));
    ChannelImage { width: w as usize, height: h as usize, channels }
}
