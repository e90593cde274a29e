//! `tree.pbgi`: the point hierarchy (see `pbgi::octree`), with the surfels in tree order.
//!
//! | section | type | count | what |
//! |---|---|---|---|
//! | `node_center` | f32 × 3 | nodes | bounding-sphere centre |
//! | `node_radius` | f32 | nodes | bounding-sphere radius |
//! | `node_area` | f32 | nodes | total surfel area |
//! | `node_cone` | f32 | nodes | cosine of the normal cone's half-angle (its axis is the SH area's band-1 direction) |
//! | `node_range` | u32 × 2 | nodes | first surfel (tree order) and count |
//! | `node_size` | u32 | nodes | nodes in the subtree, itself included (depth-first order) |
//! | `node_sh_area` | f32 × 9 | nodes | SH of the projected area |
//! | `node_sh_power` | f32 × 27 | nodes | SH of the projected reflected power, R then G then B |
//! | `emit_node` | u32 | E | nodes holding emitters; only when there are any |
//! | `emit_sh` | f32 × 27 | E | SH of their projected emitted power |
//! | `position`, `normal`, `radiance` | | surfels | the surfels, in tree order |
//! | `radius` | f32 | surfels | only when radii differ; else `info.uniform_radius` |
//! | `original` | u32 | surfels | each surfel's index in surfels.pbgi |
//! | `info` | rkyv [`TreeInfo`] | | counts, root cube, build parameters |
//!
//! Opening checks what traversal relies on (subtree sizes in bounds and properly nested,
//! the root spanning every node, surfel ranges in bounds);
//! `pbgi-dump --check` runs the full `pbgi::octree::validate`.

use crate::container::{Archive, ArchiveError, ArchiveKind, ArchiveWriter, OpenOptions, Provenance};
use crate::fingerprint::Fingerprint;
use glam::Vec3;
use pbgi::octree::{SurfelRadius, Tree, TreeView};
use std::path::Path;

pub const VERSION: u32 = 1;

#[derive(Clone, Debug, PartialEq, rkyv::Archive, rkyv::Serialize, rkyv::Deserialize)]
pub struct TreeInfo {
    pub surfels: u64,
    pub nodes: u64,
    pub leaves: u64,
    pub depth: u32,
    pub leaf_size: u32,
    pub max_depth: u32,
    pub root_min: [f32; 3],
    pub root_size: f32,
    /// The radius of every surfel when they are all equal (no `radius` column), else 0.
    pub uniform_radius: f32,
}

pub fn write(
    path: &Path,
    tree: &Tree,
    info: &TreeInfo,
    fingerprint: Fingerprint,
    params: &str,
    provenance: &Provenance,
    creator: &str,
) -> Result<u64, ArchiveError> {
    let mut w = ArchiveWriter::new(
        ArchiveKind::Tree,
        creator,
        crate::container::creator_version(),
        fingerprint,
        params,
        provenance,
    )?;
    let n = &tree.nodes;
    w.column("node_center", &n.center);
    w.column("node_radius", &n.radius);
    w.column("node_area", &n.area);
    w.column("node_cone", &n.cone_cos);
    w.column("node_range", &n.range);
    w.column("node_size", &n.size);
    w.column("node_sh_area", &n.sh_area);
    w.column("node_sh_power", &n.sh_power);
    if !n.emit_node.is_empty() {
        w.column("emit_node", &n.emit_node);
        w.column("emit_sh", &n.sh_emit);
    }
    let s = &tree.surfels;
    w.column("position", &s.position);
    w.column("normal", &s.normal);
    if matches!(pbgi::octree::SurfelRadius::of(&s.radius), pbgi::octree::SurfelRadius::PerSurfel(_)) {
        w.column("radius", &s.radius);
    }
    w.column("radiance", &s.radiance);
    w.column("original", &s.original);
    w.meta("info", info)?;
    w.write_atomic(path)
}

pub struct TreeArchive {
    pub archive: Archive,
    pub info: TreeInfo,
}

impl TreeArchive {
    pub fn open(path: &Path, opts: &OpenOptions) -> Result<Self, ArchiveError> {
        Self::open_archive(Archive::open_kind(path, ArchiveKind::Tree, opts)?)
    }

    /// Validates an already opened container as a tree archive (what [`Self::open`]
    /// does after opening the file; fuzzing and tests open bytes in memory).
    pub fn open_archive(archive: Archive) -> Result<Self, ArchiveError> {
        if archive.kind() != ArchiveKind::Tree {
            return Err(ArchiveError::WrongKind {
                path: archive.path().to_owned(),
                found: archive.kind(),
                expected: ArchiveKind::Tree,
            });
        }
        let info = archive.meta_owned::<TreeInfo>("info")?;
        let t = TreeArchive { archive, info };
        t.validate_structure()?;
        Ok(t)
    }

    /// The tree, borrowed from the map (columns were checked on open).
    pub fn view(&self) -> TreeView<'_> {
        let a = &self.archive;
        TreeView {
            center: a.column("node_center").unwrap_or(&[]),
            radius: a.column("node_radius").unwrap_or(&[]),
            area: a.column("node_area").unwrap_or(&[]),
            cone_cos: a.column("node_cone").unwrap_or(&[]),
            range: a.column("node_range").unwrap_or(&[]),
            size: a.column("node_size").unwrap_or(&[]),
            sh_area: a.column("node_sh_area").unwrap_or(&[]),
            sh_power: a.column("node_sh_power").unwrap_or(&[]),
            emit_node: a.column("emit_node").unwrap_or(&[]),
            sh_emit: a.column("emit_sh").unwrap_or(&[]),
            position: a.column("position").unwrap_or(&[]),
            normal: a.column("normal").unwrap_or(&[]),
            surfel_radius: match a.column("radius") {
                Ok(r) => SurfelRadius::PerSurfel(r),
                Err(_) => SurfelRadius::Uniform(self.info.uniform_radius),
            },
            radiance: a.column("radiance").unwrap_or(&[]),
            original: a.column("original").unwrap_or(&[]),
        }
    }

    /// Refuses a tree whose surfels were not sampled from `scene`.
    pub fn require_scene(&self, scene: &crate::scene_archive::SceneArchive) -> Result<(), ArchiveError> {
        self.archive.require_input("scene", &scene.archive, "surfelize, bake-direct and build-tree")
    }

    fn validate_structure(&self) -> Result<(), ArchiveError> {
        let a = &self.archive;
        let nn = self.info.nodes as usize;
        let ns = self.info.surfels as usize;
        let node_lens = [
            a.column::<Vec3>("node_center")?.len(),
            a.column::<f32>("node_radius")?.len(),
            a.column::<f32>("node_area")?.len(),
            a.column::<f32>("node_cone")?.len(),
            a.column::<[u32; 2]>("node_range")?.len(),
            a.column::<u32>("node_size")?.len(),
            a.column::<[f32; 9]>("node_sh_area")?.len(),
            a.column::<[f32; 27]>("node_sh_power")?.len(),
        ];
        if node_lens.iter().any(|&l| l != nn) {
            return Err(a.invalid(format!("node columns have lengths {node_lens:?}, info says {nn}")));
        }
        let radii = if a.section("radius").is_some() { a.column::<f32>("radius")?.len() } else { ns };
        if a.section("radius").is_none() && !(self.info.uniform_radius > 0.0) && ns > 0 {
            return Err(a.invalid("no radius column and no uniform radius"));
        }
        let surfel_lens = [
            a.column::<Vec3>("position")?.len(),
            a.column::<Vec3>("normal")?.len(),
            radii,
            a.column::<Vec3>("radiance")?.len(),
            a.column::<u32>("original")?.len(),
        ];
        if surfel_lens.iter().any(|&l| l != ns) {
            return Err(a.invalid(format!("surfel columns have lengths {surfel_lens:?}, info says {ns}")));
        }
        let size = a.column::<u32>("node_size")?;
        if let Some(i) = size.iter().enumerate().position(|(i, &s)| s == 0 || i + s as usize > nn) {
            return Err(a.invalid(format!("node {i}'s subtree runs past the last node")));
        }
        if let Some(i) = misnested(size) {
            return Err(
                a.invalid(format!("node {i}'s subtree is not nested in its parent's (depth-first order broken)"))
            );
        }
        let range = a.column::<[u32; 2]>("node_range")?;
        if let Some(i) = range.iter().position(|r| u64::from(r[0]) + u64::from(r[1]) > ns as u64) {
            return Err(a.invalid(format!("node {i}'s surfels run past the last surfel")));
        }
        if a.column::<u32>("original")?.iter().any(|&o| o as usize >= ns) {
            return Err(a.invalid("an original surfel index is out of range"));
        }
        if a.section("emit_node").is_some() {
            let e = a.column::<u32>("emit_node")?;
            if e.len() != a.column::<[f32; 27]>("emit_sh")?.len() || e.iter().any(|&i| i as usize >= nn) {
                return Err(a.invalid("emitter nodes out of range or mismatched"));
            }
        }
        Ok(())
    }
}

/// The first node whose subtree (by `size`, depth-first order) is not the whole tree
/// (root) or does not lie within its parent's, if any: with none, every node is the
/// child of exactly one node, as gather's sibling-block layout needs.
fn misnested(size: &[u32]) -> Option<usize> {
    if size.first().is_some_and(|&s| s as usize != size.len()) {
        return Some(0);
    }
    // Ends of the open subtrees enclosing the current node, innermost last.
    let mut open: Vec<usize> = Vec::new();
    for (i, &s) in size.iter().enumerate() {
        while open.last().is_some_and(|&end| end <= i) {
            open.pop();
        }
        let end = i + s as usize;
        if open.last().is_some_and(|&outer| end > outer) {
            return Some(i);
        }
        open.push(end);
    }
    None
}

#[cfg(test)]
mod nesting_tests {
    use super::misnested;

    #[test]
    fn subtrees_must_nest_and_the_root_must_span_all() {
        assert_eq!(misnested(&[]), None);
        assert_eq!(misnested(&[1]), None);
        // root(5): a(3): a1, a2; b
        assert_eq!(misnested(&[5, 3, 1, 1, 1]), None);
        // a claims 4 nodes but the root has only 3 left after a.
        assert_eq!(misnested(&[4, 4, 1, 1]), Some(1));
        // a1 reaches past a's end.
        assert_eq!(misnested(&[5, 2, 2, 1, 1]), Some(2));
        // The root leaves nodes outside.
        assert_eq!(misnested(&[2, 1, 1]), Some(0));
    }
}
