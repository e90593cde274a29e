//! Turning triangles into a point cloud of surfels (oriented disks).
//!
//! 1. Every triangle gets candidates in proportion to its area: triangle i receives
//!    ⌊S_i·λ + u⌋ − ⌊S_{i−1}·λ + u⌋ of them (S the running area sum, λ = M/A, one
//!    random offset u), so the count is exact and each triangle gets the floor or ceiling
//!    of its share. Within a triangle they are R2 points (randomly shifted) mapped by the
//!    low-distortion square→triangle map ([`crate::sampling`]), i.e. stratified.
//!    Where faces coincide (one face given twice, triangulated differently: same plane,
//!    same facing, overlapping; [`triangle::plane_overlaps`]), the later face's
//!    candidates inside the earlier one are dropped and the overlap's area is counted
//!    once, so such a region is sampled and weighted like any other. Where two solids
//!    touch (faces back to back in one plane, [`triangle::contact_pairs`]), the face
//!    that looks into a closed solid (the floor under a box) gives way there and A
//!    leaves it out: it can be seen from nowhere.
//! 2. Weighted sample elimination ([`crate::sample_elimination`]) thins M = k·N
//!    candidates (k = `candidate_ratio`) to N with Poisson-disk spacing.
//!    Survivors inside a closed solid (every probe from them meets the back of a
//!    one-sided face: the floor under a box sunk into it) go, each with its A/N, so that
//!    the count ends short of N.
//! 3. Each survivor becomes a surfel of area A/N (equal-area disks whose areas sum to the
//!    surface area less the buried share, as in Christensen 2008 §3), with the
//!    interpolated shading normal, the triangle's material and that material's reflectance — for a textured material the
//!    texture's mean over the surfel's disk ([`Shading::surfel_reflectance`]), not a point
//!    sample. Candidates on parts a cut-out mask removes are dropped before step 2, and the
//!    count and disk area follow the area that remains.
//!
//! Output order is the Morton order of the surfels' grid cells. The result is a pure
//! function of the triangles, the materials (their cut-outs in the ray caster, if one is
//! given) and the parameters.

use crate::Rgb;
use crate::material::Material;
use crate::morton;
use crate::progress::Progress;
use crate::raycast::RayCaster;
use crate::rng::{Pcg32, mix64};
use crate::sample_elimination::{self, CellSortedPoints, EliminationParams};
use crate::sampling::{r2, square_to_triangle};
use crate::scene::Triangles;
use crate::texture::Shading;
use crate::triangle;
use glam::{Vec2, Vec3};
use rayon::prelude::*;

/// Surfels per run of the buried test, which share a hint from probe to probe.
const BURIED_RUN: usize = 256;

/// Upper limit on the surfel count (indices are `u32` downstream).
pub const MAX_SURFELS: u64 = 500_000_000;

/// Most candidates per surfel (the range scene.toml's `candidate_ratio` and
/// surfelize's `--candidate-ratio` accept).
pub const MAX_CANDIDATE_RATIO: f32 = 64.0;

/// Most candidates in all: their indices are `u32`. Checked before any is allocated,
/// so that a count and ratio past it fail at once with a message. (It is not a memory
/// guarantee: at about 40 bytes each in flight, 2 G candidates need 80 GB.)
pub const MAX_CANDIDATES: u64 = 4 * MAX_SURFELS;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SurfelDensity {
    /// Disk radius r: N = round(A / πr²).
    Radius(f32),
    /// Surfel count N (a target: surfels inside solids go after); the radius follows
    /// as √(A / πN).
    Count(u64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfelizeParams {
    pub density: SurfelDensity,
    pub seed: u64,
    /// Candidates per surfel for sample elimination (Yuksel suggests 3–5; with the
    /// stratified candidates here 3 keeps a relative radius of 0.65, 4 of 0.67).
    pub candidate_ratio: f32,
}

impl Default for SurfelizeParams {
    fn default() -> Self {
        SurfelizeParams { density: SurfelDensity::Count(50_000), seed: 1, candidate_ratio: 3.0 }
    }
}

/// The surfel columns, all of the same length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfelColumns {
    pub position: Vec<Vec3>,
    pub normal: Vec<Vec3>,
    pub radius: Vec<f32>,
    pub material: Vec<u32>,
    pub reflectance: Vec<Rgb>,
    /// Index of the triangle the surfel lies on.
    pub triangle: Vec<u32>,
}

/// Borrowed surfel columns (as read from an archive), all of the same length.
#[derive(Clone, Copy, Debug)]
pub struct Surfels<'a> {
    pub position: &'a [Vec3],
    pub normal: &'a [Vec3],
    pub radius: &'a [f32],
    pub material: &'a [u32],
    pub reflectance: &'a [Rgb],
    pub triangle: &'a [u32],
}

impl SurfelColumns {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    pub fn view(&self) -> Surfels<'_> {
        Surfels {
            position: &self.position,
            normal: &self.normal,
            radius: &self.radius,
            material: &self.material,
            reflectance: &self.reflectance,
            triangle: &self.triangle,
        }
    }
}

impl Surfels<'_> {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfelizeStats {
    pub triangles: u64,
    pub candidates: u64,
    pub tiles: u64,
    pub surfels: u64,
    /// Total surface area A that the surfels share: coincident faces counted once,
    /// hidden contacts and cut-away parts left out (buried surfels take their share).
    pub total_area: f64,
    /// Area that coincident faces (one face given twice, triangulated differently)
    /// counted twice, left out of A ([`triangle::coincident_overlap`]).
    pub coincident_area: f64,
    /// Area of faces hidden back to back where a solid stands on them (the floor under
    /// a box), left out of A ([`triangle::contact_pairs`]).
    pub contact_area: f64,
    /// Surfels dropped for lying inside a closed solid ([`buried`]), each with its A/N.
    pub buried: u64,
    /// Radius of every surfel, √(A / πN), N the count before burial.
    pub surfel_radius: f32,
    /// Poisson-disk spacing radius of the target density.
    pub r_max: f32,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SurfelizeError {
    #[error("the scene has no surface area to put surfels on")]
    NoArea,
    #[error("surfel radius {radius} is not a positive finite number")]
    BadRadius { radius: f32 },
    #[error("surfel radius {radius} covers the scene's area {area:.4} with no surfel; use a radius below {max:.4}")]
    RadiusTooLarge { radius: f32, area: f64, max: f64 },
    #[error("{requested} surfels requested; the limit is {MAX_SURFELS} (use a larger radius or a smaller count)")]
    TooMany { requested: u64 },
    #[error("the surfel count must be at least 1")]
    ZeroCount,
    #[error("candidate ratio {0} is outside 1 to {MAX_CANDIDATE_RATIO}")]
    BadCandidateRatio(f32),
    #[error(
        "{surfels} surfels at {ratio} candidates each is {requested} candidates; the limit is {MAX_CANDIDATES} (use a smaller candidate ratio, a larger radius or a smaller count)"
    )]
    TooManyCandidates { surfels: u64, ratio: f32, requested: u64 },
    #[error("triangle {triangle} names material {material}, but there are only {count}")]
    BadMaterial { triangle: usize, material: u32, count: usize },
}

/// Candidate indices `0..total` sorted by `key_of` (stable), with their keys; every key
/// is at most `max_key`.
fn sorted_by_cell(total: usize, max_key: u64, key_of: impl Fn(usize) -> u64 + Sync) -> (Vec<u64>, Vec<u32>) {
    let index_bits = usize::BITS - total.leading_zeros();
    if index_bits + (64 - max_key.leading_zeros()) <= 64 {
        // Key and index packed in one u64 (they nearly always fit): each radix pass moves
        // half the bytes of (key, index) pairs. Indices ascend, so sorting the packed
        // values by their key bits keeps equal keys in index order, as the pairs did.
        let mut packed: Vec<u64> = (0..total).into_par_iter().map(|i| (key_of(i) << index_bits) | i as u64).collect();
        crate::radix_sort::sort_by_key(&mut packed, |&v| v >> index_bits);
        let mask = (1u64 << index_bits) - 1;
        let index = packed.par_iter().map(|&v| (v & mask) as u32).collect();
        // The keys take the packed values' place (one column less to allocate and fault
        // in: 240 MB at 10 M surfels).
        packed.par_iter_mut().for_each(|v| *v >>= index_bits);
        (packed, index)
    } else {
        let mut order: Vec<(u64, u32)> = (0..total).into_par_iter().map(|i| (key_of(i), i as u32)).collect();
        crate::radix_sort::sort_by_key(&mut order, |o| o.0);
        (order.par_iter().map(|o| o.0).collect(), order.par_iter().map(|o| o.1).collect())
    }
}

/// `reflectance(k)` for `k` in `0..count`, computed in the order of `group(k)` (material,
/// triangle) and returned in the order of `k`. Surfels leave elimination in the Morton
/// order of their cells, which interleaves materials and so textures; the footprint
/// averages read texels at random then (measured: most of their time waiting on memory),
/// while a triangle's surfels in a row read neighbouring texels.
fn surfel_reflectances(
    count: usize,
    group: impl Fn(usize) -> (u32, u32) + Sync,
    reflectance: impl Fn(usize) -> Rgb + Sync,
) -> Vec<Rgb> {
    let mut by_group: Vec<(u64, u32)> = (0..count)
        .into_par_iter()
        .map(|k| {
            let (m, t) = group(k);
            ((u64::from(m) << 32) | u64::from(t), k as u32)
        })
        .collect();
    // Ties are in k order (stable), though the result does not depend on it.
    crate::radix_sort::sort_by_key(&mut by_group, |g| g.0);
    let values: Vec<Rgb> = by_group.par_iter().map(|&(_, k)| reflectance(k as usize)).collect();
    let mut out = vec![Rgb::ZERO; count];
    for (&(_, k), &v) in by_group.iter().zip(&values) {
        out[k as usize] = v;
    }
    out
}

/// Whether the ray from `p` (on a face) along `d` meets the back of a one-sided face
/// first: `d` points into a closed solid. Cut-outs count as open where `caster` knows
/// the masks; two-sided faces have no inside. With the triangle the ray met, which as
/// `hint` bounds the next alike ray's search ([`RayCaster::closest_hit_hinted`]).
fn looks_inside(
    caster: &RayCaster<'_>,
    materials: &[Material],
    p: Vec3,
    d: Vec3,
    hint: Option<u32>,
) -> (bool, Option<u32>) {
    let origin = crate::raycast::offset_ray_origin(p, d);
    let met = caster.closest_hit_hinted(origin, d, hint).map(|h| h.triangle);
    let one_sided =
        |t: u32| !materials.get(caster.triangles().material[t as usize] as usize).is_some_and(|m| m.two_sided);
    (met.is_some_and(|t| !caster.faces_ray(t, d) && one_sided(t)), met)
}

/// Whether a surfel at `p` on a face of normal `n` lies inside a closed solid (the floor
/// under a box sunk into it): every probe, along `n` and in two rings of eight at 45°
/// and 80° from it, meets the back of a one-sided face first. Such a surfel is never
/// seen, but it would stand black behind the solid in every microbuffer, as one more
/// layer to share the texels the solid's outline cuts (the Cornell box's large box stands 1 cm into the
/// floor). All must agree, so that a face with its winding flipped (a canopy facing up
/// over the floor), or a gap in a wall, does not cost the surface in front of it its
/// surfels: a hole lets light through, a surfel too many only dims a little.
///
/// `hint` carries the triangle the last normal probe met, from surfel to surfel of a run
/// (neighbours on one face mostly meet the same one): the probe is then a bounded search.
fn buried(caster: &RayCaster<'_>, materials: &[Material], p: Vec3, n: Vec3, hint: &mut Option<u32>) -> bool {
    let (t, b) = crate::sampling::orthonormal_basis(n);
    let inside = |d: Vec3| looks_inside(caster, materials, p, d, None).0;
    // The normal first (it settles almost every surfel), then rings at 45° and 80°.
    let (along_normal, met) = looks_inside(caster, materials, p, n, *hint);
    *hint = met;
    along_normal
        && [(45f32, 0f32), (80.0, 22.5)].into_iter().all(|(polar, turn)| {
            let (sin, cos) = polar.to_radians().sin_cos();
            (0..8).all(|k| {
                let (sa, ca) = (turn + 45.0 * k as f32).to_radians().sin_cos();
                inside(cos * n + sin * (ca * t + sa * b))
            })
        })
}

/// Samples surfels over `tris`; see the module documentation. `caster` (a BVH over the
/// same triangles, in the same order) lets faces hidden where two solids touch, and
/// surfels inside closed solids, give way; without it they stay.
pub fn surfelize(
    tris: Triangles<'_>,
    caster: Option<&RayCaster<'_>>,
    shading: &Shading<'_>,
    params: &SurfelizeParams,
    progress: &dyn Progress,
) -> Result<(SurfelColumns, SurfelizeStats), SurfelizeError> {
    let materials = shading.materials;
    if let Some((t, &m)) = tris.material.iter().enumerate().find(|&(_, &m)| m as usize >= materials.len()) {
        return Err(SurfelizeError::BadMaterial { triangle: t, material: m, count: materials.len() });
    }
    if !(1.0..=MAX_CANDIDATE_RATIO).contains(&params.candidate_ratio) {
        return Err(SurfelizeError::BadCandidateRatio(params.candidate_ratio));
    }
    progress.phase("areas", tris.len() as u64);
    let areas: Vec<f64> =
        tris.positions.par_iter().map(|v| if triangle::is_degenerate(v) { 0.0 } else { triangle::area(v) }).collect();
    let total_area: f64 = areas.iter().sum();
    if !(total_area > 0.0 && total_area.is_finite()) {
        return Err(SurfelizeError::NoArea);
    }
    // A face given twice would get candidates twice (elimination left such a floor 1.7×
    // as dense) and count its area twice in A/N: 22 % too much indirect light in a room
    // whose floor was given twice. Its later copy gives way below, and A counts it once.
    let (coincident, contacts): (Vec<_>, Vec<_>) =
        triangle::plane_overlaps(tris.positions).into_iter().partition(|o| o.same_facing);
    let coincident_area = coincident.iter().map(|o| o.area).sum::<f64>().min(0.5 * total_area);
    let surface_area = total_area - coincident_area;
    let mut target = surfel_count(params.density, surface_area)?;
    let candidates_wanted = ((target as f64) * f64::from(params.candidate_ratio)).ceil() as u64;
    if candidates_wanted > MAX_CANDIDATES {
        return Err(SurfelizeError::TooManyCandidates {
            surfels: target,
            ratio: params.candidate_ratio,
            requested: candidates_wanted,
        });
    }

    // 1. Candidates: counts by systematic sampling of the running area sum.
    let lambda = candidates_wanted as f64 / total_area;
    let offset = (mix64(params.seed) >> 11) as f64 / (1u64 << 53) as f64;
    let mut starts = Vec::with_capacity(areas.len() + 1);
    let mut running = 0.0f64;
    starts.push((offset).floor() as u64);
    for &a in &areas {
        running += a;
        starts.push((running * lambda + offset).floor() as u64);
    }
    let first = starts[0];
    let geometric: Vec<Vec3> =
        tris.positions.par_iter().map(|v| triangle::geometric_normal(v).unwrap_or(Vec3::Z)).collect();
    progress.phase("candidates", tris.len() as u64);
    // Candidate i lies on triangle t with starts[t] <= first + i < starts[t + 1], as the
    // (i − starts[t] + first)-th point of that triangle's sequence; its barycentrics are
    // recomputed from that where needed, so the columns stay 16 bytes per candidate.
    let jitter = |t: usize| {
        let mut rng = Pcg32::for_item(params.seed, &[t as u64]);
        Vec2::new(rng.next_f32(), rng.next_f32())
    };
    let bary_of = |t: usize, i: usize| square_to_triangle(r2(i as u64 + first - starts[t], jitter(t)));
    let total = (starts[tris.len()] - first) as usize;
    let mut cand_position = vec![Vec3::ZERO; total];
    let mut cand_triangle = vec![0u32; total];
    {
        // Each block of triangles writes its candidates into its own slice of the columns.
        let block = 1024;
        let mut pieces: Vec<(&mut [Vec3], &mut [u32])> = Vec::with_capacity(tris.len().div_ceil(block));
        let (mut rest_p, mut rest_t): (&mut [Vec3], &mut [u32]) = (&mut cand_position, &mut cand_triangle);
        for b in (0..tris.len()).step_by(block) {
            let len = (starts[(b + block).min(tris.len())] - starts[b]) as usize;
            let (hp, tp) = std::mem::take(&mut rest_p).split_at_mut(len);
            let (ht, tt) = std::mem::take(&mut rest_t).split_at_mut(len);
            pieces.push((hp, ht));
            (rest_p, rest_t) = (tp, tt);
        }
        pieces.into_par_iter().enumerate().for_each(|(k, (out_p, out_t))| {
            let mut n = 0;
            for t in k * block..((k + 1) * block).min(tris.len()) {
                let shift = jitter(t);
                let v = &tris.positions[t];
                for j in 0..starts[t + 1] - starts[t] {
                    out_p[n] = triangle::interpolate(v, square_to_triangle(r2(j, shift)));
                    out_t[n] = t as u32;
                    n += 1;
                }
            }
            progress.advance((((k + 1) * block).min(tris.len()) - k * block) as u64);
        });
    }
    // Candidates that go: where a later face covers an earlier one, its candidates there
    // give way, so that the region is sampled once, like any other; on the parts a
    // cut-out mask removes, the candidates go and the surface they stood for with them,
    // so the target count and the disk area follow the area that remains.
    let mut removed = vec![false; total];
    // Marks the candidates of each face of `pairs` (face, other) that lie inside one of
    // its others and pass `goes`. Each face's candidates are scanned once, against its
    // others' bounds first (a floor under many boxes); the bounds' slack covers how far
    // apart two planes that plane_overlaps matched may lie (1e-4 in the normal, 1e-6 of
    // the scene's extent in offset).
    let scene_extent =
        tris.positions.iter().flatten().filter(|p| p.is_finite()).fold(0.0f32, |m, p| m.max(p.abs().max_element()));
    // Faces own disjoint runs of candidates and each candidate's fate depends on it
    // alone, so the faces, and a large face's candidates, are scanned in parallel (the
    // contact rays were a serial seventh of Sponza's surfelize) and the marks applied
    // after: the same marks in any order, whatever the thread count.
    let drop_inside = |removed: &mut [bool], pairs: &[(u32, u32)], goes: &(dyn Fn(usize, Vec3) -> bool + Sync)| {
        let mut others_of: std::collections::BTreeMap<u32, Vec<u32>> = std::collections::BTreeMap::new();
        for &(face, other) in pairs {
            others_of.entry(face).or_default().push(other);
        }
        let seen: &[bool] = removed;
        let marked: Vec<Vec<usize>> = others_of
            .par_iter()
            .map(|(face, others)| {
                let t = *face as usize;
                let bounds: Vec<crate::bounds::Aabb> = others
                    .iter()
                    .map(|&f| {
                        let b = crate::bounds::Aabb::from_points(&tris.positions[f as usize]);
                        let slack = Vec3::splat(2e-4 * scene_extent + 1e-5 * b.extent().max_element());
                        crate::bounds::Aabb { min: b.min - slack, max: b.max + slack }
                    })
                    .collect();
                ((starts[t] - first) as usize..(starts[t + 1] - first) as usize)
                    .into_par_iter()
                    .filter(|&i| {
                        let p = cand_position[i];
                        let inside = |(&f, b): (&u32, &crate::bounds::Aabb)| {
                            b.contains(p) && triangle::contains_coplanar(&tris.positions[f as usize], p)
                        };
                        !seen[i] && others.iter().zip(&bounds).any(inside) && goes(t, p)
                    })
                    .collect()
            })
            .collect();
        for i in marked.into_iter().flatten() {
            removed[i] = true;
        }
    };
    // A later coincident face gives way to the earlier one inside its outline.
    let later_first: Vec<(u32, u32)> = coincident.iter().map(|o| (o.later, o.earlier)).collect();
    drop_inside(&mut removed, &later_first, &|_, _| true);
    let mut kept_count = removed.par_iter().filter(|&&r| !r).count();
    let mut total_area = surface_area;
    // Candidates gone for good (hidden contacts, cut-outs) take the surface they stood
    // for with them: the area and the target follow the share of `kept_count` that
    // remains, which this returns.
    let follow_kept = |removed: &[bool], kept_count: &mut usize, total_area: &mut f64, target: &mut u64| {
        let before = *kept_count;
        *kept_count = removed.par_iter().filter(|&&r| !r).count();
        if *kept_count == 0 {
            return Err(SurfelizeError::NoArea);
        }
        let kept = *kept_count as f64 / before.max(1) as f64;
        *total_area *= kept;
        *target = ((*target as f64 * kept).round() as u64).max(1);
        Ok(kept)
    };
    // Two solids touching (a box standing on the floor) have faces back to back in one
    // plane, and the one that looks into a closed solid (the floor under the box) can
    // be seen from nowhere. Its surfels would still crowd every microbuffer texel the
    // contact falls in, one more layer behind the box (black: no light reaches it), and
    // dim what lies beside it. So a face's candidates inside the other go where a ray
    // from them along their normal meets a one-sided back, and the area and target
    // follow what remains, as for cut-outs. The other face stays (the box's bottom):
    // locally a box on a one-sided floor looks the same as a vase on a table top given
    // as two faces back to back, whose underside must stay.
    let mut contact_area = 0.0;
    if let (Some(c), false) = (caster, contacts.is_empty()) {
        let both_ways: Vec<(u32, u32)> =
            contacts.iter().flat_map(|o| [(o.later, o.earlier), (o.earlier, o.later)]).collect();
        drop_inside(&mut removed, &both_ways, &|t, p| looks_inside(c, materials, p, geometric[t], None).0);
        let area_before = total_area;
        follow_kept(&removed, &mut kept_count, &mut total_area, &mut target)?;
        contact_area = area_before - total_area;
    }
    if shading.has_cutouts() {
        removed.par_iter_mut().enumerate().for_each(|(i, r)| {
            if !*r {
                let t = cand_triangle[i] as usize;
                let uv = triangle::interpolate2(&tris.uvs[t], bary_of(t, i));
                *r = shading.cut_out(&materials[tris.material[t] as usize], uv);
            }
        });
        follow_kept(&removed, &mut kept_count, &mut total_area, &mut target)?;
    }

    // 2. Grid cells of size 2·r_max, Morton-sorted; then elimination per tile. The sort
    //    moves (cell, candidate) pairs, packed in 8 bytes where they fit, not the candidates.
    let bounds = cand_position
        .par_iter()
        .zip(&removed)
        .fold(|| crate::bounds::Aabb::EMPTY, |b, (&p, &r)| if r { b } else { b.grown(p) })
        .reduce(|| crate::bounds::Aabb::EMPTY, crate::bounds::Aabb::union);
    let r_max = (total_area / (2.0 * 3f64.sqrt() * target as f64)).sqrt() as f32;
    let extent = bounds.extent().max_element();
    let cell = (2.0 * r_max).max(extent / (morton::MAX_COORD as f32 - 1.0)).max(f32::MIN_POSITIVE);
    progress.phase("sort", total as u64);
    let cell_key = |p: Vec3| {
        // Clamped to [0, MAX_COORD] first, the cast's truncation is the floor (without
        // the libm call `floor` compiles to on baseline x86-64).
        let g = ((p - bounds.min) / cell).max(Vec3::ZERO).min(Vec3::splat(morton::MAX_COORD as f32));
        morton::encode(g.x as u32, g.y as u32, g.z as u32)
    };
    // Removed candidates take a key past every kept one and are cut off after the sort
    // (a filtering collect cost as much as the sort).
    // Past every kept key: the cell key grows with each coordinate, and `bounds` holds
    // the kept candidates.
    let past = cell_key(bounds.max) + 1;
    let (mut keys, mut cand_index) =
        sorted_by_cell(total, past, |i| if removed[i] { past } else { cell_key(cand_position[i]) });
    drop(removed);
    keys.truncate(kept_count);
    cand_index.truncate(kept_count);
    let m = keys.len();
    progress.advance(total as u64);
    let sorted_positions: Vec<Vec3> = cand_index.par_iter().map(|&i| cand_position[i as usize]).collect();
    drop(cand_position);
    let sorted_triangles: Vec<u32> = cand_index.par_iter().map(|&i| cand_triangle[i as usize]).collect();
    drop(cand_triangle);

    let keep_fraction = (target as f64 / m.max(1) as f64).min(1.0) as f32;
    let elim = EliminationParams { r_max, keep_fraction, normal_cosine: 0.5 };
    let points = CellSortedPoints {
        keys: &keys,
        positions: &sorted_positions,
        groups: &sorted_triangles,
        group_normals: &geometric,
    };
    progress.phase("eliminate", m as u64);
    let kept = sample_elimination::eliminate(&points, target as usize, &elim, &|n| progress.advance(n));
    let tiles = sample_elimination::tile_ranges(&keys).len() as u64;

    // Each survivor stands for A/N of the surface, so that a surfel inside a solid goes
    // with its share (the radius stays) and the count falls short of the target.
    let radius = (total_area / (std::f64::consts::PI * kept.len().max(1) as f64)).sqrt() as f32;
    let before_burial = kept.len();
    let kept: Vec<u32> = match caster {
        Some(c) => {
            progress.phase("buried", kept.len() as u64);
            // Runs of a fixed length, each with its own hint from its start, so that
            // the work (never the answer) depends on where the runs begin.
            let (sorted_triangles, sorted_positions, geometric) = (&sorted_triangles, &sorted_positions, &geometric);
            kept.par_chunks(BURIED_RUN)
                .flat_map_iter(|run| {
                    let mut hint = None;
                    run.iter()
                        .copied()
                        .filter(move |&s| {
                            // A two-sided face is seen from its back as well.
                            let ti = sorted_triangles[s as usize] as usize;
                            materials[tris.material[ti] as usize].two_sided
                                || !buried(c, materials, sorted_positions[s as usize], geometric[ti], &mut hint)
                        })
                        .collect::<Vec<u32>>()
                })
                .collect()
        }
        None => kept,
    };
    if kept.is_empty() {
        return Err(SurfelizeError::NoArea);
    }
    let buried_count = (before_burial - kept.len()) as u64;

    // 3. Surfels from the survivors. Textured reflectances are footprint means, taken
    //    from each texture's mip pyramid (built here, once per texture).
    progress.phase("surfels", kept.len() as u64);
    let colour_maps: std::collections::BTreeSet<u32> = materials.iter().filter_map(|m| m.diffuse_texture).collect();
    let pyramids: Vec<crate::mipmap::MipPyramid> = (0..shading.textures.len())
        .into_par_iter()
        .map(|i| match colour_maps.contains(&(i as u32)) {
            true => crate::mipmap::MipPyramid::new(&shading.textures[i]),
            false => crate::mipmap::MipPyramid::default(),
        })
        .collect();
    let shading = &shading.with_pyramids(&pyramids);
    let normal = |s: usize| {
        let ti = sorted_triangles[s] as usize;
        let shading = triangle::interpolate(&tris.normals[ti], bary_of(ti, cand_index[s] as usize)).normalize_or_zero();
        let geo = geometric[ti];
        if shading.is_finite() && shading.dot(geo) > 0.0 { shading } else { geo }
    };
    let out_normal: Vec<Vec3> = kept.par_iter().map(|&s| normal(s as usize)).collect();
    let triangle_of = |k: usize| sorted_triangles[kept[k] as usize] as usize;
    let reflectance = |k: usize| {
        let t = triangle_of(k);
        let material = &materials[tris.material[t] as usize];
        let position = sorted_positions[kept[k] as usize];
        shading.surfel_reflectance(material, &tris.positions[t], &tris.uvs[t], position, out_normal[k], radius)
    };
    let out = SurfelColumns {
        position: kept.par_iter().map(|&s| sorted_positions[s as usize]).collect(),
        radius: vec![radius; kept.len()],
        material: kept.par_iter().map(|&s| tris.material[sorted_triangles[s as usize] as usize]).collect(),
        reflectance: if shading.textures.is_empty() {
            (0..kept.len()).into_par_iter().map(reflectance).collect()
        } else {
            surfel_reflectances(kept.len(), |k| (tris.material[triangle_of(k)], triangle_of(k) as u32), reflectance)
        },
        triangle: kept.par_iter().map(|&s| sorted_triangles[s as usize]).collect(),
        normal: out_normal,
    };
    let stats = SurfelizeStats {
        triangles: tris.len() as u64,
        candidates: m as u64,
        tiles,
        surfels: out.len() as u64,
        total_area,
        coincident_area,
        contact_area,
        buried: buried_count,
        surfel_radius: radius,
        r_max,
    };
    Ok((out, stats))
}

/// N from the requested density over area `area`.
pub fn surfel_count(density: SurfelDensity, area: f64) -> Result<u64, SurfelizeError> {
    let n = match density {
        SurfelDensity::Count(0) => return Err(SurfelizeError::ZeroCount),
        SurfelDensity::Count(n) => n,
        SurfelDensity::Radius(r) => {
            if !(r > 0.0 && r.is_finite()) {
                return Err(SurfelizeError::BadRadius { radius: r });
            }
            let disk = std::f64::consts::PI * f64::from(r) * f64::from(r);
            let n = (area / disk).round();
            if n < 1.0 {
                return Err(SurfelizeError::RadiusTooLarge {
                    radius: r,
                    area,
                    max: (area / std::f64::consts::PI).sqrt(),
                });
            }
            if n > MAX_SURFELS as f64 {
                return Err(SurfelizeError::TooMany { requested: n.min(u64::MAX as f64) as u64 });
            }
            n as u64
        }
    };
    if n > MAX_SURFELS {
        return Err(SurfelizeError::TooMany { requested: n });
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;
    use crate::progress::Silent;
    use crate::scene::TriangleMesh;
    use crate::texture::TextureImage;

    fn quad(mesh: &mut TriangleMesh, o: Vec3, u: Vec3, v: Vec3, material: u32) {
        let n = u.cross(v).normalize();
        mesh.push([o, o + u, o + u + v], [n; 3], [Vec2::ZERO; 3], material);
        mesh.push([o, o + u + v, o + v], [n; 3], [Vec2::ZERO; 3], material);
    }

    fn two_materials() -> Vec<Material> {
        let mut red = Material::default_diffuse("red");
        red.diffuse = Rgb::new(0.8, 0.1, 0.1);
        vec![Material::default_diffuse("grey"), red]
    }

    #[test]
    fn unit_square_gets_the_requested_count_with_equal_areas() {
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::ZERO, Vec3::X, Vec3::Y, 0);
        let params = SurfelizeParams { density: SurfelDensity::Count(1000), seed: 5, candidate_ratio: 4.0 };
        let (s, stats) = surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &params, &Silent).unwrap();
        assert_eq!(s.len(), 1000);
        assert_eq!(stats.candidates, 4000);
        let disk_area: f64 = s.radius.iter().map(|&r| std::f64::consts::PI * f64::from(r * r)).sum();
        assert!((disk_area - 1.0).abs() < 1e-4, "{disk_area}");
        for (p, n) in s.position.iter().zip(&s.normal) {
            assert!(p.x >= 0.0 && p.x <= 1.0 && p.y >= 0.0 && p.y <= 1.0 && p.z == 0.0);
            assert_eq!(*n, Vec3::Z);
        }
    }

    #[test]
    fn textured_reflectance_is_the_footprint_mean_and_cutouts_remove_surfels() {
        // Unit square, uv = position. Colour: left half black, right half white, in
        // 16 texel columns; mask: the top quarter (v > 0.75) cut away.
        let mut mesh = TriangleMesh::default();
        let (o, u, v) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        mesh.push([o, o + u, o + u + v], [Vec3::Z; 3], [Vec2::ZERO, Vec2::X, Vec2::ONE], 0);
        mesh.push([o, o + u + v, o + v], [Vec3::Z; 3], [Vec2::ZERO, Vec2::ONE, Vec2::Y], 0);
        let colour = TextureImage {
            name: "c".into(),
            width: 16,
            height: 16,
            texels: (0..256).map(|i| if i % 16 < 8 { [0, 0, 0, 255] } else { [255, 255, 255, 255] }).collect(),
        };
        let mask = TextureImage {
            name: "m".into(),
            width: 1,
            height: 4,
            texels: vec![[0, 0, 0, 0], [0, 0, 0, 255], [0, 0, 0, 255], [0, 0, 0, 255]],
        };
        let textures = [colour.view(), mask.view()];
        let mut m = Material::default_diffuse("textured");
        m.diffuse_texture = Some(0);
        let materials = [m.clone()];
        let params = SurfelizeParams { density: SurfelDensity::Count(2000), seed: 3, candidate_ratio: 4.0 };
        let (s, _) = surfelize(mesh.view(), None, &Shading::new(&materials, &textures), &params, &Silent).unwrap();
        assert_eq!(s.len(), 2000);
        // Away from the edge and the wrapped border (by the disk's radius plus the half
        // texel bilinear filtering reaches) a disk sees one colour.
        let margin = s.radius[0] + 0.5 / 16.0 + 1e-3;
        for (p, c) in s.position.iter().zip(&s.reflectance) {
            let expect = if p.x < 0.5 - margin && p.x > margin {
                Some(0.0)
            } else if p.x > 0.5 + margin && p.x < 1.0 - margin {
                Some(1.0)
            } else {
                None
            };
            if let Some(e) = expect {
                assert!((c.x - e).abs() < 1e-3, "surfel at {p}: {c}");
            }
            assert!((0.0..=1.0).contains(&c.x));
        }
        // The footprint mean: over the whole square, half the texture is white.
        let mean = s.reflectance.iter().map(|c| f64::from(c.x)).sum::<f64>() / s.len() as f64;
        assert!((mean - 0.5).abs() < 0.03, "{mean}");

        let mut cut = m.clone();
        cut.alpha_texture = Some(1);
        let materials = [cut];
        let (s, stats) = surfelize(mesh.view(), None, &Shading::new(&materials, &textures), &params, &Silent).unwrap();
        // Three quarters of the area remain: 1500 surfels whose disks cover 0.75 m².
        assert!((s.len() as i64 - 1500).abs() <= 15, "{} surfels", s.len());
        assert!(s.position.iter().all(|p| p.y <= 0.75 + 1e-4), "a surfel on the cut-away part");
        let disk_area: f64 = s.radius.iter().map(|&r| std::f64::consts::PI * f64::from(r * r)).sum();
        assert!((disk_area - 0.75).abs() < 0.01, "{disk_area}");
        assert!((stats.total_area - 0.75).abs() < 0.01);
    }

    #[test]
    fn counts_follow_area_per_material() {
        // A 3 m² red quad beside a 1 m² grey one: three quarters of the surfels are red.
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::ZERO, Vec3::X, Vec3::Y, 0);
        quad(&mut mesh, Vec3::new(2.0, 0.0, 0.0), Vec3::X * 3.0, Vec3::Y, 1);
        let params = SurfelizeParams { density: SurfelDensity::Count(4000), seed: 2, candidate_ratio: 4.0 };
        let (s, _) = surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &params, &Silent).unwrap();
        let red = s.material.iter().filter(|&&m| m == 1).count();
        assert!((red as f64 / 4000.0 - 0.75).abs() < 0.01, "{red}");
        assert!(s.reflectance.iter().zip(&s.material).all(|(r, &m)| (m == 1) == (r.y < 0.2)));
    }

    #[test]
    fn radius_sets_the_count() {
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::ZERO, Vec3::X * 2.0, Vec3::Y * 2.0, 0);
        let r = 0.05f32;
        let params = SurfelizeParams { density: SurfelDensity::Radius(r), seed: 1, candidate_ratio: 3.0 };
        let (s, stats) = surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &params, &Silent).unwrap();
        let expected = (4.0 / (std::f64::consts::PI * 0.0025)).round() as usize;
        assert_eq!(s.len(), expected);
        assert!((stats.surfel_radius - r).abs() < 1e-3 * r);
    }

    #[test]
    fn same_seed_same_cloud_other_seed_other_cloud() {
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::ZERO, Vec3::X, Vec3::Z, 0);
        quad(&mut mesh, Vec3::ZERO, Vec3::Y, Vec3::X, 1);
        let p = SurfelizeParams { density: SurfelDensity::Count(3000), seed: 11, candidate_ratio: 4.0 };
        let a = surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &p, &Silent).unwrap().0;
        let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let b = one_thread
            .install(|| surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &p, &Silent).unwrap().0);
        assert_eq!(a, b);
        let c = surfelize(
            mesh.view(),
            None,
            &Shading::new(&two_materials(), &[]),
            &SurfelizeParams { seed: 12, ..p },
            &Silent,
        )
        .unwrap()
        .0;
        assert_ne!(a.position, c.position);
    }

    #[test]
    fn cell_sort_packs_key_and_index_when_they_fit_and_agrees_with_pairs() {
        let mut rng = Pcg32::new(7, 7);
        let keys: Vec<u64> = (0..50_000).map(|_| u64::from(rng.next_u32() % 3000)).collect();
        let mut expected: Vec<(u64, u32)> = keys.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();
        expected.sort_by_key(|p| p.0);
        let expected: (Vec<u64>, Vec<u32>) = expected.into_iter().unzip();
        // 2999 needs 12 bits and 50 000 indices 16: packed. A max key of 2^60 is not.
        let packed = sorted_by_cell(keys.len(), 2999, |i| keys[i]);
        let pairs = sorted_by_cell(keys.len(), 1 << 60, |i| keys[i]);
        assert_eq!(packed, expected);
        assert_eq!(pairs, expected);
    }

    #[test]
    fn reflectances_come_back_in_surfel_order_whatever_the_grouping() {
        let group = |k: usize| ((k % 3) as u32, (1000 - k) as u32);
        let out = surfel_reflectances(1000, group, |k| Rgb::splat(k as f32));
        assert!(out.iter().enumerate().all(|(k, r)| *r == Rgb::splat(k as f32)));
    }

    #[test]
    fn bad_densities_are_refused() {
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::ZERO, Vec3::X, Vec3::Y, 0);
        let m = two_materials();
        let run = |density| {
            surfelize(
                mesh.view(),
                None,
                &Shading::new(&m, &[]),
                &SurfelizeParams { density, ..Default::default() },
                &Silent,
            )
            .map(|_| ())
        };
        assert_eq!(run(SurfelDensity::Count(0)), Err(SurfelizeError::ZeroCount));
        assert!(matches!(run(SurfelDensity::Radius(f32::NAN)), Err(SurfelizeError::BadRadius { .. })));
        assert!(matches!(run(SurfelDensity::Radius(10.0)), Err(SurfelizeError::RadiusTooLarge { .. })));
        assert!(matches!(run(SurfelDensity::Radius(1e-7)), Err(SurfelizeError::TooMany { .. })));
        let with_ratio = |density, candidate_ratio| {
            surfelize(
                mesh.view(),
                None,
                &Shading::new(&m, &[]),
                &SurfelizeParams { density, candidate_ratio, ..Default::default() },
                &Silent,
            )
            .map(|_| ())
        };
        for k in [1.0, MAX_CANDIDATE_RATIO] {
            assert_eq!(with_ratio(SurfelDensity::Count(10), k), Ok(()), "{k} is in range");
        }
        for k in [0.5, f32::NAN, 64.01, 1e9] {
            assert!(
                matches!(with_ratio(SurfelDensity::Count(10), k), Err(SurfelizeError::BadCandidateRatio(_))),
                "{k}"
            );
        }
        // Refused before allocating: 400 M surfels at 64 candidates each is 25.6 G.
        assert!(matches!(
            with_ratio(SurfelDensity::Count(400_000_000), 64.0),
            Err(SurfelizeError::TooManyCandidates { requested: 25_600_000_000, .. })
        ));
        let empty = TriangleMesh::default();
        assert_eq!(
            surfelize(empty.view(), None, &Shading::new(&m, &[]), &SurfelizeParams::default(), &Silent).map(|_| ()),
            Err(SurfelizeError::NoArea)
        );
    }

    /// A closed unit box with outward faces, its bottom at height `y0`, corner at (x0, z0).
    fn unit_box(mesh: &mut TriangleMesh, x0: f32, y0: f32, z0: f32) {
        let o = Vec3::new(x0, y0, z0);
        let (x, y, z) = (Vec3::X, Vec3::Y, Vec3::Z);
        quad(mesh, o, x, z, 0); // bottom, facing −y
        quad(mesh, o + y, z, x, 0); // top
        quad(mesh, o, y, x, 0); // z = z0, facing −z
        quad(mesh, o + z, x, y, 0); // z = z0 + 1
        quad(mesh, o, z, y, 0); // x = x0, facing −x
        quad(mesh, o + x, y, z, 0); // x = x0 + 1
    }

    /// Surfelizes `mesh` with a BVH over it (the triangles in BVH order, as the stage
    /// has them).
    fn surfelize_with_bvh(mesh: &TriangleMesh, count: u64) -> (SurfelColumns, SurfelizeStats) {
        let built = crate::raycast::build(&mesh.positions);
        let mesh = mesh.permuted(&built.order);
        let caster = RayCaster::new(&built.nodes, mesh.view());
        let params = SurfelizeParams { density: SurfelDensity::Count(count), seed: 3, candidate_ratio: 3.0 };
        surfelize(mesh.view(), Some(&caster), &Shading::new(&two_materials(), &[]), &params, &Silent).unwrap()
    }

    #[test]
    fn faces_where_solids_touch_and_surfels_inside_solids_get_none() {
        // A 6×6 floor at y = 0, a box standing on it (its bottom in the floor's plane,
        // facing down) and a box sunk 0.1 into it (the floor runs through its inside).
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::new(-3.0, 0.0, -3.0), Vec3::Z * 6.0, Vec3::X * 6.0, 0);
        unit_box(&mut mesh, -2.0, 0.0, -0.5);
        unit_box(&mut mesh, 1.0, -0.1, -0.5);
        let (s, stats) = surfelize_with_bvh(&mesh, 40_000);
        // Inside a footprint by more than a tenth of a radius (a probe from right at a
        // box's side may pass under it: that surfel's disk lies mostly outside anyway).
        let m = 0.1 * stats.surfel_radius;
        let inside = |p: Vec3, x0: f32| p.x > x0 + m && p.x < x0 + 1.0 - m && p.z > -0.5 + m && p.z < 0.5 - m;
        // Nothing on the floor under either box (the standing box's bottom stays).
        let on_floor = |k: usize| s.position[k].y.abs() < 1e-5 && s.normal[k].y > 0.5;
        for k in 0..s.len() {
            let p = s.position[k];
            assert!(!(on_floor(k) && (inside(p, -2.0) || inside(p, 1.0))), "a surfel under a box at {p}");
        }
        // The floor under the standing box, in A's stead (from the candidates that went,
        // so to sampling precision).
        assert!((stats.contact_area - 1.0).abs() < 0.02, "{}", stats.contact_area);
        // The floor inside the sunk box, its A/N share per surfel.
        let share = std::f64::consts::PI * f64::from(stats.surfel_radius).powi(2);
        let buried_area = stats.buried as f64 * share;
        assert!((buried_area - 1.0).abs() < 0.05, "buried {} surfels, {buried_area:.3} of area", stats.buried);
        // The floor around the boxes keeps its density: 34 of its 36 units of area are
        // open.
        let floor = (0..s.len()).filter(|&k| on_floor(k)).count() as f64 * share;
        assert!((floor - 34.0).abs() < 0.3, "{floor}");
        // Without a BVH nothing gives way.
        let params = SurfelizeParams { density: SurfelDensity::Count(40_000), seed: 3, candidate_ratio: 3.0 };
        let (_, plain) = surfelize(mesh.view(), None, &Shading::new(&two_materials(), &[]), &params, &Silent).unwrap();
        assert_eq!((plain.contact_area, plain.buried), (0.0, 0));
    }

    #[test]
    fn a_zero_thickness_wall_keeps_both_sides_and_a_table_or_canopy_keeps_the_floor_under_it() {
        // Two coincident faces back to back in open space (both sides of one sheet), and
        // a floor under a one-sided table top facing down: all of it can be seen.
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::new(0.0, 0.0, 0.0), Vec3::X, Vec3::Y, 0);
        quad(&mut mesh, Vec3::new(0.0, 0.0, 0.0), Vec3::Y, Vec3::X, 0);
        quad(&mut mesh, Vec3::new(3.0, 0.0, 0.0), Vec3::Z * 2.0, Vec3::X * 2.0, 0);
        quad(&mut mesh, Vec3::new(3.5, 0.7, 0.5), Vec3::X, Vec3::Z, 0);
        // And a canopy with its winding flipped (facing up) over another floor: every
        // ray up meets its back, but the floor is seen from the side.
        quad(&mut mesh, Vec3::new(7.0, 0.0, 0.0), Vec3::Z * 2.0, Vec3::X * 2.0, 0);
        quad(&mut mesh, Vec3::new(6.8, 0.3, -0.2), Vec3::Z * 2.4, Vec3::X * 2.4, 0);
        let (s, stats) = surfelize_with_bvh(&mesh, 20_000);
        assert_eq!((stats.contact_area, stats.buried), (0.0, 0));
        assert_eq!(s.len(), 20_000);
        // A box standing on a table top given as two faces back to back: the top under
        // the box goes, its underside stays whole (it is seen from below).
        let mut mesh = TriangleMesh::default();
        quad(&mut mesh, Vec3::new(-2.0, 0.0, -2.0), Vec3::Z * 4.0, Vec3::X * 4.0, 0);
        quad(&mut mesh, Vec3::new(-2.0, 0.0, -2.0), Vec3::X * 4.0, Vec3::Z * 4.0, 0);
        unit_box(&mut mesh, -0.5, 0.0, -0.5);
        let (s, stats) = surfelize_with_bvh(&mesh, 20_000);
        let share = std::f64::consts::PI * f64::from(stats.surfel_radius).powi(2);
        let at_top = |k: usize| s.position[k].y.abs() < 1e-5;
        let under = (0..s.len()).filter(|&k| at_top(k) && s.normal[k].y < -0.5).count() as f64 * share;
        let over = (0..s.len()).filter(|&k| at_top(k) && s.normal[k].y > 0.5).count() as f64 * share;
        // Underneath: the table's underside and the box's bottom, one surface twice over
        // the footprint (coincident faces: counted once), 16 in all; on top 16 less 1.
        assert!((under - 16.0).abs() < 0.3 && (over - 15.0).abs() < 0.3, "under {under:.2}, over {over:.2}");
    }
}
