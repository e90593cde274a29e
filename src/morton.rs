//! Morton (Z-order) codes of 3D integer coordinates, 21 bits per axis in a `u64`.
//!
//! Sorting points by the Morton code of their grid cell puts spatial neighbours next to
//! each other in memory, and every aligned block of 2^k × 2^k × 2^k cells is one
//! contiguous range of codes (the codes shifted right by 3k are equal), which is what
//! the surfel tiler and the point hierarchy rely on.

/// Largest coordinate that fits: 2^21 − 1.
pub const MAX_COORD: u32 = (1 << 21) - 1;

/// Spreads the low 21 bits of `v` so that bit i lands on bit 3i.
#[inline]
pub fn spread_bits(v: u32) -> u64 {
    let mut x = u64::from(v & MAX_COORD);
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Inverse of [`spread_bits`]: gathers bits 0, 3, 6, … into a 21-bit integer.
#[inline]
pub fn compact_bits(code: u64) -> u32 {
    let mut x = code & 0x1249_2492_4924_9249;
    x = (x | (x >> 2)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x >> 4)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x >> 8)) & 0x001f_0000_ff00_00ff;
    x = (x | (x >> 16)) & 0x001f_0000_0000_ffff;
    x = (x | (x >> 32)) & 0x0000_0000_001f_ffff;
    x as u32
}

/// Morton code of `(x, y, z)`; each coordinate is masked to 21 bits.
#[inline]
pub fn encode(x: u32, y: u32, z: u32) -> u64 {
    spread_bits(x) | (spread_bits(y) << 1) | (spread_bits(z) << 2)
}

/// Inverse of [`encode`].
#[inline]
pub fn decode(code: u64) -> [u32; 3] {
    [compact_bits(code), compact_bits(code >> 1), compact_bits(code >> 2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_decode_round_trips_over_the_full_range() {
        let samples = [0, 1, 2, 3, 7, 8, 1023, 1024, 65535, 1 << 20, MAX_COORD];
        for &x in &samples {
            for &y in &samples {
                for &z in &samples {
                    assert_eq!(decode(encode(x, y, z)), [x, y, z]);
                }
            }
        }
    }

    #[test]
    fn interleaves_x_in_the_lowest_bit() {
        assert_eq!(encode(1, 0, 0), 0b001);
        assert_eq!(encode(0, 1, 0), 0b010);
        assert_eq!(encode(0, 0, 1), 0b100);
        assert_eq!(encode(2, 0, 0), 0b001_000);
        assert_eq!(encode(MAX_COORD, MAX_COORD, MAX_COORD), (1u64 << 63) - 1);
    }

    #[test]
    fn aligned_blocks_are_contiguous_code_ranges() {
        // Every cell of the 4x4x4 block starting at (8, 4, 12) shares code >> 6.
        let block = encode(8, 4, 12) >> 6;
        for x in 8..12 {
            for y in 4..8 {
                for z in 12..16 {
                    assert_eq!(encode(x, y, z) >> 6, block);
                }
            }
        }
        assert_ne!(encode(12, 4, 12) >> 6, block);
    }
}
