//! A stable LSD radix sort over a bit range of `u64` keys, reusing the caller's scratch buffer.

/// Bits per radix digit: 2048 buckets, three passes for a 33-bit key.
const DIGIT_BITS: u32 = 11;
const BUCKETS: usize = 1 << DIGIT_BITS;

/// Sorts `keys` by bits `lo..hi` (least significant first), stably: keys whose bits `lo..hi`
/// are equal keep their input order. `scratch` is resized to `keys.len()` (no allocation when
/// its capacity suffices) and holds garbage afterwards.
pub(crate) fn radix_sort_bits(keys: &mut Vec<u64>, scratch: &mut Vec<u64>, lo: u32, hi: u32) {
    debug_assert!(lo <= hi && hi <= 64);
    scratch.clear();
    scratch.resize(keys.len(), 0);
    let mut counts = [0usize; BUCKETS];
    let mut shift = lo;
    while shift < hi {
        let bits = (hi - shift).min(DIGIT_BITS);
        let mask = (1u64 << bits) - 1;
        counts.fill(0);
        for &key in keys.iter() {
            counts[((key >> shift) & mask) as usize] += 1;
        }
        // A digit every key shares changes nothing: skip the scatter.
        if !counts.contains(&keys.len()) {
            let mut offset = 0;
            for count in counts.iter_mut() {
                let n = *count;
                *count = offset;
                offset += n;
            }
            for &key in keys.iter() {
                let bucket = &mut counts[((key >> shift) & mask) as usize];
                scratch[*bucket] = key;
                *bucket += 1;
            }
            std::mem::swap(keys, scratch);
        }
        shift += bits;
    }
}

/// Interleaves the low 21 bits of `x`, `y`, `z` (x in the lowest bit): a Morton (Z-order)
/// key, so nearby cells get nearby keys and sorting by it keeps neighbours together.
pub(crate) fn morton3(x: u64, y: u64, z: u64) -> u64 {
    fn spread(v: u64) -> u64 {
        let mut v = v & 0x1f_ffff;
        v = (v | v << 32) & 0x001f_0000_0000_ffff;
        v = (v | v << 16) & 0x001f_0000_ff00_00ff;
        v = (v | v << 8) & 0x100f_00f0_0f00_f00f;
        v = (v | v << 4) & 0x10c3_0c30_c30c_30c3;
        v = (v | v << 2) & 0x1249_2492_4924_9249;
        v
    }
    spread(x) | spread(y) << 1 | spread(z) << 2
}

/// Bits needed to represent every value in `0..n` (at least 1).
pub(crate) fn bits_for(n: u64) -> u32 {
    (64 - n.saturating_sub(1).leading_zeros()).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn sorts_by_the_bit_range_stably(keys in proptest::collection::vec(any::<u64>(), 0..500), lo in 0u32..40, width in 0u32..24) {
            let hi = (lo + width).min(64);
            let field = |k: u64| if hi == lo { 0 } else { (k >> lo) & ((1u64 << (hi - lo)) - 1) };
            let mut expected = keys.clone();
            expected.sort_by_key(|&k| field(k)); // std's sort is stable
            let mut sorted = keys.clone();
            let mut scratch = Vec::new();
            radix_sort_bits(&mut sorted, &mut scratch, lo, hi);
            prop_assert_eq!(sorted, expected);
        }
    }

    #[test]
    fn morton_interleaves_bits() {
        assert_eq!(morton3(1, 0, 0), 1);
        assert_eq!(morton3(0, 1, 0), 2);
        assert_eq!(morton3(0, 0, 1), 4);
        assert_eq!(morton3(3, 0, 0), 0b1001);
        let slow = |x: u64, y: u64, z: u64| {
            (0..21).fold(0u64, |k, b| {
                k | ((x >> b) & 1) << (3 * b)
                    | ((y >> b) & 1) << (3 * b + 1)
                    | ((z >> b) & 1) << (3 * b + 2)
            })
        };
        for (x, y, z) in [
            (5, 9, 1000),
            (8191, 0, 77),
            (0x1f_ffff, 0x1f_ffff, 0x1f_ffff),
            (123, 4567, 89),
        ] {
            assert_eq!(morton3(x, y, z), slow(x, y, z));
        }
    }

    #[test]
    fn bits_for_counts() {
        assert_eq!(bits_for(0), 1);
        assert_eq!(bits_for(1), 1);
        assert_eq!(bits_for(2), 1);
        assert_eq!(bits_for(3), 2);
        assert_eq!(bits_for(1 << 20), 20);
        assert_eq!(bits_for((1 << 20) + 1), 21);
    }
}
