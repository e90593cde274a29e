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
            if let Ok(t) = a.meta::<Vec<crate::stored::StoredTexture>>("textures")
                && !t.is_empty()
            {
                let texels: u64 =
                    t.iter().map(|t| u64::from(t.width.to_native()) * u64::from(t.height.to_native())).sum();
                s.facts.push(("textures".into(), format!("{} ({:.1} M texels)", t.len(), texels as f64 * 1e-6)));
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
        ArchiveKind::Tree => {
            if let Ok(info) = a.meta_owned::<crate::tree_archive::TreeInfo>("info") {
                s.count = Some((info.surfels, "surfels"));
                let (lo, size) = (info.root_min, info.root_size);
                s.bounds = Some((lo, [lo[0] + size, lo[1] + size, lo[2] + size]));
                s.facts.push(("nodes".into(), info.nodes.to_string()));
                s.facts.push(("leaves".into(), info.leaves.to_string()));
                s.facts.push(("depth".into(), info.depth.to_string()));
                s.facts
                    .push(("bytes/surfel".into(), format!("{:.1}", a.file_len() as f64 / info.surfels.max(1) as f64)));
            }
            if let Some(e) = a.section("emit_node") {
                s.facts.push(("emitter nodes".into(), e.count.to_string()));
            }
        }
        _ => {}
    }
    s
}

/// The shape of a tree: nodes per depth, leaves per surfel count, bytes per node.
#[derive(Clone, Debug, PartialEq)]
pub struct TreeReport {
    pub depth_histogram: Vec<u64>,
    /// `leaf_occupancy[k]`: leaves holding k surfels.
    pub leaf_occupancy: Vec<u64>,
    pub bytes_per_node: f64,
}

pub fn tree_report(a: &Archive, t: &pbgi::octree::TreeView<'_>) -> TreeReport {
    let mut depth_histogram = Vec::new();
    for d in t.depths() {
        let d = d as usize;
        if depth_histogram.len() <= d {
            depth_histogram.resize(d + 1, 0);
        }
        depth_histogram[d] += 1;
    }
    let mut leaf_occupancy = Vec::new();
    for i in (0..t.node_count()).filter(|&i| t.is_leaf(i)) {
        let k = t.range[i][1] as usize;
        if leaf_occupancy.len() <= k {
            leaf_occupancy.resize(k + 1, 0);
        }
        leaf_occupancy[k] += 1;
    }
    let node_bytes: u64 = a
        .sections()
        .iter()
        .filter(|s| s.name().starts_with("node_") || s.name().starts_with("emit_"))
        .map(|s| s.len)
        .sum();
    TreeReport { depth_histogram, leaf_occupancy, bytes_per_node: node_bytes as f64 / t.node_count().max(1) as f64 }
}

/// Everything about node `i`, as `(field, value)` rows.
pub fn node_rows(t: &pbgi::octree::TreeView<'_>, i: usize) -> Vec<(String, String)> {
    let v3 = |v: glam::Vec3| format!("[{:.5}, {:.5}, {:.5}]", v.x, v.y, v.z);
    let depth = t.depths()[i];
    let children: Vec<String> = t.children(i).map(|c| c.to_string()).collect();
    let [first, count] = t.range[i];
    let power = t.sh_power[i];
    let dc = |k: usize| power[9 * k] / (std::f32::consts::PI * 0.282_095);
    let mut rows = vec![
        ("depth".into(), depth.to_string()),
        ("kind".into(), if t.is_leaf(i) { "leaf".into() } else { format!("internal, {} children", children.len()) }),
        ("subtree".into(), format!("nodes {i}..{}", i + t.size[i] as usize)),
        ("surfels".into(), format!("{first}..{} ({count})", first + count)),
        ("center".into(), v3(t.center[i])),
        ("radius".into(), format!("{:.6}", t.radius[i])),
        ("area".into(), format!("{:.6}", t.area[i])),
        ("axis".into(), v3(t.axis(i))),
        (
            "cone".into(),
            format!("cos {:.5} ({:.2} deg)", t.cone_cos[i], t.cone_cos[i].clamp(-1.0, 1.0).acos().to_degrees()),
        ),
        (
            "mean power/area".into(),
            format!(
                "[{:.5}, {:.5}, {:.5}]",
                dc(0) / t.area[i].max(1e-30),
                dc(1) / t.area[i].max(1e-30),
                dc(2) / t.area[i].max(1e-30)
            ),
        ),
        ("sh area".into(), t.sh_area[i].iter().map(|c| format!("{c:.4e}")).collect::<Vec<_>>().join(" ")),
    ];
    if !children.is_empty() {
        rows.push(("children".into(), children.join(" ")));
    }
    if let Ok(k) = t.emit_node.binary_search(&(i as u32)) {
        let e = t.sh_emit[k];
        rows.push(("emitted power DC".into(), format!("[{:.4e}, {:.4e}, {:.4e}]", e[0], e[9], e[18])));
    }
    rows
}

/// The top `depth` levels drawn as an indented tree, one line per node.
pub fn tree_outline(t: &pbgi::octree::TreeView<'_>, depth: u32) -> Vec<String> {
    let depths = t.depths();
    let mut lines = Vec::new();
    let mut i = 0;
    while i < t.node_count() {
        let d = depths[i];
        if d > depth {
            i += 1;
            continue;
        }
        let [first, count] = t.range[i];
        let kind = if t.is_leaf(i) { "leaf" } else { "node" };
        lines.push(format!(
            "{}{kind} {i}: {count} surfels from {first}, r {:.4}, area {:.4}, cone {:.1} deg{}",
            "  ".repeat(d as usize),
            t.radius[i],
            t.area[i],
            t.cone_cos[i].clamp(-1.0, 1.0).acos().to_degrees(),
            if d == depth && !t.is_leaf(i) { format!(" [{} nodes below]", t.size[i] - 1) } else { String::new() }
        ));
        i += if d == depth { t.size[i] as usize } else { 1 };
    }
    lines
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
        ArchiveKind::Tree => {
            let t = crate::tree_archive::TreeArchive::open(a.path(), &crate::OpenOptions { verify_checksum: false })?;
            if let Err(e) = pbgi::octree::validate(&t.view()) {
                problems.push(format!("tree: {e}"));
            }
        }
        _ => {}
    }
    Ok(problems)
}
