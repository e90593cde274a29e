//! Direct irradiance at a point from every light, with shadow rays: the light code shared
//! by bake-direct and gather.
//!
//! - **Polygonal lights** (quads and emissive triangles; two emissive triangles that
//!   form a parallelogram, a quad light as modelled, are one quad): the unoccluded irradiance is
//!   exact, by Lambert's formula for a uniformly emitting polygon: with the polygon clipped
//!   to the receiver's upper half-space and a_i its vertices relative to the receiver,
//!   the vector irradiance is Φ = L/2 · Σ_i Θ_i γ_i (Θ_i the angle subtended by edge i,
//!   γ_i the unit normal of the plane through the receiver and that edge) and E = n·Φ
//!   (Arvo 1995, "Applications of Irradiance Tensors", eq. 2). Visibility is a ratio
//!   estimate from stratified area samples: V = Σ w_k v_k / Σ w_k with w_k the sample's
//!   unoccluded contribution cosθ_r cosθ_l / d², so E·V is exact when nothing is in the
//!   way, bounded by E always, and finite for a receiver touching the light, where plain
//!   area sampling has a 1/d² singularity.
//! - **Point and spot lights**: E = I cosθ / d², one shadow ray; spots fall off linearly
//!   in angle from `beam_width` to `cutoff_angle` (Mitsuba 3's `spot`).
//! - **Directional lights**: E = E⊥ cosθ for an ideal one; a sun of angular radius α is
//!   sampled uniformly over its cone, E = E⊥ · mean(cosθ_k v_k) / mean(cos of the cone).
//! - **Sky**: E = πL · (fraction of cosine-weighted rays that escape), which is πL exactly
//!   for an unoccluded plane.
//!
//! Every estimate also reports, per light, the mean arrival direction and the solid angle
//! it subtends, which non-diffuse surfels need (see [`Arrival`]).

use crate::Rgb;
use crate::light::{Light, LightKind};
use crate::material::Material;
use crate::raycast::{RayCaster, offset_ray_origin};
use crate::rng::Pcg32;
use crate::sampling::{r2, square_to_cone, square_to_cosine_hemisphere, square_to_triangle, to_world};
use crate::scene::Triangles;
use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// A uniformly emitting planar polygon (3 or 4 vertices, convex).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolygonLight {
    pub vertices: [Vec3; 4],
    pub count: usize,
    /// Unit normal; a one-sided light emits toward it.
    pub normal: Vec3,
    pub radiance: Rgb,
    pub two_sided: bool,
    /// The emissive triangles it is made of ([`NO_TRIANGLE`] where none: an explicit
    /// quad, or the second entry of a lone triangle). Rays can hit these.
    pub triangles: [u32; 2],
}

/// Marks an unused [`PolygonLight::triangles`] entry.
pub const NO_TRIANGLE: u32 = u32::MAX;

impl PolygonLight {
    /// A uniform point on the light from `u` ∈ [0, 1)²: a quad (a parallelogram) through
    /// its own parameterisation, a triangle through the square-to-triangle map.
    #[inline]
    pub fn sample_uniform(&self, u: Vec2) -> Vec3 {
        let v = &self.vertices;
        if self.count == 4 {
            v[0] + u.x * (v[1] - v[0]) + u.y * (v[3] - v[0])
        } else {
            crate::triangle::interpolate(&[v[0], v[1], v[2]], square_to_triangle(u))
        }
    }
}

/// Every light of a scene, grouped by how it is evaluated.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LightSet {
    pub polygons: Vec<PolygonLight>,
    /// Point and spot lights, by their scene description.
    pub punctual: Vec<LightKind>,
    /// (direction light travels, perpendicular irradiance, angular radius).
    pub directional: Vec<(Vec3, Rgb, f32)>,
    /// Total sky radiance.
    pub sky: Rgb,
}

impl LightSet {
    /// Emissive triangles (by material) and the explicit lights. Two emissive triangles
    /// of one material that share an edge and together form a parallelogram (a quad
    /// light exported as two triangles, as most are) become one quad: its shadow rays
    /// then stratify the whole quad, and it costs one evaluation instead of two.
    pub fn collect(tris: Triangles<'_>, materials: &[Material], lights: &[Light]) -> Self {
        let mut set = LightSet::default();
        let emissive: Vec<(usize, Vec3)> = tris
            .material
            .iter()
            .enumerate()
            .filter(|&(_, &m)| materials[m as usize].is_emissive())
            .filter_map(|(t, _)| crate::triangle::geometric_normal(&tris.positions[t]).map(|n| (t, n)))
            .collect();
        let partner = parallelogram_partners(tris, &emissive);
        for (k, &(t, normal)) in emissive.iter().enumerate() {
            let mat = &materials[tris.material[t] as usize];
            let v = tris.positions[t];
            let light = match partner[k] {
                Pairing::Alone => PolygonLight {
                    vertices: [v[0], v[1], v[2], v[2]],
                    count: 3,
                    normal,
                    radiance: mat.emission,
                    two_sided: mat.two_sided,
                    triangles: [t as u32, NO_TRIANGLE],
                },
                Pairing::First { other, edge, opposite } => PolygonLight {
                    // Counter-clockwise about the normal: the shared edge's start, the other
                    // triangle's far corner, the edge's end, this triangle's far corner.
                    vertices: [v[edge], opposite, v[(edge + 1) % 3], v[(edge + 2) % 3]],
                    count: 4,
                    normal,
                    radiance: mat.emission,
                    two_sided: mat.two_sided,
                    triangles: [t as u32, other as u32],
                },
                Pairing::Second => continue,
            };
            set.polygons.push(light);
        }
        for l in lights {
            match l.kind {
                LightKind::Quad { corner, edge_u, edge_v, radiance, two_sided } => {
                    set.polygons.push(PolygonLight {
                        vertices: [corner, corner + edge_u, corner + edge_u + edge_v, corner + edge_v],
                        count: 4,
                        normal: edge_u.cross(edge_v).normalize(),
                        radiance,
                        two_sided,
                        triangles: [NO_TRIANGLE; 2],
                    });
                }
                LightKind::Point { .. } | LightKind::Spot { .. } => set.punctual.push(l.kind),
                LightKind::Directional { direction, irradiance, angular_radius } => {
                    set.directional.push((direction, irradiance, angular_radius))
                }
                LightKind::Sky { radiance } => set.sky += radiance,
            }
        }
        set
    }

    pub fn is_empty(&self) -> bool {
        self.polygons.is_empty() && self.punctual.is_empty() && self.directional.is_empty() && self.sky == Rgb::ZERO
    }

    /// Number of separately reported lights (polygons, punctual, directional, sky).
    pub fn len(&self) -> usize {
        self.polygons.len() + self.punctual.len() + self.directional.len() + usize::from(self.sky != Rgb::ZERO)
    }
}

/// How an emissive triangle enters the light set.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Pairing {
    Alone,
    /// It and triangle `other` form a parallelogram across its edge `edge`
    /// (vertices `edge`, `edge + 1`); `opposite` is the other's far corner.
    First {
        other: usize,
        edge: usize,
        opposite: Vec3,
    },
    /// Part of an earlier triangle's quad.
    Second,
}

/// Pairs emissive triangles (triangle, unit normal) into parallelograms: same material,
/// one edge shared with opposite windings, normals within 1e-4 rad, and the far corners
/// mirror each other through the edge's midpoint (to 1e-5 of the edge, plus the
/// rounding of the coordinates' size). Greedy, in triangle order: a triangle pairs with
/// the earlier, still unpaired triangle that first opened one of its edges (its edges in
/// order), if that one fits; merges a non-manifold mesh would allow may be missed, but
/// the result is deterministic.
fn parallelogram_partners(tris: Triangles<'_>, emissive: &[(usize, Vec3)]) -> Vec<Pairing> {
    use std::collections::HashMap;
    let bits = |p: Vec3| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
    // Directed edge (from, to) of each not yet paired triangle → its index in `emissive`.
    let mut open: HashMap<([u32; 3], [u32; 3]), usize> = HashMap::new();
    let mut pairing = vec![Pairing::Alone; emissive.len()];
    for (k, &(t, normal)) in emissive.iter().enumerate() {
        let v = tris.positions[t];
        let found = (0..3).find_map(|e| {
            let (a, b, far) = (v[e], v[(e + 1) % 3], v[(e + 2) % 3]);
            let &j = open.get(&(bits(b), bits(a)))?;
            let (u, un) = emissive[j];
            let w = tris.positions[u];
            // Triangle j, which comes first, opened this edge as its edge (b, a).
            let edge = (0..3).find(|&f| w[f] == b && w[(f + 1) % 3] == a)?;
            let edge_len = (b - a).length();
            let fits = pairing[j] == Pairing::Alone
                && tris.material[u] == tris.material[t]
                && un.dot(normal) > 0.0
                && un.cross(normal).length() < 1e-4
                && (0..3).any(|f| {
                    // The other's far corner is the one not on the shared edge.
                    let q = w[f];
                    q != a
                        && q != b
                        && ((q + far) - (a + b)).length()
                            <= 1e-5 * edge_len + 8.0 * f32::EPSILON * (a.abs() + b.abs()).max_element()
                });
            fits.then_some((j, edge, far))
        });
        match found {
            Some((j, edge, far)) => {
                let w = tris.positions[emissive[j].0];
                pairing[j] = Pairing::First { other: t, edge, opposite: far };
                pairing[k] = Pairing::Second;
                for f in 0..3 {
                    open.remove(&(bits(w[f]), bits(w[(f + 1) % 3])));
                }
            }
            None => {
                for e in 0..3 {
                    open.entry((bits(v[e]), bits(v[(e + 1) % 3]))).or_insert(k);
                }
            }
        }
    }
    pairing
}

/// Shadow rays per light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleCounts {
    /// Per polygonal light and per sun with an angular radius; 0 skips visibility.
    pub light: u32,
    /// Cosine-weighted rays for the sky.
    pub sky: u32,
}

/// A shading point.
#[derive(Clone, Copy, Debug)]
pub struct Receiver {
    pub position: Vec3,
    /// Normal of the cosine term (the shading normal).
    pub normal: Vec3,
    /// Geometric normal of the surface, for offsetting ray origins.
    pub geometric: Vec3,
}

/// How one light's direct irradiance arrives at a receiver.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arrival {
    /// Which light, in [`LightSet`] order (polygons, punctual, directional, sky).
    pub light: u32,
    /// Irradiance contributed (visibility included).
    pub irradiance: Rgb,
    /// Unit mean direction toward the light.
    pub direction: Vec3,
    /// Solid angle the light subtends (0 for point lights).
    pub solid_angle: f32,
}

/// Sutherland–Hodgman clip of a convex polygon to `(q − p)·n ≥ 0`.
fn clip_to_hemisphere(poly: &[Vec3], p: Vec3, n: Vec3, out: &mut Vec<Vec3>) {
    out.clear();
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let da = (a - p).dot(n);
        let db = (b - p).dot(n);
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out.push(a + t * (b - a));
        }
    }
}

/// Lambert's vector irradiance Φ/L of the polygon `poly` seen from `p` (unit radiance):
/// ½ Σ Θ_i γ_i, oriented toward the polygon.
pub fn polygon_vector_irradiance(poly: &[Vec3], p: Vec3) -> Vec3 {
    let mut phi = Vec3::ZERO;
    for i in 0..poly.len() {
        let a = poly[i] - p;
        let b = poly[(i + 1) % poly.len()] - p;
        let c = a.cross(b);
        let len = c.length();
        if len > 0.0 {
            let theta = len.atan2(a.dot(b));
            phi += theta * (c / len);
        }
    }
    let centroid = poly.iter().copied().sum::<Vec3>() / poly.len() as f32 - p;
    if phi.dot(centroid) < 0.0 { -0.5 * phi } else { 0.5 * phi }
}

/// Solid angle of a convex polygon seen from `p` (fan of Van Oosterom–Strackee triangles).
pub fn polygon_solid_angle(poly: &[Vec3], p: Vec3) -> f32 {
    let a = poly[0] - p;
    let mut omega = 0.0;
    for i in 1..poly.len().saturating_sub(1) {
        let b = poly[i] - p;
        let c = poly[i + 1] - p;
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c)).abs();
        let den = la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la;
        omega += 2.0 * num.atan2(den);
    }
    omega
}

/// Uniform point on a convex polygon (fan triangulation chosen by area) from `u`.
fn sample_polygon(poly: &[Vec3], areas: &[f32], total: f32, u: Vec2) -> Vec3 {
    let mut x = u.x * total;
    for (k, &a) in areas.iter().enumerate() {
        if x < a || k + 1 == areas.len() {
            let ux = (x / a.max(f32::MIN_POSITIVE)).clamp(0.0, 1.0 - f32::EPSILON);
            let b = square_to_triangle(Vec2::new(ux, u.y));
            return crate::triangle::interpolate(&[poly[0], poly[k + 1], poly[k + 2]], b);
        }
        x -= a;
    }
    poly[0]
}

/// Reusable scratch for [`irradiance`], and the count of shadow rays it traced.
#[derive(Default)]
pub struct Scratch {
    clipped: Vec<Vec3>,
    areas: Vec<f32>,
    pub shadow_rays: u64,
}

/// Shadow ray from the receiver toward `target` (a point on a surface with normal
/// `target_normal`, or `None` for a point in space); true when something is in between.
fn blocked(caster: &RayCaster<'_>, r: &Receiver, target: Vec3, target_normal: Option<Vec3>, rays: &mut u64) -> bool {
    let dir = target - r.position;
    // Light from below the geometric surface (allowed by a tilted shading normal) would
    // reach the receiver through the surface itself: a leak. It is blocked.
    if r.geometric.dot(dir) <= 0.0 {
        return true;
    }
    *rays += 1;
    let ng = r.geometric;
    let origin = offset_ray_origin(r.position, ng);
    let end = match target_normal {
        Some(n) => offset_ray_origin(target, if n.dot(-dir) >= 0.0 { n } else { -n }),
        None => target,
    };
    caster.occluded(origin, end - origin, 1.0)
}

/// Whether a ray from the receiver along unit `dir` escapes to infinity.
fn escapes(caster: &RayCaster<'_>, r: &Receiver, dir: Vec3, rays: &mut u64) -> bool {
    if r.geometric.dot(dir) <= 0.0 {
        return false;
    }
    *rays += 1;
    !caster.occluded(offset_ray_origin(r.position, r.geometric), dir, f32::INFINITY)
}

/// One pixel's light samples as one low-discrepancy run: camera sample `sample` of the
/// pixel takes points `sample·n .. (sample + 1)·n` of the R2 sequence shifted by
/// `shift` (per light, the shift moves on by a light-dependent offset). The pixel's
/// samples then stratify each light together rather than each by itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelSequence {
    pub shift: Vec2,
    pub sample: u32,
}

/// The R2 shift and first index of `count` samples of light `light`: the pixel's run
/// where there is one, else a fresh shift from `rng`.
fn run_of(sequence: Option<PixelSequence>, light: u32, count: u32, rng: &mut Pcg32) -> (Vec2, u64) {
    match sequence {
        Some(p) => {
            // In f64, fractional part first: exact enough for any light index.
            let k = (f64::from(light) + 1.0) * 0.618_033_988_749_895;
            let offset =
                Vec2::new((k * 0.754_877_666_246_693).fract() as f32, (k * 0.569_840_290_998_053).fract() as f32);
            ((p.shift + offset).fract(), u64::from(p.sample) * u64::from(count))
        }
        None => (Vec2::new(rng.next_f32(), rng.next_f32()), 0),
    }
}

/// Direct irradiance at `r` from every light in `set`, with shadow rays; appends one
/// [`Arrival`] per light that contributes to `arrivals`. `rng` drives the stratification.
pub fn irradiance(
    caster: &RayCaster<'_>,
    set: &LightSet,
    r: &Receiver,
    counts: SampleCounts,
    rng: &mut Pcg32,
    scratch: &mut Scratch,
    arrivals: &mut Vec<Arrival>,
) -> Rgb {
    irradiance_in(caster, set, r, counts, None, rng, scratch, arrivals)
}

/// [`irradiance`] with the light samples taken from a pixel's run ([`PixelSequence`]).
#[allow(clippy::too_many_arguments)]
pub fn irradiance_in(
    caster: &RayCaster<'_>,
    set: &LightSet,
    r: &Receiver,
    counts: SampleCounts,
    sequence: Option<PixelSequence>,
    rng: &mut Pcg32,
    scratch: &mut Scratch,
    arrivals: &mut Vec<Arrival>,
) -> Rgb {
    let mut total = Rgb::ZERO;
    let n = r.normal;
    let mut id = 0u32;
    let report = |light: u32, e: Rgb, direction: Vec3, solid_angle: f32, arrivals: &mut Vec<Arrival>| {
        if e.max_element() > 0.0 {
            arrivals.push(Arrival { light, irradiance: e, direction, solid_angle });
        }
        e
    };

    for light in &set.polygons {
        let this = id;
        id += 1;
        let poly = &light.vertices[..light.count];
        let side = (r.position - poly[0]).dot(light.normal);
        if !light.two_sided && side <= 0.0 {
            continue;
        }
        clip_to_hemisphere(poly, r.position, n, &mut scratch.clipped);
        if scratch.clipped.len() < 3 {
            continue;
        }
        let clipped = &scratch.clipped;
        let phi = polygon_vector_irradiance(clipped, r.position);
        let unoccluded = phi.dot(n).max(0.0);
        if unoccluded <= 0.0 {
            continue;
        }
        let visibility = if counts.light == 0 {
            1.0
        } else {
            // A quad that the horizon does not cut (every quad light is a parallelogram)
            // is sampled through its own parameterisation, which keeps the sequence's
            // stratification; cutting the square into two fan triangles broke it, and
            // 16 shadow rays over the Cornell box's light gave more error than 8 + 8 over
            // its two triangles. A clipped polygon is sampled by its fan, by area.
            let whole_quad = light.count == 4 && clipped[..] == poly[..];
            scratch.areas.clear();
            let mut area = 0.0;
            if !whole_quad {
                for k in 1..clipped.len() - 1 {
                    let a = 0.5 * (clipped[k] - clipped[0]).cross(clipped[k + 1] - clipped[0]).length();
                    scratch.areas.push(a);
                    area += a;
                }
            }
            let (shift, first) = run_of(sequence, this, counts.light, rng);
            let (mut seen, mut all) = (0.0f64, 0.0f64);
            for k in 0..counts.light {
                let u = r2(first + u64::from(k), shift);
                let q =
                    if whole_quad { light.sample_uniform(u) } else { sample_polygon(clipped, &scratch.areas, area, u) };
                let d = q - r.position;
                let d2 = d.length_squared();
                let w = f64::from((n.dot(d)).max(0.0) * light.normal.dot(d).abs() / (d2 * d2).max(f32::MIN_POSITIVE));
                if w > 0.0 {
                    all += w;
                    if !blocked(caster, r, q, Some(light.normal), &mut scratch.shadow_rays) {
                        seen += w;
                    }
                }
            }
            if all > 0.0 { (seen / all) as f32 } else { 1.0 }
        };
        let e = light.radiance * unoccluded * visibility;
        let direction = phi.normalize_or_zero();
        let omega = polygon_solid_angle(clipped, r.position);
        total += report(this, e, direction, omega, arrivals);
    }

    for kind in &set.punctual {
        let this = id;
        id += 1;
        let (position, intensity) = match *kind {
            LightKind::Point { position, intensity } => (position, intensity),
            LightKind::Spot { position, direction, intensity, cutoff_angle, beam_width } => {
                let to_receiver = (r.position - position).normalize_or_zero();
                let theta = to_receiver.dot(direction).clamp(-1.0, 1.0).acos();
                let falloff = if theta <= beam_width {
                    1.0
                } else if theta >= cutoff_angle {
                    0.0
                } else {
                    (cutoff_angle - theta) / (cutoff_angle - beam_width)
                };
                (position, intensity * falloff)
            }
            _ => continue,
        };
        let d = position - r.position;
        let d2 = d.length_squared();
        let cos = n.dot(d) / d2.sqrt();
        if !(cos > 0.0 && d2 > 0.0)
            || intensity.max_element() <= 0.0
            || blocked(caster, r, position, None, &mut scratch.shadow_rays)
        {
            continue;
        }
        total += report(this, intensity * cos / d2, d / d2.sqrt(), 0.0, arrivals);
    }

    for &(direction, e_perp, alpha) in &set.directional {
        let this = id;
        id += 1;
        let to_light = -direction;
        let e = if alpha <= 0.0 || counts.light == 0 {
            let cos = n.dot(to_light);
            if cos <= 0.0 || !escapes(caster, r, to_light, &mut scratch.shadow_rays) { Rgb::ZERO } else { e_perp * cos }
        } else {
            let cos_max = alpha.cos();
            let (shift, first) = run_of(sequence, this, counts.light, rng);
            let mut sum = 0.0f32;
            for k in 0..counts.light {
                let w = to_world(square_to_cone(r2(first + u64::from(k), shift), cos_max), to_light);
                let cos = n.dot(w);
                if cos > 0.0 && escapes(caster, r, w, &mut scratch.shadow_rays) {
                    sum += cos;
                }
            }
            e_perp * (sum / counts.light as f32) / (0.5 * (1.0 + cos_max))
        };
        let omega = 2.0 * PI * (1.0 - alpha.cos());
        total += report(this, e, to_light, omega, arrivals);
    }

    if set.sky != Rgb::ZERO {
        let this = id;
        let fraction = if counts.sky == 0 {
            1.0
        } else {
            let (shift, first) = run_of(sequence, this, counts.sky, rng);
            let seen = (0..counts.sky)
                .filter(|&k| {
                    escapes(
                        caster,
                        r,
                        to_world(square_to_cosine_hemisphere(r2(first + u64::from(k), shift)), n),
                        &mut scratch.shadow_rays,
                    )
                })
                .count();
            seen as f32 / counts.sky as f32
        };
        total += report(this, set.sky * PI * fraction, n, 2.0 * PI * fraction, arrivals);
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raycast;
    use crate::scene::TriangleMesh;

    fn square_light(size: f32, height: f32, radiance: f32) -> LightSet {
        let h = size / 2.0;
        LightSet {
            polygons: vec![PolygonLight {
                vertices: [
                    Vec3::new(-h, height, -h),
                    Vec3::new(h, height, -h),
                    Vec3::new(h, height, h),
                    Vec3::new(-h, height, h),
                ],
                count: 4,
                normal: -Vec3::Y,
                radiance: Rgb::splat(radiance),
                two_sided: false,
                triangles: [NO_TRIANGLE; 2],
            }],
            ..Default::default()
        }
    }

    /// Irradiance under a w×w square at height h, at floor point (x, 0, 0): the
    /// classic parallel-rectangle form factor, summed over four corner rectangles
    /// (each F = 1/(2π)[X/√(1+X²) atan(Y/√(1+X²)) + Y/√(1+Y²) atan(X/√(1+Y²))]).
    fn parallel_square(w: f64, h: f64, x: f64) -> f64 {
        let f = |a: f64, b: f64| {
            let (xx, yy) = (a / h, b / h);
            let s = a.signum() * b.signum();
            let (xx, yy) = (xx.abs(), yy.abs());
            s * (xx / (1.0 + xx * xx).sqrt() * (yy / (1.0 + xx * xx).sqrt()).atan()
                + yy / (1.0 + yy * yy).sqrt() * (xx / (1.0 + yy * yy).sqrt()).atan())
                / (2.0 * std::f64::consts::PI)
        };
        // Rectangle [x0, x1] × [z0, z1] relative to the receiver, by inclusion-exclusion.
        let (x0, x1, z0, z1) = (-w / 2.0 - x, w / 2.0 - x, -w / 2.0, w / 2.0);
        let corner = |a: f64, b: f64| f(a, b);
        let ff = corner(x1, z1) - corner(x0, z1) - corner(x1, z0) + corner(x0, z0);
        std::f64::consts::PI * ff
    }

    fn empty_caster_tris() -> TriangleMesh {
        TriangleMesh::default()
    }

    #[test]
    fn square_light_matches_the_closed_form_from_centre_to_far_edge() {
        let mesh = empty_caster_tris();
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let set = square_light(1.0, 0.5, 1.0);
        let mut rng = Pcg32::new(1, 1);
        let mut scratch = Scratch::default();
        for x in [0.0f32, 0.1, 0.25, 0.4, 0.5, 0.75, 1.5] {
            let r = Receiver { position: Vec3::new(x, 0.0, 0.0), normal: Vec3::Y, geometric: Vec3::Y };
            let e =
                irradiance(&caster, &set, &r, SampleCounts { light: 16, sky: 0 }, &mut rng, &mut scratch, &mut vec![]);
            let expected = parallel_square(1.0, 0.5, f64::from(x));
            assert!(((f64::from(e.x) - expected) / expected).abs() < 5e-3, "x {x}: {} vs {expected}", e.x);
        }
    }

    fn lamp(name: &str, radiance: f32) -> Material {
        Material { emission: Rgb::splat(radiance), ..Material::default_diffuse(name) }
    }

    #[test]
    fn two_triangles_of_a_quad_are_one_quad_light_and_other_pairs_stay_apart() {
        let (a, b, c, d) =
            (Vec3::new(0.0, 1.0, 0.0), Vec3::new(1.0, 1.0, 0.0), Vec3::new(1.0, 1.0, 1.0), Vec3::new(0.0, 1.0, 1.0));
        let materials = [lamp("lamp", 2.0), lamp("other", 2.0)];
        let set_of = |faces: &[([Vec3; 3], u32)]| {
            let mut mesh = TriangleMesh::default();
            for &(v, m) in faces {
                mesh.push(v, [-Vec3::Y; 3], [Vec2::ZERO; 3], m);
            }
            LightSet::collect(mesh.view(), &materials, &[])
        };
        // Facing down (clockwise seen from above), split along either diagonal, in
        // either order.
        for faces in
            [[([a, b, c], 0), ([a, c, d], 0)], [([b, c, d], 0), ([a, b, d], 0)], [([a, c, d], 0), ([a, b, c], 0)]]
        {
            let set = set_of(&faces);
            assert_eq!(set.polygons.len(), 1, "{faces:?}");
            let quad = set.polygons[0];
            assert_eq!((quad.count, quad.triangles), (4, [0, 1]));
            // A parallelogram, wound about its normal (down).
            let v = quad.vertices;
            assert!((v[0] + v[2] - v[1] - v[3]).length() < 1e-6, "{v:?}");
            assert!((v[1] - v[0]).cross(v[3] - v[0]).normalize().dot(quad.normal) > 0.999);
            assert!((quad.normal + Vec3::Y).length() < 1e-6);
            // It lights a point below as the two triangles do (Lambert's formula, exact).
            let p = Vec3::new(0.3, 0.0, 0.6);
            let one = polygon_vector_irradiance(&v, p).dot(Vec3::Y);
            let two: f32 = faces.iter().map(|(t, _)| polygon_vector_irradiance(t, p).dot(Vec3::Y)).sum();
            assert!((one - two).abs() < 1e-5 * two, "{one} against {two}");
        }
        // Different materials, a kite (not a parallelogram), a fold out of plane, and a
        // triangle sharing a corner only: no merge.
        let kite = Vec3::new(0.2, 1.0, -0.9);
        let fold = Vec3::new(1.0, 1.3, -1.0);
        for faces in [
            [([a, b, c], 0), ([a, c, d], 1)],
            [([a, b, c], 0), ([b, a, kite], 0)],
            [([a, b, c], 0), ([b, a, fold], 0)],
            [([a, b, c], 0), ([a, Vec3::new(-1.0, 1.0, 0.0), Vec3::new(0.0, 1.0, -1.0)], 0)],
        ] {
            let set = set_of(&faces);
            assert_eq!(set.polygons.len(), 2, "{faces:?}");
            assert!(set.polygons.iter().all(|p| p.count == 3 && p.triangles[1] == NO_TRIANGLE));
        }
        // Far from the origin, where coordinates round to 1e-4, it still pairs.
        let far = Vec3::new(1000.0, 0.0, -2000.0);
        let set = set_of(&[([a + far, b + far, c + far], 0), ([a + far, c + far, d + far], 0)]);
        assert_eq!(set.polygons.len(), 1);
        // A triangle whose first shared edge is another material's pairs along a later
        // edge with the triangle that fits.
        let beyond = Vec3::new(0.5, 1.0, -1.0);
        let set = set_of(&[([b, a, beyond], 1), ([a, c, d], 0), ([a, b, c], 0)]);
        assert_eq!(set.polygons.iter().map(|p| p.count).collect::<Vec<_>>(), [3, 4]);
        assert_eq!(set.polygons[1].triangles, [1, 2]);
        // Three triangles: the first two pair, the third stays alone.
        let e = Vec3::new(2.0, 1.0, 1.0);
        let set = set_of(&[([a, b, c], 0), ([a, c, d], 0), ([c, b, e], 0)]);
        assert_eq!(set.polygons.iter().map(|p| p.count).collect::<Vec<_>>(), [4, 3]);
        assert_eq!(set.polygons[1].triangles, [2, NO_TRIANGLE]);
    }

    #[test]
    fn an_unclipped_quad_is_sampled_through_its_own_square() {
        // A receiver under a quad light whose left half an occluder hides: 16 shadow rays
        // of one R2 run over the quad's own parameter square find the visible half with
        // less squared error than 8 + 8 over its two triangles (the quad as two emissive
        // triangles, before they were merged), over 256 shifts of the run.
        let mut mesh = TriangleMesh::default();
        let (o0, o1, o2, o3) = (
            Vec3::new(-5.0, 0.5, -5.0),
            Vec3::new(0.0, 0.5, -5.0),
            Vec3::new(0.0, 0.5, 5.0),
            Vec3::new(-5.0, 0.5, 5.0),
        );
        mesh.push([o0, o2, o1], [Vec3::Y; 3], [Vec2::ZERO; 3], 0);
        mesh.push([o0, o3, o2], [Vec3::Y; 3], [Vec2::ZERO; 3], 0);
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let quad = square_light(1.0, 1.0, 1.0);
        let q = quad.polygons[0];
        let half = |v: [Vec3; 3]| PolygonLight { vertices: [v[0], v[1], v[2], v[2]], count: 3, ..q };
        let v = q.vertices;
        let halves =
            LightSet { polygons: vec![half([v[0], v[1], v[2]]), half([v[0], v[2], v[3]])], ..Default::default() };
        let r = Receiver { position: Vec3::ZERO, normal: Vec3::Y, geometric: Vec3::Y };
        let exact = 0.5 * polygon_vector_irradiance(&v, r.position).dot(r.normal);
        let squared_error = |set: &LightSet, rays: u32| {
            (0..256u64)
                .map(|k| {
                    let mut rng = Pcg32::new(9, k);
                    let seq = PixelSequence { shift: Vec2::new(rng.next_f32(), rng.next_f32()), sample: 0 };
                    let counts = SampleCounts { light: rays, sky: 0 };
                    let e = irradiance_in(
                        &caster,
                        set,
                        &r,
                        counts,
                        Some(seq),
                        &mut rng,
                        &mut Scratch::default(),
                        &mut vec![],
                    );
                    f64::from((e.x - exact) / exact).powi(2)
                })
                .sum::<f64>()
                / 256.0
        };
        let (whole, split) = (squared_error(&quad, 16), squared_error(&halves, 8));
        assert!(whole < 0.3 * split, "quad {whole:.2e} against two triangles {split:.2e}");
    }

    #[test]
    fn receiver_touching_the_light_is_finite_and_near_pi_l() {
        let mesh = empty_caster_tris();
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let set = square_light(2.0, 1e-6, 3.0);
        let r = Receiver { position: Vec3::ZERO, normal: Vec3::Y, geometric: Vec3::Y };
        let e = irradiance(
            &caster,
            &set,
            &r,
            SampleCounts { light: 16, sky: 0 },
            &mut Pcg32::new(2, 2),
            &mut Scratch::default(),
            &mut vec![],
        );
        let expected = parallel_square(2.0, 1e-6, 0.0) * 3.0;
        assert!(e.x.is_finite() && ((f64::from(e.x) - expected) / expected).abs() < 1e-2, "{} vs {expected}", e.x);
        assert!((expected - 3.0 * std::f64::consts::PI).abs() < 1e-4);
    }

    #[test]
    fn back_of_a_one_sided_light_is_dark_and_horizon_clipping_is_exact() {
        let mesh = empty_caster_tris();
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let set = square_light(1.0, 0.5, 1.0);
        let above = Receiver { position: Vec3::new(0.0, 1.0, 0.0), normal: -Vec3::Y, geometric: -Vec3::Y };
        let counts = SampleCounts { light: 4, sky: 0 };
        let mut s = Scratch::default();
        assert_eq!(irradiance(&caster, &set, &above, counts, &mut Pcg32::new(1, 1), &mut s, &mut vec![]), Rgb::ZERO);
        // A receiver whose tangent plane cuts through the light (normal tilted 60° from
        // vertical): the clipped closed form against brute-force quadrature of
        // L cosθ_r⁺ cosθ_l / d² over the light.
        let p = Vec3::new(0.1, 0.2, 0.05);
        let nr = Vec3::new(60f32.to_radians().sin(), 60f32.to_radians().cos(), 0.0);
        let r = Receiver { position: p, normal: nr, geometric: nr };
        let e = irradiance(
            &caster,
            &set,
            &r,
            SampleCounts { light: 0, sky: 0 },
            &mut Pcg32::new(1, 1),
            &mut s,
            &mut vec![],
        )
        .x;
        let steps = 1000;
        let mut quad = 0.0f64;
        for i in 0..steps {
            for j in 0..steps {
                let q = Vec3::new(-0.5 + (i as f32 + 0.5) / steps as f32, 0.5, -0.5 + (j as f32 + 0.5) / steps as f32);
                let d = q - p;
                let d2 = d.length_squared();
                let cr = (nr.dot(d) / d2.sqrt()).max(0.0);
                let cl = (d.y / d2.sqrt()).max(0.0);
                quad += f64::from(cr * cl / d2) / f64::from(steps * steps);
            }
        }
        assert!(((f64::from(e) - quad) / quad).abs() < 1e-3, "clipped {e} vs quadrature {quad}");
    }

    #[test]
    fn point_light_follows_inverse_square_and_cosine() {
        let mesh = empty_caster_tris();
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let set = LightSet {
            punctual: vec![LightKind::Point { position: Vec3::new(0.0, 2.0, 0.0), intensity: Rgb::splat(8.0) }],
            ..Default::default()
        };
        let counts = SampleCounts { light: 1, sky: 0 };
        for (x, n) in [(0.0f32, Vec3::Y), (2.0, Vec3::Y), (0.0, Vec3::new(1.0, 1.0, 0.0).normalize())] {
            let r = Receiver { position: Vec3::new(x, 0.0, 0.0), normal: n, geometric: n };
            let e =
                irradiance(&caster, &set, &r, counts, &mut Pcg32::new(1, 1), &mut Scratch::default(), &mut vec![]).x;
            let d = Vec3::new(0.0, 2.0, 0.0) - r.position;
            let expected = 8.0 * n.dot(d.normalize()) / d.length_squared();
            assert!((e - expected).abs() < 1e-5 * expected, "{e} vs {expected}");
        }
    }

    #[test]
    fn unoccluded_plane_under_a_sky_gets_pi_l() {
        let mesh = empty_caster_tris();
        let b = raycast::build(&mesh.positions);
        let caster = RayCaster::new(&b.nodes, mesh.view());
        let set = LightSet { sky: Rgb::new(1.0, 2.0, 0.5), ..Default::default() };
        let r = Receiver { position: Vec3::ZERO, normal: Vec3::Y, geometric: Vec3::Y };
        let mut arrivals = vec![];
        let e = irradiance(
            &caster,
            &set,
            &r,
            SampleCounts { light: 1, sky: 64 },
            &mut Pcg32::new(3, 3),
            &mut Scratch::default(),
            &mut arrivals,
        );
        assert!((e - Rgb::new(1.0, 2.0, 0.5) * PI).length() < 1e-5, "{e}");
        assert_eq!(arrivals.len(), 1);
    }

    #[test]
    fn an_occluder_casts_a_shadow_with_the_expected_penumbra() {
        // A 0.2-wide light at height 1 and a large occluder plane at height 0.5 with an
        // edge at x = 0: by similar triangles the penumbra on the floor spans
        // |x| < 0.1 (light half-width · (1 − 0.5)/0.5). Umbra for x < −0.1, lit beyond 0.1.
        let mut mesh = TriangleMesh::default();
        let o = Vec3::new(-10.0, 0.5, -10.0);
        let (u, v) = (Vec3::X * 10.0, Vec3::Z * 20.0);
        mesh.push([o, o + v, o + u + v], [-Vec3::Y; 3], [Vec2::ZERO; 3], 0);
        mesh.push([o, o + u + v, o + u], [-Vec3::Y; 3], [Vec2::ZERO; 3], 0);
        let b = raycast::build(&mesh.positions);
        let mut ordered = TriangleMesh::default();
        for &i in &b.order {
            let i = i as usize;
            ordered.push(mesh.positions[i], mesh.normals[i], mesh.uvs[i], 0);
        }
        let caster = RayCaster::new(&b.nodes, ordered.view());
        let set = square_light(0.2, 1.0, 1.0);
        let counts = SampleCounts { light: 256, sky: 0 };
        let e_at = |x: f32| {
            let r = Receiver { position: Vec3::new(x, 0.0, 0.0), normal: Vec3::Y, geometric: Vec3::Y };
            irradiance(&caster, &set, &r, counts, &mut Pcg32::new(5, 5), &mut Scratch::default(), &mut vec![]).x
        };
        let full = parallel_square(0.2, 1.0, 0.0) as f32;
        assert_eq!(e_at(-0.12), 0.0);
        assert!((e_at(0.12) - parallel_square(0.2, 1.0, 0.12) as f32).abs() < 1e-4 * full);
        let mid = e_at(0.0) / full;
        assert!((mid - 0.5).abs() < 0.03, "half shadowed at the edge: {mid}");
        let q = e_at(0.05) / parallel_square(0.2, 1.0, 0.05) as f32;
        assert!((q - 0.75).abs() < 0.05, "three quarters visible at x = 0.05: {q}");

        // A pixel of 4 camera samples with 4 shadow rays each, in the penumbra: one run
        // of 16 points over the light (PixelSequence) errs less than 4 runs of 4 (by a third
        // in squared error here).
        let truth = e_at(0.05);
        let r = Receiver { position: Vec3::new(0.05, 0.0, 0.0), normal: Vec3::Y, geometric: Vec3::Y };
        let four = SampleCounts { light: 4, sky: 0 };
        let (mut joint, mut apart) = (0.0f64, 0.0f64);
        for pixel in 0..200u64 {
            let mut rng = Pcg32::new(pixel, 9);
            let shift = Vec2::new(rng.next_f32(), rng.next_f32());
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for sample in 0..4 {
                let seq = Some(PixelSequence { shift, sample });
                a += irradiance_in(&caster, &set, &r, four, seq, &mut rng, &mut Scratch::default(), &mut vec![]).x;
                b += irradiance(&caster, &set, &r, four, &mut rng, &mut Scratch::default(), &mut vec![]).x;
            }
            joint += f64::from((a / 4.0 - truth).powi(2));
            apart += f64::from((b / 4.0 - truth).powi(2));
        }
        assert!(joint < 0.8 * apart, "one run {:.3e} vs four {:.3e} (squared error)", joint, apart);
    }
}
