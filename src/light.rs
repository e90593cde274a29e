//! Light sources other than emissive triangles (those come from materials with emission).
//!
//! Units follow Mitsuba 3 so that a scene exports one to one: a quad's `radiance`
//! (W·m⁻²·sr⁻¹), a point or spot light's `intensity` (W·sr⁻¹), a directional light's
//! `irradiance` on a surface perpendicular to it (W·m⁻²), a constant sky's `radiance`.
//! Spot lights fall off linearly in angle from `beam_width` to `cutoff_angle`, as
//! Mitsuba's `spot` does.

use crate::Rgb;
use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    /// Parallelogram `corner + s·edge_u + t·edge_v`, s,t ∈ [0,1]; emits toward
    /// `edge_u × edge_v` (and the opposite side too when `two_sided`).
    Quad {
        corner: Vec3,
        edge_u: Vec3,
        edge_v: Vec3,
        radiance: Rgb,
        two_sided: bool,
    },
    Point {
        position: Vec3,
        intensity: Rgb,
    },
    /// Half-angles in radians, `beam_width <= cutoff_angle`; `direction` is unit.
    Spot {
        position: Vec3,
        direction: Vec3,
        intensity: Rgb,
        cutoff_angle: f32,
        beam_width: f32,
    },
    /// Light travelling along the unit vector `direction`; a sun of angular radius
    /// `angular_radius` radians (0 for an ideal directional light).
    Directional {
        direction: Vec3,
        irradiance: Rgb,
        angular_radius: f32,
    },
    /// Constant radiance from every direction of the sphere at infinity.
    Sky {
        radiance: Rgb,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Light {
    pub name: String,
    pub kind: LightKind,
}

impl LightKind {
    pub fn name(&self) -> &'static str {
        match self {
            LightKind::Quad { .. } => "quad",
            LightKind::Point { .. } => "point",
            LightKind::Spot { .. } => "spot",
            LightKind::Directional { .. } => "directional",
            LightKind::Sky { .. } => "sky",
        }
    }
}

impl Light {
    /// Emitted power per channel (W). For lights at infinity (directional, sky) the power
    /// that crosses a disk of radius `scene_radius`, the scale the rest of the scene sees.
    pub fn power(&self, scene_radius: f32) -> Rgb {
        use std::f32::consts::PI;
        match self.kind {
            LightKind::Quad { edge_u, edge_v, radiance, two_sided, .. } => {
                let sides = if two_sided { 2.0 } else { 1.0 };
                radiance * PI * edge_u.cross(edge_v).length() * sides
            }
            LightKind::Point { intensity, .. } => intensity * 4.0 * PI,
            LightKind::Spot { intensity, cutoff_angle, beam_width, .. } => {
                // ∫ falloff dω with falloff 1 inside the beam and linear in angle to 0 at
                // the cutoff; the ramp is integrated numerically (smooth, 64 steps suffice).
                let inner = 2.0 * PI * (1.0 - beam_width.cos());
                let steps = 64;
                let dtheta = (cutoff_angle - beam_width) / steps as f32;
                let ramp: f32 = (0..steps)
                    .map(|i| {
                        let t = (i as f32 + 0.5) / steps as f32;
                        let theta = beam_width + t * (cutoff_angle - beam_width);
                        (1.0 - t) * theta.sin() * dtheta * 2.0 * PI
                    })
                    .sum();
                intensity * (inner + ramp)
            }
            LightKind::Directional { irradiance, .. } => irradiance * PI * scene_radius * scene_radius,
            LightKind::Sky { radiance } => radiance * PI * 4.0 * PI * scene_radius * scene_radius,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    #[test]
    fn quad_power_is_pi_area_radiance() {
        let l = Light {
            name: "q".into(),
            kind: LightKind::Quad {
                corner: Vec3::ZERO,
                edge_u: Vec3::X * 2.0,
                edge_v: Vec3::Z * 0.5,
                radiance: Rgb::splat(3.0),
                two_sided: false,
            },
        };
        assert!((l.power(1.0).x - PI * 3.0).abs() < 1e-5);
    }

    #[test]
    fn spot_with_a_hard_edge_has_the_cone_solid_angle() {
        let cut = 0.5f32;
        let l = Light {
            name: "s".into(),
            kind: LightKind::Spot {
                position: Vec3::ZERO,
                direction: -Vec3::Y,
                intensity: Rgb::ONE,
                cutoff_angle: cut,
                beam_width: cut,
            },
        };
        let expected = 2.0 * PI * (1.0 - cut.cos());
        assert!((l.power(1.0).x - expected).abs() < 1e-5);
        // A soft edge adds power between beam and cutoff, less than the full cone.
        let soft = Light {
            kind: LightKind::Spot {
                position: Vec3::ZERO,
                direction: -Vec3::Y,
                intensity: Rgb::ONE,
                cutoff_angle: 0.8,
                beam_width: 0.5,
            },
            ..l
        };
        let p = soft.power(1.0).x;
        assert!(p > expected && p < 2.0 * PI * (1.0 - 0.8f32.cos()), "{p}");
    }
}
