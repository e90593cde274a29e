//! The microbuffer: a small depth-tested image of everything one receiver sees over its
//! hemisphere (Christensen 2008 §4; Ritschel et al. 2009, "Micro-Rendering").
//!
//! **Parameterisation.** One R×R map of the hemisphere above the receiver by the
//! concentric square→disk map (Shirley and Chiu 1997) followed by the Lambert azimuthal
//! equal-area projection disk→hemisphere (z = 1 − r², |xy| = r√(2 − r²)), the hemisphere
//! half of Clarberg's equal-area map (2008, "Fast Equal-Area Mapping of the
//! (Hemi)Sphere using SIMD"). Both steps preserve area, so every texel subtends exactly
//! 2π/R² steradians: no face seams (unlike a cube map), no texels below the horizon, and
//! exact per-texel solid angles. Each texel also has its exact cosine weight
//! w_t = ∫_t cosθ dω: with o = 2u − 1 the map gives cosθ = 1 − max(|o_x|, |o_y|)², a
//! piecewise polynomial integrated in closed form, so irradiance is E = Σ L_t w_t and
//! Σ w_t = π exactly.
//!
//! **Splats.** A splat's exact footprint (a square of its solid angle, or a disk's true
//! outline) carries its energy; an enlarged footprint decides what it hides. The splats
//! of one surface partition its solid angle, so their exact footprints add up to its
//! energy; but splats larger than a texel never tile the map (blue-noise positions, the
//! map's distortion, squares for disks), and through the gaps whatever lies behind would
//! show (a box beside a receiver let 70 % more light through in the tests). So their part
//! beyond one texel is enlarged 1.5× (squares) and near disks 1.25× in radius; splats
//! within a texel add up as fractions and need none (enlarging those hid a tenth of the
//! Cornell box's indirect light behind the silhouettes of every texel).
//!
//! Per texel, three layers: the nearest surface (radiance sum S₁ with exact coverage c₁
//! and enlarged coverage o₁), the second-nearest (S₂, c₂, o₂), and the energy E_b and
//! coverage c_b of all the rest (less what lies behind a far side's plane, below). A
//! splat joins the layer whose surface it lies on (unless it lies beyond the second
//! surface's plane, below); a splat in front of a layer pushes it back (the second,
//! with what it leaves open of the rest, folds into the rest); a splat behind both adds
//! to the rest, unless it is a far side (turned away and black), which lies inside its
//! solid's outline and hides nothing there that the near side does not (nor does a far
//! side folded back). Two layers, not one: a closed object's far side (black where it
//! is turned away) must hide what lies beyond the gaps its near side leaves (a box's
//! sides, a wall one surfel thick); with one layer, 0.9 % of a lit room showed through
//! such a wall (0.3–0.5 % now) and Sponza's atrium came out 14 % off per pixel (9.5 %
//! now).
//!
//! A splat beyond the second surface's plane (on the far side from the receiver, by
//! more than both tolerances) goes to the rest, even when it lies on the nearest
//! surface's plane: that plane continuing behind something standing on it (the floor
//! behind a box, a side wall behind a thin wall) is hidden by it, not more of the
//! nearest surface. Merged into the nearest layer by the same-surface test, it shone
//! through: the floor in front of the Cornell box's tall box came out 13 % too bright
//! (4 % now), and the dark room beyond a thin wall got 0.38–0.49 % of the lit room's
//! light (0.32–0.46 % now, `tests/extreme.rs`). Not behind a second surface in the near
//! field (a disk's splat larger than a texel), whose plane is a poor stand-in for its
//! outline; nor for a splat nearer than the front (by the planes where they decide),
//! unless it lies on the front's own plane, or a receiver on the second's plane.
//! It needs the second surface to have arrived first: traversal goes near to far, so
//! the wall usually comes before the floor beyond it, but not always (nor does a
//! factorized far field, splatted apart). The Cornell box's error stayed 1.83 % (1.72 %
//! gathering every receiver alone, from 1.74 %); Sponza's audit kept its light at the
//! defaults (0.916 of ray casting's, from 0.915), its receivers' ratios closer to 1
//! (median 0.921, from 0.914), but lost 0.4 % at R 32, σ 0.02 (0.923, from 0.927) and
//! 0.7 % with 4 M surfels there (0.943, from 0.950); against the path tracer Sponza
//! moved from 9.48 to 9.52 % per pixel.
//!
//! Beyond the plane of a second surface that is a far side (the back of a thin wall or
//! of a solid), such a splat goes to a rest of its own, the hidden rest (E_h, c_h),
//! which shows only through what the rest in front of that plane leaves open; so does a
//! second surface that a far side it lies beyond displaces, as if the far side had come
//! first (a factorized far field is splatted before the near wall). Where a thin wall
//! meets the side wall, the side wall's dark part fills what the sheets leave open of a
//! texel, and its lit part, continuing beyond the wall, lies behind it; in one rest the
//! two shared the open share by coverage, and most of what still leaked into the dark
//! room came through those junction texels (`tests/extreme.rs`, sheets facing out: 0.19
//! % of the lit room's light by default, 0.124 % per receiver; 0.17 % and 0.085 % with
//! the hidden rest; facing each other 0.174 and 0.116 %, 0.168 and 0.110 %). Sponza's
//! atrium against the path tracer: 11.63 to 11.59–11.60 % (640×360, 4 spp; audit 0.921
//! to 0.920, median 0.933 to 0.928, its 90th percentile 1.070 to 1.058); the Cornell
//! box unchanged (1.58 %, 1.44 % per receiver); 2 % more instructions (cachegrind,
//! Cornell 96², 4 spp, factorized). For every plane, not only a far side's, the leak
//! was as low, but the Cornell box came out darker (indirect mean ratio 0.9895 against
//! 0.9909, 1.46 % per receiver) for a little less on Sponza (11.54 %).
//!
//! The same holds when the wall is seen back first (its sheets facing each other, from
//! the dark room): the back, a far side, is the nearest surface, the side wall's dark
//! part the second, and its lit part, on the second's plane but beyond the back's,
//! goes to the hidden rest instead of joining the second layer as more of the side
//! wall (and displaces a lit part that came first there). Joined, it showed through
//! the back's gaps in every texel where the back meets the side wall or the floor:
//! bright diagonals across the dark room's floor, where those junctions fall on the
//! map's diagonals. The leak with the sheets facing each other fell from 0.113 % to
//! 0.097 % by default and from 0.094 % to 0.075 % per receiver (facing out, where the
//! sheet facing the dark room is the front, 0.089 % to 0.088 % and 0.076 %); the
//! Cornell box is unchanged (the same render to 0.00 %, 256², 4 spp), Sponza's atrium
//! 11.57 → 11.58 % (11.60 → 11.61 % per receiver, audit unchanged). Where the back
//! comes last, after both parts of the side wall, they have joined the front as one
//! surface before it displaces them, and the lit part still shows through.
//!
//! Which of two surfaces in a texel is the nearer is decided by their planes where one
//! lies clearly beyond the other's (away from the receiver, by more than both
//! tolerances, `Microbuffer::beyond_plane`), and only otherwise by the distances of
//! their splats' centres: a large splat's centre can lie far to the side of where its
//! surface crosses the texel, so that a wall splatted in wide squares came out farther
//! than a lit cluster beyond it, which then lay in front. With the planes, the thin
//! wall's leak (sheets facing out) fell from 0.166 to 0.119 % of the lit room's light
//! by default and from 0.085 to 0.076 % per receiver (facing each other 0.168 to 0.165
//! %, 0.110 to 0.107 %); the Cornell box's error from 1.58 to 1.57 % by default (1.44 to
//! 1.43 % per receiver, indirect mean ratio 0.9909 to 0.9914); Sponza's stayed 11.60 %
//! (audit 0.920, median 0.928).
//!
//! Compositing front to back, a layer behind shows through the open share 1 − min(o, 1)
//! of those in front as what it is suggests ([`Microbuffer::composite`]): a far side
//! turned away lies inside its near side's outline (it hides only where it reaches
//! beyond the front's coverage); anything else takes what it covers of the open share
//! first, beside what is in front (a floor meeting a wall in front of it, or the far
//! half of a box top that the same-surface test below split from its near half), so
//! that a texel cut by a silhouette keeps both surfaces' light. Multiplying coverages
//! instead (independent layers) lost 10 % of the irradiance under a ceiling in a box of
//! black walls, 8 % above a black block, and a quarter of a lit box top seen at a
//! shallow angle, all in texels that two surfaces share.
//!
//! Inside a surface's outline, what its splats leave open of a texel is the spacing
//! between them, not an opening (`Microbuffer::interior_fill`): where the nearest
//! surface covers at least 0.3 of a texel (enlarged), continues by the same-surface
//! test into all four neighbours (covering 0.25 of each, exactly) and leaves open a
//! share that something behind would show through, the texel shows that surface alone,
//! hiding what is behind, with its gap filled at the surface's mean radiance S₁/c₁ by
//! the share f = clamp((5 − Σc) / Σ max(0, 1 − c), 0, 1) over the texel and its four
//! neighbours (how far their coverages fall short of five, over all their gaps).
//! Through those gaps the lit room beyond a thin wall had reached the dark room
//! (`tests/extreme.rs`, sheets facing out: 0.19–0.26 % of the lit room's light,
//! 0.12–0.19 % closed; facing each other 0.12–0.18 %, 0.12–0.17 %). Sponza's audit rose
//! from 0.918 to 0.921 of ray casting's irradiance (median 0.928 to 0.936), its error
//! against the path tracer fell from 11.74 to 11.63 % (640×360, 4 spp); the Cornell
//! box's from 1.60 to 1.58 % by default (1.46 to 1.44 % per receiver), its indirect
//! layer's mean ratio 0.990 (0.988), its audit unchanged; for 1.5 % more instructions
//! (cachegrind, the Cornell box at 96², factorized, one receiver per pixel). Filling
//! the whole gap (S₁/c₁ over the texel) lifted Sponza's audit to 0.931 (median 0.946),
//! but a curved emitter's texels beside ones holding twice their share came out too
//! bright, and `gather`'s convergence test rose from 1.3 % to 2.3 % error; closing also
//! the texels that the nearest surface already hides (enlarged coverage ≥ 1) or that
//! have nothing behind cost 27 % more instructions.
//!
//! Splats belong to a layer's surface when their normals agree (cos > 0.5) and the
//! splat lies on its plane within both splats' tolerances (a cluster's thickness), or
//! within the sagitta a smooth surface bending between the two normals would have: a
//! plane, not a depth band, because a wall seen edge-on spans any depth within a texel.
//! Far items are squares around their direction, with fractional coverage at their
//! edges; near disks are rasterised exactly, by ray–disk tests through four subsample
//! directions per texel in their cone, antialiased by the hits' distance to the rim.
//!
//! Measured (Cornell box front, 512², 4 spp, R = 16, σ = 0.1, against a 4096-spp
//! path-traced reference): beauty 1.72 % mean relative error per receiver, 1.83 % by
//! default (factorized and interpolated), whose indirect layer is 3 % too dark on
//! average (mean ratio 0.968), most of it where several surfaces share texels at R 16.
//! Over the tree parted by piece of the mesh and by facing ([`crate::parting`],
//! 2026-12-21): 1.46 % and 1.60 % (1.72 % and 1.84 % that day without it), the indirect
//! layer's mean ratio 0.988 (0.968); with the gaps inside a surface closed (above),
//! 1.44 % and 1.58 %, ratio 0.990.

use crate::Rgb;
use crate::sampling::{orthonormal_basis, square_to_disk};
use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_PI_4, PI};

/// Unit square `u` → unit direction on the +z hemisphere (equal area).
#[inline]
pub fn square_to_hemisphere(u: Vec2) -> Vec3 {
    let d = square_to_disk(u);
    let r2 = d.length_squared().min(1.0);
    let s = (2.0 - r2).max(0.0).sqrt();
    Vec3::new(d.x * s, d.y * s, 1.0 - r2)
}

/// atan(x) for |x| ≤ 1 by a minimax polynomial (max error 1e-5 rad), the hot path's
/// only transcendental.
#[inline]
fn atan_unit(x: f32) -> f32 {
    let x2 = x * x;
    x * (0.999_866 + x2 * (-0.330_299_5 + x2 * (0.180_141 + x2 * (-0.085_133 + x2 * 0.020_835_1))))
}

/// Inverse of [`square_to_hemisphere`] for a unit `d` with `d.z ≥ 0`.
#[inline]
pub fn hemisphere_to_square(d: Vec3) -> Vec2 {
    let r = (1.0 - d.z.clamp(0.0, 1.0)).sqrt();
    let (x, y) = (d.x, d.y);
    if x == 0.0 && y == 0.0 {
        return Vec2::splat(0.5);
    }
    // Concentric map inverse: the disk point at radius r and angle φ = atan2(y, x).
    let (a, b) = if x.abs() >= y.abs() {
        // Sectors around φ = 0 and φ = π: a = ±r, b = a·(4/π)·θ with θ = atan(y/x).
        let a = r.copysign(x);
        (a, a * atan_unit(y / x) / FRAC_PI_4)
    } else {
        // Sectors around φ = ±π/2: b = ±r, a = b·(4/π)·(π/2 − θ') with θ' measured from y.
        let b = r.copysign(y);
        (b * atan_unit(x / y) / FRAC_PI_4, b)
    };
    Vec2::new(0.5 * (a + 1.0), 0.5 * (b + 1.0))
}

/// ∫_{a0}^{a1} ∫_{b0}^{b1} max(a, b)² db da for 0 ≤ a0 ≤ a1, 0 ≤ b0 ≤ b1.
fn integral_max_sq(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    let cube = |x: f64| x * x * x;
    let mut total = 0.0;
    // a ≤ b0: max is b over the whole b range.
    let (lo, hi) = (a0, a1.min(b0));
    if hi > lo {
        total += (hi - lo) * (cube(b1) - cube(b0)) / 3.0;
    }
    // a ≥ b1: max is a.
    let (lo, hi) = (a0.max(b1), a1);
    if hi > lo {
        total += (b1 - b0) * (cube(hi) - cube(lo)) / 3.0;
    }
    // b0 < a < b1: a²(a − b0) + (b1³ − a³)/3 = (2/3)a³ − b0·a² + b1³/3.
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    if hi > lo {
        let f = |a: f64| a.powi(4) / 6.0 - b0 * cube(a) / 3.0 + cube(b1) * a / 3.0;
        total += f(hi) - f(lo);
    }
    total
}

/// Mean of cosθ = 1 − max(|a|, |b|)² over the o-space rectangle [a0, a1]×[b0, b1].
fn mean_cosine(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
    // Split at the axes so that each piece lies in one quadrant, then fold to the first.
    let split = |lo: f64, hi: f64| -> Vec<(f64, f64)> {
        if lo < 0.0 && hi > 0.0 {
            vec![(0.0, -lo), (0.0, hi)]
        } else if hi <= 0.0 {
            vec![(-hi, -lo)]
        } else {
            vec![(lo, hi)]
        }
    };
    let mut sum = 0.0;
    for (x0, x1) in split(a0, a1) {
        for (y0, y1) in split(b0, b1) {
            sum += integral_max_sq(x0, x1, y0, y1);
        }
    }
    1.0 - sum / ((a1 - a0) * (b1 - b0))
}

/// Side of a square splat's occluding footprint over the side of its exact one.
pub const SQUARE_INFLATION: f32 = 1.5;
/// Radius of an exact disk's occluding footprint over the disk's own radius.
pub const DISK_INFLATION: f32 = 1.25;

/// Least enlarged coverage of a texel by its nearest surface for the texel to count as
/// inside that surface (`Microbuffer::interior_fill`). Below it the surface only grazes
/// the texel, and closing the rest would stretch a sliver over what lies behind: with no
/// threshold, texels a dark surface covered by a few hundredths hid the sunlit patch
/// beyond them from a Sponza receiver (gathered / ray-cast 0.19 at that audit point).
const INTERIOR_OWN_OCCLUSION: f32 = 0.3;
/// Least exact coverage of each of the four neighbours by its nearest surface, which
/// must be the same surface as the texel's (the same surface as a neighbour's second
/// layer does not count). Exact, not enlarged: a surface's outline reaches a few
/// hundredths into the texels beyond it, and enlarged, that passed for continuing (a
/// black occluder's outline texels, closed, cost a receiver under it 0.9 % of the light
/// of the lit dome beyond).
const INTERIOR_NEIGHBOUR_COVERAGE: f32 = 0.25;

/// Sub-texel positions of the exact disk rasteriser (a 2×2 stratified pattern).
const SUBSAMPLES: [(f32, f32); 4] = [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)];

/// Per-resolution constants: texel directions and cosine weights.
#[derive(Clone, Debug)]
pub struct Layout {
    pub res: usize,
    /// Unit direction of each texel centre (local frame, z up), row-major.
    pub direction: Vec<Vec3>,
    /// Directions of each texel's four subsamples, for exact disks.
    pub sub_direction: Vec<[Vec3; 4]>,
    /// ∫ cosθ dω over each texel; they sum to π.
    pub cos_weight: Vec<f32>,
    /// Solid angle of every texel, 2π/R².
    pub texel_solid_angle: f32,
    /// Angular width of a texel, √(2π/R²).
    pub texel_angle: f32,
    /// Per texel, the dual vectors (local frame) of its two grid steps: a small turn δω
    /// of the direction at the texel centre moves it `dual[0]·δω` texels along i and
    /// `dual[1]·δω` along j ([`SphereBuffer::finish`]).
    pub texel_dual: Vec<[Vec3; 2]>,
}

impl Layout {
    pub fn new(res: usize) -> Self {
        assert!((1..=1024).contains(&res), "microbuffer resolution {res} out of range");
        let texel_solid_angle = 2.0 * PI / (res * res) as f32;
        let mut direction = Vec::with_capacity(res * res);
        let mut sub_direction = Vec::with_capacity(res * res);
        let mut cos_weight = Vec::with_capacity(res * res);
        let mut texel_dual = Vec::with_capacity(res * res);
        let r = res as f64;
        for j in 0..res {
            for i in 0..res {
                let at = |x: f32, y: f32| {
                    square_to_hemisphere(Vec2::new((i as f32 + x) / res as f32, (j as f32 + y) / res as f32))
                };
                direction.push(at(0.5, 0.5));
                sub_direction.push(SUBSAMPLES.map(|(x, y)| at(x, y)));
                // One texel's step along i and along j (the map's Jacobian, by central
                // differences across the texel), and their duals: D_i·T_i = 1, D_i·T_j = 0.
                let (step_i, step_j) = (at(1.0, 0.5) - at(0.0, 0.5), at(0.5, 1.0) - at(0.5, 0.0));
                let (a, b, c) = (step_i.dot(step_i), step_i.dot(step_j), step_j.dot(step_j));
                let det = a * c - b * b;
                texel_dual.push(if det > 0.0 {
                    [(c * step_i - b * step_j) / det, (a * step_j - b * step_i) / det]
                } else {
                    [Vec3::ZERO; 2]
                });
                // Equal area: ∫_t cosθ dω = (2π/R²)·(mean of cosθ over the texel).
                let o = |k: usize| 2.0 * k as f64 / r - 1.0;
                let mean = mean_cosine(o(i), o(i + 1), o(j), o(j + 1));
                cos_weight.push((2.0 * std::f64::consts::PI / (r * r) * mean) as f32);
            }
        }
        Layout {
            res,
            direction,
            sub_direction,
            cos_weight,
            texel_solid_angle,
            texel_angle: texel_solid_angle.sqrt(),
            texel_dual,
        }
    }
}

/// One texel's layers: the nearest surface (depth, radiance sum S₁ with exact coverage
/// c₁, enlarged coverage o₁), the second-nearest (the same, 0 coverage: none yet), the
/// rest (energy E_b and coverage c_b) and the hidden rest behind a far side's plane (E_h,
/// c_h). A splat reads and writes one texel (80 bytes: two cache lines at most), and
/// reads the planes of the texel's surfaces beside it.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(16))]
pub struct Texel {
    pub depth: f32,
    pub coverage: f32,
    pub occlusion: f32,
    pub radiance: Rgb,
    pub depth2: f32,
    pub coverage2: f32,
    pub occlusion2: f32,
    pub radiance2: Rgb,
    pub behind: Rgb,
    pub behind_cover: f32,
    pub hidden: Rgb,
    pub hidden_cover: f32,
}

const _: () = assert!(std::mem::size_of::<Texel>() == 80);

impl Texel {
    /// Nothing splatted: both layers at infinity, no light.
    pub const EMPTY: Texel = Texel {
        depth: f32::INFINITY,
        coverage: 0.0,
        occlusion: 0.0,
        radiance: Rgb::ZERO,
        depth2: f32::INFINITY,
        coverage2: 0.0,
        occlusion2: 0.0,
        radiance2: Rgb::ZERO,
        behind: Rgb::ZERO,
        behind_cover: 0.0,
        hidden: Rgb::ZERO,
        hidden_cover: 0.0,
    };
}

/// One receiver's buffer.
#[derive(Clone, Debug)]
pub struct Microbuffer {
    pub res: usize,
    /// Per texel, its layers ([`Texel`]).
    pub texels: Vec<Texel>,
    /// The nearest surface of each texel (its first splat's).
    front: Vec<SplatSurface>,
    /// Σ a·z over the nearest surface's splats of each texel: over its coverage c₁, the
    /// depth at which that surface lies in the texel (the texel's `depth` is its nearest
    /// splat's), for the shared far field's parallax ([`SphereBuffer::finish`]). Kept
    /// for what is splatted; an import does not carry it over, so in a receiver's
    /// buffer it is meaningless (and never read).
    front_depth_sum: Vec<f32>,
    /// The second-nearest surface of each texel.
    front2: Vec<SplatSurface>,
    /// Receiver frame: tangent, bitangent, normal.
    frame: [Vec3; 3],
    /// Traversal stack, kept here so that gathers reuse its allocation.
    pub stack: Vec<u32>,
    origin: Vec3,
    /// The texel maps of the last few [`Microbuffer::import`]s, each reused while its
    /// normal and shared axis stay bitwise the same: a cluster's receivers lie on a few
    /// flat faces (a room's corner: two or three), and they come in no face order.
    import_maps: Vec<ImportMap>,
    /// Which of `import_maps` the next new map replaces (round robin).
    import_next: usize,
    /// Whether the buffer holds an import ([`Microbuffer::import`]): then each texel is
    /// taken from `source` only when a splat first lands on it (`lazy`).
    importing: bool,
    /// Per texel of an import, its shared texel and the change the import makes to it.
    lazy: Vec<LazyTexel>,
    /// The imported texels that splats landed on, in the order they did.
    owned: Vec<u32>,
    /// The last import's map slot and the receiver's offset from the shared centre.
    import_slot: usize,
    import_offset: Vec3,
    /// A copy of the shared far field the last import read (made once per cut, not per
    /// receiver).
    source: ImportSource,
}

/// What a receiver's buffer keeps of the shared far field it imports: both halves'
/// layers and surfaces, and each shared texel's composite ([`SphereBuffer::finish`]),
/// under the id of the cut they came from.
#[derive(Clone, Debug, Default)]
struct ImportSource {
    id: u64,
    /// Which halves are copied (a flat cut's receivers read the first alone).
    copied: [bool; 2],
    texels: Vec<Texel>,
    front: Vec<SplatSurface>,
    front2: Vec<SplatSurface>,
    composite: Vec<(Rgb, f32)>,
}

impl ImportSource {
    /// Copies half `k` of `shared`: once per cut, as a cut's members come in a row (a
    /// receiver joining a kept cut may switch between cuts, each switch a copy).
    fn copy_half(&mut self, shared: &SphereBuffer, k: usize) {
        let half = &shared.halves[k];
        let n = half.texels.len();
        for column in [&mut self.front, &mut self.front2] {
            column.resize(2 * n, SplatSurface { point: Vec3::ZERO, normal: Vec3::Z, tolerance: 0.0, disk_radius: 0.0 });
        }
        self.texels.resize(2 * n, Texel::EMPTY);
        self.composite.resize(2 * n, (Rgb::ZERO, 0.0));
        let range = k * n..(k + 1) * n;
        self.texels[range.clone()].copy_from_slice(&half.texels);
        self.front[range.clone()].copy_from_slice(&half.front);
        self.front2[range.clone()].copy_from_slice(&half.front2);
        if k == 0 || shared.sub_texel_made {
            self.composite[range].copy_from_slice(&shared.composite[k * n..(k + 1) * n]);
        } else {
            // `finish` composites the second half only for a cut that looks there.
            for (t, c) in self.composite[range].iter_mut().enumerate() {
                *c = half.composite(t);
            }
        }
        self.copied[k] = true;
    }
}

/// One texel of an import, until a splat lands on it: which shared texel it takes and
/// how the import changes that texel's light ([`Microbuffer::import`]).
#[derive(Clone, Copy, Debug, PartialEq)]
struct LazyTexel {
    /// The shared texel (half · R² + index).
    source: u32,
    state: LazyState,
    /// Whether the texel is the shared one with light slid into it (an empty shared
    /// texel: `gain` and `slide_cover`), rather than the shared one's light times `gain`.
    slides: bool,
    /// The gain on every layer's light, or for a texel that slides, the energy slid in.
    gain: Rgb,
    /// For a texel that slides, the covered share slid in.
    slide_cover: f32,
}

const _: () = assert!(std::mem::size_of::<LazyTexel>() == 24);

impl LazyTexel {
    /// Shared texel `source` with its light times `gain`.
    fn gained(source: u32, gain: Rgb) -> Self {
        LazyTexel { source, state: LazyState::Pending, slides: false, gain, slide_cover: 0.0 }
    }

    /// Empty shared texel `source` with `energy` slid into it, covering `cover`.
    fn slid(source: u32, energy: Rgb, cover: f32) -> Self {
        LazyTexel { source, state: LazyState::Pending, slides: true, gain: energy, slide_cover: cover }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LazyState {
    /// Its layers are not in `texels` yet; it integrates as the shared texel changed.
    Pending,
    /// Its layers are in `texels` (a splatted neighbour's composite reads them), but
    /// nothing was splatted on it: it still integrates as the shared texel changed.
    Read,
    /// A splat landed on it: its layers are its own, composited as any texel's.
    Own,
}

/// How many import maps a buffer keeps: a cluster's receivers see up to three faces'
/// normals in the Cornell box's corners (4 maps per cluster with one kept, 1.2 with 4).
const IMPORT_MAPS_KEPT: usize = 4;

/// For one receiver normal and shared axis, each texel's world direction and the
/// [`SphereBuffer`] texel (half · R² + index) its centre falls in.
#[derive(Clone, Debug, Default)]
struct ImportMap {
    /// The receiver normal's and the shared axis's bits: -0.0 and 0.0 give different
    /// frames (the basis branches on sign).
    key: Option<[[u32; 3]; 2]>,
    world: Vec<Vec3>,
    source: Vec<u32>,
    /// Where each texel's centre direction falls in its source texel, in source texels
    /// from that texel's centre along the map's i and j axes (±½ at most): the import
    /// interpolates the shared texels to it ([`SubTexel`]). Empty where the frames are
    /// the same (every centre on its source's).
    fraction: Vec<[f32; 2]>,
    /// Whether any texel takes a texel of the second half.
    reads_second_half: bool,
}

/// The far field of a receiver cluster: both hemispheres of directions around its
/// centre (world +z and −z), each an R×R microbuffer, into which the nodes far from
/// every receiver of the cluster are splatted once ([`crate::factorized`]).
#[derive(Clone, Debug)]
pub struct SphereBuffer {
    pub halves: [Microbuffer; 2],
    /// Per texel of both halves (half · R² + index), how what it holds changes as the
    /// receiver moves off the centre ([`SphereBuffer::finish`]); none until then.
    parallax: Vec<Parallax>,
    /// Per texel of both halves, its differences per texel of shift ([`SubTexel`]),
    /// made only for a cut whose receivers' normals differ (`finish`'s `both_halves`):
    /// only their imports turn the frame.
    sub_texel: Vec<SubTexel>,
    /// Whether `sub_texel` holds this cut's differences.
    sub_texel_made: bool,
    /// Each texel's energy, covered share and depth, for `finish` (kept to reuse the
    /// allocation).
    scratch: Vec<(Rgb, f32, f32)>,
    /// Per texel of the first half, and of the second for a cut finished with both, its
    /// energy and covered share ([`Microbuffer::composite`]), for imports to integrate
    /// the texels no splat of theirs lands on.
    composite: Vec<(Rgb, f32)>,
    /// Which finished cut the buffer holds: a number no other `finish` in the process
    /// gives (0 before the first), by which a receiver's buffer knows it has a copy.
    id: u64,
}

/// The last id a [`SphereBuffer::finish`] gave out.
static LAST_CUT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// One shared texel's first-order parallax ([`SphereBuffer::finish`]): a receiver at
/// centre + δ sees there what the centre sees `dual·δ`/s texels away along each of the
/// map's axes (s the depth), so about E + (`dual·δ`)·ΔE/s, ΔE a difference to a
/// neighbour and s the nearer depth of the two texels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Parallax {
    /// The world duals of the texel's steps along i and j ([`Layout::texel_dual`]).
    dual: [Vec3; 2],
    /// The texel's differences, each over the pair's depth; where the texel holds
    /// something, its energy's over that energy (per colour, 0 where it is none), so
    /// that one plus the change is the gain the import puts on its layers.
    slopes: Slopes,
    /// Whether the texel holds nothing (no surface, no rest): then what slides into it
    /// is its light, and the slopes are as they are.
    empty: bool,
}

// With the other per-texel columns, 640·R² bytes a shared buffer ([`SphereBuffer::bytes`]).
const _: () = assert!(std::mem::size_of::<Parallax>() == 92);

/// One shared texel's differences to its neighbours per texel of shift, as in
/// [`Parallax`] but not over a depth: an import whose frame is turned from the shared
/// one ([`Microbuffer::import`]) finds each of its texels' centre directions up to half
/// a texel off the centre of the shared texel it takes, and moves the texel's light by
/// that fraction, to first order, as the parallax moves it by a receiver's offset.
/// Taking the nearest texel alone, a receiver turned less than half a texel from the
/// shared axis saw the far field as the axis does: in a room lit unevenly, two
/// receivers 0.1 rad apart both got the irradiance of their cluster's axis between
/// them (3.220, against 3.353 and 3.137 for fine gathers; 3.335 and 3.104 now). On
/// Sponza's atrium (640×360, 4 spp, curved columns and arches) the default render's
/// indirect layer moved closer to the per-receiver one (mean relative difference 1.48
/// → 1.39 %; 11.58 → 11.57 % against the path tracer), for 0.5 % more instructions on
/// the Cornell box (cachegrind, 96², 4 spp, factorized; its flat walls hardly turn).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct SubTexel {
    slopes: Slopes,
}

/// A texel's first-order change along each of the map's axes: per axis, the energy's
/// change per unit of shift toward the neighbour ahead (`up`) and toward the one
/// behind (`down`, per unit of negative shift): the mean of both differences where
/// both neighbours hold something (then `up` = `down`), else the difference toward
/// that neighbour; and the same for the covered share (what slides into an empty
/// texel covers it). The unit is a texel for [`SubTexel`], a texel times the pair's
/// depth for [`Parallax`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Slopes {
    up: [Rgb; 2],
    down: [Rgb; 2],
    cover_up: [f32; 2],
    cover_down: [f32; 2],
}

/// A change of a texel's energy and of its covered share.
type Change = (Rgb, f32);

impl Slopes {
    /// From each axis's slopes up and down.
    fn of(i: [Change; 2], j: [Change; 2]) -> Self {
        Slopes {
            up: [i[0].0, j[0].0],
            down: [i[1].0, j[1].0],
            cover_up: [i[0].1, j[0].1],
            cover_down: [i[1].1, j[1].1],
        }
    }

    /// The change of energy and cover for a shift `by` along `axis`.
    #[inline]
    fn along(&self, axis: usize, by: f32) -> Change {
        if by > 0.0 {
            (self.up[axis] * by, self.cover_up[axis] * by)
        } else {
            (self.down[axis] * by, self.cover_down[axis] * by)
        }
    }

    /// The change of energy alone for a shift `by` along `axis`.
    #[inline]
    fn energy_along(&self, axis: usize, by: f32) -> Rgb {
        (if by > 0.0 { self.up[axis] } else { self.down[axis] }) * by
    }

    /// With the energy's slopes times `scale` (per colour).
    fn energy_scaled(self, scale: Rgb) -> Self {
        Slopes { up: self.up.map(|u| u * scale), down: self.down.map(|d| d * scale), ..self }
    }
}

/// Below this a texel's energy in a colour is taken as none: the change goes nowhere
/// (a gain over a subnormal energy could overflow).
const SEEN_MIN: f32 = 1e-20;

/// The parallax's gain on a shared texel's light lies within [m, 2 − m] for this m: the
/// first-order change is held within ±(1 − m) of what the texel holds. Above 0, so that a
/// shining surface never turns black (which would make it a far side). Symmetric, so
/// that where a steep gradient overshoots, the clipped brightening of the members on one
/// side of the centre matches the clipped darkening of those on the other: held within
/// 1/8 to 8 instead, a dim texel beside a bright one could gain up to 7 times its light
/// but lose only 7/8 of it, and the factorized Cornell box came out 1.1 % brighter than
/// the per-receiver gather (0.5 % now; mean |difference| per pixel 2.12 → 1.98 %, 256²).
const PARALLAX_GAIN_MIN: f32 = 0.125;

impl SphereBuffer {
    pub fn new(res: usize) -> Self {
        SphereBuffer {
            halves: [Microbuffer::new(res), Microbuffer::new(res)],
            parallax: vec![Parallax::default(); 2 * res * res],
            sub_texel: vec![SubTexel::default(); 2 * res * res],
            sub_texel_made: false,
            scratch: Vec::new(),
            composite: vec![(Rgb::ZERO, 0.0); 2 * res * res],
            id: 0,
        }
    }

    /// Bytes of the two halves' per-texel columns at resolution `res`: each texel's
    /// layers, its two surfaces, its nearest surface's depth sum, its parallax
    /// gradient and sub-texel differences, and its composite (640·R² in all).
    pub fn bytes(res: usize) -> usize {
        2 * res
            * res
            * (std::mem::size_of::<Texel>()
                + 2 * std::mem::size_of::<SplatSurface>()
                + std::mem::size_of::<f32>()
                + std::mem::size_of::<Parallax>()
                + std::mem::size_of::<SubTexel>()
                + std::mem::size_of::<(Rgb, f32)>())
    }

    /// Once everything shared is splatted: each texel's first-order parallax, how what it
    /// holds changes as the receiver moves off the centre (after the translational
    /// gradient of Ward and Heckbert 1992, "Irradiance Gradients": the boundary between
    /// two cells moves by the receiver's offset across the ray over the nearer cell's
    /// distance). A receiver at c + δ sees in direction ω what the centre sees at
    /// ω + δ⊥/s, s the distance of what is there: `dual·δ/s` texels away along each of
    /// the map's axes ([`Layout::texel_dual`]). The import changes the texel by that
    /// shift times, per axis, the mean of its differences to its two neighbours where
    /// both hold something (central), else the difference toward the neighbour the
    /// shift points to (upwind: the lookup at the shifted direction, linear between the
    /// two texels); each difference over the nearer of its two texels' depths, as Ward
    /// and Heckbert's cell boundary, where a texel's depth is the coverage-weighted mean
    /// distance of its nearest surface's splats (`front_depth_sum`), the depth at which
    /// that surface crosses the texel. The texel's `depth`, its nearest splat's, lies
    /// short of that wherever a surface spans depths within a texel (a slant, a
    /// cluster's extent), and over it the shift came out too large: a room's gradient
    /// sloped 7.9 % too steeply for a receiver off the centre (1.877 against 1.739 for a
    /// fine gather; 1.855 with the mean below; 1.750 now). Dividing by the mean of the
    /// two texels' depths made up for that on slants (the Cornell box's factorized
    /// render differed from the per-receiver one by 1.98 % per pixel with the nearer,
    /// 1.74 % with the mean, and 1.73 % now, 256², 4 spp) but moved a silhouette
    /// against a far background a quarter too slowly (a patch before a ceiling: slope
    /// −0.411 against −0.541 fine; −0.505 now); with the coverage-weighted depth the
    /// mean did worse than the nearer (1.82 %), and so did the mean within one surface
    /// with the nearer across an outline (1.75 %). Upwind beside empty texels, an
    /// outline against nothing moves as far as it should (central differences moved it
    /// half as far), and an item smaller than a texel grows into its empty neighbours
    /// as the receiver nears it (they look toward it). Without the parallax the far
    /// field is seen from the centre by every receiver of the cluster: a ramp of error
    /// across each cluster, which shows as blocks and changes from frame to frame.
    ///
    /// With `both_halves` false, the second half (below the axis's horizon) keeps no
    /// parallax, and neither half its sub-texel differences (`SubTexel`): receivers
    /// whose normal is the axis (a flat cluster's) never look there and import texel
    /// for texel, and those within rounding of it look there only in texels at their
    /// horizon.
    ///
    /// Also each texel's composite (for the imports' untouched texels) and the cut's id,
    /// by which a receiver's buffer knows whether its copy is of this cut.
    pub fn finish(&mut self, layout: &Layout, both_halves: bool) {
        let res = self.halves[0].res;
        let n = res * res;
        debug_assert_eq!(layout.res, res, "a layout of another resolution");
        self.sub_texel_made = both_halves;
        self.id = LAST_CUT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        for k in 0..1 + usize::from(both_halves) {
            let half = &self.halves[k];
            for t in 0..n {
                self.composite[k * n + t] = half.composite(t);
            }
            self.scratch.clear();
            self.scratch.extend((0..n).map(|t| {
                let texel = &half.texels[t];
                let depth = if texel.occlusion > 0.0 && texel.coverage > 0.0 {
                    half.front_depth_sum[t] / texel.coverage
                } else if texel.occlusion > 0.0 {
                    texel.depth
                } else if texel.occlusion2 > 0.0 {
                    texel.depth2
                } else {
                    f32::INFINITY
                };
                let (energy, cover) = self.composite[k * n + t];
                (energy, cover, depth)
            }));
            let scratch = &self.scratch;
            // The change of energy and cover from texel `a` to its neighbour `b`, over the
            // nearer of their depths and as it is; none without a neighbour, or where
            // neither holds a surface.
            let step = |a: usize, b: Option<usize>| {
                let none = [(Rgb::ZERO, 0.0); 2];
                let Some(b) = b else { return none };
                let s = scratch[a].2.min(scratch[b].2);
                if !(s.is_finite() && s > 0.0) {
                    return none;
                }
                let (de, dc) = (scratch[b].0 - scratch[a].0, scratch[b].1 - scratch[a].1);
                [(de / s, dc / s), (de, dc)]
            };
            for j in 0..res {
                for i in 0..res {
                    let t = j * res + i;
                    // At the map's rim (the horizon) the one difference there is continues
                    // past it, as if the neighbour beyond had the same slope.
                    let holds = |u: Option<usize>| u.is_some_and(|u| scratch[u].1 > 0.0);
                    let neg = |d: Change| (-d.0, -d.1);
                    // The differences ahead and behind, over depth and as they are.
                    let axis = |ahead: Option<usize>, behind: Option<usize>| {
                        let (mut a, mut b) = (step(t, ahead), step(t, behind));
                        if ahead.is_none() {
                            a = b.map(neg);
                        } else if behind.is_none() {
                            b = a.map(neg);
                        }
                        let smooth = (ahead.is_none() || holds(ahead)) && (behind.is_none() || holds(behind));
                        (a, b, smooth)
                    };
                    // Per unit of shift up and down the axis ([`Slopes`]), from the
                    // differences over depth (m = 0) or as they are (1): central where
                    // smooth.
                    let slopes = |(a, b, smooth): &([Change; 2], [Change; 2], bool), m: usize| {
                        if *smooth {
                            let mean = ((a[m].0 - b[m].0) * 0.5, (a[m].1 - b[m].1) * 0.5);
                            [mean, mean]
                        } else {
                            [a[m], neg(b[m])]
                        }
                    };
                    let along_i = axis((i + 1 < res).then_some(t + 1), (i > 0).then(|| t - 1));
                    let along_j = axis((j + 1 < res).then_some(t + res), (j > 0).then(|| t - res));
                    let texel = &half.texels[t];
                    let empty = texel.occlusion == 0.0
                        && texel.occlusion2 == 0.0
                        && texel.behind_cover == 0.0
                        && texel.hidden_cover == 0.0;
                    // Where the texel holds something, its change becomes a gain on its
                    // layers: over the energy the centre sees there.
                    let scale = match empty {
                        true => Rgb::ONE,
                        false => {
                            Rgb::from_array(scratch[t].0.to_array().map(|e| if e > SEEN_MIN { 1.0 / e } else { 0.0 }))
                        }
                    };
                    if both_halves {
                        let slopes = Slopes::of(slopes(&along_i, 1), slopes(&along_j, 1)).energy_scaled(scale);
                        self.sub_texel[k * n + t] = SubTexel { slopes };
                    }
                    self.parallax[k * n + t] = Parallax {
                        dual: layout.texel_dual[t].map(|d| half.to_world(d)),
                        slopes: Slopes::of(slopes(&along_i, 0), slopes(&along_j, 0)).energy_scaled(scale),
                        empty,
                    };
                }
            }
        }
    }

    /// Empties both halves around `centre`, split by the plane normal to unit `axis`.
    /// With the axis of the receivers' normals (a flat cluster's own normal) each
    /// receiver's hemisphere is the first half texel for texel, so importing it copies
    /// instead of resampling (resampling between tilted frames lost or doubled texels:
    /// 0.2 percentage points of the Cornell box's error at R = 16).
    pub fn reset(&mut self, centre: Vec3, axis: Vec3) {
        self.halves[0].reset(centre, axis);
        self.halves[1].reset(centre, -axis);
        self.parallax.fill(Parallax::default());
        self.sub_texel_made = false;
        self.id = 0;
    }

    /// The axis of the first half.
    pub fn axis(&self) -> Vec3 {
        self.halves[0].normal()
    }

    pub fn centre(&self) -> Vec3 {
        self.halves[0].origin
    }

    /// The half whose hemisphere holds world direction `v` from the centre.
    #[inline]
    pub fn half_for(&mut self, v: Vec3) -> &mut Microbuffer {
        let k = usize::from(v.dot(self.axis()) < 0.0);
        &mut self.halves[k]
    }
}

/// The surface a splat lies on, in world axes: a point of it (the splat's centre, as an
/// offset from the buffer's origin), its unit normal, how far a neighbouring splat of
/// the same surface may be off its plane (curvature, a cluster's spread), and the
/// splat's radius if it is a disk (0 for a cluster: see [`Microbuffer::beyond_second`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplatSurface {
    pub point: Vec3,
    pub normal: Vec3,
    pub tolerance: f32,
    pub disk_radius: f32,
}

/// What a finished buffer integrates to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Integral {
    /// Σ L_t w_t: irradiance from everything splatted.
    pub irradiance: Rgb,
    /// Cosine-weighted fraction of the hemisphere left open (1: nothing in view).
    pub ambient: f32,
}

/// The share of what lies behind a surface of enlarged coverage `o` that shows, when
/// what lies behind covers `c` of the texel: its coverage fits in the open 1 − o if it
/// can (min(c, 1 − o) of the texel, as where a floor meets a wall in front of it: the
/// two are side by side, not one over the other), as a fraction of c.
#[inline]
fn seen_share(o: f32, c: f32) -> f32 {
    let open = 1.0 - o.min(1.0);
    if c > open { open / c } else { 1.0 }
}

/// Whether light `l` on surface `s` is a far side: turned away from the receiver and
/// black, what a one-sided surface shows from behind (a cluster whose axis is turned
/// away but that shines is partly facing: not a far side).
#[inline]
fn is_far_side(s: &SplatSurface, l: Rgb) -> bool {
    s.normal.dot(s.point) > 0.0 && l == Rgb::ZERO
}

/// Signed distances from surface `f`'s plane of the receiver (at the origin of the
/// splat points) and of `point`, along `f`'s normal: the two share a side where their
/// product is positive.
#[inline]
fn plane_sides(f: &SplatSurface, point: Vec3) -> (f32, f32) {
    (-f.normal.dot(f.point), f.normal.dot(point - f.point))
}

/// Whether surface `s` lies on the receiver's side of surface `f`'s plane (the receiver
/// at the origin of the splat points, clearly off that plane): the point of `s` (its
/// first splat's centre) by more than both tolerances, so that `s` is not behind `f`
/// but for what a splat straddling the plane reaches past it. Unlike
/// [`Microbuffer::beyond_second`] it trusts a near-field disk's plane too; the error
/// goes towards hiding more, not leaking.
#[inline]
fn in_front_of(s: &SplatSurface, f: &SplatSurface) -> bool {
    let (receiver_side, side) = plane_sides(f, s.point);
    receiver_side * side > 0.0 && receiver_side.abs() > f.tolerance && side.abs() > f.tolerance + s.tolerance
}

/// Whether surface `s` lies on the receiver's side of both `a`'s and `b`'s planes:
/// whatever its depth, neither can hide it, so where the three share a texel they lie
/// side by side (a wall, the floor and a side wall meeting at a corner), not one behind
/// another.
#[inline]
fn beside(s: &SplatSurface, a: &SplatSurface, b: &SplatSurface) -> bool {
    in_front_of(s, a) && in_front_of(s, b)
}

/// Whether splat surface `s` is the surface `f` already in a texel: facing alike, and on
/// `f`'s plane within both tolerances or within the sagitta |offset|·|n_f − n|/2 of a
/// smooth surface bending from one normal to the other (a concave bowl seen at grazing).
/// A plane, not a depth band: a wall seen edge-on spans any depth within a texel, while
/// a parallel occluder just in front of it is off its plane.
#[inline]
fn same_surface(f: &SplatSurface, s: &SplatSurface) -> bool {
    let offset = s.point - f.point;
    let bend = (f.normal - s.normal).length_squared() * offset.length_squared();
    let off_plane = f.normal.dot(offset).abs() - (f.tolerance + s.tolerance);
    f.normal.dot(s.normal) > 0.5 && (off_plane <= 0.0 || 4.0 * off_plane * off_plane <= bend)
}

impl Microbuffer {
    pub fn new(res: usize) -> Self {
        let n = res * res;
        Microbuffer {
            res,
            texels: vec![Texel::EMPTY; n],
            front: vec![SplatSurface { point: Vec3::ZERO, normal: Vec3::Z, tolerance: 0.0, disk_radius: 0.0 }; n],
            front_depth_sum: vec![0.0; n],
            front2: vec![SplatSurface { point: Vec3::ZERO, normal: Vec3::Z, tolerance: 0.0, disk_radius: 0.0 }; n],
            frame: [Vec3::X, Vec3::Y, Vec3::Z],
            stack: Vec::new(),
            origin: Vec3::ZERO,
            import_maps: Vec::new(),
            import_next: 0,
            importing: false,
            lazy: Vec::new(),
            owned: Vec::new(),
            import_slot: 0,
            import_offset: Vec3::ZERO,
            source: ImportSource::default(),
        }
    }

    /// Clears the buffer for a receiver at `origin` with unit normal `normal`.
    pub fn reset(&mut self, origin: Vec3, normal: Vec3) {
        self.importing = false;
        self.texels.fill(Texel::EMPTY);
        let (t, b) = orthonormal_basis(normal);
        self.frame = [t, b, normal];
        self.origin = origin;
    }

    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    pub fn normal(&self) -> Vec3 {
        self.frame[2]
    }

    /// World vector → receiver frame.
    #[inline]
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        Vec3::new(v.dot(self.frame[0]), v.dot(self.frame[1]), v.dot(self.frame[2]))
    }

    /// Receiver frame → world vector.
    #[inline]
    pub fn to_world(&self, v: Vec3) -> Vec3 {
        v.x * self.frame[0] + v.y * self.frame[1] + v.z * self.frame[2]
    }

    /// Sets the buffer up for a receiver at `origin` with unit `normal` as holding what
    /// `shared` (finished) holds in each texel's direction: the far field a receiver
    /// cluster shares ([`SphereBuffer`]), seen from a receiver near its centre. Each texel takes
    /// the shared texel its centre direction falls in (both maps have texels of 2π/R² sr,
    /// so a texel's energy carries over), its light changed by the texel's parallax
    /// gradient for the receiver's offset from the centre ([`SphereBuffer::finish`])
    /// and, where the receiver's frame is turned from the shared one, by where in that
    /// texel its centre falls (`SubTexel`); depths shift by the offset along the
    /// direction.
    ///
    /// Lazily: here each texel gets only its shared texel and the change to it, and
    /// `texels` keeps whatever it held. A texel that no splat of the receiver's own lands
    /// on (nine in ten of the Cornell box's) integrates as its shared texel's composite,
    /// made once per cut, times the change; one that a splat lands on takes its layers
    /// and surfaces first (`materialize`), as the import made them for every texel
    /// before (at 38 % of the factorized gather's time). So an untouched texel's
    /// layering is decided as the centre sees it, in the shared map: whether it lies
    /// inside a far surface's outline (and its gaps are filled) by its shared
    /// neighbours, not by the receiver's (which its own splats change, and a turned
    /// frame resamples), and which side of a far surface's plane the receiver is on by
    /// the centre's. Where splats of the receiver's lie beside a far wall, an untouched
    /// texel of the wall thus stays filled instead of letting what lies behind the wall
    /// show through its gaps.
    pub fn import(&mut self, layout: &Layout, shared: &SphereBuffer, origin: Vec3, normal: Vec3) {
        debug_assert_eq!(shared.halves[0].res, self.res, "a shared far field of another resolution");
        debug_assert!(shared.id != 0, "an import from a far field not finished");
        // (Unfinished, in a release build, it is copied anew each time, stale composites
        // and all, rather than read from the copy of another cut.)
        let (t, b) = orthonormal_basis(normal);
        self.frame = [t, b, normal];
        self.origin = origin;
        let key = [normal, shared.axis()].map(|v| v.to_array().map(f32::to_bits));
        let found =
            self.import_maps.iter().position(|m| m.key == Some(key) && m.source.len() == layout.direction.len());
        let slot = match found {
            Some(k) => k,
            None => self.map_import(layout, shared, key),
        };
        if self.source.id != shared.id || shared.id == 0 {
            self.source.id = shared.id;
            self.source.copied = [false; 2];
        }
        for k in 0..1 + usize::from(self.import_maps[slot].reads_second_half) {
            if !self.source.copied[k] {
                self.source.copy_half(shared, k);
            }
        }
        let offset = origin - shared.centre();
        self.importing = true;
        self.import_slot = slot;
        self.import_offset = offset;
        let map = &self.import_maps[slot];
        // Whether this import turns the frame and the cut has the differences for it.
        let turned = shared.sub_texel_made && map.fraction.len() == map.source.len();
        self.lazy.clear();
        self.owned.clear();
        for (t, &src) in map.source.iter().enumerate() {
            // The parallax (SphereBuffer::finish). Where the texel holds light, a gain on
            // every layer's: its energy changes by the gradient's share, whatever mix of
            // layers it comes from, and where the near field later covers the texel, the
            // correction is hidden with what it corrects. Being first-order, the change is
            // held within ±7/8 of the texel's energy ([`PARALLAX_GAIN_MIN`]). An empty
            // texel takes what slides into it as rest; a black one (a far side) takes
            // nothing, lest light show through it. Along each axis the change is the mean
            // of both differences where both neighbours hold something, else the one
            // toward which the shift points, and where the frame is turned, the same for
            // where this texel's centre lies in the shared one.
            let p = &shared.parallax[src as usize];
            let sub = &shared.sub_texel[src as usize].slopes;
            if !p.empty {
                let mut gain = Rgb::ONE;
                for axis in 0..2 {
                    gain += p.slopes.energy_along(axis, p.dual[axis].dot(offset));
                    if turned {
                        gain += sub.energy_along(axis, map.fraction[t][axis]);
                    }
                }
                let gain = gain.clamp(Rgb::splat(PARALLAX_GAIN_MIN), Rgb::splat(2.0 - PARALLAX_GAIN_MIN));
                self.lazy.push(LazyTexel::gained(src, gain));
                continue;
            }
            let (mut change, mut cover) = (Rgb::ZERO, 0.0f32);
            for axis in 0..2 {
                let (de, dc) = p.slopes.along(axis, p.dual[axis].dot(offset));
                (change, cover) = (change + de, cover + dc);
                if turned {
                    let (de, dc) = sub.along(axis, map.fraction[t][axis]);
                    (change, cover) = (change + de, cover + dc);
                }
            }
            self.lazy.push(match cover > 0.0 {
                true => LazyTexel::slid(src, change.max(Rgb::ZERO), cover.min(1.0)),
                // Nothing slides in: the shared texel as it is.
                false => LazyTexel::gained(src, Rgb::ONE),
            });
        }
    }

    /// The layers of imported texel `t`, as its shared texel changed by the import, with
    /// its surfaces moved to the receiver.
    fn materialize(&mut self, t: usize) {
        let lazy = self.lazy[t];
        let src = lazy.source as usize;
        let mut texel = self.source.texels[src];
        if lazy.slides {
            texel.behind = lazy.gain;
            texel.behind_cover = lazy.slide_cover;
        } else {
            texel.radiance *= lazy.gain;
            texel.radiance2 *= lazy.gain;
            texel.behind *= lazy.gain;
            texel.hidden *= lazy.gain;
        }
        if texel.occlusion == 0.0 && texel.occlusion2 == 0.0 {
            // Nothing but the rest (or nothing at all): no surface to move or grow.
            self.texels[t] = texel;
            return;
        }
        // Depths shift by the offset along the direction. Coverage stays: the parallax
        // moves what the centre sees across the texels, and an item smaller than a texel
        // grows into its neighbours; growing what a texel only partly covers by
        // (t/(t − shift))² as well, as the import did before the gradient, counted a
        // surface's approach twice where its splats tile the texels partly (the Cornell
        // box: 1.52 % factorized with both, 1.48 % without).
        let offset = self.import_offset;
        let shift = offset.dot(self.import_maps[self.import_slot].world[t]);
        texel.depth -= shift;
        texel.depth2 -= shift;
        self.texels[t] = texel;
        if texel.occlusion > 0.0 {
            let f = &self.source.front[src];
            self.front[t] = SplatSurface { point: f.point - offset, ..*f };
        }
        if texel.occlusion2 > 0.0 {
            let f = &self.source.front2[src];
            self.front2[t] = SplatSurface { point: f.point - offset, ..*f };
        }
    }

    /// Texel `t` about to take a splat: its own from now on, its layers taken from the
    /// import first if they are not there yet.
    #[inline]
    fn own(&mut self, t: usize) {
        match self.lazy[t].state {
            LazyState::Pending => self.materialize(t),
            LazyState::Read => {}
            LazyState::Own => return,
        }
        self.lazy[t].state = LazyState::Own;
        self.owned.push(t as u32);
    }

    /// Takes the layers of the imported texels that a splatted texel's composite reads
    /// (its four neighbours, for [`Self::interior_fill`]), and with `all`, of every
    /// texel; they still integrate as imported.
    fn settle(&mut self, all: bool) {
        if !self.importing {
            return;
        }
        if all {
            for t in 0..self.lazy.len() {
                self.read(t);
            }
            return;
        }
        let r = self.res;
        for k in 0..self.owned.len() {
            let t = self.owned[k] as usize;
            // Those interior_fill reads: none on the map's border.
            let (i, j) = (t % r, t / r);
            if i > 0 && j > 0 && i + 1 < r && j + 1 < r {
                for n in [t - 1, t + 1, t - r, t + r] {
                    self.read(n);
                }
            }
        }
    }

    /// Imported texel `t`'s layers into `texels` if they are not there yet, for reading;
    /// it still integrates as imported.
    #[inline]
    fn read(&mut self, t: usize) {
        if self.lazy[t].state == LazyState::Pending {
            self.materialize(t);
            self.lazy[t].state = LazyState::Read;
        }
    }

    /// Makes every texel's layers readable in `texels` (after an import they are taken
    /// only where a splat lands), for inspecting a buffer. (What those untouched texels
    /// integrate to is still their shared texel's composite, which their layers'
    /// [`Self::texel_energy`] in the receiver's map may differ from: see
    /// [`Self::import`].)
    pub fn materialize_all(&mut self) {
        self.settle(true);
    }

    /// Makes every imported texel its own, composited as a splatted one is: the import
    /// as it was before it was lazy, for the tests to compare with.
    #[cfg(test)]
    fn own_all(&mut self) {
        self.settle(true);
        if self.importing {
            for (t, lazy) in self.lazy.iter_mut().enumerate() {
                if lazy.state != LazyState::Own {
                    lazy.state = LazyState::Own;
                    self.owned.push(t as u32);
                }
            }
        }
    }

    /// Energy and covered share of imported texel `t` that no splat landed on: its
    /// shared texel's composite, changed by the import.
    #[inline]
    fn imported_composite(&self, t: usize) -> (Rgb, f32) {
        let lazy = &self.lazy[t];
        let src = lazy.source as usize;
        if lazy.slides {
            // An empty texel with the rest slid in (no surface: nothing of composite's
            // but the rest's share, as there).
            let texel = &self.source.texels[src];
            let share = seen_share(texel.occlusion, lazy.slide_cover);
            return (texel.radiance + share * lazy.gain, texel.coverage + share * lazy.slide_cover);
        }
        let (energy, cover) = self.source.composite[src];
        (energy * lazy.gain, cover)
    }

    /// Makes the import map for the current frame and `shared`'s axis, under `key`, in
    /// the kept slot it replaces, and returns that slot.
    fn map_import(&mut self, layout: &Layout, shared: &SphereBuffer, key: [[u32; 3]; 2]) -> usize {
        let res = self.res as f32;
        let axis = shared.axis();
        let n = self.res * self.res;
        let slot = self.import_next;
        self.import_next = (slot + 1) % IMPORT_MAPS_KEPT;
        if slot == self.import_maps.len() {
            self.import_maps.push(ImportMap::default());
        }
        let mut map = std::mem::take(&mut self.import_maps[slot]);
        map.world.clear();
        map.source.clear();
        map.fraction.clear();
        map.reads_second_half = false;
        // With the receiver's normal the shared axis, the frames are the same and each
        // texel centre falls in the same texel of the first half (half a texel from any
        // border, far beyond rounding): no need to map it.
        let same_frame = key[0] == key[1];
        for (t, &d) in layout.direction.iter().enumerate() {
            let world = self.to_world(d);
            map.world.push(world);
            if same_frame {
                map.source.push(t as u32);
                continue;
            }
            let k = usize::from(world.dot(axis) < 0.0);
            map.reads_second_half |= k == 1;
            let uv = hemisphere_to_square(shared.halves[k].to_local(world)) * res;
            let (i, j) = ((uv.x as usize).min(self.res - 1), (uv.y as usize).min(self.res - 1));
            map.source.push((k * n + j * self.res + i) as u32);
            map.fraction.push([(uv.x - (i as f32 + 0.5)).clamp(-0.5, 0.5), (uv.y - (j as f32 + 0.5)).clamp(-0.5, 0.5)]);
        }
        map.key = Some(key);
        self.import_maps[slot] = map;
        slot
    }

    /// Texel `t`'s energy: the nearest surface's splats with their exact coverages, and
    /// what lies behind (the second surface, and beyond it the rest) through the share
    /// the nearest surface's enlarged coverage leaves open, unless the texel lies inside
    /// that surface's outline ([`Self::composite`]).
    #[inline]
    pub fn texel_energy(&self, t: usize) -> Rgb {
        self.composite(t).0
    }

    /// Texel `t`'s covered share, counted as its energy would be were every surface of
    /// radiance 1 (so that occlusion is the irradiance of a white world, as it must be).
    #[inline]
    pub fn texel_cover(&self, t: usize) -> f32 {
        self.composite(t).1
    }

    /// Energy and covered share of texel `t`, its three layers composited front to back.
    /// How a layer behind shares the texel with the open part of the layers in front
    /// depends on what it is:
    /// - a second surface turned away (black, opaque: the far side of a solid or of a
    ///   thin wall) lies behind the near side, nested in its outline: it first overlaps
    ///   the front's coverage and hides only what it covers beyond it. Where the front
    ///   has gaps inside its outline, the far side fills them (what lies beyond a box or
    ///   a wall does not show through); at a silhouette it hides nothing more (a box's
    ///   sides, seen from above inside its top's outline, must not darken the floor
    ///   around it: they did by 12–23 % of the silhouette texels). But only a far side
    ///   beyond the front's plane can be behind the front: one on the receiver's side of
    ///   it ([`in_front_of`]) lies beside it, as a thin wall's back does beside the side
    ///   wall or the floor it meets (nested, the two left a third of such corner texels
    ///   open to the lit room beyond the wall);
    /// - anything else takes what it covers of the open part first: side by side with
    ///   what is in front, as where a floor meets the wall in front of it.
    ///
    /// The rest then fits in what is still open if it can ([`seen_share`]), and the hidden
    /// rest in what the rest leaves. But a texel inside its nearest surface's outline
    /// ([`Self::interior_fill`]) shows that surface
    /// alone: its open share is a gap between the surface's splats, filled as far as the
    /// neighbourhood's coverage falls short, and nothing behind shows through it.
    #[inline]
    fn composite(&self, t: usize) -> (Rgb, f32) {
        let texel = &self.texels[t];
        let (s1, c1) = (texel.radiance, texel.coverage);
        let o1 = texel.occlusion.min(1.0);
        if texel.occlusion < 1.0
            && (texel.behind_cover > 0.0 || texel.hidden_cover > 0.0 || texel.occlusion2 > 0.0)
            && let Some(fill) = self.interior_fill(t)
        {
            // Inside the surface's outline: the surface alone, its mean radiance over
            // what it covers and the part of the gap it fills; nothing behind shows.
            let covered = c1 + (1.0 - c1).max(0.0) * fill;
            return ((s1 / c1) * covered, covered);
        }
        let (er, cr) = (texel.behind, texel.behind_cover);
        let (eh, ch) = (texel.hidden, texel.hidden_cover);
        if texel.occlusion2 == 0.0 {
            let share = seen_share(o1, cr);
            let share_h = seen_share(o1 + share * cr, ch);
            return (s1 + share * er + share_h * eh, c1 + share * cr + share_h * ch);
        }
        let (s2, c2, o2) = (texel.radiance2, texel.coverage2, texel.occlusion2.min(1.0));
        // The share of the texel the second layer covers that the front left open.
        let seen2 = if self.second_is_nested(t) { (o2 - o1).clamp(0.0, 1.0 - o1) } else { o2.min(1.0 - o1) };
        let frac2 = seen2 / o2;
        let share = seen_share(o1 + seen2, cr);
        let share_h = seen_share(o1 + seen2 + share * cr, ch);
        (s1 + frac2 * s2 + share * er + share_h * eh, c1 + frac2 * c2 + share * cr + share_h * ch)
    }

    /// Whether texel `t`'s second layer is a far side nested in its front's outline
    /// ([`Self::composite`]): turned away and black, and not on the receiver's side of
    /// the front's plane. False without a second layer.
    #[inline]
    pub fn second_is_nested(&self, t: usize) -> bool {
        self.texels[t].occlusion2 > 0.0
            && is_far_side(&self.front2[t], self.texels[t].radiance2)
            && !in_front_of(&self.front2[t], &self.front[t])
    }

    /// How much of texel `t`'s gap its nearest surface fills, if `t` lies inside that
    /// surface's outline rather than on it: the surface covers a fair share of the texel
    /// itself ([`INTERIOR_OWN_OCCLUSION`]) and continues, by the same-surface test, into
    /// each of its four neighbours, covering part of each ([`INTERIOR_NEIGHBOUR_COVERAGE`]).
    /// Then what it leaves open of the texel is a gap between its splats, not what lies
    /// beside its edge, and [`Self::composite`] closes it. The gap is filled by the share
    /// the five texels' coverages fall short of five in all, over all their gaps: splats
    /// are binned whole, so a neighbour can hold more than its texel of the surface's
    /// light, and what it holds beyond must not be counted twice. None on the map's
    /// border, where a neighbour is missing.
    #[inline]
    fn interior_fill(&self, t: usize) -> Option<f32> {
        let r = self.res;
        let (i, j) = (t % r, t / r);
        let c1 = self.texels[t].coverage;
        if c1 <= 0.0
            || self.texels[t].occlusion < INTERIOR_OWN_OCCLUSION
            || i == 0
            || j == 0
            || i + 1 == r
            || j + 1 == r
        {
            return None;
        }
        let front = &self.front[t];
        let (mut total, mut gaps) = (c1, (1.0 - c1).max(0.0));
        for n in [t - 1, t + 1, t - r, t + r] {
            let c = self.texels[n].coverage;
            if c < INTERIOR_NEIGHBOUR_COVERAGE || !same_surface(front, &self.front[n]) {
                return None;
            }
            total += c;
            gaps += (1.0 - c).max(0.0);
        }
        Some(if gaps > 0.0 { ((5.0 - total) / gaps).clamp(0.0, 1.0) } else { 0.0 })
    }

    /// Whether splat surface `s` lies beyond the plane of texel `t`'s second surface,
    /// on the side away from the receiver (which sits at the origin of the splat
    /// points), by more than both tolerances: hidden by it as far as it covers the
    /// texel. A far side (a sheet seen from behind) counts: it is as opaque as a near
    /// side. Only while the second surface's first splat, if a disk, subtends less than
    /// a texel (π·r² / d² < 2π/R²): a nearer disk is in the near field, where its own
    /// outline, not its plane, says what it hides (a disk at a convex edge pokes past
    /// it, and its plane would hide everything beyond; Sponza's audit at R 32 lost 1 %
    /// of its light that way). A cluster keeps its plane whatever its tolerance: it is
    /// splatted only where it is small, and flat where its plane matters (a corner's
    /// cluster, of wide spread and so wide tolerance, had let the lit side of a thin
    /// wall through onto the dark side's floor, which continues under the wall). And not
    /// when the receiver lies on that plane, where its side of it is rounding. Even a
    /// splat that the bend test would put on the second surface's smooth continuation
    /// goes behind: keeping those on the second layer made the Cornell box darker.
    #[inline]
    fn beyond_second(&self, t: usize, s: &SplatSurface) -> bool {
        self.texels[t].occlusion2 > 0.0 && self.beyond_plane(&self.front2[t], s)
    }

    /// Whether splat surface `s` lies beyond surface `f`'s plane, away from the receiver,
    /// by more than both tolerances, with `f` not in the near field
    /// ([`Self::beyond_second`]).
    #[inline]
    fn beyond_plane(&self, f: &SplatSurface, s: &SplatSurface) -> bool {
        let size_in_texels = f.disk_radius * self.res as f32;
        if 2.0 * f.point.length_squared() < size_in_texels * size_in_texels {
            return false;
        }
        let (receiver_side, splat_side) = plane_sides(f, s.point);
        receiver_side * splat_side < 0.0
            && receiver_side.abs() > f.tolerance
            && splat_side.abs() > f.tolerance + s.tolerance
    }

    /// The second surface over the rest, as energy and covered share (for folding it
    /// into the rest when a nearer surface arrives).
    #[inline]
    fn second_over_rest(&self, t: usize) -> (Rgb, f32) {
        let share = seen_share(self.texels[t].occlusion2, self.texels[t].behind_cover);
        (
            self.texels[t].radiance2 + share * self.texels[t].behind,
            self.texels[t].coverage2 + share * self.texels[t].behind_cover,
        )
    }

    /// Adds a splat covering texel `t` by `a` (exact footprint) and `o` (enlarged one), at
    /// distance `z` on surface `surface`.
    #[inline]
    fn write(&mut self, t: usize, a: f32, o: f32, l: Rgb, z: f32, surface: &SplatSurface) {
        if o <= 0.0 {
            return;
        }
        if self.importing {
            self.own(t);
        }
        if self.texels[t].occlusion == 0.0 {
            self.set_front(t, a, o, l, z, surface);
            return;
        }
        if (z >= self.texels[t].depth
            || self.beyond_plane(&self.front[t], surface)
            || same_surface(&self.front[t], surface))
            && self.beyond_second(t, surface)
        {
            // Behind the second surface's plane: the nearest surface's plane continuing
            // behind a thin wall, or the floor behind a box, is not that surface seen
            // again; it lies behind both, seen through what they leave open. Behind a far
            // side's plane (a wall's back), also behind what meets the wall in front of
            // that plane: the hidden rest.
            if is_far_side(&self.front2[t], self.texels[t].radiance2) {
                self.add_hidden(t, a, l, surface);
            } else {
                self.add_behind(t, a, l, surface);
            }
            return;
        }
        if same_surface(&self.front[t], surface) {
            self.texels[t].radiance += a * l;
            self.texels[t].coverage += a;
            self.texels[t].occlusion += o;
            self.texels[t].depth = self.texels[t].depth.min(z);
            self.front_depth_sum[t] += a * z;
            return;
        }
        // Nearer by the planes where they decide (module doc), else by the distances; a
        // front so placed may be farther than the layer it displaces: the depths are the
        // layers' splat distances, not their order.
        let front = self.front[t];
        let nearer = if self.beyond_plane(&front, surface) {
            false
        } else if self.beyond_plane(surface, &front) {
            true
        } else {
            z < self.texels[t].depth
        };
        if nearer {
            // A nearer surface: the old nearest becomes the second, and the old second,
            // with what it left open, joins the rest behind (or, beside both, stays in
            // the second layer).
            let old_far_side = is_far_side(&front, self.texels[t].radiance);
            let (ks, kc, ko) = self.take_second(t, surface, &front, old_far_side);
            let x = &mut self.texels[t];
            x.depth2 = x.depth;
            x.radiance2 = x.radiance + ks;
            x.coverage2 = x.coverage + kc;
            x.occlusion2 = x.occlusion + ko;
            self.front2[t] = front;
            self.set_front(t, a, o, l, z, surface);
            return;
        }
        // Behind the nearest surface: the second layer, depth-tested the same way, so
        // that a closed object's far side (black when turned away) hides what lies
        // beyond its near side's gaps.
        if self.texels[t].occlusion2 == 0.0 {
            self.set_second(t, a, o, l, z, surface);
        } else if same_surface(&self.front2[t], surface) {
            // One surface on both sides of the plane of a front that is a far side: the
            // back of a thin wall seen first, standing on the side wall or floor that
            // continues beyond it. The part beyond that plane lies behind the wall, in
            // the hidden rest, not beside it in the second layer, where it showed
            // through the back's gaps (module doc). Only behind a far side: behind any
            // front, Sponza's receivers spread (audit 90th percentile 1.058 → 1.083)
            // and its error rose 0.08 points.
            let sides = match is_far_side(&front, self.texels[t].radiance) {
                true => (self.beyond_plane(&front, surface), self.beyond_plane(&front, &self.front2[t])),
                false => (false, false),
            };
            match sides {
                (true, false) => self.add_hidden(t, a, l, surface),
                (false, true) => {
                    self.hide_second(t);
                    self.set_second(t, a, o, l, z, surface);
                }
                _ => self.join_second(t, a, o, l, z),
            }
        } else if z < self.texels[t].depth2 {
            let (ks, kc, ko) = self.take_second(t, &front, surface, is_far_side(surface, l));
            self.set_second(t, a, o, l, z, surface);
            let x = &mut self.texels[t];
            (x.radiance2, x.coverage2, x.occlusion2) = (x.radiance2 + ks, x.coverage2 + kc, x.occlusion2 + ko);
        } else if beside(surface, &front, &self.front2[t])
            && is_far_side(surface, l) == is_far_side(&self.front2[t], self.texels[t].radiance2)
        {
            // Farther than both, yet neither can hide it: it lies beside them (a third
            // face meeting them at a corner), and shares the second layer. Only a far
            // side with a far side, and a near one with a near one: the layer's first
            // surface says which it is, nested in the front's outline or not, and
            // whether it goes or joins the rest when a nearer one displaces it.
            self.join_second(t, a, o, l, z);
        } else {
            // Beyond both: seen through what they leave open, in the end.
            self.add_behind(t, a, l, surface);
        }
    }

    /// Adds a splat at distance `z` to texel `t`'s second layer, with its exact and
    /// enlarged coverages `a` and `o`.
    #[inline]
    fn join_second(&mut self, t: usize, a: f32, o: f32, l: Rgb, z: f32) {
        let x = &mut self.texels[t];
        x.radiance2 += a * l;
        x.coverage2 += a;
        x.occlusion2 += o;
        x.depth2 = x.depth2.min(z);
    }

    /// Adds a splat to texel `t`'s rest, behind both layers, with its exact coverage `a`
    /// (so that a surface behind adds up to its energy). But not a far side (turned
    /// away, black): it lies inside its solid's outline, behind the near side, so it
    /// hides nothing there that the near side does not; counted in the rest, it took the
    /// floor's share around every box in Sponza (the atrium's indirect light came out
    /// 3.3 % darker, 0.8 points more error).
    #[inline]
    fn add_behind(&mut self, t: usize, a: f32, l: Rgb, surface: &SplatSurface) {
        if !is_far_side(surface, l) {
            self.texels[t].behind += a * l;
            self.texels[t].behind_cover += a;
        }
    }

    /// Adds a splat beyond the plane of texel `t`'s second surface, a far side, to the
    /// hidden rest, which shows only through what the rest in front of that plane leaves
    /// open (module doc); a far side itself goes, as in [`Self::add_behind`].
    #[inline]
    fn add_hidden(&mut self, t: usize, a: f32, l: Rgb, surface: &SplatSurface) {
        if !is_far_side(surface, l) {
            self.texels[t].hidden += a * l;
            self.texels[t].hidden_cover += a;
        }
    }

    /// Empties texel `t`'s second layer for a new second surface `incoming` (a far side
    /// if `incoming_far_side`), with `front` the texel's nearest surface after the
    /// change: the old second goes to the rest ([`Self::demote_second`]), unless it lies
    /// beside both `front` and `incoming` ([`beside`]) and is a far side as `incoming`
    /// is or is not; then its radiance, coverage and enlarged coverage are returned, to
    /// stay in the second layer with the incoming surface. Zero otherwise. (An empty
    /// layer's surface is stale, never read: `occlusion2` says whether there is one.)
    #[inline]
    fn take_second(
        &mut self,
        t: usize,
        front: &SplatSurface,
        incoming: &SplatSurface,
        incoming_far_side: bool,
    ) -> (Rgb, f32, f32) {
        let x = &self.texels[t];
        if x.occlusion2 > 0.0
            && is_far_side(&self.front2[t], x.radiance2) == incoming_far_side
            && beside(&self.front2[t], front, incoming)
        {
            return (x.radiance2, x.coverage2, x.occlusion2);
        }
        if incoming_far_side
            && x.occlusion2 > 0.0
            && !is_far_side(&self.front2[t], x.radiance2)
            && self.beyond_plane(incoming, &self.front2[t])
        {
            // Displaced by a far side it lies beyond (the floor beyond a wall, splatted
            // before the wall's back came): hidden by it, as had the back come first.
            self.hide_second(t);
            return (Rgb::ZERO, 0.0, 0.0);
        }
        self.demote_second(t);
        (Rgb::ZERO, 0.0, 0.0)
    }

    /// Moves the second surface to the hidden rest (a far side goes, as in
    /// [`Self::add_hidden`]), leaving the second layer empty.
    #[inline]
    fn hide_second(&mut self, t: usize) {
        let x = &mut self.texels[t];
        if x.occlusion2 > 0.0 && !is_far_side(&self.front2[t], x.radiance2) {
            x.hidden += x.radiance2;
            x.hidden_cover += x.coverage2;
        }
        (x.radiance2, x.coverage2, x.occlusion2) = (Rgb::ZERO, 0.0, 0.0);
    }

    /// Folds the second surface, with what it leaves open of the rest, into the rest;
    /// a far side goes, as it would have arriving behind both layers.
    #[inline]
    fn demote_second(&mut self, t: usize) {
        if self.texels[t].occlusion2 > 0.0 && !is_far_side(&self.front2[t], self.texels[t].radiance2) {
            (self.texels[t].behind, self.texels[t].behind_cover) = self.second_over_rest(t);
        }
    }

    #[inline]
    fn set_front(&mut self, t: usize, a: f32, o: f32, l: Rgb, z: f32, surface: &SplatSurface) {
        let x = &mut self.texels[t];
        (x.depth, x.radiance, x.coverage, x.occlusion) = (z, a * l, a, o);
        self.front[t] = *surface;
        self.front_depth_sum[t] = a * z;
    }

    #[inline]
    fn set_second(&mut self, t: usize, a: f32, o: f32, l: Rgb, z: f32, surface: &SplatSurface) {
        self.texels[t].depth2 = z;
        self.texels[t].radiance2 = a * l;
        self.texels[t].coverage2 = a;
        self.texels[t].occlusion2 = o;
        self.front2[t] = *surface;
    }

    /// Splats an item seen in local direction `dir` (unit, z > 0) at distance `dist`,
    /// covering solid angle `solid_angle`, with radiance `l`, lying on `surface` (local
    /// frame). The footprint is a square of that solid angle in the equal-area map.
    #[allow(clippy::too_many_arguments)]
    pub fn splat_square(
        &mut self,
        layout: &Layout,
        dir: Vec3,
        dist: f32,
        solid_angle: f32,
        l: Rgb,
        surface: &SplatSurface,
    ) {
        let res = self.res as f32;
        let uv = hemisphere_to_square(dir) * res;
        // Texels the item covers: Ω / (2π/R²); as a square, side √ of that.
        let texels = solid_angle / layout.texel_solid_angle;
        // A splat smaller than a texel covers the ≤ 4 texels it overlaps by their overlap.
        let half = 0.5 * texels.sqrt();
        // Splats within a texel add their coverages as fractions, gaps and all, so only
        // the part of a splat beyond one texel is enlarged: the gaps between large squares
        // are texels that none of them covers.
        let grown = half + (SQUARE_INFLATION - 1.0) * (half - 0.5).max(0.0);
        // Near the horizon the map stretches angles radially, so a square of the right
        // area reaches past the rim more than the item does below the horizon: slide
        // it back inside instead of clipping away its energy.
        let limit = (0.5 * res - half).max(0.0);
        let uv = Vec2::splat(0.5 * res) + (uv - Vec2::splat(0.5 * res)).clamp(Vec2::splat(-limit), Vec2::splat(limit));
        let (lo, hi) = (uv - Vec2::splat(grown), uv + Vec2::splat(grown));
        let (x0, y0, x1, y1) = (lo.x.max(0.0), lo.y.max(0.0), hi.x.min(res), hi.y.min(res));
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let overlap = |a0: f32, a1: f32, k: usize| (a1.min((k + 1) as f32) - a0.max(k as f32)).max(0.0);
        // ⌈x⌉ for x ≥ 0 without a libm call.
        let ceil = |x: f32| {
            let t = x as usize;
            if (t as f32) < x { t + 1 } else { t }
        };
        let (i0, i1) = (x0 as usize, ceil(x1).min(self.res));
        let (j0, j1) = (y0 as usize, ceil(y1).min(self.res));
        for j in j0..j1 {
            let (oy, ay) = (overlap(y0, y1, j), overlap(uv.y - half, uv.y + half, j));
            for i in i0..i1 {
                let (ox, ax) = (overlap(x0, x1, i), overlap(uv.x - half, uv.x + half, i));
                self.write(j * self.res + i, ax * ay, ox * oy, l, dist, surface);
            }
        }
    }

    /// Rasterises a disk (world centre, unit normal, radius) exactly: each texel within
    /// the disk's angular radius is covered by the mean of its four subsample rays'
    /// coverages, each from its hit's distance to the disk's rim. Meant for disks spanning
    /// several texels (the rim ramp is one subsample wide); returns the texels tested.
    pub fn splat_disk_exact(&mut self, layout: &Layout, centre: Vec3, normal: Vec3, radius: f32, l: Rgb) -> usize {
        let rel = centre - self.origin;
        let dist = rel.length();
        let local_c = self.to_local(rel);
        let local_n = self.to_local(normal);
        // Bounding cone of the disk seen from the receiver.
        // Widened by two texel widths: a texel whose centre is outside may still be partly in.
        let widen = 2.0 * layout.texel_solid_angle.sqrt();
        let reach = radius * DISK_INFLATION;
        let cos_cone = if dist > reach { ((reach / dist).asin() + widen).min(PI).cos() } else { -1.0 };
        let axis = if dist > 0.0 { local_c / dist } else { Vec3::Z };
        let denom_sign = local_n.dot(local_c);
        let spacing = 0.5 * layout.texel_solid_angle.sqrt();
        let surface = SplatSurface { point: rel, normal, tolerance: 0.5 * radius, disk_radius: radius };
        let mut tested = 0;
        for t in 0..layout.direction.len() {
            let d = layout.direction[t];
            if d.dot(axis) < cos_cone {
                continue;
            }
            tested += 1;
            let (mut cover, mut occlude, mut nearest) = (0.0f32, 0.0f32, f32::INFINITY);
            for d in layout.sub_direction[t] {
                // Ray o + s·d against the plane (p − c)·n = 0.
                let dn = d.dot(local_n);
                if dn == 0.0 || (dn > 0.0) != (denom_sign > 0.0) {
                    continue;
                }
                let s = denom_sign / dn;
                if s <= 0.0 {
                    continue;
                }
                // Coverage of the subsample's own footprint (its angular spacing at depth
                // s, stretched by the incidence on the disk), from the hit's distance to
                // the rim: antialiased to well below a subsample.
                let rho = (s * d - local_c).length();
                let footprint = (s * spacing / dn.abs()).max(f32::MIN_POSITIVE);
                let c = ((radius - rho) / footprint + 0.5).clamp(0.0, 1.0);
                let o = ((reach - rho) / footprint + 0.5).clamp(0.0, 1.0);
                if o > 0.0 {
                    cover += c;
                    occlude += o;
                    nearest = nearest.min(s);
                }
            }
            if occlude > 0.0 {
                self.write(t, cover / 4.0, occlude / 4.0, l, nearest, &surface);
            }
        }
        tested
    }

    /// Irradiance and open fraction of the buffer. After an import, first takes the
    /// layers of the untouched texels that splatted texels' composites read (hence
    /// `&mut`).
    pub fn integrate(&mut self, layout: &Layout) -> Integral {
        let mut e = Rgb::ZERO;
        let mut covered = 0.0f32;
        self.settle(false);
        for t in 0..self.texels.len() {
            let w = layout.cos_weight[t];
            let (energy, cover) = if self.importing && self.lazy[t].state != LazyState::Own {
                self.imported_composite(t)
            } else {
                self.composite(t)
            };
            e += energy * w;
            covered += cover * w;
        }
        Integral { irradiance: e, ambient: (1.0 - covered / PI).clamp(0.0, 1.0) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The setting of the layering tests: an R 16 buffer and the centre direction of one
    /// texel off the axis, so that splats under a texel stay in it.
    fn one_texel() -> (Layout, Microbuffer, usize, Vec3) {
        let (l, mb) = (Layout::new(16), Microbuffer::new(16));
        let t = 5 * 16 + 7;
        let dir = l.direction[t];
        (l, mb, t, dir)
    }

    /// A splat surface of the layering tests: a disk of radius 0.02 on the plane through
    /// `point` across `normal`.
    fn plane(point: Vec3, normal: Vec3) -> SplatSurface {
        SplatSurface { point, normal, tolerance: 0.01, disk_radius: 0.02 }
    }

    /// Resets `mb` and splats `splats` (distance, share of a texel, light, surface) along
    /// `dir` in `order` (indices into `splats`): the layering tests' splat orders.
    fn splat_in_order(
        mb: &mut Microbuffer,
        l: &Layout,
        dir: Vec3,
        splats: &[(f32, f32, Rgb, SplatSurface)],
        order: &[usize],
    ) {
        mb.reset(Vec3::ZERO, Vec3::Z);
        for &k in order {
            let (d, share, light, surface) = &splats[k];
            mb.splat_square(l, dir, *d, share * l.texel_solid_angle, *light, surface);
        }
    }

    #[test]
    fn the_map_round_trips_and_stays_on_the_hemisphere() {
        for j in 0..40 {
            for i in 0..40 {
                let u = Vec2::new((i as f32 + 0.5) / 40.0, (j as f32 + 0.5) / 40.0);
                let d = square_to_hemisphere(u);
                assert!((d.length() - 1.0).abs() < 1e-5 && d.z >= 0.0);
                let back = hemisphere_to_square(d);
                assert!((back - u).length() < 1e-4, "{u} -> {d} -> {back}");
            }
        }
    }

    #[test]
    fn texels_have_equal_solid_angle_and_the_weights_sum_to_pi() {
        for res in [4usize, 16, 33] {
            let l = Layout::new(res);
            let sum: f32 = l.cos_weight.iter().sum();
            assert!((sum - PI).abs() < 1e-5, "res {res}: {sum}");
            assert!(l.cos_weight.iter().all(|&w| w > 0.0));
            assert!((l.texel_solid_angle * (res * res) as f32 - 2.0 * PI).abs() < 1e-5);
            // Equal area: counting uniform directions per texel gives equal counts.
        }
        // Monte Carlo check of equal area: uniform hemisphere directions land evenly.
        let res = 8;
        let mut counts = vec![0u32; res * res];
        let mut rng = crate::rng::Pcg32::new(3, 4);
        let n = 256_000;
        for _ in 0..n {
            let z = rng.next_f32();
            let phi = 2.0 * PI * rng.next_f32();
            let s = (1.0 - z * z).sqrt();
            let uv = hemisphere_to_square(Vec3::new(s * phi.cos(), s * phi.sin(), z));
            let (i, j) = (((uv.x * res as f32) as usize).min(res - 1), ((uv.y * res as f32) as usize).min(res - 1));
            counts[j * res + i] += 1;
        }
        let expected = n as f32 / (res * res) as f32;
        assert!(counts.iter().all(|&c| (c as f32 - expected).abs() < 0.05 * expected), "{counts:?}");
    }

    #[test]
    fn a_full_cover_integrates_to_pi_l_and_no_ambient() {
        let l = Layout::new(16);
        let mut mb = Microbuffer::new(16);
        mb.reset(Vec3::ZERO, Vec3::Z);
        // A huge disk just above the receiver covers the hemisphere.
        mb.splat_disk_exact(&l, Vec3::new(0.0, 0.0, 0.01), -Vec3::Z, 1e4, Rgb::ONE);
        let i = mb.integrate(&l);
        assert!((i.irradiance.x - PI).abs() < 1e-3 && i.ambient < 1e-6, "{i:?}");
    }

    #[test]
    fn exact_disk_irradiance_matches_the_closed_form() {
        // A disk of radius a at height h on the axis: E = πL·a²/(a² + h²).
        let l = Layout::new(64);
        let mut mb = Microbuffer::new(64);
        for (a, h) in [(1.0f32, 1.0f32), (0.5, 2.0), (3.0, 0.5)] {
            mb.reset(Vec3::ZERO, Vec3::Z);
            mb.splat_disk_exact(&l, Vec3::new(0.0, 0.0, h), -Vec3::Z, a, Rgb::ONE);
            let e = mb.integrate(&l).irradiance.x;
            let exact = PI * a * a / (a * a + h * h);
            // Rim antialiasing leaves about 1 % where the rim runs along the texel grid
            // (an axial disk's rim maps to a square aligned with it).
            assert!((e - exact).abs() < 0.015 * exact, "a {a} h {h}: {e} vs {exact}");
        }
    }

    /// Every texel of both halves covered, each with its own radiance and depth.
    fn fill_distinct(shared: &mut SphereBuffer) {
        for (k, half) in shared.halves.iter_mut().enumerate() {
            for (t, texel) in half.texels.iter_mut().enumerate() {
                texel.occlusion = 1.0;
                texel.coverage = 1.0;
                texel.radiance = Rgb::new(t as f32, k as f32, 1.0);
                texel.depth = 2.0 + t as f32;
                half.front_depth_sum[t] = texel.depth;
            }
        }
        let res = shared.halves[0].res;
        shared.finish(&Layout::new(res), true);
    }

    #[test]
    fn import_reuses_its_map_only_for_the_same_normal_bits() {
        let l = Layout::new(8);
        let mut shared = SphereBuffer::new(8);
        shared.reset(Vec3::new(0.1, 0.0, 0.0), Vec3::Z);
        // Something different in every shared texel, so any wrong mapping shows.
        fill_distinct(&mut shared);
        // Six different normal bits in all (−0.0 is not 0.0), more than the maps kept, and
        // then the first two again, whose maps have gone: remade, they must agree too.
        let normals = [
            Vec3::Z,
            Vec3::new(0.6, 0.0, 0.8),
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(-0.0, 0.0, 1.0),
            -Vec3::Z,
            Vec3::new(0.0, 0.6, 0.8),
            Vec3::new(0.8, 0.0, 0.6),
            Vec3::Z,
            Vec3::new(0.6, 0.0, 0.8),
        ];
        let origins = [Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::ONE, Vec3::NEG_Y].into_iter().cycle();
        let mut reused = Microbuffer::new(8);
        for (n, origin) in normals.iter().zip(origins) {
            let mut fresh = Microbuffer::new(8);
            fresh.import(&l, &shared, origin, *n);
            reused.import(&l, &shared, origin, *n);
            fresh.materialize_all();
            reused.materialize_all();
            assert_eq!(
                fresh.texels.iter().map(|x| x.radiance).collect::<Vec<_>>(),
                reused.texels.iter().map(|x| x.radiance).collect::<Vec<_>>(),
                "normal {n}"
            );
            assert_eq!(
                fresh.texels.iter().map(|x| x.depth).collect::<Vec<_>>(),
                reused.texels.iter().map(|x| x.depth).collect::<Vec<_>>(),
                "normal {n}"
            );
            assert!(reused.import_maps.len() <= IMPORT_MAPS_KEPT);
        }
    }

    /// A cut's far field for the lazy-import tests: patches at distances 3 to 6 in every
    /// direction around `centre` but near `axis`, some turned away (black far sides),
    /// and a wall across the axis at distance 4 of patches smaller than a texel (one
    /// surface covering its texels partly, whose composites fill their gaps).
    fn far_field_with_a_wall(l: &Layout, centre: Vec3, axis: Vec3, both_halves: bool, seed: u64) -> SphereBuffer {
        let mut shared = SphereBuffer::new(l.res);
        shared.reset(centre, axis);
        let mut rng = crate::rng::Pcg32::new(seed, 3);
        let splat = |shared: &mut SphereBuffer, v: Vec3, normal: Vec3, omega: f32, light: Rgb| {
            let surface = SplatSurface { point: v, normal, tolerance: 0.05, disk_radius: 0.0 };
            let half = shared.half_for(v);
            let local = half.to_local(v) / v.length();
            half.splat_square(l, local, v.length(), omega, light, &surface);
        };
        for k in 0..600 {
            let (z, phi): (f32, f32) = (2.0 * rng.next_f32() - 1.0, std::f32::consts::TAU * rng.next_f32());
            let u = rng.next_f32();
            let dir =
                Vec3::new((1.0 - z * z).max(0.0).sqrt() * phi.cos(), (1.0 - z * z).max(0.0).sqrt() * phi.sin(), z);
            if dir.dot(axis) > 0.6 {
                continue; // where the wall is alone
            }
            let light = if k % 5 == 0 { Rgb::ZERO } else { Rgb::new(u, 1.0 - u, 0.5) };
            splat(&mut shared, dir * (3.0 + 3.0 * u), if k % 5 == 0 { dir } else { -dir }, 0.01 + 0.02 * u, light);
        }
        let (t, b) = orthonormal_basis(axis);
        for _ in 0..4000 {
            let (u, w) = (12.0 * rng.next_f32() - 6.0, 12.0 * rng.next_f32() - 6.0);
            let v = axis * 4.0 + t * u + b * w;
            splat(
                &mut shared,
                v,
                -axis,
                0.06 * l.texel_solid_angle * 16.0 / v.length_squared(),
                Rgb::new(0.2, 0.4, 0.9),
            );
        }
        shared.finish(l, both_halves);
        shared
    }

    #[test]
    fn a_lazy_import_integrates_as_the_eager_one_did() {
        // Receivers around the centres of two cuts (one finished with both halves, one
        // flat, read by a receiver turned 17°, so at its horizon from the second
        // half), taken in turn by one buffer, each with near splats of its own and
        // splats beyond the wall: taking only the splatted texels' layers (and their
        // neighbours') must integrate as taking every texel's did, up to rounding. (With
        // nothing behind the wall in the far field itself: there the two differ by
        // design, `Microbuffer::import`.)
        let l = Layout::new(16);
        let axis = Vec3::new(0.0, 0.6, 0.8);
        let (c1, c2) = (Vec3::new(0.3, -0.1, 0.2), Vec3::new(-0.2, 0.1, 0.0));
        let cuts = [far_field_with_a_wall(&l, c1, axis, true, 7), far_field_with_a_wall(&l, c2, axis, false, 8)];
        let (t, b) = orthonormal_basis(axis);
        let own_splats = |mb: &mut Microbuffer| {
            for k in 0..3 {
                let v = Vec3::new(0.2 * k as f32 - 0.2, 0.1, 0.3) + axis * 0.2;
                let surface = SplatSurface { point: v, normal: -v.normalize(), tolerance: 0.01, disk_radius: 0.05 };
                let local = mb.to_local(v) / v.length();
                mb.splat_square(&l, local, v.length(), 0.05, Rgb::splat(0.7), &surface);
            }
            // Beyond the wall, behind what the import holds there (a frontier node far
            // for this receiver): these texels' composites read their imported
            // neighbours' layers.
            for k in 0..64 {
                let v = (axis + t * (0.15 * (k % 8) as f32 - 0.5) + b * (0.15 * (k / 8) as f32 - 0.5)) * 9.0;
                let surface = SplatSurface { point: v, normal: -axis, tolerance: 0.05, disk_radius: 0.0 };
                let local = mb.to_local(v) / v.length();
                mb.splat_square(&l, local, v.length(), 0.01, Rgb::splat(0.3), &surface);
            }
        };
        let tilted = |x: f32, y: f32| (axis + t * x + b * y).normalize();
        // The lazy buffer goes from receiver to receiver and cut to cut, as a worker's
        // does; the eager one is new for each, as is its copy of the cut.
        let mut lazy = Microbuffer::new(16);
        let (mut owned, mut filled, mut flat_second_half) = (0, 0, false);
        for (cut, offset, normal) in [
            (0, Vec3::ZERO, axis),
            (1, Vec3::new(0.02, 0.01, 0.0), tilted(0.3, 0.0)),
            (0, Vec3::new(0.05, 0.0, -0.03), axis),
            (1, Vec3::new(-0.03, 0.0, 0.02), axis),
            (0, Vec3::new(-0.04, 0.03, 0.0), tilted(0.2, -0.1)),
            (1, Vec3::ZERO, tilted(-0.01, 0.02)),
            (0, Vec3::new(0.0, -0.05, 0.05), tilted(-0.3, 0.1)),
        ] {
            let (shared, centre) = (&cuts[cut], [c1, c2][cut]);
            lazy.import(&l, shared, centre + offset, normal);
            flat_second_half |= cut == 1 && lazy.source.copied[1];
            own_splats(&mut lazy);
            owned += lazy.owned.len();
            let got = lazy.integrate(&l);
            // Splatted texels inside the wall's outline, whose composite reads the
            // neighbours (which the import alone never takes).
            filled += lazy.owned.iter().filter(|&&t| lazy.interior_fill(t as usize).is_some()).count();
            let mut eager = Microbuffer::new(16);
            eager.import(&l, shared, centre + offset, normal);
            eager.own_all();
            own_splats(&mut eager);
            let want = eager.integrate(&l);
            let tolerance = 1e-5 * want.irradiance.max_element();
            assert!(
                (got.irradiance - want.irradiance).abs().max_element() <= tolerance
                    && (got.ambient - want.ambient).abs() <= 1e-5,
                "cut {cut}, offset {offset}, normal {normal}: lazy {got:?}, eager {want:?}"
            );
        }
        assert!(owned > 0 && filled > 0, "{owned} texels splatted, {filled} of them filled inside the wall");
        assert!(flat_second_half, "the flat cut's second half was never read");
    }

    #[test]
    fn a_receiver_facing_the_shared_axis_imports_it_texel_for_texel() {
        // Any tilt: the first half's frame is the receiver's own, so nothing is resampled
        // (a fixed world frame would lose some texels and double others).
        let l = Layout::new(16);
        let mut shared = SphereBuffer::new(16);
        let axis = Vec3::new(0.6, 0.0, 0.8);
        let centre = Vec3::new(0.3, -0.2, 0.1);
        shared.reset(centre, axis);
        fill_distinct(&mut shared);
        let mut mb = Microbuffer::new(16);
        mb.import(&l, &shared, centre, axis);
        mb.materialize_all();
        for t in 0..256 {
            assert_eq!(mb.texels[t].radiance, shared.halves[0].texels[t].radiance, "texel {t}");
        }
        assert!((mb.integrate(&l).irradiance.z - shared.halves[0].integrate(&l).irradiance.z).abs() < 1e-4);
    }

    #[test]
    fn the_parallax_of_a_steep_gradient_averages_out_over_offsets_either_side() {
        // A dim, fully covered far field with bright texels here and there: their dim
        // neighbours' first-order change is many times their light, clipped either way.
        // Receivers at c ± δ must still see, on average, what c sees (the members of a
        // cluster lie around its centre): clipped overshoots have to cancel. With the
        // gain held within 1/8 to 8 instead, the pair's mean came out brighter: +7 for
        // one member against −7/8 for the other.
        let l = Layout::new(16);
        let mut shared = SphereBuffer::new(16);
        let (centre, axis) = (Vec3::new(0.2, 0.1, -0.3), Vec3::Z);
        shared.reset(centre, axis);
        let half = &mut shared.halves[0];
        half.front_depth_sum.fill(1.0);
        for (t, texel) in half.texels.iter_mut().enumerate() {
            texel.occlusion = 1.0;
            texel.coverage = 1.0;
            texel.depth = 1.0;
            texel.radiance = Rgb::splat(if t % 37 == 5 { 1.0 } else { 0.01 });
        }
        shared.finish(&l, false);
        let seen = |offset: Vec3| {
            let mut mb = Microbuffer::new(16);
            mb.import(&l, &shared, centre + offset, axis);
            mb.materialize_all();
            (mb.texels.iter().map(|x| x.radiance.x).collect::<Vec<f32>>(), mb.integrate(&l).irradiance.x)
        };
        let (at_centre, irradiance) = seen(Vec3::ZERO);
        // 0.1 and 0.3 at depth 1: shifts of about 0.6 and 2 texels.
        for offset in [Vec3::new(0.1, 0.0, 0.0), Vec3::new(0.0, -0.3, 0.0), Vec3::new(0.2, 0.2, 0.0)] {
            let ((plus, e_plus), (minus, e_minus)) = (seen(offset), seen(-offset));
            assert!(plus.iter().zip(&at_centre).any(|(a, b)| (a - b).abs() > 0.5 * b), "offset {offset}: no parallax");
            // The overshoots are clipped, at both bounds, and no light turns black (or
            // negative: unclamped, the pair would still average out).
            let held_at = |bound: f32| plus.iter().zip(&at_centre).any(|(a, b)| (a / b - bound).abs() < 1e-5);
            assert!(held_at(PARALLAX_GAIN_MIN) && held_at(2.0 - PARALLAX_GAIN_MIN), "offset {offset}: not clipped");
            assert!(plus.iter().chain(&minus).all(|&a| a > 0.0), "offset {offset}: a texel turned black");
            for t in 0..256 {
                let mean = 0.5 * (plus[t] + minus[t]);
                assert!((mean - at_centre[t]).abs() <= 1e-5 * at_centre[t].max(1e-2), "offset {offset}, texel {t}");
            }
            let mean = 0.5 * (e_plus + e_minus);
            assert!((mean - irradiance).abs() < 1e-5 * irradiance, "offset {offset}: {mean} against {irradiance}");
        }
    }

    #[test]
    fn a_far_side_hides_what_its_near_sides_gaps_show_and_silhouettes_keep_both() {
        let (l, mut mb, t, dir) = one_texel();
        let facing = |d: f32| plane(dir * d, -dir);
        let away = |d: f32| plane(dir * d, dir);
        let sub = |share: f32| share * l.texel_solid_angle;
        // A dark near face with a 20 % gap, the box's far side (turned away, black) behind
        // it, and a lit wall beyond: the far side fills the gap.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.8), Rgb::ZERO, &facing(1.0));
        mb.splat_square(&l, dir, 1.5, sub(1.0), Rgb::ZERO, &away(1.5));
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &facing(3.0));
        assert!(mb.texel_energy(t).x < 1e-4, "light through a closed box: {}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 1.0).abs() < 1e-4);
        // One layer would have let it through: without the far side, 20 % shows.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.8), Rgb::ZERO, &facing(1.0));
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &facing(3.0));
        assert!((mb.texel_energy(t).x - 0.2).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A silhouette: a black top over 60 % of the texel, its far side (a sliver
        // inside the top's outline) behind, and the lit floor over the whole texel:
        // the open 40 % shows the floor in full, whatever order the splats come in.
        let splats =
            [(1.0, 0.6, Rgb::ZERO, facing(1.0)), (1.2, 0.1, Rgb::ZERO, away(1.2)), (2.0, 1.0, Rgb::ONE, facing(2.0))];
        for order in [[0, 1, 2], [2, 1, 0], [1, 2, 0]] {
            splat_in_order(&mut mb, &l, dir, &splats, &order);
            assert!((mb.texel_energy(t).x - 0.4).abs() < 1e-4, "order {order:?}: {}", mb.texel_energy(t).x);
        }
        // Behind two layers (a black top over 60 %, a lit wall beside it over 20 %), the
        // top's far side (inside its outline) must not take a share of the rest from the
        // floor beyond: the open 20 % shows the floor, as without the far side.
        let splats = [
            (1.0, 0.6, Rgb::ZERO, facing(1.0)),
            (1.5, 0.2, Rgb::ONE, facing(1.5)),
            (1.8, 0.3, Rgb::ZERO, away(1.8)),
            (2.0, 1.0, Rgb::ONE, facing(2.0)),
        ];
        for order in [[0, 1, 2, 3], [2, 0, 1, 3], [2, 3, 1, 0], [3, 2, 1, 0]] {
            splat_in_order(&mut mb, &l, dir, &splats, &order);
            assert!((mb.texel_energy(t).x - 0.4).abs() < 1e-4, "order {order:?}: {}", mb.texel_energy(t).x);
        }
        // Side by side: a black wall over 30 % of the texel in front of a floor that
        // ends where the wall begins (70 %): the floor's light is all seen.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &facing(1.0));
        mb.splat_square(&l, dir, 2.0, sub(0.7), Rgb::ONE, &facing(2.0));
        assert!((mb.texel_energy(t).x - 0.7).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn surfaces_meeting_at_a_corner_lie_side_by_side_not_one_behind_another() {
        let (l, mut mb, t, dir) = one_texel();
        let (u, w) = orthonormal_basis(dir);
        let sub = |share: f32| share * l.texel_solid_angle;
        // A side wall along the view (plane u = −0.1, facing the receiver) over half the
        // texel, a thin wall's back (turned away, black) meeting it at the corner over the
        // other half, and the lit room beyond the wall: the two close the texel.
        let side_wall = plane(dir - 0.1 * u, u);
        let wall_back = plane(1.5 * dir, dir);
        let lit_room = plane(3.0 * dir - 0.3 * u, -dir);
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.5), Rgb::ZERO, &side_wall);
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &wall_back);
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &lit_room);
        assert!(mb.texel_energy(t).x < 1e-4, "light through the corner: {}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 1.0).abs() < 1e-4);
        // The same back beyond the side wall's plane is a far side inside its outline
        // (nested): the open half shows the room, as at a silhouette.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.5), Rgb::ZERO, &side_wall);
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &plane(1.5 * dir - 0.3 * u, dir));
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &lit_room);
        assert!((mb.texel_energy(t).x - 0.5).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // Three faces at a corner (side wall 40 %, floor 30 %, the wall they meet 30 %,
        // each on the receiver's side of the others' planes) and the lit room beyond:
        // the third is beside the two layers, not behind them, in whatever order the
        // splats come.
        let floor = plane(1.2 * dir - 0.1 * w, w);
        let wall = plane(1.5 * dir, -dir);
        let splats = [
            (1.0, 0.4, Rgb::ZERO, side_wall),
            (1.2, 0.3, Rgb::ZERO, floor),
            (1.5, 0.3, Rgb::ZERO, wall),
            (3.0, 1.0, Rgb::ONE, lit_room),
        ];
        for order in [[0, 1, 2, 3], [0, 2, 1, 3], [2, 0, 1, 3], [3, 0, 1, 2], [3, 2, 1, 0]] {
            splat_in_order(&mut mb, &l, dir, &splats, &order);
            assert!(mb.texel_energy(t).x < 1e-4, "order {order:?}: {}", mb.texel_energy(t).x);
            assert!((mb.texel_cover(t) - 1.0).abs() < 1e-4, "order {order:?}: {}", mb.texel_cover(t));
        }
        // A facing face beside the side wall and the wall's back (20 %; its centre off
        // the texel's axis, nearer than the back's plane) does not share the back's
        // layer: a far side goes when a nearer face (20 %) displaces it, and would have
        // taken the face with it (cover 0.6, not 0.2 + 0.4 + 0.2).
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.4), Rgb::ZERO, &side_wall);
        mb.splat_square(&l, dir, 1.5, sub(0.3), Rgb::ZERO, &wall_back);
        mb.splat_square(&l, dir, 1.8, sub(0.2), Rgb::ZERO, &plane(1.4 * dir + 0.5 * w, -dir));
        assert!((mb.texel_cover(t) - 0.9).abs() < 1e-4, "{}", mb.texel_cover(t));
        mb.splat_square(&l, dir, 0.5, sub(0.2), Rgb::ZERO, &plane(0.5 * dir, -dir));
        assert!((mb.texel_cover(t) - 0.8).abs() < 1e-4, "{}", mb.texel_cover(t));
    }

    #[test]
    fn a_surface_continuing_behind_what_stands_on_it_is_hidden_there() {
        let (l, mut mb, t, dir) = one_texel();
        // A floor seen edge-on along the texel (its plane holds the line of sight), and
        // a black wall standing on it 1.5 away, facing the receiver.
        let floor_normal = dir.cross(Vec3::X).normalize();
        let floor = |d: f32| plane(dir * d, floor_normal);
        let wall = plane(dir * 1.5, -dir);
        let sub = |share: f32| share * l.texel_solid_angle;
        // The dark near floor over 30 % of the texel, the wall over half, and the lit
        // floor beyond the wall over all of it: it shows only through the open 20 %,
        // in either order of the wall and the near floor. (Joined to the near floor as
        // the same surface, all of it showed: energy 1.)
        for near_first in [true, false] {
            mb.reset(Vec3::ZERO, Vec3::Z);
            if near_first {
                mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
            }
            mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &wall);
            if !near_first {
                mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
            }
            mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &floor(3.0));
            let e = mb.texel_energy(t).x;
            assert!((e - 0.2).abs() < 1e-4, "near floor first {near_first}: {e}");
        }
        // The floor in front of the wall is the nearest surface seen again: it adds.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &wall);
        mb.splat_square(&l, dir, 1.2, sub(0.4), Rgb::ONE, &floor(1.2));
        assert!((mb.texel_energy(t).x - 0.4).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A second surface in the near field (tolerance 0.01: a disk of radius 0.02,
        // which 0.05 away would span several texels): its plane is no stand-in for its
        // outline, and the floor beyond joins the near floor as before.
        let close = plane(dir * 0.05, -dir);
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 0.03, sub(0.3), Rgb::ZERO, &floor(0.03));
        mb.splat_square(&l, dir, 0.05, sub(0.5), Rgb::ZERO, &close);
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &floor(3.0));
        assert!((mb.texel_energy(t).x - 1.0).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A cluster keeps its plane whatever its tolerance (a corner's, 0.2, which as a
        // disk's would be one of radius 0.4 spanning several texels at 1.5): the floor
        // beyond it is hidden as beyond the wall.
        let corner = SplatSurface { tolerance: 0.2, disk_radius: 0.0, ..wall };
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &corner);
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &floor(3.0));
        assert!((mb.texel_energy(t).x - 0.2).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A splat nearer than the front is the new front, whatever plane it lies past
        // (its centre beyond the wall, its depth 0.5): all its light is seen.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &wall);
        let past = plane(dir * 2.0, -dir);
        mb.splat_square(&l, dir, 0.5, sub(1.0), Rgb::ONE, &past);
        assert!((mb.texel_energy(t).x - 1.0).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A receiver within tolerance of the second surface's plane (a sheet seen
        // edge-on, 0.005 off it): which side it is on is rounding, so the floor beyond
        // joins the near floor as before.
        let w = floor_normal.cross(dir).normalize();
        let sheet_normal = (1.5 * w - 0.3 * dir).normalize();
        let sheet = SplatSurface {
            point: 1.5 * dir + 0.3 * w - 0.005 * sheet_normal,
            normal: sheet_normal,
            tolerance: 0.01,
            disk_radius: 0.02,
        };
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, sub(0.3), Rgb::ZERO, &floor(1.0));
        mb.splat_square(&l, dir, 1.5, sub(0.5), Rgb::ZERO, &sheet);
        mb.splat_square(&l, dir, 3.0, sub(1.0), Rgb::ONE, &floor(3.0));
        assert!((mb.texel_energy(t).x - 1.0).abs() < 1e-4, "{}", mb.texel_energy(t).x);
    }

    #[test]
    fn what_continues_behind_a_walls_back_stays_behind_what_meets_the_wall() {
        let (l, mut mb, t, dir) = one_texel();
        let (u, _) = orthonormal_basis(dir);
        let sub = |share: f32| share * l.texel_solid_angle;
        // A thin wall's near sheet (black, facing the receiver) over half the texel and
        // its back just behind (turned away, black), meeting a side wall that runs along
        // the view: dark on the receiver's side of the wall, lit beyond its back.
        let near_sheet = plane(dir, -dir);
        let back = plane(1.05 * dir, dir);
        let dark_side = plane(0.98 * dir - 0.1 * u, u);
        let lit_side = plane(2.0 * dir - 0.1 * u, u);
        let splat_wall = |mb: &mut Microbuffer| {
            mb.reset(Vec3::ZERO, Vec3::Z);
            mb.splat_square(&l, dir, 1.0, sub(0.5), Rgb::ZERO, &near_sheet);
            mb.splat_square(&l, dir, 1.05, sub(0.5), Rgb::ZERO, &back);
        };
        // At the junction the dark side wall fills what the sheets leave open, and what
        // continues beyond the back's plane shows only through what it leaves (in one
        // rest with it, a quarter of the texel's light came through: 0.25).
        // In any order of the wall's sheets after what lies beyond (a factorized far
        // field comes first), the dark part coming last. And the wall seen back first
        // (its sheets facing each other, from the dark room): the back the nearest, the
        // dark side wall the second layer, and the lit part, on the side wall's plane
        // but beyond the back's, behind the back, whichever of the side wall's parts
        // comes first (the last four orders). Joined to the second layer as more of the
        // side wall, it showed through the back's open half (0.25 here): the bright
        // diagonals on the dark room's floor in `tests/extreme.rs`. (With the back last,
        // after both parts, they have joined the front as one surface: it still leaks.)
        let splats = [
            (1.0, 0.5, Rgb::ZERO, near_sheet),
            (1.05, 0.5, Rgb::ZERO, back),
            (1.1, 0.5, Rgb::ZERO, dark_side),
            (2.0, 0.5, Rgb::ONE, lit_side),
        ];
        let orders: [&[usize]; 9] = [
            &[0, 1, 2, 3],
            &[3, 0, 1, 2],
            &[3, 1, 0, 2],
            &[0, 3, 1, 2],
            &[2, 0, 1, 3],
            &[1, 2, 3],
            &[1, 3, 2],
            &[3, 1, 2],
            &[2, 1, 3],
        ];
        for order in orders {
            splat_in_order(&mut mb, &l, dir, &splats, order);
            let (e, c) = (mb.texel_energy(t).x, mb.texel_cover(t));
            assert!(e < 1e-4, "order {order:?}: light through the junction: {e}");
            assert!((c - 1.0).abs() < 1e-4, "order {order:?}: {c}");
        }
        // The near sheet splatted by an item whose centre lies off to the side (1.3 away,
        // so that the back's splat, 1.05, is nearer by distance and the sheet is the front
        // by the planes), and the lit part beyond at any distance of its centre: hidden,
        // whether that distance puts it beyond the front's (2.0), between the two layers'
        // (1.2) or before both (1.0). And with the dark side wall the front by distance
        // (1.1): the lit part, on its plane, is not more of it but beyond the back.
        let near_aside = plane(dir + 0.8 * u, -dir);
        for (dark_distance, lit_distance) in [(1.35, 2.0), (1.35, 1.2), (1.35, 1.0), (1.1, 1.0)] {
            mb.reset(Vec3::ZERO, Vec3::Z);
            mb.splat_square(&l, dir, 1.05, sub(0.5), Rgb::ZERO, &back);
            mb.splat_square(&l, dir, 1.3, sub(0.5), Rgb::ZERO, &near_aside);
            mb.splat_square(&l, dir, dark_distance, sub(0.5), Rgb::ZERO, &dark_side);
            mb.splat_square(&l, dir, lit_distance, sub(0.5), Rgb::ONE, &lit_side);
            let e = mb.texel_energy(t).x;
            assert!(e < 1e-4, "dark side at {dark_distance}, lit part at {lit_distance}: {e} through the junction");
        }
        // At the wall's free edge nothing is in front of the back's plane there: what
        // lies beyond shows through the open half.
        splat_wall(&mut mb);
        mb.splat_square(&l, dir, 2.0, sub(1.0), Rgb::ONE, &lit_side);
        assert!((mb.texel_energy(t).x - 0.5).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // Half of the open half filled: a quarter of what lies beyond shows.
        splat_wall(&mut mb);
        mb.splat_square(&l, dir, 1.1, sub(0.25), Rgb::ZERO, &dark_side);
        mb.splat_square(&l, dir, 2.0, sub(1.0), Rgb::ONE, &lit_side);
        assert!((mb.texel_energy(t).x - 0.25).abs() < 1e-4, "{}", mb.texel_energy(t).x);
    }

    #[test]
    fn a_surface_beyond_anothers_plane_lies_behind_it_whatever_its_centres_distance() {
        let (l, mut mb, t, dir) = one_texel();
        let (u, _) = orthonormal_basis(dir);
        let sub = |share: f32| share * l.texel_solid_angle;
        // A black wall across the line of sight at depth 0.5, splatted by a large item
        // whose centre lies off to the side (1.3 away), over 80 % of the texel; and a lit
        // item beyond the wall's plane, nearer by its centre (1.0): it shows only through
        // the open 20 %, in either order. (By the centres' distances alone it was in
        // front: all its light, 1.)
        let wall = SplatSurface { point: 0.5 * dir + 1.2 * u, normal: -dir, tolerance: 0.05, disk_radius: 0.0 };
        let beyond = SplatSurface { point: dir, normal: -dir, tolerance: 0.05, disk_radius: 0.0 };
        for wall_first in [true, false] {
            mb.reset(Vec3::ZERO, Vec3::Z);
            if wall_first {
                mb.splat_square(&l, dir, 1.3, sub(0.8), Rgb::ZERO, &wall);
            }
            mb.splat_square(&l, dir, 1.0, sub(1.0), Rgb::ONE, &beyond);
            if !wall_first {
                mb.splat_square(&l, dir, 1.3, sub(0.8), Rgb::ZERO, &wall);
            }
            let e = mb.texel_energy(t).x;
            assert!((e - 0.2).abs() < 1e-4, "wall first {wall_first}: {e}");
        }
        // Where neither lies clearly beyond the other's plane (the lit item within both
        // tolerances of the wall's), the nearer centre is in front, as before.
        let on_plane = SplatSurface { point: 0.5 * dir - 0.3 * u, normal: (u - dir).normalize(), ..beyond };
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.3, sub(0.8), Rgb::ZERO, &wall);
        mb.splat_square(&l, dir, 0.6, sub(1.0), Rgb::ONE, &on_plane);
        assert!((mb.texel_energy(t).x - 1.0).abs() < 1e-4, "{}", mb.texel_energy(t).x);
    }

    #[test]
    fn gaps_inside_a_surface_close_and_its_outline_stays_open() {
        let l = Layout::new(16);
        let mut mb = Microbuffer::new(16);
        let (ci, cj) = (7, 5);
        let centre = l.direction[cj * 16 + ci];
        // A wall of radiance 0.5 facing the receiver, 1 away along the centre texel's
        // direction, and a lit room (radiance 1) beyond it at 3.
        let on_plane = |dir: Vec3, d: f32| dir * (d / dir.dot(centre));
        let wall = |dir: Vec3| plane(on_plane(dir, 1.0), -centre);
        let room = |dir: Vec3| plane(on_plane(dir, 3.0), -centre);
        let sub = |share: f32| share * l.texel_solid_angle;
        // The wall over a 3×3 block of texels, each with a gap (its splats cover 80 % of
        // each texel, 40 % of the centre's), and the room over the texels and around them.
        let fill_with = |mb: &mut Microbuffer, centre_share: f32, east_away: bool, room_behind: bool| {
            mb.reset(Vec3::ZERO, Vec3::Z);
            for j in cj - 2..=cj + 2 {
                for i in ci - 2..=ci + 2 {
                    let dir = l.direction[j * 16 + i];
                    let in_block = i.abs_diff(ci) <= 1 && j.abs_diff(cj) <= 1;
                    let skip = east_away && (i, j) == (ci + 1, cj);
                    if in_block && !skip {
                        let share = if (i, j) == (ci, cj) { centre_share } else { 0.8 };
                        mb.splat_square(&l, dir, on_plane(dir, 1.0).length(), sub(share), Rgb::splat(0.5), &wall(dir));
                    }
                    if room_behind {
                        mb.splat_square(&l, dir, on_plane(dir, 3.0).length(), sub(1.0), Rgb::ONE, &room(dir));
                    }
                }
            }
        };
        let fill =
            |mb: &mut Microbuffer, centre_share: f32, east_away: bool| fill_with(mb, centre_share, east_away, true);
        let (t, east, north) = (cj * 16 + ci, cj * 16 + ci + 1, (cj + 1) * 16 + ci);
        // Inside the wall the gaps are the splats' spacing, not openings: the centre shows
        // the wall alone, at its radiance, and hides the room.
        fill(&mut mb, 0.4, false);
        assert!((mb.texel_energy(t).x - 0.5).abs() < 1e-4, "light through the wall: {}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 1.0).abs() < 1e-4);
        // On the wall's outline (the room beyond the east or north neighbour) the open
        // 20 % is the room's: 0.8 · 0.5 + 0.2 · 1.
        for edge in [east, north] {
            assert!((mb.texel_energy(edge).x - 0.6).abs() < 1e-4, "outline {edge}: {}", mb.texel_energy(edge).x);
        }
        // A neighbour holding more than its texel of the wall (its splats binned there
        // whole, 1.3 of a texel) has some of the centre's share: the centre fills only
        // the five texels' shortfall (0.4 + 3 · 0.8 + 1.3 of 5, 0.9 of their 1.2 open),
        // covering 0.4 + 0.6 · 0.75 at the wall's 0.5, and still hides the room.
        fill(&mut mb, 0.4, false);
        let east_dir = l.direction[east];
        mb.splat_square(&l, east_dir, on_plane(east_dir, 1.0).length(), sub(0.5), Rgb::splat(0.5), &wall(east_dir));
        assert!((mb.texel_energy(t).x - 0.425).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 0.85).abs() < 1e-4, "{}", mb.texel_cover(t));
        // A neighbour on another surface makes the centre an outline texel too.
        fill(&mut mb, 0.4, true);
        assert!((mb.texel_energy(t).x - 0.8).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // A wall that only grazes the centre (20 %, under the threshold) leaves it open.
        fill(&mut mb, 0.2, false);
        assert!((mb.texel_energy(t).x - 0.9).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        // With nothing behind the wall there is nothing to hide: the texel stays as its
        // splats leave it (energy 0.2, cover 0.4).
        fill_with(&mut mb, 0.4, false, false);
        assert!((mb.texel_energy(t).x - 0.2).abs() < 1e-4, "{}", mb.texel_energy(t).x);
        assert!((mb.texel_cover(t) - 0.4).abs() < 1e-4, "{}", mb.texel_cover(t));
    }

    #[test]
    fn squares_carry_their_solid_angle_and_the_nearest_wins() {
        let l = Layout::new(16);
        let mut mb = Microbuffer::new(16);
        mb.reset(Vec3::ZERO, Vec3::Z);
        let dir = Vec3::new(0.1, 0.2, 1.0).normalize();
        // A splat within a texel: coverage and occlusion are its solid angle, in texels.
        let omega = 0.3 * l.texel_solid_angle;
        let on = |d: f32| plane(dir * d, -dir);
        mb.splat_square(&l, dir, 1.0, omega, Rgb::ONE, &on(1.0));
        let cov: f32 = mb.texels.iter().map(|x| x.coverage).sum();
        assert!((cov - 0.3).abs() < 1e-5, "{cov}");
        let occ: f32 = mb.texels.iter().map(|x| x.occlusion).sum();
        assert!((occ - 0.3).abs() < 1e-5, "{occ}");
        // A 3×3-texel splat occludes over its part beyond one texel enlarged: 2 + 2·1.5 = 4 wide.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, 9.0 * l.texel_solid_angle, Rgb::ONE, &on(1.0));
        let (cov, occ): (f32, f32) =
            (mb.texels.iter().map(|x| x.coverage).sum(), mb.texels.iter().map(|x| x.occlusion).sum());
        let wide = 1.0 + SQUARE_INFLATION * 2.0;
        assert!((cov - 9.0).abs() < 1e-4 && (occ - wide * wide).abs() < 1e-4, "{cov} {occ}");
        // A big near square hides a far one behind it; the far one fills no texel.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 5.0, 9.0 * l.texel_solid_angle, Rgb::new(0.0, 1.0, 0.0), &on(5.0));
        mb.splat_square(&l, dir, 1.0, 25.0 * l.texel_solid_angle, Rgb::new(1.0, 0.0, 0.0), &on(1.0));
        let green: f32 = mb.texels.iter().map(|x| x.radiance.y).sum();
        let red: f32 = mb.texels.iter().map(|x| x.radiance.x).sum();
        assert!(green < 1e-5 && (red - 25.0).abs() < 0.5, "green {green} red {red}");
        // Same-depth splats add their energy: two halves of a texel make one.
        mb.reset(Vec3::ZERO, Vec3::Z);
        mb.splat_square(&l, dir, 1.0, 0.5 * l.texel_solid_angle, Rgb::ONE, &on(1.0));
        mb.splat_square(&l, dir, 1.0, 0.5 * l.texel_solid_angle, Rgb::ONE, &on(1.0));
        assert!((mb.texels.iter().map(|x| x.coverage).sum::<f32>() - 1.0).abs() < 1e-5);
    }
}
