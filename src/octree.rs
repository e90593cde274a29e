//! The point hierarchy: an octree over the surfels with spherical-harmonic clusters
//! (Christensen 2008, "Point-Based Approximate Color Bleeding", §3–4).
//!
//! - **Shape.** The root is the cube around the surfels (a non-cubic root would leave
//!   gaps between aggregated disks of neighbouring cells). Surfels are sorted by the
//!   63-bit Morton code of their position in that cube; a node is a run of equal code
//!   prefixes, split into its non-empty octants. Chains of single-child nodes are
//!   collapsed, and consecutive octants (in Morton order; or groups of a parted node,
//!   below) whose surfels fit one leaf together are one leaf, so leaves are full
//!   rather than scattered over cells with one or two surfels each (which nearly halves
//!   the node count, and with it the bytes per surfel of tree.pbgi). A run longer than
//!   `leaf_size` at the depth limit (coincident or duplicate surfels) is split by index
//!   into up to eight equal parts, so the depth is bounded whatever the input.
//! - **Parting** ([`crate::parting`]). Before splitting into octants, a node may part
//!   its surfels into groups, each a subtree of its own: the pieces of the mesh it holds
//!   whole (a box standing on the floor, a wall's sheet; the rest of the node is one
//!   group more), or, in a whole piece that is convex, its facings (each face of a box).
//!   Wherever a node holds a piece whole, no cluster above a leaf then holds it
//!   together with what lies behind it (nodes of more than eight pieces split in space
//!   first, and shares of pieces that reach past a node stay together). Measured against
//!   the octree alone (`build-tree --no-parting`), 2026-12-21: the Cornell box front
//!   (512², 4 spp, against a 4096-spp path-traced reference) 1.72 → 1.46 % per receiver
//!   and 1.84 → 1.60 % by default; the thin-wall rooms of `tests/extreme.rs` at 240²
//!   (dark room over lit, per receiver / default) 2.33e-3 / 2.49e-3 → 1.06e-3 / 1.26e-3
//!   with the sheets facing each other, but 1.63e-3 / 1.98e-3 → 1.85e-3 / 2.17e-3 facing
//!   out (the wall's two sheets alone leave gaps in their coverage that the light behind
//!   shows through); Sponza's atrium (640×360, 4 spp, against 256 spp) 11.72 → 11.74 %.
//!   Gather runs 0.1 % (Sponza) to 2.5 % (Cornell box, per receiver) more instructions.
//! - **Layout.** Nodes are stored depth first; `size[i]` is the number of nodes in the
//!   subtree of `i` (itself included), so its first child is `i + 1`, its next sibling
//!   `i + size[i]`, and a traversal is a forward scan that skips refused subtrees. A
//!   node's surfels are the contiguous range `range[i]` of the surfels in tree order.
//! - **Per node.** Bounding sphere (enclosing the children's spheres, so children are
//!   inside their parent), total area, the cosine of the half-angle of the cone about the
//!   area-weighted mean normal that holds every normal below (for back-face culling of
//!   whole clusters; the axis itself is not stored: it is the direction of the SH
//!   area coefficients of band 1, which are Â₁·0.488603·Σ aᵢ(nᵢ,y, nᵢ,z, nᵢ,x)), and SH coefficients ([`crate::sh`]) of the projected area
//!   A(ω) = Σ aᵢ max(0, nᵢ·ω) and of the projected reflected power
//!   P(ω) = Σ Lᵢ aᵢ max(0, nᵢ·ω) per colour channel; a parent's coefficients are the sum
//!   of its children's. A cluster's radiance toward ω is P(ω)/A(ω), both clamped at
//!   zero. Emitted power is kept apart, sparsely, for the nodes that hold emitters.
//!
//! The build is deterministic: the same surfels give the same bytes on any thread count.

use crate::Rgb;
use crate::progress::Progress;
use crate::sh::{self, Sh9};
use crate::surfelize::Surfels;
use glam::Vec3;
use rayon::prelude::*;

/// Morton levels available in 63 bits.
pub const MORTON_LEVELS: u32 = 21;

/// Bit offset of the octal digit of `level` (0: the root's) in a 63-bit Morton key.
#[inline]
pub(crate) fn digit_shift(level: u32) -> u32 {
    3 * (MORTON_LEVELS - 1 - level)
}

/// The non-empty runs `[a, b)` of `run` (sorted keys, all alike above `level`) by the
/// digit of `level`, in ascending order of the digit; `key` reads an item's key.
pub(crate) fn digit_runs<T>(run: &[T], level: u32, key: impl Fn(&T) -> u64) -> impl Iterator<Item = (usize, usize)> {
    let shift = digit_shift(level);
    let mut a = 0;
    (0..8u64).filter_map(move |digit| {
        let b = a + run[a..].partition_point(|t| (key(t) >> shift) & 7 <= digit);
        let part = (b > a).then_some((a, b));
        a = b;
        part
    })
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TreeParams {
    /// Most surfels a leaf holds (except where the depth limit forces more splits).
    pub leaf_size: u32,
    /// Octree levels before runs are split by index, at most [`MORTON_LEVELS`].
    pub max_depth: u32,
    /// Nodes part by piece of the mesh and by facing before splitting in space
    /// ([`crate::parting`]); off, one octree over everything (for comparisons).
    pub parting: bool,
}

impl Default for TreeParams {
    fn default() -> Self {
        TreeParams { leaf_size: 8, max_depth: MORTON_LEVELS, parting: true }
    }
}

/// The nodes, as columns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Nodes {
    pub center: Vec<Vec3>,
    pub radius: Vec<f32>,
    pub area: Vec<f32>,
    /// Cosine of the half-angle of the normal cone about [`TreeView::axis`].
    pub cone_cos: Vec<f32>,
    /// `[first, count]` of the node's surfels in tree order.
    pub range: Vec<[u32; 2]>,
    /// Nodes in the subtree, the node itself included.
    pub size: Vec<u32>,
    pub sh_area: Vec<Sh9>,
    /// 9 coefficients per channel (R, G, B).
    pub sh_power: Vec<[f32; 27]>,
    /// Nodes holding emitters, ascending, and their emitted-power coefficients.
    pub emit_node: Vec<u32>,
    pub sh_emit: Vec<[f32; 27]>,
}

/// Surfel columns in tree order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TreeSurfels {
    pub position: Vec<Vec3>,
    pub normal: Vec<Vec3>,
    pub radius: Vec<f32>,
    /// Outgoing (reflected) radiance.
    pub radiance: Vec<Rgb>,
    /// Index of each surfel in surfels.pbgi.
    pub original: Vec<u32>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tree {
    pub nodes: Nodes,
    pub surfels: TreeSurfels,
    /// Root cube: minimum corner and edge length.
    pub root_min: Vec3,
    pub root_size: f32,
    /// Nodes parted by piece and by facing ([`crate::parting`]).
    pub parted: crate::parting::Parted,
}

/// A borrowed tree, as read from an archive; what gather traverses.
#[derive(Clone, Copy, Debug)]
pub struct TreeView<'a> {
    pub center: &'a [Vec3],
    pub radius: &'a [f32],
    pub area: &'a [f32],
    pub cone_cos: &'a [f32],
    pub range: &'a [[u32; 2]],
    pub size: &'a [u32],
    pub sh_area: &'a [Sh9],
    pub sh_power: &'a [[f32; 27]],
    pub emit_node: &'a [u32],
    pub sh_emit: &'a [[f32; 27]],
    pub position: &'a [Vec3],
    pub normal: &'a [Vec3],
    pub surfel_radius: SurfelRadius<'a>,
    pub radiance: &'a [Rgb],
    pub original: &'a [u32],
}

impl Tree {
    pub fn view(&self) -> TreeView<'_> {
        let (n, s) = (&self.nodes, &self.surfels);
        TreeView {
            center: &n.center,
            radius: &n.radius,
            area: &n.area,
            cone_cos: &n.cone_cos,
            range: &n.range,
            size: &n.size,
            sh_area: &n.sh_area,
            sh_power: &n.sh_power,
            emit_node: &n.emit_node,
            sh_emit: &n.sh_emit,
            position: &s.position,
            normal: &s.normal,
            surfel_radius: SurfelRadius::of(&s.radius),
            radiance: &s.radiance,
            original: &s.original,
        }
    }
}

/// Surfel radii: one for all (what surfelize makes) or one each.
#[derive(Clone, Copy, Debug)]
pub enum SurfelRadius<'a> {
    Uniform(f32),
    PerSurfel(&'a [f32]),
}

impl<'a> SurfelRadius<'a> {
    /// `Uniform` when every radius is the same, else `PerSurfel`.
    pub fn of(radii: &'a [f32]) -> Self {
        match radii.first() {
            Some(&r) if radii.iter().all(|&x| x == r) => SurfelRadius::Uniform(r),
            _ => SurfelRadius::PerSurfel(radii),
        }
    }

    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        match self {
            SurfelRadius::Uniform(r) => *r,
            SurfelRadius::PerSurfel(r) => r[i],
        }
    }

    /// Number of per-surfel values (`None` when uniform).
    pub fn per_surfel_len(&self) -> Option<usize> {
        match self {
            SurfelRadius::Uniform(_) => None,
            SurfelRadius::PerSurfel(r) => Some(r.len()),
        }
    }
}

impl TreeView<'_> {
    /// Unit area-weighted mean normal of node `i` (+z when the normals cancel).
    #[inline]
    pub fn axis(&self, i: usize) -> Vec3 {
        let c = &self.sh_area[i];
        mean_normal(Vec3::new(c[3], c[1], c[2]))
    }

    pub fn node_count(&self) -> usize {
        self.size.len()
    }

    pub fn is_leaf(&self, i: usize) -> bool {
        self.size[i] == 1
    }

    /// Children of node `i`, in order.
    pub fn children(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let end = i + self.size[i] as usize;
        let mut c = i + 1;
        std::iter::from_fn(move || {
            if c >= end {
                return None;
            }
            let this = c;
            c += self.size[c].max(1) as usize;
            Some(this)
        })
    }

    /// Projected area of node `i` toward unit `d`, clamped at zero.
    pub fn projected_area(&self, i: usize, d: Vec3) -> f32 {
        sh::eval(&self.sh_area[i], d).max(0.0)
    }

    /// Projected reflected power of node `i` toward unit `d`, clamped at zero.
    pub fn projected_power(&self, i: usize, d: Vec3) -> Rgb {
        sh::eval_rgb(&self.sh_power[i], d).max(Rgb::ZERO)
    }

    /// Depth of every node (the root is 0).
    pub fn depths(&self) -> Vec<u32> {
        let mut depth = vec![0u32; self.node_count()];
        let mut stack: Vec<usize> = Vec::new();
        for i in 0..self.node_count() {
            while let Some(&top) = stack.last() {
                if i < top + self.size[top] as usize {
                    break;
                }
                stack.pop();
            }
            depth[i] = stack.len() as u32;
            stack.push(i);
        }
        depth
    }
}

/// One node while building.
#[derive(Clone, Copy)]
struct NodeData {
    center: Vec3,
    radius: f32,
    area: f32,
    cone_cos: f32,
    range: [u32; 2],
    size: u32,
    sh_area: Sh9,
    sh_power: [f32; 27],
}

impl NodeData {
    /// A node over surfels `[lo, hi)` with `size` nodes in its subtree and nothing summed yet.
    fn empty(lo: usize, hi: usize, size: u32) -> Self {
        NodeData {
            center: Vec3::ZERO,
            radius: 0.0,
            area: 0.0,
            cone_cos: 1.0,
            range: [lo as u32, (hi - lo) as u32],
            size,
            sh_area: [0.0; 9],
            sh_power: [0.0; 27],
        }
    }
}

/// The parts a run splits into (at most 8): `[start, end)` and the next level.
struct Parts {
    part: [(usize, usize, u32); 8],
    len: usize,
}

impl Parts {
    fn as_slice(&self) -> &[(usize, usize, u32)] {
        &self.part[..self.len]
    }
}

/// Runs at least this long are split into parallel tasks.
const PARALLEL_RUN: usize = 1 << 16;

/// One step of the tree's plan, in preorder (see [`Builder::tree`]).
enum PlanStep {
    /// A node over `[lo, hi)` whose `children` steps follow (each with its subtree).
    Top { lo: usize, hi: usize, children: usize },
    /// A subtree over `[lo, hi)` built by one task.
    Task { lo: usize, hi: usize, level: u32 },
}

struct Builder<'a> {
    keys: &'a [u64],
    position: &'a [Vec3],
    normal: &'a [Vec3],
    radius: &'a [f32],
    radiance: &'a [Rgb],
    params: TreeParams,
    progress: &'a dyn Progress,
}

impl Builder<'_> {
    /// The subtree of surfels `[lo, hi)` whose codes agree above `level`, in preorder.
    fn subtree(&self, lo: usize, hi: usize, level: u32) -> Nodes {
        let mut out = Nodes::with_capacity(((hi - lo) / 3).max(1));
        self.build(lo, hi, level, &mut out);
        out
    }

    /// The whole tree, in preorder. Runs shorter than [`PARALLEL_RUN`] are built as
    /// parallel tasks, each into its own columns; the few nodes above them are planned
    /// first and the tasks' columns are then appended once, in plan order, into columns
    /// of the exact final size (nesting the parallel subtrees instead copied every node
    /// once per parallel level, and page-faulted fresh buffers each time).
    fn tree(&self, n: usize) -> Nodes {
        let mut plan = Vec::new();
        self.plan(0, n, 0, &mut plan);
        let tasks: Vec<Nodes> = plan
            .par_iter()
            .filter_map(|s| match *s {
                PlanStep::Task { lo, hi, level } => Some(self.subtree(lo, hi, level)),
                PlanStep::Top { .. } => None,
            })
            .collect();
        let tops = plan.iter().filter(|s| matches!(s, PlanStep::Top { .. })).count();
        let mut out = Nodes::with_capacity(tops + tasks.iter().map(|t| t.size.len()).sum::<usize>());
        // Open top nodes: (index, surfel range, children still to come).
        let mut open: Vec<(usize, usize, usize, usize)> = Vec::new();
        let mut tasks = tasks.iter();
        for step in &plan {
            match *step {
                PlanStep::Top { lo, hi, children } => {
                    open.push((out.size.len(), lo, hi, children));
                    out.push(&self.leaf(lo, lo)); // placeholder, completed below
                    continue;
                }
                PlanStep::Task { .. } => out.append(tasks.next().expect("one subtree per task step")),
            }
            // A child is complete: close every top node whose last child it was.
            while let Some(last) = open.last_mut() {
                last.3 -= 1;
                if last.3 > 0 {
                    break;
                }
                let (at, lo, hi, _) = *last;
                open.pop();
                let node = self.internal(&out, at, lo, hi);
                out.set(at, &node);
            }
        }
        out
    }

    /// The steps of [`Self::tree`] for `[lo, hi)`: a top node for every run at least
    /// [`PARALLEL_RUN`] long that splits, a task for every shorter run below them.
    fn plan(&self, lo: usize, hi: usize, level: u32, plan: &mut Vec<PlanStep>) {
        if hi - lo < PARALLEL_RUN || hi - lo <= self.params.leaf_size as usize {
            plan.push(PlanStep::Task { lo, hi, level });
            return;
        }
        let parts = self.split(lo, hi, level);
        let parts = parts.as_slice();
        if parts.len() == 1 {
            let (a, b, l) = parts[0];
            return self.plan(a, b, l, plan);
        }
        plan.push(PlanStep::Top { lo, hi, children: parts.len() });
        for &(a, b, l) in parts {
            self.plan(a, b, l, plan);
        }
    }

    fn build(&self, lo: usize, hi: usize, level: u32, out: &mut Nodes) {
        let n = hi - lo;
        if n <= self.params.leaf_size as usize {
            out.push(&self.leaf(lo, hi));
            self.progress.advance(n as u64);
            return;
        }
        let parts = self.split(lo, hi, level);
        let parts = parts.as_slice();
        if parts.len() == 1 {
            // One occupied octant: no node of its own (chain collapse).
            let (a, b, l) = parts[0];
            return self.build(a, b, l, out);
        }
        let at = out.size.len();
        out.push(&self.leaf(lo, lo)); // placeholder, completed below
        for &(a, b, l) in parts {
            self.build(a, b, l, out);
        }
        let node = self.internal(out, at, lo, hi);
        out.set(at, &node);
    }

    /// The parts of `[lo, hi)` one level down: its non-empty octants, or equal index
    /// chunks once the depth limit is reached. Each part carries its next level.
    fn split(&self, lo: usize, hi: usize, level: u32) -> Parts {
        let mut parts = Parts { part: [(0, 0, 0); 8], len: 0 };
        if level >= self.params.max_depth.min(MORTON_LEVELS) {
            let chunk = (hi - lo).div_ceil(8).max(1);
            for a in (lo..hi).step_by(chunk) {
                parts.part[parts.len] = (a, (a + chunk).min(hi), level);
                parts.len += 1;
            }
            return parts;
        }
        let leaf = self.params.leaf_size as usize;
        for (a, b) in digit_runs(&self.keys[lo..hi], level, |&k| k) {
            // Consecutive octants that fit one leaf together become one leaf.
            match parts.len.checked_sub(1).map(|l| &mut parts.part[l]) {
                Some(last) if last.1 == lo + a && (last.1 - last.0) + (b - a) <= leaf && b - a <= leaf => {
                    last.1 = lo + b;
                }
                _ => {
                    parts.part[parts.len] = (lo + a, lo + b, level + 1);
                    parts.len += 1;
                }
            }
        }
        parts
    }

    fn leaf(&self, lo: usize, hi: usize) -> NodeData {
        let mut d = NodeData::empty(lo, hi, 1);
        if hi == lo {
            return d;
        }
        let (mut min, mut max) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for i in lo..hi {
            min = min.min(self.position[i]);
            max = max.max(self.position[i]);
        }
        d.center = 0.5 * (min + max);
        for i in lo..hi {
            let r = self.radius[i];
            let a = std::f32::consts::PI * r * r;
            let n = self.normal[i];
            d.radius = d.radius.max(self.position[i].distance(d.center) + r);
            d.area += a;
            let s = sh::projected_disk(n, a);
            let l = self.radiance[i];
            for k in 0..9 {
                d.sh_area[k] += s[k];
                d.sh_power[k] += l.x * s[k];
                d.sh_power[9 + k] += l.y * s[k];
                d.sh_power[18 + k] += l.z * s[k];
            }
        }
        let mean = mean_normal(Vec3::new(d.sh_area[3], d.sh_area[1], d.sh_area[2]));
        d.cone_cos = (lo..hi).map(|i| self.normal[i].dot(mean)).fold(1.0f32, f32::min);
        d
    }

    /// Completes the internal node at `at` from its children, which follow it in `out`.
    fn internal(&self, out: &Nodes, at: usize, lo: usize, hi: usize) -> NodeData {
        let end = out.size.len();
        let mut child_at = [0usize; 8];
        let mut count = 0;
        let mut c = at + 1;
        while c < end {
            child_at[count] = c;
            count += 1;
            c += out.size[c] as usize;
        }
        let children = &child_at[..count];
        let mut d = NodeData::empty(lo, hi, (end - at) as u32);
        let (mut min, mut max) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
        for &c in children {
            min = min.min(out.center[c] - Vec3::splat(out.radius[c]));
            max = max.max(out.center[c] + Vec3::splat(out.radius[c]));
        }
        d.center = 0.5 * (min + max);
        d.radius = children.iter().map(|&c| out.center[c].distance(d.center) + out.radius[c]).fold(0.0, f32::max);
        for &c in children {
            d.area += out.area[c];
            for k in 0..9 {
                d.sh_area[k] += out.sh_area[c][k];
            }
            for k in 0..27 {
                d.sh_power[k] += out.sh_power[c][k];
            }
        }
        let axis = |sh: &Sh9| mean_normal(Vec3::new(sh[3], sh[1], sh[2]));
        let mean = axis(&d.sh_area);
        // Cone holding each child's cone: half-angle = max(angle to child axis + child's).
        let half = children
            .iter()
            .map(|&c| mean.dot(axis(&out.sh_area[c])).clamp(-1.0, 1.0).acos() + out.cone_cos[c].clamp(-1.0, 1.0).acos())
            .fold(0.0f32, f32::max)
            .min(std::f32::consts::PI);
        d.cone_cos = half.cos();
        d
    }
}

impl Nodes {
    fn with_capacity(n: usize) -> Self {
        Nodes {
            center: Vec::with_capacity(n),
            radius: Vec::with_capacity(n),
            area: Vec::with_capacity(n),
            cone_cos: Vec::with_capacity(n),
            range: Vec::with_capacity(n),
            size: Vec::with_capacity(n),
            sh_area: Vec::with_capacity(n),
            sh_power: Vec::with_capacity(n),
            ..Default::default()
        }
    }

    fn push(&mut self, d: &NodeData) {
        self.center.push(d.center);
        self.radius.push(d.radius);
        self.area.push(d.area);
        self.cone_cos.push(d.cone_cos);
        self.range.push(d.range);
        self.size.push(d.size);
        self.sh_area.push(d.sh_area);
        self.sh_power.push(d.sh_power);
    }

    fn set(&mut self, i: usize, d: &NodeData) {
        self.center[i] = d.center;
        self.radius[i] = d.radius;
        self.area[i] = d.area;
        self.cone_cos[i] = d.cone_cos;
        self.range[i] = d.range;
        self.size[i] = d.size;
        self.sh_area[i] = d.sh_area;
        self.sh_power[i] = d.sh_power;
    }

    /// Appends `other`'s node columns (a subtree built apart).
    fn append(&mut self, other: &Nodes) {
        self.center.extend_from_slice(&other.center);
        self.radius.extend_from_slice(&other.radius);
        self.area.extend_from_slice(&other.area);
        self.cone_cos.extend_from_slice(&other.cone_cos);
        self.range.extend_from_slice(&other.range);
        self.size.extend_from_slice(&other.size);
        self.sh_area.extend_from_slice(&other.sh_area);
        self.sh_power.extend_from_slice(&other.sh_power);
    }
}

fn mean_normal(sum: Vec3) -> Vec3 {
    let n = sum.normalize_or_zero();
    if n == Vec3::ZERO { Vec3::Z } else { n }
}

/// Builds the tree over `surfels` with their outgoing `radiance` and, for emitters,
/// `emission`; `piece` is each surfel's piece of the mesh, numbered densely from 0 as
/// [`crate::components::triangle_components`] does (None: all one piece), by which
/// nodes part ([`crate::parting`]).
///
/// # Panics
/// If `piece` is not one per surfel: a caller's mistake, not something in the data.
pub fn build(
    surfels: Surfels<'_>,
    radiance: &[Rgb],
    emission: Option<&[Rgb]>,
    piece: Option<&[u32]>,
    params: &TreeParams,
    progress: &dyn Progress,
) -> Tree {
    let n = surfels.len();
    assert!(piece.is_none_or(|p| p.len() == n), "one piece per surfel");
    progress.phase("morton", n as u64);
    let bounds = crate::bounds::Aabb::from_points(surfels.position);
    let size = bounds.extent().max_element().max(f32::MIN_POSITIVE);
    let (min, scale) = (bounds.min, f64::from(1u32 << MORTON_LEVELS) / f64::from(size));
    let cells = f64::from((1u32 << MORTON_LEVELS) - 1);
    let mut order: Vec<(u64, u32)> = surfels
        .position
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = |v: f32, m: f32| ((f64::from(v) - f64::from(m)) * scale).floor().clamp(0.0, cells) as u32;
            (crate::morton::encode(q(p.x, min.x), q(p.y, min.y), q(p.z, min.z)), i as u32)
        })
        .collect();
    progress.advance(n as u64);
    progress.phase("sort", n as u64);
    // (key, index) pairs are unique, so an unstable sort gives the stable order; for
    // 63-bit keys rayon's pdqsort beats six radix passes (see crate::radix_sort).
    order.par_sort_unstable();
    progress.advance(n as u64);
    progress.phase("part", n as u64);
    let parted = if params.parting {
        crate::parting::part_nodes(
            &mut order,
            surfels.position,
            surfels.normal,
            surfels.radius,
            piece,
            params.leaf_size as usize,
            params.max_depth,
        )
    } else {
        crate::parting::Parted::default()
    };
    progress.advance(n as u64);
    progress.phase("reorder", n as u64);

    let pick = |o: &(u64, u32)| o.1 as usize;
    let ts = TreeSurfels {
        position: order.par_iter().map(|o| surfels.position[pick(o)]).collect(),
        normal: order.par_iter().map(|o| surfels.normal[pick(o)]).collect(),
        radius: order.par_iter().map(|o| surfels.radius[pick(o)]).collect(),
        radiance: order.par_iter().map(|o| radiance[pick(o)]).collect(),
        original: order.par_iter().map(|o| o.1).collect(),
    };
    let sorted_emission: Option<Vec<Rgb>> = emission.map(|e| order.par_iter().map(|o| e[pick(o)]).collect());
    let keys: Vec<u64> = order.par_iter().map(|o| o.0).collect();
    drop(order);
    progress.advance(n as u64);

    progress.phase("nodes", n as u64);
    let builder = Builder {
        keys: &keys,
        position: &ts.position,
        normal: &ts.normal,
        radius: &ts.radius,
        radiance: &ts.radiance,
        params: *params,
        progress,
    };
    let mut nodes = if n == 0 { Nodes::default() } else { builder.tree(n) };
    if let Some(e) = &sorted_emission {
        let (emit_node, sh_emit) = emitted_power_sparse(&nodes, &ts, e);
        nodes.emit_node = emit_node;
        nodes.sh_emit = sh_emit;
    }
    Tree { nodes, surfels: ts, root_min: min, root_size: size, parted }
}

/// Emitted-power coefficients of the nodes holding emitters (ascending), bottom up:
/// children follow their parent in preorder, so a reverse scan sees them first.
fn emitted_power_sparse(nodes: &Nodes, ts: &TreeSurfels, emission: &[Rgb]) -> (Vec<u32>, Vec<[f32; 27]>) {
    let nn = nodes.size.len();
    let mut sums: Vec<Option<[f32; 27]>> = vec![None; nn];
    for i in (0..nn).rev() {
        let mut acc: Option<[f32; 27]> = None;
        let mut add = |c: &[f32; 27]| {
            let a = acc.get_or_insert([0.0; 27]);
            for k in 0..27 {
                a[k] += c[k];
            }
        };
        if nodes.size[i] == 1 {
            let [first, count] = nodes.range[i];
            for s in first as usize..(first + count) as usize {
                let e = emission[s];
                if e.max_element() > 0.0 {
                    let r = ts.radius[s];
                    let sh = sh::projected_disk(ts.normal[s], std::f32::consts::PI * r * r);
                    let mut c = [0.0f32; 27];
                    for k in 0..9 {
                        c[k] = e.x * sh[k];
                        c[9 + k] = e.y * sh[k];
                        c[18 + k] = e.z * sh[k];
                    }
                    add(&c);
                }
            }
        } else {
            let end = i + nodes.size[i] as usize;
            let mut c = i + 1;
            while c < end {
                if let Some(v) = &sums[c] {
                    add(v);
                }
                c += nodes.size[c] as usize;
            }
        }
        sums[i] = acc;
    }
    let mut emit_node = Vec::new();
    let mut sh_emit = Vec::new();
    for (i, v) in sums.into_iter().enumerate() {
        if let Some(v) = v {
            emit_node.push(i as u32);
            sh_emit.push(v);
        }
    }
    (emit_node, sh_emit)
}

/// Checks a tree's invariants: every surfel in exactly one leaf (leaves partition the
/// surfels in order), children's ranges partition their parent's, subtree sizes add up,
/// children inside the parent's sphere, areas and coefficient sums consistent, emitter
/// list ascending. Returns the first violation found.
pub fn validate(t: &TreeView<'_>) -> Result<(), String> {
    let nn = t.node_count();
    let ns = t.position.len();
    let lens = [
        t.center.len(),
        t.radius.len(),
        t.area.len(),
        t.cone_cos.len(),
        t.range.len(),
        t.sh_area.len(),
        t.sh_power.len(),
    ];
    if lens.iter().any(|&l| l != nn) {
        return Err(format!("node columns differ in length: {lens:?} vs {nn}"));
    }
    let slens = [t.normal.len(), t.surfel_radius.per_surfel_len().unwrap_or(ns), t.radiance.len(), t.original.len()];
    if slens.iter().any(|&l| l != ns) {
        return Err(format!("surfel columns differ in length: {slens:?} vs {ns}"));
    }
    if t.emit_node.len() != t.sh_emit.len() || t.emit_node.windows(2).any(|w| w[0] >= w[1]) {
        return Err("emitter nodes are not an ascending list matching their coefficients".into());
    }
    if t.emit_node.last().is_some_and(|&e| e as usize >= nn) {
        return Err("an emitter node is out of range".into());
    }
    if nn == 0 {
        return if ns == 0 { Ok(()) } else { Err(format!("{ns} surfels but no nodes")) };
    }
    if t.size[0] as usize != nn || t.range[0] != [0, ns as u32] {
        return Err("the root does not span every node and surfel".into());
    }
    let mut seen = vec![false; ns];
    let mut next_leaf_start = 0u32;
    let rel = |a: f32, b: f32| (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1e-30);
    for i in 0..nn {
        let size = t.size[i] as usize;
        if size == 0 || i + size > nn {
            return Err(format!("node {i}: subtree size {size} runs past the end"));
        }
        let [first, count] = t.range[i];
        if u64::from(first) + u64::from(count) > ns as u64 {
            return Err(format!("node {i}: surfel range {first}+{count} outside {ns}"));
        }
        if size == 1 {
            if first != next_leaf_start {
                return Err(format!("leaf {i} starts at surfel {first}, expected {next_leaf_start}"));
            }
            next_leaf_start = first + count;
            for s in first..first + count {
                let s = s as usize;
                if std::mem::replace(&mut seen[s], true) {
                    return Err(format!("surfel {s} is in two leaves"));
                }
                if t.position[s].distance(t.center[i]) + t.surfel_radius.get(s) > t.radius[i] * (1.0 + 1e-5) + 1e-30 {
                    return Err(format!("surfel {s} pokes out of leaf {i}'s sphere"));
                }
            }
            let area: f32 =
                (first..first + count).map(|s| std::f32::consts::PI * t.surfel_radius.get(s as usize).powi(2)).sum();
            if !rel(area, t.area[i]) {
                return Err(format!("leaf {i}: area {} but its surfels sum to {area}", t.area[i]));
            }
            continue;
        }
        let (mut sizes, mut area, mut at) = (1usize, 0.0f32, first);
        let mut dc = 0.0f32;
        for c in t.children(i) {
            sizes += t.size[c] as usize;
            area += t.area[c];
            dc += t.sh_power[c][0] + t.sh_power[c][9] + t.sh_power[c][18];
            if t.range[c][0] != at {
                return Err(format!("child {c} of {i} starts at surfel {}, expected {at}", t.range[c][0]));
            }
            at += t.range[c][1];
            if t.center[c].distance(t.center[i]) + t.radius[c] > t.radius[i] * (1.0 + 1e-5) + 1e-30 {
                return Err(format!("child {c} is not inside parent {i}'s sphere"));
            }
        }
        if sizes != size {
            return Err(format!("node {i}: children's sizes sum to {}, not {}", sizes - 1, size - 1));
        }
        if at != first + count {
            return Err(format!("node {i}: children cover surfels up to {at}, not {}", first + count));
        }
        if !rel(area, t.area[i]) {
            return Err(format!("node {i}: area {} but its children sum to {area}", t.area[i]));
        }
        let own = t.sh_power[i][0] + t.sh_power[i][9] + t.sh_power[i][18];
        if !rel(dc, own) && (dc - own).abs() > 1e-6 * own.abs().max(1e-20) {
            return Err(format!("node {i}: power {own} but its children sum to {dc}"));
        }
    }
    if let Some(s) = seen.iter().position(|&v| !v) {
        return Err(format!("surfel {s} is in no leaf"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;
    use crate::rng::Pcg32;
    use crate::surfelize::SurfelColumns;

    fn cloud(n: usize, seed: u64, f: impl Fn(&mut Pcg32) -> (Vec3, Vec3)) -> (SurfelColumns, Vec<Rgb>) {
        let mut rng = Pcg32::new(seed, 3);
        let mut s = SurfelColumns::default();
        let mut radiance = Vec::new();
        for i in 0..n {
            let (p, nrm) = f(&mut rng);
            s.position.push(p);
            s.normal.push(nrm);
            s.radius.push(0.01 + 0.001 * (i % 3) as f32);
            s.material.push(0);
            s.reflectance.push(Rgb::splat(0.5));
            s.triangle.push(0);
            radiance.push(Rgb::new(rng.next_f32(), rng.next_f32(), rng.next_f32()));
        }
        (s, radiance)
    }

    fn random_sphere(rng: &mut Pcg32) -> (Vec3, Vec3) {
        let d = crate::sampling::square_to_cosine_hemisphere(glam::Vec2::new(rng.next_f32(), rng.next_f32()));
        let d = if rng.next_f32() < 0.5 { d } else { -d };
        (d * 2.0 + Vec3::new(0.5, -1.0, 3.0), d)
    }

    fn directions(n: usize) -> Vec<Vec3> {
        let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let r = (1.0 - z * z).sqrt();
                Vec3::new(r * (golden * i as f32).cos(), r * (golden * i as f32).sin(), z)
            })
            .collect()
    }

    #[test]
    fn a_box_on_a_floor_is_a_subtree_of_its_own_with_one_per_face() {
        // A floor of 2 × 2 and, standing on it, a closed box's five visible faces.
        let (s, l) = cloud(30_000, 4, |rng| {
            let (u, v) = (rng.next_f32(), rng.next_f32());
            match (rng.next_f32() * 6.0) as u32 {
                0 | 1 => (Vec3::new(2.0 * u - 1.0, 0.0, 2.0 * v - 1.0), Vec3::Y),
                2 => (Vec3::new(0.4 * u - 0.2, 0.4, 0.4 * v - 0.2), Vec3::Y),
                3 => (Vec3::new(0.2, 0.4 * u, 0.4 * v - 0.2), Vec3::X),
                4 => (Vec3::new(-0.2, 0.4 * u, 0.4 * v - 0.2), -Vec3::X),
                _ => (Vec3::new(0.4 * u - 0.2, 0.4 * v, if rng.next_f32() < 0.5 { 0.2 } else { -0.2 }), Vec3::Z),
            }
        });
        // The face at z = -0.2 faces -z.
        let mut s = s;
        for k in 0..s.position.len() {
            if s.position[k].z == -0.2 && s.normal[k] == Vec3::Z {
                s.normal[k] = -Vec3::Z;
            }
        }
        let piece: Vec<u32> =
            s.normal.iter().zip(&s.position).map(|(n, p)| u32::from(*n != Vec3::Y || p.y > 0.0)).collect();
        let t = build(s.view(), &l, None, Some(&piece), &TreeParams::default(), &Silent);
        let v = t.view();
        validate(&v).unwrap();
        assert_eq!(t.parted, crate::parting::Parted { by_piece: 1, by_facing: 1 });
        // Every node below the root holds one piece, and every node inside the box one face.
        let face = |i: usize| (crate::parting::facing(v.normal[i]), piece[v.original[i] as usize]);
        for n in 1..v.node_count() {
            let [first, count] = v.range[n];
            let pieces: std::collections::BTreeSet<u32> =
                (first..first + count).map(|i| piece[v.original[i as usize] as usize]).collect();
            assert_eq!(pieces.len(), 1, "node {n} mixes pieces");
            if pieces.contains(&1) && count < 30_000 / 6 {
                let faces: std::collections::BTreeSet<_> = (first..first + count).map(|i| face(i as usize)).collect();
                assert_eq!(faces.len(), 1, "node {n} inside the box mixes faces");
            }
        }
        // Off, the tree is the octree alone, which mixes the two.
        let off =
            build(s.view(), &l, None, Some(&piece), &TreeParams { parting: false, ..Default::default() }, &Silent);
        assert_eq!(off.parted, crate::parting::Parted::default());
        let ov = off.view();
        let mixed = (1..ov.node_count()).any(|n| {
            let [first, count] = ov.range[n];
            let p = |i: u32| piece[ov.original[i as usize] as usize];
            (first..first + count).any(|i| p(i) != p(first))
        });
        assert!(mixed, "the octree alone has clusters of box and floor");
    }

    #[test]
    fn a_random_cloud_builds_a_valid_tree_with_small_leaves() {
        let (s, l) = cloud(20_000, 1, random_sphere);
        let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let v = t.view();
        validate(&v).unwrap();
        assert!((0..v.node_count()).filter(|&i| v.is_leaf(i)).all(|i| v.range[i][1] <= 8));
        assert!(v.node_count() < 20_000 / 2, "{} nodes", v.node_count());
    }

    #[test]
    fn node_coefficients_are_the_sum_of_their_surfels_in_every_direction() {
        let (s, l) = cloud(3000, 2, random_sphere);
        let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let v = t.view();
        for node in [0usize, 1, v.node_count() / 2, v.node_count() - 1] {
            let [first, count] = v.range[node];
            for d in directions(50) {
                let (mut area, mut power) = (0.0f64, [0.0f64; 3]);
                for i in first as usize..(first + count) as usize {
                    let a = std::f32::consts::PI * v.surfel_radius.get(i).powi(2);
                    let c = sh::eval(&sh::projected_disk(v.normal[i], a), d);
                    area += f64::from(c);
                    for k in 0..3 {
                        power[k] += f64::from(v.radiance[i][k] * c);
                    }
                }
                let got = sh::eval(&v.sh_area[node], d);
                assert!((f64::from(got) - area).abs() <= 1e-4 * area.abs().max(1e-3), "node {node}: {got} vs {area}");
                let p = sh::eval_rgb(&v.sh_power[node], d);
                for k in 0..3 {
                    assert!((f64::from(p[k]) - power[k]).abs() <= 1e-4 * power[k].abs().max(1e-3));
                }
            }
        }
    }

    #[test]
    fn tiny_clouds_and_degenerate_ones() {
        for n in [0usize, 1, 2] {
            let (s, l) = cloud(n, 3, random_sphere);
            let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
            validate(&t.view()).unwrap();
            assert_eq!(t.view().node_count(), usize::from(n > 0));
        }
        // Every surfel at one point: split by index at the depth limit, leaves of 8.
        let (s, l) = cloud(1000, 4, |_| (Vec3::new(1.0, 2.0, 3.0), Vec3::Y));
        let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let v = t.view();
        validate(&v).unwrap();
        assert!((0..v.node_count()).filter(|&i| v.is_leaf(i)).all(|i| v.range[i][1] <= 8));
        assert!(v.depths().iter().max().copied().unwrap_or(0) <= 5);
        // All coplanar.
        let (s, l) = cloud(5000, 5, |r| (Vec3::new(r.next_f32(), 0.0, r.next_f32()), Vec3::Y));
        let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        validate(&t.view()).unwrap();
        assert!(t.view().cone_cos.iter().all(|&c| c > 0.9999), "coplanar cones are tight");
        assert!((0..t.view().node_count()).all(|i| (t.view().axis(i) - Vec3::Y).length() < 1e-5));
    }

    #[test]
    fn extreme_scales_and_offsets_build_valid_trees() {
        for (scale, offset) in [(1e-4f32, 0.0f32), (1e4, 0.0), (1.0, 1e5)] {
            let (mut s, l) = cloud(4000, 6, random_sphere);
            for (p, r) in s.position.iter_mut().zip(s.radius.iter_mut()) {
                *p = *p * scale + Vec3::splat(offset);
                *r *= scale;
            }
            let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
            validate(&t.view()).unwrap_or_else(|e| panic!("scale {scale} offset {offset}: {e}"));
            assert!((0..t.view().node_count()).filter(|&i| t.view().is_leaf(i)).all(|i| t.view().range[i][1] <= 8));
        }
    }

    #[test]
    fn same_tree_on_one_thread() {
        let (s, l) = cloud(200_000, 7, random_sphere);
        let a = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let b = pool.install(|| build(s.view(), &l, None, None, &TreeParams::default(), &Silent));
        assert!(a == b);
    }

    #[test]
    fn emitters_are_kept_apart() {
        let (s, l) = cloud(500, 8, random_sphere);
        let mut e = vec![Rgb::ZERO; 500];
        e[17] = Rgb::splat(10.0);
        let t = build(s.view(), &l, Some(&e), None, &TreeParams::default(), &Silent);
        let v = t.view();
        validate(&v).unwrap();
        assert!(v.emit_node.contains(&0) && !v.emit_node.is_empty());
        let leaf = (0..v.node_count()).find(|&i| {
            v.is_leaf(i) && (v.range[i][0]..v.range[i][0] + v.range[i][1]).any(|k| v.original[k as usize] == 17)
        });
        assert!(v.emit_node.contains(&(leaf.unwrap() as u32)));
        assert!(v.sh_emit[0][0] > 0.0);
    }

    #[test]
    fn corrupt_trees_fail_validation() {
        let (s, l) = cloud(2000, 9, random_sphere);
        let t = build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let mut bad = t.clone();
        bad.nodes.radius[0] *= 0.5;
        assert!(validate(&bad.view()).is_err());
        let mut bad = t.clone();
        bad.nodes.size[1] += 1;
        assert!(validate(&bad.view()).is_err());
        let mut bad = t.clone();
        let last = bad.nodes.area.len() - 1;
        bad.nodes.area[last] *= 2.0;
        assert!(validate(&bad.view()).is_err());
    }
}
