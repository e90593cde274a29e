//! The reference: an unbiased path tracer over the same triangles, materials, lights and
//! camera as gather (pbrt-v4 ch. 13, "Light Transport I"; Veach 1997 ch. 9 for MIS).
//!
//! At every vertex, next-event estimation picks one light (probability ∝ its power) and
//! samples it: a polygon uniformly by area, the sky by cosine-weighted directions, a sun
//! uniformly over its cone, point, spot and ideal directional lights exactly. The BSDF is
//! sampled for the next direction ([`crate::bsdf`]); emission found by BSDF sampling
//! (emissive triangles, the sky) and the light sample are combined by the power heuristic.
//! Lights that no ray can hit (quad lights, which are not geometry, suns, point lights)
//! take their light sample at full weight. Russian roulette starts at the fifth vertex
//! (Mitsuba's default), with survival probability min(max throughput, 1).
//!
//! Path length follows Mitsuba's `max_depth`: the number of path segments, so 1 shows
//! emitters seen directly, 2 adds direct light, 3 one indirect bounce (what gather
//! computes), `None` is full transport. Each sample has its own random stream from the
//! seed, the pixel and the sample index, so the image is the same for any thread count,
//! and passes add up to the same image as one long render.

use crate::Rgb;
use crate::bsdf::{self, Bsdf};
use crate::camera::Camera;
use crate::direct_light::{LightSet, NO_TRIANGLE, PolygonLight};
use crate::light::LightKind;
use crate::material::{Material, MaterialKind};
use crate::raycast::{RayCaster, offset_ray_origin};
use crate::rng::Pcg32;
use crate::sampling::{orthonormal_basis, square_to_cone, square_to_cosine_hemisphere, to_world};
use crate::texture::{Shading, Texture};
use glam::{Vec2, Vec3};
use rayon::prelude::*;
use std::f32::consts::PI;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceParams {
    /// Mitsuba's `max_depth`; `None` for unlimited.
    pub max_depth: Option<u32>,
    pub seed: u64,
}

/// One emitter as NEE sees it.
#[derive(Clone, Copy, Debug)]
enum Emitter {
    Polygon(PolygonLight, f32),
    Punctual(LightKind),
    Directional { direction: Vec3, irradiance: Rgb, cos_max: f32 },
    Sky(Rgb),
}

/// Light selection and the emitter index of every emissive triangle.
pub struct LightSampler {
    emitters: Vec<Emitter>,
    cdf: Vec<f32>,
    probability: Vec<f32>,
    /// Index into `emitters` per triangle (u32::MAX when not emissive).
    of_triangle: Vec<u32>,
    sky: Option<usize>,
}

fn polygon_area(p: &PolygonLight) -> f32 {
    let v = &p.vertices;
    let tri = 0.5 * (v[1] - v[0]).cross(v[2] - v[0]).length();
    if p.count == 4 { 2.0 * tri } else { tri }
}

impl LightSampler {
    /// `scene_radius` scales the selection weight of lights at infinity.
    pub fn new(lights: &LightSet, caster: &RayCaster<'_>, scene_radius: f32) -> Self {
        let lum = |c: Rgb| (0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z).max(0.0);
        let mut emitters = Vec::new();
        let mut weight = Vec::new();
        for p in &lights.polygons {
            let a = polygon_area(p);
            emitters.push(Emitter::Polygon(*p, a));
            weight.push(lum(p.radiance) * a * PI * if p.two_sided { 2.0 } else { 1.0 });
        }
        for k in &lights.punctual {
            let i = match k {
                LightKind::Point { intensity, .. } | LightKind::Spot { intensity, .. } => *intensity,
                _ => Rgb::ZERO,
            };
            emitters.push(Emitter::Punctual(*k));
            weight.push(lum(i) * 4.0 * PI);
        }
        for &(direction, irradiance, alpha) in &lights.directional {
            emitters.push(Emitter::Directional { direction, irradiance, cos_max: alpha.cos() });
            weight.push(lum(irradiance) * PI * scene_radius * scene_radius);
        }
        let mut sky = None;
        if lights.sky != Rgb::ZERO {
            sky = Some(emitters.len());
            emitters.push(Emitter::Sky(lights.sky));
            weight.push(lum(lights.sky) * PI * PI * scene_radius * scene_radius);
        }
        let total: f32 = weight.iter().sum();
        let probability: Vec<f32> = if total > 0.0 {
            weight.iter().map(|w| w / total).collect()
        } else {
            vec![1.0 / emitters.len().max(1) as f32; emitters.len()]
        };
        let mut cdf = Vec::with_capacity(probability.len());
        let mut acc = 0.0;
        for p in &probability {
            acc += p;
            cdf.push(acc);
        }
        // The emitter a ray finds when it hits an emissive triangle: the polygon made of it.
        let mut of_triangle = vec![u32::MAX; caster.triangles().len()];
        for (e, p) in lights.polygons.iter().enumerate() {
            for &t in p.triangles.iter().filter(|&&t| t != NO_TRIANGLE) {
                if let Some(slot) = of_triangle.get_mut(t as usize) {
                    *slot = e as u32;
                }
            }
        }
        LightSampler { emitters, cdf, probability, of_triangle, sky }
    }

    fn pick(&self, u: f32) -> Option<usize> {
        if self.emitters.is_empty() {
            return None;
        }
        Some(self.cdf.partition_point(|&c| c <= u).min(self.emitters.len() - 1))
    }
}

/// One pixel's sums over samples.
#[derive(Clone, Copy, Debug, Default)]
pub struct PixelSum {
    pub beauty: Rgb,
    pub direct: Rgb,
    pub indirect: Rgb,
    pub albedo: Rgb,
    pub normal: Vec3,
    pub depth: f32,
}

fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}

/// Everything a trace reads.
pub struct Tracer<'a> {
    pub caster: &'a RayCaster<'a>,
    pub materials: &'a [Material],
    /// The textures the materials name ([`crate::texture`]).
    pub textures: &'a [Texture<'a>],
    pub sampler: LightSampler,
    pub params: TraceParams,
}

struct Vertex {
    p: Vec3,
    ng: Vec3,
    ns: Vec3,
    material: u32,
    front: bool,
    triangle: u32,
    uv: Vec2,
}

impl Tracer<'_> {
    fn intersect(&self, origin: Vec3, dir: Vec3) -> Option<(Vertex, f32)> {
        let h = self.caster.surface_hit(origin, dir)?;
        let v = Vertex {
            p: h.position,
            ng: h.geometric,
            ns: h.shading,
            material: h.material,
            front: h.front,
            triangle: h.triangle,
            uv: h.uv,
        };
        Some((v, h.t))
    }

    /// True when the segment from `from` (off the surface on the side of `dir`) to the
    /// point `to` (off its surface `to_normal`, or a point in space) is clear.
    fn visible(&self, v: &Vertex, to: Vec3, to_normal: Option<Vec3>) -> bool {
        let dir = to - v.p;
        let o = offset_ray_origin(v.p, if v.ng.dot(dir) >= 0.0 { v.ng } else { -v.ng });
        let end = match to_normal {
            Some(n) => offset_ray_origin(to, if n.dot(-dir) >= 0.0 { n } else { -n }),
            None => to,
        };
        !self.caster.occluded(o, end - o, 1.0)
    }

    fn escapes(&self, v: &Vertex, dir: Vec3) -> bool {
        let o = offset_ray_origin(v.p, if v.ng.dot(dir) >= 0.0 { v.ng } else { -v.ng });
        !self.caster.occluded(o, dir, f32::INFINITY)
    }

    /// Light sample at vertex `v` seen from `wo` (world), BSDF `m`: the MIS-weighted
    /// contribution f·Le·cos/pdf.
    fn next_event(&self, v: &Vertex, m: &Bsdf, wo_local: Vec3, frame: (Vec3, Vec3), rng: &mut Pcg32) -> Rgb {
        let Some(e) = self.sampler.pick(rng.next_f32()) else { return Rgb::ZERO };
        let p_pick = self.sampler.probability[e];
        let u = Vec2::new(rng.next_f32(), rng.next_f32());
        let local = |w: Vec3| Vec3::new(w.dot(frame.0), w.dot(frame.1), w.dot(v.ns));
        let shade = |wi: Vec3| -> (Rgb, f32) {
            if wi.dot(v.ng) <= 0.0 {
                // Below the geometric surface: not reachable by reflection (see `trace`).
                return (Rgb::ZERO, 0.0);
            }
            let wl = local(wi);
            let (f, pdf) = bsdf::eval(m, wo_local, wl);
            (f * wl.z.max(0.0), pdf)
        };
        match self.sampler.emitters[e] {
            Emitter::Polygon(light, area) => {
                let q = light.sample_uniform(u);
                let d = q - v.p;
                let d2 = d.length_squared();
                let wi = d / d2.sqrt();
                let cos_l = -light.normal.dot(wi);
                if (!light.two_sided && cos_l <= 0.0) || cos_l == 0.0 {
                    return Rgb::ZERO;
                }
                let (fc, bsdf_pdf) = shade(wi);
                if fc == Rgb::ZERO || !self.visible(v, q, Some(light.normal)) {
                    return Rgb::ZERO;
                }
                let pdf = p_pick * d2 / (area * cos_l.abs());
                // Emissive triangles (and quads made of them) can also be found by BSDF
                // sampling; explicit quads cannot.
                let hittable = light.triangles[0] != NO_TRIANGLE;
                let w = if hittable { power_heuristic(pdf, bsdf_pdf) } else { 1.0 };
                fc * light.radiance * w / pdf
            }
            Emitter::Punctual(kind) => {
                let (position, intensity) = match kind {
                    LightKind::Point { position, intensity } => (position, intensity),
                    LightKind::Spot { position, direction, intensity, cutoff_angle, beam_width } => {
                        let theta = (v.p - position).normalize_or_zero().dot(direction).clamp(-1.0, 1.0).acos();
                        let f = if theta <= beam_width {
                            1.0
                        } else if theta >= cutoff_angle {
                            0.0
                        } else {
                            (cutoff_angle - theta) / (cutoff_angle - beam_width)
                        };
                        (position, intensity * f)
                    }
                    _ => return Rgb::ZERO,
                };
                let d = position - v.p;
                let d2 = d.length_squared();
                let (fc, _) = shade(d / d2.sqrt());
                if fc == Rgb::ZERO || !self.visible(v, position, None) {
                    return Rgb::ZERO;
                }
                fc * intensity / (d2 * p_pick)
            }
            Emitter::Directional { direction, irradiance, cos_max } => {
                let to_light = -direction;
                if cos_max >= 1.0 {
                    let (fc, _) = shade(to_light);
                    if fc == Rgb::ZERO || !self.escapes(v, to_light) {
                        return Rgb::ZERO;
                    }
                    return fc * irradiance / p_pick;
                }
                // A sun of uniform radiance L over its cone: E⊥ = L·π(1 − cos²α).
                let wi = to_world(square_to_cone(u, cos_max), to_light);
                let (fc, _) = shade(wi);
                if fc == Rgb::ZERO || !self.escapes(v, wi) {
                    return Rgb::ZERO;
                }
                let radiance = irradiance / (PI * (1.0 - cos_max * cos_max));
                let pdf = p_pick / (2.0 * PI * (1.0 - cos_max));
                fc * radiance / pdf
            }
            Emitter::Sky(radiance) => {
                let wi = to_world(square_to_cosine_hemisphere(u), v.ns);
                let (fc, bsdf_pdf) = shade(wi);
                if fc == Rgb::ZERO || !self.escapes(v, wi) {
                    return Rgb::ZERO;
                }
                let pdf = p_pick * wi.dot(v.ns).max(0.0) / PI;
                if pdf <= 0.0 {
                    return Rgb::ZERO;
                }
                fc * radiance * power_heuristic(pdf, bsdf_pdf) / pdf
            }
        }
    }

    /// Solid-angle pdf with which NEE at `from` would have chosen the emissive triangle hit
    /// at `hit` (distance `dist`, arriving along `dir`).
    fn emitter_pdf(&self, triangle: u32, hit: &Vertex, dist: f32, dir: Vec3) -> f32 {
        let e = self.sampler.of_triangle[triangle as usize];
        if e == u32::MAX {
            return 0.0;
        }
        let Emitter::Polygon(_, area) = self.sampler.emitters[e as usize] else { return 0.0 };
        let cos = hit.ng.dot(-dir).abs().max(1e-12);
        self.sampler.probability[e as usize] * dist * dist / (area * cos)
    }

    /// Radiance along one camera ray; fills the first-hit layers of `out`.
    pub fn trace(&self, origin: Vec3, dir: Vec3, rng: &mut Pcg32, out: &mut PixelSum) {
        let max = self.params.max_depth.unwrap_or(u32::MAX);
        let mut throughput = Rgb::ONE;
        let (mut ray_o, mut ray_d) = (origin, dir);
        let mut prev_pdf = 0.0f32;
        let mut prev_delta = true;
        let mut prev_ns = Vec3::Z;
        let mut depth = 1u32;
        loop {
            let hit = self.intersect(ray_o, ray_d);
            let Some((v, dist)) = hit else {
                if let Some(s) = self.sampler.sky {
                    let Emitter::Sky(l) = self.sampler.emitters[s] else { unreachable!() };
                    let w = if prev_delta || depth == 1 {
                        1.0
                    } else {
                        let light_pdf = self.sampler.probability[s] * ray_d.dot(prev_ns).max(0.0) / PI;
                        power_heuristic(prev_pdf, light_pdf)
                    };
                    add(out, depth, throughput * l * w);
                }
                break;
            };
            let material = &self.materials[v.material as usize];
            let m = &Shading::new(self.materials, self.textures).at(material, v.uv);
            if depth == 1 {
                out.albedo += match m.kind {
                    MaterialKind::Diffuse | MaterialKind::Glossy { .. } => m.diffuse,
                    MaterialKind::Mirror => m.specular,
                    _ => Rgb::ONE,
                };
                out.normal += v.ns;
                out.depth += dist * dir.dot(ray_d);
            }
            let dielectric = matches!(m.kind, MaterialKind::Dielectric { .. });
            let lit_side = v.front || material.two_sided;
            if material.is_emissive() && lit_side {
                let w = if prev_delta || depth == 1 {
                    1.0
                } else {
                    power_heuristic(prev_pdf, self.emitter_pdf(v.triangle, &v, dist, ray_d))
                };
                add(out, depth, throughput * material.emission * w);
            }
            if depth >= max || (!lit_side && !dielectric) {
                break;
            }
            let wo = -ray_d;
            // Surfaces face the ray (see `intersect`), except a dielectric, whose frame keeps
            // the outward normal so that wo.z < 0 means the ray is leaving the medium.
            let frame_n = if dielectric && !v.front { -v.ns } else { v.ns };
            let (t, b) = orthonormal_basis(frame_n);
            let wo_local = Vec3::new(wo.dot(t), wo.dot(b), wo.dot(frame_n));
            if bsdf::has_smooth_part(m) && depth < max {
                add(out, depth + 1, throughput * self.next_event(&v, m, wo_local, (t, b), rng));
            }
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            let Some(s) = bsdf::sample(m, wo_local, u, rng.next_f32()) else { break };
            let wi = s.wi.x * t + s.wi.y * b + s.wi.z * frame_n;
            // A reflection that the shading normal allows but the geometry does not would
            // leave through the surface: light leaking through walls. End the path.
            if !dielectric && wi.dot(v.ng) <= 0.0 {
                break;
            }
            throughput *= s.weight;
            if throughput.max_element() <= 0.0 || !throughput.is_finite() {
                break;
            }
            depth += 1;
            if depth >= 5 {
                // Survival min(max throughput, 1), not Mitsuba's cap of 0.95: with a cap
                // below the albedo (0.99 in the furnace) the weights of survivors grow
                // each bounce and the estimator's variance is infinite (the mean of a
                // finite run then sits well below the truth: −8 % at ρ = 0.99).
                let q = throughput.max_element().min(1.0);
                if rng.next_f32() >= q {
                    break;
                }
                throughput /= q;
            }
            prev_pdf = s.pdf;
            prev_delta = s.delta;
            prev_ns = v.ns;
            ray_o = offset_ray_origin(v.p, if v.ng.dot(wi) >= 0.0 { v.ng } else { -v.ng });
            ray_d = wi;
        }
    }
}

fn add(out: &mut PixelSum, depth: u32, l: Rgb) {
    if !l.is_finite() {
        return;
    }
    out.beauty += l;
    if depth <= 2 {
        out.direct += l;
    } else {
        out.indirect += l;
    }
}

/// Accumulates `spp` samples (indices `first..first + spp`) per pixel into `sums`
/// (row-major, width × height). Deterministic: sample k of pixel (x, y) always uses the
/// same stream.
pub fn render_pass(tracer: &Tracer<'_>, camera: &Camera, first: u32, spp: u32, sums: &mut [PixelSum]) {
    let w = camera.width as usize;
    sums.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            for k in first..first + spp {
                let mut rng = Pcg32::for_item(tracer.params.seed, &[x as u64, y as u64, u64::from(k)]);
                let (jx, jy) = (rng.next_f32(), rng.next_f32());
                let dir = camera.direction(x as f32 + jx, y as f32 + jy);
                tracer.trace(camera.eye, dir, &mut rng, px);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::MaterialKind;
    use crate::scene::TriangleMesh;

    /// An icosphere of radius `r` with normals facing inward, material 0.
    fn inward_sphere(r: f32, subdivisions: u32) -> TriangleMesh {
        let t = (1.0 + 5f32.sqrt()) / 2.0;
        let mut v: Vec<Vec3> = [
            (-1.0, t, 0.0),
            (1.0, t, 0.0),
            (-1.0, -t, 0.0),
            (1.0, -t, 0.0),
            (0.0, -1.0, t),
            (0.0, 1.0, t),
            (0.0, -1.0, -t),
            (0.0, 1.0, -t),
            (t, 0.0, -1.0),
            (t, 0.0, 1.0),
            (-t, 0.0, -1.0),
            (-t, 0.0, 1.0),
        ]
        .iter()
        .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
        .collect();
        let mut f: Vec<[usize; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut next = Vec::new();
            let mut mid = std::collections::HashMap::new();
            let mut midpoint = |a: usize, b: usize, v: &mut Vec<Vec3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    v.push(((v[a] + v[b]) * 0.5).normalize());
                    v.len() - 1
                })
            };
            for [a, b, c] in f {
                let ab = midpoint(a, b, &mut v);
                let bc = midpoint(b, c, &mut v);
                let ca = midpoint(c, a, &mut v);
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            f = next;
        }
        let mut mesh = TriangleMesh::default();
        for [a, b, c] in f {
            // Reverse the outward winding so the front faces the centre.
            // Flat normals: the furnace identity holds for any closed surface, but only
            // when shading and geometric normals agree (see `Tracer::trace`).
            let p = [v[a] * r, v[c] * r, v[b] * r];
            let n = crate::triangle::geometric_normal(&p).expect("a facet");
            mesh.push(p, [n; 3], [Vec2::ZERO; 3], 0);
        }
        mesh
    }

    fn setup(mesh: &TriangleMesh) -> (TriangleMesh, Vec<crate::raycast::CwBvhNode>) {
        let b = crate::raycast::build(&mesh.positions);
        (mesh.permuted(&b.order), b.nodes)
    }

    fn mean_radiance(
        mesh: &TriangleMesh,
        materials: &[Material],
        lights: &[crate::light::Light],
        max_depth: Option<u32>,
        spp: u32,
    ) -> Rgb {
        let (tris, nodes) = setup(mesh);
        let caster = RayCaster::new(&nodes, tris.view());
        let set = LightSet::collect(tris.view(), materials, lights);
        let sampler = LightSampler::new(&set, &caster, 1.0);
        let tracer =
            Tracer { caster: &caster, materials, textures: &[], sampler, params: TraceParams { max_depth, seed: 5 } };
        let camera = Camera::look_at(Vec3::ZERO, Vec3::new(0.3, 0.1, 1.0), Vec3::Y, 60.0, 16, 16);
        let mut sums = vec![PixelSum::default(); 256];
        render_pass(&tracer, &camera, 0, spp, &mut sums);
        sums.iter().map(|s| s.beauty).sum::<Rgb>() / (256.0 * spp as f32)
    }

    #[test]
    fn white_furnace_gives_le_over_one_minus_rho() {
        let mesh = inward_sphere(1.0, 2);
        for rho in [0.5f32, 0.9, 0.99] {
            let m = Material {
                name: "furnace".into(),
                kind: MaterialKind::Diffuse,
                diffuse: Rgb::splat(rho),
                specular: Rgb::ZERO,
                emission: Rgb::splat(1.0),
                two_sided: false,
                diffuse_texture: None,
                alpha_texture: None,
            };
            let l = mean_radiance(&mesh, std::slice::from_ref(&m), &[], None, if rho > 0.95 { 64 } else { 16 });
            let expected = 1.0 / (1.0 - rho);
            assert!((l.x - expected).abs() < 0.02 * expected, "rho {rho}: {} vs {expected}", l.x);
            // One bounce (max_depth 3): Le(1 + ρ + ρ²).
            let l3 = mean_radiance(&mesh, std::slice::from_ref(&m), &[], Some(3), 16);
            let e3 = 1.0 + rho + rho * rho;
            assert!((l3.x - e3).abs() < 0.01 * e3, "rho {rho} depth 3: {} vs {e3}", l3.x);
        }
    }

    #[test]
    fn point_light_in_a_sphere() {
        // Lo = ρE/(π(1 − ρ)) with E = I/R² at every wall point.
        let mesh = inward_sphere(2.0, 3);
        let rho = 0.6f32;
        let m = Material {
            name: "w".into(),
            kind: MaterialKind::Diffuse,
            diffuse: Rgb::splat(rho),
            specular: Rgb::ZERO,
            emission: Rgb::ZERO,
            two_sided: false,
            diffuse_texture: None,
            alpha_texture: None,
        };
        let light = crate::light::Light {
            name: "p".into(),
            kind: LightKind::Point { position: Vec3::new(0.0, 0.0, 0.0), intensity: Rgb::splat(10.0) },
        };
        let l = mean_radiance(&mesh, &[m], &[light], None, 32);
        let expected = rho * (10.0 / 4.0) / (PI * (1.0 - rho));
        // The icosphere's flat facets are slightly nearer than R: allow 2 %.
        assert!((l.x - expected).abs() < 0.02 * expected, "{} vs {expected}", l.x);
    }

    #[test]
    fn a_mirror_shows_the_emitter_it_faces() {
        // Camera at the origin looking down -z at a mirror (z = -1, tint 0.8) that
        // reflects an emitter of radiance 5 behind the camera (z = +1, facing -z).
        let mut mesh = TriangleMesh::default();
        let quad = |mesh: &mut TriangleMesh, z: f32, n: Vec3, mat: u32| {
            let (a, b, c, d) =
                (Vec3::new(-5.0, -5.0, z), Vec3::new(5.0, -5.0, z), Vec3::new(5.0, 5.0, z), Vec3::new(-5.0, 5.0, z));
            if n.z > 0.0 {
                mesh.push([a, b, c], [n; 3], [Vec2::ZERO; 3], mat);
                mesh.push([a, c, d], [n; 3], [Vec2::ZERO; 3], mat);
            } else {
                mesh.push([a, c, b], [n; 3], [Vec2::ZERO; 3], mat);
                mesh.push([a, d, c], [n; 3], [Vec2::ZERO; 3], mat);
            }
        };
        quad(&mut mesh, -1.0, Vec3::Z, 0);
        quad(&mut mesh, 1.0, -Vec3::Z, 1);
        let mirror = Material {
            name: "m".into(),
            kind: MaterialKind::Mirror,
            diffuse: Rgb::ZERO,
            specular: Rgb::splat(0.8),
            emission: Rgb::ZERO,
            two_sided: false,
            diffuse_texture: None,
            alpha_texture: None,
        };
        let lamp = Material {
            name: "l".into(),
            kind: MaterialKind::Diffuse,
            diffuse: Rgb::ZERO,
            specular: Rgb::ZERO,
            emission: Rgb::splat(5.0),
            two_sided: false,
            diffuse_texture: None,
            alpha_texture: None,
        };
        let (tris, nodes) = setup(&mesh);
        let materials = [mirror, lamp];
        let caster = RayCaster::new(&nodes, tris.view());
        let set = LightSet::collect(tris.view(), &materials, &[]);
        let sampler = LightSampler::new(&set, &caster, 1.0);
        let tracer = Tracer {
            caster: &caster,
            materials: &materials,
            textures: &[],
            sampler,
            params: TraceParams { max_depth: None, seed: 1 },
        };
        let camera = Camera::look_at(Vec3::ZERO, -Vec3::Z, Vec3::Y, 40.0, 8, 8);
        let mut sums = vec![PixelSum::default(); 64];
        render_pass(&tracer, &camera, 0, 4, &mut sums);
        for s in &sums {
            assert!((s.beauty.x / 4.0 - 4.0).abs() < 1e-3, "{}", s.beauty.x / 4.0);
        }
        // With max_depth 1 the mirror shows nothing (the emitter is two segments away).
        let tracer = Tracer { params: TraceParams { max_depth: Some(1), seed: 1 }, ..tracer };
        let mut sums = vec![PixelSum::default(); 64];
        render_pass(&tracer, &camera, 0, 1, &mut sums);
        assert!(sums.iter().all(|s| s.beauty == Rgb::ZERO));

        // Stiff lobes (issue 8): glossy with a Phong exponent of 1e4 or a GGX roughness of
        // 1e-3 in place of the mirror, same specular 0.8, see the same emitter, uniform
        // within the lobe's width of the mirror direction: the pixel is 5 times the
        // lobe's directional albedo. The normalised modified Phong lobe's tends to
        // 0.8·cosθ for a sharp lobe (its cosθ factor), GGX's to the mirror's 0.8.
        // Measured at 64 spp: every pixel within 1.6 % of that; the bound is 3 %.
        use crate::material::Lobe;
        for lobe in [Lobe::Phong { exponent: 1e4 }, Lobe::Ggx { roughness: 1e-3 }] {
            let glossy = Material { kind: MaterialKind::Glossy { lobe }, ..materials[0].clone() };
            let materials = [glossy, materials[1].clone()];
            let sampler = LightSampler::new(&set, &caster, 1.0);
            let tracer =
                Tracer { materials: &materials, sampler, params: TraceParams { max_depth: None, seed: 2 }, ..tracer };
            let mut sums = vec![PixelSum::default(); 64];
            render_pass(&tracer, &camera, 0, 64, &mut sums);
            for (p, s) in sums.iter().enumerate() {
                let v = s.beauty / 64.0;
                let cos = camera.direction((p % 8) as f32 + 0.5, (p / 8) as f32 + 0.5).normalize().dot(-Vec3::Z);
                let want = if matches!(lobe, Lobe::Phong { .. }) { 4.0 * cos } else { 4.0 };
                assert!(v.is_finite(), "{lobe:?}: {v}");
                assert!((v.x - want).abs() < 0.03 * want, "{lobe:?}: {} against {want}", v.x);
            }
        }
    }
}
