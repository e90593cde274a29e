//! `bake-direct DIR`: ray-traced direct light into the point cloud. Reads
//! `DIR/scene.pbgi` and `DIR/surfels.pbgi`, writes `DIR/direct.pbgi`.

use clap::Parser;
use pbgi::Rgb;
use pbgi::bake::bake_direct;
use pbgi::direct_light::LightSet;
use pbgi_formats::container;
use pbgi_formats::container::{InputRecord, Provenance};
use pbgi_formats::direct_archive::{self, DirectInfo};
use pbgi_formats::fingerprint::Fingerprinter;
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::surfels_archive::SurfelsArchive;
use pbgi_stages::cli::{self, CommonArgs, ReadArgs, Ui};
use std::path::PathBuf;
use std::process::ExitCode;

const STAGE: &str = "bake-direct";

/// Bake direct light (area, point, spot, directional lights and sky) into the surfels.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder holding scene.pbgi and surfels.pbgi (out/SCENE); direct.pbgi goes there too.
    dir: PathBuf,
    /// The scene archive [default: DIR/scene.pbgi].
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The surfels archive [default: DIR/surfels.pbgi].
    #[arg(long)]
    surfels: Option<PathBuf>,
    /// Output [default: DIR/direct.pbgi].
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// Shadow rays per polygonal light and per sun (overrides [bake] light_samples).
    #[arg(long, value_name = "N")]
    light_samples: Option<u32>,
    /// Sky visibility rays (overrides [bake] sky_samples).
    #[arg(long, value_name = "N")]
    sky_samples: Option<u32>,
    /// Random seed (overrides [bake] seed).
    #[arg(long)]
    seed: Option<u64>,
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
    let scene_path = args.scene.clone().unwrap_or_else(|| args.dir.join("scene.pbgi"));
    let surfels_path = args.surfels.clone().unwrap_or_else(|| args.dir.join("surfels.pbgi"));
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("direct.pbgi"));
    let scene = SceneArchive::open(&scene_path, &opts)?;
    let surfels = SurfelsArchive::open(&surfels_path, &opts)?;
    surfels.require_scene(&scene)?;

    let mut params = scene.settings.to_params();
    if let Some(n) = args.light_samples {
        params.counts.light = n;
    }
    if let Some(n) = args.sky_samples {
        params.counts.sky = n;
    }
    if let Some(s) = args.seed {
        params.seed = s;
    }
    let caster = scene.ray_caster();
    let lights = LightSet::collect(scene.triangles(), &scene.materials, &scene.lights);
    if lights.is_empty() {
        ui.warn(format!("{}: the scene has no lights; the bake is black", scene_path.display()));
    }
    let view = surfels.surfels();
    let progress = ui.progress();
    let started = std::time::Instant::now();
    let (columns, stats) = bake_direct(&caster, &lights, view, &scene.materials, &params, &progress);
    let bake_s = started.elapsed().as_secs_f64();
    drop(progress);

    let mut power = [0.0f64; 3];
    for (l, r) in columns.radiance.iter().zip(view.radius) {
        let area = f64::from(std::f32::consts::PI * r * r);
        for c in 0..3 {
            power[c] += std::f64::consts::PI * f64::from(l[c]) * area;
        }
    }
    let info = DirectInfo {
        count: stats.surfels,
        lights: stats.lights,
        light_samples: params.counts.light,
        sky_samples: params.counts.sky,
        seed: params.seed,
        shadow_rays: stats.shadow_rays,
        reflected_power: power,
    };
    let text = format!(
        "light_samples = {}\nsky_samples = {}\nseed = {}\n",
        params.counts.light, params.counts.sky, params.seed
    );
    let fingerprint = Fingerprinter::new()
        .str("direct")
        .str(container::creator_version())
        .fingerprint(scene.archive.fingerprint())
        .fingerprint(surfels.archive.fingerprint())
        .str(&text)
        .finish();
    let provenance = Provenance {
        inputs: vec![
            InputRecord {
                role: "scene".into(),
                path: scene_path.display().to_string(),
                fingerprint: scene.archive.fingerprint().0,
            },
            InputRecord {
                role: "surfels".into(),
                path: surfels_path.display().to_string(),
                fingerprint: surfels.archive.fingerprint().0,
            },
        ],
    };
    let bytes = direct_archive::write(&out, &columns, &info, fingerprint, &text, &provenance, STAGE)?;
    let mean = columns.irradiance.iter().copied().sum::<Rgb>() / columns.irradiance.len().max(1) as f32;
    ui.summary(format!(
        "{} surfels, {} lights, {} shadow rays in {:.2} s ({:.2} M rays/s), mean irradiance [{:.4}, {:.4}, {:.4}] -> {} ({})",
        stats.surfels,
        stats.lights,
        stats.shadow_rays,
        bake_s,
        stats.shadow_rays as f64 / bake_s.max(1e-9) / 1e6,
        mean.x,
        mean.y,
        mean.z,
        out.display(),
        cli::bytes(bytes)
    ));
    Ok(())
}
