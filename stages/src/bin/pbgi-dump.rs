//! `pbgi-dump FILE...`: what is in a pbgi archive. One summary line per file; `-v` adds
//! provenance and a column table with min/max/mean and NaN/Inf counts; `--surfel N` one
//! entity's row; `--json`; `--ply OUT` the cloud as a PLY; `--check` the deep checks.
//! Goes on past a bad file, exits 1 if any failed, and stays quiet on a closed pipe.

use anyhow::{Context, bail};
use clap::Parser;
use pbgi_formats::container::{Archive, ArchiveKind, Scalar};
use pbgi_formats::direct_archive::DirectArchive;
use pbgi_formats::inspect::{self, Summary};
use pbgi_formats::surfels_archive::SurfelsArchive;
use pbgi_formats::tree_archive::TreeArchive;
use pbgi_formats::{OpenOptions, ply};
use pbgi_stages::cli::{self, ReadArgs};
use serde_json::{Value, json};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Inspect pbgi archives (scene, surfels, direct, tree, …).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Archives to inspect.
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Provenance and a per-column statistics table.
    #[arg(short, long)]
    verbose: bool,
    /// Machine-readable output: one JSON array with an object per file.
    #[arg(long)]
    json: bool,
    /// Print every column's value for entity N (surfel, triangle, …).
    #[arg(long, value_name = "N", alias = "entity")]
    surfel: Option<u64>,
    /// Write the surfel cloud as binary PLY: one surfels archive, coloured by reflectance,
    /// or by outgoing direct radiance when its direct archive is given too.
    #[arg(long, value_name = "OUT")]
    ply: Option<PathBuf>,
    /// Show node N of a tree archive.
    #[arg(long, value_name = "N")]
    node: Option<usize>,
    /// Draw the top DEPTH levels of a tree archive as an indented tree.
    #[arg(long, value_name = "DEPTH")]
    tree: Option<u32>,
    /// Deep validation: payload checksum, every float finite, per-kind invariants.
    #[arg(long)]
    check: bool,
    #[command(flatten)]
    read: ReadArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stdout = io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let result = run(&args, &mut out).and_then(|failed| {
        out.flush()?;
        Ok(failed)
    });
    match result {
        Ok(0) => ExitCode::SUCCESS,
        Ok(_) => ExitCode::FAILURE,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pbgi-dump: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.downcast_ref::<io::Error>().is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe))
}

/// Dumps every file; returns how many failed.
fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<usize> {
    let opts = args.read.open_options();
    if let Some(ply_path) = &args.ply {
        write_ply(&args.files, ply_path, &opts)?;
    }
    let mut failed = 0;
    let mut json_items = Vec::new();
    for path in &args.files {
        match dump_one(args, path, &opts, out) {
            Ok(Some(v)) => json_items.push(v),
            Ok(None) => {}
            Err(e) if is_broken_pipe(&e) => return Err(e),
            Err(e) => {
                failed += 1;
                if args.json {
                    json_items.push(json!({ "path": path.display().to_string(), "error": format!("{e:#}") }));
                }
                eprintln!("pbgi-dump: error: {e:#}");
            }
        }
    }
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&Value::Array(json_items))?)?;
    }
    Ok(failed)
}

fn fmt_vec(v: &[f32; 3]) -> String {
    format!("[{:.4}, {:.4}, {:.4}]", v[0], v[1], v[2])
}

fn summary_line(a: &Archive, s: &Summary) -> String {
    let mut parts = vec![format!("{} v{}", a.kind(), a.header().format_version)];
    if let Some((n, noun)) = s.count {
        parts.push(format!("{n} {noun}"));
    }
    if let Some((lo, hi)) = &s.bounds {
        parts.push(format!("bounds {}..{}", fmt_vec(lo), fmt_vec(hi)));
    }
    for (k, v) in &s.facts {
        parts.push(format!("{k} {v}"));
    }
    parts.push(cli::bytes(a.file_len()));
    format!("{}: {}", a.path().display(), parts.join(", "))
}

fn type_name(s: &pbgi_formats::container::SectionEntry) -> String {
    let scalar = s.scalar().map_or("?", Scalar::name);
    if s.components > 1 { format!("{scalar}x{}", s.components) } else { scalar.to_owned() }
}

fn fmt_num(x: f64) -> String {
    if x.is_finite() && x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{x:.0}")
    } else if x.is_nan() {
        "-".into()
    } else if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

fn dump_one(args: &Args, path: &Path, opts: &OpenOptions, out: &mut impl Write) -> anyhow::Result<Option<Value>> {
    let a = Archive::open(path, opts)?;
    let summary = inspect::summarize(&a);
    let problems = if args.check { inspect::check(&a)? } else { Vec::new() };

    if args.json {
        let mut v = json!({
            "path": path.display().to_string(),
            "kind": a.kind().name(),
            "format_version": a.header().format_version,
            "bytes": a.file_len(),
            "fingerprint": a.fingerprint().hex(),
            "creator": a.creator(),
            "creator_version": a.creator_version(),
            "params": a.params(),
            "inputs": a.provenance().inputs.iter().map(|i| json!({
                "role": i.role, "path": i.path,
                "fingerprint": pbgi_formats::Fingerprint(i.fingerprint).hex(),
            })).collect::<Vec<_>>(),
            "count": summary.count.map(|c| c.0),
            "entities": summary.count.map(|c| c.1),
            "bounds": summary.bounds.map(|(lo, hi)| json!({ "min": lo, "max": hi })),
            "facts": summary.facts.iter().map(|(k, v)| (k.clone(), Value::from(v.clone()))).collect::<serde_json::Map<_, _>>(),
        });
        let sections: Vec<Value> = a
            .sections()
            .iter()
            .map(|s| {
                let mut o = json!({
                    "name": s.name(), "type": s.scalar().map_or("?", Scalar::name),
                    "components": s.components, "count": s.count, "bytes": s.len,
                });
                if args.verbose
                    && let Some(stats) = inspect::column_stats(&a, s)
                {
                    o["stats"] = stats
                        .iter()
                        .map(|c| json!({ "min": c.min, "max": c.max, "mean": c.mean, "nan": c.nan, "inf": c.inf }))
                        .collect();
                }
                o
            })
            .collect();
        v["sections"] = Value::Array(sections);
        if let Some(n) = args.surfel {
            v["entity"] = entity_json(&a, n)?;
        }
        if args.check {
            v["problems"] = problems.iter().map(|p| Value::from(p.clone())).collect();
        }
        if !problems.is_empty() {
            bail!("{}: check failed: {}", path.display(), problems.join("; "));
        }
        return Ok(Some(v));
    }

    writeln!(out, "{}", summary_line(&a, &summary))?;
    if args.verbose {
        writeln!(out, "  created by {} {}, fingerprint {}", a.creator(), a.creator_version(), a.fingerprint().hex())?;
        for i in &a.provenance().inputs {
            writeln!(out, "  input {:<10} {} ({})", i.role, i.path, pbgi_formats::Fingerprint(i.fingerprint).short())?;
        }
        for line in a.params().lines() {
            writeln!(out, "  param {line}")?;
        }
        writeln!(
            out,
            "  {:<16} {:<8} {:>10} {:>10}  {:>12} {:>12} {:>12} {:>6} {:>6}",
            "section", "type", "count", "bytes", "min", "max", "mean", "nan", "inf"
        )?;
        for s in a.sections() {
            let head = format!("  {:<16} {:<8} {:>10} {:>10}", s.name(), type_name(s), s.count, s.len);
            match inspect::column_stats(&a, s) {
                Some(stats) => {
                    // Wide records (SH coefficients, BVH nodes) get one line over all components.
                    let stats = if stats.len() > 4 {
                        let n = stats.len() as f64;
                        vec![inspect::ComponentStats {
                            min: stats.iter().map(|c| c.min).fold(f64::INFINITY, f64::min),
                            max: stats.iter().map(|c| c.max).fold(f64::NEG_INFINITY, f64::max),
                            mean: stats.iter().map(|c| c.mean).sum::<f64>() / n,
                            nan: stats.iter().map(|c| c.nan).sum(),
                            inf: stats.iter().map(|c| c.inf).sum(),
                        }]
                    } else {
                        stats
                    };
                    for (k, c) in stats.iter().enumerate() {
                        let lead = if k == 0 {
                            head.clone()
                        } else {
                            format!("  {:<16} {:<8} {:>10} {:>10}", "", format!("[{k}]"), "", "")
                        };
                        writeln!(
                            out,
                            "{lead}  {:>12} {:>12} {:>12} {:>6} {:>6}",
                            fmt_num(c.min),
                            fmt_num(c.max),
                            fmt_num(c.mean),
                            c.nan,
                            c.inf
                        )?;
                    }
                }
                None => writeln!(out, "{head}")?,
            }
        }
    }
    if a.kind() == ArchiveKind::Tree && (args.verbose || args.node.is_some() || args.tree.is_some()) {
        let t = TreeArchive::open(path, opts)?;
        let view = t.view();
        if args.verbose {
            let r = inspect::tree_report(&a, &view);
            writeln!(out, "  bytes per node {:.1}", r.bytes_per_node)?;
            let hist = |h: &[u64]| {
                h.iter()
                    .enumerate()
                    .filter(|(_, n)| **n > 0)
                    .map(|(k, n)| format!("{k}:{n}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            writeln!(out, "  nodes per depth  {}", hist(&r.depth_histogram))?;
            writeln!(out, "  leaves by size   {}", hist(&r.leaf_occupancy))?;
        }
        if let Some(n) = args.node {
            if n >= view.node_count() {
                bail!("{}: node {n} is out of range (the tree has {})", path.display(), view.node_count());
            }
            for (k, v) in inspect::node_rows(&view, n) {
                writeln!(out, "  node {n} {k:<16} {v}")?;
            }
        }
        if let Some(d) = args.tree {
            for line in inspect::tree_outline(&view, d) {
                writeln!(out, "  {line}")?;
            }
        }
    } else if args.node.is_some() || args.tree.is_some() {
        bail!("{}: --node and --tree need a tree archive, this is a {} archive", path.display(), a.kind());
    }
    if let Some(n) = args.surfel {
        let row = entity_rows(&a, n)?;
        for (name, values) in row {
            let vals: Vec<String> = values.iter().map(|v| fmt_num(*v)).collect();
            writeln!(out, "  [{n}] {name:<16} {}", vals.join(" "))?;
        }
    }
    if args.check {
        if problems.is_empty() {
            writeln!(out, "  check: ok")?;
        } else {
            bail!("{}: check failed: {}", path.display(), problems.join("; "));
        }
    }
    Ok(None)
}

/// Values of entity `n` in every column that has one entry per entity.
fn entity_rows(a: &Archive, n: u64) -> anyhow::Result<Vec<(String, Vec<f64>)>> {
    let count = inspect::summarize(a).count.map(|c| c.0);
    let Some(count) = count else {
        bail!("{}: a {} archive has no entities to show", a.path().display(), a.kind());
    };
    if n >= count {
        bail!("{}: entity {n} is out of range (the archive has {count})", a.path().display());
    }
    Ok(a.sections()
        .iter()
        .filter(|s| s.scalar().is_some_and(Scalar::is_column) && s.count == count)
        .filter_map(|s| inspect::element(a, s, n).map(|v| (s.name().to_owned(), v)))
        .collect())
}

fn entity_json(a: &Archive, n: u64) -> anyhow::Result<Value> {
    Ok(entity_rows(a, n)?.into_iter().map(|(k, v)| (k, json!(v))).collect::<serde_json::Map<_, _>>().into())
}

/// Writes the cloud of the one surfels archive among `files` as PLY, coloured by its
/// reflectance, or by outgoing direct radiance when a direct archive is given too.
fn write_ply(files: &[PathBuf], ply_path: &Path, opts: &OpenOptions) -> anyhow::Result<()> {
    let usage = "--ply takes one surfels archive, and optionally its direct archive to colour by radiance";
    let archives = files.iter().map(|f| Archive::open(f, opts)).collect::<Result<Vec<_>, _>>()?;
    let (mut surfels, mut direct) = (None, None);
    for a in archives {
        match a.kind() {
            ArchiveKind::Surfels if surfels.is_none() => surfels = Some(SurfelsArchive::open_archive(a)?),
            ArchiveKind::Direct if direct.is_none() => direct = Some(DirectArchive::open(a.path(), opts)?),
            _ => bail!("{}: {usage}", a.path().display()),
        }
    }
    let Some(s) = surfels else {
        let named = files.first().map_or_else(String::new, |f| format!("{}: ", f.display()));
        bail!("{named}{usage}");
    };
    let v = s.surfels();
    let colours: Vec<glam::Vec3> = match &direct {
        Some(d) => {
            if d.info.count != s.info.count {
                bail!(
                    "{}: baked for {} surfels, not the {} given",
                    d.archive.path().display(),
                    d.info.count,
                    s.info.count
                );
            }
            let dv = d.view();
            let radiance: Vec<glam::Vec3> = match dv.emission {
                Some(e) => dv.radiance.iter().zip(e).map(|(r, e)| *r + *e).collect(),
                None => dv.radiance.to_vec(),
            };
            tone_map(&radiance)
        }
        None => v.reflectance.to_vec(),
    };
    let tmp = ply_path.with_extension("ply.tmp");
    let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let mut w = BufWriter::new(file);
    ply::write_points(&mut w, v.position, v.normal, &colours, v.radius)
        .and_then(|_| w.flush())
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    drop(w);
    std::fs::rename(&tmp, ply_path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), ply_path.display()))?;
    Ok(())
}

/// Radiance to displayable [0,1]: exposure putting the mean luminance at 0.18, then
/// Reinhard's x/(1+x) per channel.
fn tone_map(radiance: &[glam::Vec3]) -> Vec<glam::Vec3> {
    let lum = |c: &glam::Vec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
    let mean = radiance.iter().map(|c| f64::from(lum(c))).sum::<f64>() / radiance.len().max(1) as f64;
    let exposure = if mean > 0.0 { (0.18 / mean) as f32 } else { 1.0 };
    radiance
        .iter()
        .map(|c| {
            let x = *c * exposure;
            x / (glam::Vec3::ONE + x)
        })
        .collect()
}
