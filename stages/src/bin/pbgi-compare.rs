//! `pbgi-compare A.exr B.exr`: the error of A against reference B, per layer: RMSE,
//! relMSE, mean relative error, maximum absolute error, PSNR (see `pbgi::metrics`).
//! `--heatmap OUT.png` shows where they differ; `--max-error X` exits 1 when the mean
//! relative error of the compared layers exceeds X (for tests and CI).

use anyhow::bail;
use clap::Parser;
use pbgi::metrics::{self, ErrorMetrics};
use pbgi_formats::image_io::{self, ChannelImage};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Compare two EXR images (A against the reference B).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The image to assess.
    test: PathBuf,
    /// The reference.
    reference: PathBuf,
    /// Layers to compare (repeatable) [default: every RGB layer both images have].
    #[arg(long = "layer", value_name = "NAME")]
    layers: Vec<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Write a heat map of the signed relative error of a layer: red where A is brighter,
    /// blue where it is darker, full at ±10 %.
    #[arg(long, value_name = "OUT.png")]
    heatmap: Option<PathBuf>,
    /// Layer of the heat map [default: beauty, else the first compared].
    #[arg(long, value_name = "NAME")]
    heatmap_layer: Option<String>,
    /// Exit 1 if any compared layer's mean relative error exceeds this (e.g. 0.02).
    #[arg(long, value_name = "X", value_parser = |s: &str| pbgi_stages::cli::f64_in(s, 0.0, 1e6))]
    max_error: Option<f64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("pbgi-compare: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// RGB layers present in an image ("" is the bare R, G, B).
fn rgb_layers(img: &ChannelImage) -> Vec<String> {
    let mut out: Vec<String> = img
        .layers()
        .into_iter()
        .filter(|l| {
            let name = |c: &str| if l.is_empty() { c.to_owned() } else { format!("{l}.{c}") };
            ["R", "G", "B"].iter().all(|c| img.channel(&name(c)).is_some())
        })
        .collect();
    if img.channel("R").is_some()
        && img.channel("G").is_some()
        && img.channel("B").is_some()
        && !out.contains(&String::new())
    {
        out.push(String::new());
    }
    out
}

fn run(args: &Args) -> anyhow::Result<bool> {
    let a = image_io::read_exr(&args.test)?;
    let b = image_io::read_exr(&args.reference)?;
    if (a.width, a.height) != (b.width, b.height) {
        bail!(
            "{} is {}x{} but {} is {}x{}",
            args.test.display(),
            a.width,
            a.height,
            args.reference.display(),
            b.width,
            b.height
        );
    }
    let layers = if args.layers.is_empty() {
        let theirs = rgb_layers(&b);
        let mut both: Vec<String> = rgb_layers(&a).into_iter().filter(|l| theirs.contains(l)).collect();
        // The bare RGB duplicates `beauty` in pbgi's files: compare it only alone.
        if both.iter().any(|l| l == "beauty") {
            both.retain(|l| !l.is_empty());
        }
        if both.is_empty() {
            bail!("{} and {} share no RGB layer", args.test.display(), args.reference.display());
        }
        both
    } else {
        args.layers.clone()
    };
    let mut results: Vec<(String, ErrorMetrics)> = Vec::new();
    for l in &layers {
        let m = metrics::compare(&a.rgb(&args.test, l)?, &b.rgb(&args.reference, l)?);
        results.push((if l.is_empty() { "rgb".into() } else { l.clone() }, m));
    }
    if let Some(path) = &args.heatmap {
        let layer = args
            .heatmap_layer
            .clone()
            .unwrap_or_else(|| if layers.iter().any(|l| l == "beauty") { "beauty".into() } else { layers[0].clone() });
        write_heatmap(path, &a, &b, &args.test, &args.reference, &layer)?;
    }
    let ok = args.max_error.is_none_or(|x| results.iter().all(|(_, m)| m.mean_relative <= x));
    if args.json {
        let v: Vec<_> = results
            .iter()
            .map(|(l, m)| {
                json!({ "layer": l, "rmse": m.rmse, "relmse": m.relmse, "mean_relative": m.mean_relative,
                                  "max_abs": m.max_abs, "psnr": m.psnr, "mean_ratio": m.mean_ratio,
                                  "non_finite": m.non_finite, "pixels": m.pixels })
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({ "test": args.test, "reference": args.reference, "layers": v, "pass": ok })
            )?
        );
    } else {
        println!(
            "{:<10} {:>10} {:>10} {:>10} {:>10} {:>8} {:>10}",
            "layer", "RMSE", "relMSE", "mean rel", "max abs", "PSNR", "mean ratio"
        );
        for (l, m) in &results {
            println!(
                "{:<10} {:>10.5} {:>10.5} {:>9.2}% {:>10.4} {:>8.2} {:>10.4}",
                l,
                m.rmse,
                m.relmse,
                100.0 * m.mean_relative,
                m.max_abs,
                m.psnr,
                m.mean_ratio
            );
            if m.non_finite > 0 {
                println!("{:<10} {} non-finite pixels excluded", "", m.non_finite);
            }
        }
        if let Some(x) = args.max_error {
            println!("{}: mean relative error limit {:.2}%", if ok { "pass" } else { "FAIL" }, 100.0 * x);
        }
    }
    Ok(ok)
}

fn write_heatmap(
    path: &Path,
    a: &ChannelImage,
    b: &ChannelImage,
    pa: &Path,
    pb: &Path,
    layer: &str,
) -> anyhow::Result<()> {
    let (x, y) = (a.rgb(pa, layer)?, b.rgb(pb, layer)?);
    let heat: Vec<glam::Vec3> = x
        .iter()
        .zip(&y)
        .map(|(p, q)| {
            let lum = |c: glam::Vec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
            let rel = (lum(*p) - lum(*q)) / (lum(*q).abs() + metrics::EPSILON as f32);
            let t = (rel / 0.1).clamp(-1.0, 1.0);
            if t >= 0.0 { glam::Vec3::new(t, 0.0, 0.0) } else { glam::Vec3::new(0.0, 0.0, -t) }
        })
        .collect();
    image_io::write_png(path, a.width, a.height, &heat, 1.0)?;
    Ok(())
}
