//! `make bench`: throughput and latency figures of the pipeline, printed as a table with
//! the goals beside them. Timings are medians of repeated runs in one process; compare
//! them as ratios on the same machine.
//!
//! Uses Sponza from ../shared/scenes when present (as the issues ask), the Cornell box
//! otherwise.

use pbgi::surfelize::{SurfelDensity, SurfelizeParams, surfelize};
use pbgi::texture::Shading;
use pbgi_formats::container::{InputRecord, Provenance};
use pbgi_formats::surfels_archive::{self, SurfelInfo, SurfelsArchive};
use pbgi_formats::{Archive, Fingerprint, OpenOptions, scene_load};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Records the wall time of each phase an algorithm reports.
struct PhaseTimer {
    phases: std::sync::Mutex<Vec<(String, Instant)>>,
}

impl PhaseTimer {
    fn new() -> Self {
        PhaseTimer { phases: std::sync::Mutex::new(Vec::new()) }
    }

    /// `name time, …` of the phases so far, ending now.
    fn report(&self) -> String {
        let phases = self.phases.lock().expect("timer lock");
        let now = Instant::now();
        (0..phases.len())
            .map(|i| {
                let end = phases.get(i + 1).map_or(now, |p| p.1);
                format!("{} {:.2}s", phases[i].0, (end - phases[i].1).as_secs_f64())
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl pbgi::progress::Progress for PhaseTimer {
    fn phase(&self, name: &str, _total: u64) {
        self.phases.lock().expect("timer lock").push((name.to_owned(), Instant::now()));
    }
    fn advance(&self, _units: u64) {}
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let r = f();
    (r, t.elapsed().as_secs_f64())
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_owned()
}

/// A scene.toml for Sponza in a scratch folder, or the Cornell box.
fn bench_scene(scratch: &Path) -> (String, PathBuf) {
    let sponza = root().join("../shared/scenes/sponza-dabrovic/sponza.obj");
    if sponza.exists() {
        let toml = scratch.join("scene.toml");
        let obj = sponza.canonicalize().expect("sponza path");
        // The standard Sponza light of ../shared/scenes/sponza-dabrovic/README.md plus a sky.
        let lights = "[[light]]\nkind = \"quad\"\ncorner = [-2, 30, 8]\nedge_u = [4, 0, 0]\nedge_v = [0, 0, 4]\n\
                      radiance = [500, 470, 420]\n\n[[light]]\nkind = \"sky\"\nradiance = [0.4, 0.5, 0.7]\n";
        std::fs::write(&toml, format!("[[geometry]]\nobj = {:?}\n{lights}", obj.display().to_string()))
            .expect("write scene.toml");
        ("sponza".into(), toml)
    } else {
        eprintln!("note: ../shared/scenes/sponza-dabrovic not found; benchmarking the Cornell box instead");
        ("cornell-box".into(), root().join("scenes/cornell-box/scene.toml"))
    }
}

/// A baked, tree-built cloud of `count` surfels over `scene`, ready to gather from.
struct Baked {
    surfels: pbgi::surfelize::SurfelColumns,
    tree: pbgi::octree::Tree,
    seconds: f64,
}

fn bake_for_gather(scene: &pbgi::scene::Scene, caster: &pbgi::raycast::RayCaster<'_>, count: u64) -> Baked {
    let started = Instant::now();
    let params = SurfelizeParams { density: SurfelDensity::Count(count), ..SurfelizeParams::default() };
    let (surfels, _) =
        surfelize(scene.mesh.view(), Some(caster), &Shading::new(&scene.materials, &[]), &params, &PhaseTimer::new())
            .expect("surfelize");
    let lights = pbgi::direct_light::LightSet::collect(scene.mesh.view(), &scene.materials, &scene.lights);
    let bake = pbgi::bake::BakeParams { counts: pbgi::direct_light::SampleCounts { light: 8, sky: 8 }, seed: 1 };
    let (direct, _) =
        pbgi::bake::bake_direct(caster, &lights, surfels.view(), &scene.materials, &bake, &PhaseTimer::new());
    let pieces = pbgi::components::triangle_components(&scene.mesh.positions);
    let surfel_pieces = pbgi::components::surfel_pieces(&pieces, &surfels.triangle).expect("surfels on the scene");
    let tree = pbgi::octree::build(
        surfels.view(),
        &direct.radiance,
        direct.emission.as_deref(),
        Some(&surfel_pieces),
        &pbgi::octree::TreeParams::default(),
        &PhaseTimer::new(),
    );
    Baked { surfels, tree, seconds: started.elapsed().as_secs_f64() }
}

/// Calls `f` with the scene as gather reads it (lights, untextured materials, the baked
/// tree) and its light set.
fn with_scene_refs<R>(
    scene: &pbgi::scene::Scene,
    caster: &pbgi::raycast::RayCaster<'_>,
    baked: &Baked,
    f: impl FnOnce(&pbgi::render::SceneRefs<'_>, &pbgi::direct_light::LightSet) -> R,
) -> R {
    let lights = pbgi::direct_light::LightSet::collect(scene.mesh.view(), &scene.materials, &scene.lights);
    let view = baked.tree.view();
    let tree = pbgi::gather::GatherTree::new(&view);
    let refs = pbgi::render::SceneRefs {
        caster,
        lights: &lights,
        materials: &scene.materials,
        textures: &[],
        tree: Some(&tree),
    };
    f(&refs, &lights)
}

/// One render at 1 sample per pixel; prints time, receivers and splat rate.
fn gather_run(
    label: &str,
    scene: &pbgi::scene::Scene,
    caster: &pbgi::raycast::RayCaster<'_>,
    baked: &Baked,
    camera: &pbgi::camera::Camera,
    params: &pbgi::render::RenderParams,
    goal: &str,
) -> f64 {
    with_scene_refs(scene, caster, baked, |refs, _| {
        let runs = if camera.width * camera.height > 400_000 { 1 } else { 3 };
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..runs {
            let ((_, stats), s) = time(|| pbgi::render::render(refs, camera, params, &pbgi::progress::Silent));
            times.push(s);
            last = Some(stats);
        }
        let stats = last.expect("a run");
        let t = median(times);
        let g = &stats.gather;
        let splat_rate = g.splats() as f64 / (stats.gather_thread_s / rayon::current_num_threads() as f64).max(1e-9);
        println!(
            "gather {label} {}x{} spp 1: {:.2} s (median of {runs}){goal}; {:.2} receivers/pixel, {:.1} µs/receiver (thread time), {:.0} nodes/receiver, {:.1} M splats/s   goal >= 50 M/s",
            camera.width,
            camera.height,
            t,
            g.receivers as f64 / f64::from(camera.width * camera.height),
            stats.gather_thread_s / g.receivers.max(1) as f64 * 1e6,
            g.nodes_visited as f64 / g.receivers.max(1) as f64,
            splat_rate / 1e6
        );
        let f = &stats.factorized;
        if f.clusters > 0 {
            println!(
                "    {} cluster cuts, {:.1} members each; {:.0} % of gathered receivers joined a kept cut",
                f.clusters,
                f.members_per_cluster(),
                100.0 * f.joined as f64 / g.receivers.max(1) as f64
            );
        }
        t
    })
}

/// Flicker of a 10-frame camera move (2 cm sideways per frame) at 128² (or the side
/// `PBGI_FLICKER_SIZE` names), per-receiver, factorized and by default (factorized and
/// interpolated), against path-traced frames of the same path length, at 1 spp and then
/// at 4 and 16; at 1 spp also per receiver and interpolated, the default's counterpart
/// without sharing (measured: the same as per receiver alone, 0.0388).
/// `PBGI_FLICKER_QUICK` set: the four at 1 spp alone, in about a minute and a half.
fn flicker_bench(scene: &pbgi::scene::Scene, caster: &pbgi::raycast::RayCaster<'_>, baked: &Baked) {
    use glam::Vec3;
    use pbgi::camera::Camera;
    let size: usize =
        std::env::var("PBGI_FLICKER_SIZE").ok().and_then(|s| s.parse().ok()).filter(|&s| s > 0).unwrap_or(128);
    with_scene_refs(scene, caster, baked, |refs, lights| {
        let camera = |t: usize| {
            let eye = Vec3::new(-0.09 + 0.02 * t as f32, 0.0, 3.9);
            Camera::look_at(eye, eye - Vec3::new(0.0, 0.0, 3.9), Vec3::Y, 39.3077, size as u32, size as u32)
        };
        let sampler = pbgi::path_tracer::LightSampler::new(lights, caster, 2.0);
        let tracer = pbgi::path_tracer::Tracer {
            caster,
            materials: &scene.materials,
            textures: &[],
            sampler,
            params: pbgi::path_tracer::TraceParams { max_depth: Some(3), seed: 3 },
        };
        let spp = 512;
        let reference: Vec<Vec<Vec3>> = (0..10)
            .map(|t| {
                let c = camera(t);
                let mut sums = vec![pbgi::path_tracer::PixelSum::default(); size * size];
                pbgi::path_tracer::render_pass(&tracer, &c, 0, spp, &mut sums);
                sums.iter().map(|s| s.indirect / spp as f32).collect()
            })
            .collect();
        let frames = |params: &pbgi::render::RenderParams| -> Vec<Vec<Vec3>> {
            (0..10)
                .map(|t| pbgi::render::render(refs, &camera(t), params, &pbgi::progress::Silent).0.indirect)
                .collect()
        };
        let alone = pbgi::render::RenderParams { spp: 1, factorized: None, interpolation: None, ..Default::default() };
        let shared = pbgi::render::RenderParams { factorized: Some(Default::default()), ..alone };
        let default = pbgi::render::RenderParams { spp: 1, ..Default::default() };
        // Per receiver but interpolated as the default is: the default's like-for-like
        // counterpart, the mode switch alone.
        let alone_interpolated = pbgi::render::RenderParams { factorized: None, ..default };
        let (f_alone, f_shared, f_default) = (frames(&alone), frames(&shared), frames(&default));
        let f_alone_interpolated = frames(&alone_interpolated);
        // PBGI_FLICKER_QUICK: the four modes at 1 spp alone, against one reference.
        if std::env::var_os("PBGI_FLICKER_QUICK").is_some() {
            println!(
                "flicker of the indirect layer, Cornell box {size}², 10 frames, 1 spp: per-receiver {:.4}, factorized {:.4}, default {:.4}, per-receiver interpolated {:.4}; against the per-receiver frames: factorized {:.4}, default {:.4}",
                pbgi::metrics::flicker(&f_alone, &reference),
                pbgi::metrics::flicker(&f_shared, &reference),
                pbgi::metrics::flicker(&f_default, &reference),
                pbgi::metrics::flicker(&f_alone_interpolated, &reference),
                pbgi::metrics::flicker(&f_shared, &f_alone),
                pbgi::metrics::flicker(&f_default, &f_alone)
            );
            return;
        }
        // Flicker against the parallax tolerance ε (the default is FactorParams's).
        let by_parallax: Vec<String> = [0.05f32, 0.1, 0.4]
            .iter()
            .map(|&parallax| {
                let f = pbgi::factorized::FactorParams { parallax, ..Default::default() };
                let p = pbgi::render::RenderParams { factorized: Some(f), ..alone };
                format!("ε {parallax}: {:.4}", pbgi::metrics::flicker(&frames(&p), &reference))
            })
            .collect();
        // And against the interpolation tolerance (the default's is DEFAULT_INTERPOLATION_TOLERANCE).
        let by_tolerance: Vec<String> = [0.05f32, 0.1, 0.3]
            .iter()
            .map(|&tolerance| {
                let p = pbgi::render::RenderParams { interpolation: Some(tolerance), ..default };
                format!("tolerance {tolerance}: {:.4}", pbgi::metrics::flicker(&frames(&p), &reference))
            })
            .collect();
        // The reference's own noise sets a floor: two references of different seeds.
        let tracer2 = pbgi::path_tracer::Tracer {
            params: pbgi::path_tracer::TraceParams { max_depth: Some(3), seed: 4 },
            ..tracer
        };
        let reference2: Vec<Vec<Vec3>> = (0..10)
            .map(|t| {
                let mut sums = vec![pbgi::path_tracer::PixelSum::default(); size * size];
                pbgi::path_tracer::render_pass(&tracer2, &camera(t), 0, spp, &mut sums);
                sums.iter().map(|s| s.indirect / spp as f32).collect()
            })
            .collect();
        println!(
            "flicker of the indirect layer, Cornell box {size}², 10 frames: per-receiver {:.4}, factorized {:.4}, factorized and interpolated (the default) {:.4}, per-receiver and interpolated {:.4} (two 512-spp references against each other {:.4})   goal: factorized no worse",
            pbgi::metrics::flicker(&f_alone, &reference),
            pbgi::metrics::flicker(&f_shared, &reference),
            pbgi::metrics::flicker(&f_default, &reference),
            pbgi::metrics::flicker(&f_alone_interpolated, &reference),
            pbgi::metrics::flicker(&reference2, &reference)
        );
        // What sharing (and, for the default, interpolation) adds, free of the
        // reference's noise: the flicker of each mode with the per-receiver frames as
        // the reference (0 if neither changed anything).
        println!(
            "    against the per-receiver frames instead (no reference noise): factorized {:.4} (what sharing adds), default {:.4} (sharing and interpolation)",
            pbgi::metrics::flicker(&f_shared, &f_alone),
            pbgi::metrics::flicker(&f_default, &f_alone)
        );
        println!("    factorized at other parallax tolerances (1 spp): {}", by_parallax.join(", "));
        println!(
            "    factorized and interpolated at other interpolation tolerances (1 spp): {}",
            by_tolerance.join(", ")
        );
        // The same comparison at more samples per pixel: a pixel's later samples mostly
        // reuse its first receiver, so they cost little; they antialias edges and
        // silhouettes, where samples gather their own receivers.
        for spp in [4, 16] {
            let at = |params: &pbgi::render::RenderParams| {
                let (f, t) = time(|| frames(&pbgi::render::RenderParams { spp, ..*params }));
                format!("{:.4} ({t:.1} s)", pbgi::metrics::flicker(&f, &reference))
            };
            println!(
                "    at {spp} spp (time for the 10 frames): per-receiver {}, factorized {}, default {}",
                at(&alone),
                at(&shared),
                at(&default)
            );
        }
    })
}

fn gather_bench(quick: bool) {
    use glam::Vec3;
    use pbgi::camera::Camera;
    // The Cornell box, default bake (100 k surfels), the front shot at 512².
    {
        let toml = root().join("scenes/cornell-box/scene.toml");
        let mut loaded = scene_load::load(&toml).expect("Cornell box loads");
        let built = pbgi::raycast::build(&loaded.scene.mesh.positions);
        loaded.scene.mesh = loaded.scene.mesh.permuted(&built.order);
        let caster = pbgi::raycast::RayCaster::new(&built.nodes, loaded.scene.mesh.view());
        let baked = bake_for_gather(&loaded.scene, &caster, 100_000);
        let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.9), Vec3::ZERO, Vec3::Y, 39.3077, 512, 512);
        // The goals are for one gathered receiver per pixel: no interpolation.
        let alone = pbgi::render::RenderParams { spp: 1, factorized: None, interpolation: None, ..Default::default() };
        let shared = pbgi::render::RenderParams { factorized: Some(Default::default()), ..alone };
        let default = pbgi::render::RenderParams { spp: 1, ..Default::default() };
        let flicker_only = std::env::var("PBGI_BENCH_ONLY").is_ok_and(|o| o == "flicker");
        if !flicker_only {
            let t_alone =
                gather_run("cornell-box 100 k", &loaded.scene, &caster, &baked, &camera, &alone, "   goal <= 2 s");
            let t_shared = gather_run(
                "cornell-box 100 k factorized",
                &loaded.scene,
                &caster,
                &baked,
                &camera,
                &shared,
                "   goal <= 2 s",
            );
            println!("    factorized speed-up {:.2}×   goal >= 3×", t_alone / t_shared);
            let t_default = gather_run(
                "cornell-box 100 k factorized and interpolated (the default)",
                &loaded.scene,
                &caster,
                &baked,
                &camera,
                &default,
                "",
            );
            println!("    interpolation speed-up {:.2}×", t_shared / t_default);
        }
        flicker_bench(&loaded.scene, &caster, &baked);
    }
    if std::env::var("PBGI_BENCH_ONLY").is_ok_and(|o| o == "gather-cornell" || o == "flicker") {
        return;
    }
    // Sponza at its standard view: 1280×720 at 1 M surfels, and a 320×180 crop of the
    // cost per receiver at 100 k, 1 M and 10 M surfels (should grow like log N).
    let sponza = root().join("../shared/scenes/sponza-dabrovic/sponza.obj");
    if !sponza.exists() {
        println!("gather sponza: skipped (../shared/scenes/sponza-dabrovic not found)");
        return;
    }
    let scratch = tempfile::tempdir().expect("scratch dir");
    let (_, toml) = bench_scene(scratch.path());
    let mut loaded = scene_load::load(&toml).expect("Sponza loads");
    let built = pbgi::raycast::build(&loaded.scene.mesh.positions);
    loaded.scene.mesh = loaded.scene.mesh.permuted(&built.order);
    let caster = pbgi::raycast::RayCaster::new(&built.nodes, loaded.scene.mesh.view());
    let (eye, target, up) = (
        Vec3::new(14.4499, 6.89415, -1.18547),
        Vec3::new(13.4563, 6.78438, -1.15861),
        Vec3::new(-0.109708, 0.993957, 0.00374357),
    );
    // The standard view's 90.47° horizontal field at 4:3 is 74.2° vertical.
    let fov_y = 74.19;
    let sizes: &[u64] = if quick { &[100_000, 1_000_000] } else { &[100_000, 1_000_000, 10_000_000] };
    let mut per_size = Vec::new();
    for &count in sizes {
        let baked = bake_for_gather(&loaded.scene, &caster, count);
        println!(
            "    sponza {} k surfels baked (surfelize, 8+8 shadow rays, tree) in {:.1} s",
            count / 1000,
            baked.seconds
        );
        let small = Camera::look_at(eye, target, up, fov_y, 320, 180);
        let params = pbgi::render::RenderParams { spp: 1, interpolation: None, ..Default::default() };
        let t = gather_run(&format!("sponza {} k", count / 1000), &loaded.scene, &caster, &baked, &small, &params, "");
        per_size.push((count, t));
        if count == 1_000_000 {
            let full = Camera::look_at(eye, target, up, fov_y, 1280, 720);
            let alone =
                pbgi::render::RenderParams { spp: 1, factorized: None, interpolation: None, ..Default::default() };
            let shared = pbgi::render::RenderParams { factorized: Some(Default::default()), ..alone };
            let t_alone = gather_run("sponza 1 M", &loaded.scene, &caster, &baked, &full, &alone, "   goal <= 15 s");
            let t_shared =
                gather_run("sponza 1 M factorized", &loaded.scene, &caster, &baked, &full, &shared, "   goal <= 15 s");
            println!("    factorized speed-up {:.2}×   goal >= 3×", t_alone / t_shared);
            let default = pbgi::render::RenderParams { spp: 1, ..Default::default() };
            let t_default = gather_run(
                "sponza 1 M factorized and interpolated (the default)",
                &loaded.scene,
                &caster,
                &baked,
                &full,
                &default,
                "",
            );
            println!("    interpolation speed-up {:.2}×", t_shared / t_default);
        }
        drop(baked.surfels);
    }
    let (n0, t0) = per_size[0];
    let growth: Vec<String> = per_size
        .iter()
        .map(|&(n, t)| {
            format!("{} k: {:.2}× (log N ratio {:.2})", n / 1000, t / t0, (n as f64).ln() / (n0 as f64).ln())
        })
        .collect();
    println!("gather time by cloud size, relative to 100 k: {}", growth.join(", "));
}

fn main() {
    let threads = rayon::current_num_threads();
    println!("pbgi bench — {threads} threads, release build");
    let quick = std::env::var_os("PBGI_BENCH_QUICK").is_some();
    // PBGI_BENCH_ONLY=gather runs the gather figures alone (gather-cornell: without Sponza;
    // flicker: the camera move alone); =cloud the surfelize and build-tree ones.
    let only = std::env::var("PBGI_BENCH_ONLY").unwrap_or_default();
    if only.starts_with("gather") || only == "flicker" {
        gather_bench(quick);
        return;
    }
    let scratch = tempfile::tempdir().expect("scratch dir");
    let (name, toml) = bench_scene(scratch.path());
    let (mut loaded, load_s) = time(|| scene_load::load(&toml).expect("bench scene loads"));
    println!("load {name}: {} triangles in {:.3} s", loaded.scene.mesh.len(), load_s);
    let builds: Vec<(pbgi::raycast::BuiltBvh, f64)> =
        (0..3).map(|_| time(|| pbgi::raycast::build(&loaded.scene.mesh.positions))).collect();
    let bvh_s = median(builds.iter().map(|b| b.1).collect());
    let built = builds.into_iter().next().expect("three builds").0;
    println!("BVH build {name}: {} nodes in {:.3} s (median of 3)", built.nodes.len(), bvh_s);
    loaded.scene.mesh = loaded.scene.mesh.permuted(&built.order);

    // The stage's own shading: Sponza's textures make each surfel's reflectance a
    // footprint average, a third of the stage's time at 1 M surfels.
    let texture_views = loaded.scene.texture_views();
    let textured = Shading::new(&loaded.scene.materials, &texture_views);
    let caster = pbgi::raycast::RayCaster::new(&built.nodes, loaded.scene.mesh.view())
        .with_cutouts(&loaded.scene.materials, &texture_views);
    // Surfelize throughput.
    let mut last = None;
    // PBGI_BENCH_QUICK=1 skips the 10 M clouds (and so the 10 M open timings).
    let sizes: &[(u64, usize)] = if quick { &[(1_000_000, 3)] } else { &[(1_000_000, 3), (10_000_000, 1)] };
    for &(count, runs) in sizes {
        let params = SurfelizeParams { density: SurfelDensity::Count(count), ..SurfelizeParams::default() };
        let mut times = Vec::new();
        let mut phases = String::new();
        for _ in 0..runs {
            let timer = PhaseTimer::new();
            let (r, s) = time(|| surfelize(loaded.scene.mesh.view(), Some(&caster), &textured, &params, &timer));
            times.push(s);
            phases = timer.report();
            last = Some(r.expect("surfelize succeeds"));
        }
        let t = median(times);
        println!(
            "surfelize {name} {:>3} M surfels: {:.2} s (median of {runs}) = {:.2} M surfels/s   goal >= 2 M/s",
            count / 1_000_000,
            t,
            count as f64 / t / 1e6
        );
        println!("    phases of the last run: {phases}");

        // The tree over this cloud (radiance = reflectance stands in for a bake), parted
        // by the mesh's pieces as the stage does.
        let cloud = last.as_ref().expect("a cloud").0.view();
        let (pieces, pieces_s) = time(|| pbgi::components::triangle_components(&loaded.scene.mesh.positions));
        let surfel_pieces = pbgi::components::surfel_pieces(&pieces, cloud.triangle).expect("surfels on the scene");
        let tree_runs = if count > 2_000_000 { 1 } else { 3 };
        let mut tree_times = Vec::new();
        let mut tree = None;
        let mut tree_phases = String::new();
        for _ in 0..tree_runs {
            let timer = PhaseTimer::new();
            let (t, s) = time(|| {
                pbgi::octree::build(
                    cloud,
                    cloud.reflectance,
                    None,
                    Some(&surfel_pieces),
                    &pbgi::octree::TreeParams::default(),
                    &timer,
                )
            });
            tree_times.push(s);
            tree_phases = timer.report();
            tree = Some(t);
        }
        let tree = tree.expect("a tree");
        let tree_s = median(tree_times);
        let dir = tempfile::tempdir().expect("scratch");
        let v = tree.view();
        let info = pbgi_formats::tree_archive::TreeInfo {
            surfels: v.position.len() as u64,
            nodes: v.node_count() as u64,
            leaves: 0,
            depth: 0,
            leaf_size: 8,
            max_depth: 21,
            root_min: [0.0; 3],
            root_size: 1.0,
            uniform_radius: match v.surfel_radius {
                pbgi::octree::SurfelRadius::Uniform(r) => r,
                pbgi::octree::SurfelRadius::PerSurfel(_) => 0.0,
            },
        };
        let bytes = pbgi_formats::tree_archive::write(
            &dir.path().join("tree.pbgi"),
            &tree,
            &info,
            Fingerprint::default(),
            "",
            &Provenance { inputs: vec![] },
            "bench",
        )
        .expect("write tree");
        println!(
            "build-tree {name} {:>3} M surfels: {:.2} s (median of {tree_runs}) = {:.2} M surfels/s   goal >= 5 M/s; {} nodes, {:.1} bytes/surfel   goal <= 96",
            count / 1_000_000,
            tree_s,
            count as f64 / tree_s / 1e6,
            v.node_count(),
            bytes as f64 / count as f64
        );
        println!(
            "    phases of the last run: {tree_phases}; {} nodes part out whole pieces of the mesh's {} (found in {:.3} s), {} a piece by facing",
            tree.parted.by_piece,
            pbgi::components::piece_count(&pieces),
            pieces_s,
            tree.parted.by_facing
        );
    }

    // PBGI_BENCH_ONLY=cloud stops after the surfelize and build-tree figures.
    if only == "cloud" {
        return;
    }

    // Direct light into 1 M surfels: shadow-ray throughput and bake time.
    {
        let params = SurfelizeParams { density: SurfelDensity::Count(1_000_000), ..SurfelizeParams::default() };
        let (cloud, _) = surfelize(
            loaded.scene.mesh.view(),
            Some(&caster),
            &Shading::new(&loaded.scene.materials, &[]),
            &params,
            &PhaseTimer::new(),
        )
        .expect("surfelize");
        let lights = pbgi::direct_light::LightSet::collect(
            loaded.scene.mesh.view(),
            &loaded.scene.materials,
            &loaded.scene.lights,
        );
        let bake = pbgi::bake::BakeParams { counts: pbgi::direct_light::SampleCounts { light: 16, sky: 16 }, seed: 1 };
        let ((_, stats), s) = time(|| {
            pbgi::bake::bake_direct(&caster, &lights, cloud.view(), &loaded.scene.materials, &bake, &PhaseTimer::new())
        });
        println!(
            "bake-direct {name} 1 M surfels, {} lights, 16 light + 16 sky samples: {:.2} s, {:.1} M shadow rays = {:.2} M rays/s   goals < 10 s, >= 3 M rays/s",
            lights.len(),
            s,
            stats.shadow_rays as f64 / 1e6,
            stats.shadow_rays as f64 / s / 1e6
        );
    }

    // Opening a 10 M-surfel archive.
    let (surfels, stats) = last.expect("a cloud was made");
    let info = SurfelInfo {
        count: surfels.len() as u64,
        bounds_min: [0.0; 3],
        bounds_max: [0.0; 3],
        total_area: stats.total_area,
        surfel_radius: stats.surfel_radius,
        r_max: stats.r_max,
        seed: 1,
        candidate_ratio: SurfelizeParams::default().candidate_ratio,
        candidates: stats.candidates,
        tiles: stats.tiles,
        material_count: loaded.scene.materials.len() as u32,
        triangle_count: loaded.scene.mesh.len() as u64,
    };
    let path = scratch.path().join("surfels.pbgi");
    let prov =
        Provenance { inputs: vec![InputRecord { role: "scene".into(), path: "-".into(), fingerprint: [0; 16] }] };
    let (bytes, write_s) = time(|| {
        surfels_archive::write(&path, surfels.view(), &info, Fingerprint::default(), "", &prov, "bench").expect("write")
    });
    drop(surfels);
    println!("write {} surfels: {:.1} MB in {:.3} s", info.count, bytes as f64 / 1e6, write_s);
    let no_sum = OpenOptions { verify_checksum: false };
    let container: Vec<f64> = (0..21).map(|_| time(|| Archive::open(&path, &no_sum).expect("open")).1).collect();
    let validated: Vec<f64> = (0..21).map(|_| time(|| SurfelsArchive::open(&path, &no_sum).expect("open")).1).collect();
    let checksum: Vec<f64> =
        (0..5).map(|_| time(|| Archive::open(&path, &OpenOptions::default()).expect("open")).1).collect();
    let (c, v, k) = (median(container), median(validated), median(checksum));
    println!(
        "open {} surfels, checksum skipped: container {:.3} ms, with index validation {:.2} ms   goal < 50 ms",
        info.count,
        c * 1e3,
        v * 1e3
    );
    println!(
        "open {} surfels with checksum: {:.1} ms (checksum costs {:.1} ms, {:.1} GB/s)",
        info.count,
        k * 1e3,
        (k - c) * 1e3,
        bytes as f64 / (k - c).max(1e-9) / 1e9
    );
    gather_bench(quick);
}
