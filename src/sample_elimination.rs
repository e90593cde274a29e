//! Weighted sample elimination (Yuksel 2015, "Sample Elimination for Generating Poisson
//! Disk Sample Sets", EG 2015) over points on surfaces, tiled for parallelism.
//!
//! Given M candidates and a target of N < M, every candidate gets the weight
//! w_i = Σ_j (1 − d̂_ij / 2r_max)^α over its neighbours closer than 2·r_max (eq. 2, α = 8),
//! with weight limiting d̂_ij = max(d_ij, 2·r_min), r_min = r_max·(1 − (N/M)^γ)·β,
//! γ = 1.5, β = 0.65 (§3.3); r_max = √(A / (2√3·N)) is the spacing of N points in a
//! hexagonal packing of the surface area A (eq. 5, 2D). The candidate of largest weight
//! is removed and its neighbours' weights lowered, until N remain.
//!
//! Three departures from the paper, all for point clouds of surfaces:
//! - **Normals gate neighbourhood.** Two candidates repel only when their normals agree
//!   (cosine above [`EliminationParams::normal_cosine`]); the two sides of a thin wall,
//!   or the faces meeting at a box edge, each keep their full density, so neither side
//!   gets holes through which light would leak.
//! - **Tiles in eight colours.** Candidates are sorted by the Morton code of their grid
//!   cell (cell size 2·r_max); aligned blocks of 16³ cells are tiles, each eliminated down
//!   to a share of N proportional to its candidate count. Tiles are coloured by the parity
//!   of their coordinates and the colours run one after the other, the tiles of a colour
//!   in parallel (they never touch). A tile sees, in the one-cell halo around it, the
//!   final survivors of tiles already done as fixed neighbours, and the candidates of
//!   tiles not done yet as participants thinned at the same rate (then dropped). So
//!   spacing holds across tile borders and the border bands keep the inside's density
//!   (independent tiles left them at half density, or with pairs far too close).
//! - **Quotas per surface piece.** Sample elimination prefers candidates at the edge of
//!   a surface (they have fewer neighbours), so narrow pieces would keep more than their
//!   share and wide ones less; with equal-area surfels that moves reflected power between
//!   surfaces (measured: the Cornell box floor lost 6 % of its surfels). Each group of
//!   candidates (the triangle they lie on) therefore keeps exactly its share of the tile's
//!   target, by largest remainder, and a candidate whose group is at its quota is never
//!   removed.
//!
//! The result depends only on the candidates, never on the thread count.

use crate::morton;
use glam::Vec3;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU8, Ordering};

/// Cells per tile edge is 2^TILE_LEVELS.
pub const TILE_LEVELS: u32 = 4;
const TILE_SHIFT: u32 = 3 * TILE_LEVELS;
const TILE_CELLS: u32 = 1 << TILE_LEVELS;
/// Tile plus a one-cell halo on every side.
const BLOCK: u32 = TILE_CELLS + 2;

#[derive(Clone, Copy, Debug)]
pub struct EliminationParams {
    /// Spacing radius r_max of the target density.
    pub r_max: f32,
    /// Target count over candidate count, N/M, in (0, 1].
    pub keep_fraction: f32,
    /// Minimum cosine between two candidates' normals for them to repel.
    pub normal_cosine: f32,
}

impl EliminationParams {
    const BETA: f32 = 0.65;
    const GAMMA: f32 = 1.5;

    fn r_min(&self) -> f32 {
        self.r_max * (1.0 - self.keep_fraction.powf(Self::GAMMA)) * Self::BETA
    }
}

/// Candidates sorted by cell key, with the grid that produced the keys.
pub struct CellSortedPoints<'a> {
    /// Morton code of each point's grid cell, ascending.
    pub keys: &'a [u64],
    pub positions: &'a [Vec3],
    /// Group of each point (the triangle it lies on); each group keeps its share.
    pub groups: &'a [u32],
    /// Unit normal of each group, indexed by group id (a group lies on one plane): a
    /// column per group, not per point, which at 10 M surfels is 360 MB less to fill.
    pub group_normals: &'a [Vec3],
}

/// Contiguous runs of equal `key >> TILE_SHIFT`: the tiles, as `[start, end)` ranges.
pub fn tile_ranges(keys: &[u64]) -> Vec<(usize, usize)> {
    // The keys ascend, so each run's end is a binary search away (a scan read every key).
    let mut tiles = Vec::new();
    let mut start = 0;
    while start < keys.len() {
        let tile = keys[start] >> TILE_SHIFT;
        let end = start + keys[start..].partition_point(|&k| k >> TILE_SHIFT == tile);
        tiles.push((start, end));
        start = end;
    }
    tiles
}

/// Per-tile targets that sum to `target` exactly: tile t keeps
/// round(C_t·N/M) − round(C_{t−1}·N/M) of its candidates, C_t the cumulative count.
pub fn tile_targets(tiles: &[(usize, usize)], total: usize, target: usize) -> Vec<usize> {
    let scale = target as f64 / total.max(1) as f64;
    let mut prev = 0usize;
    tiles
        .iter()
        .map(|&(_, end)| {
            let cum = ((end as f64) * scale).round() as usize;
            let cum = cum.min(target);
            let n = cum - prev.min(cum);
            prev = cum;
            n
        })
        .collect()
}

/// Eliminates down to `target` survivors overall; returns the indices of the survivors,
/// ascending. `progress` is called with the number of candidates of each finished tile.
pub fn eliminate(
    points: &CellSortedPoints<'_>,
    target: usize,
    params: &EliminationParams,
    progress: &(dyn Fn(u64) + Sync),
) -> Vec<u32> {
    let tiles = tile_ranges(points.keys);
    let targets = tile_targets(&tiles, points.keys.len(), target);
    let index = TileIndex::new(points.keys, &tiles);
    let state: Vec<AtomicU8> = (0..points.keys.len()).map(|_| AtomicU8::new(UNDECIDED)).collect();
    // Eight colours by tile-coordinate parity: tiles of one colour never touch, so they
    // run in parallel; each sees the final survivors of the colours before it.
    for colour in 0..8u32 {
        let of_colour: Vec<usize> = (0..tiles.len()).filter(|&t| tile_colour(index.tile_keys[t]) == colour).collect();
        of_colour.par_iter().for_each_init(TileWork::default, |work, &t| {
            work.run(points, &index, &state, t, targets[t], params);
            progress((tiles[t].1 - tiles[t].0) as u64);
        });
    }
    (0..points.keys.len() as u32).filter(|&i| state[i as usize].load(Ordering::Relaxed) == KEPT).collect()
}

const UNDECIDED: u8 = 0;
const KEPT: u8 = 1;
const REMOVED: u8 = 2;

fn tile_colour(tile_key: u64) -> u32 {
    let c = morton::decode(tile_key << TILE_SHIFT);
    ((c[0] >> TILE_LEVELS) & 1) | (((c[1] >> TILE_LEVELS) & 1) << 1) | (((c[2] >> TILE_LEVELS) & 1) << 2)
}

/// Sorted tile keys and their ranges: finds any cell's candidates in two short searches.
struct TileIndex<'a> {
    keys: &'a [u64],
    tile_keys: Vec<u64>,
    tiles: Vec<(usize, usize)>,
}

impl<'a> TileIndex<'a> {
    fn new(keys: &'a [u64], tiles: &[(usize, usize)]) -> Self {
        TileIndex {
            keys,
            tile_keys: tiles.iter().map(|&(s, _)| keys[s] >> TILE_SHIFT).collect(),
            tiles: tiles.to_vec(),
        }
    }

    /// The tile holding global cell `c`, if any has candidates.
    fn tile_of(&self, c: [u32; 3]) -> Option<usize> {
        self.tile_keys.binary_search(&(morton::encode(c[0], c[1], c[2]) >> TILE_SHIFT)).ok()
    }

    /// `[lo, hi)` of the candidates in global cell `c`, which lies in tile `t`.
    fn cell_range_in(&self, t: usize, c: [u32; 3]) -> (usize, usize) {
        let key = morton::encode(c[0], c[1], c[2]);
        let (s, e) = self.tiles[t];
        let run = &self.keys[s..e];
        let lo = run.partition_point(|&k| k < key);
        let hi = lo + run[lo..].iter().take_while(|&&k| k == key).count();
        (s + lo, s + hi)
    }
}

/// Block slot of a cell not looked up yet, and of one outside the block.
const UNRESOLVED: (u32, u32) = (u32::MAX, u32::MAX);

#[inline]
fn slot(local: [u32; 3]) -> usize {
    ((local[2] * BLOCK + local[1]) * BLOCK + local[0]) as usize
}

/// Buffers for one tile's elimination, reused from tile to tile by each worker so that
/// the hot loop allocates (and page-faults) nothing.
#[derive(Default)]
struct TileWork {
    /// Global index of each participant: the tile's own first, then the halo's.
    global: Vec<u32>,
    /// `[first, end)` of participant ids per block cell, [`UNRESOLVED`] if not looked up.
    slots: Vec<(u32, u32)>,
    occupied: Vec<usize>,
    pos: Vec<Vec3>,
    nrm: Vec<Vec3>,
    /// Pairs in reach of each other, with their squared distance.
    pairs: Vec<(u32, u32, f32)>,
    nbr_start: Vec<u32>,
    fill: Vec<u32>,
    nbrs: Vec<(u32, f32)>,
    weight: Vec<f32>,
    group: Vec<u32>,
    quota: Vec<u32>,
    alive_in_group: Vec<u32>,
    alive: Vec<bool>,
    queue: BucketQueue,
}

impl TileWork {
    /// Eliminates within tile `t` and records the outcome in `state`. In the halo cells
    /// its candidates touch, survivors of tiles already done are fixed neighbours and
    /// candidates of tiles not done yet take part (thinned at the same rate, then
    /// dropped), so that the tile's edge sees neighbours as dense as its inside does.
    fn run(
        &mut self,
        points: &CellSortedPoints<'_>,
        index: &TileIndex<'_>,
        state: &[AtomicU8],
        t: usize,
        target: usize,
        params: &EliminationParams,
    ) {
        let (start, end) = index.tiles[t];
        let m = end - start;
        if target >= m || target == 0 {
            let verdict = if target > 0 { KEPT } else { REMOVED };
            state[start..end].iter().for_each(|s| s.store(verdict, Ordering::Relaxed));
            return;
        }
        self.gather(points, index, state, t);
        self.weigh(params);

        // Quotas: the tile's groups share its target; undecided halo candidates are
        // thinned at the tile's rate; fixed survivors of finished tiles always stay.
        group_quotas(&points.groups[start..end], target, &mut self.group, &mut self.quota);
        let (open_group, fixed_group) = (self.quota.len() as u32, self.quota.len() as u32 + 1);
        let (mut open, mut fixed) = (0u32, 0u32);
        for &g in &self.global[m..] {
            if state[g as usize].load(Ordering::Relaxed) == KEPT {
                self.group.push(fixed_group);
                fixed += 1;
            } else {
                self.group.push(open_group);
                open += 1;
            }
        }
        self.quota.push((f64::from(open) * f64::from(params.keep_fraction)).round() as u32);
        self.quota.push(fixed);
        let keep = target + (self.quota[open_group as usize] + fixed) as usize;
        self.eliminate(keep);
        for i in 0..m {
            state[start + i].store(if self.alive[i] { KEPT } else { REMOVED }, Ordering::Relaxed);
        }
    }

    /// The tile's candidates (ids 0..m, in cell runs) and, after them, those of every
    /// halo cell next to an occupied cell, minus removed ones.
    #[inline(never)]
    fn gather(&mut self, points: &CellSortedPoints<'_>, index: &TileIndex<'_>, state: &[AtomicU8], t: usize) {
        let (start, end) = index.tiles[t];
        let base = morton::decode(index.tile_keys[t] << TILE_SHIFT);
        self.global.clear();
        self.global.extend(start as u32..end as u32);
        self.slots.clear();
        self.slots.resize((BLOCK * BLOCK * BLOCK) as usize, UNRESOLVED);
        for z in 1..=TILE_CELLS {
            for y in 1..=TILE_CELLS {
                let row = slot([1, y, z]);
                self.slots[row..row + TILE_CELLS as usize].fill((0, 0));
            }
        }
        self.occupied.clear();
        // The 27 tiles around this one (itself in the middle), looked up once.
        let tile_base = [base[0] >> TILE_LEVELS, base[1] >> TILE_LEVELS, base[2] >> TILE_LEVELS];
        let mut around = [None; 27];
        for (k, a) in around.iter_mut().enumerate() {
            let d = [(k % 3) as i64 - 1, ((k / 3) % 3) as i64 - 1, (k / 9) as i64 - 1];
            let tc: Vec<i64> = (0..3).map(|i| i64::from(tile_base[i]) + d[i]).collect();
            if tc.iter().all(|&v| v >= 0 && v <= i64::from(morton::MAX_COORD >> TILE_LEVELS)) {
                *a = index.tile_of([
                    (tc[0] as u32) << TILE_LEVELS,
                    (tc[1] as u32) << TILE_LEVELS,
                    (tc[2] as u32) << TILE_LEVELS,
                ]);
            }
        }
        let mut i = start;
        while i < end {
            let mut j = i + 1;
            while j < end && points.keys[j] == points.keys[i] {
                j += 1;
            }
            let c = morton::decode(points.keys[i]);
            let s = slot([c[0] + 1 - base[0], c[1] + 1 - base[1], c[2] + 1 - base[2]]);
            self.slots[s] = ((i - start) as u32, (j - start) as u32);
            self.occupied.push(s);
            i = j;
        }
        for k in 0..self.occupied.len() {
            let s = self.occupied[k] as u32;
            let (lx, ly, lz) = (s % BLOCK, (s / BLOCK) % BLOCK, s / (BLOCK * BLOCK));
            if (2..TILE_CELLS).contains(&lx) && (2..TILE_CELLS).contains(&ly) && (2..TILE_CELLS).contains(&lz) {
                continue; // no halo cell within reach
            }
            for dz in 0..3 {
                for dy in 0..3 {
                    for dx in 0..3 {
                        let l = [lx + dx - 1, ly + dy - 1, lz + dz - 1];
                        let ns = slot(l);
                        if self.slots[ns] != UNRESOLVED {
                            continue;
                        }
                        // Which of the 27 tiles the halo cell is in: block coordinate 0 is
                        // the tile before, 1..=16 this one, 17 the one after.
                        let side = |v: u32| {
                            if v == 0 {
                                0
                            } else if v > TILE_CELLS {
                                2
                            } else {
                                1
                            }
                        };
                        let k = side(l[0]) + 3 * side(l[1]) + 9 * side(l[2]);
                        let (lo, hi) = match around[k] {
                            Some(nt) => {
                                let c = [l[0] + base[0] - 1, l[1] + base[1] - 1, l[2] + base[2] - 1];
                                index.cell_range_in(nt, c)
                            }
                            None => (0, 0),
                        };
                        let first = self.global.len() as u32;
                        // Removed candidates of finished tiles are gone; their survivors stay.
                        self.global.extend(
                            (lo as u32..hi as u32).filter(|&g| state[g as usize].load(Ordering::Relaxed) != REMOVED),
                        );
                        self.slots[ns] = (first, self.global.len() as u32);
                        if self.global.len() as u32 > first {
                            self.occupied.push(ns);
                        }
                    }
                }
            }
        }
        self.pos.clear();
        self.pos.extend(self.global.iter().map(|&g| points.positions[g as usize]));
        self.nrm.clear();
        self.nrm.extend(self.global.iter().map(|&g| points.group_normals[points.groups[g as usize] as usize]));
    }

    /// Neighbour lists and weight sums among the participants. Each pair is measured
    /// once (a cell against itself and its 13 forward neighbours) and entered in both
    /// participants' lists.
    #[inline(never)]
    fn weigh(&mut self, params: &EliminationParams) {
        let total = self.pos.len();
        let two_r_max = 2.0 * params.r_max;
        let r2 = two_r_max * two_r_max;
        let inv = 1.0 / two_r_max;
        let limited = 2.0 * params.r_min() * inv;
        let cos = params.normal_cosine;
        // (1 − d̂/2r_max)^α with d̂ = max(d, 2 r_min), α = 8.
        let weight = |d2: f32| {
            let x = 1.0 - (d2.sqrt() * inv).max(limited);
            let x2 = x * x;
            let x4 = x2 * x2;
            x4 * x4
        };
        let (pos, nrm, pairs) = (&self.pos, &self.nrm, &mut self.pairs);
        // Every tested pair is written and the count advanced by the test's outcome, so
        // the loop has no branch to mispredict (a third of the tests pass, at random).
        // `pairs` is kept long enough for every test of the next cell pair.
        let mut found = 0usize;
        let room = |pairs: &mut Vec<(u32, u32, f32)>, found: usize, tests: usize| {
            let needed = found + tests;
            if pairs.len() < needed {
                pairs.resize(needed.max(2 * pairs.len()), (0, 0, 0.0));
            }
        };
        let test = |pairs: &mut [(u32, u32, f32)], found: &mut usize, a: u32, b: u32| {
            let d2 = pos[a as usize].distance_squared(pos[b as usize]);
            let pass = (d2 < r2) & (nrm[a as usize].dot(nrm[b as usize]) >= cos);
            pairs[*found] = (a, b, d2);
            *found += usize::from(pass);
        };
        for &s in &self.occupied {
            let s = s as u32;
            let (lx, ly, lz) = (s % BLOCK, (s / BLOCK) % BLOCK, s / (BLOCK * BLOCK));
            let (a0, a1) = self.slots[s as usize];
            let run = (a1 - a0) as usize;
            room(pairs, found, run * run / 2);
            for a in a0..a1 {
                for b in a + 1..a1 {
                    test(pairs, &mut found, a, b);
                }
            }
            for (dx, dy, dz) in FORWARD {
                let l = [lx as i32 + dx, ly as i32 + dy, lz as i32 + dz];
                if l.iter().any(|&v| v < 0 || v >= BLOCK as i32) {
                    continue;
                }
                let (b0, b1) = self.slots[slot([l[0] as u32, l[1] as u32, l[2] as u32])];
                if (b0, b1) == UNRESOLVED {
                    continue;
                }
                room(pairs, found, (a1 - a0) as usize * (b1 - b0) as usize);
                for a in a0..a1 {
                    for b in b0..b1 {
                        test(pairs, &mut found, a, b);
                    }
                }
            }
        }
        pairs.truncate(found);
        // Both directions of every pair into per-participant lists (counting sort).
        self.nbr_start.clear();
        self.nbr_start.resize(total + 1, 0);
        for &(a, b, _) in pairs.iter() {
            self.nbr_start[a as usize + 1] += 1;
            self.nbr_start[b as usize + 1] += 1;
        }
        for i in 0..total {
            self.nbr_start[i + 1] += self.nbr_start[i];
        }
        self.fill.clear();
        self.fill.extend_from_slice(&self.nbr_start[..total]);
        self.nbrs.clear();
        self.nbrs.resize(2 * pairs.len(), (0, 0.0));
        self.weight.clear();
        self.weight.resize(total, 0.0);
        for &(a, b, d2) in pairs.iter() {
            let wt = weight(d2);
            let (a, b) = (a as usize, b as usize);
            self.nbrs[self.fill[a] as usize] = (b as u32, wt);
            self.fill[a] += 1;
            self.nbrs[self.fill[b] as usize] = (a as u32, wt);
            self.fill[b] += 1;
            self.weight[a] += wt;
            self.weight[b] += wt;
        }
    }

    /// Greedy removal of the heaviest participant until `keep` remain, never taking a
    /// group below its quota; leaves who is alive in `self.alive`.
    #[inline(never)]
    fn eliminate(&mut self, keep: usize) {
        let total = self.weight.len();
        self.alive_in_group.clear();
        self.alive_in_group.resize(self.quota.len(), 0);
        for &g in &self.group {
            self.alive_in_group[g as usize] += 1;
        }
        self.queue.reset(&self.weight);
        self.alive.clear();
        self.alive.resize(total, true);
        let mut alive_count = total;
        while alive_count > keep {
            let Some(li) = self.queue.pop() else { break };
            let li = li as usize;
            let g = self.group[li] as usize;
            if self.alive_in_group[g] <= self.quota[g] {
                // The group is at its quota for good (counts only fall): it stays.
                continue;
            }
            self.alive[li] = false;
            alive_count -= 1;
            self.alive_in_group[g] -= 1;
            for &(lj, wj) in &self.nbrs[self.nbr_start[li] as usize..self.nbr_start[li + 1] as usize] {
                let lj = lj as usize;
                if self.alive[lj] {
                    self.weight[lj] -= wj;
                    self.queue.lowered(lj as u32, self.weight[lj]);
                }
            }
        }
    }
}

/// The 13 cell offsets after (0, 0, 0) in (z, y, x) order: with the cell itself they
/// cover each neighbouring pair of the 27-cell stencil exactly once.
const FORWARD: [(i32, i32, i32); 13] = [
    (1, 0, 0),
    (-1, 1, 0),
    (0, 1, 0),
    (1, 1, 0),
    (-1, -1, 1),
    (0, -1, 1),
    (1, -1, 1),
    (-1, 0, 1),
    (0, 0, 1),
    (1, 0, 1),
    (-1, 1, 1),
    (0, 1, 1),
    (1, 1, 1),
];

/// A monotone max-priority queue over weights that only ever decrease: buckets by the
/// top bits of the f32 weight (non-negative floats order as their bit patterns, so the
/// buckets are logarithmic, 2^-7 ≈ 0.8 % wide), each an intrusive doubly linked LIFO
/// list. Lowering a weight moves one id between lists in O(1), against a sift through
/// a heap; ids whose weights agree to within a bucket leave last-in first-out.
#[derive(Default)]
struct BucketQueue {
    head: Vec<u32>,
    next: Vec<u32>,
    prev: Vec<u32>,
    /// Bucket of each id, or `NONE` once popped.
    bucket_of: Vec<u32>,
    base: u32,
    top: usize,
}

const NONE: u32 = u32::MAX;

impl BucketQueue {
    const SHIFT: u32 = 16;

    #[inline]
    fn key(w: f32) -> u32 {
        w.max(0.0).to_bits() >> Self::SHIFT
    }

    fn reset(&mut self, weights: &[f32]) {
        let n = weights.len();
        let (lo, hi) = weights.iter().fold((u32::MAX, 0), |(lo, hi), &w| (lo.min(Self::key(w)), hi.max(Self::key(w))));
        self.base = lo.min(hi);
        self.head.clear();
        self.head.resize((hi.max(lo) - self.base + 1) as usize, NONE);
        self.next.clear();
        self.next.resize(n, NONE);
        self.prev.clear();
        self.prev.resize(n, NONE);
        self.bucket_of.clear();
        self.bucket_of.resize(n, NONE);
        for (i, &w) in weights.iter().enumerate() {
            self.push(i as u32, Self::key(w) - self.base);
        }
        self.top = self.head.len() - 1;
    }

    #[inline]
    fn push(&mut self, id: u32, b: u32) {
        let h = self.head[b as usize];
        self.next[id as usize] = h;
        self.prev[id as usize] = NONE;
        if h != NONE {
            self.prev[h as usize] = id;
        }
        self.head[b as usize] = id;
        self.bucket_of[id as usize] = b;
    }

    #[inline]
    fn unlink(&mut self, id: u32) {
        let (p, n) = (self.prev[id as usize], self.next[id as usize]);
        if p == NONE {
            self.head[self.bucket_of[id as usize] as usize] = n;
        } else {
            self.next[p as usize] = n;
        }
        if n != NONE {
            self.prev[n as usize] = p;
        }
        self.bucket_of[id as usize] = NONE;
    }

    /// The id with (about) the largest weight, removed from the queue.
    fn pop(&mut self) -> Option<u32> {
        while self.head[self.top] == NONE {
            if self.top == 0 {
                return None;
            }
            self.top -= 1;
        }
        let id = self.head[self.top];
        self.unlink(id);
        Some(id)
    }

    /// `id`'s weight fell to `w`.
    #[inline]
    fn lowered(&mut self, id: u32, w: f32) {
        let current = self.bucket_of[id as usize];
        let b = Self::key(w).max(self.base) - self.base;
        if current != NONE && b < current {
            self.unlink(id);
            self.push(id, b);
        }
    }
}

/// Local group index of each point and each group's quota: `target` split over the
/// groups in proportion to their sizes by largest remainder (ties to the lower group id),
/// so the quotas sum to `target` exactly.
fn group_quotas(groups: &[u32], target: usize, local: &mut Vec<u32>, quota: &mut Vec<u32>) {
    let mut ids: Vec<u32> = groups.to_vec();
    ids.sort_unstable();
    ids.dedup();
    local.clear();
    local.extend(groups.iter().map(|g| ids.partition_point(|x| x < g) as u32));
    let mut size = vec![0u64; ids.len()];
    for &l in local.iter() {
        size[l as usize] += 1;
    }
    let m = groups.len() as u64;
    let t = target as u64;
    quota.clear();
    quota.extend(size.iter().map(|&c| (c * t / m) as u32));
    let assigned: u64 = quota.iter().map(|&q| u64::from(q)).sum();
    let mut by_remainder: Vec<usize> = (0..ids.len()).collect();
    by_remainder.sort_by_key(|&g| (std::cmp::Reverse(size[g] * t % m), g));
    for &g in by_remainder.iter().take((t - assigned) as usize) {
        quota[g] += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    /// Random points on the unit square z = 0, cell-sorted, as the surfelizer makes them.
    fn square_points(m: usize, cell: f32, seed: u64) -> (Vec<u64>, Vec<Vec3>) {
        let mut rng = Pcg32::new(seed, 1);
        let mut pts: Vec<(u64, Vec3)> = (0..m)
            .map(|_| {
                let p = Vec3::new(rng.next_f32(), rng.next_f32(), 0.0);
                let c = (p / cell).as_uvec3();
                (morton::encode(c.x, c.y, c.z), p)
            })
            .collect();
        pts.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.x.total_cmp(&b.1.x)));
        let keys = pts.iter().map(|p| p.0).collect();
        let positions = pts.iter().map(|p| p.1).collect();
        (keys, positions)
    }

    /// Group 0 for every point, facing +z.
    const ONE_GROUP_UP: [Vec3; 1] = [Vec3::Z];

    fn min_distance(points: &[Vec3]) -> f32 {
        let mut best = f32::INFINITY;
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                best = best.min(points[i].distance(points[j]));
            }
        }
        best
    }

    #[test]
    fn keeps_exactly_the_target_with_poisson_disk_spacing() {
        let n = 2000;
        let m = 4 * n;
        let r_max = (1.0 / (2.0 * 3f32.sqrt() * n as f32)).sqrt();
        let params = EliminationParams { r_max, keep_fraction: 0.25, normal_cosine: 0.5 };
        let (keys, positions) = square_points(m, 2.0 * r_max, 3);
        let groups = vec![0; m];
        let pts =
            CellSortedPoints { keys: &keys, positions: &positions, groups: &groups, group_normals: &ONE_GROUP_UP };
        assert!(tile_ranges(&keys).len() > 1, "the test must cross tile borders");
        let kept = eliminate(&pts, n, &params, &|_| {});
        assert_eq!(kept.len(), n);
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        let chosen: Vec<Vec3> = kept.iter().map(|&i| positions[i as usize]).collect();
        // Points are 2·r_max apart in the densest packing; Yuksel reports a relative
        // radius (half the minimum distance over r_max) near 0.75 from 5x random
        // candidates. Measured here: 0.64 at 4x; 2000 random points reach 0.01.
        let dmin = min_distance(&chosen);
        assert!(dmin > 1.1 * r_max, "min distance {dmin} vs r_max {r_max}");
        let (_, random) = square_points(n, 1.0, 4);
        assert!(min_distance(&random) < 0.1 * r_max);
    }

    #[test]
    fn opposite_normals_do_not_thin_each_other() {
        // Two coincident layers with opposite normals (a wall of zero thickness): each
        // keeps its own half of the target, as if alone.
        let n = 500;
        let r_max = (1.0 / (2.0 * 3f32.sqrt() * n as f32)).sqrt();
        let (keys, positions) = square_points(4 * n, 2.0 * r_max, 9);
        let mut layered: Vec<(u64, Vec3, Vec3)> = keys
            .iter()
            .zip(&positions)
            .enumerate()
            .map(|(i, (&k, &p))| (k, p, if i % 2 == 0 { Vec3::Z } else { -Vec3::Z }))
            .collect();
        layered.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.x.total_cmp(&b.1.x)));
        let keys: Vec<u64> = layered.iter().map(|l| l.0).collect();
        let positions: Vec<Vec3> = layered.iter().map(|l| l.1).collect();
        let normals: Vec<Vec3> = layered.iter().map(|l| l.2).collect();
        let params = EliminationParams { r_max: r_max * 2f32.sqrt(), keep_fraction: 0.25, normal_cosine: 0.5 };
        // One group per layer (its normal), as surfelize groups candidates by triangle.
        let groups: Vec<u32> = normals.iter().map(|n| u32::from(n.z < 0.0)).collect();
        let group_normals = [Vec3::Z, -Vec3::Z];
        let pts =
            CellSortedPoints { keys: &keys, positions: &positions, groups: &groups, group_normals: &group_normals };
        let kept = eliminate(&pts, n, &params, &|_| {});
        let up: Vec<Vec3> =
            kept.iter().filter(|&&i| normals[i as usize].z > 0.0).map(|&i| positions[i as usize]).collect();
        let down: Vec<Vec3> =
            kept.iter().filter(|&&i| normals[i as usize].z < 0.0).map(|&i| positions[i as usize]).collect();
        assert!((up.len() as i64 - down.len() as i64).abs() < 40, "{} vs {}", up.len(), down.len());
        // Each layer is spaced as if alone (1.1·√2·r_max apart), and the two overlap
        // freely: an up and a down survivor closer than ½ r_max, which a gate letting the
        // layers repel would forbid (their survivors would all be 1.1 r_max apart).
        assert!(min_distance(&up) > 1.3 * r_max && min_distance(&down) > 1.3 * r_max);
        let across = up.iter().flat_map(|a| down.iter().map(move |b| a.distance(*b))).fold(f32::INFINITY, f32::min);
        assert!(across < 0.5 * r_max, "nearest up-down pair {across} against r_max {r_max}");
    }

    #[test]
    fn a_narrow_strip_keeps_its_share_of_area() {
        // A unit square (group 0) and, 0.02 beyond its edge in the same plane, a 1 x 0.05
        // strip (group 1): every strip candidate is a boundary candidate.
        let n = 2100;
        let mut rng = Pcg32::new(5, 2);
        let r_max = (1.05 / (2.0 * 3f32.sqrt() * n as f32)).sqrt();
        let cell = 2.0 * r_max;
        let mut pts: Vec<(u64, Vec3, u32)> = (0..4 * n)
            .map(|i| {
                let (p, g) = if i % 21 == 0 {
                    (Vec3::new(rng.next_f32(), 1.02 + 0.05 * rng.next_f32(), 0.0), 1)
                } else {
                    (Vec3::new(rng.next_f32(), rng.next_f32(), 0.0), 0)
                };
                let c = (p / cell).as_uvec3();
                (morton::encode(c.x, c.y, c.z), p, g)
            })
            .collect();
        pts.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.x.total_cmp(&b.1.x)));
        let keys: Vec<u64> = pts.iter().map(|p| p.0).collect();
        let positions: Vec<Vec3> = pts.iter().map(|p| p.1).collect();
        let groups: Vec<u32> = pts.iter().map(|p| p.2).collect();
        let strip_candidates = groups.iter().filter(|&&g| g == 1).count();
        let params = EliminationParams { r_max, keep_fraction: 0.25, normal_cosine: 0.5 };
        let group_normals = [Vec3::Z, Vec3::Z];
        let pts =
            CellSortedPoints { keys: &keys, positions: &positions, groups: &groups, group_normals: &group_normals };
        let kept = eliminate(&pts, n, &params, &|_| {});
        let strip = kept.iter().filter(|&&i| groups[i as usize] == 1).count();
        // Quotas are per tile, so rounding can move one surfel per tile the strip crosses.
        let tiles = tile_ranges(&keys).len();
        let expected = strip_candidates as f64 / 4.0;
        assert!((strip as f64 - expected).abs() <= tiles as f64, "strip kept {strip}, expected {expected}");
    }

    #[test]
    fn quotas_sum_to_the_target_in_proportion() {
        let (mut local, mut quota) = (Vec::new(), Vec::new());
        group_quotas(&[7, 7, 7, 3, 3, 9], 3, &mut local, &mut quota);
        assert_eq!(local, vec![1, 1, 1, 0, 0, 2]);
        assert_eq!(quota.iter().sum::<u32>(), 3);
        assert_eq!(quota, vec![1, 2, 0]);
    }

    #[test]
    fn no_seams_at_tile_borders() {
        // Survivor density in the r_max-wide bands at tile borders matches the inside
        // (independent tiles gave 0.5 there), and spacing holds across borders.
        let n = 12_000;
        let r_max = (1.0 / (2.0 * 3f32.sqrt() * n as f32)).sqrt();
        let (keys, positions) = square_points(4 * n, 2.0 * r_max, 8);
        let groups = vec![0; keys.len()];
        let params = EliminationParams { r_max, keep_fraction: 0.25, normal_cosine: 0.5 };
        let pts =
            CellSortedPoints { keys: &keys, positions: &positions, groups: &groups, group_normals: &ONE_GROUP_UP };
        let kept = eliminate(&pts, n, &params, &|_| {});
        let tile = 16.0 * 2.0 * r_max;
        let mut bins = [0f32; 32];
        for &i in &kept {
            let p = positions[i as usize];
            if p.x < 5.0 * tile {
                bins[((p.x / tile).fract() * 32.0) as usize] += 1.0;
            }
        }
        let inside = bins[4..28].iter().sum::<f32>() / 24.0;
        for b in [bins[0], bins[31]] {
            assert!((b / inside - 1.0).abs() < 0.2, "border band {b} vs inside {inside}: {bins:?}");
        }
        let chosen: Vec<Vec3> = kept.iter().map(|&i| positions[i as usize]).collect();
        assert!(min_distance(&chosen) > 1.1 * r_max);
    }

    #[test]
    fn tile_targets_sum_exactly() {
        let tiles = vec![(0, 3), (3, 10), (10, 11), (11, 40)];
        let t = tile_targets(&tiles, 40, 10);
        assert_eq!(t.iter().sum::<usize>(), 10);
        assert_eq!(tile_targets(&tiles, 40, 40), vec![3, 7, 1, 29]);
    }
}
