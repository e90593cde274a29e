//! Stiff and extreme cases through the whole pipeline (surfelize → bake-direct →
//! build-tree → gather), each against a closed form or an invariance, with the bound it
//! holds stated beside it (issue 8, numerics).

mod common;
use common::*;
use pbgi_formats::image_io;
use std::path::Path;

/// A closed cube [-1, 1]³ whose six faces face inward, of one material.
fn inward_cube(dir: &Path, mtl: &str) {
    write(dir, "cube.mtl", mtl);
    // Each face wound so that its normal points into the cube.
    let obj = "mtllib cube.mtl\n\
        v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
        usemtl wall\n\
        f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 4 3 7 8\nf 1 4 8 5\nf 2 6 7 3\n";
    write(dir, "cube.obj", obj);
}

fn bake_and_gather(dir: &Path, shots: &str, extra: &[&str]) -> image_io::ChannelImage {
    write(dir, "shots.toml", shots);
    bake(dir, "scene.toml", "out");
    let mut args = vec!["out", "--shots", "shots.toml", "-q"];
    args.extend_from_slice(extra);
    let r = run("gather", &args, dir);
    assert_eq!(r.status, 0, "gather: {}", r.stderr);
    let img = image_io::read_exr(&dir.join("out/view.exr")).unwrap();
    for name in img.layers() {
        for c in ["R", "G", "B", "X", "Y", "Z"] {
            if let Some(v) = img.channel(&format!("{name}.{c}")) {
                assert!(v.iter().all(|x| x.is_finite()), "{name}.{c} has a non-finite pixel");
            }
        }
    }
    img
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64
}

/// White furnace through the pipeline: inside a closed Lambertian enclosure of
/// reflectance ρ emitting Le everywhere, every receiver sees Le, gets direct light ρ·Le
/// (irradiance π·Le from a uniformly radiant enclosure) and one bounce ρ²·Le: the beauty
/// is Le·(1 + ρ + ρ²), the indirect layer ρ²·Le. Every receiver touches emitters (its
/// own face and the edges it meets): the near-field stress of the issue.
#[test]
fn furnace_gives_le_times_one_plus_rho_plus_rho_squared() {
    let shots = "[[shot]]\nname = \"view\"\neye = [0.3, -0.2, 0.1]\ntarget = [-1, 0.4, -0.6]\nfov = 90\n\
                 width = 24\nheight = 24\nspp = 1\n";
    // Measured: beauty within 0.03–0.21 %, indirect within 0.18–0.63 % (factorized and
    // per receiver; 0.13–0.43 % and 0.9–1.3 % before the microbuffer's layers); the
    // bounds are the earlier figures, rounded up.
    for (rho, tolerance) in [(0.5f64, 0.005), (0.9, 0.006), (0.99, 0.007)] {
        let d = tempfile::tempdir().unwrap();
        inward_cube(d.path(), &format!("newmtl wall\nKd {rho} {rho} {rho}\nKe 1 1 1\n"));
        write(
            d.path(),
            "scene.toml",
            "[[geometry]]\nobj = \"cube.obj\"\n[bake]\nsurfel_count = 6000\nlight_samples = 4\n\
             [gather]\nlight_samples = 4\n",
        );
        for extra in [&[][..], &["--per-receiver"][..]] {
            let img = bake_and_gather(d.path(), shots, extra);
            let beauty = mean(img.channel("beauty.G").unwrap());
            let indirect = mean(img.channel("indirect.G").unwrap());
            let want = 1.0 + rho + rho * rho;
            let e = (beauty - want).abs() / want;
            let ei = (indirect - rho * rho).abs() / (rho * rho);
            eprintln!(
                "furnace ρ {rho} {extra:?}: beauty {beauty:.4} (want {want:.4}, {:.2} %), indirect {indirect:.4} ({:.2} %)",
                100.0 * e,
                100.0 * ei
            );
            assert!(e < tolerance, "ρ {rho}: beauty {beauty} vs {want}");
            assert!(ei < 0.02, "ρ {rho}: indirect {indirect} vs {}", rho * rho);
        }
    }
}

/// The Cornell box at unit scale, scaled by 1e-4 and 1e4, and translated by 1e5: the
/// renders agree, since lights are emissive materials (radiance is scale-free) and the
/// camera moves with the box. Robust ray origins (integer-ulp offsets) and relative
/// tolerances are what make this hold; the bounds below are what was measured, rounded up.
#[test]
fn cornell_box_renders_alike_at_any_scale_and_far_from_the_origin() {
    let render = |scale: f64, offset: f64| -> Vec<f32> {
        let d = tempfile::tempdir().unwrap();
        for f in ["cornell-box.obj", "cornell-box.mtl"] {
            std::fs::copy(root().join("scenes/cornell-box").join(f), d.path().join(f)).unwrap();
        }
        write(
            d.path(),
            "scene.toml",
            &format!(
                "[[geometry]]\nobj = \"cornell-box.obj\"\nscale = {scale:e}\ntranslate = [{offset:e}, 0, 0]\n\
                 [bake]\nsurfel_count = 20000\n"
            ),
        );
        let p = |x: f64, y: f64, z: f64| format!("[{:e}, {:e}, {:e}]", x * scale + offset, y * scale, z * scale);
        let shots = format!(
            "[[shot]]\nname = \"view\"\neye = {}\ntarget = {}\nfov = 39.3077\nwidth = 32\nheight = 32\nspp = 4\n",
            p(0.0, 0.0, 3.9),
            p(0.0, 0.0, 0.0)
        );
        bake_and_gather(d.path(), &shots, &[]).channel("beauty.G").unwrap().to_vec()
    };
    let unit = render(1.0, 0.0);
    let m = mean(&unit);
    // Measured: 0.92 % (1e-4), 0.18 % (1e4), 3.4 % and 3 % darker at +1e5, where a float's
    // ulp (0.008) is 0.4 % of the box and 0.9 of a surfel radius; bounds rounded up.
    for (scale, offset, bound) in [(1e-4, 0.0, 0.015), (1e4, 0.0, 0.005), (1.0, 1e5, 0.05)] {
        let other = render(scale, offset);
        let mean_rel =
            unit.iter().zip(&other).map(|(a, b)| f64::from((a - b).abs())).sum::<f64>() / (unit.len() as f64 * m);
        let ratio = mean(&other) / m;
        eprintln!(
            "scale {scale:e} offset {offset:e}: mean |difference| / mean {:.3} %, mean ratio {ratio:.4}",
            100.0 * mean_rel
        );
        assert!(mean_rel < bound, "scale {scale:e} offset {offset:e}: {mean_rel}");
        assert!((ratio - 1.0).abs() < bound, "scale {scale:e} offset {offset:e}: mean ratio {ratio}");
    }
}

/// A closed 4×2×2 box split into two rooms by a wall one surfel radius thick (two
/// sheets, facing each other or facing out as a thin solid's faces), with a lamp in the
/// left room only. No path of light reaches the right room, so its render must be black
/// but for leaks through the wall; the bound is a fraction of the lit room's brightness.
/// Direct light is exact (0: shadow rays are watertight); gathered light leaks
/// 0.075–0.097 % with the sheets facing each other and 0.076–0.088 % facing out
/// (measured, per receiver and by default); 0.094–0.113 % facing each other before the
/// side wall's part beyond a back seen first went behind it (`pbgi::microbuffer`); by
/// default 0.119 % and 0.092 % before the parallax's gain was held within symmetric
/// bounds, 0.154 % and 0.119 % before the shared far field's parallax gradient
/// (`pbgi::factorized`); 0.107–0.165 % facing each other before a back face occluded the
/// receivers standing at its foot (`pbgi::gather`); 0.110–0.168 % and 0.085–0.166 %
/// before the nearer of two surfaces in a texel went by their planes where those decide;
/// 0.12–0.17 % and 0.12–0.19 % before what lies beyond a wall's back went to a rest of
/// its own behind what meets the wall; 0.12–0.18 % and 0.19–0.26 % before the gaps
/// between a surface's splats inside its outline closed (`pbgi::microbuffer`), through
/// which the lit room had shown. Before the tree parted the sheets from the room they
/// stand in (`pbgi::parting`): 0.26–0.40 % and 0.16–0.27 %; facing out, the parting
/// moved the 240² rooms 10–13 % up, as the two sheets alone leave gaps in their coverage
/// that the light behind shows through (0.29–0.43 % and 0.17–0.28 % before a cluster's
/// plane hid what lies beyond it however wide its tolerance; 0.32–0.45 % and 0.19–0.29 %
/// before faces meeting at a corner counted as side by side in a texel, not the wall's
/// back as nested behind the side wall or floor it meets; 0.88–0.96 % before the
/// microbuffer kept a second layer, the wall's far sheet, to fill the gaps that the near
/// sheet's splats leave at grazing angles; 0.38–0.49 % facing each other before a splat
/// beyond the second layer's plane went behind it, where the side walls and the floor,
/// continuing through the wall into the lit room, had joined the dark room's nearest
/// surface). The issue asks for no leak: the bound is a guard against it growing, not
/// the goal.
#[test]
fn light_does_not_leak_through_a_wall_one_surfel_radius_thick() {
    // 20 000 surfels over 48 m² of surface: radius √(48 / (π·20 000)) = 0.0276.
    let h = 0.0276 / 2.0;
    let rooms = |wall_faces: &str| {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "rooms.mtl", "newmtl wall\nKd 0.8 0.8 0.8\nnewmtl lamp\nKd 0 0 0\nKe 20 20 20\n");
        let obj = format!(
            "mtllib rooms.mtl\n\
         v -2 0 -1\nv 2 0 -1\nv 2 2 -1\nv -2 2 -1\nv -2 0 1\nv 2 0 1\nv 2 2 1\nv -2 2 1\n\
         v {a} 0 -1\nv {a} 0 1\nv {a} 2 1\nv {a} 2 -1\nv {b} 0 -1\nv {b} 0 1\nv {b} 2 1\nv {b} 2 -1\n\
         v -1.5 1.99 -0.5\nv -0.5 1.99 -0.5\nv -0.5 1.99 0.5\nv -1.5 1.99 0.5\n\
         usemtl wall\n\
         f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 4 3 7 8\nf 1 4 8 5\nf 2 6 7 3\n\
         {wall_faces}\
         usemtl lamp\nf 17 18 19 20\n",
            a = -h,
            b = h
        );
        write(d.path(), "rooms.obj", &obj);
        write(d.path(), "scene.toml", "[[geometry]]\nobj = \"rooms.obj\"\n[bake]\nsurfel_count = 20000\n");
        d
    };
    let shot = |eye: &str, target: &str| {
        format!(
            "[[shot]]\nname = \"view\"\neye = {eye}\ntarget = {target}\nfov = 80\nwidth = 24\nheight = 24\nspp = 2\n"
        )
    };
    // The sheets' fronts facing each other (each room sees the wall from behind), then
    // facing out (each room sees its own sheet's front).
    let facing_out = rooms("f 9 10 11 12\nf 13 16 15 14\n");
    let d = rooms("f 9 12 11 10\nf 13 14 15 16\n");
    for (sheets, dir) in [("facing each other", d.path()), ("facing out", facing_out.path())] {
        let lit = bake_and_gather(dir, &shot("[-1.8, 1.0, 0.0]", "[-0.2, 0.3, 0.0]"), &[]);
        let lit_mean = mean(lit.channel("beauty.G").unwrap());
        for extra in [&[][..], &["--per-receiver"][..]] {
            let dark = bake_and_gather(dir, &shot("[1.8, 1.0, 0.0]", "[0.2, 0.3, 0.0]"), extra);
            let leak = mean(dark.channel("beauty.G").unwrap()) / lit_mean;
            let direct = mean(dark.channel("direct.G").unwrap()) / lit_mean;
            eprintln!("thin wall, sheets {sheets} {extra:?}: dark room / lit room = {leak:.2e} (direct {direct:.2e})");
            assert!(lit_mean > 0.1, "the lit room is lit: {lit_mean}");
            assert_eq!(direct, 0.0, "sheets {sheets}: direct light through the wall");
            // About 25 % above the largest measured (0.97e-3), so that a change that lets
            // more through fails here rather than going unnoticed.
            assert!(leak < 1.2e-3, "sheets {sheets}: light leaks through the wall: {leak:.2e} of the lit room");
        }
    }
    // What a dark-room floor receiver gathers, beside ray casting, which finds it unlit:
    // a leak with no ratio (dividing by the smallest float printed a 37-digit one).
    let r = run("gather", &["out", "--shots", "shots.toml", "--microbuffer", "12,20"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let line = r.stdout.lines().find(|l| l.contains("microbuffer 12,20")).unwrap_or_default();
    assert!(line.contains("ray-cast 0.0000 0.0000 0.0000 (no ratio: ray casting sees no light)"), "{}", r.stdout);
    // The audit of the dark room: every receiver unlit by ray casting, so no ratio, and
    // what gathering finds there is the leak.
    let r = run("gather", &["out", "--shots", "shots.toml", "--audit", "3"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let audit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("out/view.audit.json")).unwrap()).unwrap();
    let receivers = audit["receivers"].as_u64().unwrap();
    assert!(receivers == 9 && audit["unlit_receivers"].as_u64() == Some(receivers), "{audit}");
    assert!(audit["ratio_of_sums"].is_null() && audit["median_ratio"].is_null(), "{audit}");
    assert!(r.stdout.contains("irradiance n/a (sums), median n/a"), "{}", r.stdout);
    assert!(r.stdout.contains("; 9 unlit by ray casting, gathering "), "{}", r.stdout);
}

/// A closed room lit by a ceiling lamp, with or without geometry a modeller leaves
/// behind: a duplicated wall (the same quad twice), a degenerate and a zero-area
/// triangle, and normals that are NaN or zero. Every stage must finish, every pixel be
/// finite, and the room look as it does without them: the bad normals fall back to the
/// geometric one, the degenerate triangles are skipped, and a face given twice is one
/// surface: scene loading drops it (measured: the same means to the last digit; the
/// bound 1 %; before duplicates were dropped the indirect light was 10.7 % brighter).
#[test]
fn degenerate_duplicate_triangles_and_bad_normals_render_like_the_clean_room() {
    let mtl = "newmtl wall\nKd 0.7 0.7 0.7\nnewmtl red\nKd 0.8 0.1 0.1\nnewmtl lamp\nKd 0 0 0\nKe 15 15 15\n";
    let room = |floor: &str, extra: &str, normals: &str| {
        format!(
            "mtllib room.mtl\n\
             v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
             v -0.3 0.99 -0.3\nv 0.3 0.99 -0.3\nv 0.3 0.99 0.3\nv -0.3 0.99 0.3\n\
             v 0 -1 0\nv 0.5 -1 0\nv 1 -1 0\n\
             {normals}\
             usemtl wall\n\
             f 1 2 3 4\nf 5 8 7 6\n{floor}\nf 4 3 7 8\nf 2 6 7 3\n\
             usemtl red\nf 1 4 8 5\n\
             usemtl lamp\nf 9 10 11 12\n\
             {extra}"
        )
    };
    let shots = "[[shot]]\nname = \"view\"\neye = [0.0, 0.0, 0.95]\ntarget = [-0.3, -0.5, -1.0]\nfov = 70\n\
                 width = 32\nheight = 32\nspp = 2\n";
    let scene = "[[geometry]]\nobj = \"room.obj\"\n[bake]\nsurfel_count = 20000\n";
    let render = |obj: &str| {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "room.mtl", mtl);
        write(d.path(), "room.obj", obj);
        write(d.path(), "scene.toml", scene);
        bake_and_gather(d.path(), shots, &[])
    };
    let clean = render(&room("f 1 5 6 2", "", ""));
    // The red wall again (a duplicate), collinear and repeated-vertex triangles, and the
    // floor given NaN and zero vertex normals.
    let messy = render(&room(
        "f 1//1 5//2 6//2 2//1",
        "usemtl red\nf 1 4 8 5\nusemtl wall\nf 13 14 15\nf 14 14 14\n",
        "vn nan 0 0\nvn 0 0 0\n",
    ));
    for layer in ["beauty", "indirect"] {
        for c in ["R", "G"] {
            let name = format!("{layer}.{c}");
            let (a, b) = (mean(clean.channel(&name).unwrap()), mean(messy.channel(&name).unwrap()));
            eprintln!("bad geometry: {name} clean {a:.5} messy {b:.5} ({:+.2} %)", 100.0 * (b / a - 1.0));
            assert!((b / a - 1.0).abs() < 0.01, "{name}: {b} against {a} without the bad geometry");
        }
    }
}

/// Grazing light and grazing view: a floor of reflectance 0.5 under a directional light
/// 89.5° from its normal, seen by a camera 2 cm above it looking along it. Every floor
/// pixel's direct light is ρ/π·E·cos 89.5° exactly (no self-shadowing at grazing from
/// ray offsets, no light lost), every pixel finite. Measured: all 576 floor pixels
/// within 1e-6 of the closed form; the bound 0.5 %.
#[test]
fn grazing_light_and_grazing_view_keep_lamberts_cosine() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "floor.mtl", "newmtl floor\nKd 0.5 0.5 0.5\n");
    write(
        d.path(),
        "floor.obj",
        "mtllib floor.mtl\nv -10 0 -10\nv 10 0 -10\nv 10 0 10\nv -10 0 10\nusemtl floor\nf 1 4 3 2\n",
    );
    let theta = 89.5f64.to_radians();
    let (s, c) = (theta.sin(), theta.cos());
    write(
        d.path(),
        "scene.toml",
        &format!(
            "[[geometry]]\nobj = \"floor.obj\"\n[bake]\nsurfel_count = 20000\n\
             [[light]]\nkind = \"directional\"\ndirection = [{s}, {}, 0]\nirradiance = [3, 3, 3]\n",
            -c
        ),
    );
    let shots = "[[shot]]\nname = \"view\"\neye = [-9, 0.02, 0.3]\ntarget = [9, 0.0, -0.3]\nfov = 30\n\
                 width = 48\nheight = 24\nspp = 1\n";
    let img = bake_and_gather(d.path(), shots, &[]);
    let (direct, depth) = (img.channel("direct.R").unwrap(), img.channel("depth.Z").unwrap());
    let want = 0.5 / std::f64::consts::PI * 3.0 * c;
    let floor: Vec<f64> =
        direct.iter().zip(depth).filter(|(_, z)| z.is_finite() && **z > 0.0).map(|(&v, _)| f64::from(v)).collect();
    assert!(floor.len() > 200, "the floor fills the lower half: {} pixels", floor.len());
    let worst = floor.iter().map(|v| (v / want - 1.0).abs()).fold(0.0, f64::max);
    eprintln!("grazing: {} floor pixels, direct {want:.6} wanted, worst {:.4} %", floor.len(), 100.0 * worst);
    assert!(worst < 5e-3, "a floor pixel's direct light is {:.3} % off ρ/π·E·cosθ", 100.0 * worst);
}

/// A lamp 10⁶ times brighter than the rest: a closed room lit by a dim ceiling lamp
/// (Ke 1) and a small bright one low on a wall (Ke 10⁶). Light is linear, so
/// - every layer with both lamps is 10⁶ times the one with all emission scaled by 10⁻⁶
///   (the same samples, so only f32 rounding differs: measured within 1.3e-6; bound 1e-4),
///   and every pixel is finite at either scale;
/// - the mean of each layer with both lamps is the sum of the means with each alone
///   (measured within 1e-7 of the sum; bound 1e-3: each lamp's shadow rays are its own,
///   but light samples shared between lamps would shift their noise).
#[test]
fn a_lamp_a_million_times_brighter_keeps_light_linear() {
    let room = |dim: &str, bright: &str| {
        format!(
            "newmtl wall\nKd 0.6 0.6 0.6\nnewmtl dim\nKd 0 0 0\nKe {dim} {dim} {dim}\n\
             newmtl bright\nKd 0 0 0\nKe {bright} {bright} {bright}\n"
        )
    };
    let obj = "mtllib room.mtl\n\
        v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
        v -0.3 0.99 -0.3\nv 0.3 0.99 -0.3\nv 0.3 0.99 0.3\nv -0.3 0.99 0.3\n\
        v 0.99 -0.9 -0.1\nv 0.99 -0.9 0.1\nv 0.99 -0.7 0.1\nv 0.99 -0.7 -0.1\n\
        usemtl wall\n\
        f 1 2 3 4\nf 5 8 7 6\nf 1 5 6 2\nf 4 3 7 8\nf 1 4 8 5\nf 2 6 7 3\n\
        usemtl dim\nf 9 10 11 12\n\
        usemtl bright\nf 13 14 15 16\n";
    let shots = "[[shot]]\nname = \"view\"\neye = [-0.8, 0.2, 0.9]\ntarget = [0.5, -0.6, -0.5]\nfov = 75\n\
                 width = 32\nheight = 32\nspp = 2\n";
    let render = |dim: &str, bright: &str| {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "room.mtl", &room(dim, bright));
        write(d.path(), "room.obj", obj);
        write(d.path(), "scene.toml", "[[geometry]]\nobj = \"room.obj\"\n[bake]\nsurfel_count = 20000\n");
        bake_and_gather(d.path(), shots, &[])
    };
    let both = render("1", "1e6");
    let scaled = render("1e-6", "1");
    let (dim, bright) = (render("1", "0"), render("0", "1e6"));
    for layer in ["beauty", "direct", "indirect"] {
        let name = format!("{layer}.G");
        let (b, s) = (both.channel(&name).unwrap(), scaled.channel(&name).unwrap());
        let worst = b
            .iter()
            .zip(s)
            .map(|(&x, &y)| (f64::from(x) - 1e6 * f64::from(y)).abs() / (f64::from(x).abs() + 1e-30))
            .fold(0.0, f64::max);
        let (m_both, m_dim, m_bright) =
            (mean(b), mean(dim.channel(&name).unwrap()), mean(bright.channel(&name).unwrap()));
        let sum_error = (m_both - (m_dim + m_bright)).abs() / m_both;
        eprintln!("1e6 lamp {name}: scale error {worst:.2e}, superposition error {sum_error:.2e} (mean {m_both:.4e})");
        assert!(m_both > 1.0, "{name}: the bright lamp lights the room: {m_both}");
        assert!(worst < 1e-4, "{name}: ×10⁶ emission is not ×10⁶ light: {worst:.2e}");
        assert!(sum_error < 1e-3, "{name}: {m_both} against {m_dim} + {m_bright}");
    }
}

/// A face given twice with different triangulations (the floor as a quad and again as
/// four triangles fanned from its centre), which the duplicate check cannot see: the
/// region is sampled once and its area counted once, so the room renders as with one
/// floor (measured: indirect mean 0.31 % darker, beauty 0.09 %; bound 1 %; before,
/// the indirect light was 22.6 % brighter), and surfelize says what it found.
#[test]
fn a_face_given_twice_triangulated_differently_renders_like_it_once() {
    let render = |floor: &str| {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "room.mtl",
            "newmtl wall\nKd 0.7 0.7 0.7\nnewmtl red\nKd 0.8 0.1 0.1\nnewmtl lamp\nKd 0 0 0\nKe 15 15 15\n",
        );
        let obj = format!(
            "mtllib room.mtl\n\
             v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
             v -0.3 0.99 -0.3\nv 0.3 0.99 -0.3\nv 0.3 0.99 0.3\nv -0.3 0.99 0.3\nv 0 -1 0\n\
             usemtl wall\nf 1 2 3 4\nf 5 8 7 6\n{floor}\nf 4 3 7 8\nf 2 6 7 3\n\
             usemtl red\nf 1 4 8 5\nusemtl lamp\nf 9 10 11 12\n"
        );
        write(d.path(), "room.obj", &obj);
        write(d.path(), "scene.toml", "[[geometry]]\nobj = \"room.obj\"\n[bake]\nsurfel_count = 20000\n");
        let r = run("surfelize", &["scene.toml", "-o", "out"], d.path());
        assert_eq!(r.status, 0, "{}", r.stderr);
        let shots = "[[shot]]\nname = \"view\"\neye = [0.0, 0.0, 0.95]\ntarget = [-0.3, -0.5, -1.0]\nfov = 70\n\
                     width = 32\nheight = 32\nspp = 2\n";
        (bake_and_gather(d.path(), shots, &[]), r.stderr)
    };
    let (once, quiet) = render("f 1 5 6 2");
    let (twice, said) = render("f 1 5 6 2\nf 13 1 5\nf 13 5 6\nf 13 6 2\nf 13 2 1");
    assert!(!quiet.contains("coincident"), "{quiet}");
    assert!(said.contains("coincident faces") && said.contains("4.000000"), "{said}");
    for layer in ["beauty", "indirect"] {
        let name = format!("{layer}.G");
        let (a, b) = (mean(once.channel(&name).unwrap()), mean(twice.channel(&name).unwrap()));
        eprintln!("face given twice: {name} once {a:.5} twice {b:.5} ({:+.2} %)", 100.0 * (b / a - 1.0));
        assert!((b / a - 1.0).abs() < 0.01, "{name}: {b} against {a} with the face once");
    }
}
