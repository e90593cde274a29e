//! Textures: 8-bit colour maps (MTL `map_Kd`) and cut-out masks (MTL `map_d`), their
//! lookups, and the per-hit reflectance of a textured material.
//!
//! **Storage.** Texels are kept as the files encode them, sRGB-encoded RGB plus a linear
//! alpha in one byte each ([`Texel`]), rows from the top of the image (v = 1) down, so a
//! scene's textures cost 4 bytes per texel in `scene.pbgi`. Colour is decoded to linear
//! at lookup through a 256-entry table, *before* filtering (filtering sRGB values would
//! darken edges).
//!
//! **Lookup** ([`Texture::bilinear`]): texture coordinates wrap (repeat), v points up
//! (OBJ convention: v = 0 is the bottom row), bilinear between the four nearest texel
//! centres (pbrt-v4 §10.4.3, with wrapping at the borders).
//!
//! **Footprint filtering** ([`Texture::disk_average`]): a surfel stands for a disk of
//! its radius, so its reflectance is the texture's mean over the disk's image in texture
//! space, not one point sample (which aliases whenever texels are smaller than surfels).
//! The disk is mapped to texture space by the triangle's affine (u, v) map and averaged
//! over stratified points of it (an R2 sequence through the concentric disk map), as many
//! as the footprint covers texels (4 to [`MAX_FOOTPRINT_SAMPLES`]): bilinear lookups for
//! footprints of a few texels, the nearest texel's value once the footprint covers
//! [`NEAREST_FOOTPRINT_TEXELS`] or more (the mean of a piecewise-constant texture over the
//! disk; a quarter of the texel reads, and Sponza's render error unchanged to 1e-6).
//! surfelize averages footprints of 16 texels or more at a level of the texture's mip
//! pyramid instead ([`crate::mipmap`]): half the error, and twice as fast on Sponza.
//!
//! **Material reflectance** ([`Shading`]): a `map_Kd` texture *replaces* `Kd`, as the
//! Mitsuba scenes these OBJ files come from bind it (the MTL's `Kd` is then the untextured
//! fallback, used with `--no-textures` or when the file is missing). A `map_d` mask cuts
//! the surface away where its alpha is below ½ ([`CUTOUT_THRESHOLD`]): rays pass through
//! there and surfelize puts no surfel there.

use crate::Rgb;
use crate::material::{Material, MaterialKind};
use crate::sampling::r2;
use glam::{Vec2, Vec3};
use std::sync::LazyLock;

/// One texel: sRGB-encoded red, green, blue and linear alpha (255 = opaque).
pub type Texel = [u8; 4];

/// Alpha below which a cut-out mask removes the surface.
pub const CUTOUT_THRESHOLD: f32 = 0.5;

/// Most points a footprint average takes.
pub const MAX_FOOTPRINT_SAMPLES: usize = 64;

/// Footprints covering at least this many texels are averaged over nearest texels, smaller
/// ones over bilinear lookups (which a footprint inside one texel needs).
pub const NEAREST_FOOTPRINT_TEXELS: f32 = 16.0;

/// The sRGB transfer function's inverse for every 8-bit code (IEC 61966-2-1).
static SRGB_TO_LINEAR: LazyLock<[f32; 256]> = LazyLock::new(|| {
    let mut t = [0.0f32; 256];
    for (i, v) in t.iter_mut().enumerate() {
        let c = i as f64 / 255.0;
        *v = if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) } as f32;
    }
    t
});

/// Linear value of an sRGB-encoded byte.
#[inline]
pub fn srgb_to_linear(code: u8) -> f32 {
    SRGB_TO_LINEAR[code as usize]
}

/// Linear [0, 1] (clamped) → 8-bit sRGB code (IEC 61966-2-1), rounded to nearest.
pub fn linear_to_srgb8(linear: f32) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0 + 0.5) as u8
}

/// The footprint's sample points on the unit disk: R2 points, mapped by the concentric map.
pub(crate) static FOOTPRINT_DISK: LazyLock<[Vec2; MAX_FOOTPRINT_SAMPLES]> =
    LazyLock::new(|| std::array::from_fn(|j| crate::sampling::square_to_disk(r2(j as u64, Vec2::splat(0.5)))));

/// A texel's colour in linear RGB, through the sRGB table.
#[inline]
fn linear_colour(srgb: &[f32; 256], t: Texel) -> Rgb {
    Rgb::new(srgb[t[0] as usize], srgb[t[1] as usize], srgb[t[2] as usize])
}

/// ⌊x⌋ wrapped into `0..n`, and x − ⌊x⌋ (`x` finite).
#[inline]
fn wrapped_floor(x: f32, n: u32) -> (u32, f32) {
    if x.abs() < 4.0e18 {
        // Integer floor and remainder: f32::floor is a libm call on baseline x86-64, and
        // fmod costlier still. Exact: a float this size converts to i64 without loss once
        // it is integral, and below 2^24 truncation is exact.
        let t = x as i64;
        let i = if t as f32 > x { t - 1 } else { t };
        // Most textures are a power of two wide: the wrap is then a mask (two's
        // complement makes it rem_euclid's answer for negative i too), not a division.
        let wrapped = if n.is_power_of_two() { i & (i64::from(n) - 1) } else { i.rem_euclid(i64::from(n)) };
        (wrapped as u32, x - i as f32)
    } else {
        // Integral already; only the wrap remains.
        ((x.rem_euclid(n as f32) as u32).min(n - 1), 0.0)
    }
}

/// Texels of a `width × height` image that the disk with radii images `du`, `dv` (in
/// texture coordinates) covers: π·|du × dv| in texel units.
#[inline]
pub(crate) fn footprint_texels(width: u32, height: u32, du: Vec2, dv: Vec2) -> f32 {
    let scale = Vec2::new(width as f32, height as f32);
    let (a, b) = (du * scale, dv * scale);
    std::f32::consts::PI * (a.x * b.y - a.y * b.x).abs()
}

/// The four texels a bilinear lookup blends: columns `x0`, `x1` and rows `y0`, `y1`
/// counted up from the bottom (v = 0), wrapped; `tx`, `ty` the weights of `x1` and `y1`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BilinearCell {
    pub x0: u32,
    pub x1: u32,
    pub y0: u32,
    pub y1: u32,
    pub tx: f32,
    pub ty: f32,
}

/// Where a bilinear lookup at `uv` falls in a `width × height` image (texel centres at
/// (i + ½)/w, repeating); `None` for a non-finite `uv`. The one addressing of textures
/// and of their mip levels.
#[inline]
pub(crate) fn bilinear_cell(width: u32, height: u32, uv: Vec2) -> Option<BilinearCell> {
    // Texel centres sit at (i + ½)/w; wrap after shifting by half a texel.
    let x = uv.x * width as f32 - 0.5;
    let y = uv.y * height as f32 - 0.5;
    if !(x.is_finite() && y.is_finite()) {
        return None;
    }
    let ((x0, tx), (y0, ty)) = (wrapped_floor(x, width), wrapped_floor(y, height));
    let x1 = if x0 + 1 == width { 0 } else { x0 + 1 };
    let y1 = if y0 + 1 == height { 0 } else { y0 + 1 };
    Some(BilinearCell { x0, x1, y0, y1, tx, ty })
}

/// A texture as decoded from its file: the owned form surfelize writes.
#[derive(Clone, Debug, PartialEq)]
pub struct TextureImage {
    /// Where it came from (for messages and the Mitsuba export).
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// `width × height` texels, row by row from the top of the image.
    pub texels: Vec<Texel>,
}

impl TextureImage {
    /// A `width × height` image whose texel at column x of row `row` (from the top) is
    /// `f(x, row)`.
    pub fn from_fn(name: &str, width: u32, height: u32, f: impl Fn(u32, u32) -> Texel) -> Self {
        let texels = (0..height).flat_map(|row| (0..width).map(move |x| (x, row))).map(|(x, row)| f(x, row)).collect();
        TextureImage { name: name.to_owned(), width, height, texels }
    }

    pub fn view(&self) -> Texture<'_> {
        Texture { width: self.width, height: self.height, texels: &self.texels }
    }
}

/// A texture's texels, borrowed (from an archive or a [`TextureImage`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texture<'a> {
    pub width: u32,
    pub height: u32,
    pub texels: &'a [Texel],
}

/// A linear-RGB colour and an alpha.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    pub colour: Rgb,
    pub alpha: f32,
}

impl<'a> Texture<'a> {
    /// A texture over `texels`, or why they do not make one.
    pub fn new(width: u32, height: u32, texels: &'a [Texel]) -> Result<Self, String> {
        if width == 0 || height == 0 {
            return Err(format!("a {width}×{height} texture has no texels"));
        }
        if texels.len() as u64 != u64::from(width) * u64::from(height) {
            return Err(format!("a {width}×{height} texture needs {} texels, not {}", width * height, texels.len()));
        }
        Ok(Texture { width, height, texels })
    }

    #[inline]
    fn texel(&self, x: u32, y: u32) -> Texel {
        // Row 0 is the top of the image, where v = 1.
        let row = self.height - 1 - y;
        self.texels.get((row * self.width + x) as usize).copied().unwrap_or([0, 0, 0, 255])
    }

    /// Bilinear lookup at `uv` (wrapping), in linear colour.
    pub fn bilinear(&self, uv: Vec2) -> Sample {
        self.bilinear_with(&SRGB_TO_LINEAR, uv)
    }

    /// The texel holding `uv` (wrapping); the corner texel for a non-finite `uv`.
    #[inline]
    fn nearest(&self, uv: Vec2) -> Texel {
        let (x, y) = (uv.x * self.width as f32, uv.y * self.height as f32);
        if !(x.is_finite() && y.is_finite()) {
            return self.texel(0, 0);
        }
        self.texel(wrapped_floor(x, self.width).0, wrapped_floor(y, self.height).0)
    }

    /// [`Self::bilinear`] with the sRGB table at hand (a footprint takes up to 64
    /// lookups; the table's lazy initialisation is checked once for them all).
    #[inline]
    fn bilinear_with(&self, srgb: &[f32; 256], uv: Vec2) -> Sample {
        let Some(BilinearCell { x0, x1, y0, y1, tx, ty }) = bilinear_cell(self.width, self.height, uv) else {
            return self.corner();
        };
        let mut colour = Rgb::ZERO;
        let mut alpha = 0.0;
        for (xx, yy, wt) in
            [(x0, y0, (1.0 - tx) * (1.0 - ty)), (x1, y0, tx * (1.0 - ty)), (x0, y1, (1.0 - tx) * ty), (x1, y1, tx * ty)]
        {
            let t = self.texel(xx, yy);
            colour += wt * linear_colour(srgb, t);
            alpha += wt * f32::from(t[3]) / 255.0;
        }
        Sample { colour, alpha }
    }

    /// Whether a cut-out mask removes the surface at `uv` (alpha below [`CUTOUT_THRESHOLD`]).
    #[inline]
    pub fn cuts_away(&self, uv: Vec2) -> bool {
        self.bilinear(uv).alpha < CUTOUT_THRESHOLD
    }

    fn corner(&self) -> Sample {
        let t = self.texel(0, 0);
        Sample { colour: linear_colour(&SRGB_TO_LINEAR, t), alpha: f32::from(t[3]) / 255.0 }
    }

    /// Texels of this texture that the disk with radii images `du`, `dv` covers:
    /// π·|du × dv| in texel units (infinite or NaN for a degenerate map).
    #[inline]
    pub fn footprint_texels(&self, du: Vec2, dv: Vec2) -> f32 {
        footprint_texels(self.width, self.height, du, dv)
    }

    /// The mean over a disk in texture space: centre `uv`, and the images `du`, `dv` of
    /// the disk's two unit radii (so the disk is uv + x·du + y·dv for x² + y² ≤ 1).
    pub fn disk_average(&self, uv: Vec2, du: Vec2, dv: Vec2) -> Sample {
        let texels = self.footprint_texels(du, dv);
        let n = if texels.is_finite() { (texels.ceil() as usize).clamp(4, MAX_FOOTPRINT_SAMPLES) } else { 4 };
        if texels >= NEAREST_FOOTPRINT_TEXELS {
            // Over many texels the mean of nearest texels at the stratified points is the
            // area mean as well as the bilinear one is, at a quarter of the texel reads.
            let srgb = &*SRGB_TO_LINEAR;
            let mut sum = Sample::default();
            for d in &FOOTPRINT_DISK[..n] {
                let t = self.nearest(uv + d.x * du + d.y * dv);
                sum.colour += linear_colour(srgb, t);
                sum.alpha += f32::from(t[3]) / 255.0;
            }
            let inv = 1.0 / n as f32;
            Sample { colour: sum.colour * inv, alpha: sum.alpha * inv }
        } else {
            self.disk_average_bilinear(uv, du, dv, n)
        }
    }

    /// The disk's mean from its first `n` stratified points (at most
    /// [`MAX_FOOTPRINT_SAMPLES`]), each a bilinear lookup.
    pub fn disk_average_bilinear(&self, uv: Vec2, du: Vec2, dv: Vec2, n: usize) -> Sample {
        let n = n.clamp(1, MAX_FOOTPRINT_SAMPLES);
        let srgb = &*SRGB_TO_LINEAR;
        let mut sum = Sample::default();
        for d in &FOOTPRINT_DISK[..n] {
            let s = self.bilinear_with(srgb, uv + d.x * du + d.y * dv);
            sum.colour += s.colour;
            sum.alpha += s.alpha;
        }
        let inv = 1.0 / n as f32;
        Sample { colour: sum.colour * inv, alpha: sum.alpha * inv }
    }
}

/// The affine map from a triangle's plane to its texture coordinates: the (u, v) at a
/// point and the images of two world-space directions in the plane.
#[derive(Clone, Copy, Debug)]
pub struct UvMap {
    origin: Vec3,
    uv0: Vec2,
    /// d(uv)/d(position) along e1 and e2 (dual basis of the triangle's edges).
    grad_u: Vec3,
    grad_v: Vec3,
}

impl UvMap {
    /// The map of the triangle `p` with texture coordinates `uv`; `None` if degenerate.
    pub fn new(p: &[Vec3; 3], uv: &[Vec2; 3]) -> Option<UvMap> {
        let (e1, e2) = (p[1] - p[0], p[2] - p[0]);
        let (d00, d01, d11) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let det = d00 * d11 - d01 * d01;
        if !(det > 0.0 && det.is_finite()) {
            return None;
        }
        // Dual vectors: g1·e1 = 1, g1·e2 = 0 and g2·e1 = 0, g2·e2 = 1, both in the plane.
        let g1 = (d11 * e1 - d01 * e2) / det;
        let g2 = (d00 * e2 - d01 * e1) / det;
        let (t1, t2) = (uv[1] - uv[0], uv[2] - uv[0]);
        Some(UvMap { origin: p[0], uv0: uv[0], grad_u: t1.x * g1 + t2.x * g2, grad_v: t1.y * g1 + t2.y * g2 })
    }

    /// Texture coordinates at `q` (projected onto the triangle's plane).
    pub fn at(&self, q: Vec3) -> Vec2 {
        self.uv0 + self.apply(q - self.origin)
    }

    /// The image in texture space of the world-space displacement `d`.
    pub fn apply(&self, d: Vec3) -> Vec2 {
        Vec2::new(self.grad_u.dot(d), self.grad_v.dot(d))
    }
}

/// A scene's materials with their textures: the reflectance and cut-out at a surface point.
#[derive(Clone, Copy, Debug)]
pub struct Shading<'a> {
    pub materials: &'a [Material],
    pub textures: &'a [Texture<'a>],
    /// Mip pyramids of `textures`, one each, for surfel footprints; empty to average
    /// over the base texels alone.
    pub pyramids: &'a [crate::mipmap::MipPyramid],
}

impl<'a> Shading<'a> {
    pub fn new(materials: &'a [Material], textures: &'a [Texture<'a>]) -> Self {
        Shading { materials, textures, pyramids: &[] }
    }

    /// The same shading with mip pyramids of its textures (in texture order) for
    /// [`Self::surfel_reflectance`].
    pub fn with_pyramids(self, pyramids: &'a [crate::mipmap::MipPyramid]) -> Self {
        Shading { pyramids, ..self }
    }

    fn texture(&self, id: Option<u32>) -> Option<&Texture<'a>> {
        id.and_then(|i| self.textures.get(i as usize))
    }

    /// The diffuse reflectance ρ of material `m` at texture coordinates `uv`.
    pub fn diffuse(&self, m: &Material, uv: Vec2) -> Rgb {
        match self.texture(m.diffuse_texture) {
            Some(t) => t.bilinear(uv).colour,
            None => m.diffuse,
        }
    }

    /// The material `m` as the BSDF sees it at `uv` (its diffuse part textured).
    pub fn at(&self, m: &Material, uv: Vec2) -> crate::bsdf::Bsdf {
        let mut b = crate::bsdf::Bsdf::of(m);
        if m.diffuse_texture.is_some() && matches!(m.kind, MaterialKind::Diffuse | MaterialKind::Glossy { .. }) {
            b.diffuse = self.diffuse(m, uv);
        }
        b
    }

    /// Whether material `m` is cut away at `uv`.
    #[inline]
    pub fn cut_out(&self, m: &Material, uv: Vec2) -> bool {
        self.texture(m.alpha_texture).is_some_and(|t| t.cuts_away(uv))
    }

    /// Whether any material has a cut-out mask (rays then test hits against them).
    pub fn has_cutouts(&self) -> bool {
        self.materials.iter().any(|m| self.texture(m.alpha_texture).is_some())
    }

    /// A surfel's reflectance: its material's, averaged over the disk of `radius` around
    /// `position` with normal `normal` on the triangle `p` with texture coordinates `uv`.
    pub fn surfel_reflectance(
        &self,
        m: &Material,
        p: &[Vec3; 3],
        uv: &[Vec2; 3],
        position: Vec3,
        normal: Vec3,
        radius: f32,
    ) -> Rgb {
        let base = m.surfel_reflectance();
        let Some(t) = self.texture(m.diffuse_texture) else { return base };
        if !matches!(m.kind, MaterialKind::Diffuse | MaterialKind::Glossy { .. }) {
            return base;
        }
        let Some(map) = UvMap::new(p, uv) else { return base };
        let (tangent, bitangent) = normal.any_orthonormal_pair();
        let (uv, du, dv) = (map.at(position), map.apply(radius * tangent), map.apply(radius * bitangent));
        match m.diffuse_texture.and_then(|i| self.pyramids.get(i as usize)) {
            Some(pyramid) => pyramid.disk_average(t, uv, du, dv).colour,
            None => t.disk_average(uv, du, dv).colour,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(w: u32, h: u32, f: impl Fn(u32, u32) -> Texel) -> TextureImage {
        TextureImage::from_fn("t", w, h, f)
    }

    #[test]
    fn srgb_table_matches_the_standard() {
        assert_eq!(srgb_to_linear(0), 0.0);
        assert_eq!(srgb_to_linear(255), 1.0);
        // 188/255 ≈ 0.737 encodes about 0.5 linear.
        assert!((srgb_to_linear(188) - 0.5029).abs() < 1e-3, "{}", srgb_to_linear(188));
        assert!((srgb_to_linear(10) - 10.0 / 255.0 / 12.92).abs() < 1e-7);
    }

    #[test]
    fn bilinear_hits_texel_centres_wraps_and_has_v_up() {
        // 2×2: top row white, bottom row black; left column alpha 0.
        let img = image(2, 2, |x, row| {
            let c = if row == 0 { 255 } else { 0 };
            [c, c, c, if x == 0 { 0 } else { 255 }]
        });
        let t = img.view();
        // v = 0.75 is the centre of the top row (v up).
        assert_eq!(t.bilinear(Vec2::new(0.25, 0.75)).colour, Rgb::ONE);
        assert_eq!(t.bilinear(Vec2::new(0.75, 0.25)).colour, Rgb::ZERO);
        // Halfway between rows: linear mean of 1 and 0.
        assert!((t.bilinear(Vec2::new(0.25, 0.5)).colour.x - 0.5).abs() < 1e-6);
        // Wrapping: v = 1.0 lies between the top row and (wrapped) bottom row.
        assert!((t.bilinear(Vec2::new(0.25, 1.0)).colour.x - 0.5).abs() < 1e-6);
        assert_eq!(t.bilinear(Vec2::new(3.25, -1.25)).colour, Rgb::ONE);
        assert_eq!(t.bilinear(Vec2::new(0.25, 0.75)).alpha, 0.0);
        assert_eq!(t.bilinear(Vec2::new(0.75, 0.75)).alpha, 1.0);
        assert_eq!(t.bilinear(Vec2::new(f32::NAN, 0.0)).alpha, 0.0, "a NaN uv gives a texel, not a panic");
    }

    #[test]
    fn disk_average_of_a_fine_checkerboard_is_its_mean() {
        // 64×64 checkerboard of 0 and 1 (linear): a point sample is 0 or 1, the
        // footprint average over many texels is near ½.
        let img = image(64, 64, |x, y| if (x + y) % 2 == 0 { [255, 255, 255, 255] } else { [0, 0, 0, 255] });
        let t = img.view();
        let s = t.disk_average(Vec2::new(0.3, 0.6), Vec2::new(0.1, 0.0), Vec2::new(0.0, 0.1));
        assert!((s.colour.x - 0.5).abs() < 0.1, "{}", s.colour.x);
        // A footprint much smaller than a texel is the bilinear value.
        let uv = Vec2::new(0.5 / 64.0, 0.5 / 64.0);
        let tiny = t.disk_average(uv, Vec2::new(1e-6, 0.0), Vec2::new(0.0, 1e-6));
        assert!((tiny.colour.x - t.bilinear(uv).colour.x).abs() < 1e-3);
    }

    #[test]
    fn wrapped_floor_matches_the_float_floor_and_remainder() {
        for x in [
            0.0f32,
            0.25,
            0.999_999_9,
            1.0,
            15.5,
            16.0,
            16.25,
            -0.0,
            -1e-7,
            -0.5,
            -1.0,
            -16.5,
            1e7 + 1.0,
            -3e9,
            3e18,
            -3e18,
        ] {
            for n in [1u32, 7, 16, 1024] {
                let f = x.floor();
                let expected = ((f.rem_euclid(n as f32) as u32).min(n - 1), x - f);
                assert_eq!(wrapped_floor(x, n), expected, "x {x} n {n}");
            }
        }
        // Past i64's range only the wrap is left, as for the float path.
        assert_eq!(wrapped_floor(1e20, 7).1, 0.0);
        assert!(wrapped_floor(-1e20, 7).0 < 7);
    }

    #[test]
    fn footprints_of_many_texels_average_nearest_texels_like_bilinear_ones() {
        // A smooth 64×64 ramp: over a footprint the nearest and the bilinear means differ
        // by far less than a texel step (1/64) — no seam where the two estimates meet.
        let img = image(64, 64, |x, _| {
            let c = (x * 4).min(255) as u8;
            [c, c, c, 255]
        });
        let t = img.view();
        let (uv, r) = (Vec2::new(0.4, 0.5), 2.5 / 64.0);
        let (du, dv) = (Vec2::new(r, 0.0), Vec2::new(0.0, r));
        const { assert!(std::f32::consts::PI * 2.5 * 2.5 >= NEAREST_FOOTPRINT_TEXELS, "the nearest path") };
        let nearest = t.disk_average(uv, du, dv).colour.x;
        let n = 20; // ⌈π·2.5²⌉
        let bilinear =
            FOOTPRINT_DISK[..n].iter().map(|d| t.bilinear(uv + d.x * du + d.y * dv).colour.x).sum::<f32>() / n as f32;
        assert!(
            (nearest - bilinear).abs() < 0.2 * (srgb_to_linear(104) - srgb_to_linear(100)),
            "{nearest} vs {bilinear}"
        );
    }

    #[test]
    fn uv_map_reproduces_vertex_coordinates_and_extrapolates_linearly() {
        let p = [Vec3::ZERO, Vec3::new(2.0, 0.0, 0.0), Vec3::new(0.0, 4.0, 0.0)];
        let uv = [Vec2::new(0.1, 0.2), Vec2::new(0.9, 0.2), Vec2::new(0.1, 1.0)];
        let m = UvMap::new(&p, &uv).unwrap();
        for k in 0..3 {
            assert!((m.at(p[k]) - uv[k]).length() < 1e-6);
        }
        assert!((m.at(Vec3::new(4.0, 0.0, 0.0)) - Vec2::new(1.7, 0.2)).length() < 1e-6);
        assert!((m.apply(Vec3::Y) - Vec2::new(0.0, 0.2)).length() < 1e-6);
        // Off-plane displacement has no effect.
        assert!(m.apply(Vec3::Z).length() < 1e-6);
        assert!(UvMap::new(&[Vec3::ZERO; 3], &uv).is_none());
    }

    #[test]
    fn textured_materials_replace_kd_and_cut_out_below_half_alpha() {
        let colour = image(1, 1, |_, _| [188, 188, 188, 255]);
        let mask = image(2, 1, |x, _| [0, 0, 0, if x == 0 { 0 } else { 255 }]);
        let textures = [colour.view(), mask.view()];
        let mut m = Material::default_diffuse("m");
        m.diffuse_texture = Some(0);
        m.alpha_texture = Some(1);
        let plain = Material::default_diffuse("plain");
        let materials = [m.clone(), plain.clone()];
        let s = Shading::new(&materials, &textures);
        assert!((s.diffuse(&m, Vec2::ZERO).x - 0.5029).abs() < 1e-3);
        assert_eq!(s.diffuse(&plain, Vec2::ZERO), plain.diffuse);
        assert_eq!(s.at(&m, Vec2::ZERO).diffuse, s.diffuse(&m, Vec2::ZERO));
        assert!(s.cut_out(&m, Vec2::new(0.25, 0.5)));
        assert!(!s.cut_out(&m, Vec2::new(0.75, 0.5)));
        assert!(!s.cut_out(&plain, Vec2::new(0.25, 0.5)));
        assert!(s.has_cutouts());
        let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let uvs = [Vec2::ZERO, Vec2::X, Vec2::Y];
        let r = s.surfel_reflectance(&m, &tri, &uvs, Vec3::new(0.2, 0.2, 0.0), Vec3::Z, 0.1);
        assert!((r.x - 0.5029).abs() < 1e-3);
        // A texture index out of range falls back to Kd rather than panicking.
        let mut broken = plain.clone();
        broken.diffuse_texture = Some(7);
        assert_eq!(s.diffuse(&broken, Vec2::ZERO), plain.diffuse);
    }
}
