//! Parallel least-significant-digit radix sort by a `u64` key, stable, over only the key
//! bits in use (the Morton keys of a scene's grid rarely need more than 30).
//!
//! Used for the surfelizer's cell sort, where a comparison sort of tens of millions of
//! 32-byte records costs more than the rest of the stage. (For the point hierarchy's
//! 12-byte (key, index) pairs over 63 key bits, six passes lose to rayon's parallel
//! pdqsort: measured 0.10 s against 0.035 s for 1 M pairs on 2 cores.)
//! Records are moved whole (no index indirection), so each pass streams memory instead
//! of gathering at random. Each pass: per-chunk digit histograms in parallel, then every
//! chunk scatters into its own disjoint sub-slices of the output (split safely in
//! digit-major, chunk-minor order), in parallel.

use rayon::prelude::*;

/// Bits per pass: 2^11 buckets of counts fit in L1.
const DIGIT: u32 = 11;
const BUCKETS: usize = 1 << DIGIT;

/// Sorts `items` by `key` ascending; items with equal keys keep their order. The result
/// does not depend on the thread count.
pub fn sort_by_key<T, K>(items: &mut Vec<T>, key: K)
where
    T: Copy + Send + Sync + Default,
    K: Fn(&T) -> u64 + Sync,
{
    if items.len() < 4096 {
        items.sort_by_key(&key);
        return;
    }
    let max = items.par_iter().map(&key).max().unwrap_or(0);
    let bits = 64 - max.leading_zeros();
    // A fixed chunk count (not the thread count) keeps the work split reproducible.
    let chunk = items.len().div_ceil(64);
    let mut scratch = vec![T::default(); items.len()];
    let mut shift = 0;
    while shift < bits {
        let digit = |t: &T| ((key(t) >> shift) as usize) & (BUCKETS - 1);
        let counts: Vec<Vec<usize>> = items
            .par_chunks(chunk)
            .map(|c| {
                let mut h = vec![0usize; BUCKETS];
                c.iter().for_each(|t| h[digit(t)] += 1);
                h
            })
            .collect();
        // Output slices in digit-major, chunk-minor order: chunk c's items of digit d.
        let mut slices: Vec<Vec<&mut [T]>> = (0..counts.len()).map(|_| Vec::with_capacity(BUCKETS)).collect();
        let mut rest: &mut [T] = &mut scratch;
        for d in 0..BUCKETS {
            for (c, h) in counts.iter().enumerate() {
                let (head, tail) = std::mem::take(&mut rest).split_at_mut(h[d]);
                slices[c].push(head);
                rest = tail;
            }
        }
        items.par_chunks(chunk).zip(slices.par_iter_mut()).for_each(|(c, out)| {
            let mut cursor = vec![0usize; BUCKETS];
            for t in c {
                let d = digit(t);
                out[d][cursor[d]] = *t;
                cursor[d] += 1;
            }
        });
        std::mem::swap(items, &mut scratch);
        shift += DIGIT;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    #[test]
    fn matches_a_stable_comparison_sort() {
        let mut rng = Pcg32::new(1, 2);
        for (n, bits) in [(0usize, 1u32), (10, 5), (5000, 3), (50_000, 27), (20_000, 63), (70_000, 64)] {
            let mut v: Vec<(u64, u32)> = (0..n)
                .map(|i| {
                    let k = (u64::from(rng.next_u32()) << 32) | u64::from(rng.next_u32());
                    (if bits == 64 { k } else { k >> (64 - bits) }, i as u32)
                })
                .collect();
            let mut expected = v.clone();
            expected.sort_by_key(|p| p.0);
            sort_by_key(&mut v, |p| p.0);
            assert_eq!(v, expected, "n {n} bits {bits}");
        }
    }

    #[test]
    fn same_result_on_one_thread() {
        let mut rng = Pcg32::new(9, 9);
        let v: Vec<(u64, u32)> = (0..100_000).map(|i| (u64::from(rng.next_u32() % 1000), i)).collect();
        let mut a = v.clone();
        sort_by_key(&mut a, |p| p.0);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let mut b = v;
        pool.install(|| sort_by_key(&mut b, |p| p.0));
        assert_eq!(a, b);
    }
}
