//! From a scene description to the scene model: loads every OBJ, builds the material
//! table from the MTLs and the overrides, and fingerprints every file read.
//!
//! MTL materials become, unless overridden: `illum` 3 or 5 → mirror (tint `Ks`, white if
//! absent); `illum` 4, 6 or 7 → dielectric (IOR `Ni`, 1.5 if absent); anything else →
//! diffuse with `Kd` (grey 0.5 if absent). `Ke` is emission (unless `mtl_emitters` is
//! false). Materials of the same name in several MTLs are one material (the first wins).
//! `map_Kd` (reflectance) and `map_d` (cut-out mask) textures are loaded relative to their
//! MTL file, each file once ([`crate::texture_load`]), unless `[scene] textures = false`;
//! a texture that cannot be read or decoded is a warning naming it, and the material falls
//! back to `Kd` (or to no cut-out). Triangles repeating an earlier one (same vertices,
//! same winding, in any file: [`pbgi::triangle::duplicates`]) are dropped with a warning.

use crate::container::InputRecord;
use crate::fingerprint::{self, Fingerprint, Fingerprinter};
use crate::obj::{self, NO_MATERIAL, ObjError};
use crate::scene_archive::SceneInfo;
use crate::scene_desc::{MaterialOverride, SceneDesc};
use crate::texture_load::{self, TextureUse};
use crate::toml_reader::DescError;
use pbgi::Rgb;
use pbgi::bounds::Aabb;
use pbgi::material::{Material, MaterialKind};
use pbgi::scene::Scene;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum SceneLoadError {
    #[error(transparent)]
    Desc(#[from] DescError),
    #[error(transparent)]
    Obj(#[from] ObjError),
    #[error("{}: the scene has no triangles with area (all {degenerate} input triangles are degenerate or the OBJ files are empty); check the [[geometry]] files", path.display())]
    Empty { path: PathBuf, degenerate: u64 },
    #[error("{}: material `{name}`: {reason}", mtl.display())]
    BadMaterial { mtl: PathBuf, name: String, reason: String },
}

/// A loaded scene with everything needed to write `scene.pbgi`.
pub struct LoadedScene {
    pub desc: SceneDesc,
    pub scene: Scene,
    pub info: SceneInfo,
    /// scene.toml, every OBJ and MTL, with content fingerprints.
    pub inputs: Vec<InputRecord>,
    /// Digest of all inputs' contents (in order).
    pub inputs_fingerprint: Fingerprint,
    /// Human-readable warnings (skipped triangles, repaired normals, …).
    pub warnings: Vec<String>,
}

/// Reads `scene.toml` at `path` and everything it names.
pub fn load(path: &Path) -> Result<LoadedScene, SceneLoadError> {
    load_with(path, false)
}

/// [`load`], with `no_textures` overriding `[scene] textures` (MTL `Kd` alone).
pub fn load_with(path: &Path, no_textures: bool) -> Result<LoadedScene, SceneLoadError> {
    let src = crate::toml_reader::read_text(path)?;
    let mut desc = SceneDesc::parse(path, &src)?;
    desc.textures &= !no_textures;

    let mut inputs = vec![InputRecord {
        role: "scene.toml".into(),
        path: path.display().to_string(),
        fingerprint: fingerprint::of_bytes(src.as_bytes()).0,
    }];
    let mut scene = Scene::default();
    let mut mtl_sources: Vec<PathBuf> = Vec::new();
    let mut warnings = Vec::new();
    let mut degenerate = 0;
    let mut textures = TextureTable::default();
    for g in &desc.geometry {
        let geo = obj::load(&g.obj, &g.transform)?;
        for (i, (file, bytes)) in geo.files.iter().enumerate() {
            inputs.push(InputRecord {
                role: if i == 0 { "obj".into() } else { "mtl".into() },
                path: file.display().to_string(),
                fingerprint: fingerprint::of_bytes(bytes).0,
            });
        }
        let mtl_file = geo.files.get(1).map_or_else(|| g.obj.clone(), |f| f.0.clone());
        // Local material ids → global ids, merging by name.
        let mut remap = Vec::with_capacity(geo.materials.len());
        for m in &geo.materials {
            let id = match scene.materials.iter().position(|e| e.name == m.name) {
                Some(id) => id,
                None => {
                    let mut material = from_mtl(m, desc.mtl_emitters).map_err(|reason| {
                        SceneLoadError::BadMaterial { mtl: mtl_file.clone(), name: m.name.clone(), reason }
                    })?;
                    if desc.textures {
                        let dir = mtl_file.parent().unwrap_or(Path::new(""));
                        let mut slot = |name: &Option<String>, key: &str, usage: TextureUse| {
                            let name = name.as_deref()?;
                            textures.get(
                                dir,
                                name,
                                usage,
                                &m.name,
                                key,
                                &mut scene.textures,
                                &mut inputs,
                                &mut warnings,
                            )
                        };
                        material.diffuse_texture = slot(&m.diffuse_texture, "map_Kd", TextureUse::Colour);
                        material.alpha_texture = slot(&m.dissolve_texture, "map_d", TextureUse::Mask);
                    }
                    scene.materials.push(material);
                    mtl_sources.push(mtl_file.clone());
                    scene.materials.len() - 1
                }
            };
            remap.push(id as u32);
        }
        let mut default_id = None;
        let mesh = geo.mesh;
        for t in 0..mesh.len() {
            let local = mesh.material[t];
            let global = if local == NO_MATERIAL {
                *default_id.get_or_insert_with(|| {
                    scene.materials.push(Material::default_diffuse("default"));
                    mtl_sources.push(g.obj.clone());
                    scene.materials.len() as u32 - 1
                })
            } else {
                remap[local as usize]
            };
            scene.mesh.push(mesh.positions[t], mesh.normals[t], mesh.uvs[t], global);
        }
        let s = geo.stats;
        degenerate += s.degenerate;
        let name = g.obj.display();
        if s.degenerate > 0 {
            warnings.push(format!("{name}: skipped {} degenerate or zero-area triangles", s.degenerate));
        }
        if s.repaired_normals > 0 {
            warnings.push(format!(
                "{name}: {} triangles had missing, NaN, zero or back-facing vertex normals; used the face normal",
                s.repaired_normals
            ));
        }
        if s.rewound > 0 {
            warnings
                .push(format!("{name}: re-wound {} triangles whose vertex normals all faced their back", s.rewound));
        }
        if s.without_material > 0 {
            warnings.push(format!(
                "{name}: {} triangles name no material; they get grey diffuse `default`",
                s.without_material
            ));
        }
    }
    if scene.mesh.is_empty() {
        return Err(SceneLoadError::Empty { path: path.to_owned(), degenerate });
    }
    let duplicate = pbgi::triangle::duplicates(&scene.mesh.positions);
    let dropped = duplicate.iter().filter(|&&d| d).count();
    if dropped > 0 {
        let keep: Vec<u32> = (0..duplicate.len() as u32).filter(|&t| !duplicate[t as usize]).collect();
        scene.mesh = scene.mesh.permuted(&keep);
        warnings.push(format!(
            "{}: dropped {dropped} duplicate triangles (the same three vertices and winding as an earlier one; the first one's material is kept)",
            path.display()
        ));
    }
    for o in &desc.materials {
        apply_override(&mut scene.materials, o, &desc.path)?;
    }
    scene.lights = desc.lights.clone();

    let bounds = scene.mesh.positions.iter().flatten().fold(Aabb::EMPTY, |b, p| b.grown(*p));
    let total_area = scene.mesh.positions.iter().map(pbgi::triangle::area).sum();
    let info = SceneInfo {
        name: desc.name.clone(),
        bounds_min: bounds.min.to_array(),
        bounds_max: bounds.max.to_array(),
        total_area,
        triangles: scene.mesh.len() as u64,
        degenerate_skipped: degenerate,
    };
    let mut fp = Fingerprinter::new();
    for i in &inputs {
        fp.str(&i.role).bytes(&i.fingerprint);
    }
    Ok(LoadedScene { desc, scene, info, inputs, inputs_fingerprint: fp.finish(), warnings })
}

/// The textures loaded so far, by file and use (materials often share one).
#[derive(Default)]
struct TextureTable {
    loaded: Vec<(PathBuf, TextureUse, Option<u32>)>,
}

impl TextureTable {
    /// The index of texture `name` (relative to the MTL's folder `dir`) for `usage`,
    /// loading it on first use; `None`, with a warning, when it cannot be loaded.
    #[allow(clippy::too_many_arguments)]
    fn get(
        &mut self,
        dir: &Path,
        name: &str,
        usage: TextureUse,
        material: &str,
        key: &str,
        out: &mut Vec<pbgi::texture::TextureImage>,
        inputs: &mut Vec<InputRecord>,
        warnings: &mut Vec<String>,
    ) -> Option<u32> {
        // MTL files written on Windows use backslashes.
        let path = dir.join(name.trim().replace('\\', "/"));
        if let Some((_, _, id)) = self.loaded.iter().find(|(p, u, _)| *p == path && *u == usage) {
            return *id;
        }
        let fallback = match usage {
            TextureUse::Colour => "shading with its Kd",
            TextureUse::Mask => "without the cut-out",
        };
        let id = match std::fs::read(&path) {
            Err(e) => {
                warnings.push(format!("material `{material}`: {key} {}: {e}; {fallback}", path.display()));
                None
            }
            Ok(bytes) => {
                inputs.push(InputRecord {
                    role: "texture".into(),
                    path: path.display().to_string(),
                    fingerprint: fingerprint::of_bytes(&bytes).0,
                });
                match texture_load::load(&path, &bytes, usage) {
                    Ok(t) => {
                        out.push(t);
                        Some(out.len() as u32 - 1)
                    }
                    Err(e) => {
                        warnings.push(format!("material `{material}`: {key} {}: {e}; {fallback}", path.display()));
                        None
                    }
                }
            }
        };
        self.loaded.push((path, usage, id));
        id
    }
}

fn rgb(v: Option<[f32; 3]>) -> Option<Rgb> {
    v.map(Rgb::from_array)
}

fn from_mtl(m: &tobj::Material, emitters: bool) -> Result<Material, String> {
    let diffuse = rgb(m.diffuse).unwrap_or(Rgb::splat(0.5));
    let specular = rgb(m.specular).unwrap_or(Rgb::ZERO);
    let emission = if emitters { rgb(m.emissive).unwrap_or(Rgb::ZERO) } else { Rgb::ZERO };
    for (what, v) in [("Kd", diffuse), ("Ks", specular), ("Ke", emission)] {
        if !v.is_finite() || v.min_element() < 0.0 {
            return Err(format!("{what} {v} must be finite and non-negative"));
        }
    }
    if diffuse.max_element() > 1.0 {
        return Err(format!("Kd {diffuse} exceeds 1 (it would create energy); scale it below 1"));
    }
    let kind = match m.illumination_model {
        Some(3 | 5) => MaterialKind::Mirror,
        Some(4 | 6 | 7) => {
            let ior = m.optical_density.unwrap_or(1.5);
            if !(ior.is_finite() && ior > 1.0) {
                return Err(format!("Ni {ior} must be a finite IOR above 1"));
            }
            MaterialKind::Dielectric { ior }
        }
        _ => MaterialKind::Diffuse,
    };
    let specular = if kind == MaterialKind::Mirror && m.specular.is_none() { Rgb::ONE } else { specular };
    Ok(Material {
        name: m.name.clone(),
        kind,
        diffuse,
        specular,
        emission,
        two_sided: false,
        diffuse_texture: None,
        alpha_texture: None,
    })
}

fn apply_override(materials: &mut [Material], o: &MaterialOverride, scene_file: &Path) -> Result<(), DescError> {
    let known: Vec<String> = materials.iter().map(|m| m.name.clone()).collect();
    let Some(m) = materials.iter_mut().find(|m| m.name == o.mtl_name) else {
        return Err(DescError {
            file: scene_file.to_owned(),
            line: o.line,
            key: format!("materials.{}", o.mtl_name),
            message: format!("no MTL material is named `{}` (the scene's materials: {})", o.mtl_name, known.join(", ")),
        });
    };
    m.kind = o.kind;
    if let Some(r) = o.reflectance {
        if o.kind == MaterialKind::Mirror {
            m.specular = r;
        } else {
            m.diffuse = r;
        }
    } else if o.kind == MaterialKind::Mirror && m.specular == Rgb::ZERO {
        m.specular = Rgb::ONE;
    }
    if let Some(s) = o.specular {
        m.specular = s;
    }
    if let Some(e) = o.emission {
        m.emission = e;
    }
    if let Some(t) = o.two_sided {
        m.two_sided = t;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene_dir(toml: &str) -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("m.mtl"), "newmtl white\nKd 0.8 0.7 0.6\nnewmtl lamp\nKd 0.5 0.5 0.5\nKe 4 3 2\nnewmtl chrome\nillum 5\nKs 0.9 0.9 0.9\n").unwrap();
        std::fs::write(
            d.path().join("a.obj"),
            "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 2 2\nv 1 0 1\nv 0 1 1\nusemtl white\nf 1 2 3 4\nusemtl lamp\nf 1 2 6\nusemtl chrome\nf 1 4 7\nf 1 1 1\n",
        )
        .unwrap();
        std::fs::write(d.path().join("scene.toml"), toml).unwrap();
        d
    }

    #[test]
    fn mtl_kinds_emission_and_overrides() {
        let d = scene_dir(
            "[[geometry]]\nobj = \"a.obj\"\n[materials.white]\nkind = \"glossy\"\nphong_exponent = 50\nspecular = [0.2, 0.2, 0.2]\n",
        );
        let s = load(&d.path().join("scene.toml")).unwrap();
        assert_eq!(s.scene.mesh.len(), 4);
        assert_eq!(s.info.degenerate_skipped, 1);
        assert!(s.warnings.iter().any(|w| w.contains("skipped 1 degenerate")), "{:?}", s.warnings);
        let by_name = |n: &str| s.scene.materials.iter().find(|m| m.name == n).unwrap();
        assert!(matches!(by_name("white").kind, MaterialKind::Glossy { .. }));
        assert_eq!(by_name("white").diffuse, Rgb::new(0.8, 0.7, 0.6));
        assert_eq!(by_name("lamp").emission, Rgb::new(4.0, 3.0, 2.0));
        assert_eq!(by_name("chrome").kind, MaterialKind::Mirror);
        assert_eq!(s.inputs.len(), 3);
        assert!((s.info.total_area - 2.0).abs() < 1e-9);
    }

    #[test]
    fn override_of_an_unknown_material_names_the_line() {
        let d = scene_dir("[[geometry]]\nobj = \"a.obj\"\n\n[materials.whte]\nkind = \"diffuse\"\n");
        let e = load(&d.path().join("scene.toml")).err().unwrap();
        let msg = e.to_string();
        assert!(msg.contains("scene.toml:4") && msg.contains("whte") && msg.contains("white"), "{msg}");
    }

    #[test]
    fn mtl_emitters_off_removes_emission_and_empty_scenes_are_refused() {
        let d = scene_dir("[scene]\nmtl_emitters = false\n[[geometry]]\nobj = \"a.obj\"\n");
        let s = load(&d.path().join("scene.toml")).unwrap();
        assert!(s.scene.materials.iter().all(|m| !m.is_emissive()));
        std::fs::write(d.path().join("empty.obj"), "# nothing\n").unwrap();
        std::fs::write(d.path().join("scene.toml"), "[[geometry]]\nobj = \"empty.obj\"\n").unwrap();
        assert!(matches!(load(&d.path().join("scene.toml")), Err(SceneLoadError::Empty { .. })));
    }
}
