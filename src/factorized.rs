//! Factorized gathering: receivers that see the scene alike share one traversal of the
//! tree and one microbuffer of their common far field (after Wang et al., "Factorized
//! Point Based Global Illumination", EGSR 2013, §4–5: receiver clusters, a shared cut,
//! per-receiver refinement of its near part).
//!
//! **Similarity.** Two receivers see the scene alike when their separation is small
//! against the distance of what they see, and their normals agree. The distance is
//! measured with one ray along each receiver's normal (`D`, capped at the scene's
//! size). [`cluster_receivers`] splits a set of receivers (one image tile's) at the
//! median of its widest position axis, or by normal when those spread more than
//! [`FactorParams::normal_cone_degrees`], until every cluster has at most
//! [`FactorParams::max_receivers`] members and a bounding radius ρ ≤ ε·min D, with ε
//! the user's parallax tolerance.
//!
//! **Cluster cut.** The tree is walked once per cluster from its centre c, against its
//! bounding sphere (radius ρ) and normal cone ([`cluster_cut`]). A node of centre p and
//! radius r at distance d = |p − c|:
//! - entirely below the horizon of every normal in the cone, or back-facing (its cone
//!   test with the radius grown by ρ) for every receiver: skipped;
//! - reaching into the cluster (d ≤ r + ρ): near for everyone, refined here (a leaf goes
//!   to the frontier, to be splatted per receiver);
//! - **parallax-safe** (ρ ≤ ε·(d − ρ): every receiver sees it within ε radians of the
//!   centre's direction): shared. Splatted once into the cluster's [`SphereBuffer`]
//!   (both hemispheres around c, split across the cluster's mean normal, so that a
//!   flat cluster's receivers import it texel for texel; a fixed world frame made
//!   every tilted receiver resample it, which cost the Cornell box 0.2 percentage
//!   points of error and flickered) as a cluster when it subtends less than the maximal
//!   solid angle σ from the nearest receiver (r² < σ/π·(d − ρ)²); else refined here, a
//!   leaf's surfels splatted one by one into the shared buffer;
//! - otherwise, near for every receiver (r² ≥ σ/π·(d + ρ)²): refined here;
//! - otherwise (far for some receivers, not others, and parallax-unsafe): put on the
//!   frontier as it is.
//!
//! **Per receiver** ([`gather_cluster`]): the receiver's microbuffer starts as the shared
//! far field resampled into its hemisphere ([`Microbuffer::import`]), then the frontier
//! nodes are traversed for it exactly as [`gather::traverse`] does, splatting on top with
//! the usual depth test, and the buffer is integrated with the receiver's cosine. The
//! price of sharing: the far field is seen from c, not from the receiver, so each far
//! splat's direction is off by up to ε radians and its solid angle by up to about 2ε
//! (the receiver is nearer or farther by up to ρ). The import corrects the solid angle
//! of what a texel only partly covers (outlines, small items) to first order, by
//! (t/(t − δ))² with t the texel's depth from c and δ the receiver's offset along the
//! direction; looking texels up where the receiver sees them instead (the direction
//! error) was tried and flickered more, texels jumping whole. ε is the one setting
//! that trades speed for error; `make report` sweeps it.

use crate::gather::{self, GatherParams, GatherStats, GatherTree};
use crate::microbuffer::{Integral, Layout, Microbuffer, SphereBuffer};
use glam::Vec3;
use std::f32::consts::PI;

/// Settings of factorized gathering.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorParams {
    /// ε: how far (radians) a far splat's direction may be from where a receiver of the
    /// cluster sees it; also the bound of cluster radius over viewing distance.
    pub parallax: f32,
    /// Largest cluster (internal; 32 amortises the cut without starving the threads).
    pub max_receivers: usize,
    /// Widest spread of normals within a cluster, in degrees (internal).
    pub normal_cone_degrees: f32,
}

impl Default for FactorParams {
    fn default() -> Self {
        // ε = 0.2 from a sweep on the Cornell box (512², σ 0.1, R 16, 4 spp, against a
        // 4096-spp reference): 3.3× faster than per-receiver gathering for +0.3
        // percentage points of mean relative error; 0.05 gave 2.0× for +0.2. Since the
        // shared far field is split across the cluster's normal: 4.1× (1 spp) for +0.09.
        FactorParams { parallax: 0.2, max_receivers: 32, normal_cone_degrees: 30.0 }
    }
}

/// Work counters of factorized gathering (on top of the per-receiver [`GatherStats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FactorStats {
    pub clusters: u64,
    /// Receivers gathered through clusters.
    pub receivers: u64,
    /// Nodes visited by the cluster cuts, and splatted into shared buffers.
    pub cut_nodes: u64,
    pub shared_splats: u64,
    /// Frontier nodes handed to the receivers (summed over clusters).
    pub frontier_nodes: u64,
}

impl FactorStats {
    pub fn add(&mut self, o: &FactorStats) {
        self.clusters += o.clusters;
        self.receivers += o.receivers;
        self.cut_nodes += o.cut_nodes;
        self.shared_splats += o.shared_splats;
        self.frontier_nodes += o.frontier_nodes;
    }
}

/// One receiver to gather for: position, unit normal, and the distance of what it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReceiverPoint {
    pub position: Vec3,
    pub normal: Vec3,
    pub view_distance: f32,
}

/// Bounds of a receiver cluster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterBounds {
    pub centre: Vec3,
    pub radius: f32,
    /// Unit mean normal and the cosine of the widest angle of a member's normal from it.
    pub axis: Vec3,
    pub cone_cos: f32,
}

impl ClusterBounds {
    pub fn of(receivers: &[ReceiverPoint], members: &[u32]) -> Self {
        let n = members.len().max(1) as f32;
        let centre = members.iter().map(|&m| receivers[m as usize].position).sum::<Vec3>() / n;
        let radius = members.iter().map(|&m| receivers[m as usize].position.distance(centre)).fold(0.0, f32::max);
        let sum: Vec3 = members.iter().map(|&m| receivers[m as usize].normal).sum();
        let mut axis = sum.normalize_or(Vec3::Z);
        let cone = |axis: Vec3| members.iter().map(|&m| receivers[m as usize].normal.dot(axis)).fold(1.0, f32::min);
        // A flat cluster takes its members' normal to the bit, so that the shared far
        // field's frame is theirs and importing it copies texel for texel.
        if let Some(&first) = members.first()
            && cone(axis) > 1.0 - 1e-6
        {
            axis = receivers[first as usize].normal;
        }
        let cone_cos = cone(axis);
        ClusterBounds { centre, radius, axis, cone_cos }
    }
}

/// Splits `receivers` into clusters of alike receivers (module doc); returns each
/// cluster's members. Deterministic: the order of `receivers` decides ties.
pub fn cluster_receivers(receivers: &[ReceiverPoint], params: &FactorParams) -> Vec<Vec<u32>> {
    let mut out = Vec::new();
    let mut all: Vec<u32> = (0..receivers.len() as u32).collect();
    let cone_cos = params.normal_cone_degrees.to_radians().cos();
    split(receivers, &mut all, params, cone_cos, &mut out);
    out
}

fn split(
    receivers: &[ReceiverPoint],
    members: &mut [u32],
    params: &FactorParams,
    cone_cos: f32,
    out: &mut Vec<Vec<u32>>,
) {
    if members.is_empty() {
        return;
    }
    let b = ClusterBounds::of(receivers, members);
    let nearest = members.iter().map(|&m| receivers[m as usize].view_distance).fold(f32::INFINITY, f32::min);
    let spread_ok = b.radius <= params.parallax * nearest;
    let normals_ok = b.cone_cos >= cone_cos;
    if members.len() == 1 || (members.len() <= params.max_receivers && spread_ok && normals_ok) {
        out.push(members.to_vec());
        return;
    }
    // The key to split on: normals when they disagree, else the widest position axis.
    let key: Box<dyn Fn(&ReceiverPoint) -> f32> = if !normals_ok {
        let widest = members
            .iter()
            .map(|&m| receivers[m as usize].normal)
            .min_by(|a, c| a.dot(b.axis).total_cmp(&c.dot(b.axis)))
            .unwrap_or(b.axis);
        let direction = (widest - b.axis * widest.dot(b.axis)).normalize_or(Vec3::X);
        Box::new(move |r: &ReceiverPoint| r.normal.dot(direction))
    } else {
        let (lo, hi) = members.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), &m| {
            let p = receivers[m as usize].position;
            (lo.min(p), hi.max(p))
        });
        let axis = (hi - lo).max_position();
        Box::new(move |r: &ReceiverPoint| r.position[axis])
    };
    let mid = members.len() / 2;
    members.select_nth_unstable_by(mid, |&a, &c| {
        key(&receivers[a as usize]).total_cmp(&key(&receivers[c as usize])).then(a.cmp(&c))
    });
    let (left, right) = members.split_at_mut(mid);
    split(receivers, left, params, cone_cos, out);
    split(receivers, right, params, cone_cos, out);
}

/// Walks the tree once for a cluster: splats what is far for all its receivers into
/// `shared` (reset here) and leaves in `frontier` the nodes each receiver must refine.
#[allow(clippy::too_many_arguments)]
pub fn cluster_cut(
    tree: &GatherTree<'_>,
    layout: &Layout,
    shared: &mut SphereBuffer,
    bounds: &ClusterBounds,
    params: &GatherParams,
    factor: &FactorParams,
    frontier: &mut Vec<u32>,
    stats: &mut FactorStats,
) {
    shared.reset(bounds.centre, bounds.axis);
    frontier.clear();
    let nodes = &tree.nodes;
    if nodes.is_empty() {
        return;
    }
    let (c, rho) = (bounds.centre, bounds.radius);
    let sigma_over_pi = params.max_solid_angle / PI;
    // |n − a| ≤ this for every member normal n: how far the horizon plane may tilt.
    let chord = (2.0 * (1.0 - bounds.cone_cos)).max(0.0).sqrt();
    let mut gather_stats = GatherStats::default();
    let mut stack = vec![0u32];
    let mut children: [(f32, u32); 8] = [(0.0, 0); 8];
    while let Some(node) = stack.pop() {
        let i = node as usize;
        let n_i = &nodes[i];
        stats.cut_nodes += 1;
        let v = n_i.center - c;
        let r = n_i.radius;
        let d2 = v.length_squared();
        let d = d2.sqrt();
        // Below every member's horizon: v·n < −(r + ρ) for all n in the cone.
        if v.dot(bounds.axis) + d * chord < -(r + rho) {
            continue;
        }
        if d <= r + rho {
            // Reaches into the cluster: near for everyone.
            if n_i.is_leaf() {
                frontier.push(node);
            } else {
                gather::push_children(nodes, i, c, &mut children, &mut stack);
            }
            continue;
        }
        let nearest = d - rho;
        if rho <= factor.parallax * nearest {
            // Every receiver sees it from (nearly) the centre's direction: shared, as one
            // cluster if small enough from the nearest receiver, else refined here.
            if r * r < sigma_over_pi * nearest * nearest {
                gather::splat_cluster(tree, layout, shared.half_for(v), i, v, d2, &mut gather_stats);
            } else if n_i.is_leaf() {
                for s in n_i.first..n_i.first + n_i.count {
                    let sv = tree.surfel_position(s as usize) - c;
                    gather::splat_surfel(
                        tree.surfel(s as usize),
                        layout,
                        shared.half_for(sv),
                        c,
                        params,
                        &mut gather_stats,
                    );
                }
            } else {
                gather::push_children(nodes, i, c, &mut children, &mut stack);
            }
            continue;
        }
        let farthest = d + rho;
        if r * r >= sigma_over_pi * farthest * farthest && !n_i.is_leaf() {
            gather::push_children(nodes, i, c, &mut children, &mut stack);
        } else {
            frontier.push(node);
        }
    }
    stats.shared_splats += gather_stats.splats();
    stats.frontier_nodes += frontier.len() as u64;
}

/// Gathers every member of one cluster: writes `out[k]` for `receivers[members[k]]`.
#[allow(clippy::too_many_arguments)]
pub fn gather_cluster(
    tree: &GatherTree<'_>,
    layout: &Layout,
    shared: &mut SphereBuffer,
    mb: &mut Microbuffer,
    frontier: &mut Vec<u32>,
    receivers: &[ReceiverPoint],
    members: &[u32],
    params: &GatherParams,
    factor: &FactorParams,
    stats: &mut GatherStats,
    factor_stats: &mut FactorStats,
    out: &mut Vec<Integral>,
) {
    out.clear();
    let bounds = ClusterBounds::of(receivers, members);
    cluster_cut(tree, layout, shared, &bounds, params, factor, frontier, factor_stats);
    factor_stats.clusters += 1;
    factor_stats.receivers += members.len() as u64;
    for &m in members {
        let r = &receivers[m as usize];
        mb.import(layout, shared, r.position, r.normal);
        gather::traverse(tree, layout, mb, frontier, params, stats);
        out.push(mb.integrate(layout));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rgb;
    use crate::octree::{self, TreeParams};
    use crate::progress::Silent;
    use crate::surfelize::SurfelColumns;

    /// A closed box [-1, 1]³ of inward-facing surfels, emitting `radiance(p)`.
    fn room(spacing: f32, radiance: impl Fn(Vec3) -> Rgb) -> (SurfelColumns, Vec<Rgb>) {
        let mut s = SurfelColumns::default();
        let mut l = Vec::new();
        let steps = (2.0 / spacing) as i32;
        for axis in 0..3 {
            for side in [-1.0f32, 1.0] {
                for j in 0..steps {
                    for i in 0..steps {
                        let (u, v) = (-1.0 + (i as f32 + 0.5) * spacing, -1.0 + (j as f32 + 0.5) * spacing);
                        let mut p = Vec3::ZERO;
                        p[axis] = side;
                        p[(axis + 1) % 3] = u;
                        p[(axis + 2) % 3] = v;
                        let mut n = Vec3::ZERO;
                        n[axis] = -side;
                        s.position.push(p);
                        s.normal.push(n);
                        s.radius.push(spacing / PI.sqrt());
                        s.material.push(0);
                        s.reflectance.push(Rgb::ONE);
                        s.triangle.push(0);
                        l.push(radiance(p));
                    }
                }
            }
        }
        (s, l)
    }

    fn receivers_near(centre: Vec3, normal: Vec3, spread: f32, count: usize) -> Vec<ReceiverPoint> {
        let (t, b) = crate::sampling::orthonormal_basis(normal);
        (0..count)
            .map(|k| {
                let a = k as f32 * 2.399_963;
                let r = spread * ((k as f32 + 0.5) / count as f32).sqrt();
                ReceiverPoint { position: centre + r * (a.cos() * t + a.sin() * b), normal, view_distance: 1.0 }
            })
            .collect()
    }

    /// Gathers `receivers` as one cluster with the default settings.
    fn gather_as_one_cluster(
        gt: &GatherTree<'_>,
        receivers: &[ReceiverPoint],
    ) -> (Vec<Integral>, GatherStats, FactorStats) {
        let params = GatherParams::default();
        let layout = Layout::new(params.resolution);
        let (mut mb, mut shared) = (Microbuffer::new(params.resolution), SphereBuffer::new(params.resolution));
        let members: Vec<u32> = (0..receivers.len() as u32).collect();
        let (mut gs, mut fs, mut out, mut frontier) =
            (GatherStats::default(), FactorStats::default(), Vec::new(), Vec::new());
        gather_cluster(
            gt,
            &layout,
            &mut shared,
            &mut mb,
            &mut frontier,
            receivers,
            &members,
            &params,
            &FactorParams::default(),
            &mut gs,
            &mut fs,
            &mut out,
        );
        (out, gs, fs)
    }

    /// Gathers each of `receivers` alone with the default settings.
    fn gather_each_alone(gt: &GatherTree<'_>, receivers: &[ReceiverPoint]) -> (Vec<Integral>, GatherStats) {
        let params = GatherParams::default();
        let layout = Layout::new(params.resolution);
        let mut mb = Microbuffer::new(params.resolution);
        let mut stats = GatherStats::default();
        let out = receivers
            .iter()
            .map(|r| gather::gather(gt, &layout, &mut mb, r.position, r.normal, &params, &mut stats))
            .collect();
        (out, stats)
    }

    #[test]
    fn shared_far_field_matches_per_receiver_gather() {
        // Receivers in the middle of a room lit unevenly (radiance varies over the walls).
        let (s, l) = room(0.04, |p| Rgb::new(1.0 + p.x, 1.0 + 0.5 * p.y, 1.0 - 0.3 * p.z));
        let tree = octree::build(s.view(), &l, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let receivers = receivers_near(Vec3::new(0.1, -0.2, 0.0), Vec3::new(0.2, 0.1, 1.0).normalize(), 0.02, 24);
        let (out, gs, fs) = gather_as_one_cluster(&gt, &receivers);
        assert!(fs.shared_splats > 100, "most of the room is shared: {fs:?}");
        let (each, alone) = gather_each_alone(&gt, &receivers);
        let mut worst = 0.0f32;
        for (got, want) in out.iter().zip(&each) {
            let e = ((got.irradiance - want.irradiance).abs() / want.irradiance).max_element();
            worst = worst.max(e);
            assert!((got.ambient - want.ambient).abs() < 0.02, "{} vs {}", got.ambient, want.ambient);
        }
        assert!(worst < 0.03, "worst relative difference {worst}");
        // Sharing pays: the receivers visit fewer nodes than alone.
        assert!(gs.nodes_visited * 3 < alone.nodes_visited, "{} vs {}", gs.nodes_visited, alone.nodes_visited);
    }

    #[test]
    fn a_receiver_nearer_a_bright_wall_than_its_cluster_centre_sees_it_larger() {
        // Only the wall z = 1 shines. Receivers facing it, spread along the normal: the
        // nearer ones must get more of it, as they do alone, though they share one far
        // field seen from the cluster's centre.
        let (s, l) = room(0.04, |p| if p.z > 0.99 { Rgb::ONE } else { Rgb::ZERO });
        let tree = octree::build(s.view(), &l, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let receivers: Vec<ReceiverPoint> = (0..7)
            .map(|k| ReceiverPoint {
                position: Vec3::new(0.0, 0.0, 0.2 + 0.02 * k as f32),
                normal: Vec3::Z,
                view_distance: 0.6,
            })
            .collect();
        let (out, _, fs) = gather_as_one_cluster(&gt, &receivers);
        assert!(fs.shared_splats > 100, "the wall is shared: {fs:?}");
        let alone: Vec<f32> = gather_each_alone(&gt, &receivers).0.iter().map(|i| i.irradiance.x).collect();
        let shared_e: Vec<f32> = out.iter().map(|i| i.irradiance.x).collect();
        for (a, b) in alone.iter().zip(&shared_e) {
            // Without the correction the ends were 5.9 % off (all got the centre's value).
            assert!((a - b).abs() < 0.025 * a, "shared {shared_e:?} against alone {alone:?}");
        }
        let (rise_alone, rise_shared) = (alone[6] - alone[0], shared_e[6] - shared_e[0]);
        assert!(rise_alone > 0.02 * alone[0], "the wall grows as the receiver nears it: {alone:?}");
        // Outlines grow with the magnification, covered texels stay: about 2/3 of the rise.
        assert!((rise_shared - rise_alone).abs() < 0.5 * rise_alone, "rise {rise_shared} shared, {rise_alone} alone");
    }

    #[test]
    fn clusters_are_bounded_in_size_spread_and_normals() {
        let mut receivers = receivers_near(Vec3::ZERO, Vec3::Z, 0.5, 200);
        receivers.extend(receivers_near(Vec3::new(0.0, 0.0, 0.3), Vec3::X, 0.01, 20));
        let params = FactorParams::default();
        let clusters = cluster_receivers(&receivers, &params);
        let mut seen = vec![false; receivers.len()];
        for c in &clusters {
            let b = ClusterBounds::of(&receivers, c);
            assert!(c.len() <= params.max_receivers);
            assert!(c.len() == 1 || b.radius <= params.parallax * 1.0 + 1e-6, "{b:?}");
            assert!(b.cone_cos >= params.normal_cone_degrees.to_radians().cos() - 1e-6);
            for &m in c {
                assert!(!seen[m as usize], "one cluster per receiver");
                seen[m as usize] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(clusters, cluster_receivers(&receivers, &params), "deterministic");
    }
}
