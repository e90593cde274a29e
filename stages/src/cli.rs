//! Plumbing every stage shares: `-q`/`-v`/`--threads`, warnings and summaries on the
//! right stream, progress bars on stderr, and one error line with a non-zero exit.

use indicatif::{ProgressBar, ProgressStyle};
use std::process::ExitCode;
use std::time::Instant;

/// Flags every stage accepts.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Print nothing but errors (no progress, warnings or summary).
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// Print more detail (repeat for more).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Worker threads (default: all cores, or RAYON_NUM_THREADS). Results do not
    /// depend on it.
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
}

/// Flags of the stages that read archives.
#[derive(clap::Args, Debug, Clone)]
pub struct ReadArgs {
    /// Skip the payload checksums of the inputs (faster on huge files; structure is
    /// still validated).
    #[arg(long)]
    pub no_checksum: bool,
}

impl ReadArgs {
    pub fn open_options(&self) -> pbgi_formats::OpenOptions {
        pbgi_formats::OpenOptions { verify_checksum: !self.no_checksum }
    }
}

/// Output policy of one stage run.
pub struct Ui {
    pub stage: &'static str,
    pub quiet: bool,
    pub verbose: u8,
    started: Instant,
}

impl Ui {
    /// Applies the common flags (thread pool) and starts the stage clock.
    pub fn new(stage: &'static str, args: &CommonArgs) -> anyhow::Result<Self> {
        if let Some(n) = args.threads {
            anyhow::ensure!(n >= 1, "--threads must be at least 1");
            rayon::ThreadPoolBuilder::new().num_threads(n).build_global()?;
        }
        Ok(Ui { stage, quiet: args.quiet, verbose: args.verbose, started: Instant::now() })
    }

    pub fn warn(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            eprintln!("{}: warning: {}", self.stage, msg.as_ref());
        }
    }

    /// Detail shown with `-v`.
    pub fn info(&self, msg: impl AsRef<str>) {
        if self.verbose > 0 && !self.quiet {
            eprintln!("{}: {}", self.stage, msg.as_ref());
        }
    }

    /// The stage's one-line summary, on stdout.
    pub fn summary(&self, msg: impl AsRef<str>) {
        if !self.quiet {
            println!("{}: {}", self.stage, msg.as_ref());
        }
    }

    pub fn elapsed_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// A progress reporter (hidden when quiet or when stderr is not a terminal).
    pub fn progress(&self) -> Bar {
        let bar = if self.quiet { ProgressBar::hidden() } else { ProgressBar::new(0) };
        bar.set_style(
            ProgressStyle::with_template("{prefix} {msg:>10} [{bar:32}] {percent:>3}% {elapsed_precise} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(self.stage);
        Bar { bar }
    }
}

/// A progress bar that the algorithms drive through [`pbgi::progress::Progress`].
pub struct Bar {
    bar: ProgressBar,
}

impl pbgi::progress::Progress for Bar {
    fn phase(&self, name: &str, total: u64) {
        self.bar.set_message(name.to_owned());
        self.bar.set_length(total);
        self.bar.set_position(0);
    }

    fn advance(&self, units: u64) {
        self.bar.inc(units);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

/// Runs a stage body; an error becomes one line `STAGE: error: …` on stderr and exit 1.
pub fn run(stage: &str, body: impl FnOnce() -> anyhow::Result<()>) -> ExitCode {
    match body() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{stage}: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Human-readable byte count.
pub fn bytes(n: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 { format!("{n} B") } else { format!("{v:.1} {}", UNITS[u]) }
}

/// Parses a finite number within `[lo, hi]` (for clap's `value_parser`), naming the range
/// when it is not.
pub fn f32_in(s: &str, lo: f32, hi: f32) -> Result<f32, String> {
    number_in(s, lo, hi)
}

/// [`f32_in`] for an `f64` argument (times, error limits).
pub fn f64_in(s: &str, lo: f64, hi: f64) -> Result<f64, String> {
    number_in(s, lo, hi)
}

/// A number parsed from `s` within `[lo, hi]`; NaN is in no range, and infinities are
/// outside any finite one.
fn number_in<T>(s: &str, lo: T, hi: T) -> Result<T, String>
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy,
{
    let v: T = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (lo..=hi).contains(&v) { Ok(v) } else { Err(format!("{v} is outside [{lo}, {hi}]")) }
}

/// Parses a `--size W,H` image size (1 to 16384 pixels each way).
pub fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let p = || -> Option<(u32, u32)> {
        let (a, b) = s.split_once(',')?;
        let (w, h) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
        (w > 0 && h > 0 && w <= 16384 && h <= 16384).then_some((w, h))
    };
    p().ok_or_else(|| anyhow::anyhow!("--size {s:?}: expected W,H in pixels, e.g. 256,256"))
}

/// Writes `text` to `path` through a hidden temporary file in the same folder and a
/// rename, so a reader never sees half of it; the temporary is removed on failure.
pub fn write_text_atomic(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("cannot write {}: {e}", path.display())
    })
}

/// The path length gather computes, in Mitsuba's `max_depth` segments: direct light
/// plus one indirect bounce. The default of every tool that renders a reference for it.
pub const GATHER_MAX_DEPTH: i32 = 3;

/// A `--max-depth` (Mitsuba's meaning: at least 1, or −1 for unlimited) as the path
/// tracer takes it: `None` for unlimited.
pub fn max_depth(depth: i32) -> anyhow::Result<Option<u32>> {
    if depth == 0 || depth < -1 {
        anyhow::bail!("--max-depth {depth} must be at least 1, or -1 for unlimited");
    }
    Ok((depth > 0).then_some(depth as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        write_text_atomic(&p, "one").unwrap();
        write_text_atomic(&p, "two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        assert!(write_text_atomic(&dir.path().join("missing/a.csv"), "x").is_err());
    }

    #[test]
    fn max_depth_takes_mitsuba_meaning() {
        assert_eq!(max_depth(3).unwrap(), Some(3));
        assert_eq!(max_depth(-1).unwrap(), None);
        for bad in [0, -2] {
            assert!(max_depth(bad).unwrap_err().to_string().contains("must be at least 1, or -1"));
        }
    }
}
