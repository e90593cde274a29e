//! A loaded scene and one shot as a Mitsuba 3 scene (XML, version 3.0.0) with its
//! triangles as binary PLY meshes, one per material, so that an independent renderer
//! can check pbgi's conventions (units, linear RGB, light radiance, camera axes).
//!
//! The mapping (exact unless marked ≈; every ≈ and every loss comes with a warning;
//! textures are not exported yet, a warning per textured material says so):
//!
//! - Triangles: world space as pbgi loaded them (transforms applied), vertices shared
//!   where position and normal agree. Flat meshes (every vertex normal equal to the face
//!   normal) are written without normals and with `face_normals`, so Mitsuba does not
//!   smooth them; otherwise pbgi's shading normals go into the PLY.
//! - `diffuse` → `diffuse`; `mirror` → `conductor` with `material = none` (reflectance 1)
//!   tinted by the specular colour; `conductor` → `conductor` (smooth) or `roughconductor`
//!   (GGX, α = roughness) with pbgi's η and k; `dielectric` → `dielectric` (`int_ior`,
//!   outside 1). `glossy` is ρ_d/π plus an untinted specular lobe weighted by ρ_s; Mitsuba
//!   has no additive BSDF, so it becomes `blendbsdf` of weight w between `diffuse` with
//!   ρ_d/(1−w) and `roughconductor` (`material = none`, GGX) with ρ_s/w, w chosen to keep
//!   both in [0, 1] where possible (else unbounded colours). GGX lobes are exact; a Phong
//!   lobe of exponent n ≈ GGX of α = √(2/(n+2)) (Walter et al. 2007). `two_sided` wraps
//!   the BSDF in `twosided` (dielectrics are two-sided by nature).
//! - Emissive materials (MTL `Ke`) → `area` emitter on their mesh. Mitsuba area lights
//!   emit on the front only: a two-sided emitter loses its back side (warning).
//! - Quad lights → `rectangle` with an `area` emitter and a black BSDF. pbgi's quads are
//!   not geometry (no ray hits them); Mitsuba's rectangle is seen by the camera and
//!   casts shadows (warning); a two-sided quad loses its back side (warning).
//! - `point` → `point`; `spot` → `spot` (same linear falloff, angles in degrees);
//!   `directional` → `directional` (a sun's angular radius ≈ 0, warning); the skies
//!   (summed, as pbgi does) → one `constant` emitter.
//! - The shot → `perspective` with `fov_axis = y` (pbgi's fov is vertical) and a lookat
//!   transform (image x to the right, y down in both); `hdrfilm` of linear `rgb` with a
//!   `box` filter (`gaussian`, σ 0.5 px, for a Gaussian shot, as pbgi's); `independent`
//!   sampler; `path` integrator with pbgi's `max_depth` (same meaning, −1 unlimited).

use crate::shots::{PixelFilter, ShotDesc};
use glam::Vec3;
use pbgi::Rgb;
use pbgi::light::LightKind;
use pbgi::material::{Lobe, Material, MaterialKind};
use pbgi::scene::Scene;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{}: {reason}", path.display())]
    Io { path: PathBuf, reason: String },
}

/// What to render; the shot gives the camera and the defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExportOptions {
    pub spp: u32,
    /// Mitsuba's `max_depth`; `None` for unlimited (−1).
    pub max_depth: Option<u32>,
    /// Image size overriding the shot's (the field of view stays).
    pub size: Option<(u32, u32)>,
    pub seed: u64,
}

/// One mesh file, its path relative to the XML's folder ('/'-separated).
#[derive(Clone, Debug, PartialEq)]
pub struct MeshFile {
    pub path: String,
    pub material: String,
    pub triangles: usize,
    pub vertices: usize,
    pub bytes: Vec<u8>,
}

/// A Mitsuba scene ready to write.
#[derive(Clone, Debug, PartialEq)]
pub struct MitsubaScene {
    pub xml: String,
    pub meshes: Vec<MeshFile>,
    /// Everything the export could not map exactly.
    pub warnings: Vec<String>,
}

/// The folder of the meshes of `xml_path` (`NAME.xml` → `NAME-meshes`), relative to it.
pub fn mesh_folder_name(xml_path: &Path) -> String {
    let stem = xml_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
    format!("{}-meshes", sanitize(&stem))
}

/// Letters, digits, '-' and '_' (file names and XML ids).
fn sanitize(s: &str) -> String {
    let out: String =
        s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    if out.is_empty() { "_".into() } else { out }
}

/// Text safe inside a double-quoted XML attribute.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// Text safe inside an XML comment (no "--", no control characters).
fn comment(s: &str) -> String {
    let mut t: String = s.chars().map(|c| if (c as u32) < 0x20 { ' ' } else { c }).collect();
    while t.contains("--") {
        t = t.replace("--", "- -");
    }
    if t.ends_with('-') {
        t.push(' ');
    }
    t
}

/// "x, y, z", with −0 written as 0.
fn v3(v: Vec3) -> String {
    let z = |x: f32| if x == 0.0 { 0.0 } else { x };
    format!("{}, {}, {}", z(v.x), z(v.y), z(v.z))
}

/// An RGB property; colours outside [0, 1] of a reflectance need an unbounded texture.
fn rgb_property(out: &mut String, indent: &str, name: &str, c: Rgb, reflectance: bool) {
    if reflectance && (c.max_element() > 1.0 || c.min_element() < 0.0) {
        let _ = writeln!(out, "{indent}<texture type=\"srgb\" name=\"{name}\">");
        let _ = writeln!(out, "{indent}    <rgb name=\"color\" value=\"{}\"/>", v3(c));
        let _ = writeln!(out, "{indent}    <boolean name=\"unbounded\" value=\"true\"/>");
        let _ = writeln!(out, "{indent}</texture>");
    } else {
        let _ = writeln!(out, "{indent}<rgb name=\"{name}\" value=\"{}\"/>", v3(c));
    }
}

/// GGX α that matches a normalised Phong lobe of exponent `n` (Walter et al. 2007 give
/// α_b = √(2/(n+2)) for Beckmann; GGX is close at these widths).
pub fn phong_to_ggx_alpha(n: f32) -> f32 {
    (2.0 / (n + 2.0)).sqrt().clamp(1e-4, 1.0)
}

/// The blend weight w of the specular part of a glossy material and whether both scaled
/// colours ρ_d/(1−w), ρ_s/w fit in [0, 1].
fn glossy_weight(diffuse: Rgb, specular: Rgb) -> (f32, bool) {
    let (d, s) = (diffuse.max_element().max(0.0), specular.max_element().max(0.0));
    if d + s <= 0.0 {
        return (0.5, true);
    }
    (s / (d + s), d + s <= 1.0)
}

/// Writes the BSDF of `m` (without the `twosided` wrapper).
fn bsdf_body(out: &mut String, indent: &str, id: Option<&str>, m: &Material, warnings: &mut Vec<String>) {
    let id_attr = id.map(|i| format!(" id=\"{i}\"")).unwrap_or_default();
    let inner = format!("{indent}    ");
    match m.kind {
        MaterialKind::Diffuse => {
            let _ = writeln!(out, "{indent}<bsdf type=\"diffuse\"{id_attr}>");
            rgb_property(out, &inner, "reflectance", m.diffuse, true);
            let _ = writeln!(out, "{indent}</bsdf>");
        }
        MaterialKind::Mirror => {
            let _ = writeln!(out, "{indent}<bsdf type=\"conductor\"{id_attr}>");
            let _ = writeln!(out, "{inner}<string name=\"material\" value=\"none\"/>");
            rgb_property(out, &inner, "specular_reflectance", m.specular, true);
            let _ = writeln!(out, "{indent}</bsdf>");
        }
        MaterialKind::Conductor { eta, k, roughness } => {
            let ty = if roughness > 0.0 { "roughconductor" } else { "conductor" };
            let _ = writeln!(out, "{indent}<bsdf type=\"{ty}\"{id_attr}>");
            if roughness > 0.0 {
                let _ = writeln!(out, "{inner}<string name=\"distribution\" value=\"ggx\"/>");
                let _ = writeln!(out, "{inner}<float name=\"alpha\" value=\"{roughness}\"/>");
            }
            let _ = writeln!(out, "{inner}<rgb name=\"eta\" value=\"{}\"/>", v3(eta));
            let _ = writeln!(out, "{inner}<rgb name=\"k\" value=\"{}\"/>", v3(k));
            let _ = writeln!(out, "{indent}</bsdf>");
        }
        MaterialKind::Dielectric { ior } => {
            let _ = writeln!(out, "{indent}<bsdf type=\"dielectric\"{id_attr}>");
            let _ = writeln!(out, "{inner}<float name=\"int_ior\" value=\"{ior}\"/>");
            let _ = writeln!(out, "{inner}<float name=\"ext_ior\" value=\"1\"/>");
            let _ = writeln!(out, "{indent}</bsdf>");
        }
        MaterialKind::Glossy { lobe } => {
            let alpha = match lobe {
                Lobe::Ggx { roughness } => roughness,
                Lobe::Phong { exponent } => {
                    let a = phong_to_ggx_alpha(exponent);
                    warnings.push(format!(
                        "material `{}`: Mitsuba 3 has no Phong lobe; exponent {exponent} is approximated by GGX \
                         roughness {a:.4}",
                        m.name
                    ));
                    a
                }
            };
            let specular_lobe = |out: &mut String, indent: &str, id_attr: &str, tint: Rgb| {
                let _ = writeln!(out, "{indent}<bsdf type=\"roughconductor\"{id_attr}>");
                let _ = writeln!(out, "{indent}    <string name=\"material\" value=\"none\"/>");
                let _ = writeln!(out, "{indent}    <string name=\"distribution\" value=\"ggx\"/>");
                let _ = writeln!(out, "{indent}    <float name=\"alpha\" value=\"{alpha}\"/>");
                rgb_property(out, &format!("{indent}    "), "specular_reflectance", tint, true);
                let _ = writeln!(out, "{indent}</bsdf>");
            };
            let diffuse_lobe = |out: &mut String, indent: &str, id_attr: &str, rho: Rgb| {
                let _ = writeln!(out, "{indent}<bsdf type=\"diffuse\"{id_attr}>");
                rgb_property(out, &format!("{indent}    "), "reflectance", rho, true);
                let _ = writeln!(out, "{indent}</bsdf>");
            };
            if m.specular.max_element() <= 0.0 {
                diffuse_lobe(out, indent, &id_attr, m.diffuse);
            } else if m.diffuse.max_element() <= 0.0 {
                specular_lobe(out, indent, &id_attr, m.specular);
            } else {
                let (w, bounded) = glossy_weight(m.diffuse, m.specular);
                if !bounded {
                    warnings.push(format!(
                        "material `{}`: diffuse plus specular reflectance exceeds 1; exported with unbounded colours",
                        m.name
                    ));
                }
                let _ = writeln!(out, "{indent}<bsdf type=\"blendbsdf\"{id_attr}>");
                let _ = writeln!(out, "{inner}<float name=\"weight\" value=\"{w}\"/>");
                diffuse_lobe(out, &inner, "", m.diffuse / (1.0 - w));
                specular_lobe(out, &inner, "", m.specular / w);
                let _ = writeln!(out, "{indent}</bsdf>");
            }
        }
    }
}

/// Writes the material as a top-level BSDF with `id`.
fn bsdf(out: &mut String, id: &str, m: &Material, warnings: &mut Vec<String>) {
    let _ = writeln!(out, "    <!-- material `{}`: pbgi {} -->", comment(&m.name), m.kind.name());
    if m.diffuse_texture.is_some() || m.alpha_texture.is_some() {
        warnings.push(format!(
            "material `{}`: its textures (map_Kd, map_d) are not exported; Mitsuba shades it with Kd",
            m.name
        ));
    }
    let wrap = m.two_sided && !matches!(m.kind, MaterialKind::Dielectric { .. });
    if wrap {
        let _ = writeln!(out, "    <bsdf type=\"twosided\" id=\"{id}\">");
        bsdf_body(out, "        ", None, m, warnings);
        let _ = writeln!(out, "    </bsdf>");
    } else {
        bsdf_body(out, "    ", Some(id), m, warnings);
    }
}

/// The triangles of one material as a binary little-endian PLY.
struct PlyMesh {
    bytes: Vec<u8>,
    triangles: usize,
    vertices: usize,
    flat: bool,
}

fn ply_mesh(positions: &[[Vec3; 3]], normals: &[[Vec3; 3]]) -> PlyMesh {
    // Flat when every vertex normal is the face normal (to float noise).
    let flat = positions.iter().zip(normals).all(|(p, n)| match pbgi::triangle::geometric_normal(p) {
        Some(g) => n.iter().all(|v| v.dot(g) > 1.0 - 1e-5),
        None => true,
    });
    let mut index: HashMap<[u32; 6], u32> = HashMap::new();
    let mut verts: Vec<[f32; 6]> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::with_capacity(positions.len());
    for (p, n) in positions.iter().zip(normals) {
        let mut face = [0u32; 3];
        for k in 0..3 {
            let nn = if flat { Vec3::ZERO } else { n[k] };
            let v = [p[k].x, p[k].y, p[k].z, nn.x, nn.y, nn.z];
            // +0.0 and −0.0 are one vertex.
            let key = v.map(|x| if x == 0.0 { 0 } else { x.to_bits() });
            face[k] = *index.entry(key).or_insert_with(|| {
                verts.push(v);
                verts.len() as u32 - 1
            });
        }
        faces.push(face);
    }
    let mut bytes = Vec::new();
    let normal_props = if flat { "" } else { "property float nx\nproperty float ny\nproperty float nz\n" };
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by pbgi-export\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n{normal_props}element face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        verts.len(),
        faces.len()
    );
    bytes.extend_from_slice(header.as_bytes());
    let per_vertex = if flat { 3 } else { 6 };
    for v in &verts {
        for x in &v[..per_vertex] {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    for f in &faces {
        bytes.push(3);
        for i in f {
            bytes.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    PlyMesh { bytes, triangles: faces.len(), vertices: verts.len(), flat }
}

/// Row-major 4×4 of the affine map taking Mitsuba's rectangle [−1, 1]² × {0} (normal +z)
/// onto the parallelogram `corner + s·edge_u + t·edge_v`, s, t ∈ [0, 1].
pub fn rectangle_matrix(corner: Vec3, edge_u: Vec3, edge_v: Vec3) -> [f32; 16] {
    let a = 0.5 * edge_u;
    let b = 0.5 * edge_v;
    let n = edge_u.cross(edge_v).normalize_or_zero();
    let c = corner + a + b;
    [a.x, b.x, n.x, c.x, a.y, b.y, n.y, c.y, a.z, b.z, n.z, c.z, 0.0, 0.0, 0.0, 1.0]
}

/// Any vector not parallel to `d` (the up of a lookat along `d`).
fn up_for(d: Vec3) -> Vec3 {
    if d.normalize_or_zero().y.abs() < 0.9 { Vec3::Y } else { Vec3::X }
}

/// Maps `scene` and `shot` to a Mitsuba scene; meshes go under `mesh_dir` (relative to
/// the XML). `source` names what it came from (a comment in the XML).
pub fn export(scene: &Scene, shot: &ShotDesc, opts: &ExportOptions, mesh_dir: &str, source: &str) -> MitsubaScene {
    let mut warnings = Vec::new();
    let mut xml = String::new();
    let (width, height) = opts.size.unwrap_or((shot.width, shot.height));
    let max_depth = opts.max_depth.map_or(-1, |d| d as i64);

    let _ = writeln!(xml, "<?xml version=\"1.0\" encoding=\"utf-8\"?>");
    let _ = writeln!(xml, "<!-- Written by pbgi-export from {}, shot `{}`. -->", comment(source), comment(&shot.name));
    let _ = writeln!(xml, "<!-- Linear RGB; mapping notes: formats/src/mitsuba_export.rs in pbgi. -->");
    let _ = writeln!(xml, "<scene version=\"3.0.0\">");
    let _ = writeln!(xml, "    <integrator type=\"path\">");
    let _ = writeln!(xml, "        <integer name=\"max_depth\" value=\"{max_depth}\"/>");
    let _ = writeln!(xml, "    </integrator>");

    // The camera; clip planes from the scene's extent (pbgi clips nothing).
    let (lo, hi) = scene
        .mesh
        .positions
        .iter()
        .flatten()
        .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let far_corner = if lo.x <= hi.x { (lo - shot.eye).abs().max((hi - shot.eye).abs()).length() } else { 1.0 };
    let diag = if lo.x <= hi.x { (hi - lo).length() } else { 1.0 };
    let far_clip = (4.0 * far_corner).max(1e4);
    let near_clip = (1e-4 * diag).clamp(1e-6, 1e-2);
    let _ = writeln!(xml, "    <sensor type=\"perspective\">");
    let _ = writeln!(xml, "        <string name=\"fov_axis\" value=\"y\"/>");
    let _ = writeln!(xml, "        <float name=\"fov\" value=\"{}\"/>", shot.fov_degrees);
    let _ = writeln!(xml, "        <float name=\"near_clip\" value=\"{near_clip}\"/>");
    let _ = writeln!(xml, "        <float name=\"far_clip\" value=\"{far_clip}\"/>");
    let _ = writeln!(xml, "        <transform name=\"to_world\">");
    let _ = writeln!(
        xml,
        "            <lookat origin=\"{}\" target=\"{}\" up=\"{}\"/>",
        v3(shot.eye),
        v3(shot.target),
        v3(shot.up)
    );
    let _ = writeln!(xml, "        </transform>");
    let _ = writeln!(xml, "        <sampler type=\"independent\">");
    let _ = writeln!(xml, "            <integer name=\"sample_count\" value=\"{}\"/>", opts.spp);
    // Mitsuba's seed is 32-bit.
    let _ = writeln!(xml, "            <integer name=\"seed\" value=\"{}\"/>", opts.seed % (1 << 31));
    let _ = writeln!(xml, "        </sampler>");
    let _ = writeln!(xml, "        <film type=\"hdrfilm\">");
    let _ = writeln!(xml, "            <integer name=\"width\" value=\"{width}\"/>");
    let _ = writeln!(xml, "            <integer name=\"height\" value=\"{height}\"/>");
    let _ = writeln!(xml, "            <string name=\"pixel_format\" value=\"rgb\"/>");
    let _ = writeln!(xml, "            <string name=\"component_format\" value=\"float32\"/>");
    match shot.filter {
        PixelFilter::Box => {
            let _ = writeln!(xml, "            <rfilter type=\"box\"/>");
        }
        PixelFilter::Gaussian => {
            let _ = writeln!(xml, "            <rfilter type=\"gaussian\">");
            let _ = writeln!(xml, "                <float name=\"stddev\" value=\"0.5\"/>");
            let _ = writeln!(xml, "            </rfilter>");
        }
    }
    let _ = writeln!(xml, "        </film>");
    let _ = writeln!(xml, "    </sensor>");

    // Materials that some triangle uses, in table order.
    let mut used = vec![0usize; scene.materials.len()];
    for &m in &scene.mesh.material {
        if let Some(u) = used.get_mut(m as usize) {
            *u += 1;
        }
    }
    let ids: Vec<String> =
        scene.materials.iter().enumerate().map(|(i, m)| format!("mat{i}-{}", sanitize(&m.name))).collect();
    for (i, m) in scene.materials.iter().enumerate() {
        if used[i] > 0 {
            bsdf(&mut xml, &ids[i], m, &mut warnings);
        }
    }

    // One mesh per material.
    let mut meshes = Vec::new();
    for (i, m) in scene.materials.iter().enumerate() {
        if used[i] == 0 {
            continue;
        }
        let (mut pos, mut nor) = (Vec::with_capacity(used[i]), Vec::with_capacity(used[i]));
        for t in 0..scene.mesh.len() {
            if scene.mesh.material[t] as usize == i {
                pos.push(scene.mesh.positions[t]);
                nor.push(scene.mesh.normals[t]);
            }
        }
        let ply = ply_mesh(&pos, &nor);
        let path = format!("{mesh_dir}/{i:02}-{}.ply", sanitize(&m.name));
        let _ = writeln!(xml, "    <shape type=\"ply\">");
        let _ = writeln!(xml, "        <string name=\"filename\" value=\"{}\"/>", escape(&path));
        if ply.flat {
            let _ = writeln!(xml, "        <boolean name=\"face_normals\" value=\"true\"/>");
        }
        let _ = writeln!(xml, "        <ref id=\"{}\"/>", ids[i]);
        if m.is_emissive() {
            if m.two_sided {
                warnings.push(format!(
                    "material `{}`: Mitsuba area lights emit on the front side only; the back side's emission \
                     is not exported",
                    m.name
                ));
            }
            let _ = writeln!(xml, "        <emitter type=\"area\">");
            let _ = writeln!(xml, "            <rgb name=\"radiance\" value=\"{}\"/>", v3(m.emission));
            let _ = writeln!(xml, "        </emitter>");
        }
        let _ = writeln!(xml, "    </shape>");
        meshes.push(MeshFile {
            path,
            material: m.name.clone(),
            triangles: ply.triangles,
            vertices: ply.vertices,
            bytes: ply.bytes,
        });
    }

    // Lights.
    let mut sky = Rgb::ZERO;
    for l in &scene.lights {
        let name = &l.name;
        let _ = writeln!(xml, "    <!-- light `{}` ({}) -->", comment(name), l.kind.name());
        match l.kind {
            LightKind::Quad { corner, edge_u, edge_v, radiance, two_sided } => {
                warnings.push(format!(
                    "light `{name}`: a Mitsuba rectangle emitter is geometry (seen by the camera, casts shadows); \
                     pbgi's quad lights are not"
                ));
                if two_sided {
                    warnings.push(format!(
                        "light `{name}`: Mitsuba area lights emit on the front side only; the back side is not \
                         exported"
                    ));
                }
                let m = rectangle_matrix(corner, edge_u, edge_v);
                let values: Vec<String> = m.iter().map(|x| x.to_string()).collect();
                let _ = writeln!(xml, "    <shape type=\"rectangle\">");
                let _ = writeln!(xml, "        <transform name=\"to_world\">");
                let _ = writeln!(xml, "            <matrix value=\"{}\"/>", values.join(" "));
                let _ = writeln!(xml, "        </transform>");
                let _ = writeln!(xml, "        <bsdf type=\"diffuse\">");
                let _ = writeln!(xml, "            <rgb name=\"reflectance\" value=\"0, 0, 0\"/>");
                let _ = writeln!(xml, "        </bsdf>");
                let _ = writeln!(xml, "        <emitter type=\"area\">");
                let _ = writeln!(xml, "            <rgb name=\"radiance\" value=\"{}\"/>", v3(radiance));
                let _ = writeln!(xml, "        </emitter>");
                let _ = writeln!(xml, "    </shape>");
            }
            LightKind::Point { position, intensity } => {
                let _ = writeln!(xml, "    <emitter type=\"point\">");
                let _ = writeln!(xml, "        <point name=\"position\" value=\"{}\"/>", v3(position));
                let _ = writeln!(xml, "        <rgb name=\"intensity\" value=\"{}\"/>", v3(intensity));
                let _ = writeln!(xml, "    </emitter>");
            }
            LightKind::Spot { position, direction, intensity, cutoff_angle, beam_width } => {
                let _ = writeln!(xml, "    <emitter type=\"spot\">");
                let _ = writeln!(xml, "        <transform name=\"to_world\">");
                let _ = writeln!(
                    xml,
                    "            <lookat origin=\"{}\" target=\"{}\" up=\"{}\"/>",
                    v3(position),
                    v3(position + direction),
                    v3(up_for(direction))
                );
                let _ = writeln!(xml, "        </transform>");
                let _ = writeln!(xml, "        <rgb name=\"intensity\" value=\"{}\"/>", v3(intensity));
                let _ = writeln!(xml, "        <float name=\"cutoff_angle\" value=\"{}\"/>", cutoff_angle.to_degrees());
                let _ = writeln!(xml, "        <float name=\"beam_width\" value=\"{}\"/>", beam_width.to_degrees());
                let _ = writeln!(xml, "    </emitter>");
            }
            LightKind::Directional { direction, irradiance, angular_radius } => {
                if angular_radius > 0.0 {
                    warnings.push(format!(
                        "light `{name}`: Mitsuba's directional light has no angular radius; the sun of {:.3}° is \
                         exported as an ideal directional light of the same irradiance",
                        angular_radius.to_degrees()
                    ));
                }
                let _ = writeln!(xml, "    <emitter type=\"directional\">");
                let _ = writeln!(xml, "        <vector name=\"direction\" value=\"{}\"/>", v3(direction));
                let _ = writeln!(xml, "        <rgb name=\"irradiance\" value=\"{}\"/>", v3(irradiance));
                let _ = writeln!(xml, "    </emitter>");
            }
            LightKind::Sky { radiance } => sky += radiance,
        }
    }
    if sky != Rgb::ZERO {
        let _ = writeln!(xml, "    <emitter type=\"constant\">");
        let _ = writeln!(xml, "        <rgb name=\"radiance\" value=\"{}\"/>", v3(sky));
        let _ = writeln!(xml, "    </emitter>");
    }
    let _ = writeln!(xml, "</scene>");
    MitsubaScene { xml, meshes, warnings }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    let io = |e: std::io::Error| ExportError::Io { path: path.to_owned(), reason: e.to_string() };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(io)?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut tmp = tempfile::Builder::new().prefix(&format!(".{name}.")).suffix(".tmp").tempfile_in(&dir).map_err(io)?;
    tmp.write_all(bytes).map_err(io)?;
    // Readable by others, like any file written directly (temporary files are 0600).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644)).map_err(io)?;
    }
    tmp.as_file().sync_all().map_err(io)?;
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Writes the meshes (each atomically), then the XML at `xml_path` (atomically, last, so
/// that an XML never names a mesh not yet written).
pub fn write(scene: &MitsubaScene, xml_path: &Path) -> Result<(), ExportError> {
    let dir =
        xml_path.parent().filter(|d| !d.as_os_str().is_empty()).map_or_else(|| PathBuf::from("."), Path::to_owned);
    for m in &scene.meshes {
        write_atomic(&dir.join(&m.path), &m.bytes)?;
    }
    write_atomic(xml_path, scene.xml.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;
    use pbgi::light::Light;

    fn material(name: &str, kind: MaterialKind) -> Material {
        Material {
            name: name.into(),
            kind,
            diffuse: Rgb::new(0.5, 0.4, 0.3),
            specular: Rgb::splat(0.2),
            emission: Rgb::ZERO,
            two_sided: false,
            diffuse_texture: None,
            alpha_texture: None,
        }
    }

    fn shot() -> ShotDesc {
        ShotDesc {
            name: "front".into(),
            eye: Vec3::new(0.0, 0.0, 3.9),
            target: Vec3::ZERO,
            up: Vec3::Y,
            fov_degrees: 39.3077,
            width: 512,
            height: 256,
            spp: 4,
            filter: PixelFilter::Box,
            line: 1,
        }
    }

    /// A unit square (two triangles) of material 0 and a triangle of material 1 (a lamp).
    fn scene(materials: Vec<Material>, lights: Vec<Light>) -> Scene {
        let mut s = Scene { materials, lights, ..Scene::default() };
        let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y);
        let n = [Vec3::Z; 3];
        s.mesh.push([a, b, c], n, [Vec2::ZERO; 3], 0);
        s.mesh.push([a, c, d], n, [Vec2::ZERO; 3], 0);
        s.mesh.push([a + Vec3::Z, b + Vec3::Z, d + Vec3::Z], n, [Vec2::ZERO; 3], 1);
        s
    }

    fn opts() -> ExportOptions {
        ExportOptions { spp: 16, max_depth: Some(3), size: None, seed: 7 }
    }

    /// Every opened element is closed in order (a well-formedness check without a parser).
    fn assert_balanced(xml: &str) {
        let mut stack: Vec<String> = Vec::new();
        let body = xml.split_once("?>").map_or(xml, |(_, b)| b);
        let mut rest = body;
        while let Some(start) = rest.find('<') {
            let end = rest[start..].find('>').map(|e| start + e).expect("unterminated tag");
            let tag = &rest[start + 1..end];
            rest = &rest[end + 1..];
            if tag.starts_with("!--") {
                assert!(tag.ends_with("--") && !tag[3..tag.len() - 2].contains("--"), "bad comment <{tag}>");
                continue;
            }
            let name: String = tag.trim_start_matches('/').chars().take_while(|c| c.is_alphanumeric()).collect();
            if tag.starts_with('/') {
                assert_eq!(stack.pop().as_deref(), Some(name.as_str()), "mismatched </{name}>");
            } else if !tag.ends_with('/') {
                stack.push(name);
            }
            assert_eq!(tag.matches('"').count() % 2, 0, "unbalanced quotes in <{tag}>");
        }
        assert!(stack.is_empty(), "unclosed {stack:?}");
    }

    #[test]
    fn diffuse_scene_with_emitter_and_camera() {
        let mut lamp = material("lamp", MaterialKind::Diffuse);
        lamp.emission = Rgb::new(18.387, 13.9873, 6.75357);
        let s = scene(vec![material("white & co", MaterialKind::Diffuse), lamp], vec![]);
        let e = export(&s, &shot(), &opts(), "box-meshes", "scenes/box/scene.toml");
        assert_balanced(&e.xml);
        assert!(e.warnings.is_empty(), "{:?}", e.warnings);
        let x = &e.xml;
        assert!(x.contains("<scene version=\"3.0.0\">"));
        assert!(x.contains("<integer name=\"max_depth\" value=\"3\"/>"));
        assert!(x.contains("<string name=\"fov_axis\" value=\"y\"/>"));
        assert!(x.contains("<float name=\"fov\" value=\"39.3077\"/>"));
        assert!(x.contains("<lookat origin=\"0, 0, 3.9\" target=\"0, 0, 0\" up=\"0, 1, 0\"/>"));
        assert!(x.contains("<integer name=\"width\" value=\"512\"/>"));
        assert!(x.contains("<integer name=\"height\" value=\"256\"/>"));
        assert!(x.contains("<rfilter type=\"box\"/>"));
        assert!(x.contains("<string name=\"pixel_format\" value=\"rgb\"/>"));
        assert!(x.contains("<integer name=\"sample_count\" value=\"16\"/>"));
        assert!(x.contains("<bsdf type=\"diffuse\" id=\"mat0-white___co\">"));
        assert!(x.contains("<rgb name=\"reflectance\" value=\"0.5, 0.4, 0.3\"/>"));
        assert!(x.contains("<string name=\"filename\" value=\"box-meshes/00-white___co.ply\"/>"));
        assert!(x.contains(
            "<emitter type=\"area\">\n            <rgb name=\"radiance\" value=\"18.387, 13.9873, 6.75357\"/>"
        ));
        assert_eq!(x.matches("<emitter").count(), 1);
        assert_eq!(e.meshes.len(), 2);
        assert_eq!((e.meshes[0].triangles, e.meshes[0].vertices), (2, 4), "the square shares its diagonal");
        assert_eq!(e.meshes[1].path, "box-meshes/01-lamp.ply");
        // Size override, unlimited depth.
        let o = ExportOptions { size: Some((64, 48)), max_depth: None, ..opts() };
        let e = export(&s, &shot(), &o, "m", "s");
        assert!(e.xml.contains("<integer name=\"width\" value=\"64\"/>") && e.xml.contains("value=\"48\""));
        assert!(e.xml.contains("<integer name=\"max_depth\" value=\"-1\"/>"));
    }

    #[test]
    fn ply_layout_flat_and_smooth() {
        let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let flat = ply_mesh(&[tri], &[[Vec3::Z; 3]]);
        assert!(flat.flat);
        let text = String::from_utf8_lossy(&flat.bytes);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.contains("element vertex 3\n") && text.contains("element face 1\n"));
        assert!(!text[..end].contains("nx"));
        assert_eq!(flat.bytes.len() - end, 3 * 12 + 1 + 12);
        assert_eq!(&flat.bytes[end + 12..end + 16], &1.0f32.to_le_bytes());
        assert_eq!(flat.bytes[end + 36], 3);
        assert_eq!(&flat.bytes[end + 41..end + 45], &1i32.to_le_bytes());

        let bent = [Vec3::new(0.0, 0.6, 0.8), Vec3::Z, Vec3::Z];
        let smooth = ply_mesh(&[tri], &[bent]);
        assert!(!smooth.flat);
        let text = String::from_utf8_lossy(&smooth.bytes);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text[..end].contains("property float nx\n"));
        assert_eq!(smooth.bytes.len() - end, 3 * 24 + 1 + 12);
        assert_eq!(&smooth.bytes[end + 16..end + 20], &0.6f32.to_le_bytes());
    }

    #[test]
    fn materials_map_to_mitsuba_bsdfs() {
        let mut mirror = material("chrome", MaterialKind::Mirror);
        mirror.specular = Rgb::new(0.9, 0.8, 0.7);
        mirror.two_sided = true;
        let glossy = material("plastic", MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: 0.3 } });
        let phong = material("phong", MaterialKind::Glossy { lobe: Lobe::Phong { exponent: 98.0 } });
        let metal = material(
            "gold",
            MaterialKind::Conductor { eta: Rgb::new(0.2, 0.4, 1.4), k: Rgb::new(3.0, 2.4, 1.8), roughness: 0.1 },
        );
        let smooth_metal =
            material("al", MaterialKind::Conductor { eta: Rgb::splat(1.5), k: Rgb::splat(7.0), roughness: 0.0 });
        let mut glass = material("glass", MaterialKind::Dielectric { ior: 1.33 });
        glass.two_sided = true;
        let mats = vec![mirror, glossy, phong, metal, smooth_metal, glass];
        let mut s = scene(mats.clone(), vec![]);
        // One triangle per material.
        let t = s.mesh.positions[0];
        for m in 1..mats.len() as u32 {
            s.mesh.push(t, [Vec3::Z; 3], [Vec2::ZERO; 3], m);
        }
        let e = export(&s, &shot(), &opts(), "m", "s");
        assert_balanced(&e.xml);
        let x = &e.xml;
        assert!(x.contains(
            "<bsdf type=\"twosided\" id=\"mat0-chrome\">\n        <bsdf type=\"conductor\">\n            \
             <string name=\"material\" value=\"none\"/>\n            \
             <rgb name=\"specular_reflectance\" value=\"0.9, 0.8, 0.7\"/>"
        ));
        // Glossy: w = 0.2 / (0.5 + 0.2); ρ_d/(1−w) = (0.7, 0.56, 0.42), ρ_s/w = 0.7.
        let w = 0.2f32 / 0.7;
        assert!(x.contains(&format!(
            "<bsdf type=\"blendbsdf\" id=\"mat1-plastic\">\n        <float name=\"weight\" value=\"{w}\"/>"
        )));
        assert!(x.contains("<float name=\"alpha\" value=\"0.3\"/>"));
        let d = Rgb::new(0.5, 0.4, 0.3) / (1.0 - w);
        assert!(x.contains(&format!("<rgb name=\"reflectance\" value=\"{}\"/>", v3(d))));
        assert!(x.contains(&format!("<rgb name=\"specular_reflectance\" value=\"{}\"/>", v3(Rgb::splat(0.2) / w))));
        // Phong 98 → GGX α = √(2/100), with a warning.
        assert!(x.contains(&format!("<float name=\"alpha\" value=\"{}\"/>", (0.02f32).sqrt())));
        assert_eq!(e.warnings.len(), 1, "{:?}", e.warnings);
        assert!(e.warnings[0].contains("`phong`") && e.warnings[0].contains("Phong"));
        assert!(x.contains("<bsdf type=\"roughconductor\" id=\"mat3-gold\">\n        <string name=\"distribution\" value=\"ggx\"/>\n        <float name=\"alpha\" value=\"0.1\"/>\n        <rgb name=\"eta\" value=\"0.2, 0.4, 1.4\"/>\n        <rgb name=\"k\" value=\"3, 2.4, 1.8\"/>"));
        assert!(
            x.contains("<bsdf type=\"conductor\" id=\"mat4-al\">\n        <rgb name=\"eta\" value=\"1.5, 1.5, 1.5\"/>")
        );
        // Dielectrics are never wrapped.
        assert!(x.contains(
            "<bsdf type=\"dielectric\" id=\"mat5-glass\">\n        <float name=\"int_ior\" value=\"1.33\"/>"
        ));
    }

    #[test]
    fn glossy_weights_stay_bounded_or_go_unbounded() {
        let (w, ok) = glossy_weight(Rgb::new(0.6, 0.5, 0.1), Rgb::splat(0.3));
        assert!(ok);
        assert!((Rgb::new(0.6, 0.5, 0.1) / (1.0 - w)).max_element() <= 1.0 + 1e-6);
        assert!((Rgb::splat(0.3) / w).max_element() <= 1.0 + 1e-6);
        let mut m = material("hot", MaterialKind::Glossy { lobe: Lobe::Ggx { roughness: 0.5 } });
        m.diffuse = Rgb::splat(0.9);
        m.specular = Rgb::splat(0.5);
        let e = export(&scene(vec![m.clone(), m], vec![]), &shot(), &opts(), "m", "s");
        assert_balanced(&e.xml);
        assert!(e.xml.contains("<boolean name=\"unbounded\" value=\"true\"/>"));
        assert!(e.warnings.iter().any(|w| w.contains("exceeds 1")), "{:?}", e.warnings);
    }

    #[test]
    fn lights_map_to_mitsuba_emitters() {
        use std::f32::consts::PI;
        let lights = vec![
            Light {
                name: "key".into(),
                kind: LightKind::Quad {
                    corner: Vec3::new(-0.5, 2.0, -0.5),
                    edge_u: Vec3::new(0.0, 0.0, 1.0),
                    edge_v: Vec3::new(1.0, 0.0, 0.0),
                    radiance: Rgb::splat(10.0),
                    two_sided: true,
                },
            },
            Light { name: "bulb".into(), kind: LightKind::Point { position: Vec3::Y, intensity: Rgb::splat(5.0) } },
            Light {
                name: "spot".into(),
                kind: LightKind::Spot {
                    position: Vec3::new(0.0, 2.0, 0.0),
                    direction: -Vec3::Y,
                    intensity: Rgb::splat(3.0),
                    cutoff_angle: PI / 6.0,
                    beam_width: PI / 9.0,
                },
            },
            Light {
                name: "sun".into(),
                kind: LightKind::Directional {
                    direction: -Vec3::Y,
                    irradiance: Rgb::splat(2.0),
                    angular_radius: 0.5f32.to_radians(),
                },
            },
            Light { name: "sky".into(), kind: LightKind::Sky { radiance: Rgb::new(0.1, 0.2, 0.3) } },
            Light { name: "sky2".into(), kind: LightKind::Sky { radiance: Rgb::new(0.1, 0.1, 0.1) } },
        ];
        let e = export(&scene(vec![material("w", MaterialKind::Diffuse)], lights), &shot(), &opts(), "m", "s");
        assert_balanced(&e.xml);
        let x = &e.xml;
        assert!(x.contains("<shape type=\"rectangle\">"));
        assert!(x.contains("<point name=\"position\" value=\"0, 1, 0\"/>"));
        assert!(x.contains("<lookat origin=\"0, 2, 0\" target=\"0, 1, 0\" up=\"1, 0, 0\"/>"));
        let (cutoff, beam) = ((PI / 6.0).to_degrees(), (PI / 9.0).to_degrees());
        assert!(x.contains(&format!("<float name=\"cutoff_angle\" value=\"{cutoff}\"/>")));
        assert!(x.contains(&format!("<float name=\"beam_width\" value=\"{beam}\"/>")));
        assert!(x.contains("<vector name=\"direction\" value=\"0, -1, 0\"/>"));
        assert!(x.contains("<rgb name=\"irradiance\" value=\"2, 2, 2\"/>"));
        // The skies add up into the one environment emitter Mitsuba allows.
        assert_eq!(x.matches("type=\"constant\"").count(), 1);
        assert!(x.contains("<rgb name=\"radiance\" value=\"0.2, 0.3, 0.4\"/>"));
        // Quad (geometry, two-sided) and sun (radius) cannot be exact.
        assert_eq!(e.warnings.len(), 3, "{:?}", e.warnings);
        assert!(e.warnings.iter().all(|w| w.contains("`key`") || w.contains("`sun`")));
    }

    #[test]
    fn rectangle_matrix_maps_onto_the_quad() {
        let (c, u, v) = (Vec3::new(1.0, 2.0, 3.0), Vec3::new(2.0, 0.0, 0.0), Vec3::new(0.5, 0.0, -1.0));
        let m = rectangle_matrix(c, u, v);
        let apply = |p: Vec3| {
            let r = |i: usize| m[4 * i] * p.x + m[4 * i + 1] * p.y + m[4 * i + 2] * p.z + m[4 * i + 3];
            Vec3::new(r(0), r(1), r(2))
        };
        assert!((apply(Vec3::new(-1.0, -1.0, 0.0)) - c).length() < 1e-6);
        assert!((apply(Vec3::new(1.0, -1.0, 0.0)) - (c + u)).length() < 1e-6);
        assert!((apply(Vec3::new(-1.0, 1.0, 0.0)) - (c + v)).length() < 1e-6);
        assert!((apply(Vec3::new(1.0, 1.0, 0.0)) - (c + u + v)).length() < 1e-6);
        // The local +z (Mitsuba's rectangle normal) goes to edge_u × edge_v.
        let n = apply(Vec3::Z) - apply(Vec3::ZERO);
        assert!((n - u.cross(v).normalize()).length() < 1e-6);
    }

    #[test]
    fn two_sided_emitters_warn_and_names_are_escaped() {
        let mut lamp = material("lamp", MaterialKind::Diffuse);
        lamp.emission = Rgb::ONE;
        lamp.two_sided = true;
        let e =
            export(&scene(vec![material("w", MaterialKind::Diffuse), lamp], vec![]), &shot(), &opts(), "a&b", "x--y");
        assert_balanced(&e.xml);
        assert!(e.warnings.iter().any(|w| w.contains("`lamp`") && w.contains("front side")), "{:?}", e.warnings);
        assert!(e.xml.contains("value=\"a&amp;b/00-w.ply\""));
        assert!(e.xml.contains("<bsdf type=\"twosided\" id=\"mat1-lamp\">"));
        assert_eq!(escape("<\"'>"), "&lt;&quot;&apos;&gt;");
        assert!(!comment("a---b-").contains("--"));
        assert_eq!(mesh_folder_name(Path::new("out/cornell box.xml")), "cornell_box-meshes");
    }

    #[test]
    fn write_puts_meshes_beside_the_xml() {
        let d = tempfile::tempdir().unwrap();
        let xml = d.path().join("sub/scene.xml");
        let e =
            export(&scene(vec![material("w", MaterialKind::Diffuse)], vec![]), &shot(), &opts(), "scene-meshes", "s");
        write(&e, &xml).unwrap();
        assert_eq!(std::fs::read_to_string(&xml).unwrap(), e.xml);
        assert_eq!(std::fs::read(d.path().join("sub/scene-meshes/00-w.ply")).unwrap(), e.meshes[0].bytes);
        let leftovers: Vec<_> = std::fs::read_dir(d.path().join("sub"))
            .unwrap()
            .flatten()
            .filter(|f| f.file_name().to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
    }
}
