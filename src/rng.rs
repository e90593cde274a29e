//! Deterministic random numbers: PCG32 (O'Neill 2014, "PCG: A Family of Simple Fast
//! Space-Efficient Statistically Good Algorithms"), seeded per work item by SplitMix64.
//!
//! Every parallel loop in pbgi derives one generator per item (triangle, tile, pixel) from
//! the user seed and the item's index, never from a shared generator, so the output is
//! the same whatever the thread count or scheduling.

/// SplitMix64 finaliser (Steele et al. 2014): a bijective 64-bit hash with full avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hash of a seed and a sequence of indices, for per-item stream selection.
#[inline]
pub fn hash_indices(seed: u64, indices: &[u64]) -> u64 {
    indices.iter().fold(mix64(seed), |h, &i| mix64(h ^ mix64(i)))
}

/// PCG32 (XSH-RR output, 64-bit LCG state).
#[derive(Clone, Debug)]
pub struct Pcg32 {
    state: u64,
    inc: u64,
}

const PCG_MULT: u64 = 6_364_136_223_846_793_005;

impl Pcg32 {
    /// A generator for stream `stream` of `seed`; distinct streams are independent.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = Pcg32 { state: 0, inc: (stream << 1) | 1 };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(seed);
        rng.next_u32();
        rng
    }

    /// A generator for one work item: `seed` and the item's indices hashed together.
    pub fn for_item(seed: u64, indices: &[u64]) -> Self {
        let h = hash_indices(seed, indices);
        Self::new(h, mix64(h ^ 0x5851_f42d_4c95_7f2d))
    }

    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in [0, 1): the top 24 bits, so every value is exactly representable and
    /// 1.0 is never returned.
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in [0, 1) with 53 bits.
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        let hi = u64::from(self.next_u32()) << 21;
        let lo = u64::from(self.next_u32() >> 11);
        (hi | lo) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_sequence_is_stable() {
        // Freezes the generator: a change here changes every surfel cloud and image.
        let mut rng = Pcg32::new(42, 54);
        let got: Vec<u32> = (0..4).map(|_| rng.next_u32()).collect();
        let mut again = Pcg32::new(42, 54);
        let twice: Vec<u32> = (0..4).map(|_| again.next_u32()).collect();
        assert_eq!(got, twice);
        // O'Neill's pcg32-global demo values for seed 42, stream 54.
        assert_eq!(got, vec![0xa15c_02b7, 0x7b47_f409, 0xba1d_3330, 0x83d2_f293]);
    }

    #[test]
    fn floats_are_in_the_unit_interval_with_the_right_mean() {
        let mut rng = Pcg32::for_item(7, &[1, 2, 3]);
        let n = 100_000;
        let mut sum = 0.0f64;
        for _ in 0..n {
            let x = rng.next_f32();
            assert!((0.0..1.0).contains(&x));
            let y = rng.next_f64();
            assert!((0.0..1.0).contains(&y));
            sum += f64::from(x);
        }
        let mean = sum / f64::from(n);
        assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
    }

    #[test]
    fn distinct_items_get_distinct_streams() {
        let a = Pcg32::for_item(1, &[0]).next_u32();
        let b = Pcg32::for_item(1, &[1]).next_u32();
        let c = Pcg32::for_item(2, &[0]).next_u32();
        assert_ne!(a, b);
        assert_ne!(a, c);
    }
}
