//! How the point hierarchy parts a node before splitting it in space: by piece of the
//! mesh, and by facing where a piece is convex.
//!
//! A cluster's light is the sum of its surfels' projected power (Christensen 2008, §3.2:
//! P(ω) = Σ Lᵢ aᵢ max(0, nᵢ·ω)), with no visibility inside the cluster. That is exact
//! for a flat or concave cluster, whose surfels all see out past one another, and wrong
//! where one surface lies behind another: at a thin wall's foot, a node holding the
//! wall's far sheet and the lit floor behind it shows the floor's light toward the
//! wall's dark side, where the wall hides it, and its wide normal cone lets it merge
//! into the wall's layer of every microbuffer there (the thin-wall leak of
//! `tests/extreme.rs`). Nor is one square the shape of a box's edge seen across it.
//!
//! - **Pieces** ([`crate::components`]: triangles joined by shared vertices). A node
//!   holding two to eight pieces parts out those it holds whole, each a group, and the
//!   rest of the node (shares of pieces that reach past it) is one group more; each
//!   group is an octree of its own below it. So a box standing on a floor, or a wall's
//!   sheet, stays out of the floor's clusters wherever a node holds it whole, and the
//!   microbuffer's plane rules can put what lies behind it behind it (groups small
//!   enough to share a leaf still do). A piece that reaches past the node (a room's
//!   shell, a floor under everything) is not parted out where a node holds only a share
//!   of it: on Sponza, parting every node's pieces, whole or not (68 nodes), moved the
//!   error against the path tracer from 11.72 to 11.93 %; parting out whole pieces only
//!   (33 nodes) keeps 11.74 %. A node of more than eight pieces splits in space first
//!   (eight is what one octal digit holds), and its octants decide again.
//! - **Facings** within one piece: the six signed axes, by each normal's dominant
//!   component. Facing f of a node has mean normal m_f, and lies *behind* g where every
//!   surfel of f is behind the plane through g's frontmost surfel, or within the
//!   largest surfel radius r_max of the node in front of it:
//!   max_{i∈f} m_g·pᵢ ≤ max_{j∈g} m_g·pⱼ + r_max. A whole piece each of whose facings
//!   lies behind every other (a convex piece: a box, each face behind the planes of the
//!   others) parts them, so that each face of a box is its own cluster. Any other piece
//!   stays one octree: where one facing stands in front of another (a room's floor and
//!   wall, each in front of the other's plane; a step, whose floor lies in front of its
//!   riser), parting lost light where the two strips' squares overlap in a texel they
//!   share side by side: the Cornell box's ceiling, which sees every corner of the room,
//!   came out 1.5 % darker when every node of it parted its facings. Parting the convex
//!   parts of Sponza's pieces that are not convex as a whole (690 nodes) cost 16 % more
//!   instructions in gather for no gain in error.
//!
//! **Keys.** The octree splits a node by the next octal digit of its surfels' Morton
//! codes ([`crate::octree`]). A parted node at level L gets its surfels' group (a whole
//! piece's rank among the node's whole pieces, the rest after them; or the facing) as
//! digit L, and the remaining Morton digits move one place down (the finest is
//! dropped), so the same builder makes the groups its children. Decisions go top down;
//! a piece's group decides again below.
//!
//! What it changes, measured against the octree alone: see [`crate::octree`].

use crate::octree::{MORTON_LEVELS, digit_runs, digit_shift};
use glam::Vec3;
use rayon::prelude::*;

/// Number of facings: ±x, ±y, ±z.
pub const FACINGS: usize = 6;

/// Facing of unit normal `n`: its dominant axis (x 0, y 1, z 2) times two, plus one
/// where that component is negative.
#[inline]
pub fn facing(n: Vec3) -> u8 {
    let a = n.abs();
    let (axis, value) = if a.x >= a.y && a.x >= a.z {
        (0, n.x)
    } else if a.y >= a.z {
        (1, n.y)
    } else {
        (2, n.z)
    };
    2 * axis + u8::from(value < 0.0)
}

/// What a node calls for.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Decision {
    /// Nothing to part, here or below: one facing, or shares of pieces that reach past
    /// the node (or, all one piece, any node below the root).
    Uniform,
    /// The pieces it holds whole (these, ascending) part out, each a group, and the
    /// rest of it is one group more; each group decides again below.
    Pieces(Vec<u32>),
    /// A whole piece whose facings are all convex to each other: part them here.
    Facings,
    /// Split in space: its octants decide again.
    Mixed,
}

/// Most pieces a node parts (one octal digit's worth).
const MOST_PIECES: usize = 8;

/// The distinct pieces of `run` with their surfel counts there, ascending, or None
/// past [`MOST_PIECES`].
fn pieces_of(run: &[(u64, u32)], piece: &[u32]) -> Option<Vec<(u32, usize)>> {
    let mut seen: Vec<(u32, usize)> = Vec::with_capacity(MOST_PIECES);
    for &(_, i) in run {
        let p = piece[i as usize];
        if let Some(s) = seen.iter_mut().find(|s| s.0 == p) {
            s.1 += 1;
        } else if seen.len() == MOST_PIECES {
            return None;
        } else {
            seen.push((p, 1));
        }
    }
    seen.sort_unstable();
    Some(seen)
}

/// The decision on the facings of `run` (pairs of key and surfel index), a whole piece.
fn decide_facings(run: &[(u64, u32)], position: &[Vec3], normal: &[Vec3], radius: &[f32]) -> Decision {
    let mut sum = [Vec3::ZERO; FACINGS];
    let mut count = [0u32; FACINGS];
    let mut r_max = 0.0f32;
    for &(_, i) in run {
        let i = i as usize;
        let f = facing(normal[i]) as usize;
        sum[f] += normal[i];
        count[f] += 1;
        r_max = r_max.max(radius[i]);
    }
    let present: Vec<usize> = (0..FACINGS).filter(|&f| count[f] > 0).collect();
    if present.len() < 2 {
        return Decision::Uniform;
    }
    let mean = sum.map(|s| s.normalize_or_zero());
    // frontmost[g][f]: the frontmost surfel of facing f along m_g, from the run's first
    // surfel (so that a scene far from the origin keeps its float steps fine).
    let origin = position[run[0].1 as usize];
    let mut frontmost = [[f32::NEG_INFINITY; FACINGS]; FACINGS];
    for &(_, i) in run {
        let i = i as usize;
        let f = facing(normal[i]) as usize;
        for &g in &present {
            frontmost[g][f] = frontmost[g][f].max(mean[g].dot(position[i] - origin));
        }
    }
    let behind = |f: usize, g: usize| frontmost[g][f] <= frontmost[g][g] + r_max;
    let convex =
        present.iter().enumerate().all(|(k, &f)| present[k + 1..].iter().all(|&g| behind(f, g) && behind(g, f)));
    if convex { Decision::Facings } else { Decision::Mixed }
}

/// Runs at least this long are sorted again in parallel.
const PARALLEL_SORT: usize = 1 << 16;

/// Rewrites `run`'s keys with `group(index)` as the digit of `level` (the digits below
/// move one place down) and sorts it again.
fn part(run: &mut [(u64, u32)], level: u32, group: impl Fn(u32) -> u64) {
    let shift = digit_shift(level);
    // Digits above `level` stay; the digit of `level` becomes the group.
    let below = (1u64 << (shift + 3)) - 1;
    for (key, i) in run.iter_mut() {
        *key = (*key & !below) | (group(*i) << shift) | ((*key & below) >> 3);
    }
    if run.len() >= PARALLEL_SORT {
        run.par_sort_unstable();
    } else {
        run.sort_unstable();
    }
}

/// How many nodes [`part_nodes`] parted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Parted {
    /// Nodes that part out the pieces of the mesh they hold whole.
    pub by_piece: usize,
    /// Whole convex pieces parted by facing.
    pub by_facing: usize,
}

/// Parts the nodes of the octree over `order` (pairs of Morton key and surfel index,
/// sorted by key) by piece and by facing, as the module documentation says, by
/// rewriting their keys; `order` stays sorted. `piece` is each surfel's piece of the
/// mesh, dense from 0 as [`crate::components::triangle_components`] numbers them (None:
/// all one piece). Runs of at most `leaf_size` surfels are leaves, and levels from
/// `max_depth` on split by index: neither parts.
pub fn part_nodes(
    order: &mut [(u64, u32)],
    position: &[Vec3],
    normal: &[Vec3],
    radius: &[f32],
    piece: Option<&[u32]>,
    leaf_size: usize,
    max_depth: u32,
) -> Parted {
    // Surfels per piece: a node parts by facing only where it holds a whole piece.
    let mut piece_size: Vec<usize> = Vec::new();
    for &k in piece.unwrap_or_default() {
        let k = k as usize;
        if k >= piece_size.len() {
            piece_size.resize(k + 1, 0);
        }
        piece_size[k] += 1;
    }
    let mut parted = Parted::default();
    // (lo, hi, level, whether this very run's facings were decided already: a whole
    // piece that is not convex, within one octant, comes down again unchanged).
    let mut pending = vec![(0usize, order.len(), 0u32, false)];
    let depth = max_depth.min(MORTON_LEVELS);
    while let Some((lo, hi, level, settled)) = pending.pop() {
        // The last level has no digit below it to make room with.
        if hi - lo <= leaf_size || level >= depth || level + 1 >= MORTON_LEVELS {
            continue;
        }
        let run = &mut order[lo..hi];
        let decision = match piece {
            // All one piece: the root holds it whole.
            None if level == 0 => decide_facings(run, position, normal, radius),
            None => Decision::Uniform,
            Some(piece) => match pieces_of(run, piece) {
                None => Decision::Mixed,
                Some(held) => {
                    let whole: Vec<u32> =
                        held.iter().filter(|&&(p, n)| piece_size[p as usize] == n).map(|&(p, _)| p).collect();
                    match (held.len(), whole.len()) {
                        (1, 1) if settled => Decision::Mixed,
                        (1, 1) => decide_facings(run, position, normal, radius),
                        // Shares of pieces that reach past the node: no node below holds
                        // one whole.
                        (_, 0) => Decision::Uniform,
                        _ => Decision::Pieces(whole),
                    }
                }
            },
        };
        let settle = match decision {
            Decision::Uniform => continue,
            Decision::Facings => {
                part(run, level, |i| u64::from(facing(normal[i as usize])));
                parted.by_facing += 1;
                continue;
            }
            Decision::Pieces(whole) => {
                // Each whole piece by its rank; the rest (if any) after them.
                let piece = piece.unwrap_or_default();
                part(run, level, |i| whole.binary_search(&piece[i as usize]).unwrap_or(whole.len()) as u64);
                parted.by_piece += 1;
                false
            }
            Decision::Mixed => true,
        };
        // The octants (or groups) one level down decide again; a run that comes down
        // whole keeps what was decided about it.
        for (a, b) in digit_runs(run, level, |&(k, _)| k) {
            pending.push((lo + a, lo + b, level + 1, settle && b - a == hi - lo));
        }
    }
    parted
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn facings_are_the_signed_dominant_axes() {
        assert_eq!(facing(Vec3::X), 0);
        assert_eq!(facing(-Vec3::X), 1);
        assert_eq!(facing(Vec3::new(0.1, 0.9, 0.3).normalize()), 2);
        assert_eq!(facing(Vec3::new(0.1, -0.9, 0.3).normalize()), 3);
        assert_eq!(facing(Vec3::new(0.5, 0.1, 0.8).normalize()), 4);
        assert_eq!(facing(-Vec3::Z), 5);
    }

    /// Surfels on a strip of the plane through `o` spanned by `u` (0..1) and `v`
    /// (0..1), facing `n`, on a 0.05 grid.
    fn strip(o: Vec3, u: Vec3, v: Vec3, n: Vec3, out: &mut (Vec<Vec3>, Vec<Vec3>)) {
        for j in 0..20 {
            for i in 0..20 {
                out.0.push(o + (i as f32 + 0.5) * 0.05 * u + (j as f32 + 0.5) * 0.05 * v);
                out.1.push(n);
            }
        }
    }

    fn run_of(points: &(Vec<Vec3>, Vec<Vec3>)) -> Vec<(u64, u32)> {
        (0..points.0.len() as u32).map(|i| (u64::from(i), i)).collect()
    }

    #[test]
    fn a_room_corner_is_no_convex_piece_and_a_box_edge_is() {
        let r = vec![0.02; 400 * 2];
        // Concave: a floor (up) in front of a wall (facing +x) that stands on its edge.
        let mut corner = (Vec::new(), Vec::new());
        strip(Vec3::ZERO, Vec3::X, Vec3::Z, Vec3::Y, &mut corner);
        strip(Vec3::ZERO, Vec3::Y, Vec3::Z, Vec3::X, &mut corner);
        assert_eq!(decide_facings(&run_of(&corner), &corner.0, &corner.1, &r), Decision::Mixed);
        // Convex: a box's top (up) and its side (+x), meeting at the top's +x edge.
        let mut edge = (Vec::new(), Vec::new());
        strip(Vec3::new(-1.0, 0.0, 0.0), Vec3::X, Vec3::Z, Vec3::Y, &mut edge);
        strip(Vec3::new(0.0, -1.0, 0.0), Vec3::Y, Vec3::Z, Vec3::X, &mut edge);
        assert_eq!(decide_facings(&run_of(&edge), &edge.0, &edge.1, &r), Decision::Facings);
        // A wall's face and the floor behind it: the floor lies behind the face, but the
        // face stands in front of the floor's plane, so it is no convex piece (a wall
        // standing on a floor is two pieces, which part by piece instead).
        let mut foot = (Vec::new(), Vec::new());
        strip(Vec3::new(-1.0, 0.0, 0.0), Vec3::X, Vec3::Z, Vec3::Y, &mut foot);
        strip(Vec3::ZERO, Vec3::Y, Vec3::Z, Vec3::X, &mut foot);
        assert_eq!(decide_facings(&run_of(&foot), &foot.0, &foot.1, &r), Decision::Mixed);
        // One facing: nothing to decide.
        let mut flat = (Vec::new(), Vec::new());
        strip(Vec3::ZERO, Vec3::X, Vec3::Z, Vec3::Y, &mut flat);
        assert_eq!(decide_facings(&run_of(&flat), &flat.0, &flat.1, &r[..400]), Decision::Uniform);
    }

    #[test]
    fn nodes_of_two_to_eight_pieces_part_them_and_a_whole_convex_piece_parts_its_facings() {
        // A box's top and side (piece 1) standing on a floor (piece 0), keys interleaved.
        let mut pts = (Vec::new(), Vec::new());
        strip(Vec3::new(0.0, -1.0, 0.0), Vec3::X, Vec3::Z, Vec3::Y, &mut pts); // floor
        strip(Vec3::new(-1.0, 0.0, 0.0), Vec3::X, Vec3::Z, Vec3::Y, &mut pts); // top
        strip(Vec3::new(0.0, -1.0, 0.0), Vec3::Y, Vec3::Z, Vec3::X, &mut pts); // side
        let n = pts.0.len() as u32;
        let piece: Vec<u32> = (0..n).map(|i| u32::from(i >= 400)).collect();
        let r = vec![0.02; n as usize];
        let mut order: Vec<(u64, u32)> = (0..n).map(|i| (u64::from((i % 400) * 3 + i / 400), i)).collect();
        order.sort_unstable();
        assert_eq!(
            part_nodes(&mut order, &pts.0, &pts.1, &r, Some(&piece), 8, MORTON_LEVELS),
            Parted { by_piece: 1, by_facing: 1 }
        );
        assert!(order.windows(2).all(|w| w[0] < w[1]));
        // The root's digit is the piece's rank; the box's next digit is its facing.
        let digit = |k: u64, level: u32| (k >> (3 * (MORTON_LEVELS - 1 - level))) & 7;
        assert!(order.iter().all(|&(k, i)| digit(k, 0) == u64::from(piece[i as usize])));
        for &(k, i) in &order {
            if piece[i as usize] == 1 {
                assert_eq!(digit(k, 1), u64::from(facing(pts.1[i as usize])));
            }
        }
        // A floor (piece 0) reaching across two octants, with four small pieces in each:
        // the root holds nine and splits in space; each octant parts out its four whole
        // pieces, and the floor's share there is the fifth group, never mixed with them.
        let octant = |i: u32| u64::from(pts.0[i as usize].x > 0.5 || (i >= 400 && pts.0[i as usize].z > 0.5));
        let nine: Vec<u32> = (0..n).map(|i| if i < 400 { 0 } else { 1 + i % 4 + 4 * octant(i) as u32 }).collect();
        let mut keys: Vec<(u64, u32)> =
            (0..n).map(|i| ((octant(i) << (3 * (MORTON_LEVELS - 1))) | u64::from(i), i)).collect();
        keys.sort_unstable();
        assert_eq!(part_nodes(&mut keys, &pts.0, &pts.1, &r, Some(&nine), 8, MORTON_LEVELS).by_piece, 2);
        for &(k, i) in &keys {
            let group = digit(k, 1);
            assert_eq!(group == 4, nine[i as usize] == 0, "surfel {i} (piece {}) in group {group}", nine[i as usize]);
        }
        // Nine pieces in one node: split in space first (no node parts them at the root).
        let nine: Vec<u32> = (0..n).map(|i| i % 9).collect();
        let mut keys: Vec<(u64, u32)> = (0..n).map(|i| (u64::from(i), i)).collect();
        assert_eq!(part_nodes(&mut keys, &pts.0, &pts.1, &r, Some(&nine), 8, MORTON_LEVELS), Parted::default());
        // Without pieces, all is one piece: its facings decide at the root, and only there
        // (the step is no convex piece: its floor stands in front of the riser).
        let mut corner = (Vec::new(), Vec::new());
        strip(Vec3::ZERO, Vec3::X, Vec3::Z, Vec3::Y, &mut corner);
        strip(Vec3::ZERO, Vec3::Y, Vec3::Z, Vec3::X, &mut corner);
        let mut keys: Vec<(u64, u32)> = (0..800).map(|i| (u64::from(i), i)).collect();
        assert_eq!(part_nodes(&mut keys, &corner.0, &corner.1, &r, None, 8, MORTON_LEVELS), Parted::default());
        let mut keys: Vec<(u64, u32)> = (0..n).map(|i| (u64::from(i), i)).collect();
        assert_eq!(part_nodes(&mut keys, &pts.0, &pts.1, &r, None, 8, MORTON_LEVELS), Parted::default());
    }

    #[test]
    fn parting_gives_each_facing_its_own_digit_and_keeps_the_order_sorted() {
        let mut edge = (Vec::new(), Vec::new());
        strip(Vec3::new(-1.0, 0.0, 0.0), Vec3::X, Vec3::Z, Vec3::Y, &mut edge);
        strip(Vec3::new(0.0, -1.0, 0.0), Vec3::Y, Vec3::Z, Vec3::X, &mut edge);
        let r = vec![0.02; edge.0.len()];
        // Keys in no relation to the surfels' order, as Morton codes of two faces meeting
        // at an edge would be.
        let old = |i: u32| crate::rng::mix64(u64::from(i)) >> 1;
        let mut order: Vec<(u64, u32)> = (0..edge.0.len() as u32).map(|i| (old(i), i)).collect();
        order.sort_unstable();
        let parted = part_nodes(&mut order, &edge.0, &edge.1, &r, None, 8, MORTON_LEVELS);
        assert_eq!(parted, Parted { by_piece: 0, by_facing: 1 });
        assert!(order.windows(2).all(|w| w[0] < w[1]));
        // The root parts: its first digit is the facing, +x (0) before +y (2).
        let top = |k: u64| k >> (3 * (MORTON_LEVELS - 1));
        let first_up = order.iter().position(|&(k, _)| top(k) == 2).unwrap();
        assert!(order[..first_up].iter().all(|&(k, i)| top(k) == 0 && edge.1[i as usize] == Vec3::X));
        assert!(order[first_up..].iter().all(|&(k, i)| top(k) == 2 && edge.1[i as usize] == Vec3::Y));
        // Below the facing, every old digit one place down: the octree goes on in space.
        let below = (1u64 << (3 * (MORTON_LEVELS - 1))) - 1;
        assert!(order.iter().all(|&(k, i)| k & below == old(i) >> 3));
    }
}
