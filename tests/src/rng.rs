//! A seeded uniform generator for tests and checks: SplitMix64 (Steele, Lea & Flood
//! 2014), independent of any crate's API, so a test's random designs never change when
//! a dependency does.

use wing::morphospace::Morphospace;

/// SplitMix64: a 64-bit state advanced by the golden-ratio increment, mixed by the
/// MurmurHash3-style finaliser.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A genotype drawn uniformly within the bounds of `space`'s genes.
    pub fn genes(&mut self, space: &Morphospace) -> Vec<f64> {
        space
            .genes()
            .iter()
            .map(|g| g.lo + (g.hi - g.lo) * self.next_f64())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs of seed 0 in the reference implementation
    /// (Vigna's splitmix64.c).
    #[test]
    fn it_is_splitmix64() {
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        let x = SplitMix64::new(5).next_f64();
        assert!((0.0..1.0).contains(&x));
    }
}
