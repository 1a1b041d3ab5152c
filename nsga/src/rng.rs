//! Random streams derived from `(seed, generation, purpose)`.
//!
//! A run must be a pure function of its config and seed, whatever order results arrive
//! in, and resumable from the state stored after any generation. So the engine never
//! keeps one long-lived RNG: every generation's randomness comes from a fresh
//! [`ChaCha12Rng`] whose 256-bit key is a hash (SplitMix64 finaliser, four lanes) of the
//! seed, the generation number and a purpose tag. Resuming at generation `g` needs nothing
//! but `(seed, g)`.

use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;

/// What a stream is used for; distinct purposes give independent streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Purpose {
    /// Sampling the initial population (generation 0).
    Initial = 1,
    /// Selection, crossover and mutation producing a generation's offspring.
    Variation = 2,
    /// Random tie-breaking in environmental selection.
    Survival = 3,
}

/// SplitMix64's output function: a bijective avalanche mix of 64 bits.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The RNG stream for `purpose` in `generation` of the run with `seed`.
pub fn stream(seed: u64, generation: u64, purpose: Purpose) -> ChaCha12Rng {
    let mut key = [0u8; 32];
    let mut h = mix64(seed ^ 0x666C_6170_6661_726D); // "flapfarm"
    h = mix64(h ^ generation);
    h = mix64(h ^ purpose as u64);
    for (lane, chunk) in key.chunks_exact_mut(8).enumerate() {
        h = mix64(h ^ lane as u64);
        chunk.copy_from_slice(&h.to_le_bytes());
    }
    ChaCha12Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: u64 = stream(7, 3, Purpose::Variation).random();
        let b: u64 = stream(7, 3, Purpose::Variation).random();
        assert_eq!(a, b);
        let others = [
            stream(8, 3, Purpose::Variation).random::<u64>(),
            stream(7, 4, Purpose::Variation).random::<u64>(),
            stream(7, 3, Purpose::Survival).random::<u64>(),
        ];
        assert!(others.iter().all(|&o| o != a));
    }
}
