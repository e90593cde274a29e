//! Wavefront OBJ/MTL loading (tobj), with the checks tobj does not make.
//!
//! Before tobj parses the file, one pass over its text resolves every `mtllib` (a missing
//! MTL is an error naming it and the line) and checks every `v` line for non-finite
//! coordinates (an error naming the line). After parsing, faces are triangulated (fans),
//! transformed to world space, and cleaned:
//! - degenerate and zero-area triangles are dropped and counted;
//! - vertex normals that are missing, NaN, zero or on the back of the face are replaced
//!   by the face normal and counted;
//! - a triangle whose three vertex normals all point against its winding is re-wound,
//!   so that "front" always means the side the normals point to (Mitsuba's convention,
//!   which decides one-sided emission and reflection by the shading normal).

use glam::{Affine3A, Vec2, Vec3};
use pbgi::scene::TriangleMesh;
use pbgi::triangle;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// Material index of triangles that name no MTL material.
pub const NO_MATERIAL: u32 = u32::MAX;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObjStats {
    pub triangles: u64,
    pub degenerate: u64,
    pub repaired_normals: u64,
    pub rewound: u64,
    pub without_material: u64,
}

#[derive(Debug)]
pub struct ObjGeometry {
    /// Material indices are into `materials` (or [`NO_MATERIAL`]).
    pub mesh: TriangleMesh,
    pub materials: Vec<tobj::Material>,
    pub stats: ObjStats,
    /// Every file read (the OBJ and its MTLs) with its bytes, for fingerprints.
    pub files: Vec<(PathBuf, Vec<u8>)>,
}

#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    #[error("{}: cannot read OBJ file: {error}", path.display())]
    Read { path: PathBuf, error: std::io::Error },
    #[error("{}:{line}: material library {} cannot be read: {reason}", obj.display(), mtl.display())]
    MissingMtl { obj: PathBuf, line: usize, mtl: PathBuf, reason: String },
    #[error("{}:{line}: vertex {vertex} has a non-finite coordinate ({text}); fix or remove it", path.display())]
    NonFinite { path: PathBuf, line: usize, vertex: usize, text: String },
    #[error("{}: malformed OBJ: {reason}", path.display())]
    Parse { path: PathBuf, reason: String },
    #[error("{}: material library {}: {reason}", obj.display(), mtl.display())]
    BadMtl { obj: PathBuf, mtl: PathBuf, reason: String },
}

/// Loads `path`, applying `transform` (object → world) to positions and normals.
pub fn load(path: &Path, transform: &Affine3A) -> Result<ObjGeometry, ObjError> {
    let bytes = std::fs::read(path).map_err(|error| ObjError::Read { path: path.to_owned(), error })?;
    let dir = path.parent().map(Path::to_owned).unwrap_or_default();
    let mut files = vec![(path.to_owned(), Vec::new())];
    prescan(path, &dir, &bytes, &mut files)?;

    let opts = tobj::LoadOptions { triangulate: true, single_index: true, ignore_points: true, ignore_lines: true };
    let mtl_error: std::cell::RefCell<Option<ObjError>> = std::cell::RefCell::new(None);
    let (models, materials) = tobj::load_obj_buf(&mut Cursor::new(&bytes), &opts, |p| {
        let mtl_path = dir.join(p);
        let data = files.iter().find(|(f, _)| *f == mtl_path).map(|(_, d)| d.clone()).unwrap_or_default();
        tobj::load_mtl_buf(&mut Cursor::new(data)).inspect_err(|e| {
            mtl_error.borrow_mut().get_or_insert(ObjError::BadMtl {
                obj: path.to_owned(),
                mtl: mtl_path.clone(),
                reason: e.to_string(),
            });
        })
    })
    .map_err(|e| ObjError::Parse { path: path.to_owned(), reason: e.to_string() })?;
    if let Some(e) = mtl_error.into_inner() {
        return Err(e);
    }
    let materials = materials.unwrap_or_default();
    files[0].1 = bytes;

    let normal_matrix = glam::Mat3::from(transform.matrix3).inverse().transpose();
    let mirrored = transform.matrix3.determinant() < 0.0;
    let mut mesh = TriangleMesh::default();
    let mut stats = ObjStats::default();
    for model in &models {
        let m = &model.mesh;
        let vertex = |i: u32| -> Option<Vec3> {
            let i = i as usize * 3;
            m.positions.get(i..i + 3).map(|p| transform.transform_point3(Vec3::new(p[0], p[1], p[2])))
        };
        let normal = |i: u32| -> Option<Vec3> {
            let i = i as usize * 3;
            m.normals.get(i..i + 3).map(|n| (normal_matrix * Vec3::new(n[0], n[1], n[2])).normalize_or_zero())
        };
        let uv = |i: u32| -> Vec2 {
            let i = i as usize * 2;
            m.texcoords.get(i..i + 2).map_or(Vec2::ZERO, |t| Vec2::new(t[0], t[1]))
        };
        let material = match m.material_id {
            Some(id) if id < materials.len() => id as u32,
            _ => NO_MATERIAL,
        };
        for tri in m.indices.chunks_exact(3) {
            let Some(mut p) = tri.iter().map(|&i| vertex(i)).collect::<Option<Vec<_>>>() else {
                return Err(ObjError::Parse {
                    path: path.to_owned(),
                    reason: format!("object `{}` has a face with a vertex index out of range", model.name),
                });
            };
            let mut idx = [tri[0], tri[1], tri[2]];
            if mirrored {
                // A mirroring transform flips the winding; restore front = front.
                p.swap(1, 2);
                idx.swap(1, 2);
            }
            let mut pos = [p[0], p[1], p[2]];
            if triangle::is_degenerate(&pos) {
                stats.degenerate += 1;
                continue;
            }
            let Some(mut geo) = triangle::geometric_normal(&pos) else {
                stats.degenerate += 1;
                continue;
            };
            let mut normals = [Vec3::ZERO; 3];
            for (k, &i) in idx.iter().enumerate() {
                normals[k] = normal(i).unwrap_or(Vec3::ZERO);
            }
            let valid = |n: &Vec3| n.is_finite() && n.length_squared() > 0.5;
            if normals.iter().all(|n| valid(n) && n.dot(geo) < 0.0) {
                pos.swap(1, 2);
                normals.swap(1, 2);
                idx.swap(1, 2);
                geo = -geo;
                stats.rewound += 1;
            }
            let mut repaired = false;
            for n in &mut normals {
                if !(valid(n) && n.dot(geo) > 0.0) {
                    *n = geo;
                    repaired |= !m.normals.is_empty();
                }
            }
            stats.repaired_normals += u64::from(repaired);
            stats.without_material += u64::from(material == NO_MATERIAL);
            mesh.push(pos, normals, [uv(idx[0]), uv(idx[1]), uv(idx[2])], material);
            stats.triangles += 1;
        }
    }
    Ok(ObjGeometry { mesh, materials, stats, files })
}

/// Resolves `mtllib`s (reading them into `files`) and finds non-finite vertices, with
/// line numbers, before tobj (which reports neither) parses the file.
fn prescan(path: &Path, dir: &Path, bytes: &[u8], files: &mut Vec<(PathBuf, Vec<u8>)>) -> Result<(), ObjError> {
    let text = String::from_utf8_lossy(bytes);
    let mut vertex = 0usize;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim_start();
        if let Some(rest) = line.strip_prefix("v ").or_else(|| line.strip_prefix("v\t")) {
            vertex += 1;
            let coords: Vec<&str> = rest.split_whitespace().take(3).collect();
            let bad = coords.iter().any(|c| c.parse::<f64>().is_ok_and(|v| !v.is_finite()));
            if bad {
                return Err(ObjError::NonFinite {
                    path: path.to_owned(),
                    line: n + 1,
                    vertex,
                    text: raw.trim().to_owned(),
                });
            }
        } else if let Some(rest) = line.strip_prefix("mtllib") {
            for name in rest.split_whitespace() {
                let mtl = dir.join(name);
                if files.iter().any(|(f, _)| *f == mtl) {
                    continue;
                }
                match std::fs::read(&mtl) {
                    Ok(data) => files.push((mtl, data)),
                    Err(e) => {
                        return Err(ObjError::MissingMtl {
                            obj: path.to_owned(),
                            line: n + 1,
                            mtl,
                            reason: e.to_string(),
                        });
                    }
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn quads_are_triangulated_and_materials_bound() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "m.mtl", "newmtl white\nKd 0.8 0.8 0.8\nnewmtl lamp\nKd 0 0 0\nKe 5 5 5\n");
        let obj = write(
            d.path(),
            "a.obj",
            "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nusemtl white\nf 1 2 3 4\nusemtl lamp\nf 1 3 4\n",
        );
        let g = load(&obj, &Affine3A::IDENTITY).unwrap();
        assert_eq!(g.mesh.len(), 3);
        assert_eq!(g.stats.triangles, 3);
        assert_eq!(g.materials.len(), 2);
        assert_eq!(g.materials[g.mesh.material[2] as usize].name, "lamp");
        assert_eq!(g.materials[1].emissive, Some([5.0, 5.0, 5.0]));
        assert!(g.mesh.normals.iter().flatten().all(|n| *n == Vec3::Z));
        assert_eq!(g.files.len(), 2);
    }

    #[test]
    fn degenerate_triangles_are_skipped_and_counted() {
        let d = tempfile::tempdir().unwrap();
        let obj = write(d.path(), "a.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 1 4\nf 1 2 4\n");
        let g = load(&obj, &Affine3A::IDENTITY).unwrap();
        assert_eq!(g.mesh.len(), 1);
        assert_eq!(g.stats.degenerate, 2);
        assert_eq!(g.stats.without_material, 1);
    }

    #[test]
    fn bad_normals_are_repaired_and_inverted_winding_is_fixed() {
        let d = tempfile::tempdir().unwrap();
        // Face 1: NaN and zero normals. Face 2: wound clockwise seen from +z, normals +z.
        let obj = write(
            d.path(),
            "a.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn nan nan nan\nvn 0 0 0\nvn 0 0 1\nf 1//1 2//2 3//3\nf 1//3 3//3 2//3\n",
        );
        let g = load(&obj, &Affine3A::IDENTITY).unwrap();
        assert_eq!(g.mesh.len(), 2);
        assert_eq!(g.stats.repaired_normals, 1);
        assert_eq!(g.stats.rewound, 1);
        for t in 0..2 {
            assert_eq!(triangle::geometric_normal(&g.mesh.positions[t]), Some(Vec3::Z));
            assert!(g.mesh.normals[t].iter().all(|n| *n == Vec3::Z));
        }
    }

    #[test]
    fn transform_moves_points_and_keeps_normals_unit() {
        let d = tempfile::tempdir().unwrap();
        let obj = write(d.path(), "a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n");
        let t = Affine3A::from_scale_rotation_translation(Vec3::new(2.0, 1.0, -1.0), glam::Quat::IDENTITY, Vec3::X);
        let g = load(&obj, &t).unwrap();
        assert_eq!(g.mesh.positions[0][0], Vec3::X);
        // Mirrored by z → -z: winding restored, normal follows the mirrored surface.
        assert_eq!(triangle::geometric_normal(&g.mesh.positions[0]), Some(-Vec3::Z));
        assert!(g.mesh.normals[0].iter().all(|n| (*n + Vec3::Z).length() < 1e-6));
    }

    #[test]
    fn errors_name_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        let missing = d.path().join("none.obj");
        assert!(load(&missing, &Affine3A::IDENTITY).unwrap_err().to_string().contains("none.obj"));
        let obj = write(d.path(), "a.obj", "# x\nmtllib gone.mtl\nv 0 0 0\n");
        let e = load(&obj, &Affine3A::IDENTITY).unwrap_err();
        assert!(matches!(e, ObjError::MissingMtl { line: 2, .. }), "{e}");
        assert!(e.to_string().contains("gone.mtl"), "{e}");
        let obj = write(d.path(), "b.obj", "v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n");
        let e = load(&obj, &Affine3A::IDENTITY).unwrap_err();
        assert!(matches!(e, ObjError::NonFinite { line: 3, vertex: 3, .. }), "{e}");
        let obj = write(d.path(), "c.obj", "v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n");
        assert!(matches!(load(&obj, &Affine3A::IDENTITY), Err(ObjError::NonFinite { .. })));
    }
}
