//! What `pbgi-dump` shows of an archive: a per-kind summary (count, bounds, headline
//! figures), per-column statistics with non-finite counts, one entity's row, and the
//! deep checks of `--check` (OpenVDB's `vdb_print` and Partio's `partinfo` are the
//! models).

use crate::container::{Archive, ArchiveError, ArchiveKind, Scalar, SectionEntry};
use crate::scene_archive::SceneArchive;
use crate::surfels_archive::SurfelsArchive;

/// Headline facts of one archive.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    /// Number of entities and what they are (`surfels`, `triangles`).
    pub count: Option<(u64, &'static str)>,
    pub bounds: Option<([f32; 3], [f32; 3])>,
    /// Further `key: value` facts.
    pub facts: Vec<(String, String)>,
}

/// Summary of any archive; kinds this module knows get their headline figures.
pub fn summarize(a: &Archive) -> Summary {
    let mut s = Summary::default();
    match a.kind() {
        ArchiveKind::Scene => {
            if let Ok(info) = a.meta_owned::<crate::scene_archive::SceneInfo>("info") {
                s.count = Some((info.triangles, "triangles"));
                s.bounds = Some((info.bounds_min, info.bounds_max));
                s.facts.push(("name".into(), info.name.clone()));
                s.facts.push(("area".into(), format!("{:.6}", info.total_area)));
                if info.degenerate_skipped > 0 {
                    s.facts.push(("degenerate skipped".into(), info.degenerate_skipped.to_string()));
                }
            }
            if let Ok(m) = a.meta::<Vec<crate::stored::StoredMaterial>>("materials") {
                s.facts.push(("materials".into(), m.len().to_string()));
            }
            if let Ok(l) = a.meta::<Vec<crate::stored::StoredLight>>("lights") {
                s.facts.push(("lights".into(), l.len().to_string()));
            }
            if let (Ok(m), Ok(tri_material)) =
                (a.meta::<Vec<crate::stored::StoredMaterial>>("materials"), a.column::<u32>("tri_material"))
            {
                let emits: Vec<bool> = m.iter().map(|m| m.emission.iter().any(|e| e.to_native() > 0.0)).collect();
                let n = tri_material.iter().filter(|&&t| emits.get(t as usize).copied().unwrap_or(false)).count();
                s.facts.push(("emissive triangles".into(), n.to_string()));
            }
        }
        ArchiveKind::Surfels => {
            if let Ok(info) = a.meta_owned::<crate::surfels_archive::SurfelInfo>("info") {
                s.count = Some((info.count, "surfels"));
                s.bounds = Some((info.bounds_min, info.bounds_max));
                s.facts.push(("radius".into(), format!("{:.6}", info.surfel_radius)));
                s.facts.push(("area".into(), format!("{:.6}", info.total_area)));
                s.facts.push(("seed".into(), info.seed.to_string()));
            }
        }
        ArchiveKind::Direct => {
            if let Ok(info) = a.meta_owned::<crate::direct_archive::DirectInfo>("info") {
                s.count = Some((info.count, "surfels"));
                s.facts.push(("lights".into(), info.lights.to_string()));
                s.facts.push(("shadow rays".into(), info.shadow_rays.to_string()));
                let p = info.reflected_power;
                s.facts.push(("reflected power".into(), format!("[{:.4}, {:.4}, {:.4}]", p[0], p[1], p[2])));
            }
            if let Some(l) = a.section("lobe_light") {
                s.facts.push(("lobes".into(), l.count.to_string()));
            }
        }
        _ => {}
    }
    s
}

/// Statistics of one component of a column, over its finite values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ComponentStats {
    pub min: f64,
    pub max: f64,
    pub mean: f64,
    pub nan: u64,
    pub inf: u64,
}

impl Default for ComponentStats {
    fn default() -> Self {
        ComponentStats { min: f64::INFINITY, max: f64::NEG_INFINITY, mean: 0.0, nan: 0, inf: 0 }
    }
}

/// Per-component statistics of a column section; `None` for text and metadata.
pub fn column_stats(a: &Archive, s: &SectionEntry) -> Option<Vec<ComponentStats>> {
    let scalar = s.scalar()?;
    if !scalar.is_column() {
        return None;
    }
    let c = usize::from(s.components.max(1));
    let bytes = a.section_bytes(s);
    let mut stats = vec![ComponentStats::default(); c];
    let mut sums = vec![0.0f64; c];
    let mut finite = vec![0u64; c];
    let mut visit = |i: usize, v: f64| {
        let st = &mut stats[i % c];
        if v.is_nan() {
            st.nan += 1;
        } else if v.is_infinite() {
            st.inf += 1;
        } else {
            st.min = st.min.min(v);
            st.max = st.max.max(v);
            sums[i % c] += v;
            finite[i % c] += 1;
        }
    };
    match scalar {
        Scalar::F32 => bytes
            .chunks_exact(4)
            .enumerate()
            .for_each(|(i, b)| visit(i, f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))),
        Scalar::U32 => bytes
            .chunks_exact(4)
            .enumerate()
            .for_each(|(i, b)| visit(i, f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])))),
        Scalar::U64 => bytes.chunks_exact(8).enumerate().for_each(|(i, b)| {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            visit(i, u64::from_le_bytes(a) as f64)
        }),
        Scalar::U8 => bytes.iter().enumerate().for_each(|(i, &b)| visit(i, f64::from(b))),
        Scalar::Text | Scalar::Rkyv => return None,
    }
    for i in 0..c {
        stats[i].mean = if finite[i] > 0 { sums[i] / finite[i] as f64 } else { f64::NAN };
    }
    Some(stats)
}

/// The values of element `index` of a column, as f64 (`None` if out of range).
pub fn element(a: &Archive, s: &SectionEntry, index: u64) -> Option<Vec<f64>> {
    let scalar = s.scalar()?;
    if !scalar.is_column() || index >= s.count {
        return None;
    }
    let c = usize::from(s.components);
    let size = scalar.size();
    let start = index as usize * c * size;
    let bytes = a.section_bytes(s).get(start..start + c * size)?;
    Some(
        bytes
            .chunks_exact(size)
            .map(|b| match scalar {
                Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                Scalar::U64 => {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    u64::from_le_bytes(a) as f64
                }
                _ => f64::from(b[0]),
            })
            .collect(),
    )
}

/// Deep checks beyond what opening validates: every float finite, and per kind the
/// invariants of its columns. Returns the problems found (empty: healthy).
pub fn check(a: &Archive) -> Result<Vec<String>, ArchiveError> {
    a.verify_payload()?;
    let mut problems = Vec::new();
    for s in a.sections() {
        if s.scalar() == Some(Scalar::F32)
            && let Some(stats) = column_stats(a, s)
        {
            let nan: u64 = stats.iter().map(|c| c.nan).sum();
            let inf: u64 = stats.iter().map(|c| c.inf).sum();
            if nan + inf > 0 {
                problems.push(format!("column `{}` has {nan} NaN and {inf} infinite values", s.name()));
            }
        }
    }
    match a.kind() {
        ArchiveKind::Scene => {
            let scene = SceneArchive::open(a.path(), &crate::OpenOptions { verify_checksum: false })?;
            let tris = scene.triangles();
            let degenerate = tris.positions.iter().filter(|t| pbgi::triangle::is_degenerate(t)).count();
            if degenerate > 0 {
                problems.push(format!("{degenerate} degenerate triangles"));
            }
            let bad_normals = tris.normals.iter().flatten().filter(|n| (n.length() - 1.0).abs() > 1e-3).count();
            if bad_normals > 0 {
                problems.push(format!("{bad_normals} vertex normals are not unit length"));
            }
        }
        ArchiveKind::Surfels => {
            let s = SurfelsArchive::open(a.path(), &crate::OpenOptions { verify_checksum: false })?;
            let v = s.surfels();
            let bad_normals = v.normal.iter().filter(|n| (n.length() - 1.0).abs() > 1e-3).count();
            if bad_normals > 0 {
                problems.push(format!("{bad_normals} surfel normals are not unit length"));
            }
            let bad_radius = v.radius.iter().filter(|r| !(**r > 0.0)).count();
            if bad_radius > 0 {
                problems.push(format!("{bad_radius} surfels have a radius that is not positive"));
            }
            let bad_rho = v.reflectance.iter().filter(|r| r.min_element() < 0.0 || r.max_element() > 1.0).count();
            if bad_rho > 0 {
                problems.push(format!("{bad_rho} surfels have a reflectance outside [0, 1]"));
            }
        }
        ArchiveKind::Direct => {
            let d =
                crate::direct_archive::DirectArchive::open(a.path(), &crate::OpenOptions { verify_checksum: false })?;
            let v = d.view();
            let negative = v.irradiance.iter().chain(v.radiance).filter(|c| c.min_element() < 0.0).count();
            if negative > 0 {
                problems.push(format!("{negative} negative irradiance or radiance values"));
            }
        }
        _ => {}
    }
    Ok(problems)
}
