//! Textures end to end: a `map_Kd` texture colours surfels (footprint-filtered), gather's
//! albedo and the reference's; `--no-textures` and a missing or broken file fall back to
//! `Kd` with a warning; a `map_d` cut-out lets light and camera rays through and puts no
//! surfels on what it removes.

mod common;
use common::*;
use glam::Vec3;
use pbgi_formats::image_io;
use std::path::Path;

/// A 2×2 m floor at y = 0 (u = (x + 1)/2), a downward quad light above, a camera looking
/// straight down with +x to the right of the image.
const FLOOR_OBJ: &str = "mtllib scene.mtl\n\
v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\n\
vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
usemtl floor\nf 1/1 4/4 3/3 2/2\n";

/// A 4×4 m sheet at y = 1 over the floor, between it and the light.
const SHEET_OBJ: &str = "mtllib scene.mtl\n\
v -2 1 -2\nv 2 1 -2\nv 2 1 2\nv -2 1 2\n\
vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
usemtl sheet\nf 1/1 4/4 3/3 2/2\n";

const LIGHT: &str = "[[light]]\nname = \"lamp\"\nkind = \"quad\"\ncorner = [-0.5, 2, -0.5]\n\
edge_u = [1, 0, 0]\nedge_v = [0, 0, 1]\nradiance = [5, 5, 5]\n";

const SHOTS: &str = "[[shot]]\nname = \"top\"\neye = [0, 3, 0]\ntarget = [0, 0, 0]\nup = [0, 0, -1]\n\
fov = 40\nwidth = 32\nheight = 32\nspp = 4\n";

/// Writes the scene: the floor with `floor_mtl`, the sheet (when `sheet_mtl` is given), and
/// a 16×1 texture, left half black, right half white.
fn scene(dir: &Path, floor_mtl: &str, sheet_mtl: Option<&str>) {
    let mut mtl = format!("newmtl floor\nKd 0.5 0.5 0.5\n{floor_mtl}\n");
    let mut toml = "[[geometry]]\nobj = \"floor.obj\"\n".to_owned();
    if let Some(s) = sheet_mtl {
        mtl.push_str(&format!("newmtl sheet\nKd 0.7 0.7 0.7\n{s}\n"));
        toml.push_str("[[geometry]]\nobj = \"sheet.obj\"\n");
    }
    toml.push_str("[bake]\nsurfel_count = 4000\n");
    toml.push_str(LIGHT);
    write(dir, "scene.mtl", &mtl);
    write(dir, "floor.obj", FLOOR_OBJ);
    write(dir, "sheet.obj", SHEET_OBJ);
    write(dir, "scene.toml", &toml);
    write(dir, "shots.toml", SHOTS);
    let halves: Vec<Vec3> = (0..16).map(|i| if i < 8 { Vec3::ZERO } else { Vec3::ONE }).collect();
    image_io::write_png(&dir.join("halves.png"), 16, 1, &halves, 1.0).unwrap();
    image_io::write_png(&dir.join("clear.png"), 4, 4, &[Vec3::ZERO; 16], 1.0).unwrap();
    image_io::write_png(&dir.join("solid.png"), 4, 4, &[Vec3::ONE; 16], 1.0).unwrap();
}

/// surfelize → bake-direct → build-tree → gather; returns surfelize's stderr.
fn pipeline(dir: &Path, surfelize_flags: &[&str]) -> String {
    let mut args = vec!["scene.toml", "-o", "out"];
    args.extend_from_slice(surfelize_flags);
    let r = run("surfelize", &args, dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    for (stage, args) in [
        ("bake-direct", vec!["out", "-q"]),
        ("build-tree", vec!["out", "-q"]),
        ("gather", vec!["out", "--shots", "shots.toml", "-q"]),
    ] {
        let g = run(stage, &args, dir);
        assert_eq!(g.status, 0, "{stage}: {}", g.stderr);
    }
    r.stderr
}

fn layer(dir: &Path, file: &str, name: &str) -> Vec<f32> {
    image_io::read_exr(&dir.join("out").join(file)).unwrap().channel(name).unwrap().to_vec()
}

/// Mean of the pixel columns [c0, c1) of a 32×32 layer over rows 3 to 28 (rows 0, 1,
/// 30 and 31 see past the floor's edges at z = ±1).
fn columns(v: &[f32], c0: usize, c1: usize) -> f32 {
    let mut sum = 0.0;
    for row in 3..29 {
        for c in c0..c1 {
            sum += v[row * 32 + c];
        }
    }
    sum / (26 * (c1 - c0)) as f32
}

/// The surfels' mean red reflectance and count, from `pbgi-dump --json -v`.
fn surfel_stats(dir: &Path) -> (f64, u64) {
    let r = run("pbgi-dump", &["--json", "-v", "out/surfels.pbgi"], dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    let j: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    let item = &j[0];
    let count = item["count"].as_u64().unwrap_or_else(|| panic!("no count: {item}"));
    let sections = item["sections"].as_array().unwrap();
    let reflectance = sections.iter().find(|s| s["name"] == "reflectance").unwrap_or_else(|| panic!("{item}"));
    let mean = reflectance["stats"][0]["mean"].as_f64().unwrap_or_else(|| panic!("no mean: {reflectance}"));
    (mean, count)
}

#[test]
fn a_colour_texture_shades_surfels_gather_and_the_reference() {
    let d = tempfile::tempdir().unwrap();
    scene(d.path(), "map_Kd halves.png", None);
    let log = pipeline(d.path(), &[]);
    assert!(!log.contains("warning"), "{log}");
    // The floor spans columns of x from -1.09 to 1.09; columns 3..12 see x < -0.24
    // (black), columns 19..28 x > 0.24 (white).
    let albedo = layer(d.path(), "top.exr", "albedo.R");
    let (dark, light) = (columns(&albedo, 3, 12), columns(&albedo, 19, 28));
    assert!(dark < 1e-3 && (light - 1.0).abs() < 1e-3, "albedo {dark} / {light}");
    // Direct light follows the albedo; indirect too (white texels reflect more).
    let beauty = layer(d.path(), "top.exr", "beauty.G");
    assert!(columns(&beauty, 19, 28) > 10.0 * columns(&beauty, 3, 12).max(1e-4));
    // Surfels average the texture: half the floor is white.
    let (mean, _) = surfel_stats(d.path());
    assert!((mean - 0.5).abs() < 0.05, "mean surfel reflectance {mean}");

    let r = run("pbgi-reference", &["out", "--shots", "shots.toml", "--spp", "16", "-q"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let reference = layer(d.path(), "top.ref.exr", "albedo.R");
    let (dark, light) = (columns(&reference, 3, 12), columns(&reference, 19, 28));
    assert!(dark < 1e-3 && (light - 1.0).abs() < 1e-3, "reference albedo {dark} / {light}");

    // --no-textures: Kd alone, everywhere.
    let log = pipeline(d.path(), &["--no-textures"]);
    assert!(!log.contains("warning"), "{log}");
    let albedo = layer(d.path(), "top.exr", "albedo.R");
    for c in [3, 12, 19, 28] {
        assert!((columns(&albedo, c, c + 1) - 0.5).abs() < 1e-6, "Kd 0.5 expected in column {c}");
    }
    let (mean, _) = surfel_stats(d.path());
    assert!((mean - 0.5).abs() < 1e-6, "{mean}");
}

#[test]
fn missing_or_broken_textures_fall_back_to_kd_with_a_warning() {
    for (line, file) in [("map_Kd nowhere.png", "nowhere.png"), ("map_Kd broken.png", "broken.png")] {
        let d = tempfile::tempdir().unwrap();
        scene(d.path(), line, None);
        write(d.path(), "broken.png", "\u{89}PNG but not really");
        let log = pipeline(d.path(), &[]);
        let warning = log.lines().find(|l| l.contains("warning")).unwrap_or_else(|| panic!("no warning: {log}"));
        assert!(warning.contains(file) && warning.contains("Kd"), "{warning}");
        assert!(!log.contains("panicked"));
        let albedo = layer(d.path(), "top.exr", "albedo.R");
        assert!((columns(&albedo, 3, 29) - 0.5).abs() < 1e-3, "falls back to Kd 0.5");
    }
}

#[test]
fn a_cut_out_mask_removes_the_surface_for_rays_and_surfels() {
    // Floor alone, then with the sheet over it fully cut away, then with it opaque.
    let alone = tempfile::tempdir().unwrap();
    scene(alone.path(), "", None);
    pipeline(alone.path(), &[]);
    let cut = tempfile::tempdir().unwrap();
    scene(cut.path(), "", Some("map_d clear.png"));
    pipeline(cut.path(), &[]);
    let solid = tempfile::tempdir().unwrap();
    scene(solid.path(), "", Some("map_d solid.png"));
    pipeline(solid.path(), &[]);

    // The camera sees through the cut-away sheet to the floor, lit as without the sheet
    // (same seed, same rays, so direct light is equal to float precision).
    let (a, c) = (layer(alone.path(), "top.exr", "direct.G"), layer(cut.path(), "top.exr", "direct.G"));
    let diff = a.iter().zip(&c).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(diff <= 1e-4 * a.iter().cloned().fold(0.0, f32::max), "direct light differs by {diff}");
    // No surfel on the sheet: the count is the floor's share of the requested 4000 (the
    // sheet is 4 times the floor's area).
    let (_, n_cut) = surfel_stats(cut.path());
    assert!((n_cut as i64 - 800).abs() <= 20, "{n_cut} surfels");
    // Opaque, the sheet is what the camera sees: grey 0.7, and the floor is dark.
    let albedo = layer(solid.path(), "top.exr", "albedo.R");
    assert!((columns(&albedo, 0, 32) - 0.7).abs() < 1e-3, "{}", columns(&albedo, 0, 32));
    let (_, n_solid) = surfel_stats(solid.path());
    assert!(n_solid > 3900, "{n_solid}");

    // The path tracer skips the cut-away sheet too.
    for d in [&alone, &cut] {
        let r = run("pbgi-reference", &["out", "--shots", "shots.toml", "--spp", "64", "-q"], d.path());
        assert_eq!(r.status, 0, "{}", r.stderr);
    }
    let (a, c) = (layer(alone.path(), "top.ref.exr", "G"), layer(cut.path(), "top.ref.exr", "G"));
    let (ma, mc) = (columns(&a, 0, 32), columns(&c, 0, 32));
    assert!(ma > 0.0 && ((mc - ma) / ma).abs() < 0.02, "reference mean {ma} alone, {mc} under a cut-away sheet");
}

#[test]
fn the_sponza_scene_loads_with_its_textures_when_the_data_is_present() {
    // scenes/sponza/scene.toml reads ${PBGI_SPONZA:-../../../shared/scenes/sponza-dabrovic}.
    let data = std::env::var_os("PBGI_SPONZA")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| root().join("scenes/sponza/../../../shared/scenes/sponza-dabrovic"));
    if !data.join("sponza.obj").exists() {
        eprintln!("skipped: no Sponza data at {} (set PBGI_SPONZA to its folder)", data.display());
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let scene = root().join("scenes/sponza/scene.toml");
    let r = run("surfelize", &[scene.to_str().unwrap(), "-o", "out", "--count", "20000"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    // Two warnings: two of its 66 445 triangles repeat others, and some faces are given
    // twice with different triangulations (0.73 m² of coincident surface).
    let warnings: Vec<&str> = r.stderr.lines().filter(|l| l.contains("warning")).collect();
    assert!(
        warnings.len() == 2
            && warnings[0].contains("dropped 2 duplicate triangles")
            && warnings[1].contains("covered by coincident faces"),
        "{}",
        r.stderr
    );
    let said = format!("{}{}", r.stdout, r.stderr);
    assert!(said.contains("66443 triangles, 10 textures"), "{said}");
    // Textured surfels are not all their materials' Kd: the reflectance varies.
    let dump = run("pbgi-dump", &["-v", "out/surfels.pbgi"], d.path());
    assert_eq!(dump.status, 0, "{}", dump.stderr);
    let r2 = run(
        "surfelize",
        &[scene.to_str().unwrap(), "-o", "plain", "--count", "20000", "--no-textures", "-q"],
        d.path(),
    );
    assert_eq!(r2.status, 0, "{}", r2.stderr);
    let (a, b) = (
        std::fs::read(d.path().join("out/surfels.pbgi")).unwrap(),
        std::fs::read(d.path().join("plain/surfels.pbgi")).unwrap(),
    );
    assert_ne!(a, b, "textures change the surfels' reflectance");
}
