//! gather end to end: outputs and their layers, determinism across thread counts, the
//! microbuffer view, make rerunning only gather when a camera changes, and bad input.

mod common;
use common::*;
use pbgi_formats::image_io;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, SystemTime};

const SHOTS: &str = "[[shot]]\nname = \"small\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 39.3\n\
width = 40\nheight = 32\nspp = 1\n\n[[shot]]\nname = \"side\"\neye = [0.6, 0.3, 0.9]\n\
target = [-0.3, -0.5, -0.4]\nfov = 60\nwidth = 24\nheight = 24\nspp = 1\n";

/// A small Cornell box in `dir/scene` (the project's OBJ, few surfels) with two tiny shots.
fn small_cornell(dir: &Path, surfels: u32) -> PathBuf {
    let scene = dir.join("scene");
    std::fs::create_dir_all(&scene).unwrap();
    for f in ["cornell-box.obj", "cornell-box.mtl"] {
        std::fs::copy(root().join("scenes/cornell-box").join(f), scene.join(f)).unwrap();
    }
    write(
        &scene,
        "scene.toml",
        &format!("[[geometry]]\nobj = \"cornell-box.obj\"\n[bake]\nsurfel_count = {surfels}\n"),
    );
    write(&scene, "shots.toml", SHOTS);
    scene
}

/// Renders shot `small` of `shots` from the bake in `dir/out` into `dir/OUT` with the
/// `extra` flags; returns its EXR and its stats.json.
fn render_small(dir: &Path, shots: &str, out: &str, extra: &[&str]) -> (image_io::ChannelImage, serde_json::Value) {
    std::fs::create_dir_all(dir.join(out)).unwrap();
    let mut args = vec!["out", "--shots", shots, "--shot", "small", "-q", "-o", out];
    args.extend_from_slice(extra);
    let r = run("gather", &args, dir);
    assert_eq!(r.status, 0, "{}", r.stderr);
    let stats =
        serde_json::from_str(&std::fs::read_to_string(dir.join(out).join("small.stats.json")).unwrap()).unwrap();
    (image_io::read_exr(&dir.join(out).join("small.exr")).unwrap(), stats)
}

#[test]
fn renders_every_layer_finite_and_the_same_bytes_whatever_the_thread_count() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 3000);
    bake(d.path(), "scene/scene.toml", "out");
    let render = |threads: &str, out: &str| {
        let r = run("gather", &["out", "--shots", "scene/shots.toml", "--threads", threads, "-o", out], d.path());
        assert_eq!(r.status, 0, "{}", r.stderr);
        assert!(r.stdout.contains("small 40x32 spp 1") && r.stdout.contains("side 24x24"), "{}", r.stdout);
    };
    std::fs::create_dir_all(d.path().join("two")).unwrap();
    render("1", "out");
    render("2", "two");
    for f in ["small.exr", "small.png", "side.exr"] {
        let (a, b) = (
            std::fs::read(d.path().join("out").join(f)).unwrap(),
            std::fs::read(d.path().join("two").join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs between 1 and 2 threads");
    }
    let img = image_io::read_exr(&d.path().join("out/small.exr")).unwrap();
    assert_eq!((img.width, img.height), (40, 32));
    for layer in ["beauty", "direct", "indirect", "albedo"] {
        for c in ["R", "G", "B"] {
            let name = format!("{layer}.{c}");
            let v = img.channel(&name).unwrap_or_else(|| panic!("no channel {name}"));
            assert!(v.iter().all(|x| x.is_finite() && *x >= 0.0), "{name} has a negative or non-finite pixel");
        }
    }
    for name in ["normal.X", "normal.Y", "normal.Z", "depth.Z", "ao.Y", "R", "G", "B"] {
        let v = img.channel(name).unwrap_or_else(|| panic!("no channel {name}"));
        assert!(v.iter().all(|x| x.is_finite()), "{name} has a non-finite pixel");
    }
    // The box is closed but for the camera's side, so indirect light reaches every pixel
    // that sees a wall; AO is a fraction.
    let indirect = img.channel("indirect.G").unwrap();
    assert!(indirect.iter().filter(|&&x| x > 0.0).count() > indirect.len() / 2);
    assert!(img.channel("ao.Y").unwrap().iter().all(|a| (0.0..=1.0).contains(a)));
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("out/small.stats.json")).unwrap()).unwrap();
    for key in ["seconds", "receivers", "nodes_visited_per_receiver", "splats_per_second", "parameters"] {
        assert!(stats.get(key).is_some(), "stats.json lacks {key}: {stats}");
    }
    assert!(stats["nodes_visited_per_receiver"]["max"].as_u64().unwrap() > 0);
}

#[test]
fn factorized_gather_is_deterministic_close_to_per_receiver_and_reports_its_clusters() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 3000);
    bake(d.path(), "scene/scene.toml", "out");
    let render = |out: &str, extra: &[&str]| render_small(d.path(), "scene/shots.toml", out, extra).0;
    let alone = render("alone", &["--per-receiver"]);
    let (shared1, stats) = render_small(d.path(), "scene/shots.toml", "f1", &["--factorized", "0.1", "--threads", "1"]);
    let _ = render("f2", &["--factorized", "0.1", "--threads", "2"]);
    let bytes = |o: &str| std::fs::read(d.path().join(o).join("small.exr")).unwrap();
    assert!(bytes("f1") == bytes("f2"), "factorized output differs between 1 and 2 threads");
    // Sharing the far field moves each shared splat by at most ε radians: the indirect
    // layer's mean stays within a few percent of per-receiver gathering.
    let mean = |img: &image_io::ChannelImage| {
        let v = img.channel("indirect.G").unwrap();
        v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
    };
    let (a, f) = (mean(&alone), mean(&shared1));
    assert!(a > 0.0 && ((f - a) / a).abs() < 0.05, "indirect mean per receiver {a}, factorized {f}");
    let fs = &stats["factorized"];
    assert!(fs["clusters"].as_u64().unwrap() > 0, "{stats}");
    assert!(fs["receivers_per_cluster"].as_f64().unwrap() > 1.0, "{stats}");
    assert!(fs["shared_splats"].as_u64().unwrap() > 0, "{stats}");
    let r = run("gather", &["out", "--shots", "scene/shots.toml", "--factorized", "2", "-q"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("--factorized"), "{}", r.stderr);
}

#[test]
fn interpolated_gather_is_deterministic_close_to_gathering_every_receiver_and_tightens_with_its_tolerance() {
    let d = tempfile::tempdir().unwrap();
    // Surfels much smaller than a pixel's footprint, as in production: with 3000 the
    // near field changes from pixel to pixel and neighbours rarely agree.
    small_cornell(d.path(), 40_000);
    bake(d.path(), "scene/scene.toml", "out");
    // Big enough that most pixels are inside a wall, not on its edges.
    write(
        &d.path().join("scene"),
        "front.toml",
        "[[shot]]\nname = \"small\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 39.3\nwidth = 96\nheight = 96\nspp = 1\n",
    );
    let render = |out: &str, extra: &[&str]| {
        let (image, stats) = render_small(d.path(), "scene/front.toml", out, extra);
        (image.channel("indirect.G").unwrap().to_vec(), stats["interpolated_receivers"].as_u64().unwrap())
    };
    // Per receiver, a gathered pixel is gathered exactly as when every one is.
    let (every, none) = render("every", &["--per-receiver", "--no-interpolation"]);
    assert_eq!(none, 0);
    let (loose, loose_count) = render("loose", &["--per-receiver", "--interpolation", "0.1"]);
    let (tight, tight_count) = render("tight", &["--per-receiver", "--interpolation", "0.01"]);
    // 96×96 pixels, most of them between gathered neighbours; with 40 k surfels, a
    // good part of those agree within 10 %.
    assert!(loose_count > 2000, "{loose_count} receivers interpolated at 10 %");
    assert!(tight_count < loose_count, "{tight_count} at 1 % against {loose_count} at 10 %");
    // Every pixel is either gathered (equal to gathering all) or interpolated from the
    // cell of the spacing grid it lies in: within the range of the gathered values over
    // that cell, corners and edges included (tiles are 16 pixels; the spacing is 4).
    let spacing = pbgi::render::InterpolationSpacing::DEFAULT.pixels() as usize;
    let value = |img: &[f32], x: usize, y: usize| img[y * 96 + x];
    let cell = |c: usize| {
        let start = c - c % spacing;
        start..=(start + spacing).min(c - c % 16 + 15)
    };
    for img in [&loose, &tight] {
        let mut between = 0;
        for y in 0..96 {
            for x in 0..96 {
                let got = value(img, x, y);
                if got == value(&every, x, y) {
                    continue;
                }
                let neighbours: Vec<f32> = cell(y)
                    .flat_map(|ny| cell(x).map(move |nx| (nx, ny)))
                    .map(|(nx, ny)| value(&every, nx, ny))
                    .collect();
                let (lo, hi) = neighbours.iter().fold((f32::INFINITY, 0.0f32), |(lo, hi), &v| (lo.min(v), hi.max(v)));
                assert!(got >= lo * (1.0 - 1e-5) && got <= hi * (1.0 + 1e-5), "({x}, {y}): {got} outside [{lo}, {hi}]");
                between += 1;
            }
        }
        assert!(between > 0);
    }
    let mean = |img: &[f32]| img.iter().map(|&v| f64::from(v)).sum::<f64>() / img.len() as f64;
    let (m_every, m_loose) = (mean(&every), mean(&loose));
    assert!(((m_loose - m_every) / m_every).abs() < 0.01, "indirect mean {m_loose} against {m_every}");
    // The default (factorized and interpolated, results put back through the gathered
    // subset's indices) keeps the mean, and is deterministic across thread counts.
    let (default, default_count) = render("default1", &["--threads", "1"]);
    assert!(default_count > 1000, "{default_count} receivers interpolated by default");
    let m_default = mean(&default);
    assert!(((m_default - m_every) / m_every).abs() < 0.03, "indirect mean {m_default} against {m_every}");
    let (_, stats) = render_small(d.path(), "scene/front.toml", "default2", &["--threads", "2"]);
    // Receivers of the later passes join the cluster cuts of earlier ones.
    let joined = stats["factorized"]["joined_receivers"].as_u64().unwrap();
    assert!(joined > 0, "{joined} receivers joined a kept cut: {stats}");
    let bytes = |o: &str| std::fs::read(d.path().join(o).join("small.exr")).unwrap();
    assert!(bytes("default1") == bytes("default2"), "interpolated output differs between 1 and 2 threads");
    let r = run("gather", &["out", "--shots", "scene/front.toml", "--interpolation", "2", "-q"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("--interpolation"), "{}", r.stderr);
}

#[test]
fn scene_toml_sets_the_interpolation_and_the_command_line_overrides_it() {
    let d = tempfile::tempdir().unwrap();
    let scene = small_cornell(d.path(), 20_000);
    write(
        &scene,
        "scene.toml",
        "[[geometry]]\nobj = \"cornell-box.obj\"\n[bake]\nsurfel_count = 20000\n[gather]\ninterpolation = 0\n",
    );
    bake(d.path(), "scene/scene.toml", "out");
    let interpolated = |extra: &[&str]| {
        let (_, stats) = render_small(d.path(), "scene/shots.toml", "out", extra);
        (stats["interpolated_receivers"].as_u64().unwrap(), stats["parameters"]["interpolation"].clone())
    };
    assert_eq!(interpolated(&[]), (0, serde_json::Value::Null), "interpolation = 0 gathers every receiver");
    let (count, tolerance) = interpolated(&["--interpolation", "1"]);
    assert!(count > 0 && tolerance.as_f64() == Some(1.0), "{count} interpolated at {tolerance}");
}

#[test]
fn writes_the_microbuffer_a_pixel_sees() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 2000);
    bake(d.path(), "scene/scene.toml", "out");
    let r = run(
        "gather",
        &["out", "--shots", "scene/shots.toml", "--shot", "small", "--microbuffer", "20,16", "-q"],
        d.path(),
    );
    assert_eq!(r.status, 0, "{}", r.stderr);
    let mb = image_io::read_exr(&d.path().join("out/small.mb-20-16.exr")).unwrap();
    assert_eq!((mb.width, mb.height), (16, 16), "the default R");
    // The centre pixel sees the back wall; its receiver's hemisphere is mostly covered.
    let cover = mb.channel("coverage.Y").unwrap();
    assert!(cover.iter().sum::<f32>() > 0.5 * cover.len() as f32);
    assert!(d.path().join("out/small.mb-20-16.png").exists());
    // The layers before compositing, texel for texel with the composite: where a texel
    // has only its front layer, what it holds is that layer's energy and coverage.
    let layer = |name: &str| mb.channel(name).unwrap_or_else(|| panic!("no channel {name}"));
    let (front_g, front_c) = (layer("front.G"), layer("front_coverage.Y"));
    let (second_c, behind_c) = (layer("second_coverage.Y"), layer("behind_coverage.Y"));
    let hidden_c = layer("hidden_coverage.Y");
    for name in ["second.G", "second_depth.Z", "second_nested.Y", "behind.G", "hidden.G"] {
        assert!(layer(name).iter().all(|v| v.is_finite()), "{name}");
    }
    let g = mb.channel("G").unwrap();
    let alone: Vec<usize> = (0..g.len())
        .filter(|&i| second_c[i] == 0.0 && behind_c[i] == 0.0 && hidden_c[i] == 0.0 && front_c[i] > 0.0)
        .collect();
    assert!(!alone.is_empty() && alone.len() < g.len(), "{} of {} texels hold their front alone", alone.len(), g.len());
    for &i in &alone {
        assert!((g[i] - front_g[i]).abs() < 1e-6 && (cover[i] - front_c[i]).abs() < 1e-6, "texel {i}");
    }
    // Beside it, the same receiver's view by ray casting: what the gathered buffer
    // should hold, close to it texel by texel in the sum.
    let truth = image_io::read_exr(&d.path().join("out/small.mb-20-16.truth.exr")).unwrap();
    let (g, t, diff) = (mb.channel("G").unwrap(), truth.channel("G").unwrap(), truth.channel("diff.G").unwrap());
    let (sum_g, sum_t) = (g.iter().sum::<f32>(), t.iter().sum::<f32>());
    assert!(sum_t > 0.0 && (sum_g / sum_t - 1.0).abs() < 0.25, "gathered {sum_g} against ray-cast {sum_t}");
    assert!(g.iter().zip(t).zip(diff).all(|((a, b), d)| (a - b - d).abs() < 1e-5), "diff.G is gathered − ray-cast");
    assert!(d.path().join("out/small.mb-20-16.truth.png").exists());
    assert!(!d.path().join("out/side.exr").exists(), "--shot renders only that shot");
    let r =
        run("gather", &["out", "--shots", "scene/shots.toml", "--shot", "small", "--microbuffer", "40,3"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("outside the 40x32 image"), "{}", r.stderr);
}

#[test]
fn audit_checks_gathering_against_ray_casting_pixel_by_pixel_and_renders_nothing() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 4000);
    bake(d.path(), "scene/scene.toml", "out");
    let audit = |shots: &str, shot: &str, n: &str, threads: &str| {
        let r = run(
            "gather",
            &["out", "--shots", shots, "--shot", shot, "--audit", n, "--threads", threads, "-o", "a"],
            d.path(),
        );
        assert_eq!(r.status, 0, "{}", r.stderr);
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.path().join(format!("a/{shot}.audit.json"))).unwrap())
                .unwrap();
        (json, r)
    };
    let rgb =
        |v: &serde_json::Value| -> Vec<f64> { v.as_array().unwrap().iter().map(|c| c.as_f64().unwrap()).collect() };
    let level = |v: &serde_json::Value| rgb(v).iter().sum::<f64>() / 3.0;
    let (one, r) = audit("scene/shots.toml", "small", "4", "1");
    assert!(r.stdout.contains("small audit, 12 receivers at 4x4 pixels"), "{}", r.stdout);
    assert!(r.stdout.contains("gathered / ray-cast irradiance") && r.stdout.contains("small.audit.json"));
    // Of the 40×32 shot's 4×4 cell centres (x 5, 15, 25, 35; y 4, 12, 20, 28), the
    // column x = 35 looks past the box's right edge: 12 see a surface, each lit.
    let samples = one["samples"].as_array().unwrap();
    assert_eq!((one["receivers"].as_u64(), one["unlit_receivers"].as_u64()), (Some(12), Some(0)));
    assert_eq!(one["grid"], serde_json::json!([4, 4]));
    let pixels: Vec<(u64, u64)> =
        samples.iter().map(|s| (s["pixel"][0].as_u64().unwrap(), s["pixel"][1].as_u64().unwrap())).collect();
    let expected: Vec<(u64, u64)> = [4, 12, 20, 28].iter().flat_map(|&y| [5, 15, 25].map(|x| (x, y))).collect();
    assert_eq!(pixels, expected, "row by row");
    for s in samples {
        for key in ["gathered", "ray_cast"] {
            let c = rgb(&s[key]);
            assert!(c.len() == 3 && c.iter().all(|v| v.is_finite() && *v > 0.0), "{key} {c:?}");
        }
        // Where the receiver is, to find where light goes missing or leaks: inside the
        // scene's bounds, with a unit normal.
        let (p, n) = (rgb(&s["position"]), rgb(&s["normal"]));
        assert!(p.len() == 3 && p.iter().all(|v| v.is_finite() && v.abs() < 100.0), "position {p:?}");
        assert!((n.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-4, "normal {n:?}");
    }
    // Two computations, not one value twice: they differ by the microbuffer's error, which
    // over the box is a few per cent (measured: 0.959 in all).
    assert!(samples.iter().all(|s| s["gathered"] != s["ray_cast"]));
    let ratio = one["ratio_of_sums"].as_f64().unwrap();
    assert!((0.85..1.15).contains(&ratio) && (ratio - 1.0).abs() > 1e-4, "gathered / ray-cast {ratio}");
    // The median is one receiver's ratio (of the 12 listed).
    let ratios: Vec<f64> = samples.iter().map(|s| level(&s["gathered"]) / level(&s["ray_cast"])).collect();
    let median = one["median_ratio"].as_f64().unwrap();
    assert!(ratios.iter().any(|r| (r - median).abs() < 1e-6), "median {median} of {ratios:?}");
    // Each sample is what --microbuffer X,Y prints for that pixel's receiver.
    let r =
        run("gather", &["out", "--shots", "scene/shots.toml", "--shot", "small", "--microbuffer", "15,12"], d.path());
    assert_eq!(r.status, 0, "{}", r.stderr);
    let sample = samples.iter().find(|s| s["pixel"] == serde_json::json!([15, 12])).unwrap();
    let printed = |key: &str| -> Vec<f64> {
        let rest = &r.stdout[r.stdout.find(key).unwrap_or_else(|| panic!("{}", r.stdout)) + key.len()..];
        rest.split_whitespace().take(3).map(|v| v.trim_end_matches(',').parse::<f64>().unwrap()).collect()
    };
    for (key, field) in [("gathered irradiance ", "gathered"), ("ray-cast ", "ray_cast")] {
        // Printed to 4 decimals: within 5e-5 per channel.
        let json = rgb(&sample[field]);
        let close = printed(key).iter().zip(&json).all(|(p, j)| (p - j).abs() < 6e-5);
        assert!(close, "{key}: {:?} against {json:?}", printed(key));
    }
    // Whatever the thread count, the same samples; and no image, since nothing rendered.
    assert_eq!(audit("scene/shots.toml", "small", "4", "2").0["samples"], one["samples"]);
    assert!(!d.path().join("a/small.exr").exists() && !d.path().join("a/small.stats.json").exists());

    // A grid finer than the image takes each pixel once; a view of nothing warns.
    write(
        d.path(),
        "tiny.toml",
        "[[shot]]\nname = \"tiny\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 0]\nfov = 20\nwidth = 3\nheight = 2\nspp = 1\n\n\
         [[shot]]\nname = \"away\"\neye = [0, 0, 3.9]\ntarget = [0, 0, 9]\nfov = 20\nwidth = 4\nheight = 4\nspp = 1\n",
    );
    let (tiny, _) = audit("tiny.toml", "tiny", "64", "2");
    assert_eq!(tiny["grid"], serde_json::json!([3, 2]));
    let pixels: Vec<serde_json::Value> =
        tiny["samples"].as_array().unwrap().iter().map(|s| s["pixel"].clone()).collect();
    assert_eq!(serde_json::Value::Array(pixels), serde_json::json!([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]));
    let (away, r) = audit("tiny.toml", "away", "2", "1");
    assert!(r.stderr.contains("none of the 4 audited pixels sees a surface"), "{}", r.stderr);
    assert!(r.stdout.contains("irradiance n/a (sums)"), "{}", r.stdout);
    assert_eq!((away["receivers"].as_u64(), away["ratio_of_sums"].is_null()), (Some(0), true));

    // `make audit` runs it for each shot (here the one SHOT names) into the bake's folder.
    let (status, log) = make(d.path(), &["audit", "SHOT=small", "AUDIT_N=2"]);
    assert_eq!(status, 0, "{log}");
    assert!(log.contains("small audit, ") && log.contains("at 2x2 pixels") && !log.contains("side audit"), "{log}");
    assert!(d.path().join("out/small.audit.json").exists());
    // An audit is not a render: it takes no reference, microbuffer view or render setting.
    for extra in [
        &["--microbuffer", "1,1"][..],
        &["--reference", "x.exr"][..],
        &["--no-indirect"][..],
        &["--spp", "4"][..],
        &["--per-receiver"][..],
        &["--factorized", "0.1"][..],
        &["--interpolation", "0.1"][..],
        &["--no-interpolation"][..],
        &["--interpolation-spacing", "8"][..],
        &["--exposure", "2"][..],
    ] {
        let mut args = vec!["out", "--shots", "scene/shots.toml", "--audit", "2"];
        args.extend_from_slice(extra);
        let r = run("gather", &args, d.path());
        assert_eq!(r.status, 2, "{extra:?}: {}", r.stderr);
        assert!(r.stderr.contains("cannot be used with"), "{extra:?}: {}", r.stderr);
    }
    for bad in ["0", "65", "x"] {
        let r = run("gather", &["out", "--shots", "scene/shots.toml", "--audit", bad], d.path());
        assert_eq!(r.status, 2, "--audit {bad}: {}", r.stderr);
        assert!(r.stderr.contains("--audit"), "{}", r.stderr);
    }
}

#[test]
fn refuses_unknown_shots_flags_and_trees_of_another_scene() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 1000);
    bake(d.path(), "scene/scene.toml", "out");
    let r = run("gather", &["out", "--shots", "scene/shots.toml", "--shot", "top"], d.path());
    assert_clean_failure(&r, "shots.toml", "no shot named `top` (shots: small, side)");
    let r = run("gather", &["out", "--shots", "scene/shots.toml", "--max-solid-angel", "0.1"], d.path());
    assert_ne!(r.status, 0);
    assert!(r.stderr.contains("--max-solid-angel"), "{}", r.stderr);
    let r = run("gather", &["out", "--shots", "scene/shots.toml", "--microbuffer", "3;4"], d.path());
    assert_clean_failure(&r, "--microbuffer", "expected X,Y");
    // A spacing that is no power of two up to a tile is refused with the list the help
    // shows, both from InterpolationSpacing::choices().
    let choices = pbgi::render::InterpolationSpacing::choices();
    let r = run("gather", &["out", "--shots", "scene/shots.toml", "--interpolation-spacing", "3"], d.path());
    assert_clean_failure(&r, "--interpolation-spacing", &format!("not one of {choices}"));
    let help = run("gather", &["--help"], d.path());
    assert_eq!(help.status, 0, "{}", help.stderr);
    assert!(help.stdout.contains(&format!("refined by halves ({choices})")), "{}", help.stdout);
    // A tree baked from another scene (more surfels) is refused by fingerprint.
    std::fs::create_dir_all(d.path().join("other")).unwrap();
    write(
        &d.path().join("scene"),
        "other.toml",
        "[[geometry]]\nobj = \"cornell-box.obj\"\n[bake]\nsurfel_count = 1200\n",
    );
    bake(d.path(), "scene/other.toml", "other");
    std::fs::copy(d.path().join("other/tree.pbgi"), d.path().join("out/tree.pbgi")).unwrap();
    let r = run("gather", &["out", "--shots", "scene/shots.toml"], d.path());
    assert_clean_failure(&r, "tree.pbgi", "build-tree");
    assert!(!d.path().join("out/small.exr").exists(), "no output on failure");
}

#[test]
fn the_scene_format_document_lists_the_interpolation_spacings_gather_takes() {
    // The document is static text: this keeps its list the one the help and the
    // refusal show, InterpolationSpacing::choices().
    let choices = pbgi::render::InterpolationSpacing::choices();
    let doc = std::fs::read_to_string(root().join("docs/scene-format.md")).unwrap();
    assert!(doc.contains(&format!("`--interpolation-spacing N`: {choices})")), "docs/scene-format.md: {choices}");
}

/// `make` on the scratch scene with the test's binaries (-o: never rebuild them).
fn make(dir: &Path, args: &[&str]) -> (i32, String) {
    let bin = bin("gather").parent().unwrap().to_owned();
    let mut cmd = Command::new("make");
    cmd.arg("-C").arg(root()).arg("--no-print-directory");
    cmd.arg(format!("SCENE_DIR={}", dir.join("scene").display()));
    cmd.arg(format!("OUT={}", dir.join("out").display()));
    cmd.arg(format!("BIN={}", bin.display()));
    for b in ["surfelize", "bake-direct", "build-tree", "gather", "pbgi-dump", "pbgi-reference", "pbgi-compare"] {
        cmd.arg("-o").arg(bin.join(b));
    }
    let out = cmd.args(args).output().expect("make runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

/// Sets every file under `dir` to one time in the past, then `edited` to a later one
/// (still past: make warns of clock skew at future times): only `edited` is newer.
fn edit(dir: &Path, edited: &str) {
    let set =
        |path: &Path, t: SystemTime| std::fs::File::options().append(true).open(path).unwrap().set_modified(t).unwrap();
    let now = SystemTime::now();
    for f in files_under(dir) {
        set(&f, now - Duration::from_secs(100));
    }
    set(&dir.join(edited), now - Duration::from_secs(50));
}

#[test]
fn make_reruns_only_gather_when_a_camera_changes() {
    let d = tempfile::tempdir().unwrap();
    small_cornell(d.path(), 1000);
    let (status, log) = make(d.path(), &["render"]);
    assert_eq!(status, 0, "{log}");
    assert!(d.path().join("out/small.exr").exists() && d.path().join("out/side.exr").exists(), "{log}");
    let (status, log) = make(d.path(), &["-q", "render"]);
    assert_eq!(status, 0, "everything is up to date after a render:\n{log}");

    // With a reference rendered since the scene last changed, gather reports its error
    // against it; a stale one (the cameras edited since) is left out.
    let (status, log) = make(d.path(), &["reference", "SHOT=small", "REF_SPP=1"]);
    assert_eq!(status, 0, "{log}");
    let tree = d.path().join("out/tree.pbgi").display().to_string();
    let plan_of = |shot: &str| {
        let (_, plan) = make(d.path(), &["-n", "-W", &tree, "render"]);
        plan.lines()
            .find(|l| l.contains(&format!("--shot {shot}")))
            .map(str::to_owned)
            .unwrap_or_else(|| panic!("{plan}"))
    };
    let small_ref = d.path().join("out/small.ref.exr").display().to_string();
    assert!(plan_of("small").ends_with(&format!("--reference-if-fits {small_ref}")), "{}", plan_of("small"));
    assert!(!plan_of("side").contains("--reference"), "side has no reference: {}", plan_of("side"));
    // gather checks the fit itself: 1 spp is too few to compare with, so it warns and
    // renders as without it.
    let r = run(
        "gather",
        &["out", "--shots", "scene/shots.toml", "--shot", "small", "--reference-if-fits", &small_ref],
        d.path(),
    );
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stderr.contains("not compared with a reference") && r.stderr.contains("fewer than 64"), "{}", r.stderr);
    // --reference is strict: one of another size fails before anything is written.
    for f in ["side.exr", "side.png", "side.stats.json"] {
        std::fs::remove_file(d.path().join("out").join(f)).unwrap();
    }
    let r =
        run("gather", &["out", "--shots", "scene/shots.toml", "--shot", "side", "--reference", &small_ref], d.path());
    assert_clean_failure(&r, "small.ref.exr", "the shot side is 24x24");
    assert!(!["side.exr", "side.png", "side.stats.json"].iter().any(|f| d.path().join("out").join(f).exists()));
    // A geometry edit makes the reference stale as well.
    edit(d.path(), "scene/cornell-box.obj");
    assert!(!plan_of("small").contains("--reference"), "stale after the OBJ changed: {}", plan_of("small"));

    edit(d.path(), "scene/shots.toml");
    let (status, plan) = make(d.path(), &["-n", "render"]);
    assert_eq!(status, 0, "{plan}");
    let commands: Vec<&str> = plan.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(commands.len(), 2, "one gather per shot:\n{plan}");
    assert!(commands.iter().all(|l| l.contains("/gather ")), "only gather reruns:\n{plan}");
    assert!(commands.iter().all(|l| !l.contains("--reference")), "the reference is stale:\n{plan}");
    let (_, plan) = make(d.path(), &["-n", "render", "SHOT=side"]);
    assert!(plan.contains("--shot side") && !plan.contains("--shot small"), "{plan}");

    // (Run for real: `make -n` does not follow a grouped target's dependents.)
    edit(d.path(), "scene/scene.toml");
    let (status, log) = make(d.path(), &["render"]);
    assert_eq!(status, 0, "{log}");
    for stage in ["/surfelize ", "/bake-direct ", "/build-tree ", "/gather "] {
        assert!(log.contains(stage), "a scene edit reruns {stage}:\n{log}");
    }
}
