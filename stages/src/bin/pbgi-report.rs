//! `pbgi-report DIR --shots shots.toml --shot NAME --reference REF.exr`: error against run
//! time. Sweeps gather's quality parameters (maximal solid angle × microbuffer resolution,
//! for each `--variant` flag set) and the path tracer's spp on one shot, by running the
//! sibling binaries `gather` and `pbgi-reference`; measures every image's error against a
//! high-spp reference (beauty layer); writes `OUT/report.csv`, `OUT/report.md` and
//! `OUT/report.svg` (log-log error against time) and prints the equal-error speed-up of
//! PBGI over path tracing (`pbgi_stages::report` says how it is computed).
//!
//! `--mitsuba PYTHON` (a Python that can `import mitsuba`, e.g. `.venv-mitsuba/bin/python`)
//! adds Mitsuba 3 as a second baseline, swept over `--mitsuba-spp`: the shot is exported
//! with the sibling `pbgi-export --mitsuba` from `--scene` (default: the scene.toml the
//! bake was made from, as DIR/scene.pbgi records it) at the report's size and
//! `--max-depth`, then rendered by `scripts/mitsuba_render.py` (built into this binary and
//! written to OUT/runs). One untimed render at 1 spp first checks that Mitsuba works and
//! picks its variant (llvm_ad_rgb where it runs, else scalar_rgb), which the timed renders
//! then name, so that they skip the script's variant probe. When PYTHON cannot import
//! Mitsuba the report fails there, before it renders or writes anything else.
//!
//! Time is the wall clock of the whole child process (start, archive loading, render,
//! EXR/PNG writing), the same for every method (for Mitsuba: Python start-up, import, JIT
//! compilation included); the render-only seconds from each renderer's own JSON (the
//! script's JSON line for Mitsuba) are recorded beside it. Progress goes to stderr, the
//! table to stdout.

use anyhow::{Context, bail};
use clap::Parser;
use pbgi::metrics;
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::shots::{PixelFilter, ShotDesc, ShotsDesc};
use pbgi_formats::{fingerprint, image_io};
use pbgi_stages::cli::{self, CommonArgs, Ui};
use pbgi_stages::report::{self, Errors, Method, Metric, MitsubaRun, Point, Variant};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Output};
use std::time::Instant;

const STAGE: &str = "pbgi-report";

/// The Mitsuba renderer script, written to OUT/runs when Mitsuba is timed.
const MITSUBA_SCRIPT: &str = include_str!("../../../scripts/mitsuba_render.py");

/// Error against run time: gather's quality sweep, the path tracer's (and Mitsuba's) spp sweep.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder holding the bake (out/SCENE: scene.pbgi, tree.pbgi).
    dir: PathBuf,
    /// The shots file (scenes/SCENE/shots.toml).
    #[arg(long)]
    shots: PathBuf,
    /// The shot to measure [default: the first in the file].
    #[arg(long, value_name = "NAME")]
    shot: Option<String>,
    /// The converged reference [default: DIR/SHOT.ref.exr]. Used when its JSON beside it
    /// records at least --ref-spp samples, path length --max-depth and the image size;
    /// otherwise (or when missing) one is rendered into OUT and kept for the next run.
    #[arg(long, value_name = "REF.exr")]
    reference: Option<PathBuf>,
    /// Fewest samples per pixel a usable reference has [default: 4096, 256 with --quick].
    #[arg(long, value_name = "N")]
    ref_spp: Option<u32>,
    /// Path length of the path tracer (Mitsuba's max_depth; 3 = one indirect bounce, what
    /// gather computes).
    #[arg(long, default_value_t = cli::GATHER_MAX_DEPTH, allow_negative_numbers = true)]
    max_depth: i32,
    /// Output folder [default: DIR/report].
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// gather's maximal solid angles (sr), comma-separated [default: 0.4,0.2,0.1,0.05,0.025].
    #[arg(long, value_name = "SR,...")]
    max_solid_angle: Option<String>,
    /// gather's microbuffer resolutions, comma-separated [default: 8,16,32].
    #[arg(long, value_name = "R,...")]
    resolution: Option<String>,
    /// gather's samples per pixel, comma-separated [default: the shot's].
    #[arg(long, value_name = "N,...")]
    gather_spp: Option<String>,
    /// The path tracer's samples per pixel, comma-separated [default: 1,4,16,64,256,1024: up to
    /// where its error meets gather's default, so the speed-up is interpolated, not extrapolated].
    #[arg(long, value_name = "N,...")]
    pt_spp: Option<String>,
    /// Also time Mitsuba 3 with this Python (one that can `import mitsuba`, e.g.
    /// .venv-mitsuba/bin/python; install with `PYTHON -m pip install mitsuba numpy`).
    #[arg(long, value_name = "PYTHON")]
    mitsuba: Option<PathBuf>,
    /// Mitsuba's samples per pixel, comma-separated [default: 1,4,16,64,256,1024; 1,4,16
    /// with --quick].
    #[arg(long, value_name = "N,...", requires = "mitsuba")]
    mitsuba_spp: Option<String>,
    /// The scene description Mitsuba renders [default: the scene.toml DIR/scene.pbgi was
    /// baked from, as recorded there].
    #[arg(long, value_name = "scene.toml", requires = "mitsuba")]
    scene: Option<PathBuf>,
    /// A gather flag set swept over the whole grid, `LABEL:--flag value ...` (split at
    /// white space; repeatable) [default: `pbgi:`, gather as it is].
    #[arg(long = "variant", value_name = "LABEL:FLAGS")]
    variants: Vec<String>,
    /// Render at this size instead of the shot's (keeps its field of view).
    #[arg(long, value_name = "W,H")]
    size: Option<String>,
    /// A small smoke sweep: σ 0.4,0.1 × R 8,16, path tracer (and Mitsuba) 1,4,16 spp,
    /// 128×128 unless --size, reference 256 spp unless --ref-spp (explicit lists still win).
    #[arg(long)]
    quick: bool,
    /// Error measure of the speed-up and the plot.
    #[arg(long, default_value = "mean_relative", value_name = "mean_relative|rmse|relmse")]
    metric: String,
    /// First seed of the path tracer's and Mitsuba's runs (one more per run; the reference
    /// uses 1).
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Run every point this many times and keep its fastest (noisy machines).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    repeat: u32,
    /// Keep every point's EXR and PNG (under OUT/runs) instead of only its JSON.
    #[arg(long)]
    keep_images: bool,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::run(STAGE, || body(args))
}

/// What the sweep measures, from the flags.
struct Plan {
    solid_angles: Vec<f64>,
    resolutions: Vec<u32>,
    gather_spp: Vec<u32>,
    pt_spp: Vec<u32>,
    /// Empty without --mitsuba.
    mitsuba_spp: Vec<u32>,
    variants: Vec<Variant>,
    size: (u32, u32),
    ref_spp: u32,
    metric: Metric,
}

fn plan(args: &Args, shot: &ShotDesc) -> anyhow::Result<Plan> {
    let list_f = |flag: &Option<String>, name: &str, full: &str, quick: &str| {
        report::parse_list::<f64>(flag.as_deref().unwrap_or(if args.quick { quick } else { full }), name)
    };
    let list_u = |flag: &Option<String>, name: &str, full: &str, quick: &str| {
        report::parse_list::<u32>(flag.as_deref().unwrap_or(if args.quick { quick } else { full }), name)
    };
    let solid_angles = list_f(&args.max_solid_angle, "--max-solid-angle", "0.4,0.2,0.1,0.05,0.025", "0.4,0.1")?;
    let resolutions = list_u(&args.resolution, "--resolution", "8,16,32", "8,16")?;
    if let Some(r) = resolutions.iter().find(|&&r| !(2..=256).contains(&r)) {
        bail!("--resolution {r}: gather takes 2 to 256");
    }
    let shot_spp = shot.spp.to_string();
    let gather_spp = list_u(&args.gather_spp, "--gather-spp", &shot_spp, &shot_spp)?;
    let pt_spp = list_u(&args.pt_spp, "--pt-spp", "1,4,16,64,256,1024", "1,4,16")?;
    let mitsuba_spp = match args.mitsuba {
        Some(_) => list_u(&args.mitsuba_spp, "--mitsuba-spp", "1,4,16,64,256,1024", "1,4,16")?,
        None => Vec::new(),
    };
    let mut variants = args.variants.iter().map(|v| report::parse_variant(v)).collect::<anyhow::Result<Vec<_>>>()?;
    if variants.is_empty() {
        variants.push(Variant { label: "pbgi".to_owned(), flags: Vec::new() });
    }
    for (i, v) in variants.iter().enumerate() {
        if variants[..i].iter().any(|o| o.label == v.label) {
            bail!("--variant {}: a second variant has that label", v.label);
        }
    }
    let size = match &args.size {
        Some(s) => cli::parse_size(s)?,
        None if args.quick => (128, 128),
        None => (shot.width, shot.height),
    };
    let ref_spp = args.ref_spp.unwrap_or(if args.quick { 256 } else { 4096 });
    Ok(Plan {
        solid_angles,
        resolutions,
        gather_spp,
        pt_spp,
        mitsuba_spp,
        variants,
        size,
        ref_spp,
        metric: args.metric.parse()?,
    })
}

/// A shots file holding only `shot`, at `size`: both renderers read it, so gather (which
/// has no size flag) and the path tracer render the same pixels.
fn shots_toml(shot: &ShotDesc, (w, h): (u32, u32)) -> String {
    let v = |x: glam::Vec3| format!("[{:?}, {:?}, {:?}]", x.x, x.y, x.z);
    let filter = filter_name(shot.filter);
    format!(
        "# Written by pbgi-report: shot `{}` at {w}x{h}.\n[[shot]]\nname = \"{}\"\neye = {}\ntarget = {}\nup = {}\n\
         fov = {:?}\nwidth = {w}\nheight = {h}\nspp = {}\nfilter = \"{filter}\"\n",
        shot.name,
        shot.name,
        v(shot.eye),
        v(shot.target),
        v(shot.up),
        shot.fov_degrees,
        shot.spp
    )
}

/// The pixel filter as shots.toml names it.
fn filter_name(filter: PixelFilter) -> &'static str {
    match filter {
        PixelFilter::Box => "box",
        PixelFilter::Gaussian => "gaussian",
    }
}

/// A sibling binary of this one (target/release/NAME).
fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate this executable")?;
    let dir = exe.parent().context("this executable has no folder")?;
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !path.is_file() {
        bail!("{} not found: build it beside pbgi-report (cargo build --release --workspace)", path.display());
    }
    Ok(path)
}

/// A child run to completion, whatever its exit status.
struct Finished {
    /// The command line, for messages.
    line: String,
    wall_s: f64,
    out: Output,
}

impl Finished {
    /// The last lines of its stderr.
    fn stderr_tail(&self, lines: usize) -> String {
        let stderr = String::from_utf8_lossy(&self.out.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(lines).collect::<Vec<_>>().into_iter().rev().collect();
        tail.join("\n")
    }

    /// Itself when it succeeded; else an error with its command line and stderr.
    fn success(self) -> anyhow::Result<Finished> {
        if !self.out.status.success() {
            bail!("`{}` failed ({}):\n{}", self.line, self.out.status, self.stderr_tail(8));
        }
        Ok(self)
    }
}

fn spawn(ui: &Ui, program: &Path, args: &[String]) -> anyhow::Result<Finished> {
    let line = format!("{} {}", program.display(), args.join(" "));
    if ui.verbose > 1 {
        eprintln!("{STAGE}: $ {line}");
    }
    let started = Instant::now();
    let out = Command::new(program).args(args).output().with_context(|| format!("cannot run {}", program.display()))?;
    Ok(Finished { line, wall_s: started.elapsed().as_secs_f64(), out })
}

/// Runs a child to completion; fails unless it succeeds.
fn run_child(ui: &Ui, program: &Path, args: &[String]) -> anyhow::Result<Finished> {
    spawn(ui, program, args)?.success()
}

fn json_f64(v: &serde_json::Value, path: &Path, keys: &[&str]) -> anyhow::Result<f64> {
    keys.iter()
        .try_fold(v, |v, k| v.get(k))
        .and_then(serde_json::Value::as_f64)
        .with_context(|| format!("{}: no number at {}", path.display(), keys.join(".")))
}

/// The beauty layer of an EXR and its size.
fn beauty(path: &Path) -> anyhow::Result<(usize, usize, Vec<glam::Vec3>)> {
    let img = image_io::read_exr(path)?;
    let layer = if img.layers().iter().any(|l| l == "beauty") { "beauty" } else { "" };
    let rgb = img.rgb(path, layer)?;
    Ok((img.width, img.height, rgb))
}

struct Reference {
    path: PathBuf,
    rgb: Vec<glam::Vec3>,
    /// What its JSON says ("4096 spp, seed 1"), or why it is unknown.
    note: String,
}

struct Sweep<'a> {
    ui: &'a Ui,
    args: &'a Args,
    shots: PathBuf,
    shot: String,
    runs: PathBuf,
    common: Vec<String>,
}

impl Sweep<'_> {
    /// `DIR --shots S --shot NAME -q [--threads N]`.
    fn base(&self) -> Vec<String> {
        let mut v = vec![
            self.args.dir.display().to_string(),
            "--shots".to_owned(),
            self.shots.display().to_string(),
            "--shot".to_owned(),
            self.shot.clone(),
        ];
        v.extend(self.common.iter().cloned());
        v
    }
}

fn ensure_reference(cx: &Sweep, plan: &Plan, out: &Path) -> anyhow::Result<Reference> {
    let given = cx.args.reference.clone().unwrap_or_else(|| cx.args.dir.join(format!("{}.ref.exr", cx.shot)));
    let (w, h) = plan.size;
    let (path, note) = match report::reference_fits(&given, plan.size, cx.args.max_depth, plan.ref_spp, false) {
        Ok(note) => (given, note),
        Err(why) => {
            let name = format!("reference-{}-{w}x{h}-d{}-{}spp", cx.shot, cx.args.max_depth, plan.ref_spp);
            let own = out.join(format!("{name}.exr"));
            match report::reference_fits(&own, plan.size, cx.args.max_depth, plan.ref_spp, false) {
                Ok(note) => {
                    cx.ui.warn(format!("{why}; using {}", own.display()));
                    (own, note)
                }
                Err(_) => {
                    cx.ui.warn(format!("{why}; rendering {} ({} spp, seed 1)", own.display(), plan.ref_spp));
                    let mut a = cx.base();
                    a.extend(["--spp".to_owned(), plan.ref_spp.to_string()]);
                    a.extend([
                        "--max-depth".to_owned(),
                        cx.args.max_depth.to_string(),
                        "--seed".to_owned(),
                        "1".to_owned(),
                    ]);
                    a.extend(["-o".to_owned(), out.display().to_string(), "--name".to_owned(), name]);
                    let wall = run_child(cx.ui, &sibling("pbgi-reference")?, &a)?.wall_s;
                    cx.ui.info(format!("reference rendered in {wall:.1} s"));
                    let note = report::reference_fits(&own, plan.size, cx.args.max_depth, plan.ref_spp, false)
                        .map_err(|e| anyhow::anyhow!("the reference just rendered does not fit: {e}"))?;
                    (own, note)
                }
            }
        }
    };
    let (rw, rh, rgb) = beauty(&path)?;
    if (rw, rh) != (w as usize, h as usize) {
        bail!("{} is {rw}x{rh}, but the sweep renders {w}x{h}", path.display());
    }
    if rgb.iter().any(|c| !c.is_finite()) {
        bail!("{} has non-finite pixels", path.display());
    }
    Ok(Reference { path, rgb, note })
}

fn errors_of(exr: &Path, reference: &Reference) -> anyhow::Result<Errors> {
    let (_, _, rgb) = beauty(exr)?;
    if rgb.len() != reference.rgb.len() {
        bail!("{} and {} differ in size", exr.display(), reference.path.display());
    }
    let m = metrics::compare(&rgb, &reference.rgb);
    if m.non_finite > 0 {
        bail!("{}: {} non-finite pixels", exr.display(), m.non_finite);
    }
    Ok(Errors { mean_relative: m.mean_relative, rmse: m.rmse, relmse: m.relmse })
}

fn remove_images(ui: &Ui, files: &[PathBuf]) {
    for f in files {
        if let Err(e) = std::fs::remove_file(f)
            && e.kind() != std::io::ErrorKind::NotFound
        {
            ui.warn(format!("cannot remove {}: {e}", f.display()));
        }
    }
}

/// Mitsuba 3, ready to render the shot: the exported scene, the script, the variant.
struct Mitsuba {
    python: PathBuf,
    script: PathBuf,
    xml: PathBuf,
    /// The scene.toml it was exported from.
    scene: PathBuf,
    /// The variant the untimed first render chose; the timed ones name it.
    variant: String,
    /// What the export could not carry over (pbgi-export's warnings).
    export_warnings: Vec<String>,
}

impl Mitsuba {
    /// `SCRIPT XML OUT.exr --spp N --seed S [--variant V]`.
    fn args(&self, exr: &Path, spp: u32, seed: u64, variant: Option<&str>) -> Vec<String> {
        let mut a = vec![self.script.display().to_string(), self.xml.display().to_string(), exr.display().to_string()];
        a.extend(["--spp".to_owned(), spp.to_string(), "--seed".to_owned(), seed.to_string()]);
        if let Some(v) = variant {
            // The untimed check run has rendered with it: no probe in the timed ones.
            a.extend(["--variant".to_owned(), v.to_owned(), "--no-probe".to_owned()]);
        }
        a
    }

    /// Runs the script; its process's wall clock and its report.
    fn render(&self, ui: &Ui, args: &[String], spp: u32, size: (u32, u32)) -> anyhow::Result<(f64, MitsubaRun)> {
        let f = spawn(ui, &self.python, args).with_context(|| {
            format!(
                "--mitsuba {}: cannot start that Python (make one: python3 -m venv .venv-mitsuba && \
                 .venv-mitsuba/bin/pip install mitsuba numpy)",
                self.python.display()
            )
        })?;
        // Python also exits 2 on a missing script or bad arguments: the script's own line
        // says it is the import.
        if f.out.status.code() == Some(2) && f.stderr_tail(4).contains("mitsuba_render: cannot import mitsuba") {
            bail!(
                "--mitsuba {}: that Python cannot import mitsuba ({}); install it with \
                 `.venv-mitsuba/bin/pip install mitsuba numpy` (or `{} -m pip install mitsuba numpy`), \
                 or leave out --mitsuba",
                self.python.display(),
                f.stderr_tail(1),
                self.python.display()
            );
        }
        let f = f.success()?;
        let stdout = String::from_utf8_lossy(&f.out.stdout);
        let run = report::parse_mitsuba_run(&stdout).with_context(|| format!("`{}`", f.line))?;
        if run.spp != spp || run.size != size {
            bail!(
                "`{}` rendered {}x{} at {} spp, not {}x{} at {spp}",
                f.line,
                run.size.0,
                run.size.1,
                run.spp,
                size.0,
                size.1
            );
        }
        Ok((f.wall_s, run))
    }
}

/// The scene.toml Mitsuba renders: --scene, else the one `scene` (DIR/scene.pbgi) was
/// baked from. Warns when its contents are not what the bake read.
fn mitsuba_scene(ui: &Ui, args: &Args, scene: &SceneArchive) -> anyhow::Result<PathBuf> {
    let record = scene.archive.provenance().input("scene.toml");
    let bake = args.dir.join("scene.pbgi");
    let path = match (&args.scene, record) {
        (Some(p), _) => p.clone(),
        (None, Some(r)) => PathBuf::from(&r.path),
        (None, None) => bail!("{} records no scene.toml: name the scene Mitsuba renders with --scene", bake.display()),
    };
    let bytes = std::fs::read(&path).with_context(|| match args.scene {
        Some(_) => format!("cannot read --scene {}", path.display()),
        None => format!(
            "cannot read {}, the scene {} was baked from (relative to where surfelize ran): name it with --scene",
            path.display(),
            bake.display()
        ),
    })?;
    if let Some(r) = record
        && fingerprint::of_bytes(&bytes).0 != r.fingerprint
    {
        ui.warn(format!(
            "{} is not the scene.toml {} was baked from ({}): Mitsuba renders another scene than gather",
            path.display(),
            bake.display(),
            r.path
        ));
    }
    Ok(path)
}

/// Exports the shot for Mitsuba into OUT/runs/mitsuba-scene and renders it once, untimed, at
/// 1 spp: that checks that the Python imports Mitsuba (before anything else is rendered)
/// and picks the variant.
fn prepare_mitsuba(cx: &Sweep, plan: &Plan, python: &Path, scene: PathBuf) -> anyhow::Result<Mitsuba> {
    // Not runs/mitsuba: beside the script, a folder of that name would be imported as
    // the package by a Python without Mitsuba.
    let dir = cx.runs.join("mitsuba-scene");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let script = cx.runs.join("mitsuba_render.py");
    cli::write_text_atomic(&script, MITSUBA_SCRIPT)?;
    let xml = dir.join(format!("{}.xml", cx.shot));
    let (w, h) = plan.size;
    let export = [
        "--mitsuba".to_owned(),
        scene.display().to_string(),
        "--shots".to_owned(),
        cx.shots.display().to_string(),
        "--shot".to_owned(),
        cx.shot.clone(),
        "-o".to_owned(),
        xml.display().to_string(),
        "--size".to_owned(),
        format!("{w},{h}"),
        "--max-depth".to_owned(),
        cx.args.max_depth.to_string(),
    ];
    let f = run_child(cx.ui, &sibling("pbgi-export")?, &export)?;
    let xml_prefix = format!("{}: ", xml.display());
    let export_warnings: Vec<String> = String::from_utf8_lossy(&f.out.stderr)
        .lines()
        // The mapping's own warnings name the XML; the scene's load warnings are printed
        // to the user already and say nothing about the export.
        .filter_map(|l| l.split_once(": warning: ").and_then(|(_, w)| w.strip_prefix(&xml_prefix)).map(str::to_owned))
        .collect();
    for w in &export_warnings {
        cx.ui.warn(format!("Mitsuba export: {w}"));
    }
    if let Some(n) = cx.args.common.threads {
        // mitsuba_render.py has no thread limit: drjit.set_thread_count(1) (or one CPU)
        // hangs Mitsuba 3.9's EXR writing.
        cx.ui.warn(format!("--threads {n} does not reach Mitsuba, which renders on every core"));
    }
    let mut m = Mitsuba { python: python.to_owned(), script, xml, scene, variant: String::new(), export_warnings };
    let exr = cx.runs.join("mitsuba-check.exr");
    let (wall, run) = m.render(cx.ui, &m.args(&exr, 1, cx.args.seed, None), 1, plan.size)?;
    remove_images(cx.ui, &[exr]);
    cx.ui.info(format!("Mitsuba {} works ({wall:.1} s for the check at 1 spp)", run.variant));
    m.variant = run.variant;
    Ok(m)
}

/// One point of the sweep.
enum Job {
    PathTracer { spp: u32, seed: u64 },
    Mitsuba { spp: u32, seed: u64 },
    Gather { variant: usize, s: f64, r: u32, spp: u32 },
}

struct Tools {
    gather: PathBuf,
    tracer: PathBuf,
    mitsuba: Option<Mitsuba>,
}

/// How a point runs and where its render-only seconds come from.
enum Runner<'a> {
    /// A stage binary; the seconds are a number in the JSON file it wrote.
    Stage { program: &'a Path, json: PathBuf, keys: &'static [&'static str] },
    /// mitsuba_render.py; the seconds are in the JSON line it prints (kept in `json`).
    Mitsuba { mitsuba: &'a Mitsuba, json: PathBuf, spp: u32 },
}

/// Runs one point `--repeat` times (the fastest run's times count; the images of the
/// runs are the same, so the last one's is measured).
fn measure(
    cx: &Sweep,
    plan: &Plan,
    tools: &Tools,
    reference: &Reference,
    job: &Job,
    is_default: &dyn Fn(f64, u32, u32) -> bool,
) -> anyhow::Result<Point> {
    let (runner, args, exr, images) = match *job {
        Job::PathTracer { spp, seed } => {
            let name = format!("path-tracer-spp{spp}");
            let mut a = cx.base();
            a.extend(["--spp".to_owned(), spp.to_string(), "--pass-spp".to_owned(), spp.min(8).to_string()]);
            a.extend(["--max-depth".to_owned(), cx.args.max_depth.to_string(), "--seed".to_owned(), seed.to_string()]);
            a.extend(["-o".to_owned(), cx.runs.display().to_string(), "--name".to_owned(), name.clone()]);
            let exr = cx.runs.join(format!("{name}.exr"));
            let json = cx.runs.join(format!("{name}.json"));
            (Runner::Stage { program: &tools.tracer, json, keys: &["seconds"] }, a, exr.clone(), vec![exr])
        }
        Job::Mitsuba { spp, seed } => {
            let mitsuba = tools.mitsuba.as_ref().context("a Mitsuba point without --mitsuba")?;
            let exr = cx.runs.join(format!("mitsuba-spp{spp}.exr"));
            let a = mitsuba.args(&exr, spp, seed, Some(&mitsuba.variant));
            let json = cx.runs.join(format!("mitsuba-spp{spp}.json"));
            (Runner::Mitsuba { mitsuba, json, spp }, a, exr.clone(), vec![exr])
        }
        Job::Gather { variant, s, r, spp } => {
            let v = &plan.variants[variant];
            let dir = cx.runs.join(format!("{}-s{s}-r{r}-spp{spp}", v.label));
            std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
            let mut a = cx.base();
            a.extend(["--max-solid-angle".to_owned(), s.to_string(), "--resolution".to_owned(), r.to_string()]);
            a.extend(["--spp".to_owned(), spp.to_string(), "-o".to_owned(), dir.display().to_string()]);
            a.extend(v.flags.iter().cloned());
            let exr = dir.join(format!("{}.exr", cx.shot));
            let png = dir.join(format!("{}.png", cx.shot));
            let json = dir.join(format!("{}.stats.json", cx.shot));
            (
                Runner::Stage { program: &tools.gather, json, keys: &["seconds", "render"] },
                a,
                exr.clone(),
                vec![exr, png],
            )
        }
    };
    let (mut wall_s, mut render_s) = (f64::INFINITY, f64::INFINITY);
    let mut mitsuba_variant = String::new();
    for _ in 0..cx.args.repeat.max(1) {
        let (wall, render) = match &runner {
            Runner::Stage { program, json, keys } => {
                let wall = run_child(cx.ui, program, &args)?.wall_s;
                (wall, json_f64(&report::read_json(json)?, json, keys)?)
            }
            Runner::Mitsuba { mitsuba, json, spp } => {
                let (wall, run) = mitsuba.render(cx.ui, &args, *spp, plan.size)?;
                cli::write_text_atomic(json, &format!("{}\n", run.json))?;
                mitsuba_variant = run.variant;
                (wall, run.seconds)
            }
        };
        wall_s = wall_s.min(wall);
        render_s = render_s.min(render);
    }
    let errors = errors_of(&exr, reference)?;
    if !cx.args.keep_images {
        remove_images(cx.ui, &images);
    }
    let baseline = |method: Method, spp: u32, seed: u64| Point {
        method,
        max_solid_angle: None,
        resolution: None,
        spp,
        seed,
        flags: String::new(),
        wall_s,
        render_s,
        errors,
        is_default: false,
    };
    Ok(match *job {
        Job::PathTracer { spp, seed } => baseline(Method::PathTracer, spp, seed),
        Job::Mitsuba { spp, seed } => baseline(Method::Mitsuba { variant: mitsuba_variant }, spp, seed),
        Job::Gather { variant, s, r, spp } => Point {
            method: Method::Pbgi { variant: plan.variants[variant].label.clone() },
            max_solid_angle: Some(s),
            resolution: Some(r),
            spp,
            seed: 1,
            flags: plan.variants[variant].flags.join(" "),
            wall_s,
            render_s,
            errors,
            is_default: is_default(s, r, spp),
        },
    })
}

fn body(args: Args) -> anyhow::Result<()> {
    let ui = Ui::new(STAGE, &args.common)?;
    let shots = ShotsDesc::load(&args.shots)?;
    let shot = match &args.shot {
        Some(name) => shots.select(std::slice::from_ref(name))?.into_iter().next(),
        None => shots.shots.first(),
    }
    .with_context(|| format!("{}: no shot", args.shots.display()))?
    .clone();
    let plan = plan(&args, &shot)?;
    let (gather, tracer) = (sibling("gather")?, sibling("pbgi-reference")?);
    // The scene's own gather settings: the sweep's "default" point.
    let scene_path = args.dir.join("scene.pbgi");
    let scene = SceneArchive::open(&scene_path, &pbgi_formats::OpenOptions::default())?;
    let defaults = scene.gather.params;
    let mitsuba_scene = args.mitsuba.as_ref().map(|_| mitsuba_scene(&ui, &args, &scene)).transpose()?;

    let out = args.out.clone().unwrap_or_else(|| args.dir.join("report"));
    let runs = out.join("runs");
    std::fs::create_dir_all(&runs).with_context(|| format!("cannot create {}", runs.display()))?;
    let shots_path = if plan.size == (shot.width, shot.height) {
        args.shots.clone()
    } else {
        let p = out.join(format!("{}.shots.toml", shot.name));
        cli::write_text_atomic(&p, &shots_toml(&shot, plan.size))?;
        p
    };
    let mut common = vec!["-q".to_owned()];
    if let Some(n) = args.common.threads {
        common.extend(["--threads".to_owned(), n.to_string()]);
    }
    let cx = Sweep { ui: &ui, args: &args, shots: shots_path, shot: shot.name.clone(), runs, common };
    // Mitsuba first: a Python without it fails the report before the reference renders.
    let mitsuba = args
        .mitsuba
        .as_deref()
        .zip(mitsuba_scene)
        .map(|(python, scene)| prepare_mitsuba(&cx, &plan, python, scene))
        .transpose()?;
    let reference = ensure_reference(&cx, &plan, &out)?;
    ui.info(format!("reference: {}", reference.note));

    // The grid, plus the scene's defaults when they are not on it.
    let mut grid: Vec<(usize, f64, u32, u32)> = Vec::new();
    for (vi, _) in plan.variants.iter().enumerate() {
        for &spp in &plan.gather_spp {
            for &r in &plan.resolutions {
                for &s in &plan.solid_angles {
                    grid.push((vi, s, r, spp));
                }
            }
        }
    }
    let is_default = |s: f64, r: u32, spp: u32| {
        s as f32 == defaults.max_solid_angle && r as usize == defaults.resolution && spp == shot.spp
    };
    for vi in 0..plan.variants.len() {
        if !grid.iter().any(|&(v, s, r, spp)| v == vi && is_default(s, r, spp)) {
            grid.push((vi, f64::from(defaults.max_solid_angle), defaults.resolution as u32, shot.spp));
        }
    }
    // The baselines' runs (the path tracer's and Mitsuba's alternating) spread evenly
    // among gather's, so that a change in the machine's load shifts every method alike.
    let pt_jobs: Vec<Job> =
        plan.pt_spp.iter().enumerate().map(|(i, &spp)| Job::PathTracer { spp, seed: args.seed + i as u64 }).collect();
    let mitsuba_jobs: Vec<Job> =
        plan.mitsuba_spp.iter().enumerate().map(|(i, &spp)| Job::Mitsuba { spp, seed: args.seed + i as u64 }).collect();
    let gather_jobs: Vec<Job> = grid.iter().map(|&(variant, s, r, spp)| Job::Gather { variant, s, r, spp }).collect();
    let jobs = report::interleave(report::interleave(pt_jobs, mitsuba_jobs), gather_jobs);
    let (tools, total) = (Tools { gather, tracer, mitsuba }, jobs.len());
    let mut points: Vec<Point> = Vec::new();
    let started = Instant::now();
    for job in &jobs {
        let p = measure(&cx, &plan, &tools, &reference, job, &is_default)?;
        if !ui.quiet {
            eprintln!(
                "{STAGE}: [{}/{total}] {}: {:.2} s wall ({:.2} s render), {} {}",
                points.len() + 1,
                report::settings(&p),
                p.wall_s,
                p.render_s,
                plan.metric.label(),
                report::sig(plan.metric.value(&p.errors), 3)
            );
        }
        points.push(p);
    }

    let analysis = report::analyse(&points, plan.metric);
    let (w, h) = plan.size;
    let mut context = vec![
        format!("Scene `{}`, shot `{}` at {w}x{h}; reference {}.", args.dir.display(), shot.name, reference.note),
        format!(
            "gather: {} (the scene's defaults σ {} sr, R {}). Path tracer: pbgi-reference, max_depth {}, seeds {}+.",
            plan.variants
                .iter()
                .map(|v| if v.flags.is_empty() {
                    v.label.clone()
                } else {
                    format!("{} ({})", v.label, v.flags.join(" "))
                })
                .collect::<Vec<_>>()
                .join(", "),
            report::sig(f64::from(defaults.max_solid_angle), 3),
            defaults.resolution,
            args.max_depth,
            args.seed
        ),
        format!(
            "Times: wall clock of each whole process (load, render, write) on {} threads, fastest of {} run(s); render = the \
             renderer's own render seconds. Errors: beauty layer against the reference.",
            args.common.threads.unwrap_or_else(rayon::current_num_threads),
            args.repeat
        ),
    ];
    if let Some(m) = &tools.mitsuba {
        let filter = filter_name(shot.filter);
        let warnings = match m.export_warnings.as_slice() {
            [] => "it maps exactly".to_owned(),
            w => format!("not exactly: {}", w.join("; ")),
        };
        context.push(format!(
            "Mitsuba 3: {} through scripts/mitsuba_render.py, the scene exported by pbgi-export from {} (path \
             integrator, max_depth {}, {filter} filter; {warnings}), seeds {}+. Its wall clock includes Python start-up, \
             importing Mitsuba and compiling its kernels (Dr.Jit keeps them on disk, so a repeated run may skip that); \
             render = the script's seconds (scene loading, render, EXR writing).{}",
            m.variant,
            m.scene.display(),
            args.max_depth,
            args.seed,
            if args.common.threads.is_some() { " It ignores --threads: it renders on every core." } else { "" }
        ));
    }
    context.push(format!(
        "Equal-error speed-up: {} time to the same error, interpolated log-log between its points (extrapolated \
         along error ∝ t^-½, or t^-1 for relMSE, outside them), over the PBGI time.",
        if tools.mitsuba.is_some() { "each baseline's (the path tracer's, Mitsuba's)" } else { "the path tracer's" }
    ));
    let md = report::markdown(&points, &analysis, &context);
    let title = format!("{} / {}: {} against time ({w}x{h})", args.dir.display(), shot.name, plan.metric.label());
    let svg = report::svg(&points, plan.metric, &title)?;
    let (csv_path, md_path, svg_path) = (out.join("report.csv"), out.join("report.md"), out.join("report.svg"));
    cli::write_text_atomic(&csv_path, &report::csv(&points, &analysis))?;
    cli::write_text_atomic(&md_path, &md)?;
    cli::write_text_atomic(&svg_path, &svg)?;
    if !ui.quiet {
        print!("{md}");
    }
    ui.info(format!(
        "{} points in {:.0} s -> {}, {}, {}",
        points.len(),
        started.elapsed().as_secs_f64(),
        csv_path.display(),
        md_path.display(),
        svg_path.display()
    ));
    Ok(())
}
