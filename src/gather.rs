//! Point-based gathering of indirect light at one receiver (Christensen 2008 §4).
//!
//! The tree is walked nearest first (a stack onto which each node's children go far to
//! near, by the distance to their bounding spheres), so that what is near is mostly in
//! the microbuffer before what it hides arrives. For each node, in order:
//! 1. **Horizon**: a bounding sphere entirely below the receiver's tangent plane is
//!    skipped with its subtree.
//! 2. **Back faces**: with the cluster's normal cone (axis a, half-angle θc) and the
//!    sphere's angular radius β seen from the receiver, every surfel below faces away
//!    when the angle between a and the direction to the receiver exceeds π/2 + θc + β;
//!    the subtree is then skipped.
//! 3. **Clusters**: a node that subtends less than the maximal solid angle
//!    σ (sphere: πr²/d²) and does not contain the receiver is splatted as one item:
//!    projected area A(ω) and power P(ω) from its SH ([`crate::octree`]), radiance
//!    P/A, solid angle A/d², a square in the microbuffer. Flat clusters (normal cone
//!    within 5°) use the exact cosine law A·max(0, a·ω) and their mean radiance instead
//!    of the SH, whose 3-band error is largest exactly where walls meet.
//! 4. **Leaves** too large to be clusters splat their surfels one by one: back-facing
//!    disks are black but occlude, but for those whose plane passes within a radius of
//!    the receiver with their centre less than a radius over its horizon (a coplanar
//!    neighbour, the other face of a convex edge): culled. (Culling every back face
//!    whose plane passes that near let a lit room show through a thin wall seen from
//!    behind to the receivers at its foot: sheets facing each other, 0.107 % of the lit
//!    room's light per receiver, 0.094 % culling only these; Sponza unchanged,
//!    11.59–11.60 %.) A disk of solid angle πr²|cosθ|/d² above the near-field threshold
//!    (or closer than two radii) is rasterised exactly, ray–disk per texel; the others
//!    are squares of their solid angle (Christensen's "mid field").
//!
//! The microbuffer ([`crate::microbuffer`]) then gives the irradiance E and the open
//! fraction (ambient occlusion). Emission is not in the tree (emitters carry it apart),
//! so direct light, which gather traces itself, is never counted twice.

use crate::Rgb;
use crate::microbuffer::{Integral, Layout, Microbuffer, SplatSurface};
use crate::octree::TreeView;
use glam::Vec3;
use std::f32::consts::PI;

/// Clusters whose normals all lie within 5° of their mean are treated as flat.
const PLANAR_CONE_COS: f32 = 0.996_2;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GatherParams {
    /// Maximal solid angle σ (steradians) under which a node is splatted as a cluster.
    pub max_solid_angle: f32,
    /// Microbuffer resolution R (R×R texels over the hemisphere).
    pub resolution: usize,
    /// Disks subtending more than this (steradians) are rasterised exactly.
    pub near_field: f32,
}

impl Default for GatherParams {
    fn default() -> Self {
        // From the error/time sweep on the Cornell box (README): σ = 0.1 costs 2.5× less
        // than 0.03 for +0.1 point of mean relative error; R = 16 beats 8 and 12.
        GatherParams { max_solid_angle: 0.1, resolution: 16, near_field: 0.05 }
    }
}

/// Work counters of one or many gathers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GatherStats {
    pub receivers: u64,
    pub nodes_visited: u64,
    pub max_nodes_visited: u64,
    pub cluster_splats: u64,
    pub disk_splats: u64,
    pub exact_disks: u64,
}

impl GatherStats {
    pub fn add(&mut self, o: &GatherStats) {
        self.receivers += o.receivers;
        self.nodes_visited += o.nodes_visited;
        self.max_nodes_visited = self.max_nodes_visited.max(o.max_nodes_visited);
        self.cluster_splats += o.cluster_splats;
        self.disk_splats += o.disk_splats;
        self.exact_disks += o.exact_disks;
    }

    pub fn splats(&self) -> u64 {
        self.cluster_splats + self.disk_splats + self.exact_disks
    }
}

/// What a visit of one node reads, in one cache line.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub(crate) struct NodeRecord {
    pub center: Vec3,
    pub radius: f32,
    /// Unit mean normal (the cone's axis).
    pub axis: Vec3,
    pub cone_cos: f32,
    /// Area-weighted mean radiance, used when the cluster is flat.
    pub mean_radiance: Rgb,
    pub area: f32,
    /// Number of children, side by side from `first`; 0 for a leaf.
    pub children: u32,
    /// First child (internal node) or first surfel (leaf).
    pub first: u32,
    /// Surfels of a leaf; 0 for an internal node.
    pub count: u32,
}

const _: () = assert!(std::mem::size_of::<NodeRecord>() == 64);

impl NodeRecord {
    #[inline]
    pub fn is_leaf(&self) -> bool {
        self.children == 0
    }
}

/// Band weights applied to a node's SH before evaluation: f(ω) − f(−ω)/16 rather than
/// f(ω), i.e. bands 0 and 2 times 15/16 and band 1 times 17/16 (f(−ω) flips band 1).
///
/// The 3-band projection of one disk's clamped cosine is A·(0.09375 + 0.5c + 0.46875c²),
/// c = n·ω, which seen from straight behind (c = −1) is not 0 but 0.0625·A: a cluster
/// holding both faces of a thin wall, or a slab lit on top, shows a sixteenth of its
/// lit face's power to the dark side, and beside a sunlit face that is most of the light
/// in the shade. Subtracting a sixteenth of the antipodal value makes the lobe
/// A·(0.0879 + 0.53125c + 0.4395c²): exactly −0.004·A behind (clamped to 0), 1.059·A in
/// front (1.0625 before), 0.088·A at grazing (0.094), and at every c within 0.073·A of
/// max(0, c), as close as the projection or closer except between c = −0.8 and −0.35,
/// where both ring below zero. It is linear, so sums of surfels keep it.
const BACK_LOBE_CANCEL: [f32; 9] = {
    let (even, odd) = (15.0 / 16.0, 17.0 / 16.0);
    [even, odd, odd, odd, even, even, even, even, even]
};

/// A node's spherical harmonics (projected area, then reflected power R, G, B), beside
/// its record in gather order, with [`BACK_LOBE_CANCEL`] applied.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub(crate) struct NodeSh {
    area: [f32; 9],
    power: [f32; 27],
}

/// One surfel as a splat reads it.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
pub(crate) struct SurfelRecord {
    position: Vec3,
    radius: f32,
    normal: Vec3,
    radiance: Rgb,
}

/// The tree arranged for gathering (built once per render): per node and per surfel the
/// fields a visit reads, side by side, and the normalised cone axes. Nodes are in
/// sibling blocks (a node's children are consecutive records, the blocks in depth-first
/// order), so that sorting a node's children reads one run of memory rather than one
/// cache line per child scattered over its subtree.
pub struct GatherTree<'a> {
    view: TreeView<'a>,
    pub(crate) nodes: Vec<NodeRecord>,
    sh: Vec<NodeSh>,
    surfels: Vec<SurfelRecord>,
}

/// Tree (preorder) indices in sibling-block order: the root, then each node's children
/// as one block, blocks placed depth first. Returns the order and each gather index's
/// first child there.
fn sibling_blocks(view: &TreeView<'_>) -> (Vec<u32>, Vec<u32>) {
    let n = view.node_count();
    let mut order = Vec::with_capacity(n);
    let mut first_child = vec![0u32; n];
    if n == 0 {
        return (order, first_child);
    }
    order.push(0u32);
    // Gather indices whose children are still to be placed, last placed first.
    let mut pending = vec![0u32];
    while let Some(g) = pending.pop() {
        let i = order[g as usize] as usize;
        if view.is_leaf(i) {
            continue;
        }
        let block = order.len() as u32;
        first_child[g as usize] = block;
        order.extend(view.children(i).map(|c| c as u32));
        // Depth first, first child first: push the block's members in reverse.
        pending.extend((block..order.len() as u32).rev());
    }
    (order, first_child)
}

impl<'a> GatherTree<'a> {
    pub fn new(view: &TreeView<'a>) -> Self {
        use rayon::prelude::*;
        let (order, first_child) = sibling_blocks(view);
        let nodes = (0..order.len())
            .into_par_iter()
            .map(|g| {
                let i = order[g] as usize;
                let (pa, pp) = (view.sh_area[i][0], &view.sh_power[i]);
                let leaf = view.is_leaf(i);
                NodeRecord {
                    center: view.center[i],
                    radius: view.radius[i],
                    axis: view.axis(i),
                    cone_cos: view.cone_cos[i],
                    mean_radiance: Rgb::new(pp[0], pp[9], pp[18]) / pa.max(f32::MIN_POSITIVE),
                    area: view.area[i],
                    children: if leaf { 0 } else { view.children(i).count() as u32 },
                    first: if leaf { view.range[i][0] } else { first_child[g] },
                    count: if leaf { view.range[i][1] } else { 0 },
                }
            })
            .collect();
        let sh = order
            .par_iter()
            .map(|&i| {
                let (area, power) = (&view.sh_area[i as usize], &view.sh_power[i as usize]);
                NodeSh {
                    area: std::array::from_fn(|k| area[k] * BACK_LOBE_CANCEL[k]),
                    power: std::array::from_fn(|k| power[k] * BACK_LOBE_CANCEL[k % 9]),
                }
            })
            .collect();
        let surfels = (0..view.position.len())
            .into_par_iter()
            .map(|s| SurfelRecord {
                position: view.position[s],
                radius: view.surfel_radius.get(s),
                normal: view.normal[s],
                radiance: view.radiance[s],
            })
            .collect();
        GatherTree { view: *view, nodes, sh, surfels }
    }

    /// Projected area of gather node `g` seen from `d` and from `−d` (the area its
    /// surfels turn away from a viewer at `d`: Y_lm(−d) = (−1)^l Y_lm(d), so band 1
    /// changes sign), and the projected power toward `d`; all clamped at zero.
    #[inline]
    pub(crate) fn projected_area_both_power(&self, g: usize, d: Vec3) -> (f32, f32, Rgb) {
        let y = crate::sh::basis(d);
        let dot = |c: &[f32]| c.iter().zip(y.iter()).map(|(a, b)| a * b).sum::<f32>();
        let NodeSh { area, power } = &self.sh[g];
        let odd: f32 = (1..4).map(|k| area[k] * y[k]).sum();
        let all = dot(area);
        (
            all.max(0.0),
            (all - 2.0 * odd).max(0.0),
            Rgb::new(dot(&power[0..9]), dot(&power[9..18]), dot(&power[18..27])).max(Rgb::ZERO),
        )
    }

    pub fn view(&self) -> &TreeView<'a> {
        &self.view
    }

    #[inline]
    pub(crate) fn surfel(&self, s: usize) -> &SurfelRecord {
        &self.surfels[s]
    }

    #[inline]
    pub(crate) fn surfel_position(&self, s: usize) -> Vec3 {
        self.surfels[s].position
    }
}

/// Gathers the indirect light arriving at `position` with unit `normal` into `mb`
/// (which must have `layout`'s resolution) and integrates it.
pub fn gather(
    tree: &GatherTree<'_>,
    layout: &Layout,
    mb: &mut Microbuffer,
    position: Vec3,
    normal: Vec3,
    params: &GatherParams,
    stats: &mut GatherStats,
) -> Integral {
    mb.reset(position, normal);
    traverse(tree, layout, mb, &[0], params, stats);
    mb.integrate(layout)
}

/// Splats the subtrees under `roots` (visited in that order) into `mb`, as seen from its
/// receiver (`mb`'s origin and normal); counts one receiver in `stats`.
pub fn traverse(
    tree: &GatherTree<'_>,
    layout: &Layout,
    mb: &mut Microbuffer,
    roots: &[u32],
    params: &GatherParams,
    stats: &mut GatherStats,
) {
    let (position, normal) = (mb.origin(), mb.normal());
    let nodes = &tree.nodes;
    stats.receivers += 1;
    if nodes.is_empty() {
        return;
    }
    let sigma_over_pi = params.max_solid_angle / PI;
    let mut visited = 0u64;
    // Nearest first: a stack where each node's children go on far to near.
    let mut stack = std::mem::take(&mut mb.stack);
    stack.clear();
    stack.extend(roots.iter().rev());
    let mut children: [(f32, u32); 8] = [(0.0, 0); 8];
    while let Some(node) = stack.pop() {
        let i = node as usize;
        let n_i = &nodes[i];
        visited += 1;
        let v = n_i.center - position;
        let r = n_i.radius;
        if v.dot(normal) < -r {
            continue;
        }
        let d2 = v.length_squared();
        // A node turned away is not culled: its surfels are black but opaque.
        if d2 > r * r && r * r < sigma_over_pi * d2 {
            splat_cluster(tree, layout, mb, i, v, d2, stats);
            continue;
        }
        if n_i.is_leaf() {
            for s in n_i.first as usize..(n_i.first + n_i.count) as usize {
                splat_surfel(&tree.surfels[s], layout, mb, position, params, stats);
            }
            continue;
        }
        push_children(nodes, i, position, &mut children, &mut stack);
    }
    mb.stack = stack;
    stats.nodes_visited += visited;
    stats.max_nodes_visited = stats.max_nodes_visited.max(visited);
}

/// Pushes node `i`'s children far to near from `from` (by squared centre distance;
/// insertion sort of at most 8), so that the nearest is popped first.
#[inline]
pub(crate) fn push_children(
    nodes: &[NodeRecord],
    i: usize,
    from: Vec3,
    children: &mut [(f32, u32); 8],
    stack: &mut Vec<u32>,
) {
    let (first, count) = (nodes[i].first as usize, (nodes[i].children as usize).min(children.len()));
    for (n, c) in (first..first + count).enumerate() {
        let key = (nodes[c].center - from).length_squared();
        let mut k = n;
        while k > 0 && children[k - 1].0 < key {
            children[k] = children[k - 1];
            k -= 1;
        }
        children[k] = (key, c as u32);
    }
    stack.extend(children[..count].iter().map(|c| c.1));
}

#[inline]
pub(crate) fn splat_cluster(
    tree: &GatherTree<'_>,
    layout: &Layout,
    mb: &mut Microbuffer,
    i: usize,
    v: Vec3,
    d2: f32,
    stats: &mut GatherStats,
) {
    let n = &tree.nodes[i];
    let inv_d = 1.0 / d2.sqrt();
    let local = mb.to_local(v) * inv_d;
    if local.z <= 0.0 {
        return;
    }
    let toward_receiver = -v * inv_d;
    let c = n.axis.dot(toward_receiver);
    // Surfels turned away are one-sided: black, but still opaque (what the path tracer
    // sees), so a cluster occludes by the larger of its front and back projected areas
    // (equal for a closed solid, one of them for a sheet) and shines with its front power.
    let (area, radiance) = if n.cone_cos >= PLANAR_CONE_COS {
        // A flat cluster: the cosine law is exact, where 3-band SH would add up to
        // 0.094·A at grazing (a wall seen along its length from a corner) and lose
        // 0.04·A at 58°. Its radiance is the area-weighted mean.
        if c == 0.0 {
            return;
        }
        (n.area * c.abs(), if c > 0.0 { n.mean_radiance } else { Rgb::ZERO })
    } else {
        let (front, back, power) = tree.projected_area_both_power(i, toward_receiver);
        let area = front.max(back);
        if area <= 0.0 {
            return;
        }
        (area, power / area)
    };
    let omega = area * inv_d * inv_d;
    let d = d2 * inv_d;
    // How far the cluster's neighbours may lie off its plane: its spread of normals.
    let spread = (1.0 - n.cone_cos * n.cone_cos).max(0.0).sqrt();
    let surface = SplatSurface { point: v, normal: n.axis, tolerance: n.radius * (spread + 0.1), disk_radius: 0.0 };
    mb.splat_square(layout, local, d, omega, radiance, &surface);
    stats.cluster_splats += 1;
}

#[inline]
pub(crate) fn splat_surfel(
    s: &SurfelRecord,
    layout: &Layout,
    mb: &mut Microbuffer,
    receiver: Vec3,
    params: &GatherParams,
    stats: &mut GatherStats,
) {
    let v = s.position - receiver;
    // One-sided disks: seen from behind they are black, but they still occlude.
    let signed = -s.normal.dot(v);
    if signed == 0.0 {
        return;
    }
    let facing = signed.abs();
    let radiance = if signed > 0.0 { s.radiance } else { Rgb::ZERO };
    let r = s.radius;
    let d2 = v.length_squared();
    // A back face whose plane passes within one radius of the receiver is its own
    // surface (a coplanar neighbour, up to rounding) or the other face of a convex edge
    // it sits at, whose disk pokes past the edge into the receiver's hemisphere where the
    // real surface is not: it must not occlude. Unless its centre stands a radius or
    // more over the receiver's horizon: then the receiver is at its foot (a thin wall
    // seen from behind, standing on the floor the receiver is on), and it does occlude.
    // (In a cluster's shared far field, the horizon is that of the buffer's half.)
    if signed < 0.0 && facing < r && v.dot(mb.normal()) < r {
        return;
    }
    let inv_d = 1.0 / d2.sqrt();
    let cos = facing * inv_d;
    let solid_angle = PI * r * r * cos / d2;
    // Exact rasterisation is for disks spanning several texels (near field).
    if (solid_angle > params.near_field || d2 < 4.0 * r * r) && solid_angle > 4.0 * layout.texel_solid_angle {
        mb.splat_disk_exact(layout, s.position, s.normal, r, radiance);
        stats.exact_disks += 1;
        return;
    }
    let local = mb.to_local(v) * inv_d;
    if local.z <= 0.0 {
        return;
    }
    let d = d2 * inv_d;
    let surface = SplatSurface { point: v, normal: s.normal, tolerance: 0.5 * r, disk_radius: r };
    mb.splat_square(layout, local, d, solid_angle, radiance, &surface);
    stats.disk_splats += 1;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::{self, TreeParams};
    use crate::progress::Silent;
    use crate::surfelize::SurfelColumns;
    use glam::Vec2;

    /// A surfel cloud on a disk or square (jittered grid, equal-area disks), facing `n`.
    #[allow(clippy::too_many_arguments)]
    fn plane_cloud(
        centre: Vec3,
        u: Vec3,
        v: Vec3,
        extent: f32,
        spacing: f32,
        round: bool,
        radiance: Rgb,
        cloud: &mut (SurfelColumns, Vec<Rgb>),
    ) {
        let n = u.cross(v).normalize();
        let steps = (2.0 * extent / spacing).round() as i32;
        let radius = spacing / PI.sqrt();
        let mut rng = crate::rng::Pcg32::new(7, 7);
        for j in 0..steps {
            for i in 0..steps {
                let a = -extent + (i as f32 + 0.25 + 0.5 * rng.next_f32()) * spacing;
                let b = -extent + (j as f32 + 0.25 + 0.5 * rng.next_f32()) * spacing;
                if round && Vec2::new(a, b).length() > extent {
                    continue;
                }
                let s = &mut cloud.0;
                s.position.push(centre + a * u + b * v);
                s.normal.push(n);
                s.radius.push(radius);
                s.material.push(0);
                s.reflectance.push(Rgb::splat(0.5));
                s.triangle.push(0);
                cloud.1.push(radiance);
            }
        }
    }

    fn receiver_irradiance(
        cloud: &(SurfelColumns, Vec<Rgb>),
        p: Vec3,
        n: Vec3,
        params: &GatherParams,
    ) -> (Integral, GatherStats) {
        let tree = octree::build(cloud.0.view(), &cloud.1, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let layout = Layout::new(params.resolution);
        let mut mb = Microbuffer::new(params.resolution);
        let mut stats = GatherStats::default();
        let i = gather(&GatherTree::new(&view), &layout, &mut mb, p, n, params, &mut stats);
        (i, stats)
    }

    #[test]
    fn receiver_in_front_of_a_large_emitting_disk() {
        // A disk of radius 1 with radiance L at height h: E = πL·a²/(a² + h²).
        let mut cloud = (SurfelColumns::default(), Vec::new());
        let h = 0.6f32;
        plane_cloud(Vec3::new(0.0, 0.0, h), Vec3::X, -Vec3::Y, 1.0, 0.01, true, Rgb::splat(2.0), &mut cloud);
        let params = GatherParams { resolution: 32, ..Default::default() };
        let (i, stats) = receiver_irradiance(&cloud, Vec3::ZERO, Vec3::Z, &params);
        let exact = PI * 2.0 / (1.0 + h * h);
        assert!((i.irradiance.x - exact).abs() < 0.02 * exact, "{} vs {exact}", i.irradiance.x);
        assert!(stats.cluster_splats > 0, "the far part is clustered");
        // Open fraction: the disk covers a²/(a² + h²) of the cosine-weighted hemisphere.
        assert!((i.ambient - (1.0 - 1.0 / (1.0 + h * h))).abs() < 0.02, "{}", i.ambient);
    }

    #[test]
    fn floor_under_a_uniform_ceiling() {
        // A 20 x 20 ceiling with radiance L at height 1 over the receiver: E = πL·F with
        // F the parallel-square form factor (0.9373 for half-width 10 at height 1).
        let mut cloud = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::new(0.0, 1.0, 0.0), Vec3::X, Vec3::Z, 10.0, 0.05, false, Rgb::ONE, &mut cloud);
        let params = GatherParams { resolution: 32, ..Default::default() };
        let (i, _) = receiver_irradiance(&cloud, Vec3::ZERO, Vec3::Y, &params);
        let x = 10.0f64;
        let corner = x / (1.0 + x * x).sqrt() * (x / (1.0 + x * x).sqrt()).atan();
        let exact = (4.0 * corner) as f32;
        // Clusters seen at grazing carry the 3-band SH error (see `sh`): about 2 % here,
        // where the ceiling reaches within 6° of the horizon.
        assert!((i.irradiance.x - exact).abs() < 0.03 * exact, "{} vs {exact}", i.irradiance.x);
    }

    #[test]
    fn a_sheet_lit_on_one_face_shows_no_light_on_the_other() {
        // Two faces of a thin sheet a spacing apart: one of radiance 1 facing −x, one of
        // radiance 0 facing +x. Seen as clusters (σ large), the lit face's light must not
        // come through: 3-band SH alone shows a sixteenth of it behind (BACK_LOBE_CANCEL).
        let mut cloud = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::new(-0.005, 0.0, 0.0), Vec3::Z, Vec3::Y, 1.0, 0.02, false, Rgb::ONE, &mut cloud);
        plane_cloud(Vec3::new(0.005, 0.0, 0.0), Vec3::Y, Vec3::Z, 1.0, 0.02, false, Rgb::ZERO, &mut cloud);
        let params = GatherParams { max_solid_angle: 1.0, ..Default::default() };
        let (lit, lit_stats) = receiver_irradiance(&cloud, Vec3::new(-4.0, 0.0, 0.0), Vec3::X, &params);
        let (dark, dark_stats) = receiver_irradiance(&cloud, Vec3::new(4.0, 0.0, 0.0), -Vec3::X, &params);
        assert!(lit_stats.cluster_splats > 0 && dark_stats.cluster_splats > 0, "clusters were splatted");
        let leak = dark.irradiance.x / lit.irradiance.x;
        assert!(lit.irradiance.x > 0.1, "the lit side is lit: {}", lit.irradiance.x);
        assert!(leak < 0.005, "{leak:.4} of the lit face shows through");
    }

    #[test]
    fn ambient_occlusion_at_the_bottom_of_a_hemispherical_cavity() {
        // A bowl of radius 1 (the lower hemisphere, normals inward) with the receiver at
        // its lowest point: the opening, a disk of radius 1 at distance 1, is the open
        // cosine-weighted fraction: a²/(a² + h²) = 1/2.
        let mut s = SurfelColumns::default();
        let mut l = Vec::new();
        let n = 40_000;
        let golden = PI * (3.0 - 5f32.sqrt());
        let radius = (2.0 * PI / n as f32 / PI).sqrt();
        for k in 0..n {
            let z = -(k as f32 + 0.5) / n as f32;
            let rr = (1.0 - z * z).sqrt();
            let p = Vec3::new(rr * (golden * k as f32).cos(), rr * (golden * k as f32).sin(), z);
            s.position.push(p + Vec3::Z);
            s.normal.push(-p);
            s.radius.push(radius);
            s.material.push(0);
            s.reflectance.push(Rgb::ONE);
            s.triangle.push(0);
            l.push(Rgb::ZERO);
        }
        let params = GatherParams { resolution: 32, ..Default::default() };
        let (i, _) = receiver_irradiance(&(s, l), Vec3::new(0.0, 0.0, 0.0), Vec3::Z, &params);
        assert!((i.ambient - 0.5).abs() < 0.03, "open fraction {}", i.ambient);
    }

    #[test]
    fn error_falls_as_sigma_shrinks_and_resolution_grows() {
        // A curved emitter (a spherical cap of radiance 1, not flat, so clusters need
        // their SH) half hidden behind a black square occluder, seen by a tilted
        // receiver. Reference: the emitter's surfels summed one by one (a·cosθ_s·cosθ_r/d²),
        // each kept when the ray to its centre misses the occluder: what gather converges to.
        let mut s = SurfelColumns::default();
        let mut l = Vec::new();
        let (centre, radius, spacing) = (Vec3::new(0.0, 0.0, 2.0), 1.0f32, 0.012f32);
        // A cap of height 1.2 R has area 2πR·1.2R; one surfel of area spacing² each.
        let count = (2.0 * PI * radius * radius * 1.2 / (spacing * spacing)) as usize;
        let golden = PI * (3.0 - 5f32.sqrt());
        for k in 0..count {
            // Cap of the sphere facing the receiver (normals inward, toward it): z below 0.4 of the radius.
            let z = -1.0 + 1.2 * (k as f32 + 0.5) / count as f32;
            let rr = (1.0 - z * z).sqrt();
            let dir = Vec3::new(rr * (golden * k as f32).cos(), rr * (golden * k as f32).sin(), z);
            s.position.push(centre + radius * dir);
            s.normal.push(dir);
            s.radius.push(spacing / PI.sqrt());
            s.material.push(0);
            s.reflectance.push(Rgb::ONE);
            s.triangle.push(0);
            l.push(Rgb::ONE);
        }
        let emitter = s.len();
        let mut cloud = (s, l);
        // The occluder: z = 0.8, x in [0, 0.6], y in [-0.6, 0.6], facing the receiver.
        plane_cloud(Vec3::new(0.3, 0.0, 0.8), Vec3::X, -Vec3::Y, 0.3, 0.01, false, Rgb::ZERO, &mut cloud);
        // Receivers across the floor, tilted this way and that: the mean error over them
        // is what falls (one receiver's error can cancel by chance at some setting).
        let receivers: Vec<(Vec3, Vec3)> = (0..8)
            .map(|k| {
                let a = k as f32 * 0.785;
                let p = Vec3::new(0.4 * a.cos(), 0.4 * a.sin(), 0.0);
                (p, Vec3::new(0.3 * (2.0 * a).sin(), 0.3 * (3.0 * a).cos(), 1.0).normalize())
            })
            .collect();
        let hidden = |p: Vec3, q: Vec3| {
            let t = (0.8 - p.z) / (q.z - p.z);
            let h = p + (q - p) * t;
            t < 1.0 && (0.0..=0.6).contains(&h.x) && h.y.abs() <= 0.3
        };
        let exact: Vec<f32> = receivers
            .iter()
            .map(|&(p, n)| {
                (0..emitter)
                    .map(|i| {
                        let (q, ns) = (cloud.0.position[i], cloud.0.normal[i]);
                        let v = q - p;
                        let d2 = v.length_squared();
                        let (cr, cs) = (n.dot(v) / d2.sqrt(), -ns.dot(v) / d2.sqrt());
                        if cr <= 0.0 || cs <= 0.0 || hidden(p, q) {
                            0.0
                        } else {
                            PI * cloud.0.radius[i].powi(2) * cr * cs / d2
                        }
                    })
                    .sum()
            })
            .collect();
        let tree = octree::build(cloud.0.view(), &cloud.1, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gather_tree = GatherTree::new(&view);
        let error = |sigma: f32, res: usize| {
            let params = GatherParams { max_solid_angle: sigma, resolution: res, near_field: 0.05 };
            let (layout, mut mb) = (Layout::new(res), Microbuffer::new(res));
            let total: f32 = receivers
                .iter()
                .zip(&exact)
                .map(|(&(p, n), &e)| {
                    let got = gather(&gather_tree, &layout, &mut mb, p, n, &params, &mut GatherStats::default());
                    (got.irradiance.x - e).abs() / e
                })
                .sum();
            total / receivers.len() as f32
        };
        let by_sigma: Vec<f32> = [0.4f32, 0.1, 0.05, 0.025].iter().map(|&s| error(s, 64)).collect();
        let by_res: Vec<f32> = [4usize, 8, 16, 64].iter().map(|&r| error(0.025, r)).collect();
        for w in by_sigma.windows(2) {
            assert!(w[1] < w[0], "error by max solid angle {by_sigma:?}");
        }
        for w in by_res.windows(2) {
            assert!(w[1] < w[0], "error by resolution {by_res:?}");
        }
        // Measured 1.4 % at the finest setting (1.3 % before the microbuffer closed the gaps
        // inside a surface's outline: closed, the occluder's hide a little more of the cap
        // than this reference's ray to each surfel's centre does).
        assert!(by_sigma[3] < 0.015 && by_res[3] < 0.015, "{by_sigma:?} {by_res:?}");
    }

    #[test]
    fn sibling_blocks_hold_every_node_once_with_its_children_side_by_side() {
        let mut cloud = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::ZERO, Vec3::X, Vec3::Y, 1.0, 0.02, false, Rgb::ONE, &mut cloud);
        plane_cloud(Vec3::Z, Vec3::Y, Vec3::Z, 0.5, 0.03, true, Rgb::ONE, &mut cloud);
        let tree = octree::build(cloud.0.view(), &cloud.1, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let (order, first_child) = sibling_blocks(&view);
        let mut seen = vec![false; view.node_count()];
        for &i in &order {
            assert!(!std::mem::replace(&mut seen[i as usize], true), "node {i} twice");
        }
        assert!(seen.iter().all(|&s| s), "every node placed");
        let gt = GatherTree::new(&view);
        let mut leaves = 0;
        for (g, &i) in order.iter().enumerate() {
            let (i, rec) = (i as usize, &gt.nodes[g]);
            assert_eq!(rec.center, view.center[i]);
            if view.is_leaf(i) {
                assert!(rec.is_leaf());
                assert_eq!([rec.first, rec.count], view.range[i]);
                leaves += rec.count;
            } else {
                let kids: Vec<u32> = view.children(i).map(|c| c as u32).collect();
                let block = first_child[g] as usize;
                assert_eq!(rec.first as usize, block);
                assert_eq!(&order[block..block + kids.len()], &kids[..], "children of {i}");
            }
        }
        assert_eq!(leaves as usize, view.position.len());
    }

    #[test]
    fn a_wall_turned_away_hides_what_lies_beyond_it_from_a_receiver_at_its_foot() {
        // A receiver on the floor 1 cm from a wall seen from behind (one surfel radius is
        // 2.8 cm), and a lit wall beyond it. The near wall's plane passes within a radius
        // of the receiver, as a coplanar neighbour's or a convex edge's does; but most of
        // it stands over the receiver's horizon, and hides the lit wall.
        let mut lit = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::new(-0.5, 0.0, 0.5), Vec3::Y, Vec3::Z, 0.5, 0.05, false, Rgb::ONE, &mut lit);
        let params = GatherParams::default();
        let (open, _) = receiver_irradiance(&lit, Vec3::ZERO, Vec3::Z, &params);
        let mut walled = lit.clone();
        plane_cloud(Vec3::new(-0.01, 0.0, 0.5), Vec3::Z, Vec3::Y, 0.5, 0.05, false, Rgb::ONE, &mut walled);
        let (hidden, _) = receiver_irradiance(&walled, Vec3::ZERO, Vec3::Z, &params);
        let mut facing = lit.clone();
        plane_cloud(Vec3::new(-0.01, 0.0, 0.5), Vec3::Y, Vec3::Z, 0.5, 0.05, false, Rgb::ZERO, &mut facing);
        let (hidden_by_front, _) = receiver_irradiance(&facing, Vec3::ZERO, Vec3::Z, &params);
        assert!(open.irradiance.x > 0.1, "the lit wall is seen: {}", open.irradiance.x);
        // Measured: 0.39 of the open irradiance comes through, through the strip less
        // than a radius over the horizon, still culled (all of it, when every disk was
        // culled as a coplanar neighbour's). Culling only what stands less than a tenth
        // of a radius over it let 0.18 through here, but Sponza's atrium lost 1.5 % of its
        // light (audit 0.906 against 0.920). The same wall facing the receiver: 0.036.
        let (e, e_front) = (hidden.irradiance.x / open.irradiance.x, hidden_by_front.irradiance.x / open.irradiance.x);
        assert!(e < 0.5 && e_front < 0.05, "through the wall turned away {e}, facing {e_front}");
    }

    #[test]
    fn back_facing_light_is_black_but_occludes_and_below_horizon_is_culled() {
        // A disk facing away from the receiver adds no light, but it is opaque: the open
        // cosine-weighted fraction is 1 − sin²θ of its cone, 1 − 1/(1 + 0.6²) for radius 1
        // at height 0.6 (what the path tracer sees of a one-sided sheet from behind).
        let mut away = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::new(0.0, 0.0, 0.6), Vec3::X, Vec3::Y, 1.0, 0.02, true, Rgb::ONE, &mut away);
        let (i, _) = receiver_irradiance(&away, Vec3::ZERO, Vec3::Z, &GatherParams::default());
        assert_eq!(i.irradiance, Rgb::ZERO);
        let open = 1.0 - 1.0 / (1.0 + 0.36);
        assert!((i.ambient - open).abs() < 0.02, "ambient {} vs {open}", i.ambient);
        let mut below = (SurfelColumns::default(), Vec::new());
        plane_cloud(Vec3::new(0.0, 0.0, -0.6), Vec3::X, -Vec3::Y, 1.0, 0.02, true, Rgb::ONE, &mut below);
        let (i, stats) = receiver_irradiance(&below, Vec3::ZERO, Vec3::Z, &GatherParams::default());
        assert_eq!(i.irradiance, Rgb::ZERO);
        assert!(stats.nodes_visited < 50, "the tree is culled near its root: {}", stats.nodes_visited);
    }
}
