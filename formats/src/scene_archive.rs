//! `scene.pbgi`: the triangles, materials and lights of a scene, everything later stages
//! need to build a BVH and shade without reading OBJ again.
//!
//! | section | type | what |
//! |---|---|---|
//! | `tri_position` | f32 × 9 | the three vertices of each triangle |
//! | `tri_normal` | f32 × 9 | unit shading normal per vertex |
//! | `tri_uv` | f32 × 6 | texture coordinates per vertex |
//! | `tri_material` | u32 | index into `materials` |
//! | `materials` | rkyv `Vec<StoredMaterial>` | |
//! | `lights` | rkyv `Vec<StoredLight>` | explicit lights (emissive triangles are found by material) |
//! | `bvh_node` | u8 × 80 | the CwBvh nodes over the triangles, which are stored in BVH order |
//! | `settings` | rkyv [`BakeSettings`] | bake-direct's sample counts and seed from scene.toml |
//! | `gather` | rkyv [`StoredGatherSettings`] | gather's defaults from scene.toml |
//! | `info` | rkyv [`SceneInfo`] | name, bounds, area, counts |

use crate::container::{Archive, ArchiveError, ArchiveKind, ArchiveWriter, OpenOptions, Provenance};
use crate::fingerprint::Fingerprint;
use crate::scene_desc::GatherSettings;
use crate::stored::{StoredLight, StoredMaterial, StoredTexture};
use pbgi::bake::BakeParams;
use pbgi::direct_light::SampleCounts;
use pbgi::light::Light;
use pbgi::material::Material;
use pbgi::scene::{Scene, Triangles};
use pbgi::texture::{Texel, Texture};
use std::path::Path;

pub const VERSION: u32 = 6;

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct SceneInfo {
    pub name: String,
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    pub total_area: f64,
    pub triangles: u64,
    /// Degenerate or zero-area input triangles left out.
    pub degenerate_skipped: u64,
}

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct BakeSettings {
    pub light_samples: u32,
    pub sky_samples: u32,
    pub seed: u64,
}

impl BakeSettings {
    pub fn from_params(p: &BakeParams) -> Self {
        BakeSettings { light_samples: p.counts.light, sky_samples: p.counts.sky, seed: p.seed }
    }

    pub fn to_params(&self) -> BakeParams {
        BakeParams { counts: SampleCounts { light: self.light_samples, sky: self.sky_samples }, seed: self.seed }
    }
}

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct StoredGatherSettings {
    pub max_solid_angle: f32,
    pub resolution: u32,
    pub near_field: f32,
    pub light_samples: u32,
    pub sky_samples: u32,
    /// Factorized gathering's parallax tolerance; 0 gathers every receiver alone.
    pub factorized: f32,
    /// Interpolated gathering's tolerance; 0 gathers every receiver (version 6).
    pub interpolation: f32,
}

impl StoredGatherSettings {
    pub fn from_settings(g: &GatherSettings) -> Self {
        StoredGatherSettings {
            max_solid_angle: g.params.max_solid_angle,
            resolution: g.params.resolution as u32,
            near_field: g.params.near_field,
            light_samples: g.light_samples,
            sky_samples: g.sky_samples,
            factorized: g.factorized.unwrap_or(0.0),
            interpolation: g.interpolation.unwrap_or(0.0),
        }
    }

    pub fn to_settings(&self) -> GatherSettings {
        GatherSettings {
            params: pbgi::gather::GatherParams {
                max_solid_angle: self.max_solid_angle,
                resolution: self.resolution as usize,
                near_field: self.near_field,
            },
            light_samples: self.light_samples,
            sky_samples: self.sky_samples,
            factorized: (self.factorized > 0.0).then_some(self.factorized),
            interpolation: (self.interpolation > 0.0).then_some(self.interpolation),
        }
    }
}

/// What goes into `scene.pbgi`: the scene with its triangles in BVH order, and the nodes.
pub struct SceneContents<'a> {
    pub scene: &'a Scene,
    pub bvh_nodes: &'a [[u8; 80]],
    pub settings: BakeSettings,
    pub gather: StoredGatherSettings,
    pub info: SceneInfo,
}

/// Writes `scene.pbgi` atomically; returns its size.
pub fn write(
    path: &Path,
    contents: &SceneContents<'_>,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
) -> Result<u64, ArchiveError> {
    build(contents, fingerprint, params, provenance, creator, crate::container::creator_version())?.write_atomic(path)
}

/// The archive writer for `contents`, borrowing its columns.
pub fn build<'a>(
    contents: &SceneContents<'a>,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
    creator_version: &str,
) -> Result<ArchiveWriter<'a>, ArchiveError> {
    let scene = contents.scene;
    let texels: Vec<pbgi::texture::Texel> = scene.textures.iter().flat_map(|t| t.texels.iter().copied()).collect();
    let mut w = ArchiveWriter::new(ArchiveKind::Scene, creator, creator_version, fingerprint, params, provenance)?;
    w.column("tri_position", &scene.mesh.positions);
    w.column("tri_normal", &scene.mesh.normals);
    w.column("tri_uv", &scene.mesh.uvs);
    w.column("tri_material", &scene.mesh.material);
    let materials: Vec<StoredMaterial> = scene.materials.iter().map(StoredMaterial::from_material).collect();
    let lights: Vec<StoredLight> = scene.lights.iter().map(StoredLight::from_light).collect();
    w.meta("materials", &materials)?;
    let mut first = 0u64;
    let mut stored_textures = Vec::with_capacity(scene.textures.len());
    for t in &scene.textures {
        stored_textures.push(StoredTexture { name: t.name.clone(), width: t.width, height: t.height, first });
        first += t.texels.len() as u64;
    }
    w.meta("textures", &stored_textures)?;
    w.column_owned("texel", &texels);
    w.meta("lights", &lights)?;
    w.column("bvh_node", contents.bvh_nodes);
    w.meta("settings", &contents.settings)?;
    w.meta("gather", &contents.gather)?;
    w.meta("info", &contents.info)?;
    Ok(w)
}

/// An open `scene.pbgi`: triangle columns borrowed from the map, small tables decoded.
pub struct SceneArchive {
    pub archive: Archive,
    pub materials: Vec<Material>,
    /// The texture table: name, size and first texel of each.
    pub textures: Vec<StoredTexture>,
    pub lights: Vec<Light>,
    pub settings: BakeSettings,
    pub gather: GatherSettings,
    pub info: SceneInfo,
}

impl SceneArchive {
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        let archive = Archive::open_kind(path, ArchiveKind::Scene, opts)?;
        let materials = archive
            .meta::<Vec<StoredMaterial>>("materials")?
            .iter()
            .map(|m| m.to_material())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| archive.invalid(e))?;
        let lights = archive
            .meta::<Vec<StoredLight>>("lights")?
            .iter()
            .map(|l| l.to_light())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| archive.invalid(e))?;
        let textures = archive.meta_owned::<Vec<StoredTexture>>("textures")?;
        let info = archive.meta_owned::<SceneInfo>("info")?;
        let settings = archive.meta_owned::<BakeSettings>("settings")?;
        let gather = archive.meta_owned::<StoredGatherSettings>("gather")?.to_settings();
        if !(2..=256).contains(&gather.params.resolution) || !gather.params.max_solid_angle.is_finite() {
            return Err(archive.invalid("gather settings out of range"));
        }
        let s = SceneArchive { archive, materials, textures, lights, settings, gather, info };
        s.validate()?;
        Ok(s)
    }

    pub fn triangles(&self) -> Triangles<'_> {
        // Columns were checked by `validate` on open.
        Triangles {
            positions: self.archive.column("tri_position").unwrap_or(&[]),
            normals: self.archive.column("tri_normal").unwrap_or(&[]),
            uvs: self.archive.column("tri_uv").unwrap_or(&[]),
            material: self.archive.column("tri_material").unwrap_or(&[]),
        }
    }

    /// The BVH nodes (checked on open to be whole nodes).
    pub fn bvh_nodes(&self) -> &[pbgi::raycast::CwBvhNode] {
        self.archive.column::<[u8; 80]>("bvh_node").ok().and_then(|b| bytemuck::try_cast_slice(b).ok()).unwrap_or(&[])
    }

    /// A ray caster over the stored triangles and BVH.
    /// The textures' texels (validated on open, so every entry is in range).
    pub fn texture_views(&self) -> Vec<Texture<'_>> {
        let texels = self.archive.column::<Texel>("texel").unwrap_or(&[]);
        self.textures
            .iter()
            .filter_map(|t| {
                let n = u64::from(t.width) * u64::from(t.height);
                let s = texels.get(t.first as usize..(t.first + n) as usize)?;
                Texture::new(t.width, t.height, s).ok()
            })
            .collect()
    }

    /// A ray caster over the scene, cut-out masks applied.
    pub fn ray_caster(&self) -> pbgi::raycast::RayCaster<'_> {
        pbgi::raycast::RayCaster::new(self.bvh_nodes(), self.triangles())
            .with_cutouts(&self.materials, &self.texture_views())
    }

    fn validate(&self) -> Result<(), ArchiveError> {
        let a = &self.archive;
        let n = a.column::<[glam::Vec3; 3]>("tri_position")?.len();
        let normals = a.column::<[glam::Vec3; 3]>("tri_normal")?.len();
        let uvs = a.column::<[glam::Vec2; 3]>("tri_uv")?.len();
        let material = a.column::<u32>("tri_material")?;
        if normals != n || uvs != n || material.len() != n || self.info.triangles != n as u64 {
            return Err(a.invalid(format!(
                "triangle columns disagree: {n} positions, {normals} normals, {uvs} uvs, {} materials, info says {}",
                material.len(),
                self.info.triangles
            )));
        }
        let count = self.materials.len();
        if let Some((t, m)) = material.iter().enumerate().find(|&(_, &m)| m as usize >= count) {
            return Err(a.invalid(format!("triangle {t} names material {m} of {count}")));
        }
        let texels = a.column::<Texel>("texel")?.len() as u64;
        for (i, t) in self.textures.iter().enumerate() {
            let n = u64::from(t.width) * u64::from(t.height);
            if n == 0 || t.first.checked_add(n).is_none_or(|end| end > texels) {
                return Err(a.invalid(format!(
                    "texture {i} (`{}`, {}×{} from texel {}) does not fit the {texels} texels",
                    t.name, t.width, t.height, t.first
                )));
            }
        }
        let textures = self.textures.len();
        for m in &self.materials {
            for slot in [m.diffuse_texture, m.alpha_texture].into_iter().flatten() {
                if slot as usize >= textures {
                    return Err(a.invalid(format!("material `{}` names texture {slot} of {textures}", m.name)));
                }
            }
        }
        let nodes = a.column::<[u8; 80]>("bvh_node")?;
        let cast: Result<&[pbgi::raycast::CwBvhNode], _> = bytemuck::try_cast_slice(nodes);
        let Ok(nodes) = cast else { return Err(a.invalid("the BVH nodes are misaligned")) };
        if (n == 0) != nodes.is_empty() {
            return Err(a.invalid(format!("{} BVH nodes for {n} triangles", nodes.len())));
        }
        pbgi::raycast::validate_nodes(nodes, n).map_err(|e| a.invalid(format!("BVH: {e}")))?;
        Ok(())
    }
}
