//! `pbgi-export --mitsuba scene.toml --shots shots.toml --shot NAME -o OUT.xml`: the
//! scene and one camera as a Mitsuba 3 scene, the triangles as PLY meshes in
//! `OUT-meshes/` beside it, for cross-checks against an independent renderer. The
//! mapping and what it cannot carry over: `pbgi_formats::mitsuba_export`.

use anyhow::{Context, bail};
use clap::Parser;
use pbgi_formats::mitsuba_export::{self, ExportOptions};
use pbgi_formats::scene_load;
use pbgi_formats::shots::ShotsDesc;
use pbgi_stages::cli::{self, CommonArgs, Ui};
use std::path::PathBuf;
use std::process::ExitCode;

const STAGE: &str = "pbgi-export";

/// Export a scene and a shot for another renderer.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The scene description to export.
    scene: PathBuf,
    /// Write a Mitsuba 3 scene (the only format so far).
    #[arg(long, required = true)]
    mitsuba: bool,
    /// The shots file (scenes/SCENE/shots.toml).
    #[arg(long)]
    shots: PathBuf,
    /// The shot to export [default: the only one in the file].
    #[arg(long)]
    shot: Option<String>,
    /// The XML to write; meshes go to a folder beside it (OUT-meshes/).
    #[arg(short, long, value_name = "OUT.xml")]
    out: PathBuf,
    /// Samples per pixel [default: the shot's].
    #[arg(long)]
    spp: Option<u32>,
    /// Longest path in segments, Mitsuba's max_depth: 2 direct light, 3 one indirect
    /// bounce, -1 unlimited.
    #[arg(long, default_value_t = cli::GATHER_MAX_DEPTH, allow_negative_numbers = true)]
    max_depth: i32,
    /// Override the image size (keeps the shot's field of view).
    #[arg(long, value_name = "W,H")]
    size: Option<String>,
    /// The sampler's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::run(STAGE, || body(args))
}

fn body(args: Args) -> anyhow::Result<()> {
    let ui = Ui::new(STAGE, &args.common)?;
    debug_assert!(args.mitsuba);
    let max_depth = cli::max_depth(args.max_depth)?;
    if args.spp == Some(0) {
        bail!("--spp must be at least 1");
    }
    let size = args.size.as_deref().map(cli::parse_size).transpose()?;
    let shots = ShotsDesc::load(&args.shots)?;
    let shot = match &args.shot {
        Some(name) => shots
            .select(std::slice::from_ref(name))?
            .into_iter()
            .next()
            .with_context(|| format!("{}: no shot named `{name}`", args.shots.display()))?,
        None => match shots.shots.as_slice() {
            [only] => only,
            _ => {
                let names: Vec<&str> = shots.shots.iter().map(|s| s.name.as_str()).collect();
                bail!("{}: choose a shot with --shot (shots: {})", args.shots.display(), names.join(", "));
            }
        },
    };
    let loaded = scene_load::load(&args.scene)?;
    for w in &loaded.warnings {
        ui.warn(w);
    }
    let opts = ExportOptions { spp: args.spp.unwrap_or(shot.spp), max_depth, size, seed: args.seed };
    let mesh_dir = mitsuba_export::mesh_folder_name(&args.out);
    let exported = mitsuba_export::export(&loaded.scene, shot, &opts, &mesh_dir, &args.scene.display().to_string());
    for w in &exported.warnings {
        ui.warn(format!("{}: {w}", args.out.display()));
    }
    mitsuba_export::write(&exported, &args.out)
        .with_context(|| format!("cannot write the Mitsuba scene {}", args.out.display()))?;
    let triangles: usize = exported.meshes.iter().map(|m| m.triangles).sum();
    ui.summary(format!(
        "{} shot {}: {} meshes ({triangles} triangles), {} emitters -> {}",
        loaded.desc.name,
        shot.name,
        exported.meshes.len(),
        exported.xml.matches("<emitter ").count(),
        args.out.display()
    ));
    Ok(())
}
