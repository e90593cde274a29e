//! Mitsuba 3 cross-check: `pbgi-export --mitsuba` of the default Cornell box, rendered
//! by Mitsuba and by `pbgi-reference` (max_depth 3), must agree within the noise of the
//! two renders. This pins pbgi's conventions (units, linear RGB, light radiance, camera
//! axes and field of view) to an independent renderer.
//!
//! Mitsuba comes from a Python: `PBGI_MITSUBA_PYTHON` (then it must work: the test fails
//! otherwise), else `.venv-mitsuba/bin/python` at the repository root (made by .ci/run);
//! without either the render comparison prints "skipped: ..." and passes.
//!
//! The noise scale comes from the renders themselves: each renderer renders twice with
//! different seeds; the variance of the difference of the two images, pixel by pixel,
//! gives the variance of any mean over pixels (pixels are independent in both).
//!
//! `pbgi-report --mitsuba`: a small sweep with Mitsuba as a second baseline (skipped like
//! the cross-check), and the clean failure of a Python without Mitsuba (always run).

mod common;

use common::{root, run};
use pbgi_formats::image_io::{self, ChannelImage};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Image size: not square, so that the axis of the field of view matters.
const W: usize = 64;
const H: usize = 48;
const SPP: u32 = 1024;
/// Block side for the spatial comparison (W / BLOCK × H / BLOCK blocks).
const BLOCK: usize = 8;

/// The Python to run Mitsuba with, or why there is none. `Err(true)` when the one named
/// by PBGI_MITSUBA_PYTHON does not work (a failure, not a skip).
fn mitsuba_python() -> Result<PathBuf, (bool, String)> {
    let (python, required) = match std::env::var_os("PBGI_MITSUBA_PYTHON") {
        Some(p) if !p.is_empty() => (PathBuf::from(p), true),
        _ => (root().join(".venv-mitsuba/bin/python"), false),
    };
    if !required && !python.exists() {
        return Err((false, format!("no {} and PBGI_MITSUBA_PYTHON is not set", python.display())));
    }
    match Command::new(&python).args(["-c", "import mitsuba"]).output() {
        Ok(o) if o.status.success() => Ok(python),
        Ok(o) => Err((
            required,
            format!("{} cannot import mitsuba: {}", python.display(), String::from_utf8_lossy(&o.stderr).trim()),
        )),
        Err(e) => Err((required, format!("cannot run {}: {e}", python.display()))),
    }
}

fn scene() -> PathBuf {
    root().join("scenes/cornell-box/scene.toml")
}

fn shots() -> PathBuf {
    root().join("scenes/cornell-box/shots.toml")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn export(dir: &Path, xml: &Path) -> common::Run {
    let (scene, shots) = (scene(), shots());
    let size = format!("{W},{H}");
    let spp = SPP.to_string();
    let args =
        ["--mitsuba", s(&scene), "--shots", s(&shots), "--shot", "front", "-o", s(xml), "--spp", &spp, "--size", &size];
    run("pbgi-export", &args, dir)
}

#[test]
fn export_writes_the_cornell_box() {
    let d = tempfile::tempdir().unwrap();
    let xml = d.path().join("cb.xml");
    let r = export(d.path(), &xml);
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(!r.stderr.contains("warning"), "the Cornell box maps exactly: {}", r.stderr);
    let text = std::fs::read_to_string(&xml).unwrap();
    assert!(text.contains("<string name=\"fov_axis\" value=\"y\"/>") && text.contains("<rfilter type=\"box\"/>"));
    assert!(text.contains("<rgb name=\"radiance\" value=\"18.387, 13.9873, 6.75357\"/>"));
    let meshes = common::files_under(&d.path().join("cb-meshes"));
    let names: Vec<String> = meshes.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["00-white.ply", "01-red.ply", "02-green.ply", "03-light.ply"]);
    assert!(!common::files_under(d.path()).iter().any(|p| p.to_string_lossy().ends_with(".tmp")));
}

#[test]
fn export_errors_name_the_file() {
    let (scene, shots) = (scene(), shots());
    let d = tempfile::tempdir().unwrap();
    let xml = d.path().join("x.xml");
    let r =
        run("pbgi-export", &["--mitsuba", s(&scene), "--shots", s(&shots), "--shot", "nope", "-o", s(&xml)], d.path());
    common::assert_clean_failure(&r, "shots.toml", "no shot named `nope`");
    let r = run("pbgi-export", &["--mitsuba", s(&scene), "--shots", s(&shots), "-o", s(&xml)], d.path());
    common::assert_clean_failure(&r, "shots.toml", "choose a shot with --shot");
    let missing = d.path().join("missing.toml");
    let r = run(
        "pbgi-export",
        &["--mitsuba", s(&missing), "--shots", s(&shots), "--shot", "front", "-o", s(&xml)],
        d.path(),
    );
    common::assert_clean_failure(&r, "missing.toml", "missing.toml");
    assert!(!xml.exists());
}

/// R, G, B planes of an EXR's bare layer, as f64.
fn rgb(path: &Path) -> [Vec<f64>; 3] {
    let img = image_io::read_exr(path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((img.width, img.height), (W, H), "{}", path.display());
    ["R", "G", "B"].map(|c| {
        img.channel(c)
            .unwrap_or_else(|| panic!("{}: no channel {c}", path.display()))
            .iter()
            .map(|&v| v as f64)
            .collect()
    })
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn variance(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64
}

fn diff(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn avg(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| 0.5 * (x + y)).collect()
}

/// The pixels of block (bx, by).
fn block(v: &[f64], bx: usize, by: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(BLOCK * BLOCK);
    for y in by * BLOCK..(by + 1) * BLOCK {
        out.extend_from_slice(&v[y * W + bx * BLOCK..y * W + (bx + 1) * BLOCK]);
    }
    out
}

/// The image of block means.
fn block_image(planes: &[Vec<f64>; 3], path: &Path) {
    let (bw, bh) = (W / BLOCK, H / BLOCK);
    let channels = ["R", "G", "B"]
        .iter()
        .zip(planes)
        .map(|(c, p)| {
            let v = (0..bw * bh).map(|i| mean(&block(p, i % bw, i / bw)) as f32).collect();
            ((*c).to_owned(), v)
        })
        .collect();
    image_io::write_exr(path, &ChannelImage { width: bw, height: bh, channels }).unwrap();
}

fn mean_relative(a: &Path, b: &Path, cwd: &Path) -> f64 {
    let r = run("pbgi-compare", &[s(a), s(b), "--json"], cwd);
    assert_eq!(r.status, 0, "{}", r.stderr);
    let j: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    j["layers"][0]["mean_relative"].as_f64().unwrap()
}

/// The Python to run Mitsuba with; None (after printing "skipped: `what`: ...") when
/// there is none. Panics when the one PBGI_MITSUBA_PYTHON names does not work.
fn mitsuba_or_skip(what: &str) -> Option<PathBuf> {
    match mitsuba_python() {
        Ok(p) => Some(p),
        Err((true, why)) => panic!("PBGI_MITSUBA_PYTHON is set but unusable: {why}"),
        Err((false, why)) => {
            // Straight to stderr: the test harness would swallow println! of a passing test.
            let _ = writeln!(std::io::stderr(), "skipped: {what}: {why} (.ci/run installs it)");
            None
        }
    }
}

#[test]
fn mitsuba_agrees_with_pbgi_reference_on_the_cornell_box() {
    let Some(python) = mitsuba_or_skip("Mitsuba 3 cross-check") else {
        return;
    };
    let (scene, shots) = (scene(), shots());
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let r = run("surfelize", &[s(&scene), "-o", s(dir), "--count", "1000", "-q"], dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    let xml = dir.join("cb.xml");
    let r = export(dir, &xml);
    assert_eq!(r.status, 0, "{}", r.stderr);

    let script = root().join("scripts/mitsuba_render.py");
    let mut variant = String::new();
    let mut timing = Vec::new();
    for seed in ["1", "2"] {
        let out = dir.join(format!("mitsuba{seed}.exr"));
        let started = std::time::Instant::now();
        let o = Command::new(&python)
            .args([s(&script), s(&xml), s(&out), "--spp", &SPP.to_string(), "--seed", seed])
            .output()
            .expect("python runs");
        assert!(o.status.success(), "mitsuba_render.py failed: {}", String::from_utf8_lossy(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON line");
        variant = j["variant"].as_str().unwrap_or("?").to_owned();
        timing.push(format!("mitsuba {:.1} s", started.elapsed().as_secs_f64()));

        let started = std::time::Instant::now();
        let size = format!("{W},{H}");
        let spp = SPP.to_string();
        let name = format!("pbgi{seed}");
        let args = [
            s(dir),
            "--shots",
            s(&shots),
            "--shot",
            "front",
            "--spp",
            &spp,
            "--max-depth",
            "3",
            "--size",
            &size,
            "--seed",
            seed,
            "-o",
            s(dir),
            "--name",
            &name,
            "-q",
        ];
        let r = run("pbgi-reference", &args, dir);
        assert_eq!(r.status, 0, "{}", r.stderr);
        timing.push(format!("pbgi-reference {:.1} s", started.elapsed().as_secs_f64()));
    }
    let (m1, m2) = (rgb(&dir.join("mitsuba1.exr")), rgb(&dir.join("mitsuba2.exr")));
    let (p1, p2) = (rgb(&dir.join("pbgi1.exr")), rgb(&dir.join("pbgi2.exr")));
    let m: [Vec<f64>; 3] = std::array::from_fn(|c| avg(&m1[c], &m2[c]));
    let p: [Vec<f64>; 3] = std::array::from_fn(|c| avg(&p1[c], &p2[c]));
    let pixels = (W * H) as f64;
    let mut report = vec![format!("Mitsuba {variant} vs pbgi-reference, {W}x{H}, 2 x {SPP} spp each, max_depth 3")];

    // 1. Image means per channel. Var(mean of one image) = Var(A1 − A2)/(2N); the mean of
    //    two seeds halves it; the difference of the two renderers adds both.
    for c in 0..3 {
        let sigma = ((variance(&diff(&m1[c], &m2[c])) + variance(&diff(&p1[c], &p2[c]))) / (4.0 * pixels)).sqrt();
        let (pm, mm) = (mean(&p[c]), mean(&m[c]));
        let z = (pm - mm) / sigma;
        report.push(format!(
            "  {}: pbgi {pm:.5} mitsuba {mm:.5} ratio {:.5} (noise ±{:.5}, z {z:+.2})",
            ["R", "G", "B"][c],
            pm / mm,
            sigma / mm
        ));
        assert!(z.abs() < 4.0, "channel {c}: means differ by {z:.1} σ\n{}", report.join("\n"));
    }

    // 2. Blocks: every block mean within its own noise; χ² per degree of freedom near 1.
    //    Blocks without noise (background both renderers leave black) must agree exactly.
    let bw = W / BLOCK;
    let (mut chi2, mut zmax, mut dof) = (0.0, 0.0f64, 0);
    for c in 0..3 {
        for b in 0..bw * (H / BLOCK) {
            let (bx, by) = (b % bw, b / bw);
            let noise = (variance(&diff(&block(&m1[c], bx, by), &block(&m2[c], bx, by)))
                + variance(&diff(&block(&p1[c], bx, by), &block(&p2[c], bx, by))))
                / (4.0 * (BLOCK * BLOCK) as f64);
            let d = mean(&block(&p[c], bx, by)) - mean(&block(&m[c], bx, by));
            if noise <= 1e-20 {
                assert!(d.abs() <= 1e-6, "block ({bx}, {by}) channel {c}: noiseless yet {d} apart");
                continue;
            }
            let z = d / noise.sqrt();
            chi2 += z * z;
            zmax = zmax.max(z.abs());
            dof += 1;
        }
    }
    assert!(dof > 0, "no block has any light");
    let chi2 = chi2 / dof as f64;
    report.push(format!("  {BLOCK}x{BLOCK}-pixel blocks: chi2/dof {chi2:.3} over {dof}, max |z| {zmax:.2}"));

    // 3. pbgi-compare on the block images: the error between the renderers against the
    //    error between two seeds of each (the noise alone).
    let img = |name: &str, planes: &[Vec<f64>; 3]| {
        let path = dir.join(format!("{name}.blocks.exr"));
        block_image(planes, &path);
        path
    };
    let (bm, bp) = (img("mitsuba", &m), img("pbgi", &p));
    let (bm1, bm2, bp1, bp2) = (img("mitsuba1", &m1), img("mitsuba2", &m2), img("pbgi1", &p1), img("pbgi2", &p2));
    let between = mean_relative(&bp, &bm, dir);
    // Seed-to-seed error is √2 σ of one image; the two-seed means have σ/√2 each.
    let noise = 0.5 * (mean_relative(&bp1, &bp2, dir).powi(2) + mean_relative(&bm1, &bm2, dir).powi(2)).sqrt();
    report.push(format!(
        "  pbgi-compare on the blocks: mean relative error {:.3}% (noise alone {:.3}%, ratio {:.2})",
        100.0 * between,
        100.0 * noise,
        between / noise
    ));
    report.push(format!("  times: {}", timing.join(", ")));
    let _ = writeln!(std::io::stderr(), "{}", report.join("\n"));
    assert!(chi2 < 1.5 && zmax < 5.0, "blocks differ beyond noise\n{}", report.join("\n"));
    assert!(between < 1.5 * noise, "the renderers differ beyond noise\n{}", report.join("\n"));
}

/// A bake of the Cornell box with few surfels in `dir` (pbgi-report reads DIR/scene.pbgi
/// and the scene.toml it records).
fn small_bake(dir: &Path) {
    common::bake_with(dir, s(&scene()), s(dir), &["--count", "1000"]);
}

/// The quickest sweep: 32x32, a 16-spp reference, one gather setting (plus the scene's
/// defaults), the path tracer and Mitsuba at 1 and 4 spp.
fn report_args<'a>(dir: &'a str, shots: &'a str, python: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        dir,
        "--shots",
        shots,
        "--shot",
        "front",
        "--size",
        "32,32",
        "--ref-spp",
        "16",
        "--max-solid-angle",
        "0.4",
        "--resolution",
        "8",
        "--pt-spp",
        "1,4",
        "--mitsuba",
        python,
        "--mitsuba-spp",
        "1,4",
        "-o",
        out,
        "-q",
    ]
}

#[cfg(unix)]
#[test]
fn report_fails_cleanly_without_mitsuba() {
    use std::os::unix::fs::PermissionsExt as _;
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    small_bake(dir);
    // A "Python" that cannot import Mitsuba: mitsuba_render.py's exit status 2.
    let python = dir.join("python-without-mitsuba");
    common::write(
        dir,
        "python-without-mitsuba",
        "#!/bin/sh\necho \"mitsuba_render: cannot import mitsuba: No module named 'mitsuba'\" >&2\nexit 2\n",
    );
    std::fs::set_permissions(&python, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.join("report");
    std::fs::create_dir_all(&out).unwrap();
    common::write(&out, "report.md", "the previous report\n");
    let shots = shots();
    let r = run("pbgi-report", &report_args(s(dir), s(&shots), s(&python), s(&out)), dir);
    common::assert_clean_failure(&r, s(&python), "cannot import mitsuba");
    assert!(r.stderr.contains(".venv-mitsuba/bin/pip install mitsuba numpy"), "{}", r.stderr);
    // Before anything was rendered (no reference), and the previous report is kept.
    assert_eq!(std::fs::read_to_string(out.join("report.md")).unwrap(), "the previous report\n");
    let left: Vec<PathBuf> = common::files_under(&out)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "exr" || e == "csv" || e == "svg"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// One CSV as header → column, rows (the report's fields hold no commas here).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines().map(|l| l.split(',').map(str::to_owned).collect::<Vec<_>>());
    let header = lines.next().expect("a header");
    (header, lines.collect())
}

#[test]
fn report_times_mitsuba_as_a_second_baseline() {
    let Some(python) = mitsuba_or_skip("pbgi-report --mitsuba") else {
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    small_bake(dir);
    let (out, shots) = (dir.join("report"), shots());
    let r = run("pbgi-report", &report_args(s(dir), s(&shots), s(&python), s(&out)), dir);
    assert_eq!(r.status, 0, "{}", r.stderr);

    let (header, rows) = read_csv(&out.join("report.csv"));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"));
    let num = |row: &[String], name: &str| -> f64 {
        row[col(name)].parse().unwrap_or_else(|_| panic!("{name} = {:?}", row[col(name)]))
    };
    let mitsuba: Vec<&Vec<String>> = rows.iter().filter(|r| r[col("method")] == "mitsuba").collect();
    let spp: Vec<&str> = mitsuba.iter().map(|r| r[col("spp")].as_str()).collect();
    assert_eq!(spp, ["1", "4"]);
    for row in &mitsuba {
        let variant = &row[col("variant")];
        assert!(variant.ends_with("_rgb"), "variant {variant}");
        // The process's wall clock holds the script's own seconds and Python's start.
        let (wall, render) = (num(row, "wall_s"), num(row, "render_s"));
        assert!(render > 0.0 && wall > render, "wall {wall} s, render {render} s");
        let e = num(row, "mean_relative");
        assert!(e > 0.01 && e < 2.0, "mean relative error {e}");
        assert!(row[col("speedup_wall_over_mitsuba")].is_empty());
    }
    // More samples, less error (4× the samples: about half the error).
    assert!(num(mitsuba[1], "mean_relative") < 0.8 * num(mitsuba[0], "mean_relative"));
    let pbgi: Vec<&Vec<String>> = rows.iter().filter(|r| r[col("method")] == "pbgi").collect();
    assert_eq!(pbgi.len(), 2);
    for row in &pbgi {
        assert!(num(row, "speedup_wall_over_mitsuba") > 0.0 && num(row, "speedup_render_over_mitsuba") > 0.0);
        assert!(num(row, "speedup_wall") > 0.0);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| mitsuba (")).count(), 2, "{md}");
    assert!(md.contains("Equal-error speed-up of PBGI over Mitsuba 3 (") && md.contains("Python start-up"), "{md}");
    let svg = std::fs::read_to_string(out.join("report.svg")).unwrap();
    assert!(svg.contains("Mitsuba ") && svg.contains("path tracer (spp sweep)"));
    // The images are gone (no --keep-images), the script's JSON lines are kept.
    let runs = out.join("runs");
    assert!(!runs.join("mitsuba-spp4.exr").exists() && runs.join("mitsuba-spp4.json").is_file());
}
