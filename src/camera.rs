//! Pinhole camera: primary rays through the image plane, and pixel sample positions.
//!
//! Image x grows to the right (`forward × up`) and y downward, as in Mitsuba 3; the field
//! of view is vertical. Samples within a pixel are stratified by the R2 sequence with a
//! per-pixel shift; for the Gaussian filter they are placed by filter importance
//! sampling (pbrt-v4 §8.8): offsets drawn from the truncated Gaussian itself, so every
//! sample weighs the same and pixels stay independent (deterministic and parallel).

use crate::rng::Pcg32;
use crate::sampling::r2;
use glam::{Vec2, Vec3};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Filter {
    Box,
    /// Gaussian of standard deviation `sigma` pixels, truncated at `radius`.
    Gaussian {
        sigma: f32,
        radius: f32,
    },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub eye: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    /// tan(fov_y / 2).
    pub tan_half: f32,
    pub width: u32,
    pub height: u32,
}

impl Camera {
    /// A camera at `eye` looking at `target`; `up` need not be orthogonal to the view.
    pub fn look_at(eye: Vec3, target: Vec3, up: Vec3, fov_y_degrees: f32, width: u32, height: u32) -> Self {
        let forward = (target - eye).normalize();
        let right = forward.cross(up).normalize();
        let up = right.cross(forward);
        Camera { eye, forward, right, up, tan_half: (0.5 * fov_y_degrees.to_radians()).tan(), width, height }
    }

    /// Unit direction through image position (x, y) in pixels from the top-left corner.
    pub fn direction(&self, x: f32, y: f32) -> Vec3 {
        let aspect = self.width as f32 / self.height as f32;
        let ndc_x = (2.0 * x / self.width as f32 - 1.0) * self.tan_half * aspect;
        let ndc_y = (1.0 - 2.0 * y / self.height as f32) * self.tan_half;
        (self.forward + ndc_x * self.right + ndc_y * self.up).normalize()
    }

    /// Angle one pixel subtends at the image centre.
    pub fn pixel_angle(&self) -> f32 {
        2.0 * self.tan_half / self.height as f32
    }

    /// Depth along the view axis of a point.
    pub fn depth(&self, p: Vec3) -> f32 {
        (p - self.eye).dot(self.forward)
    }
}

/// Position (in pixels from the top-left corner) of sample `k` of pixel (px, py).
pub fn sample_position(filter: Filter, px: u32, py: u32, k: u32, shift: Vec2, rng: &mut Pcg32) -> Vec2 {
    let u = r2(u64::from(k), shift);
    let centre = Vec2::new(px as f32 + 0.5, py as f32 + 0.5);
    match filter {
        Filter::Box => Vec2::new(px as f32, py as f32) + u,
        Filter::Gaussian { sigma, radius } => {
            // Box–Muller on the stratified point, rejected (and redrawn at random)
            // beyond the truncation radius.
            let mut v = u;
            for _ in 0..16 {
                let r = sigma * (-2.0 * (1.0 - v.x).max(f32::MIN_POSITIVE).ln()).sqrt();
                let phi = std::f32::consts::TAU * v.y;
                let o = Vec2::new(r * phi.cos(), r * phi.sin());
                if o.x.abs() <= radius && o.y.abs() <= radius {
                    return centre + o;
                }
                v = Vec2::new(rng.next_f32(), rng.next_f32());
            }
            centre
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cornell_camera_sees_the_red_wall_on_the_left() {
        let c = Camera::look_at(Vec3::new(0.0, 0.0, 3.9), Vec3::ZERO, Vec3::Y, 39.3077, 256, 256);
        assert_eq!(c.direction(128.0, 128.0), -Vec3::Z);
        assert!(c.direction(0.0, 128.0).x < 0.0, "left of the image is -x (the red wall)");
        assert!(c.direction(128.0, 0.0).y > 0.0, "top of the image is +y");
        // The image edge is at half the field of view.
        let edge = c.direction(128.0, 0.0);
        assert!((edge.angle_between(-Vec3::Z).to_degrees() - 39.3077 / 2.0).abs() < 1e-3);
        assert!((c.depth(Vec3::new(0.3, 0.2, -1.0)) - 4.9).abs() < 1e-5);
    }

    #[test]
    fn box_samples_stay_in_their_pixel_and_gaussian_ones_centre_on_it() {
        let mut rng = Pcg32::new(1, 1);
        let mut mean = Vec2::ZERO;
        for k in 0..256 {
            let p = sample_position(Filter::Box, 3, 5, k, Vec2::new(0.1, 0.7), &mut rng);
            assert!(p.x >= 3.0 && p.x < 4.0 && p.y >= 5.0 && p.y < 6.0);
            let g =
                sample_position(Filter::Gaussian { sigma: 0.5, radius: 2.0 }, 3, 5, k, Vec2::new(0.1, 0.7), &mut rng);
            assert!((g - Vec2::new(3.5, 5.5)).abs().max_element() <= 2.0);
            mean += g / 256.0;
        }
        assert!((mean - Vec2::new(3.5, 5.5)).length() < 0.05, "{mean}");
    }
}
