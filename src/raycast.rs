//! Ray casting against the scene's triangles, shared by bake-direct, gather and the
//! reference path tracer.
//!
//! - **BVH**: obvhs' compressed wide BVH8 (Ylitie, Karras, Laine 2017, "Efficient
//!   Incoherent Ray Traversal on GPUs Using Compressed Wide BVHs"), built with PLOC. The
//!   triangles are reordered once into the BVH's primitive order, so a hit's primitive
//!   index is the triangle index; the nodes are stored in scene.pbgi and reused.
//! - **Intersection**: the watertight ray–triangle test of Woop, Benthin and Wald 2013
//!   ("Watertight Ray/Triangle Intersection", JCGT 2(1)): no ray slips between two
//!   triangles sharing an edge, so light does not leak through tessellated walls.
//! - **Shadow rays** stop at the first hit (`ray_traverse_miss`), not after visiting
//!   every intersection.
//! - **Ray origins** are offset off the surface in integer ulps of the position, scaled
//!   by the normal (Wächter and Binder 2019, "A Fast and Robust Method for Avoiding
//!   Self-Intersection", Ray Tracing Gems ch. 6), which works at any scale and distance
//!   from the origin, unlike a fixed epsilon.

use crate::material::Material;
use crate::scene::Triangles;
use crate::texture::Texture;
use glam::{Vec2, Vec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::cwbvh::CwBvh;
pub use obvhs::cwbvh::node::CwBvhNode;
use obvhs::ray::{Ray, RayHit};

/// Bytes of one stored BVH node.
pub const NODE_BYTES: usize = 80;
const _: () = assert!(std::mem::size_of::<CwBvhNode>() == NODE_BYTES);

/// A built BVH and the order it wants the triangles in.
pub struct BuiltBvh {
    pub nodes: Vec<CwBvhNode>,
    /// `order[k]` is the input index of the triangle that must be `k`-th.
    pub order: Vec<u32>,
}

/// Builds a CwBvh over `positions` (PLOC, "medium" preset: about 0.5 s per million
/// triangles, the traversal speed of slower builders).
pub fn build(positions: &[[Vec3; 3]]) -> BuiltBvh {
    if positions.is_empty() {
        return BuiltBvh { nodes: Vec::new(), order: Vec::new() };
    }
    let tris: Vec<obvhs::triangle::Triangle> = positions
        .iter()
        .map(|t| obvhs::triangle::Triangle { v0: t[0].into(), v1: t[1].into(), v2: t[2].into() })
        .collect();
    let mut params = BvhBuildParams::medium_build();
    params.max_prims_per_leaf = 3;
    let bvh = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, params, &mut std::time::Duration::default());
    BuiltBvh { nodes: bvh.nodes, order: bvh.primitive_indices }
}

/// Checks stored nodes before traversal trusts them: children after their parent and
/// inside the array (so no cycles and no out-of-range node), depth within obvhs'
/// traversal stack, and every primitive a leaf names below `triangles`.
pub fn validate_nodes(nodes: &[CwBvhNode], triangles: usize) -> Result<(), String> {
    const MAX_DEPTH: u8 = 30;
    let mut depth = vec![0u8; nodes.len()];
    for (i, node) in nodes.iter().enumerate() {
        let internal = node.imask.count_ones() as usize;
        if internal > 0 {
            let base = node.child_base_idx as usize;
            if base <= i || base + internal > nodes.len() {
                return Err(format!(
                    "node {i} has children {base}..{} outside {}..{}",
                    base + internal,
                    i + 1,
                    nodes.len()
                ));
            }
            let below = depth[i] + 1;
            for d in &mut depth[base..base + internal] {
                *d = below;
                if below > MAX_DEPTH {
                    return Err(format!("deeper than {MAX_DEPTH} levels below node {i}"));
                }
            }
        }
        for (slot, &meta) in node.child_meta.iter().enumerate() {
            // What traversal decodes (obvhs CwBvhNode::get_child_and_index_bits): an
            // internal child is `0b001_11000 | slot` and its imask bit is set; a leaf has a
            // unary primitive count (1, 3 or 7) in the top 3 bits and an offset below 24
            // that the count keeps below 24, so its hit bits never reach the internal byte.
            let internal = node.imask & (1 << slot) != 0;
            let ok = if internal {
                meta == 0b0011_1000 | slot as u8
            } else {
                let (offset, bits) = (usize::from(meta & 0x1f), meta >> 5);
                meta == 0 || (matches!(bits, 1 | 3 | 7) && offset + bits.count_ones() as usize <= 24)
            };
            if !ok {
                return Err(format!(
                    "node {i}: child slot {slot} has metadata {meta:#010b} with imask {:#010b}",
                    node.imask
                ));
            }
            if meta != 0 && !internal {
                let count = (meta >> 5).count_ones() as usize;
                let end = node.primitive_base_idx as usize + usize::from(meta & 0x1f) + count;
                if end > triangles {
                    return Err(format!("node {i} names triangles up to {end} of {triangles}"));
                }
            }
        }
    }
    Ok(())
}

/// A closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub triangle: u32,
    /// Barycentrics (b0, b1) of the hit, as [`crate::triangle::interpolate`] takes them.
    pub bary: Vec2,
}

/// A closest hit prepared for shading. Both normals face the side the ray came from;
/// `front` says whether that is the side the triangle's winding calls front.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceHit {
    pub position: Vec3,
    pub geometric: Vec3,
    pub shading: Vec3,
    pub material: u32,
    pub front: bool,
    pub triangle: u32,
    pub t: f32,
    /// Texture coordinates at the hit.
    pub uv: Vec2,
}

/// Triangles in BVH order and the BVH over them.
pub struct RayCaster<'a> {
    bvh: CwBvh,
    tris: Triangles<'a>,
    /// Per material, its cut-out mask (empty when no material has one).
    cutouts: Vec<Option<Texture<'a>>>,
}

/// Whether a face of geometric normal `normal` faces a ray along `dir` (the rule of
/// [`RayCaster::surface_hit`]'s `front`); a degenerate face (no normal) faces every ray.
#[inline]
fn faces(normal: Option<Vec3>, dir: Vec3) -> bool {
    normal.is_none_or(|g| g.dot(dir) < 0.0)
}

/// The distance below which obvhs enters no node (`obvhs::cwbvh::EPSILON`).
const OBVHS_EPSILON: f32 = 1e-4;

/// The ray obvhs traverses. obvhs takes the octant from `d < 0` but the inverse from
/// `signum`, which disagree for −0.0: an axis-aligned ray such as `-Vec3::Z` (whose
/// x and y are −0.0) then misses everything. Adding +0.0 turns −0.0 into +0.0.
#[inline]
fn obvhs_ray(origin: Vec3, dir: Vec3, tmax: f32) -> Ray {
    Ray::new(Vec3A::from(origin), Vec3A::from(dir + Vec3::ZERO), 0.0, tmax)
}

/// Per-ray constants of the watertight test: the axis permutation and shear.
#[derive(Clone, Copy)]
struct Shear {
    kx: usize,
    ky: usize,
    kz: usize,
    s: Vec3,
}

impl Shear {
    fn new(dir: Vec3) -> Self {
        let a = dir.abs();
        let kz = if a.x > a.y {
            if a.x > a.z { 0 } else { 2 }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Shear { kx, ky, kz, s: Vec3::new(dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]) }
    }
}

/// Watertight intersection (Woop et al. 2013, listing 1) of the ray `org + t·dir`
/// with triangle `v`, for t in (tmin, tmax); returns t and barycentrics (b0, b1).
#[inline]
fn intersect(org: Vec3, sh: &Shear, v: &[Vec3; 3], tmin: f32, tmax: f32) -> Option<(f32, Vec2)> {
    let a = v[0] - org;
    let b = v[1] - org;
    let c = v[2] - org;
    let (kx, ky, kz) = (sh.kx, sh.ky, sh.kz);
    let ax = a[kx] - sh.s.x * a[kz];
    let ay = a[ky] - sh.s.y * a[kz];
    let bx = b[kx] - sh.s.x * b[kz];
    let by = b[ky] - sh.s.y * b[kz];
    let cx = c[kx] - sh.s.x * c[kz];
    let cy = c[ky] - sh.s.y * c[kz];
    let mut u = cx * by - cy * bx;
    let mut vv = ax * cy - ay * cx;
    let mut w = bx * ay - by * ax;
    if u == 0.0 || vv == 0.0 || w == 0.0 {
        // Edge case: redo the 2D edge tests in double precision (paper §3).
        u = (f64::from(cx) * f64::from(by) - f64::from(cy) * f64::from(bx)) as f32;
        vv = (f64::from(ax) * f64::from(cy) - f64::from(ay) * f64::from(cx)) as f32;
        w = (f64::from(bx) * f64::from(ay) - f64::from(by) * f64::from(ax)) as f32;
    }
    if (u < 0.0 || vv < 0.0 || w < 0.0) && (u > 0.0 || vv > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + vv + w;
    if det == 0.0 {
        return None;
    }
    let az = sh.s.z * a[kz];
    let bz = sh.s.z * b[kz];
    let cz = sh.s.z * c[kz];
    let t_scaled = u * az + vv * bz + w * cz;
    let inv = 1.0 / det;
    let t = t_scaled * inv;
    if !(t > tmin && t < tmax) {
        return None;
    }
    Some((t, Vec2::new(u * inv, vv * inv)))
}

impl<'a> RayCaster<'a> {
    /// A caster over triangles already in BVH order with their stored nodes.
    pub fn new(nodes: &[CwBvhNode], tris: Triangles<'a>) -> Self {
        let bounds = tris.positions.iter().flatten().fold(crate::bounds::Aabb::EMPTY, |b, p| b.grown(*p));
        let bvh = CwBvh {
            nodes: nodes.to_vec(),
            primitive_indices: (0..tris.len() as u32).collect(),
            total_aabb: if bounds.is_empty() {
                obvhs::aabb::Aabb::empty()
            } else {
                obvhs::aabb::Aabb { min: bounds.min.into(), max: bounds.max.into() }
            },
            exact_node_aabbs: None,
            uses_spatial_splits: false,
        };
        RayCaster { bvh, tris, cutouts: Vec::new() }
    }

    /// Makes rays pass through the surfaces that the materials' cut-out masks remove.
    pub fn with_cutouts(mut self, materials: &[Material], textures: &[Texture<'a>]) -> Self {
        let mask = |m: &Material| m.alpha_texture.and_then(|t| textures.get(t as usize).copied());
        self.cutouts =
            if materials.iter().any(|m| mask(m).is_some()) { materials.iter().map(mask).collect() } else { Vec::new() };
        self
    }

    /// Whether the hit at `bary` on triangle `id` is on a cut-away part.
    #[inline]
    fn cut_away(&self, id: usize, bary: Vec2) -> bool {
        if self.cutouts.is_empty() {
            return false;
        }
        let Some(Some(mask)) = self.tris.material.get(id).and_then(|&m| self.cutouts.get(m as usize)) else {
            return false;
        };
        let uv = self.tris.uvs.get(id).map_or(Vec2::ZERO, |uvs| crate::triangle::interpolate2(uvs, bary));
        mask.cuts_away(uv)
    }

    pub fn triangles(&self) -> Triangles<'a> {
        self.tris
    }

    /// Half the diagonal of the scene's bounding box (0 for an empty scene).
    pub fn scene_radius(&self) -> f32 {
        let b = &self.bvh.total_aabb;
        if b.min.x > b.max.x { 0.0 } else { 0.5 * Vec3::from(b.max - b.min).length() }
    }

    /// The closest hit along `origin + t·dir` for t in (0, tmax); `dir` need not be unit.
    pub fn closest_hit(&self, origin: Vec3, dir: Vec3, tmax: f32) -> Option<Hit> {
        if self.bvh.nodes.is_empty() {
            return None;
        }
        let sh = Shear::new(dir);
        let ray = obvhs_ray(origin, dir, tmax);
        let mut hit = RayHit::none();
        let mut best: Option<Hit> = None;
        // Only hits closer than the current one (r.tmax) are returned, so the last one
        // recorded is the closest.
        self.bvh.ray_traverse(ray, &mut hit, |r, id| {
            match self.tris.positions.get(id).and_then(|v| intersect(origin, &sh, v, 0.0, r.tmax)) {
                Some((_, bary)) if self.cut_away(id, bary) => f32::INFINITY,
                Some((t, bary)) => {
                    best = Some(Hit { t, triangle: id as u32, bary });
                    t
                }
                None => f32::INFINITY,
            }
        });
        best
    }

    /// [`Self::closest_hit`] with no bound, found faster where triangle `hint` (the
    /// previous ray's hit, for a run of alike rays) lies on the ray: the traversal is then
    /// bounded just past the hint's hit, and prunes what lies beyond it. It visits a
    /// subset of the unbounded traversal's nodes in the same order, so the answer is the
    /// unbounded one, ties included, as long as no node's computed entry lies past the
    /// distance of a hit inside it by more than the margin (1e-4 relative); at a near-tie
    /// where box rounding exceeds that, either may win, as either may in the unbounded
    /// traversal when the nodes come in another order. (Sponza's 1 M surfels are buried
    /// or kept exactly as with unbounded probes.)
    pub fn closest_hit_hinted(&self, origin: Vec3, dir: Vec3, hint: Option<u32>) -> Option<Hit> {
        let hinted = hint.and_then(|id| {
            let v = self.tris.positions.get(id as usize)?;
            let (t, bary) = intersect(origin, &Shear::new(dir), v, 0.0, f32::INFINITY)?;
            // obvhs enters no node closer than its epsilon: a bound below it finds nothing.
            (t > OBVHS_EPSILON && !self.cut_away(id as usize, bary)).then_some(t)
        });
        match hinted {
            Some(t) => {
                self.closest_hit(origin, dir, t * (1.0 + 1e-4)).or_else(|| self.closest_hit(origin, dir, f32::INFINITY))
            }
            None => self.closest_hit(origin, dir, f32::INFINITY),
        }
    }

    /// Whether triangle `id`'s winding faces a ray along `dir` (as [`Self::surface_hit`]
    /// decides `front`; a degenerate triangle faces every ray).
    #[inline]
    pub fn faces_ray(&self, id: u32, dir: Vec3) -> bool {
        faces(crate::triangle::geometric_normal(&self.tris.positions[id as usize]), dir)
    }

    /// The closest hit as a surface to shade: position, normals facing the incoming ray.
    pub fn surface_hit(&self, origin: Vec3, dir: Vec3) -> Option<SurfaceHit> {
        let hit = self.closest_hit(origin, dir, f32::INFINITY)?;
        let t = hit.triangle as usize;
        let v = &self.tris.positions[t];
        let position = crate::triangle::interpolate(v, hit.bary);
        let normal = crate::triangle::geometric_normal(v);
        let front = faces(normal, dir);
        let mut geometric = normal.unwrap_or(-dir);
        let mut shading = crate::triangle::interpolate(&self.tris.normals[t], hit.bary).normalize_or_zero();
        if !front {
            geometric = -geometric;
            shading = -shading;
        }
        // A shading normal on the far side of the surface (or degenerate) is unusable.
        if !(shading.is_finite() && shading.dot(geometric) > 0.0) {
            shading = geometric;
        }
        Some(SurfaceHit {
            position,
            geometric,
            shading,
            material: self.tris.material[t],
            front,
            triangle: hit.triangle,
            t: hit.t,
            uv: crate::triangle::interpolate2(&self.tris.uvs[t], hit.bary),
        })
    }

    /// Whether anything blocks `origin + t·dir` for t in (0, tmax).
    pub fn occluded(&self, origin: Vec3, dir: Vec3, tmax: f32) -> bool {
        if self.bvh.nodes.is_empty() {
            return false;
        }
        let sh = Shear::new(dir);
        let ray = obvhs_ray(origin, dir, tmax);
        !self.bvh.ray_traverse_miss(ray, |_, id| {
            self.tris
                .positions
                .get(id)
                .and_then(|v| intersect(origin, &sh, v, 0.0, tmax))
                .filter(|h| !self.cut_away(id, h.1))
                .map_or(f32::INFINITY, |h| h.0)
        })
    }
}

/// Moves `p` off the surface with geometric normal `n` (pointing to the side the ray
/// leaves on), by Wächter and Binder's integer-ulp offset.
#[inline]
pub fn offset_ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let of = n * INT_SCALE;
    let step = |p: f32, o: f32| {
        let oi = o as i32;
        let bits = p.to_bits() as i32;
        f32::from_bits((if p < 0.0 { bits - oi } else { bits + oi }) as u32)
    };
    let pi = Vec3::new(step(p.x, of.x), step(p.y, of.y), step(p.z, of.z));
    Vec3::new(
        if p.x.abs() < ORIGIN { p.x + FLOAT_SCALE * n.x } else { pi.x },
        if p.y.abs() < ORIGIN { p.y + FLOAT_SCALE * n.y } else { pi.y },
        if p.z.abs() < ORIGIN { p.z + FLOAT_SCALE * n.z } else { pi.z },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::TriangleMesh;

    fn quad(mesh: &mut TriangleMesh, o: Vec3, u: Vec3, v: Vec3) {
        let n = u.cross(v).normalize();
        mesh.push([o, o + u, o + u + v], [n; 3], [Vec2::ZERO; 3], 0);
        mesh.push([o, o + u + v, o + v], [n; 3], [Vec2::ZERO; 3], 0);
    }

    /// Triangles reordered as the BVH wants, and its nodes.
    fn built(mesh: &TriangleMesh) -> (TriangleMesh, Vec<CwBvhNode>) {
        let b = build(&mesh.positions);
        let mut out = TriangleMesh::default();
        for &i in &b.order {
            let i = i as usize;
            out.push(mesh.positions[i], mesh.normals[i], mesh.uvs[i], mesh.material[i]);
        }
        (out, b.nodes)
    }

    #[test]
    fn closest_hit_through_a_stack_of_planes() {
        let mut mesh = TriangleMesh::default();
        for z in [-3.0, -1.0, -2.0] {
            quad(&mut mesh, Vec3::new(-1.0, -1.0, z), Vec3::X * 2.0, Vec3::Y * 2.0);
        }
        let (tris, nodes) = built(&mesh);
        let rc = RayCaster::new(&nodes, tris.view());
        let hit = rc.closest_hit(Vec3::new(0.1, 0.2, 0.0), -Vec3::Z, f32::INFINITY).unwrap();
        assert!((hit.t - 1.0).abs() < 1e-6, "{hit:?}");
        let p = crate::triangle::interpolate(&tris.positions[hit.triangle as usize], hit.bary);
        assert!((p - Vec3::new(0.1, 0.2, -1.0)).length() < 1e-5, "{p}");
        assert!(rc.closest_hit(Vec3::new(0.1, 0.2, 0.0), Vec3::Z, f32::INFINITY).is_none());
        // Axis-aligned directions with negative zeros (obvhs pitfall, see obvhs_ray).
        assert!(rc.closest_hit(Vec3::new(0.1, 0.2, -1.5), Vec3::new(-0.0, -0.0, 1.0), f32::INFINITY).is_some());
        assert!(rc.occluded(Vec3::new(0.1, 0.2, 0.0), -Vec3::Z, 1.5));
        assert!(!rc.occluded(Vec3::new(0.1, 0.2, 0.0), -Vec3::Z, 0.5));
        assert!(!rc.occluded(Vec3::new(3.0, 0.2, 0.0), -Vec3::Z, 10.0));
    }

    #[test]
    fn a_hinted_closest_hit_is_the_unbounded_one_whatever_the_hint() {
        // A stack of planes, ties on the 64 shared edges of a fan, and every hint: the
        // true hit, triangles behind it, beside it or off the ray, and none.
        let mut mesh = TriangleMesh::default();
        for z in [-3.0, -1.0, -2.0] {
            quad(&mut mesh, Vec3::new(-4.0, -4.0, z), Vec3::X * 8.0, Vec3::Y * 8.0);
        }
        let rim = |k: usize| {
            let t = k as f32 / 64.0 * std::f32::consts::TAU;
            Vec3::new(t.cos(), t.sin(), -0.5)
        };
        for k in 0..64 {
            mesh.push([Vec3::new(0.0, 0.0, -0.5), rim(k), rim(k + 1)], [Vec3::Z; 3], [Vec2::ZERO; 3], 0);
        }
        let (tris, nodes) = built(&mesh);
        let rc = RayCaster::new(&nodes, tris.view());
        let (mut bounded, mut ties) = (0, 0);
        for k in 0..64 {
            for r in [0.5f32, 0.999, 1.5] {
                let target = rim(k) * Vec3::new(r, r, 1.0);
                let origin = Vec3::new(0.3, -0.2, 1.0);
                let dir = target - origin;
                let truth = rc.closest_hit(origin, dir, f32::INFINITY).expect("every ray meets a plane or the fan");
                // Rays at a spoke meet both triangles beside it (near-ties the bound keeps).
                let sh = Shear::new(dir);
                let near = tris.positions.iter().filter_map(|v| intersect(origin, &sh, v, 0.0, f32::INFINITY));
                ties += usize::from(near.filter(|h| h.0 <= truth.t * (1.0 + 1e-4)).count() > 1);
                for hint in std::iter::once(None).chain((0..tris.len() as u32).map(Some)) {
                    let got = rc.closest_hit_hinted(origin, dir, hint);
                    assert_eq!(got.map(|h| (h.triangle, h.t)), Some((truth.triangle, truth.t)), "k {k} r {r} {hint:?}");
                    bounded += usize::from(hint == Some(truth.triangle));
                }
            }
        }
        // Every ray hits (so the bounded search ran once per ray with its own hit as the
        // hint), and some meet a second triangle within the bound (13 of the 128 aimed at
        // spokes: the rest miss the spoke by their rounding).
        assert_eq!(bounded, 64 * 3);
        assert!(ties > 0, "no ray met a tie");
    }

    #[test]
    fn built_nodes_validate_and_corrupt_ones_do_not() {
        let mut mesh = TriangleMesh::default();
        for k in 0..200 {
            let o = Vec3::new(k as f32 * 0.37 % 5.0, k as f32 * 0.11 % 3.0, k as f32 * 0.07);
            quad(&mut mesh, o, Vec3::X * 0.3, Vec3::Y * 0.2);
        }
        let (_, nodes) = built(&mesh);
        assert!(nodes.len() > 8);
        assert_eq!(validate_nodes(&nodes, mesh.len()), Ok(()));
        assert!(validate_nodes(&nodes, 3).is_err(), "leaves name more than 3 triangles");
        let mut bad = nodes.clone();
        bad[1].child_base_idx = 0;
        bad[1].imask |= 1;
        assert!(validate_nodes(&bad, mesh.len()).is_err(), "a cycle back to the root");
        let mut bad = nodes.clone();
        bad[0].child_base_idx = nodes.len() as u32;
        assert!(validate_nodes(&bad, mesh.len()).is_err(), "children past the end");
    }

    #[test]
    fn no_ray_slips_through_a_shared_edge() {
        // A fan of 64 triangles around the origin; rays aimed exactly at the shared
        // edges and the centre vertex must all hit.
        let mut mesh = TriangleMesh::default();
        let n = 64;
        for k in 0..n {
            let a = |k: usize| {
                let t = k as f32 / n as f32 * std::f32::consts::TAU;
                Vec3::new(t.cos(), t.sin(), 0.0)
            };
            mesh.push([Vec3::ZERO, a(k), a(k + 1)], [Vec3::Z; 3], [Vec2::ZERO; 3], 0);
        }
        let (tris, nodes) = built(&mesh);
        let rc = RayCaster::new(&nodes, tris.view());
        for k in 0..n {
            let t = k as f32 / n as f32 * std::f32::consts::TAU;
            for r in [0.0f32, 0.25, 0.5, 0.999] {
                let target = Vec3::new(t.cos(), t.sin(), 0.0) * r;
                let origin = Vec3::new(0.3, -0.2, 1.0);
                assert!(rc.closest_hit(origin, target - origin, f32::INFINITY).is_some(), "slipped at k {k} r {r}");
            }
        }
    }

    #[test]
    fn offset_origins_escape_the_surface_at_any_scale() {
        for scale in [1e-4f32, 1.0, 1e4] {
            for offset in [0.0f32, 1e5] {
                let mut mesh = TriangleMesh::default();
                let o = Vec3::new(offset, offset, offset);
                quad(&mut mesh, o - Vec3::new(scale, scale, 0.0), Vec3::X * 2.0 * scale, Vec3::Y * 2.0 * scale);
                let (tris, nodes) = built(&mesh);
                let rc = RayCaster::new(&nodes, tris.view());
                // Points on the plane, leaving it at a grazing angle: never re-hit.
                for i in 0..100 {
                    let f = i as f32 / 100.0 - 0.5;
                    let p = o + Vec3::new(f * scale, 0.37 * f * scale, 0.0);
                    let dir = Vec3::new(1.0, 0.3, 0.01).normalize();
                    let origin = offset_ray_origin(p, Vec3::Z);
                    assert!(!rc.occluded(origin, dir, f32::INFINITY), "self-hit at scale {scale} offset {offset}");
                }
            }
        }
    }
}
