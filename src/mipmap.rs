//! Mip pyramids of 8-bit textures, for averaging a texture over a surfel's footprint
//! (Williams 1983, "Pyramidal Parametrics"; pbrt-v4 §10.4.3's image pyramid).
//!
//! Level l + 1 halves level l in each direction (rounding up; an odd last column or row
//! pairs with the first, as the texture repeats) by the mean of 2×2 texels, taken in
//! *linear* colour and encoded back to sRGB (averaging the sRGB codes would darken every
//! edge); alpha is averaged as it is. A footprint covering T texels of the base covers
//! T/4^l of level l, so its mean over the disk can be taken at the level where it covers
//! 4–16 texels from [`FOOTPRINT_SAMPLES`] bilinear lookups, instead of up to 64 lookups
//! scattered over the base: a quarter of the reads, all of them from a small, cached
//! level, and every base texel under the disk counted (64 points over a footprint of
//! thousands of texels read only 64 of them).

use crate::texture::{Sample, Texel, Texture, TextureImage, linear_to_srgb8, srgb_to_linear};
use glam::Vec2;

/// Lookups a footprint average takes at its pyramid level.
pub const FOOTPRINT_SAMPLES: usize = 16;

/// A footprint is averaged at the level where it covers fewer texels than this (and at
/// least a quarter of it).
pub const LEVEL_FOOTPRINT_TEXELS: f32 = 16.0;

/// The levels above a texture's base, each half the size of the one below, down to 1×1.
#[derive(Clone, Debug, Default)]
pub struct MipPyramid {
    levels: Vec<TextureImage>,
}

/// Level `src` halved: each texel the linear mean of a 2×2 block (wrapping at odd edges).
fn halve(src: Texture<'_>) -> TextureImage {
    let (w, h) = (src.width, src.height);
    let (hw, hh) = (w.div_ceil(2), h.div_ceil(2));
    let at = |x: u32, row: u32| src.texels[(row * w + x) as usize];
    let mut texels = Vec::with_capacity((hw * hh) as usize);
    for row in 0..hh {
        let (r0, r1) = (2 * row, (2 * row + 1) % h);
        for x in 0..hw {
            let (x0, x1) = (2 * x, (2 * x + 1) % w);
            let block = [at(x0, r0), at(x1, r0), at(x0, r1), at(x1, r1)];
            let mean = |c: usize| block.iter().map(|t| srgb_to_linear(t[c])).sum::<f32>() / 4.0;
            let alpha = block.iter().map(|t| u32::from(t[3])).sum::<u32>();
            let texel: Texel =
                [linear_to_srgb8(mean(0)), linear_to_srgb8(mean(1)), linear_to_srgb8(mean(2)), ((alpha + 2) / 4) as u8];
            texels.push(texel);
        }
    }
    TextureImage { name: String::new(), width: hw, height: hh, texels }
}

impl MipPyramid {
    /// The pyramid over `base`, down to a single texel.
    pub fn new(base: &Texture<'_>) -> Self {
        let mut levels: Vec<TextureImage> = Vec::new();
        let (mut w, mut h) = (base.width, base.height);
        while w > 1 || h > 1 {
            let next = halve(levels.last().map_or(*base, TextureImage::view));
            (w, h) = (next.width, next.height);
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
    pub fn level(&self, l: usize) -> Option<Texture<'_>> {
        l.checked_sub(1).and_then(|k| self.levels.get(k)).map(TextureImage::view)
    }

    /// The mean of `base` (the texture this pyramid was built over) over the disk
    /// uv + x·du + y·dv, x² + y² ≤ 1: at the base ([`Texture::disk_average`]) for a
    /// footprint of fewer than [`LEVEL_FOOTPRINT_TEXELS`] texels (or a degenerate one),
    /// else at the first level where it covers fewer than that (4–16 texels when both
    /// sides halve; levels of an elongated texture stop halving the side that reached
    /// 1), from [`FOOTPRINT_SAMPLES`] bilinear lookups.
    pub fn disk_average(&self, base: &Texture<'_>, uv: Vec2, du: Vec2, dv: Vec2) -> Sample {
        let texels = base.footprint_texels(du, dv);
        if !(texels >= LEVEL_FOOTPRINT_TEXELS && texels.is_finite()) || self.levels.is_empty() {
            return base.disk_average(uv, du, dv);
        }
        let level = self
            .levels
            .iter()
            .map(TextureImage::view)
            .find(|l| l.footprint_texels(du, dv) < LEVEL_FOOTPRINT_TEXELS)
            .unwrap_or_else(|| self.levels[self.levels.len() - 1].view());
        level.disk_average_bilinear(uv, du, dv, FOOTPRINT_SAMPLES)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_halve_down_to_one_texel_and_average_in_linear_colour() {
        // Black and white columns: the mean is linear ½, sRGB code 188, not the code 128
        // that averaging codes would give.
        let img = TextureImage::from_fn("t", 6, 3, |x, _| if x % 2 == 0 { [255, 255, 255, 255] } else { [0, 0, 0, 0] });
        let p = MipPyramid::new(&img.view());
        let sizes: Vec<(u32, u32)> = (1..=p.len()).map(|l| p.level(l).map(|t| (t.width, t.height)).unwrap()).collect();
        assert_eq!(sizes, [(3, 2), (2, 1), (1, 1)]);
        let first = p.level(1).unwrap();
        assert!(first.texels.iter().all(|t| t[0] == 188 && t[3] == 128), "{:?}", first.texels);
        assert!(p.level(0).is_none() && p.level(4).is_none());
        // Linear ½ survives to the top.
        let top = p.level(3).unwrap().texels[0];
        assert!((srgb_to_linear(top[0]) - 0.5).abs() < 0.01, "{top:?}");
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
