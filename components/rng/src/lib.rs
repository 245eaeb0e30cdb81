//! # parta-rng: the one seeded random generator of parta
//!
//! SplitMix64, carried here instead of depending on `rand`, whose streams change across
//! versions: a generated object, a trial's sampled points and a trained network's
//! initialisation are functions of their seeds on every machine and with every dependency
//! version, so the streams are part of parta's formats (an object seed in a report names the
//! same object next year).
//!
//! Two seedings, both kept bit for bit from the two generators this crate replaced:
//! [`SplitMix64::new`] starts the state at the seed (the model's: RANSAC, weight
//! initialisation, batches), [`SplitMix64::new_mixed`] at the seed XOR the golden ratio (the
//! world's: objects, camera views, trial points).

#![warn(missing_docs)]

const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64: fast, seedable, statistically good for sampling and initialisation (not
/// cryptographic).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose state starts at `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// A generator whose state starts at `seed ^ 0x9E37_79B9_7F4A_7C15` (the world's seeding:
    /// objects and views generated from a seed).
    pub fn new_mixed(seed: u64) -> Self {
        Self {
            state: seed ^ GOLDEN_GAMMA,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`, 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform integer in `0..n` by multiply-shift (`n > 0`; 0 for `n == 0`). The bias is
    /// negligible for the sizes used.
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal sample (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.next_f64().max(f64::MIN_POSITIVE);
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Uniform in `[0, 1)` as `f32`: 24 random mantissa bits, exactly representable, never 1.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[range[0], range[1])` (or `range[0]` when the range is empty).
    pub fn range(&mut self, range: [f32; 2]) -> f32 {
        range[0] + (range[1] - range[0]) * self.unit()
    }

    /// Uniform index in `0..n` by modulo (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        ((self.next_u64() >> 11) % n as u64) as usize
    }

    /// `true` with probability `p`.
    pub fn chance(&mut self, p: f32) -> bool {
        self.unit() < p
    }

    /// A uniformly chosen element of a non-empty slice.
    pub fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.index(items.len())]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The streams of both seedings, as the generators this crate replaced produced them
    /// (SplitMix64's reference constants): objects, views and weights from existing seeds stay
    /// what they were.
    #[test]
    fn both_seedings_keep_their_streams_bit_for_bit() {
        let mut model = SplitMix64::new(0xDEAD_BEEF);
        let got: Vec<u64> = (0..3).map(|_| model.next_u64()).collect();
        assert_eq!(
            got,
            [
                0x4adf_b90f_68c9_eb9b,
                0xde58_6a31_41a1_0922,
                0x021f_bc2f_8e1c_fc1d
            ]
        );
        let mut world = SplitMix64::new_mixed(0xDEAD_BEEF);
        let got: Vec<u64> = (0..3).map(|_| world.next_u64()).collect();
        assert_eq!(
            got,
            [
                0xe8cd_c1bb_dfed_5d41,
                0x5aa6_7ec0_24f7_a4d5,
                0x9b75_4745_e148_663a
            ]
        );
    }

    #[test]
    fn derived_samples_stay_in_their_ranges() {
        let mut r = SplitMix64::new(7);
        for _ in 0..10_000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            let f = r.next_f64();
            assert!((0.0..1.0).contains(&f));
            assert!((2.0..3.0).contains(&r.uniform(2.0, 3.0)));
            assert!((-1.0..1.0).contains(&r.range([-1.0, 1.0])));
            assert!(r.below(5) < 5 && r.index(5) < 5);
            assert!(r.normal().is_finite());
        }
        assert_eq!(r.below(0), 0);
        assert_eq!(r.range([4.0, 4.0]), 4.0);
        assert!(!r.chance(0.0) && r.chance(1.0));
        assert_eq!(r.pick(&[9]), 9);
    }

    #[test]
    fn the_two_reductions_are_those_of_their_origins() {
        // `below` multiplies and shifts (the model's), `index` takes a modulo (the world's);
        // both are on the stream's next value.
        let (mut a, mut b) = (SplitMix64::new(11), SplitMix64::new(11));
        let x = b.next_u64();
        assert_eq!(a.below(1000), ((x as u128 * 1000) >> 64) as usize);
        let (mut a, mut b) = (SplitMix64::new(11), SplitMix64::new(11));
        let x = b.next_u64();
        assert_eq!(a.index(1000), ((x >> 11) % 1000) as usize);
    }
}
