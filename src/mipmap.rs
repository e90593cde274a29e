//! Mip pyramids of 8-bit textures, for averaging a texture over a surfel's footprint
//! (Williams 1983, "Pyramidal Parametrics"; pbrt-v4 §10.4.3's image pyramid).
//!
//! Level l + 1 halves level l in each direction (rounding up; an odd last column or row
//! pairs with the first, as the texture repeats) by the mean of 2×2 texels, taken in
//! *linear* colour (averaging the sRGB codes would darken every edge) and kept there,
//! as 16-bit fractions ([`Level`]); alpha is averaged as it is. A footprint covering T
//! texels of the base covers T/4^l of level l, so its mean over the disk can be taken
//! at the level where it covers 4–16 texels from [`FOOTPRINT_SAMPLES`] bilinear
//! lookups, instead of up to 64 lookups scattered over the base: a quarter of the
//! reads, all of them from a small, cached level, and every base texel under the disk
//! counted (64 points over a footprint of thousands of texels read only 64 of them).

use crate::texture::{BilinearCell, FOOTPRINT_DISK, Sample, Texture, bilinear_cell, footprint_texels, srgb_to_linear};
use glam::{Vec2, Vec4};

/// Lookups a footprint average takes at its pyramid level.
pub const FOOTPRINT_SAMPLES: usize = 16;

/// A footprint is averaged at the level where it covers fewer texels than this (and at
/// least a quarter of it).
pub const LEVEL_FOOTPRINT_TEXELS: f32 = 16.0;

/// One level above the base, in linear colour: (r, g, b, alpha) as 16-bit fractions of
/// 1, rows from the top as in [`Texture`]. Linear, so that a lookup reads four texels
/// with no table decoding (the 8-bit sRGB levels this replaced spent about a third of
/// surfelize's surfels phase in the sRGB table) and the 2×2 means round without bias:
/// rounding to sRGB codes rounded the levels up, level after level (a test below).
/// 16 bits a channel hold any linear value within 8e-6, at twice the 8-bit levels'
/// memory (f32 would take four times: a film scene's texture set is GBs above its base).
#[derive(Clone, Debug, Default)]
pub struct Level {
    pub width: u32,
    pub height: u32,
    texels: Vec<[u16; 4]>,
}

/// The 16-bit code of linear 1.
const UNIT: f32 = 65535.0;

impl Level {
    /// A `width × height` level of linear texels (clamped to [0, 1]), rows from the top.
    pub fn new(width: u32, height: u32, linear: impl IntoIterator<Item = Vec4>) -> Self {
        let encode = |v: Vec4| {
            let q = v.clamp(Vec4::ZERO, Vec4::ONE) * UNIT + Vec4::splat(0.5);
            [q.x as u16, q.y as u16, q.z as u16, q.w as u16]
        };
        let texels: Vec<[u16; 4]> = linear.into_iter().map(encode).collect();
        debug_assert_eq!(texels.len() as u64, u64::from(width) * u64::from(height));
        Level { width, height, texels }
    }

    /// Texel at column `x` of row `row` (from the top), linear.
    #[inline]
    pub fn at(&self, x: u32, row: u32) -> Vec4 {
        let t = self.texels[(row * self.width + x) as usize];
        Vec4::new(f32::from(t[0]), f32::from(t[1]), f32::from(t[2]), f32::from(t[3])) * (1.0 / UNIT)
    }

    /// Every texel, linear, row by row from the top.
    pub fn texels(&self) -> impl Iterator<Item = Vec4> + '_ {
        (0..self.height).flat_map(move |row| (0..self.width).map(move |x| self.at(x, row)))
    }

    /// Texels of this level that the disk with radii images `du`, `dv` covers.
    #[inline]
    fn footprint_texels(&self, du: Vec2, dv: Vec2) -> f32 {
        footprint_texels(self.width, self.height, du, dv)
    }

    /// Bilinear lookup at `uv`, wrapping, v up: [`Texture::bilinear`]'s addressing.
    #[inline]
    fn bilinear(&self, uv: Vec2) -> Vec4 {
        let Some(BilinearCell { x0, x1, y0, y1, tx, ty }) = bilinear_cell(self.width, self.height, uv) else {
            return self.at(0, self.height - 1);
        };
        // Rows are stored from the top, where v = 1.
        let (r0, r1) = (self.height - 1 - y0, self.height - 1 - y1);
        let lower = self.at(x0, r0).lerp(self.at(x1, r0), tx);
        let upper = self.at(x0, r1).lerp(self.at(x1, r1), tx);
        lower.lerp(upper, ty)
    }

    /// The disk's mean from its first `n` stratified points, each a bilinear lookup (as
    /// [`Texture::disk_average_bilinear`]).
    fn disk_average(&self, uv: Vec2, du: Vec2, dv: Vec2, n: usize) -> Sample {
        let points = &FOOTPRINT_DISK[..n.clamp(1, FOOTPRINT_DISK.len())];
        let sum: Vec4 = points.iter().map(|d| self.bilinear(uv + d.x * du + d.y * dv)).sum();
        let mean = sum / points.len() as f32;
        Sample { colour: mean.truncate(), alpha: mean.w }
    }
}

/// The levels above a texture's base, each half the size of the one below, down to 1×1.
#[derive(Clone, Debug, Default)]
pub struct MipPyramid {
    levels: Vec<Level>,
}

/// A level of `width × height` texels (`at(x, row)`) halved: each texel the mean of a
/// 2×2 block (wrapping at odd edges).
fn halve(width: u32, height: u32, at: impl Fn(u32, u32) -> Vec4) -> Level {
    let (hw, hh) = (width.div_ceil(2), height.div_ceil(2));
    let means = (0..hh).flat_map(|row| {
        let (r0, r1) = (2 * row, (2 * row + 1) % height);
        let at = &at;
        (0..hw).map(move |x| {
            let (x0, x1) = (2 * x, (2 * x + 1) % width);
            0.25 * (at(x0, r0) + at(x1, r0) + at(x0, r1) + at(x1, r1))
        })
    });
    Level::new(hw, hh, means)
}

impl MipPyramid {
    /// The pyramid over `base`, down to a single texel.
    pub fn new(base: &Texture<'_>) -> Self {
        let mut levels: Vec<Level> = Vec::new();
        if base.width > 1 || base.height > 1 {
            let linear = |x: u32, row: u32| {
                let t = base.texels[(row * base.width + x) as usize];
                Vec4::new(srgb_to_linear(t[0]), srgb_to_linear(t[1]), srgb_to_linear(t[2]), f32::from(t[3]) / 255.0)
            };
            levels.push(halve(base.width, base.height, linear));
        }
        while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
            let next = halve(last.width, last.height, |x, row| last.at(x, row));
            levels.push(next);
        }
        MipPyramid { levels }
    }

    /// Number of levels above the base.
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Level `l` (1 = half the base), if the pyramid reaches it.
    pub fn level(&self, l: usize) -> Option<&Level> {
        l.checked_sub(1).and_then(|k| self.levels.get(k))
    }

    /// The mean of `base` (the texture this pyramid was built over) over the disk
    /// uv + x·du + y·dv, x² + y² ≤ 1: at the base ([`Texture::disk_average`]) for a
    /// footprint of fewer than [`LEVEL_FOOTPRINT_TEXELS`] texels (or a degenerate one),
    /// else at the first level where it covers fewer than that (4–16 texels when both
    /// sides halve; levels of an elongated texture stop halving the side that reached
    /// 1), from [`FOOTPRINT_SAMPLES`] bilinear lookups.
    pub fn disk_average(&self, base: &Texture<'_>, uv: Vec2, du: Vec2, dv: Vec2) -> Sample {
        let texels = base.footprint_texels(du, dv);
        let Some(top) = self.levels.last() else { return base.disk_average(uv, du, dv) };
        if !(texels >= LEVEL_FOOTPRINT_TEXELS && texels.is_finite()) {
            return base.disk_average(uv, du, dv);
        }
        let level = self.levels.iter().find(|l| l.footprint_texels(du, dv) < LEVEL_FOOTPRINT_TEXELS).unwrap_or(top);
        level.disk_average(uv, du, dv, FOOTPRINT_SAMPLES)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::texture::TextureImage;

    #[test]
    fn levels_halve_down_to_one_texel_and_average_in_linear_colour() {
        // Black and white columns: the mean is linear ½ (sRGB code 188), not the code 128
        // that averaging codes would give; alpha averages as it is.
        let img = TextureImage::from_fn("t", 6, 3, |x, _| if x % 2 == 0 { [255, 255, 255, 255] } else { [0, 0, 0, 0] });
        let p = MipPyramid::new(&img.view());
        let sizes: Vec<(u32, u32)> = (1..=p.len()).map(|l| p.level(l).map(|t| (t.width, t.height)).unwrap()).collect();
        assert_eq!(sizes, [(3, 2), (2, 1), (1, 1)]);
        let first = p.level(1).unwrap();
        assert!(first.texels().all(|t| (t - Vec4::splat(0.5)).abs().max_element() < 1e-4), "{first:?}");
        assert!(p.level(0).is_none() && p.level(4).is_none());
        // Linear ½ survives to the top. (The odd last column of level 1 pairs with the
        // first, so level 2's texels are means of ½ too.)
        let top = p.level(3).unwrap().at(0, 0);
        assert!((top - Vec4::splat(0.5)).abs().max_element() < 1e-4, "{top:?}");
        // A one-texel texture has no levels, and averages at its base.
        let one = TextureImage::from_fn("t", 1, 1, |_, _| [255, 0, 0, 255]);
        let p = MipPyramid::new(&one.view());
        assert!(p.is_empty());
        let s = p.disk_average(&one.view(), Vec2::splat(0.5), Vec2::new(10.0, 0.0), Vec2::new(0.0, 10.0));
        assert_eq!(s.colour, glam::Vec3::X);
    }

    #[test]
    fn the_levels_of_a_smooth_gradient_keep_its_mean() {
        // Codes 100 to 200 across the image: each 2×2 block mixes two neighbouring codes,
        // whose linear mean lies just above the half code between them. Levels re-encoded
        // to 8 bits rounded that up, level after level (measured: +0.26 % at level 1,
        // +1.6 % at level 4, and Sponza's textured surfels 0.18 % too bright); the linear
        // levels keep the base's linear mean.
        let img = TextureImage::from_fn("t", 256, 256, |x, _| {
            let c = (100 + 100 * x / 256) as u8;
            [c, c, c, 255]
        });
        let base_mean = img.texels.iter().map(|t| f64::from(srgb_to_linear(t[0]))).sum::<f64>() / 65536.0;
        let p = MipPyramid::new(&img.view());
        for l in 1..=p.len() {
            let level = p.level(l).unwrap();
            let mean = level.texels().map(|t| f64::from(t.x)).sum::<f64>() / f64::from(level.width * level.height);
            assert!((mean / base_mean - 1.0).abs() < 1e-4, "level {l}: {mean} against the base's {base_mean}");
        }
    }

    #[test]
    fn a_level_lookup_matches_the_texture_lookup_of_its_texels() {
        // The linear levels address texels as Texture does (wrap, v up, texel centres):
        // bilinear lookups of a level agree with those of the same texels as a texture,
        // for a power-of-two size (the wrap a mask) and an odd one (a remainder).
        let mut rng = crate::rng::Pcg32::new(5, 2);
        for (w, h) in [(16u32, 8u32), (7, 5)] {
            let codes: Vec<[u8; 4]> = (0..w * h)
                .map(|_| {
                    let mut b = || (rng.next_f32() * 255.0) as u8;
                    [b(), b(), b(), b()]
                })
                .collect();
            let tex = TextureImage::from_fn("t", w, h, |x, row| codes[(row * w + x) as usize]);
            let linear = |t: &[u8; 4]| {
                Vec4::new(srgb_to_linear(t[0]), srgb_to_linear(t[1]), srgb_to_linear(t[2]), f32::from(t[3]) / 255.0)
            };
            let level = Level::new(w, h, codes.iter().map(linear));
            for k in 0..200 {
                let uv = Vec2::new(-1.7 + 0.031 * k as f32, 2.3 - 0.027 * k as f32);
                let (a, b) = (level.bilinear(uv), tex.view().bilinear(uv));
                let close = (a.truncate() - b.colour).abs().max_element() < 1e-5 && (a.w - b.alpha).abs() < 1e-5;
                assert!(close, "{w}×{h} at {uv}: {a} against {b:?}");
            }
        }
    }

    #[test]
    fn a_large_footprint_averages_every_texel_under_it() {
        // A 256×256 texture of random blocks of 8×8 texels (codes uniform in 0..255: a
        // harsh case), under disks of 4 600 texels: the pyramid's mean is within 5 % of
        // the exact area mean on average, and has at most 0.6 of the error of the base's
        // 64 scattered points (measured: 3.7 % against 7.2 %). The rest is the blur of
        // bilinear lookups at a level where the disk spans two texels.
        let mut rng = crate::rng::Pcg32::new(3, 1);
        let bands: Vec<u8> = (0..64).map(|_| (rng.next_f32() * 255.0) as u8).collect();
        let img = TextureImage::from_fn("t", 256, 256, |x, row| {
            let c = bands[((x / 8 + row / 8 * 7) % 64) as usize];
            [c, c, c, 255]
        });
        let base = img.view();
        let p = MipPyramid::new(&base);
        let (mut err_mip, mut err_base) = (0.0f64, 0.0f64);
        for k in 0..64 {
            let centre = Vec2::new(0.1 + 0.013 * k as f32, 0.2 + 0.011 * k as f32);
            let r = 0.15;
            // Exact mean over the disk, texel by texel (texel centres inside the disk).
            let (mut sum, mut n) = (0.0f64, 0u32);
            for row in 0..256u32 {
                for x in 0..256u32 {
                    let uv = Vec2::new((x as f32 + 0.5) / 256.0, 1.0 - (row as f32 + 0.5) / 256.0);
                    if uv.distance(centre) <= r {
                        sum += f64::from(srgb_to_linear(img.texels[(row * 256 + x) as usize][0]));
                        n += 1;
                    }
                }
            }
            let exact = sum / f64::from(n);
            let (du, dv) = (Vec2::new(r, 0.0), Vec2::new(0.0, r));
            err_mip += (f64::from(p.disk_average(&base, centre, du, dv).colour.x) - exact).abs() / exact;
            err_base += (f64::from(base.disk_average(centre, du, dv).colour.x) - exact).abs() / exact;
        }
        let (err_mip, err_base) = (err_mip / 64.0, err_base / 64.0);
        assert!(err_mip < 0.05 && err_mip < 0.6 * err_base, "pyramid {err_mip:.4} against base {err_base:.4}");
    }

    #[test]
    fn degenerate_and_huge_footprints_stay_finite() {
        let img = TextureImage::from_fn("t", 1024, 16, |x, _| [(x % 256) as u8, 0, 0, 255]);
        let base = img.view();
        let p = MipPyramid::new(&base);
        assert_eq!(p.level(p.len()).map(|t| (t.width, t.height)), Some((1, 1)));
        for (du, dv) in [
            (Vec2::new(1e30, 0.0), Vec2::new(0.0, 1e30)),
            (Vec2::new(f32::INFINITY, 0.0), Vec2::new(0.0, 1.0)),
            (Vec2::new(f32::NAN, 0.0), Vec2::new(0.0, 1.0)),
            (Vec2::new(50.0, 0.0), Vec2::new(0.0, 50.0)),
            (Vec2::new(0.3, 0.0), Vec2::new(0.0, 0.001)),
        ] {
            let s = p.disk_average(&base, Vec2::new(0.25, 0.5), du, dv);
            assert!(s.colour.is_finite() && s.alpha.is_finite(), "{du:?} {dv:?}: {s:?}");
        }
    }

    #[test]
    fn a_small_footprint_reads_the_base() {
        let img =
            TextureImage::from_fn(
                "t",
                64,
                64,
                |x, y| if (x + y) % 2 == 0 { [255, 255, 255, 255] } else { [0, 0, 0, 255] },
            );
        let base = img.view();
        let p = MipPyramid::new(&base);
        let (uv, du, dv) = (Vec2::new(0.3, 0.6), Vec2::new(0.02, 0.0), Vec2::new(0.0, 0.02));
        assert_eq!(p.disk_average(&base, uv, du, dv), base.disk_average(uv, du, dv));
    }
}
