//! Bad input, end to end: each case gives one error line naming the file and the
//! problem, a non-zero exit, and leaves no output file behind.

mod common;
use common::*;

fn surfelize_fails(dir: &std::path::Path, file: &str, what: &str) {
    let r = run("surfelize", &["scene.toml", "-o", "out"], dir);
    assert_clean_failure(&r, file, what);
    assert!(files_under(&dir.join("out")).is_empty(), "output left behind: {:?}", files_under(&dir.join("out")));
}

#[test]
fn missing_obj() {
    let d = quad_scene("");
    write(d.path(), "scene.toml", "[[geometry]]\nobj = \"nowhere.obj\"\n");
    surfelize_fails(d.path(), "nowhere.obj", "cannot read OBJ file");
}

#[test]
fn missing_mtl() {
    let d = quad_scene("");
    std::fs::remove_file(d.path().join("quad.mtl")).unwrap();
    surfelize_fails(d.path(), "quad.mtl", "material library");
}

#[test]
fn nan_and_inf_vertices() {
    for bad in ["nan", "inf", "-inf", "NaN"] {
        let d = quad_scene("");
        write(d.path(), "quad.obj", &format!("mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 {bad} 0\nv 0 1 0\nf 1 2 3 4\n"));
        surfelize_fails(d.path(), "quad.obj:4", "non-finite");
    }
}

#[test]
fn degenerate_and_zero_area_triangles_are_skipped_with_a_warning() {
    let d = quad_scene("");
    write(
        d.path(),
        "quad.obj",
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nusemtl white\nf 1 2 3 4\nf 1 2 5\nf 3 3 3\n",
    );
    let r = run("surfelize", &["scene.toml", "-o", "out"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stderr.contains("warning") && r.stderr.contains("skipped 2 degenerate"), "{}", r.stderr);
    assert_eq!(files_under(&d.path().join("out")).len(), 2);
}

#[test]
fn duplicate_triangles_are_dropped_with_a_warning() {
    let d = quad_scene("");
    // The quad twice (same winding), and once more wound the other way (kept: a sheet's back).
    write(
        d.path(),
        "quad.obj",
        "mtllib quad.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl white\nf 1 2 3 4\nf 1 2 3 4\nf 4 3 2 1\n",
    );
    let r = run("surfelize", &["scene.toml", "-o", "out"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stderr.contains("warning") && r.stderr.contains("dropped 2 duplicate triangles"), "{}", r.stderr);
    let r = run("pbgi-dump", &["out/scene.pbgi"], d.path());
    assert!(r.stdout.contains(" 4 triangles"), "{}", r.stdout);
}

#[test]
fn empty_scene() {
    let d = quad_scene("");
    write(d.path(), "quad.obj", "# no faces\nv 0 0 0\n");
    surfelize_fails(d.path(), "scene.toml", "no triangles");
}

#[test]
fn unknown_key_and_unknown_kind_in_scene_toml() {
    let d = quad_scene("surfel_radiu = 0.1\n");
    surfelize_fails(d.path(), "scene.toml:5", "bake.surfel_radiu");
    let d = quad_scene("[materials.white]\nkind = \"velvet\"\n");
    surfelize_fails(d.path(), "scene.toml:6", "unknown material kind `velvet`");
    let d = quad_scene("[[light]]\nkind = \"sky\"\nradiance = [1, -2, 1]\n");
    surfelize_fails(d.path(), "scene.toml:7", "out of range");
}

#[test]
fn unknown_command_line_parameter() {
    let d = quad_scene("");
    let r = run("surfelize", &["scene.toml", "--surfel-size", "3"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("--surfel-size"), "{}", r.stderr);
}

#[test]
fn a_candidate_ratio_out_of_range_is_refused_before_allocating() {
    // 1e9 candidates per surfel used to abort on a 1.2 PB allocation. The flag is
    // refused while parsing the arguments; scene.toml's key by its own range check.
    let d = quad_scene("");
    for bad in ["1e9", "0.5", "64.5", "nan"] {
        let r = run("surfelize", &["scene.toml", "--candidate-ratio", bad, "-o", "out"], d.path());
        assert_clean_failure(&r, "--candidate-ratio", "is outside [1, 64]");
        assert_eq!(r.status, 2, "{bad}");
        assert!(files_under(&d.path().join("out")).is_empty(), "{bad}: output left behind");
    }
    let d = quad_scene("candidate_ratio = 1e9\n");
    surfelize_fails(d.path(), "scene.toml", "candidate_ratio");
}

#[test]
fn a_non_finite_number_on_the_command_line_is_refused_by_name() {
    // Each used to be accepted: a NaN exposure, a NaN time budget, a NaN error limit.
    let d = quad_scene("");
    for (stage, args, flag) in [
        ("gather", vec![".", "--shots", "shots.toml", "--exposure", "nan"], "--exposure"),
        ("pbgi-reference", vec![".", "--shots", "shots.toml", "--seconds", "nan"], "--seconds"),
        ("pbgi-compare", vec!["a.exr", "b.exr", "--max-error", "inf"], "--max-error"),
    ] {
        let r = run(stage, &args, d.path());
        assert_eq!(r.status, 2, "{stage}: {}", r.stderr);
        assert!(r.stderr.contains(flag) && r.stderr.contains("is outside"), "{stage}: {}", r.stderr);
    }
}

#[test]
fn an_interpolation_spacing_that_is_not_a_power_of_two_is_refused() {
    // Refused while parsing the arguments, before any archive is opened.
    let d = quad_scene("");
    for bad in ["3", "32", "x"] {
        let r = run("gather", &[".", "--shots", "shots.toml", "--interpolation-spacing", bad], d.path());
        assert_eq!(r.status, 2, "{bad}: {}", r.stderr);
        assert!(r.stderr.contains("is not one of 2, 4, 8, 16"), "{bad}: {}", r.stderr);
    }
}

/// A real surfels archive, small enough to corrupt exhaustively.
fn small_archive() -> (tempfile::TempDir, Vec<u8>) {
    let d = quad_scene("");
    write(d.path(), "scene.toml", "[[geometry]]\nobj = \"quad.obj\"\n[bake]\nsurfel_count = 20\n");
    let r = run("surfelize", &["scene.toml", "-o", "out"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let bytes = std::fs::read(d.path().join("out/surfels.pbgi")).unwrap();
    (d, bytes)
}

#[test]
fn truncated_archive_at_every_length() {
    let (d, bytes) = small_archive();
    let opts = pbgi_formats::OpenOptions::default();
    // Every length through the library (thousands of opens)...
    for len in 0..bytes.len() {
        let e = pbgi_formats::Archive::from_bytes(std::path::Path::new("cut.pbgi"), &bytes[..len], &opts)
            .expect_err("a truncated archive must not open");
        assert!(e.to_string().starts_with("cut.pbgi: "), "{e}");
    }
    // ...and a spread of them through the tool.
    for len in [0, 1, 7, 8, 64, 127, 128, 200, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(d.path().join("cut.pbgi"), &bytes[..len]).unwrap();
        let r = run("pbgi-dump", &["cut.pbgi"], d.path());
        assert_ne!(r.status, 0);
        assert!(r.stderr.contains("cut.pbgi") && !r.stderr.contains("panicked"), "{}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    }
}

#[test]
fn flipped_bits_in_header_and_payload() {
    let (d, bytes) = small_archive();
    let opts = pbgi_formats::OpenOptions::default();
    for byte in 0..bytes.len() {
        for bit in 0..8 {
            let mut b = bytes.clone();
            b[byte] ^= 1 << bit;
            let r = pbgi_formats::Archive::from_bytes(std::path::Path::new("flip.pbgi"), &b, &opts)
                .and_then(pbgi_formats::surfels_archive::SurfelsArchive::open_archive);
            assert!(r.is_err(), "flip of bit {bit} in byte {byte} went unnoticed");
        }
    }
    for (byte, what) in [(20, "header checksum"), (bytes.len() - 70, "payload checksum")] {
        let mut b = bytes.clone();
        b[byte] ^= 0x10;
        std::fs::write(d.path().join("flip.pbgi"), &b).unwrap();
        let r = run("pbgi-dump", &["flip.pbgi"], d.path());
        assert_clean_failure(&r, "flip.pbgi", what);
    }
}

#[test]
fn wrong_kind_and_newer_version() {
    let (d, bytes) = small_archive();
    let r = run("pbgi-dump", &["--ply", "x.ply", "out/scene.pbgi"], d.path());
    assert_clean_failure(&r, "scene.pbgi", "--ply takes one surfels archive");
    assert!(!d.path().join("x.ply").exists());
    let e = pbgi_formats::surfels_archive::SurfelsArchive::open(&d.path().join("out/scene.pbgi"), &Default::default())
        .err()
        .expect("a scene archive is not a surfels archive");
    assert!(e.to_string().contains("is a scene archive, but a surfels archive is needed"), "{e}");

    let mut newer = bytes.clone();
    newer[12..16].copy_from_slice(&99u32.to_le_bytes());
    std::fs::write(d.path().join("newer.pbgi"), &newer).unwrap();
    let r = run("pbgi-dump", &["newer.pbgi"], d.path());
    assert_clean_failure(&r, "newer.pbgi", "format version 99 is newer than this build reads");
}

#[test]
fn dump_goes_on_past_a_bad_file() {
    let (d, _) = small_archive();
    let r = run("pbgi-dump", &["out/surfels.pbgi", "missing.pbgi", "scene.toml", "out/scene.pbgi"], d.path());
    assert_eq!(r.status, 1);
    assert_eq!(r.stdout.lines().count(), 2, "{}", r.stdout);
    assert_eq!(r.stderr.lines().count(), 2, "{}", r.stderr);
    assert!(r.stderr.contains("missing.pbgi") && r.stderr.contains("scene.toml: not a pbgi archive"), "{}", r.stderr);
}

/// Surfelizes a scratch quad scene with `extra` scene.toml text into `dir/out`.
fn surfelized(extra: &str) -> tempfile::TempDir {
    let d = quad_scene(extra);
    let r = run("surfelize", &["scene.toml", "-o", "out"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    d
}

#[test]
fn bake_refuses_surfels_of_another_scene() {
    let a = surfelized("");
    let b = surfelized("seed = 9\n");
    let other = b.path().join("out/surfels.pbgi");
    let r = run("bake-direct", &["out", "--surfels", other.to_str().unwrap()], a.path());
    assert_clean_failure(&r, "surfels.pbgi", "was made from a different scene archive");
    assert!(r.stderr.contains("re-run `surfelize`"), "{}", r.stderr);
    assert!(!a.path().join("out/direct.pbgi").exists());
}

#[test]
fn bake_refuses_an_archive_of_the_wrong_kind() {
    let a = surfelized("");
    let r = run("bake-direct", &["out", "--scene", "out/surfels.pbgi"], a.path());
    assert_clean_failure(&r, "surfels.pbgi", "is a surfels archive, but a scene archive is needed");
    assert!(!a.path().join("out/direct.pbgi").exists());
}

#[test]
fn a_scene_without_lights_bakes_black_with_a_warning() {
    let a = surfelized("");
    let r = run("bake-direct", &["out"], a.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stderr.contains("warning") && r.stderr.contains("no lights"), "{}", r.stderr);
    let d = pbgi_formats::direct_archive::DirectArchive::open(&a.path().join("out/direct.pbgi"), &Default::default())
        .unwrap();
    assert!(d.view().irradiance.iter().all(|e| *e == glam::Vec3::ZERO));
}

#[test]
fn lights_of_zero_area_or_negative_power_are_refused_by_name() {
    let d = quad_scene(
        "[[light]]\nname = \"flat\"\nkind = \"quad\"\ncorner = [0, 1, 0]\nedge_u = [1, 0, 0]\nedge_v = [2, 0, 0]\nradiance = [1, 1, 1]\n",
    );
    surfelize_fails(d.path(), "scene.toml:", "light `flat`");
    let d = quad_scene("[[light]]\nname = \"sink\"\nkind = \"point\"\nposition = [0, 1, 0]\nintensity = [1, -1, 1]\n");
    surfelize_fails(d.path(), "scene.toml:", "light `sink`");
    let d = quad_scene("");
    write(d.path(), "quad.mtl", "newmtl white\nKd 0.8 0.8 0.8\nKe -1 0 0\n");
    surfelize_fails(d.path(), "quad.mtl", "material `white`");
}
