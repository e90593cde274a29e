//! Factorized gathering: receivers that see the scene alike share one traversal of the
//! tree and one microbuffer of their common far field (after Wang et al., "Factorized
//! Point Based Global Illumination", EGSR 2013, §4–5: receiver clusters, a shared cut,
//! per-receiver refinement of its near part).
//!
//! **Similarity.** Two receivers see the scene alike when their separation is small
//! against the distance of what they see, and their normals agree. The distance is
//! measured with one ray along each receiver's normal (`D`, capped at the scene's
//! size). [`cluster_receivers`] first sorts a set of receivers (one image tile's) into
//! world-fixed normal buckets ([`normal_bucket`]: 54 cells of a cube map, normals of
//! one bucket within 50.5° of each other), then halves each bucket's pixel rectangle,
//! across the image side along which its receivers spread farthest in the world, until
//! every cluster has at most [`FactorParams::max_receivers`] members and a bounding
//! radius ρ ≤ ε·min D, with ε the user's parallax tolerance. Splitting in the image,
//! not at the median receiver in the world, keeps a pixel in the same cluster, with the
//! same neighbours, while the camera moves: the error of sharing then moves with the
//! image instead of changing from frame to frame (flicker of a 10-frame pan, Cornell box
//! 128²: 0.0440 with world medians and normal-cone splits, 0.0421 with image splits;
//! per receiver 0.0386; in `make bench` of 2026-12-21, 0.0422 and 0.0387).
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
//! far field resampled into its hemisphere ([`Microbuffer::import`]: each texel takes
//! the shared texel its centre falls in, its light moved to first order by where in
//! that texel the centre falls where the receiver's normal is turned from the axis),
//! then the frontier nodes are traversed for it exactly as [`gather::traverse`] does,
//! splatting on top with the usual depth test, and the buffer is integrated with the
//! receiver's cosine. The import is lazy: a texel takes the shared texel's layers only
//! when a splat of the receiver's own lands on it (one texel in ten in the Cornell box),
//! and the others integrate as their shared texel's composite, made once per cut, times
//! the parallax's gain (a fifth less factorized gather time in the Cornell box at 512²;
//! less in Sponza, whose time goes to splatting). The price of sharing: the far field
//! is seen from c, not from the receiver, so each far splat's direction is off by up
//! to ε radians and its solid angle by up to about 2ε (the receiver is nearer or
//! farther by up to ρ). Uncorrected, that is a ramp of error across every cluster,
//! which shows as blocks and moves from frame to frame. The import corrects it to first
//! order with each shared texel's parallax ([`SphereBuffer::finish`], after Ward and
//! Heckbert's translational irradiance gradients): what the receiver at c + δ sees in
//! direction ω is what c sees at ω + δ⊥/s, s the depth there, so each texel's light
//! changes by its differences to its neighbours, each over the nearer depth of the
//! two, times the shift in texels; what slides into an empty texel covers it, so that
//! an outline against nothing moves and an item smaller than a texel grows as the
//! receiver nears it. Cornell box (512²,
//! 4 spp, against a 4096-spp reference): 1.58 % → 1.49 % mean relative error factorized
//! (1.43 % per receiver), 1.57 % → 1.49 % by default; flicker of the 10-frame pan at
//! 1 spp 0.0427 → 0.0421 factorized and 0.0422 → 0.0420 by default (0.0388 per receiver;
//! 0.0418 and 0.0415 with central differences and nothing sliding into empty texels,
//! 1.48 %, but a lone patch's outline then moved half as far and a small one did not
//! grow); Sponza's atrium 11.59 → 11.60 % (11.62 % per receiver); 7.5 % more
//! instructions factorized (cachegrind, Cornell 96², 4 spp). The change is held within
//! ±7/8 of a texel's energy, symmetrically: a floor of 1/8 under a cap of 8 clipped the
//! overshoots of steep gradients on the darkening side only, and sharing came out 1.1 %
//! brighter than the per-receiver gather (0.5 % held symmetrically; mean |difference|
//! per pixel 2.12 → 1.98 %, Cornell 256², 4 spp; flicker 0.0421 → 0.0415 factorized,
//! 0.0420 → 0.0413 by default; Sponza 11.60 → 11.58 %). A texel's depth there is where
//! its nearest surface crosses it (the coverage-weighted mean distance of that
//! surface's splats), not its nearest splat's, which overstated the shift wherever a
//! surface spans depths within a texel: a room's gradient sloped 7.9 % too steeply off
//! the centre (0.6 % now), and the Cornell box's factorized render differed from the
//! per-receiver one by 1.98 % per pixel (1.73 % now, 256², 4 spp; Cornell 512² 1.49 →
//! 1.47 % factorized and by default, flicker 0.0415 → 0.0412 and 0.0413 → 0.0411,
//! Sponza unchanged at 11.58 %; for 0.8 % more instructions). It replaces a growth by
//! (t/(t − δ))² of what a texel only partly covers (δ the offset along the direction),
//! which counted a surface's approach twice where its splats tile texels partly: both
//! together gave 1.52 %. Looking texels up where the receiver sees them (the direction
//! error, nearest texel) flickered more, texels jumping whole. ε is the one setting
//! that trades speed for error; `make report` sweeps it.
//!
//! **Kept cuts.** A cut holds for any receiver inside its bounds, member or not
//! ([`KeptCut`]). Interpolated gathering keeps each tile's cuts, and a receiver that a
//! later pass gathers joins the kept cut that admits it (the nearest centre): it imports
//! that far field and refines that frontier, and no cut is made for it. Sponza's atrium
//! (1280×720): 36 % of the gathered receivers join, 28 % fewer cuts, 15 % less gather
//! time, and the render moves 0.04 points further from the per-receiver gather (1.37 %
//! against 1.33 %, 640×360); the Cornell box gains less (18 % fewer cuts: most of its
//! cuts are the first pass's).

use crate::gather::{self, GatherParams, GatherStats, GatherTree};
use crate::microbuffer::{Integral, Layout, Microbuffer, SphereBuffer};
use glam::{UVec2, Vec3};
use std::f32::consts::PI;

/// Settings of factorized gathering.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorParams {
    /// ε: how far (radians) a far splat's direction may be from where a receiver of the
    /// cluster sees it; also the bound of cluster radius over viewing distance.
    pub parallax: f32,
    /// Largest cluster (internal; 32 amortises the cut without starving the threads).
    pub max_receivers: usize,
}

impl Default for FactorParams {
    fn default() -> Self {
        // ε = 0.2 from a sweep on the Cornell box (512², σ 0.1, R 16, 4 spp, against a
        // 4096-spp reference): 3.3× faster than per-receiver gathering for +0.3
        // percentage points of mean relative error; 0.05 gave 2.0× for +0.2. Since the
        // shared far field is split across the cluster's normal: 4.1× (1 spp) for +0.09;
        // with its parallax, 4.1× for +0.06.
        FactorParams { parallax: 0.2, max_receivers: 32 }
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
    /// Receivers that joined a cut kept from an earlier pass ([`KeptCut`]), counted in
    /// `receivers` too.
    pub joined: u64,
}

impl FactorStats {
    pub fn add(&mut self, o: &FactorStats) {
        self.clusters += o.clusters;
        self.receivers += o.receivers;
        self.cut_nodes += o.cut_nodes;
        self.shared_splats += o.shared_splats;
        self.frontier_nodes += o.frontier_nodes;
        self.joined += o.joined;
    }

    /// Mean members per cluster: the receivers gathered through clusters, less those
    /// that joined a kept cut.
    pub fn members_per_cluster(&self) -> f64 {
        (self.receivers - self.joined) as f64 / self.clusters.max(1) as f64
    }
}

/// One receiver to gather for: position, unit normal, and the distance of what it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReceiverPoint {
    pub position: Vec3,
    pub normal: Vec3,
    pub view_distance: f32,
    /// The pixel it is seen in, relative to its tile's corner: clusters are split in the
    /// image, so that a camera move keeps a pixel's cluster (module doc).
    pub pixel: UVec2,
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

/// A receiver cluster: its members (indices into the receivers) and the bounds its cut
/// is made against (those of its members, [`ClusterBounds::of`], kept with them since
/// the split computed them).
#[derive(Clone, Debug, PartialEq)]
pub struct Cluster {
    pub members: Vec<u32>,
    pub bounds: ClusterBounds,
}

/// Normal buckets per cube-face side ([`normal_bucket`]): odd, so that a face's centre
/// direction lies inside a bucket, not on a border.
const NORMAL_BUCKETS_PER_SIDE: f32 = 3.0;

/// The widest angle between two normals of one bucket: opposite corners of a face's
/// middle cell, (−1/3, −1/3, 1) against (1/3, 1/3, 1) in face coordinates (50.5°).
pub const MAX_BUCKET_SPREAD_DEGREES: f32 = 50.5;

/// Which of 6·3·3 world-fixed buckets a unit normal falls in: the face of the cube it
/// points through, and a 3×3 cell of that face, after a fixed rotation that keeps the
/// common normals (axes, 45° diagonals) away from bucket borders.
fn normal_bucket(n: Vec3) -> u32 {
    // Found by search: every axis, face diagonal and cube diagonal normal lies at least
    // 0.2 (in tangent ratio) from a border.
    const ROTATION: glam::Mat3 = glam::Mat3::from_cols_array(&[
        -0.001_813, 0.001_446, -0.999_997, //
        0.611_063, 0.791_582, 0.000_037, //
        0.791_580, -0.611_061, -0.002_319,
    ]);
    let r = ROTATION * n;
    let a = r.abs();
    let (face, u, v, major) = if a.x >= a.y && a.x >= a.z {
        (u32::from(r.x < 0.0), r.y, r.z, a.x)
    } else if a.y >= a.z {
        (2 + u32::from(r.y < 0.0), r.z, r.x, a.y)
    } else {
        (4 + u32::from(r.z < 0.0), r.x, r.y, a.z)
    };
    let k = NORMAL_BUCKETS_PER_SIDE;
    let cell = |t: f32| (((t / major.max(1e-30) + 1.0) * 0.5 * k) as u32).min(k as u32 - 1);
    (face * k as u32 + cell(u)) * k as u32 + cell(v)
}

/// Splits `receivers` into clusters of alike receivers (module doc), with each
/// cluster's bounds. Deterministic: the order of `receivers` decides ties.
pub fn cluster_receivers(receivers: &[ReceiverPoint], params: &FactorParams) -> Vec<Cluster> {
    let mut keyed: Vec<(u32, u32)> =
        receivers.iter().enumerate().map(|(i, r)| (normal_bucket(r.normal), i as u32)).collect();
    keyed.sort_unstable();
    let mut out = Vec::new();
    let mut members = Vec::new();
    for group in keyed.chunk_by(|a, b| a.0 == b.0) {
        members.clear();
        members.extend(group.iter().map(|&(_, i)| i));
        let (lo, hi) = members.iter().fold((UVec2::MAX, UVec2::ZERO), |(lo, hi), &m| {
            let p = receivers[m as usize].pixel;
            (lo.min(p), hi.max(p + 1))
        });
        split(receivers, &mut members, lo, hi, params, &mut out);
    }
    out
}

/// Emits `members` (seen in the pixels [lo, hi)) as one cluster when they are few
/// and close enough, else halves the pixel rectangle across its longer side.
fn split(
    receivers: &[ReceiverPoint],
    members: &mut [u32],
    lo: UVec2,
    hi: UVec2,
    params: &FactorParams,
    out: &mut Vec<Cluster>,
) {
    if members.is_empty() {
        return;
    }
    let bounds = ClusterBounds::of(receivers, members);
    let nearest = members.iter().map(|&m| receivers[m as usize].view_distance).fold(f32::INFINITY, f32::min);
    let size = hi - lo;
    if members.len() == 1 || (members.len() <= params.max_receivers && bounds.radius <= params.parallax * nearest) {
        out.push(Cluster { members: members.to_vec(), bounds });
        return;
    }
    if size.x <= 1 && size.y <= 1 {
        // Receivers of one pixel that are too far apart (a silhouette between parallel
        // surfaces at several samples per pixel): halved at the median along their
        // widest world axis.
        let (plo, phi) = members.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), &m| {
            let p = receivers[m as usize].position;
            (a.min(p), b.max(p))
        });
        let axis = (phi - plo).max_position();
        let mid = members.len() / 2;
        members.select_nth_unstable_by(mid, |&a, &c| {
            receivers[a as usize].position[axis].total_cmp(&receivers[c as usize].position[axis]).then(a.cmp(&c))
        });
        let (left, right) = members.split_at_mut(mid);
        split(receivers, left, lo, hi, params, out);
        split(receivers, right, lo, hi, params, out);
        return;
    }
    // Halve the image side along which the receivers spread farthest in the world (on
    // a wall seen at a grazing angle, across the depth), so that clusters stay compact.
    let spread = |axis: usize| {
        if size[axis] < 2 {
            return -1.0;
        }
        let mid = lo[axis] + size[axis] / 2;
        let (mut sums, mut counts) = ([Vec3::ZERO; 2], [0u32; 2]);
        for &m in members.iter() {
            let r = &receivers[m as usize];
            let k = usize::from(r.pixel[axis] >= mid);
            sums[k] += r.position;
            counts[k] += 1;
        }
        if counts[0] == 0 || counts[1] == 0 {
            return 0.0;
        }
        (sums[0] / counts[0] as f32).distance_squared(sums[1] / counts[1] as f32)
    };
    let axis = usize::from(spread(1) > spread(0));
    let mid = lo[axis] + size[axis] / 2;
    members.sort_unstable_by_key(|&m| (receivers[m as usize].pixel[axis] >= mid, m));
    let n = members.iter().take_while(|&&m| receivers[m as usize].pixel[axis] < mid).count();
    let (left, right) = members.split_at_mut(n);
    let (mut left_hi, mut right_lo) = (hi, lo);
    left_hi[axis] = mid;
    right_lo[axis] = mid;
    split(receivers, left, lo, left_hi, params, out);
    split(receivers, right, right_lo, hi, params, out);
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
        // Nothing to share, but finished all the same, for the members to import.
        shared.finish(layout, false);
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
    // A flat cluster's receivers (normals all the axis, to rounding: ClusterBounds::of)
    // import the first half alone, but for texels at the horizon.
    shared.finish(layout, bounds.cone_cos <= 1.0 - 1e-6);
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
    cluster: &Cluster,
    params: &GatherParams,
    factor: &FactorParams,
    stats: &mut GatherStats,
    factor_stats: &mut FactorStats,
    out: &mut Vec<Integral>,
) {
    out.clear();
    cluster_cut(tree, layout, shared, &cluster.bounds, params, factor, frontier, factor_stats);
    factor_stats.clusters += 1;
    factor_stats.receivers += cluster.members.len() as u64;
    for &m in &cluster.members {
        let r = &receivers[m as usize];
        out.push(gather_member(tree, layout, shared, mb, frontier, r.position, r.normal, params, stats));
    }
}

/// Gathers one receiver of a cut ([`cluster_cut`]) made for bounds that hold it: the
/// shared far field imported, the frontier refined for it, integrated.
#[allow(clippy::too_many_arguments)]
pub fn gather_member(
    tree: &GatherTree<'_>,
    layout: &Layout,
    shared: &SphereBuffer,
    mb: &mut Microbuffer,
    frontier: &[u32],
    position: Vec3,
    normal: Vec3,
    params: &GatherParams,
    stats: &mut GatherStats,
) -> Integral {
    mb.import(layout, shared, position, normal);
    gather::traverse(tree, layout, mb, frontier, params, stats);
    mb.integrate(layout)
}

/// A finished cluster cut kept for receivers gathered later (the refinement passes of
/// interpolated gathering): its bounds, shared far field and frontier.
///
/// The cut holds for any receiver inside its bounds, not only for the members it was
/// made from: every test of [`cluster_cut`] is made against the bounding sphere and the
/// normal cone, so a receiver within the sphere, whose normal is within the cone, gets
/// the shared splats and the frontier a member there would get, with the same error
/// bound ε (only the split's ρ ≤ ε·min D, which sizes the frontier, is not rechecked).
/// The receivers that interpolation's later passes gather lie mostly between those of
/// the first, where such a cut already is: they join it instead of paying for a cut of
/// their own (8 822 of the 38 384 receivers the Cornell front gathers, 73 327 of the
/// 206 358 of Sponza's atrium).
#[derive(Clone, Debug)]
pub struct KeptCut {
    pub bounds: ClusterBounds,
    pub shared: SphereBuffer,
    pub frontier: Vec<u32>,
}

impl KeptCut {
    pub fn new(res: usize) -> Self {
        KeptCut {
            bounds: ClusterBounds { centre: Vec3::ZERO, radius: 0.0, axis: Vec3::Z, cone_cos: 1.0 },
            shared: SphereBuffer::new(res),
            frontier: Vec::new(),
        }
    }

    /// Whether a receiver at `position` with unit `normal` lies within the cut's bounds.
    #[inline]
    pub fn admits(&self, position: Vec3, normal: Vec3) -> bool {
        // The cone bound (the horizon test's chord) holds for unit normals only.
        debug_assert!((normal.length_squared() - 1.0).abs() < 1e-3, "{normal}");
        // The expressions of ClusterBounds::of, so that every member is admitted.
        position.distance(self.bounds.centre) <= self.bounds.radius
            && normal.dot(self.bounds.axis) >= self.bounds.cone_cos
    }
}

/// The kept cut (of `cuts`) that admits a receiver, the one whose centre is nearest (the
/// least parallax); the first of equals.
pub fn admitting_cut(cuts: &[KeptCut], position: Vec3, normal: Vec3) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (k, cut) in cuts.iter().enumerate() {
        if cut.admits(position, normal) {
            let d2 = cut.bounds.centre.distance_squared(position);
            if best.is_none_or(|(_, b)| d2 < b) {
                best = Some((k, d2));
            }
        }
    }
    best.map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rgb;
    use crate::octree::{self, TreeParams};
    use crate::progress::Silent;
    use crate::surfelize::SurfelColumns;

    /// A closed box [-1, 1]³ of inward-facing surfels, emitting `radiance(p)`.
    /// Appends a disk of reflectance 1 to `s`.
    fn push_disk(s: &mut SurfelColumns, position: Vec3, normal: Vec3, radius: f32) {
        s.position.push(position);
        s.normal.push(normal);
        s.radius.push(radius);
        s.material.push(0);
        s.reflectance.push(Rgb::ONE);
        s.triangle.push(0);
    }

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
                        push_disk(&mut s, p, n, spacing / PI.sqrt());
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
                ReceiverPoint {
                    position: centre + r * (a.cos() * t + a.sin() * b),
                    normal,
                    view_distance: 1.0,
                    pixel: UVec2::new(k as u32 % 16, k as u32 / 16),
                }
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
        let cluster = Cluster { bounds: ClusterBounds::of(receivers, &members), members };
        let (mut gs, mut fs, mut out, mut frontier) =
            (GatherStats::default(), FactorStats::default(), Vec::new(), Vec::new());
        gather_cluster(
            gt,
            &layout,
            &mut shared,
            &mut mb,
            &mut frontier,
            receivers,
            &cluster,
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

    /// The slopes of the irradiance of receivers of `normal` 0.1 to either side of
    /// `centre` along `along`: importing the far field of a cut made for receivers at
    /// `centre` of `cut_normals` (which must share everything), and gathered alone finely
    /// (R 48, σ 0.002, and more than `min_shared` splats shared); then the two ways'
    /// mean irradiances over the two receivers.
    fn offset_slopes(
        gt: &GatherTree<'_>,
        centre: Vec3,
        along: Vec3,
        cut_normals: &[Vec3],
        normal: Vec3,
        min_shared: u64,
    ) -> (f32, f32, f32, f32) {
        let params = GatherParams::default();
        let layout = Layout::new(params.resolution);
        let at_centre: Vec<ReceiverPoint> = cut_normals
            .iter()
            .map(|&normal| ReceiverPoint { position: centre, normal, view_distance: 1.0, pixel: UVec2::ZERO })
            .collect();
        let mut shared = SphereBuffer::new(params.resolution);
        let (mut frontier, mut fs) = (Vec::new(), FactorStats::default());
        let members: Vec<u32> = (0..at_centre.len() as u32).collect();
        let bounds = ClusterBounds::of(&at_centre, &members);
        cluster_cut(gt, &layout, &mut shared, &bounds, &params, &FactorParams::default(), &mut frontier, &mut fs);
        assert!(frontier.is_empty() && fs.shared_splats > min_shared, "all shared: {fs:?}");
        let fine = GatherParams { max_solid_angle: 0.002, resolution: 48, ..params };
        let (fine_layout, mut fine_mb, mut mb) =
            (Layout::new(48), Microbuffer::new(48), Microbuffer::new(params.resolution));
        let mut gs = GatherStats::default();
        let (mut member, mut alone) = ([0.0f32; 2], [0.0f32; 2]);
        for (k, side) in [-1.0f32, 1.0].into_iter().enumerate() {
            let p = centre + 0.1 * side * along;
            member[k] =
                gather_member(gt, &layout, &shared, &mut mb, &frontier, p, normal, &params, &mut gs).irradiance.x;
            alone[k] = gather::gather(gt, &fine_layout, &mut fine_mb, p, normal, &fine, &mut gs).irradiance.x;
        }
        let mean = |x: [f32; 2]| 0.5 * (x[0] + x[1]);
        ((member[1] - member[0]) / 0.2, (alone[1] - alone[0]) / 0.2, mean(member), mean(alone))
    }

    #[test]
    fn a_shared_far_field_follows_a_receivers_offset_to_first_order() {
        // A room whose radiance grows along x (1 + 0.8x), seen from a receiver facing up;
        // the cut made for one receiver at the centre shares everything. Receivers 0.1
        // to either side along x import it: the slope of their irradiance must be the
        // room's (a fine per-receiver gather: R 48, σ 0.002), which without the
        // parallax it was not (measured: 0.48 against 1.74; 1.75 with it), and along y,
        // where the room does not change, it must stay flat. Then the cut made for two
        // receivers at the centre, one facing up and one tilted 0.4 rad toward +x: its
        // axis is their mean, so each resamples the shared far field into its own
        // hemisphere, and the parallax goes through that resampling (measured: tilted
        // 1.646 against 1.647, facing up 1.653 against 1.739: resampled, the receiver
        // facing up gets 5 % less slope than from a cut of its own: 1.754 with the
        // texels' nearest splats' depths, and why their surfaces' mean depths lower it
        // here but not there is not understood). Each member's irradiance must be its
        // own normal's (tilted 3.95 against 3.97 fine, facing up 3.12 against 3.14; 3.90
        // and 3.15 before the import moved each texel's light by where its centre falls
        // in the shared texel), a guard against a map that copies the shared texels
        // whatever the normal.
        let (s, l) = room(0.04, |p| Rgb::splat(1.0 + 0.8 * p.x));
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let centre = Vec3::new(0.0, 0.0, -0.4);
        let tilted = Vec3::new(0.4f32.sin(), 0.0, 0.4f32.cos());
        for (cut_normals, normal) in
            [(&[Vec3::Z][..], Vec3::Z), (&[Vec3::Z, tilted], tilted), (&[Vec3::Z, tilted], Vec3::Z)]
        {
            let (member_x, fine_x, member_irradiance, fine_irradiance) =
                offset_slopes(&gt, centre, Vec3::X, cut_normals, normal, 100);
            let (member_y, fine_y, _, _) = offset_slopes(&gt, centre, Vec3::Y, cut_normals, normal, 100);
            assert!(
                (member_irradiance / fine_irradiance - 1.0).abs() < 0.05,
                "normal {normal}: irradiance {member_irradiance} against {fine_irradiance}"
            );
            eprintln!(
                "cut for {cut_normals:?}, normal {normal}: irradiance {member_irradiance:.3}, fine {fine_irradiance:.3}; slope along x: member {member_x:.3}, fine {fine_x:.3}; along y: {member_y:.3}, {fine_y:.3}"
            );
            assert!(fine_x > 1.0, "the room brightens along x: {fine_x}");
            // From a cut of its own the receiver's slope is the fine one's to 0.6 % (7.9 %
            // with the texels' nearest splats' depths); resampled, within 15 %.
            let bound = if cut_normals.len() == 1 { 0.04 } else { 0.15 };
            assert!((member_x / fine_x - 1.0).abs() < bound, "normal {normal}, along x: {member_x} against {fine_x}");
            assert!(member_y.abs() < 0.05 * fine_x && fine_y.abs() < 0.05 * fine_x, "along y: {member_y}, {fine_y}");
        }
    }

    #[test]
    fn a_receiver_turned_less_than_a_texel_from_the_axis_sees_with_its_own_normal() {
        // Two receivers at the centre of a room whose radiance grows along x, one facing
        // up and one turned 0.1 rad toward +x: the cut's axis lies between them, 0.05 rad
        // from each, a third of a texel at R 16. Each imports the shared far field into
        // its own hemisphere, and must get its own normal's irradiance (a fine gather's:
        // R 48, σ 0.002). Measured (member, fine): turned 3.335, 3.353; facing up 3.104,
        // 3.137. Taking each texel from the shared texel its centre falls in, without
        // moving its light by where in that texel it falls, both got the axis's 3.220.
        let (s, l) = room(0.04, |p| Rgb::splat(1.0 + 0.8 * p.x));
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let centre = Vec3::new(0.0, 0.0, -0.4);
        let normals = [Vec3::Z, Vec3::new(0.1f32.sin(), 0.0, 0.1f32.cos())];
        let at_centre: Vec<ReceiverPoint> = normals
            .iter()
            .map(|&normal| ReceiverPoint { position: centre, normal, view_distance: 1.0, pixel: UVec2::ZERO })
            .collect();
        let (members, _, fs) = gather_as_one_cluster(&gt, &at_centre);
        assert!(fs.shared_splats > 100, "shared: {fs:?}");
        let fine = GatherParams { max_solid_angle: 0.002, resolution: 48, ..GatherParams::default() };
        let (fine_layout, mut fine_mb, mut gs) = (Layout::new(48), Microbuffer::new(48), GatherStats::default());
        for (member, &normal) in members.iter().zip(&normals) {
            let alone = gather::gather(&gt, &fine_layout, &mut fine_mb, centre, normal, &fine, &mut gs).irradiance.x;
            let got = member.irradiance.x;
            eprintln!("normal {normal}: member {got:.3}, fine {alone:.3}");
            assert!((got / alone - 1.0).abs() < 0.02, "normal {normal}: {got} against {alone}");
        }
    }

    #[test]
    fn a_near_silhouette_before_a_far_wall_moves_at_its_own_depth() {
        // A room glowing uniformly (inside it the irradiance is π everywhere) with a
        // square patch of half its radiance facing down 0.6 over a receiver facing up,
        // off to its +x side: all the change of irradiance as the receiver moves is the
        // patch's outline moving against the ceiling 0.8 beyond it, at the patch's
        // depth, not the ceiling's. Shared from a cut made for the centre, the slope along
        // x must follow a fine gather's, and along y, across which the patch is centred,
        // stay flat. Measured (member, fine): along x −0.505, −0.541; along y −0.003,
        // 0.000. Over the mean depth of the two texels at the outline the edge moved a
        // quarter too slowly (−0.411). (Half bright, not black: the parallax's gain on a
        // texel's light cannot brighten one that holds none.)
        let centre = Vec3::new(0.0, 0.0, -0.4);
        let (mut s, mut l) = room(0.04, |_| Rgb::ONE);
        let steps = 20;
        let spacing = 0.6 / steps as f32;
        for j in 0..steps {
            for i in 0..steps {
                let (u, v) = (0.1 + (i as f32 + 0.5) * spacing, -0.3 + (j as f32 + 0.5) * spacing);
                push_disk(&mut s, centre + Vec3::new(u, v, 0.6), -Vec3::Z, spacing / PI.sqrt());
                l.push(Rgb::splat(0.5));
            }
        }
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let (member_x, fine_x, _, _) = offset_slopes(&gt, centre, Vec3::X, &[Vec3::Z], Vec3::Z, 100);
        let (member_y, fine_y, _, _) = offset_slopes(&gt, centre, Vec3::Y, &[Vec3::Z], Vec3::Z, 100);
        eprintln!(
            "silhouette: slope along x: member {member_x:.4}, fine {fine_x:.4}; along y: {member_y:.4}, {fine_y:.4}"
        );
        assert!(fine_x < -0.5, "moving toward the patch darkens: {fine_x}");
        assert!((member_x / fine_x - 1.0).abs() < 0.15, "along x: {member_x} against {fine_x}");
        assert!(
            member_y.abs() < 0.05 * fine_x.abs() && fine_y.abs() < 0.05 * fine_x.abs(),
            "along y: {member_y}, {fine_y}"
        );
    }

    #[test]
    fn a_lone_patch_moves_and_grows_in_a_shared_far_field_as_it_does_alone() {
        // A glowing square patch facing down at height 1 over a receiver facing up, with
        // nothing else around it (the texels beside its outline are empty), shared from
        // a cut made for one receiver at the centre. Receivers 0.1 to either side along
        // x and up along z import it; the slope of their irradiance must follow a fine
        // gather's (R 48, σ 0.002). Measured (member, fine): 1.2 m patch along x 0.549,
        // 0.590; 0.15 m patch (about a texel) along z 0.0444, 0.0448. With central
        // differences as a gain alone, the light sliding into the empty texels was lost
        // (0.413 along x) and the small patch hardly grew (0.0128 along z); without the
        // parallax, growing what a texel partly covers, 0.189 and 0.0452.
        for (side, along) in [(1.2f32, Vec3::X), (0.15, Vec3::Z)] {
            let mut s = SurfelColumns::default();
            let steps = 24;
            let spacing = side / steps as f32;
            for j in 0..steps {
                for i in 0..steps {
                    let (u, v) = ((i as f32 + 0.5) * spacing, (j as f32 - steps as f32 / 2.0 + 0.5) * spacing);
                    push_disk(&mut s, Vec3::new(u - 0.2 * side, v, 1.0), -Vec3::Z, spacing / PI.sqrt());
                }
            }
            let l = vec![Rgb::ONE; s.position.len()];
            let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
            let view = tree.view();
            let gt = GatherTree::new(&view);
            let (member_slope, fine_slope, _, _) = offset_slopes(&gt, Vec3::ZERO, along, &[Vec3::Z], Vec3::Z, 0);
            eprintln!("patch {side} along {along}: slope member {member_slope:.4}, fine {fine_slope:.4}");
            assert!(
                (member_slope / fine_slope - 1.0).abs() < 0.15,
                "patch {side} along {along}: {member_slope} against {fine_slope}"
            );
        }
    }

    #[test]
    fn shared_far_field_matches_per_receiver_gather() {
        // Receivers in the middle of a room lit unevenly (radiance varies over the walls).
        let (s, l) = room(0.04, |p| Rgb::new(1.0 + p.x, 1.0 + 0.5 * p.y, 1.0 - 0.3 * p.z));
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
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
    fn a_kept_cut_serves_receivers_inside_its_bounds_as_well_as_its_members() {
        // The room of the test above, with a glowing plate hanging 0.1 above a cluster of
        // 24 members on a disk of radius 0.05 with normals tilted up to 0.1 rad: the
        // plate is near (frontier), the walls far (shared). Receivers between the
        // members, which are not members, then join the cut.
        let (mut s, mut l) = room(0.04, |p| Rgb::new(1.0 + p.x, 1.0 + 0.5 * p.y, 1.0 - 0.3 * p.z));
        let (centre, normal) = (Vec3::new(0.1, -0.2, 0.0), Vec3::new(0.2, 0.1, 1.0).normalize());
        let (t, b) = crate::sampling::orthonormal_basis(normal);
        for j in 0..10 {
            for i in 0..10 {
                let (u, v) = (-0.09 + 0.02 * i as f32, -0.09 + 0.02 * j as f32);
                push_disk(&mut s, centre + 0.1 * normal + u * t + v * b, -normal, 0.02 / PI.sqrt());
                l.push(Rgb::splat(0.5));
            }
        }
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let tilt = |k: usize, most: f32| {
            let a = 0.7 + k as f32 * 1.9;
            (normal + most * (a.cos() * t + a.sin() * b)).normalize()
        };
        let members: Vec<ReceiverPoint> = receivers_near(centre, normal, 0.05, 24)
            .into_iter()
            .enumerate()
            .map(|(k, r)| ReceiverPoint { normal: tilt(k, 0.1), ..r })
            .collect();
        let params = GatherParams::default();
        let layout = Layout::new(params.resolution);
        let mut cut = KeptCut::new(params.resolution);
        let all: Vec<u32> = (0..members.len() as u32).collect();
        cut.bounds = ClusterBounds::of(&members, &all);
        assert!(cut.bounds.cone_cos < 0.999, "the members' normals spread: {:?}", cut.bounds);
        let mut fs = FactorStats::default();
        let factor = FactorParams::default();
        cluster_cut(&gt, &layout, &mut cut.shared, &cut.bounds, &params, &factor, &mut cut.frontier, &mut fs);
        assert!(fs.shared_splats > 100, "most of the room is shared: {fs:?}");
        assert!(!cut.frontier.is_empty(), "the plate is near: {fs:?}");
        // Points of a second spiral, turned against the members' and inside the bounds,
        // with normals inside the cone: tilted by less, about other directions.
        let joiners: Vec<ReceiverPoint> = (0..12)
            .map(|k| {
                let (a, r) = (1.3 + k as f32 * 2.399_963, 0.045 * ((k as f32 + 0.5) / 12.0).sqrt());
                let position = cut.bounds.centre + r * (a.cos() * t + a.sin() * b);
                ReceiverPoint { position, normal: tilt(k + 40, 0.03), ..members[0] }
            })
            .collect();
        let mut mb = Microbuffer::new(params.resolution);
        let mut gs = GatherStats::default();
        let (alone, _) = gather_each_alone(&gt, &joiners);
        let (members_alone, _) = gather_each_alone(&gt, &members);
        // The worst relative difference from gathering alone, over joiners and members.
        let mut worst = |receivers: &[ReceiverPoint], alone: &[Integral]| {
            let mut worst = 0.0f32;
            for (j, want) in receivers.iter().zip(alone) {
                assert!(cut.admits(j.position, j.normal), "{j:?} lies inside {:?}", cut.bounds);
                let got = gather_member(
                    &gt,
                    &layout,
                    &cut.shared,
                    &mut mb,
                    &cut.frontier,
                    j.position,
                    j.normal,
                    &params,
                    &mut gs,
                );
                worst = worst.max(((got.irradiance - want.irradiance).abs() / want.irradiance).max_element());
                assert!((got.ambient - want.ambient).abs() < 0.02, "{} vs {}", got.ambient, want.ambient);
            }
            worst
        };
        let (joiners_worst, members_worst) = (worst(&joiners, &alone), worst(&members, &members_alone));
        eprintln!("worst relative difference from gathering alone: joiners {joiners_worst}, members {members_worst}");
        // Measured: joiners 0.020, members 0.034 (the tilted normals resample the far field).
        assert!(members_worst < 0.05, "members {members_worst}");
        assert!(joiners_worst <= members_worst, "joiners {joiners_worst} against members {members_worst}");
        // Outside the sphere, or with a normal outside the cone, a receiver does not
        // join; of two cuts that admit it, the nearer does.
        let beyond = cut.bounds.centre + 1.01 * cut.bounds.radius * t;
        assert!(!cut.admits(beyond, cut.bounds.axis));
        assert!(!cut.admits(cut.bounds.centre, tilt(0, 0.2)));
        let mut other = cut.clone();
        other.bounds.centre += 0.5 * cut.bounds.radius * t;
        let cuts = [cut, other];
        let near_other = cuts[1].bounds.centre + 0.1 * cuts[1].bounds.radius * b;
        let axis = cuts[0].bounds.axis;
        assert_eq!(admitting_cut(&cuts, near_other, axis), Some(1));
        assert_eq!(admitting_cut(&cuts, cuts[0].bounds.centre, axis), Some(0));
        assert_eq!(admitting_cut(&cuts, cuts[1].bounds.centre + 1.1 * cuts[1].bounds.radius * t, axis), None);
    }

    #[test]
    fn a_receiver_nearer_a_bright_wall_than_its_cluster_centre_sees_it_larger() {
        // Only the wall z = 1 shines. Receivers facing it, spread along the normal: the
        // nearer ones must get more of it, as they do alone, though they share one far
        // field seen from the cluster's centre.
        let (s, l) = room(0.04, |p| if p.z > 0.99 { Rgb::ONE } else { Rgb::ZERO });
        let tree = octree::build(s.view(), &l, None, None, &TreeParams::default(), &Silent);
        let view = tree.view();
        let gt = GatherTree::new(&view);
        let receivers: Vec<ReceiverPoint> = (0..7)
            .map(|k| ReceiverPoint {
                position: Vec3::new(0.0, 0.0, 0.2 + 0.02 * k as f32),
                normal: Vec3::Z,
                view_distance: 0.6,
                pixel: UVec2::new(k, 0),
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
        // The wall's outline moves out with the parallax gradient as the receiver nears
        // it: measured 1.14 times the rise alone (about 2/3 before the gradient, when
        // only what a texel partly covered grew).
        assert!((rise_shared - rise_alone).abs() < 0.5 * rise_alone, "rise {rise_shared} shared, {rise_alone} alone");
    }

    #[test]
    fn normal_buckets_keep_common_normals_off_their_borders_and_bound_their_spread() {
        // Axis, face-diagonal and cube-diagonal normals, turned by up to 0.087 rad (a
        // turn vector in [−0.05, 0.05]³), stay in their bucket: flat walls of any common
        // orientation are never split.
        let mut rng = crate::rng::Pcg32::for_item(7, &[]);
        for v in (0..27).map(|k| Vec3::new((k % 3) as f32 - 1.0, (k / 3 % 3) as f32 - 1.0, (k / 9) as f32 - 1.0)) {
            if v == Vec3::ZERO {
                continue;
            }
            let n = v.normalize();
            for _ in 0..50 {
                let turn = Vec3::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5) * 0.1;
                let m = (n + turn - n * turn.dot(n)).normalize();
                assert_eq!(normal_bucket(m), normal_bucket(n), "{n} turned to {m}");
            }
        }
        // Any two normals of one bucket are within the stated spread.
        let normals: Vec<Vec3> = (0..4000)
            .map(|_| crate::sampling::square_to_cone(glam::Vec2::new(rng.next_f32(), rng.next_f32()), -1.0))
            .collect();
        let cos_spread = MAX_BUCKET_SPREAD_DEGREES.to_radians().cos();
        for a in &normals {
            for b in &normals {
                if normal_bucket(*a) == normal_bucket(*b) {
                    assert!(a.dot(*b) >= cos_spread, "{a} and {b} share bucket {}", normal_bucket(*a));
                }
            }
        }
        assert!(normals.iter().all(|&n| normal_bucket(n) < 54));
    }

    #[test]
    fn a_pixel_keeps_its_cluster_when_its_receiver_moves_within_it() {
        // A floor seen through a 16×16 tile; then the same pixels with each receiver
        // moved within its pixel's footprint (another frame of a camera move, another
        // jitter). Clusters are made in the image, so every pixel keeps its neighbours.
        let mut rng = crate::rng::Pcg32::for_item(3, &[]);
        let frame = |rng: &mut crate::rng::Pcg32| -> Vec<ReceiverPoint> {
            (0..256u32)
                .map(|k| {
                    let (i, j) = (k % 16, k / 16);
                    let jitter = Vec3::new(rng.next_f32(), 0.0, rng.next_f32()) * 0.01;
                    ReceiverPoint {
                        position: Vec3::new(i as f32 * 0.01, 0.0, j as f32 * 0.01 * (1.0 + j as f32 * 0.1)) + jitter,
                        normal: Vec3::Y,
                        view_distance: 2.0,
                        pixel: UVec2::new(i, j),
                    }
                })
                .collect()
        };
        let params = FactorParams::default();
        let sets = |r: &[ReceiverPoint]| {
            let mut c: Vec<Vec<u32>> = cluster_receivers(r, &params).into_iter().map(|c| c.members).collect();
            c.iter_mut().for_each(|m| m.sort_unstable());
            c.sort();
            c
        };
        let (a, b) = (frame(&mut rng), frame(&mut rng));
        assert!(sets(&a).len() >= 8, "the tile is split: {:?}", sets(&a));
        assert_eq!(sets(&a), sets(&b));
    }

    #[test]
    fn clusters_are_bounded_in_size_spread_and_normals() {
        let mut receivers = receivers_near(Vec3::ZERO, Vec3::Z, 0.5, 200);
        receivers.extend(receivers_near(Vec3::new(0.0, 0.0, 0.3), Vec3::X, 0.01, 20));
        // A curved surface: normals over a hemisphere, in a 10×10 pixel block.
        receivers.extend((0..100u32).map(|k| {
            let n = crate::sampling::square_to_cone(
                glam::Vec2::new((k % 10) as f32 / 10.0 + 0.05, (k / 10) as f32 / 10.0 + 0.05),
                0.0,
            );
            ReceiverPoint { position: n, normal: n, view_distance: 1.0, pixel: UVec2::new(k % 10, k / 10) }
        }));
        // One pixel whose many samples hit surfaces far apart (a silhouette).
        receivers.extend((0..40).map(|k| ReceiverPoint {
            position: Vec3::new(0.05 * k as f32, 0.0, 2.0),
            normal: Vec3::Z,
            view_distance: 1.0,
            pixel: UVec2::new(3, 3),
        }));
        let params = FactorParams::default();
        let clusters = cluster_receivers(&receivers, &params);
        let mut seen = vec![false; receivers.len()];
        for c in &clusters {
            let b = &c.bounds;
            assert!(c.members.len() <= params.max_receivers);
            assert!(b.radius <= params.parallax * 1.0 + 1e-6, "{b:?}");
            assert!(b.cone_cos >= MAX_BUCKET_SPREAD_DEGREES.to_radians().cos() - 1e-6);
            for &m in &c.members {
                assert!(b.centre.distance(receivers[m as usize].position) <= b.radius + 1e-6);
                assert!(!seen[m as usize], "one cluster per receiver");
                seen[m as usize] = true;
            }
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(clusters, cluster_receivers(&receivers, &params), "deterministic");
    }
}
