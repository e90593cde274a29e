//! `build-tree DIR`: the point hierarchy with spherical-harmonic clusters. Reads
//! `DIR/scene.pbgi` (for the mesh's connected pieces, which nodes part by),
//! `DIR/surfels.pbgi` and `DIR/direct.pbgi`, writes `DIR/tree.pbgi`.

use clap::Parser;
use pbgi::octree::{self, TreeParams};
use pbgi_formats::container;
use pbgi_formats::container::{InputRecord, Provenance};
use pbgi_formats::direct_archive::DirectArchive;
use pbgi_formats::fingerprint::Fingerprinter;
use pbgi_formats::scene_archive::SceneArchive;
use pbgi_formats::surfels_archive::SurfelsArchive;
use pbgi_formats::tree_archive::{self, TreeInfo};
use pbgi_stages::cli::{self, CommonArgs, ReadArgs, Ui};
use std::path::PathBuf;
use std::process::ExitCode;

const STAGE: &str = "build-tree";

/// Build the octree of surfel clusters that gather traverses.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// Folder holding scene.pbgi, surfels.pbgi and direct.pbgi (out/SCENE); tree.pbgi goes there too.
    dir: PathBuf,
    /// The scene archive [default: DIR/scene.pbgi].
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The surfels archive [default: DIR/surfels.pbgi].
    #[arg(long)]
    surfels: Option<PathBuf>,
    /// The direct-light archive [default: DIR/direct.pbgi].
    #[arg(long)]
    direct: Option<PathBuf>,
    /// Output [default: DIR/tree.pbgi].
    #[arg(short, long)]
    out: Option<PathBuf>,
    /// Most surfels per leaf.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=64))]
    leaf_size: u32,
    /// Octree levels before long runs are split by index.
    #[arg(long, default_value_t = octree::MORTON_LEVELS, value_parser = clap::value_parser!(u32).range(1..=21))]
    max_depth: u32,
    /// One octree over all pieces of the mesh and every facing, nodes split in space
    /// only (the tree before parting; for comparisons).
    #[arg(long)]
    no_parting: bool,
    #[command(flatten)]
    read: ReadArgs,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    cli::run(STAGE, || body(args))
}

fn body(args: Args) -> anyhow::Result<()> {
    let ui = Ui::new(STAGE, &args.common)?;
    let opts = args.read.open_options();
    let scene_path = args.scene.clone().unwrap_or_else(|| args.dir.join("scene.pbgi"));
    let surfels_path = args.surfels.clone().unwrap_or_else(|| args.dir.join("surfels.pbgi"));
    let direct_path = args.direct.clone().unwrap_or_else(|| args.dir.join("direct.pbgi"));
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("tree.pbgi"));
    let scene = SceneArchive::open(&scene_path, &opts)?;
    let surfels = SurfelsArchive::open(&surfels_path, &opts)?;
    let direct = DirectArchive::open(&direct_path, &opts)?;
    surfels.require_scene(&scene)?;
    direct.require_surfels(&surfels)?;

    let params = TreeParams { leaf_size: args.leaf_size, max_depth: args.max_depth, parting: !args.no_parting };
    let dv = direct.view();
    // The mesh's connected pieces, which nodes part by (counted in the summary either way).
    let pieces = pbgi::components::triangle_components(scene.triangles().positions);
    let surfel_pieces = if params.parting {
        let p = pbgi::components::surfel_pieces(&pieces, surfels.surfels().triangle).ok_or_else(|| {
            anyhow::anyhow!(
                "{}: a surfel names a triangle that {} does not have (run surfelize again)",
                surfels_path.display(),
                scene_path.display()
            )
        })?;
        Some(p)
    } else {
        None
    };
    let progress = ui.progress();
    let started = std::time::Instant::now();
    let tree = octree::build(surfels.surfels(), dv.radiance, dv.emission, surfel_pieces.as_deref(), &params, &progress);
    let build_s = started.elapsed().as_secs_f64();
    drop(progress);
    let v = tree.view();
    let depths = v.depths();
    let info = TreeInfo {
        surfels: v.position.len() as u64,
        nodes: v.node_count() as u64,
        leaves: v.size.iter().filter(|&&s| s == 1).count() as u64,
        depth: depths.iter().copied().max().unwrap_or(0),
        leaf_size: params.leaf_size,
        max_depth: params.max_depth,
        root_min: tree.root_min.to_array(),
        root_size: tree.root_size,
        uniform_radius: match v.surfel_radius {
            octree::SurfelRadius::Uniform(r) => r,
            octree::SurfelRadius::PerSurfel(_) => 0.0,
        },
    };
    let text =
        format!("leaf_size = {}\nmax_depth = {}\nparting = {}\n", params.leaf_size, params.max_depth, params.parting);
    let fingerprint = Fingerprinter::new()
        .str("tree")
        .str(container::creator_version())
        .fingerprint(surfels.archive.fingerprint())
        .fingerprint(direct.archive.fingerprint())
        .str(&text)
        .finish();
    // The scene the surfels came from, so that gather can refuse a tree of another scene.
    let scene_record = surfels.archive.provenance().input("scene").cloned();
    let provenance = Provenance {
        inputs: scene_record
            .into_iter()
            .chain([
                InputRecord {
                    role: "surfels".into(),
                    path: surfels_path.display().to_string(),
                    fingerprint: surfels.archive.fingerprint().0,
                },
                InputRecord {
                    role: "direct".into(),
                    path: direct_path.display().to_string(),
                    fingerprint: direct.archive.fingerprint().0,
                },
            ])
            .collect(),
    };
    let bytes = tree_archive::write(&out, &tree, &info, fingerprint, &text, &provenance, STAGE)?;
    ui.summary(format!(
        "{} surfels, {} nodes ({} leaves, depth {}; the mesh's {} pieces: {} nodes part out those they hold whole, {} part a convex piece by facing) in {:.2} s ({:.1} M surfels/s), {:.1} bytes/surfel -> {} ({})",
        info.surfels,
        info.nodes,
        info.leaves,
        info.depth,
        pbgi::components::piece_count(&pieces),
        tree.parted.by_piece,
        tree.parted.by_facing,
        build_s,
        info.surfels as f64 / build_s.max(1e-9) / 1e6,
        bytes as f64 / info.surfels.max(1) as f64,
        out.display(),
        cli::bytes(bytes)
    ));
    Ok(())
}
