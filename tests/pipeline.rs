//! The pipeline end to end on the default scene and scratch scenes: outputs, the dump
//! tool, and determinism across thread counts.

mod common;
use common::*;
use std::io::Read;
use std::process::{Command, Stdio};

/// Surfelizes the Cornell box into `dir`/out (relative, so provenance paths match).
fn surfelize_cornell(dir: &std::path::Path, threads: &str, count: &str) {
    let scene = root().join("scenes/cornell-box/scene.toml");
    let r =
        run("surfelize", &[scene.to_str().unwrap(), "-o", "out", "--threads", threads, "--count", count, "-q"], dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stdout.is_empty() && r.stderr.is_empty(), "-q printed: {} {}", r.stdout, r.stderr);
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
    surfelize_cornell(d.path(), "2", "5000");
    let r = run("pbgi-dump", &["out/scene.pbgi", "out/surfels.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let lines: Vec<&str> = r.stdout.lines().collect();
    assert!(lines[0].contains("scene v1, 36 triangles") && lines[0].contains("materials 4"), "{}", lines[0]);
    assert!(lines[1].contains("surfels v1, 5000 surfels") && lines[1].contains("bounds"), "{}", lines[1]);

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
    assert_eq!(v[0]["count"], 5000);
    assert_eq!(v[1]["count"], 36);
    let radius = v[0]["sections"].as_array().unwrap().iter().find(|s| s["name"] == "radius").unwrap();
    assert_eq!(radius["stats"][0]["nan"], 0);
    assert_eq!(v[0]["entity"]["normal"].as_array().unwrap().len(), 3);

    let r = run("pbgi-dump", &["--ply", "cloud.ply", "out/surfels.pbgi"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let ply = std::fs::read(d.path().join("cloud.ply")).unwrap();
    let text = String::from_utf8_lossy(&ply[..400.min(ply.len())]).into_owned();
    assert!(
        text.starts_with("ply\nformat binary_little_endian 1.0\n") && text.contains("element vertex 5000"),
        "{text}"
    );
    let header = text.find("end_header\n").unwrap() + 11;
    assert_eq!(ply.len() - header, 5000 * 31);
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
    let floor = v.position.iter().zip(v.normal).filter(|(p, n)| p.y == -1.0 && n.y > 0.99).count();
    let expected = 20000.0 * 4.0 / 25.9828;
    assert!((floor as f64 - expected).abs() < 0.03 * expected, "{floor} floor surfels, expected about {expected:.0}");
}
