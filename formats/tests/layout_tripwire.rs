//! Layout tripwire: canonical archives of every kind are built from fixed data and their
//! bytes hashed; the hashes are frozen here together with the format version. A change
//! of layout (header, section table, a column's type, a metadata record) changes the
//! hash: bump that kind's `VERSION` and record the new hash, so that old files are
//! refused by version instead of misread.

use glam::{Vec2, Vec3};
use pbgi::Rgb;
use pbgi::bake::{DirectColumns, IncidentLobes};
use pbgi::light::{Light, LightKind};
use pbgi::material::{Lobe, Material, MaterialKind};
use pbgi::scene::Scene;
use pbgi::surfelize::SurfelColumns;
use pbgi_formats::container::{ArchiveKind, InputRecord, Provenance};
use pbgi_formats::direct_archive::{self, DirectInfo};
use pbgi_formats::scene_archive::{self, BakeSettings, SceneContents, SceneInfo, StoredGatherSettings};
use pbgi_formats::surfels_archive::{self, SurfelInfo};
use pbgi_formats::tree_archive::{self, TreeInfo};
use pbgi_formats::{Archive, Fingerprint, OpenOptions};
use std::path::Path;
use xxhash_rust::xxh3::xxh3_64;

/// (kind, version the hash was recorded at, xxh3-64 of the canonical bytes).
const FROZEN: &[(ArchiveKind, u32, u64)] = &[
    (ArchiveKind::Scene, 6, 0x204e34cd57c0b448),
    (ArchiveKind::Surfels, 1, 0xae6e4185ba799c17),
    (ArchiveKind::Direct, 1, 0x2cfdb1a05388404f),
    (ArchiveKind::Tree, 1, 0xa131702de5496aa8),
];

fn provenance() -> Provenance {
    Provenance {
        inputs: vec![InputRecord { role: "scene.toml".into(), path: "scene.toml".into(), fingerprint: [7; 16] }],
    }
}

fn canonical_scene() -> Scene {
    let mut s = Scene::default();
    let n = Vec3::Z;
    s.mesh.push([Vec3::ZERO, Vec3::X, Vec3::Y], [n; 3], [Vec2::ZERO, Vec2::X, Vec2::Y], 0);
    s.mesh.push([Vec3::X, Vec3::ONE, Vec3::Y], [n; 3], [Vec2::X, Vec2::ONE, Vec2::Y], 1);
    let mut glossy = Material::default_diffuse("glossy");
    glossy.kind = MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: 0.25 } };
    glossy.specular = Rgb::splat(0.04);
    glossy.emission = Rgb::new(1.0, 2.0, 3.0);
    glossy.diffuse_texture = Some(0);
    glossy.alpha_texture = Some(1);
    s.materials = vec![Material::default_diffuse("white"), glossy];
    s.textures = vec![
        pbgi::texture::TextureImage {
            name: "colour.png".into(),
            width: 2,
            height: 1,
            texels: vec![[1, 2, 3, 255], [4, 5, 6, 128]],
        },
        pbgi::texture::TextureImage { name: "mask.png".into(), width: 1, height: 1, texels: vec![[255, 255, 255, 0]] },
    ];
    s.lights = vec![
        Light {
            name: "quad".into(),
            kind: LightKind::Quad {
                corner: Vec3::Y,
                edge_u: Vec3::X,
                edge_v: Vec3::Z,
                radiance: Rgb::ONE,
                two_sided: false,
            },
        },
        Light {
            name: "sun".into(),
            kind: LightKind::Directional { direction: -Vec3::Y, irradiance: Rgb::splat(2.0), angular_radius: 0.0047 },
        },
    ];
    s
}

fn canonical_bytes(kind: ArchiveKind) -> Vec<u8> {
    let fp = Fingerprint([kind as u8; 16]);
    match kind {
        ArchiveKind::Scene => {
            let scene = canonical_scene();
            let info = SceneInfo {
                name: "tripwire".into(),
                bounds_min: [0.0; 3],
                bounds_max: [1.0, 1.0, 0.0],
                total_area: 1.0,
                triangles: 2,
                degenerate_skipped: 0,
            };
            let built = pbgi::raycast::build(&scene.mesh.positions);
            let scene = Scene { mesh: scene.mesh.permuted(&built.order), ..scene };
            let nodes: Vec<[u8; 80]> = bytemuck::cast_slice(&built.nodes).to_vec();
            let settings = BakeSettings { light_samples: 16, sky_samples: 64, seed: 1 };
            let gather = StoredGatherSettings {
                max_solid_angle: 0.03,
                resolution: 16,
                near_field: 0.05,
                light_samples: 4,
                sky_samples: 16,
                factorized: 0.05,
                interpolation: 0.05,
            };
            let contents = SceneContents { scene: &scene, bvh_nodes: &nodes, settings, gather, info };
            scene_archive::build(&contents, fp, "scene = \"x\"\n", &provenance(), "tripwire", "0").unwrap().to_bytes()
        }
        ArchiveKind::Surfels => {
            let cols = SurfelColumns {
                position: vec![Vec3::new(0.25, 0.25, 0.0), Vec3::new(0.75, 0.5, 0.0)],
                normal: vec![Vec3::Z; 2],
                radius: vec![0.4; 2],
                material: vec![0, 1],
                reflectance: vec![Rgb::splat(0.5), Rgb::new(0.8, 0.1, 0.1)],
                triangle: vec![0, 1],
            };
            let info = SurfelInfo {
                count: 2,
                bounds_min: [0.25, 0.25, 0.0],
                bounds_max: [0.75, 0.5, 0.0],
                total_area: 1.0,
                surfel_radius: 0.4,
                r_max: 0.4,
                seed: 1,
                candidate_ratio: 4.0,
                candidates: 8,
                tiles: 1,
                material_count: 2,
                triangle_count: 2,
            };
            surfels_archive::build(cols.view(), &info, fp, "surfel_count = 2\n", &provenance(), "tripwire", "0")
                .unwrap()
                .to_bytes()
        }
        ArchiveKind::Direct => {
            let cols = DirectColumns {
                irradiance: vec![Rgb::new(1.0, 2.0, 3.0), Rgb::ZERO],
                radiance: vec![Rgb::new(0.1, 0.2, 0.3), Rgb::ZERO],
                emission: Some(vec![Rgb::ZERO, Rgb::splat(5.0)]),
                lobes: Some(IncidentLobes {
                    surfel: vec![1],
                    start: vec![0, 1],
                    light: vec![0],
                    direction: vec![Vec3::Y],
                    irradiance: vec![Rgb::splat(0.5)],
                    solid_angle: vec![0.25],
                }),
            };
            let info = DirectInfo {
                count: 2,
                lights: 1,
                light_samples: 16,
                sky_samples: 64,
                seed: 1,
                shadow_rays: 32,
                reflected_power: [1.0, 2.0, 3.0],
            };
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("direct.pbgi");
            direct_archive::write(&path, &cols, &info, fp, "light_samples = 16\n", &provenance(), "tripwire").unwrap();
            std::fs::read(&path).unwrap()
        }
        ArchiveKind::Tree => {
            let mut cols = SurfelColumns::default();
            for i in 0..40 {
                let f = i as f32;
                cols.position.push(Vec3::new((f * 0.37).fract(), (f * 0.61).fract(), (f * 0.13).fract()));
                cols.normal.push(if i % 2 == 0 { Vec3::Y } else { Vec3::X });
                cols.radius.push(0.05);
                cols.material.push(0);
                cols.reflectance.push(Rgb::splat(0.5));
                cols.triangle.push(0);
            }
            let radiance: Vec<Rgb> = (0..40).map(|i| Rgb::splat(i as f32 * 0.01)).collect();
            let mut emission = vec![Rgb::ZERO; 40];
            emission[3] = Rgb::splat(2.0);
            // The octree alone (no parting): this freezes the archive's bytes, not the
            // builder's choices.
            let tree = pbgi::octree::build(
                cols.view(),
                &radiance,
                Some(&emission),
                None,
                &pbgi::octree::TreeParams { parting: false, ..Default::default() },
                &pbgi::progress::Silent,
            );
            let info = TreeInfo {
                surfels: 40,
                nodes: tree.nodes.size.len() as u64,
                leaves: 0,
                depth: 0,
                leaf_size: 8,
                max_depth: 21,
                root_min: tree.root_min.to_array(),
                root_size: tree.root_size,
                uniform_radius: 0.05,
            };
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("tree.pbgi");
            tree_archive::write(&path, &tree, &info, fp, "leaf_size = 8\n", &provenance(), "tripwire").unwrap();
            std::fs::read(&path).unwrap()
        }
        other => panic!("no canonical archive for {other} yet"),
    }
}

#[test]
fn layouts_match_their_frozen_hashes() {
    let mut mismatches = Vec::new();
    for &(kind, version, hash) in FROZEN {
        let bytes = canonical_bytes(kind);
        // The canonical archive must open with this build.
        Archive::from_bytes(Path::new(kind.name()), &bytes, &OpenOptions::default()).unwrap();
        let got = xxh3_64(&bytes);
        if version != kind.version() || got != hash {
            mismatches.push(format!(
                "{kind}: frozen at version {version} hash {hash:#018x}, now version {} hash {got:#018x}",
                kind.version()
            ));
        }
    }
    assert!(
        mismatches.is_empty(),
        "archive layout changed:\n  {}\nIf the change is intended, bump the kind's VERSION (old files must be refused, \
         not misread) and record the new version and hash in FROZEN.",
        mismatches.join("\n  ")
    );
}
