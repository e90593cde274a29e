//! The pipeline end to end on the default scene and scratch scenes: outputs, the dump
//! tool, and determinism across thread counts.

mod common;
use common::*;
use std::io::Read;
use std::process::{Command, Stdio};

/// Surfelizes the Cornell box into `dir/out` (relative, so provenance paths match) with
/// `count` surfels asked for; returns how
/// many it got (a few percent fewer: none under the boxes, which stand on the floor).
fn surfelize_cornell(dir: &std::path::Path, threads: &str, count: &str) -> usize {
    let scene = root().join("scenes/cornell-box/scene.toml");
    let r =
        run("surfelize", &[scene.to_str().unwrap(), "-o", "out", "--threads", threads, "--count", count, "-q"], dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stdout.is_empty() && r.stderr.is_empty(), "-q printed: {} {}", r.stdout, r.stderr);
    let s = pbgi_formats::surfels_archive::SurfelsArchive::open(&dir.join("out/surfels.pbgi"), &Default::default())
        .unwrap();
    let n = s.surfels().position.len();
    let asked: f64 = count.parse().unwrap();
    assert!(n as f64 <= asked && n as f64 > 0.95 * asked, "{n} surfels for {count} asked");
    n
}

#[test]
fn same_bytes_whatever_the_thread_count() {
    let d = tempfile::tempdir().unwrap();
    let e = tempfile::tempdir().unwrap();
    surfelize_cornell(d.path(), "1", "20000");
    surfelize_cornell(e.path(), "2", "20000");
    for f in ["scene.pbgi", "surfels.pbgi"] {
        let a = std::fs::read(d.path().join("out").join(f)).unwrap();
        let b = std::fs::read(e.path().join("out").join(f)).unwrap();
        assert!(a == b, "{f} differs between 1 and 2 threads");
    }
}

#[test]
fn dump_shows_summary_table_entity_json_ply_and_check() {
    let d = tempfile::tempdir().unwrap();
    let n = surfelize_cornell(d.path(), "2", "5000");
    let r = run("pbgi-dump", &["out/scene.pbgi", "out/surfels.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let lines: Vec<&str> = r.stdout.lines().collect();
    assert!(lines[0].contains(" 36 triangles") && lines[0].contains("materials 4"), "{}", lines[0]);
    assert!(lines[1].contains(&format!(" {n} surfels")) && lines[1].contains("bounds"), "{}", lines[1]);

    let r = run("pbgi-dump", &["-v", "--check", "--surfel", "7", "out/surfels.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    for want in [
        "created by surfelize",
        "input scene",
        "param surfel_count = 5000",
        "position",
        "reflectance",
        "[7] normal",
        "check: ok",
    ] {
        assert!(r.stdout.contains(want), "missing `{want}` in:\n{}", r.stdout);
    }

    let r = run("pbgi-dump", &["--json", "-v", "--surfel", "0", "out/surfels.pbgi", "out/scene.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).expect("valid JSON");
    assert_eq!(v[0]["kind"], "surfels");
    assert_eq!(v[0]["count"], n);
    assert_eq!(v[1]["count"], 36);
    let radius = v[0]["sections"].as_array().unwrap().iter().find(|s| s["name"] == "radius").unwrap();
    assert_eq!(radius["stats"][0]["nan"], 0);
    assert_eq!(v[0]["entity"]["normal"].as_array().unwrap().len(), 3);

    let r = run("pbgi-dump", &["--ply", "cloud.ply", "out/surfels.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let ply = std::fs::read(d.path().join("cloud.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply[..400.min(ply.len())]).into_owned();
    assert!(
        text.starts_with("ply\nformat binary_little_endian 1.0\n") && text.contains(&format!("element vertex {n}\n")),
        "{text}"
    );
    let header = text.find("end_header\n").unwrap() + 11;
    assert_eq!(ply.len() - header, n * 31);
}

#[test]
fn dump_is_quiet_on_a_closed_pipe() {
    let d = tempfile::tempdir().unwrap();
    surfelize_cornell(d.path(), "2", "5000");
    let files: Vec<&str> = std::iter::repeat_n("out/surfels.pbgi", 400).collect();
    let mut child = Command::new(bin("pbgi-dump"))
        .arg("-v")
        .args(&files)
        .current_dir(d.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 16];
    child.stdout.take().unwrap().read_exact(&mut first).unwrap();
    // The read end is dropped here, like `pbgi-dump -v … | head -c 16`.
    let out = child.wait_with_output().unwrap();
    assert!(out.stderr.is_empty(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() || out.status.code().is_none(), "{:?}", out.status);
}

#[test]
fn surfels_spread_over_every_wall_in_proportion_to_area() {
    let d = tempfile::tempdir().unwrap();
    surfelize_cornell(d.path(), "2", "20000");
    let s =
        pbgi_formats::surfels_archive::SurfelsArchive::open(&d.path().join("out/surfels.pbgi"), &Default::default())
            .unwrap();
    let v = s.surfels();
    // The floor (y = -1, normal +y, 4 of the scene's 25.98 m²; the boxes stand on it
    // without cutting it) gets its share: no surface loses surfels to its neighbours.
    // Each surfel stands for πr² of it, and none for the floor under the boxes (0.36 m²
    // each: the small one stands on it, the large one 1 cm into it).
    let floor = v.position.iter().zip(v.normal).filter(|(p, n)| p.y == -1.0 && n.y > 0.99).count();
    let area = floor as f64 * std::f64::consts::PI * f64::from(v.radius[0]).powi(2);
    let expected = 4.0 - 2.0 * 0.36;
    assert!((area - expected).abs() < 0.03 * expected, "{floor} floor surfels cover {area:.3} m², expected {expected}");
}

#[test]
fn bake_is_deterministic_and_colours_the_ply() {
    let d = tempfile::tempdir().unwrap();
    let n = surfelize_cornell(d.path(), "2", "20000");
    let bake = |threads: &str, out: &str| {
        let r = run("bake-direct", &["out", "--threads", threads, "-o", out, "-q"], d.path());
        assert_eq!(r.status, 0, "{}", r.stderr);
        std::fs::read(d.path().join(out)).unwrap()
    };
    assert!(
        bake("1", "out/direct.pbgi") == bake("2", "out/direct2.pbgi"),
        "direct.pbgi differs between 1 and 2 threads"
    );
    let r = run("pbgi-dump", &["-v", "--check", "out/direct.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let count = format!("direct v1, {n} surfels");
    for want in [count.as_str(), "irradiance", "radiance", "emission", "input surfels", "check: ok"] {
        assert!(r.stdout.contains(want), "missing `{want}` in:\n{}", r.stdout);
    }
    let r = run("pbgi-dump", &["--ply", "lit.ply", "out/surfels.pbgi", "out/direct.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let reflectance = run("pbgi-dump", &["--ply", "plain.ply", "out/surfels.pbgi"], d.path());
    assert_eq!(reflectance.status, 0);
    let (lit, plain) =
        (std::fs::read(d.path().join("lit.ply")).unwrap(), std::fs::read(d.path().join("plain.ply")).unwrap());
    assert_eq!(lit.len(), plain.len());
    assert_ne!(lit, plain, "radiance colours differ from reflectance colours");

    // The emitter's surfels carry Le in their own column.
    let s =
        pbgi_formats::surfels_archive::SurfelsArchive::open(&d.path().join("out/surfels.pbgi"), &Default::default())
            .unwrap();
    let direct =
        pbgi_formats::direct_archive::DirectArchive::open(&d.path().join("out/direct.pbgi"), &Default::default())
            .unwrap();
    let (v, dv) = (s.surfels(), direct.view());
    let emission = dv.emission.expect("the Cornell box has an emitter");
    let light = (0..v.len())
        .find(|&i| (v.position[i].y - 0.99).abs() < 1e-4 && v.position[i].x.abs() < 0.2 && v.normal[i].y < -0.99)
        .expect("a light surfel");
    assert!((emission[light].x - 18.387).abs() < 1e-3);
}

/// Irradiance at a floor point below the corner of a parallel a×b rectangle of unit
/// radiance at height c: π times the corner form factor (Howell's catalogue, C-11).
fn corner_irradiance(a: f64, b: f64, c: f64) -> f64 {
    let (x, y) = (a / c, b / c);
    0.5 * (x / (1.0 + x * x).sqrt() * (y / (1.0 + x * x).sqrt()).atan()
        + y / (1.0 + y * y).sqrt() * (x / (1.0 + y * y).sqrt()).atan())
}

#[test]
fn floor_under_an_emissive_quad_matches_the_closed_form() {
    // The Cornell box light (0.46 × 0.38, Le 18.387) 1.99 above a floor, nothing else.
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "l.mtl", "newmtl floor\nKd 0.5 0.5 0.5\nnewmtl light\nKd 0 0 0\nKe 18.387 13.9873 6.75357\n");
    write(
        d.path(),
        "l.obj",
        "mtllib l.mtl\nv -1 -1 1\nv 1 -1 1\nv 1 -1 -1\nv -1 -1 -1\nusemtl floor\nf 1 2 3 4\n\
         v -0.23 0.99 -0.18\nv 0.23 0.99 -0.18\nv 0.23 0.99 0.2\nv -0.23 0.99 0.2\nusemtl light\nf 5 6 7 8\n",
    );
    write(d.path(), "scene.toml", "[[geometry]]\nobj = \"l.obj\"\n[bake]\nsurfel_count = 20000\n");
    assert_eq!(run("surfelize", &["scene.toml", "-o", "out", "-q"], d.path()).status, 0);
    let r = run("bake-direct", &["out", "-q"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let s =
        pbgi_formats::surfels_archive::SurfelsArchive::open(&d.path().join("out/surfels.pbgi"), &Default::default())
            .unwrap();
    let direct =
        pbgi_formats::direct_archive::DirectArchive::open(&d.path().join("out/direct.pbgi"), &Default::default())
            .unwrap();
    let (v, dv) = (s.surfels(), direct.view());
    let mut worst = 0.0f64;
    for i in (0..v.len()).filter(|&i| v.position[i].y == -1.0) {
        let p = v.position[i];
        let (x0, x1, z0, z1) =
            (-0.23 - f64::from(p.x), 0.23 - f64::from(p.x), -0.18 - f64::from(p.z), 0.2 - f64::from(p.z));
        let f = |a: f64, b: f64| a.signum() * b.signum() * corner_irradiance(a.abs(), b.abs(), 1.99);
        let expected = 18.387 * (f(x1, z1) - f(x0, z1) - f(x1, z0) + f(x0, z0));
        worst = worst.max((f64::from(dv.irradiance[i].x) - expected).abs() / expected);
    }
    assert!(worst < 5e-3, "worst relative error {worst}");
}

#[test]
fn tree_builds_validates_and_dumps() {
    let d = tempfile::tempdir().unwrap();
    let n = surfelize_cornell(d.path(), "2", "20000");
    assert_eq!(run("bake-direct", &["out", "-q"], d.path()).status, 0);
    let tree = |threads: &str, out: &str| {
        let r = run("build-tree", &["out", "--threads", threads, "-o", out], d.path());
        assert_eq!(r.status, 0, "{}", r.stderr);
        assert!(r.stdout.contains("bytes/surfel"), "{}", r.stdout);
        std::fs::read(d.path().join(out)).unwrap()
    };
    assert!(tree("1", "out/tree.pbgi") == tree("2", "out/tree2.pbgi"), "tree.pbgi differs between 1 and 2 threads");
    let r = run("pbgi-dump", &["-v", "--check", "--node", "0", "--tree", "1", "out/tree.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let (count, range, root) =
        (format!("tree v1, {n} surfels"), format!("node 0 surfels          0..{n}"), format!("  node 0: {n} surfels"));
    for want in [
        count.as_str(),
        "nodes per depth  0:1",
        "leaves by size",
        "bytes per node",
        "node 0 depth            0",
        range.as_str(),
        "emitted power DC",
        root.as_str(),
        "check: ok",
    ] {
        assert!(r.stdout.contains(want), "missing `{want}` in:\n{}", r.stdout);
    }
    let t =
        pbgi_formats::tree_archive::TreeArchive::open(&d.path().join("out/tree.pbgi"), &Default::default()).unwrap();
    let bytes = std::fs::metadata(d.path().join("out/tree.pbgi")).unwrap().len() as f64 / n as f64;
    assert!(bytes <= 96.0, "{bytes} bytes per surfel");
    pbgi::octree::validate(&t.view()).unwrap();
    let r = run("pbgi-dump", &["--node", "0", "out/surfels.pbgi"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("need a tree archive"), "{}", r.stderr);
}

#[test]
fn tree_refuses_a_bake_of_other_surfels() {
    let d = tempfile::tempdir().unwrap();
    surfelize_cornell(d.path(), "2", "5000");
    assert_eq!(run("bake-direct", &["out", "-q"], d.path()).status, 0);
    let scene = root().join("scenes/cornell-box/scene.toml");
    let r =
        run("surfelize", &[scene.to_str().unwrap(), "-o", "other", "--count", "5000", "--seed", "3", "-q"], d.path());
    assert_eq!(r.status, 0);
    let r = run("build-tree", &["out", "--surfels", "other/surfels.pbgi"], d.path());
    assert_clean_failure(&r, "direct.pbgi", "was made from a different surfels archive");
    assert!(r.stderr.contains("re-run `bake-direct`"), "{}", r.stderr);
    assert!(!d.path().join("out/tree.pbgi").exists());
}
