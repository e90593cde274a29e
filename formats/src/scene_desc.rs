//! `scene.toml`: what a scene is made of and how to bake it. The format is documented
//! in docs/scene-format.md; every key is checked here, and an unknown key, an unknown
//! kind or an out-of-range value is an error naming the file, line and key.
//!
//! The description is resolved but not loaded: OBJ paths are made absolute against the
//! scene file's folder, transforms are composed, lights are converted to the model's
//! units (degrees → radians). [`crate::scene_load`] reads the geometry.

use crate::toml_reader::{DescError, Doc, TableReader};
use glam::{Affine3A, Quat, Vec3};
use pbgi::Rgb;
use pbgi::bake::BakeParams;
use pbgi::gather::GatherParams;
use pbgi::light::{Light, LightKind};
use pbgi::material::{Lobe, MaterialKind};
use pbgi::surfelize::{SurfelDensity, SurfelizeParams};
use std::path::{Path, PathBuf};

pub use crate::toml_reader::DescError as SceneDescError;

/// Largest magnitude accepted for coordinates and colours: beyond it f32 geometry loses
/// all precision and radiance sums overflow.
const BIG: f64 = 1e12;

#[derive(Clone, Debug, PartialEq)]
pub struct GeometryDesc {
    pub obj: PathBuf,
    /// Object → world: translate · rotate · scale (Mitsuba's `to_world` order).
    pub transform: Affine3A,
    pub line: usize,
}

/// A material override, applied on top of what the MTL says for the same name.
#[derive(Clone, Debug, PartialEq)]
pub struct MaterialOverride {
    pub mtl_name: String,
    pub kind: MaterialKind,
    pub reflectance: Option<Rgb>,
    pub specular: Option<Rgb>,
    pub emission: Option<Rgb>,
    pub two_sided: Option<bool>,
    pub line: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SceneDesc {
    /// The scene.toml this came from.
    pub path: PathBuf,
    pub name: String,
    /// MTL `Ke` makes triangles area lights (default true).
    pub mtl_emitters: bool,
    /// MTL `map_Kd` and `map_d` textures are loaded (default true; false shades with `Kd`).
    pub textures: bool,
    pub geometry: Vec<GeometryDesc>,
    pub materials: Vec<MaterialOverride>,
    pub lights: Vec<Light>,
    pub surfelize: SurfelizeParams,
    /// Shadow-ray counts and seed of bake-direct (the seed is `[bake] seed`, shared).
    pub bake: BakeParams,
    /// Gather's defaults (`[gather]`); the command line overrides them.
    pub gather: GatherSettings,
}

/// Defaults for gather from `[gather]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GatherSettings {
    pub params: GatherParams,
    /// Shadow rays per polygonal light per pixel sample, and sky rays.
    pub light_samples: u32,
    pub sky_samples: u32,
    /// Factorized gathering's parallax tolerance ε; `None` gathers every receiver alone.
    pub factorized: Option<f32>,
    /// Interpolated gathering's tolerance; `None` gathers every receiver.
    pub interpolation: Option<f32>,
}

impl Default for GatherSettings {
    fn default() -> Self {
        let r = pbgi::render::RenderParams::default();
        GatherSettings {
            params: r.gather,
            light_samples: r.light.light,
            sky_samples: r.light.sky,
            factorized: r.factorized.map(|f| f.parallax),
            interpolation: r.interpolation,
        }
    }
}

impl SceneDesc {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, DescError> {
        Self::parse(path, &crate::toml_reader::read_text(path)?)
    }

    /// Parses `src` as the contents of `path` (relative OBJ paths resolve against its folder).
    pub fn parse(path: &Path, src: &str) -> Result<Self, DescError> {
        let doc = Doc { path, src };
        let parsed = doc.parse()?;
        let root = TableReader::root(&doc, &parsed);
        let dir = path.parent().map(Path::to_owned).unwrap_or_default();

        let default_name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        let (name, mtl_emitters, textures) = match root.table("scene")? {
            Some(t) => {
                let name = t.string("name")?.unwrap_or(default_name);
                let emitters = t.bool("mtl_emitters")?.unwrap_or(true);
                let textures = t.bool("textures")?.unwrap_or(true);
                t.finish(&["name", "mtl_emitters", "textures"])?;
                (name, emitters, textures)
            }
            None => (default_name, true, true),
        };

        let geometry = root.tables("geometry")?.iter().map(|g| geometry(g, &dir)).collect::<Result<Vec<_>, _>>()?;
        if geometry.is_empty() {
            return Err(root.missing("geometry", "add a [[geometry]] table with obj = \"FILE.obj\""));
        }

        let materials = match root.table("materials")? {
            Some(t) => t.named_tables()?.iter().map(|(n, m)| material(n, m)).collect::<Result<Vec<_>, _>>()?,
            None => vec![],
        };

        let mut lights = Vec::new();
        for (i, l) in root.tables("light")?.iter().enumerate() {
            lights.push(light(l, i)?);
        }
        if let Some((a, b)) = duplicate(lights.iter().map(|l| l.name.as_str())) {
            return Err(root.error("light", format!("two lights are named `{a}`{b}")));
        }

        let (surfelize, bake) = match root.table("bake")? {
            Some(b) => bake(&b)?,
            None => (SurfelizeParams::default(), BakeParams::default()),
        };
        let gather = match root.table("gather")? {
            Some(g) => gather(&g)?,
            None => GatherSettings::default(),
        };
        root.finish(&["scene", "geometry", "materials", "light", "bake", "gather"])?;
        Ok(SceneDesc {
            path: path.to_owned(),
            name,
            mtl_emitters,
            textures,
            geometry,
            materials,
            lights,
            surfelize,
            bake,
            gather,
        })
    }
}

fn duplicate<'a>(names: impl Iterator<Item = &'a str>) -> Option<(String, String)> {
    let mut seen = std::collections::HashSet::new();
    for n in names {
        if !seen.insert(n) {
            return Some((n.to_owned(), String::new()));
        }
    }
    None
}

fn geometry(t: &TableReader<'_, '_>, dir: &Path) -> Result<GeometryDesc, DescError> {
    let obj = t.string("obj")?.ok_or_else(|| t.missing("obj", "give the OBJ file, relative to scene.toml"))?;
    let translate = t.vec3_in("translate", -BIG, BIG)?.unwrap_or(Vec3::ZERO);
    let scale = t.scalar_or_vec3_in("scale", -BIG, BIG)?.unwrap_or(Vec3::ONE);
    if scale.abs().min_element() < 1e-30 {
        return Err(t.error("scale", "a zero scale flattens the geometry"));
    }
    let rotation = match t.table("rotate")? {
        Some(r) => {
            let axis =
                r.vec3_in("axis", -BIG, BIG)?.ok_or_else(|| r.missing("axis", "give the rotation axis [x, y, z]"))?;
            let degrees =
                r.f64_in("degrees", -1e6, 1e6)?.ok_or_else(|| r.missing("degrees", "give the angle in degrees"))?;
            r.finish(&["axis", "degrees"])?;
            if axis.length() < 1e-12 {
                return Err(r.error("axis", "the rotation axis has zero length"));
            }
            Quat::from_axis_angle(axis.normalize(), (degrees as f32).to_radians())
        }
        None => Quat::IDENTITY,
    };
    t.finish(&["obj", "translate", "rotate", "scale"])?;
    let obj = expand_variables(&obj).map_err(|m| t.error("obj", m))?;
    Ok(GeometryDesc {
        obj: dir.join(obj),
        transform: Affine3A::from_scale_rotation_translation(scale, rotation, translate),
        line: t.line(),
    })
}

/// Expands `${NAME}` and `${NAME:-default}` from the environment (so that a scene can
/// name data kept outside the project, e.g. `${PBGI_SPONZA:-../data}/sponza.obj`).
pub fn expand_variables(text: &str) -> Result<String, String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("${") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let end = after.find('}').ok_or_else(|| format!("`{text}`: `${{` without a closing `}}`"))?;
        let inner = &after[..end];
        let (name, default) = match inner.split_once(":-") {
            Some((n, d)) => (n, Some(d)),
            None => (inner, None),
        };
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!("`{text}`: `${{{inner}}}` is not a variable name"));
        }
        match (std::env::var(name), default) {
            (Ok(v), _) if !v.is_empty() => out.push_str(&v),
            (_, Some(d)) => out.push_str(d),
            _ => return Err(format!("`{text}`: environment variable {name} is not set; set it to the data folder")),
        }
        rest = &after[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

const MATERIAL_KINDS: &str = "diffuse, glossy, mirror, conductor, dielectric";

fn material(name: &str, t: &TableReader<'_, '_>) -> Result<MaterialOverride, DescError> {
    let kind_name = t.string("kind")?.ok_or_else(|| t.missing("kind", &format!("one of {MATERIAL_KINDS}")))?;
    let mut keys = vec!["kind", "reflectance", "emission", "two_sided"];
    let kind = match kind_name.as_str() {
        "diffuse" => MaterialKind::Diffuse,
        "mirror" => MaterialKind::Mirror,
        "glossy" => {
            keys.extend(["specular", "phong_exponent", "ggx_roughness"]);
            let phong = t.f32_in("phong_exponent", 0.0, 1e7)?;
            let ggx = t.f32_in("ggx_roughness", 1e-4, 1.0)?;
            let lobe = match (phong, ggx) {
                (Some(exponent), None) => Lobe::Phong { exponent },
                (None, Some(roughness)) => Lobe::Ggx { roughness },
                (Some(_), Some(_)) => {
                    return Err(t.error("ggx_roughness", "give phong_exponent or ggx_roughness, not both"));
                }
                (None, None) => {
                    return Err(t.missing("phong_exponent", "a glossy material needs phong_exponent or ggx_roughness"));
                }
            };
            MaterialKind::Glossy { lobe }
        }
        "conductor" => {
            keys.extend(["eta", "k", "roughness"]);
            // Defaults: aluminium at (650, 550, 450) nm, roughly.
            let eta = t.vec3_in("eta", 1e-3, 100.0)?.unwrap_or(Vec3::new(1.66, 0.88, 0.52));
            let k = t.vec3_in("k", 0.0, 100.0)?.unwrap_or(Vec3::new(9.22, 6.27, 4.84));
            let roughness = t.f32_in("roughness", 0.0, 1.0)?.unwrap_or(0.0);
            MaterialKind::Conductor { eta, k, roughness }
        }
        "dielectric" => {
            keys.push("ior");
            let ior = t.f32_in("ior", 1.0001, 10.0)?.unwrap_or(1.5);
            MaterialKind::Dielectric { ior }
        }
        other => {
            return Err(t.error("kind", format!("unknown material kind `{other}` (expected one of {MATERIAL_KINDS})")));
        }
    };
    let reflectance = t.vec3_in("reflectance", 0.0, 1.0)?;
    let specular = if matches!(kind, MaterialKind::Glossy { .. }) { t.vec3_in("specular", 0.0, 1.0)? } else { None };
    let emission = t.vec3_in("emission", 0.0, BIG)?;
    let two_sided = t.bool("two_sided")?;
    t.finish(&keys)?;
    Ok(MaterialOverride { mtl_name: name.to_owned(), kind, reflectance, specular, emission, two_sided, line: t.line() })
}

const LIGHT_KINDS: &str = "quad, point, spot, directional, sky";

fn light(t: &TableReader<'_, '_>, index: usize) -> Result<Light, DescError> {
    let name = t.string("name")?.unwrap_or_else(|| format!("light{index}"));
    let named = |mut e: DescError| {
        e.message = format!("light `{name}`: {}", e.message);
        e
    };
    let kind_name = t.string("kind")?.ok_or_else(|| named(t.missing("kind", &format!("one of {LIGHT_KINDS}"))))?;
    let require = |v: Option<Vec3>, key: &str, what: &str| v.ok_or_else(|| named(t.missing(key, what)));
    let color = |key: &str| t.vec3_in(key, 0.0, BIG).map_err(named);
    let point = |key: &str| t.vec3_in(key, -BIG, BIG).map_err(named);
    let (kind, keys): (LightKind, &[&str]) = match kind_name.as_str() {
        "quad" => {
            let corner = require(point("corner")?, "corner", "give the corner [x, y, z]")?;
            let edge_u = require(point("edge_u")?, "edge_u", "give the first edge vector")?;
            let edge_v = require(point("edge_v")?, "edge_v", "give the second edge vector")?;
            let radiance = require(color("radiance")?, "radiance", "give the radiance [r, g, b]")?;
            let two_sided = t.bool("two_sided").map_err(named)?.unwrap_or(false);
            let area = edge_u.cross(edge_v).length();
            if !(area > 0.0) {
                return Err(named(t.error("edge_u", "the quad has zero area (parallel or zero edges)")));
            }
            (
                LightKind::Quad { corner, edge_u, edge_v, radiance, two_sided },
                &["kind", "name", "corner", "edge_u", "edge_v", "radiance", "two_sided"],
            )
        }
        "point" => {
            let position = require(point("position")?, "position", "give the position [x, y, z]")?;
            let intensity = require(color("intensity")?, "intensity", "give the intensity [r, g, b] in W/sr")?;
            (LightKind::Point { position, intensity }, &["kind", "name", "position", "intensity"])
        }
        "spot" => {
            let position = require(point("position")?, "position", "give the position [x, y, z]")?;
            let target = point("target")?;
            let direction = match (point("direction")?, target) {
                (Some(d), None) => d,
                (None, Some(tg)) => tg - position,
                (Some(_), Some(_)) => {
                    return Err(named(t.error("target", "give direction or target, not both")));
                }
                (None, None) => {
                    return Err(named(t.missing("direction", "give direction or target")));
                }
            };
            if !(direction.length() > 0.0) {
                return Err(named(t.error("direction", "the spot direction has zero length")));
            }
            let intensity = require(color("intensity")?, "intensity", "give the intensity [r, g, b] in W/sr")?;
            let cutoff = t.f32_in("cutoff_angle", 1e-3, 90.0).map_err(named)?.unwrap_or(20.0);
            let beam = t.f32_in("beam_width", 0.0, 90.0).map_err(named)?.unwrap_or(cutoff * 0.75);
            if beam > cutoff {
                return Err(named(t.error("beam_width", format!("beam_width {beam}° exceeds cutoff_angle {cutoff}°"))));
            }
            (
                LightKind::Spot {
                    position,
                    direction: direction.normalize(),
                    intensity,
                    cutoff_angle: cutoff.to_radians(),
                    beam_width: beam.to_radians(),
                },
                &["kind", "name", "position", "direction", "target", "intensity", "cutoff_angle", "beam_width"],
            )
        }
        "directional" => {
            let direction = require(point("direction")?, "direction", "give the direction light travels [x, y, z]")?;
            if !(direction.length() > 0.0) {
                return Err(named(t.error("direction", "the direction has zero length")));
            }
            let irradiance = require(color("irradiance")?, "irradiance", "give the irradiance [r, g, b] in W/m²")?;
            let angular_radius = t.f32_in("angular_radius", 0.0, 45.0).map_err(named)?.unwrap_or(0.0);
            (
                LightKind::Directional {
                    direction: direction.normalize(),
                    irradiance,
                    angular_radius: angular_radius.to_radians(),
                },
                &["kind", "name", "direction", "irradiance", "angular_radius"],
            )
        }
        "sky" => {
            let radiance = require(color("radiance")?, "radiance", "give the radiance [r, g, b]")?;
            (LightKind::Sky { radiance }, &["kind", "name", "radiance"])
        }
        other => {
            return Err(named(
                t.error("kind", format!("unknown light kind `{other}` (expected one of {LIGHT_KINDS})")),
            ));
        }
    };
    t.finish(keys).map_err(named)?;
    Ok(Light { name, kind })
}

fn bake(t: &TableReader<'_, '_>) -> Result<(SurfelizeParams, BakeParams), DescError> {
    let mut p = SurfelizeParams::default();
    let mut b = BakeParams::default();
    let radius = t.f32_in("surfel_radius", 1e-9, 1e9)?;
    let count = t.u64_in("surfel_count", 1, pbgi::surfelize::MAX_SURFELS)?;
    p.density = match (radius, count) {
        (Some(r), None) => SurfelDensity::Radius(r),
        (None, Some(n)) => SurfelDensity::Count(n),
        (Some(_), Some(_)) => {
            return Err(t.error("surfel_count", "give surfel_radius or surfel_count, not both"));
        }
        (None, None) => p.density,
    };
    if let Some(seed) = t.u64_in("seed", 0, u64::MAX)? {
        p.seed = seed;
        b.seed = seed;
    }
    if let Some(k) = t.f32_in("candidate_ratio", 1.0, f64::from(pbgi::surfelize::MAX_CANDIDATE_RATIO))? {
        p.candidate_ratio = k;
    }
    if let Some(n) = t.u64_in("light_samples", 0, 1 << 16)? {
        b.counts.light = n as u32;
    }
    if let Some(n) = t.u64_in("sky_samples", 0, 1 << 16)? {
        b.counts.sky = n as u32;
    }
    t.finish(&["surfel_radius", "surfel_count", "seed", "candidate_ratio", "light_samples", "sky_samples"])?;
    Ok((p, b))
}

fn gather(t: &TableReader<'_, '_>) -> Result<GatherSettings, DescError> {
    let mut g = GatherSettings::default();
    if let Some(v) = t.f32_in("max_solid_angle", 1e-6, 6.3)? {
        g.params.max_solid_angle = v;
    }
    if let Some(v) = t.u64_in("resolution", 2, 256)? {
        g.params.resolution = v as usize;
    }
    if let Some(v) = t.f32_in("near_field", 0.0, 6.3)? {
        g.params.near_field = v;
    }
    if let Some(v) = t.u64_in("light_samples", 0, 1 << 16)? {
        g.light_samples = v as u32;
    }
    if let Some(v) = t.u64_in("sky_samples", 0, 1 << 16)? {
        g.sky_samples = v as u32;
    }
    if let Some(v) = t.f32_in("factorized", 0.0, 1.0)? {
        g.factorized = (v > 0.0).then_some(v);
    }
    if let Some(v) = t.f32_in("interpolation", 0.0, 1.0)? {
        g.interpolation = (v > 0.0).then_some(v);
    }
    t.finish(&[
        "max_solid_angle",
        "resolution",
        "near_field",
        "light_samples",
        "sky_samples",
        "factorized",
        "interpolation",
    ])?;
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(src: &str) -> Result<SceneDesc, DescError> {
        SceneDesc::parse(Path::new("/s/box/scene.toml"), src)
    }

    const MINIMAL: &str = "[[geometry]]\nobj = \"box.obj\"\n";

    #[test]
    fn obj_paths_expand_environment_variables() {
        // SAFETY: only this test reads or writes these variable names.
        unsafe { std::env::set_var("PBGI_TEST_DATA_DIR", "/data/x") };
        assert_eq!(expand_variables("${PBGI_TEST_DATA_DIR}/a.obj").unwrap(), "/data/x/a.obj");
        assert_eq!(expand_variables("${PBGI_TEST_UNSET_VAR:-../d}/a.obj").unwrap(), "../d/a.obj");
        assert_eq!(expand_variables("plain.obj").unwrap(), "plain.obj");
        let e = expand_variables("${PBGI_TEST_UNSET_VAR}/a.obj").unwrap_err();
        assert!(e.contains("PBGI_TEST_UNSET_VAR is not set"), "{e}");
        assert!(expand_variables("${oops").is_err());
        assert!(expand_variables("${a b}").is_err());
    }

    #[test]
    fn minimal_scene_takes_defaults() {
        let d = parse(MINIMAL).unwrap();
        assert_eq!(d.name, "box");
        assert_eq!(d.geometry[0].obj, Path::new("/s/box/box.obj"));
        assert_eq!(d.geometry[0].transform, Affine3A::IDENTITY);
        assert!(d.mtl_emitters);
        assert_eq!(d.surfelize, SurfelizeParams::default());
        assert_eq!(d.bake, BakeParams::default());
    }

    #[test]
    fn full_scene_parses() {
        let src = r#"
[scene]
name = "demo"
mtl_emitters = false

[[geometry]]
obj = "a.obj"
translate = [1, 2, 3]
scale = 2
rotate = { axis = [0, 1, 0], degrees = 90 }

[materials.metal]
kind = "glossy"
phong_exponent = 1e4
specular = [0.5, 0.5, 0.5]

[materials.glass]
kind = "dielectric"
ior = 1.33

[[light]]
kind = "quad"
name = "key"
corner = [0, 1, 0]
edge_u = [1, 0, 0]
edge_v = [0, 0, 1]
radiance = [10, 10, 10]

[[light]]
kind = "spot"
position = [0, 2, 0]
target = [0, 0, 0]
intensity = [5, 5, 5]
cutoff_angle = 30
beam_width = 20

[[light]]
kind = "directional"
direction = [0, -1, 0]
irradiance = [3, 3, 3]
angular_radius = 0.27

[[light]]
kind = "sky"
radiance = [0.1, 0.2, 0.3]

[bake]
surfel_radius = 0.01
seed = 7
light_samples = 32
sky_samples = 0

[gather]
max_solid_angle = 0.01
resolution = 24
interpolation = 0
"#;
        let d = parse(src).unwrap();
        assert_eq!(d.name, "demo");
        assert!(!d.mtl_emitters);
        assert!(d.textures);
        let p = d.geometry[0].transform.transform_point3(Vec3::new(1.0, 0.0, 0.0));
        assert!((p - Vec3::new(1.0, 2.0, 1.0)).length() < 1e-5, "{p}");
        assert_eq!(d.materials.len(), 2);
        assert_eq!(d.materials[0].kind, MaterialKind::Glossy { lobe: Lobe::Phong { exponent: 1e4 } });
        assert_eq!(d.lights.len(), 4);
        assert_eq!(d.lights[1].name, "light1");
        match d.lights[1].kind {
            LightKind::Spot { direction, cutoff_angle, .. } => {
                assert!((direction + Vec3::Y).length() < 1e-6);
                assert!((cutoff_angle - 30f32.to_radians()).abs() < 1e-6);
            }
            _ => panic!("not a spot"),
        }
        assert_eq!(d.surfelize.density, SurfelDensity::Radius(0.01));
        assert_eq!(d.surfelize.seed, 7);
        assert_eq!((d.bake.seed, d.bake.counts.light, d.bake.counts.sky), (7, 32, 0));
        assert_eq!((d.gather.params.max_solid_angle, d.gather.params.resolution), (0.01, 24));
        assert_eq!(d.gather.interpolation, None, "interpolation = 0 gathers every receiver");
        assert_eq!(parse(MINIMAL).unwrap().gather.interpolation, Some(pbgi::render::DEFAULT_INTERPOLATION_TOLERANCE));
    }

    fn err(src: &str) -> DescError {
        parse(src).unwrap_err()
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let e = err("[[geometry]]\nobj = \"a.obj\"\n\n[bake]\nsurfel_cuont = 5\n");
        assert_eq!(e.line, 5);
        assert_eq!(e.key, "bake.surfel_cuont");
        assert!(e.to_string().starts_with("/s/box/scene.toml:5: `bake.surfel_cuont`: unknown key"), "{e}");
        let e = err("[[geometry]]\nobj = \"a.obj\"\ncolour = 1\n");
        assert_eq!((e.line, e.key.as_str()), (3, "geometry[0].colour"));
        let e = err("[[geometry]]\nobj = \"a.obj\"\n[render]\n");
        assert_eq!((e.line, e.key.as_str()), (3, "render"));
    }

    #[test]
    fn unknown_kinds_are_refused() {
        let e = err("[[geometry]]\nobj = \"a.obj\"\n[materials.white]\nkind = \"plastic\"\n");
        assert_eq!((e.line, e.key.as_str()), (4, "materials.white.kind"));
        assert!(e.message.contains("unknown material kind `plastic`"), "{e}");
        let e = err("[[geometry]]\nobj = \"a.obj\"\n[[light]]\nname = \"fill\"\nkind = \"laser\"\n");
        assert!(e.message.contains("light `fill`") && e.message.contains("unknown light kind"), "{e}");
        // A key that belongs to another kind is unknown for this one.
        let e = err("[[geometry]]\nobj = \"a.obj\"\n[materials.w]\nkind = \"diffuse\"\nior = 1.5\n");
        assert_eq!((e.line, e.key.as_str()), (5, "materials.w.ior"));
    }

    #[test]
    fn out_of_range_values_are_refused() {
        let cases = [
            ("[materials.w]\nkind = \"diffuse\"\nreflectance = [0.5, 1.5, 0.5]\n", 5, "materials.w.reflectance"),
            ("[bake]\nsurfel_count = 0\n", 4, "bake.surfel_count"),
            ("[bake]\nsurfel_radius = -1\n", 4, "bake.surfel_radius"),
            ("[[light]]\nkind = \"sky\"\nradiance = [-1, 0, 0]\n", 5, "light[0].radiance"),
            (
                "[[light]]\nkind = \"quad\"\ncorner = [0,0,0]\nedge_u = [1,0,0]\nedge_v = [2,0,0]\nradiance = [1,1,1]\n",
                6,
                "light[0].edge_u",
            ),
            ("[materials.g]\nkind = \"glossy\"\nggx_roughness = 0\n", 5, "materials.g.ggx_roughness"),
            ("[materials.g]\nkind = \"dielectric\"\nior = nan\n", 5, "materials.g.ior"),
            ("[gather]\nresolution = 1\n", 4, "gather.resolution"),
            ("[gather]\nmax_solid_angel = 0.1\n", 4, "gather.max_solid_angel"),
            ("[gather]\ninterpolation = 1.5\n", 4, "gather.interpolation"),
        ];
        for (tail, line, key) in cases {
            let e = err(&format!("{MINIMAL}{tail}"));
            assert_eq!((e.line, e.key.as_str()), (line, key), "{e}");
        }
        let e = err(&format!(
            "{MINIMAL}[[light]]\nname = \"key\"\nkind = \"quad\"\ncorner = [0,0,0]\nedge_u = [1,0,0]\nedge_v = [0,0,0]\nradiance = [1,1,1]\n"
        ));
        assert!(e.message.contains("light `key`") && e.message.contains("zero area"), "{e}");
    }

    #[test]
    fn syntax_errors_and_missing_geometry_name_the_line() {
        let e = err("[[geometry]]\nobj = \"a.obj\n");
        assert_eq!(e.line, 2);
        assert!(e.message.contains("TOML syntax error"), "{e}");
        let e = err("[bake]\nseed = 1\n");
        assert_eq!(e.key, "geometry");
        let e = err("[[geometry]]\nobj = 3\n");
        assert!(e.message.contains("expected a string"), "{e}");
    }
}
