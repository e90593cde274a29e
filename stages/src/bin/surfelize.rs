//! `surfelize SCENE.toml`: loads the scene (OBJ/MTL through the description) and writes
//! `scene.pbgi` (triangles, materials, lights) and `surfels.pbgi` (the point cloud).

use anyhow::Context;
use clap::Parser;
use pbgi::surfelize::{SurfelDensity, surfelize};
use pbgi::texture::Shading;
use pbgi_formats::container::{InputRecord, Provenance};
use pbgi_formats::fingerprint::Fingerprinter;
use pbgi_formats::scene_archive::{BakeSettings, SceneContents, StoredGatherSettings};
use pbgi_formats::surfels_archive::SurfelInfo;
use pbgi_formats::{scene_archive, scene_load, surfels_archive};
use pbgi_stages::cli::{self, CommonArgs, Ui};
use std::path::PathBuf;
use std::process::ExitCode;

const STAGE: &str = "surfelize";

/// Turn a scene into triangles (scene.pbgi) and a surfel point cloud (surfels.pbgi).
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The scene description (scenes/NAME/scene.toml).
    scene: PathBuf,
    /// Output folder for scene.pbgi and surfels.pbgi [default: out/NAME].
    #[arg(short, long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Surfel radius (overrides [bake] surfel_radius / surfel_count).
    #[arg(long, conflicts_with = "count")]
    radius: Option<f32>,
    /// Surfel count (overrides [bake] surfel_radius / surfel_count).
    #[arg(long)]
    count: Option<u64>,
    /// Random seed (overrides [bake] seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Candidates per surfel for sample elimination, 1 to 64 (overrides [bake]
    /// candidate_ratio).
    #[arg(long, value_name = "K", value_parser = |s: &str| cli::f32_in(s, 1.0, pbgi::surfelize::MAX_CANDIDATE_RATIO))]
    candidate_ratio: Option<f32>,
    /// Ignore the MTL textures (map_Kd, map_d): shade with Kd alone.
    #[arg(long)]
    no_textures: bool,
    /// Also write a make depfile listing every file the outputs depend on.
    #[arg(long, value_name = "FILE")]
    depfile: Option<PathBuf>,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::run(STAGE, || body(args))
}

fn body(args: Args) -> anyhow::Result<()> {
    let ui = Ui::new(STAGE, &args.common)?;
    let loaded = scene_load::load_with(&args.scene, args.no_textures)?;
    for w in &loaded.warnings {
        ui.warn(w);
    }
    let mut params = loaded.desc.surfelize;
    if let Some(r) = args.radius {
        params.density = SurfelDensity::Radius(r);
    }
    if let Some(n) = args.count {
        params.density = SurfelDensity::Count(n);
    }
    if let Some(s) = args.seed {
        params.seed = s;
    }
    if let Some(k) = args.candidate_ratio {
        params.candidate_ratio = k;
    }
    let out = args.out.unwrap_or_else(|| PathBuf::from("out").join(&loaded.desc.name));

    // Triangles go into BVH order once, so that every later hit index is a triangle index.
    let bvh_start = std::time::Instant::now();
    let built = pbgi::raycast::build(&loaded.scene.mesh.positions);
    let mut scene = loaded.scene.clone();
    scene.mesh = scene.mesh.permuted(&built.order);
    let bvh_nodes: Vec<[u8; 80]> = bytemuck::cast_slice(&built.nodes).to_vec();
    ui.info(format!(
        "BVH: {} nodes over {} triangles in {:.3} s",
        built.nodes.len(),
        scene.mesh.len(),
        bvh_start.elapsed().as_secs_f64()
    ));

    let progress = ui.progress();
    let texture_views = scene.texture_views();
    let shading = Shading::new(&scene.materials, &texture_views);
    let caster =
        pbgi::raycast::RayCaster::new(&built.nodes, scene.mesh.view()).with_cutouts(&scene.materials, &texture_views);
    let (surfels, stats) = surfelize(scene.mesh.view(), Some(&caster), &shading, &params, &progress)
        .with_context(|| format!("{}: cannot sample surfels", args.scene.display()))?;
    if stats.coincident_area > 0.0 {
        ui.warn(format!(
            "{}: {:.6} of surface area is covered by coincident faces (a face given twice, triangulated differently); it is counted once",
            args.scene.display(),
            stats.coincident_area
        ));
    }
    if stats.contact_area > 0.0 || stats.buried > 0 {
        ui.info(format!(
            "{:.6} of surface area lies hidden where solids touch back to back (the floor under a box standing on it) and {} surfels lay inside closed solids; neither gets surfels",
            stats.contact_area, stats.buried
        ));
    }
    drop(progress);

    let version = pbgi_formats::container::creator_version();
    let scene_params = format!(
        "scene = {:?}\nmtl_emitters = {}\ntextures = {}\n",
        args.scene.display().to_string(),
        loaded.desc.mtl_emitters,
        loaded.desc.textures
    );
    let scene_fp = Fingerprinter::new()
        .str("scene")
        .str(version)
        .fingerprint(loaded.inputs_fingerprint)
        .str(&scene_params)
        .finish();
    let scene_path = out.join("scene.pbgi");
    let contents = SceneContents {
        scene: &scene,
        bvh_nodes: &bvh_nodes,
        settings: BakeSettings::from_params(&loaded.desc.bake),
        gather: StoredGatherSettings::from_settings(&loaded.desc.gather),
        info: loaded.info.clone(),
    };
    let scene_bytes = scene_archive::write(
        &scene_path,
        &contents,
        scene_fp,
        &scene_params,
        &Provenance { inputs: loaded.inputs.clone() },
        STAGE,
    )?;

    let density = match params.density {
        SurfelDensity::Radius(r) => format!("surfel_radius = {r}"),
        SurfelDensity::Count(n) => format!("surfel_count = {n}"),
    };
    let surfel_params = format!("{density}\nseed = {}\ncandidate_ratio = {}\n", params.seed, params.candidate_ratio);
    let surfels_fp =
        Fingerprinter::new().str("surfels").str(version).fingerprint(scene_fp).str(&surfel_params).finish();
    let bounds = pbgi::bounds::Aabb::from_points(&surfels.position);
    let info = SurfelInfo {
        count: surfels.len() as u64,
        bounds_min: bounds.min.to_array(),
        bounds_max: bounds.max.to_array(),
        total_area: stats.total_area,
        surfel_radius: stats.surfel_radius,
        r_max: stats.r_max,
        seed: params.seed,
        candidate_ratio: params.candidate_ratio,
        candidates: stats.candidates,
        tiles: stats.tiles,
        material_count: scene.materials.len() as u32,
        triangle_count: scene.mesh.len() as u64,
    };
    let provenance = Provenance {
        inputs: vec![InputRecord {
            role: "scene".into(),
            path: scene_path.display().to_string(),
            fingerprint: scene_fp.0,
        }],
    };
    let surfels_path = out.join("surfels.pbgi");
    let surfel_bytes =
        surfels_archive::write(&surfels_path, surfels.view(), &info, surfels_fp, &surfel_params, &provenance, STAGE)?;

    if let Some(dep) = &args.depfile {
        write_depfile(dep, &[&scene_path, &surfels_path], &loaded.inputs)?;
    }
    ui.info(format!(
        "{} candidates in {} tiles, r_max {:.5}, surface area {:.4}",
        stats.candidates, stats.tiles, stats.r_max, stats.total_area
    ));
    let seconds = ui.elapsed_s();
    ui.summary(format!(
        "{}: {} triangles, {}{} surfels (radius {:.5}) in {:.2} s ({:.2} M surfels/s) -> {} ({}), {} ({})",
        loaded.desc.name,
        scene.mesh.len(),
        match scene.textures.len() {
            0 => String::new(),
            n => format!("{n} textures, "),
        },
        surfels.len(),
        stats.surfel_radius,
        seconds,
        surfels.len() as f64 / seconds / 1e6,
        scene_path.display(),
        cli::bytes(scene_bytes),
        surfels_path.display(),
        cli::bytes(surfel_bytes),
    ));
    Ok(())
}

/// `targets: prerequisites` in make syntax (spaces escaped), written atomically.
fn write_depfile(path: &std::path::Path, targets: &[&std::path::Path], inputs: &[InputRecord]) -> anyhow::Result<()> {
    let esc = |p: &str| p.replace(' ', "\\ ");
    let t: Vec<String> = targets.iter().map(|p| esc(&p.display().to_string())).collect();
    let mut text = format!("{}:", t.join(" "));
    for i in inputs {
        text.push_str(&format!(" \\\n  {}", esc(&i.path)));
    }
    text.push('\n');
    // Each input also gets an empty rule, so deleting one is not an error for make.
    for i in inputs {
        text.push_str(&format!("{}:\n", esc(&i.path)));
    }
    cli::write_text_atomic(path, &text)
}
