//! Seeding: every random draw in the project comes from a generator seeded through here.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// The project's generator: small, fast, and with a stream that is fixed by its algorithm
/// (PCG-64 MCG), so the same seed gives the same draws on every machine and crate version.
pub type Rng = Pcg64Mcg;

/// One round of SplitMix64, a bijective mixer with good avalanche.
#[inline]
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives a seed from a base seed and a path of integers (suite, world, trial, purpose…), so
/// that each part of a run has its own independent, reproducible stream.
pub fn derive_seed(base: u64, path: &[u64]) -> u64 {
    path.iter()
        .fold(splitmix64(base), |acc, &p| splitmix64(acc ^ splitmix64(p)))
}

/// A generator for the given base seed and path.
pub fn rng_for(base: u64, path: &[u64]) -> Rng {
    Rng::seed_from_u64(derive_seed(base, path))
}

/// A stable 64-bit hash of a string (FNV-1a), for mixing names into seed paths.
pub fn hash_str(s: &str) -> u64 {
    hash_bytes(s.as_bytes())
}

/// FNV-1a of bytes (a file's content, for telling files apart; not cryptographic).
pub fn hash_bytes(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_and_repeat() {
        assert_eq!(derive_seed(0, &[1, 2, 3]), derive_seed(0, &[1, 2, 3]));
        assert_ne!(derive_seed(0, &[1, 2, 3]), derive_seed(0, &[1, 3, 2]));
        assert_ne!(derive_seed(0, &[1]), derive_seed(1, &[1]));
    }
}
