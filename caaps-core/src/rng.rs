//! Named random generators and seed derivation.
//!
//! Every random draw in caaps goes through [`Rng`] (ChaCha8, a named
//! algorithm whose stream does not change between `rand` releases, unlike
//! `StdRng`). Work that is split over threads derives one seed per item from
//! the run seed with [`derive_seed`], never from a thread index, so results do
//! not depend on the number of threads.

use rand::SeedableRng;

/// The generator used throughout caaps.
///
/// # Examples
///
/// ```
/// use rand::SeedableRng;
/// use caaps_core::Rng;
/// // `rng(seed)` is `Rng::seed_from_u64(seed)`.
/// assert_eq!(Rng::seed_from_u64(5), caaps_core::rng::rng(5));
/// ```
pub type Rng = rand_chacha::ChaCha8Rng;

/// A generator seeded with `seed`.
///
/// # Examples
///
/// ```
/// use rand::RngExt;
/// use caaps_core::rng::rng;
/// let (mut a, mut b) = (rng(7), rng(7));
/// let x: f64 = a.random();
/// assert_eq!(x, b.random::<f64>()); // same seed, same stream
/// assert_ne!(x, rng(8).random::<f64>());
/// ```
pub fn rng(seed: u64) -> Rng {
    Rng::seed_from_u64(seed)
}

/// SplitMix64 finaliser: a well-mixed 64-bit hash.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed for item `index` of stream `stream` of a run seeded with `seed`.
/// Distinct `(stream, index)` pairs give independent-looking seeds.
///
/// # Examples
///
/// ```
/// use caaps_core::{derive_seed, streams};
/// let member = |i| derive_seed(42, streams::CEM_EVAL, i);
/// assert_eq!(member(3), member(3)); // a pure function: any thread, any order
/// assert_ne!(member(3), member(4));
/// assert_ne!(member(3), derive_seed(43, streams::CEM_EVAL, 3));
/// assert_ne!(member(3), derive_seed(42, streams::PPO_EVAL, 3));
/// // Part of every recorded result: the value never changes.
/// assert_eq!(member(0), 0x6f06_e305_008d_c3c5);
/// ```
pub fn derive_seed(seed: u64, stream: u64, index: u64) -> u64 {
    mix(mix(mix(seed) ^ stream.wrapping_mul(0xD6E8_FEB8_6659_FD93)) ^ index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ() {
        let a = derive_seed(1, 0, 0);
        assert_ne!(a, derive_seed(1, 0, 1));
        assert_ne!(a, derive_seed(1, 1, 0));
        assert_ne!(a, derive_seed(2, 0, 0));
        assert_eq!(a, derive_seed(1, 0, 0));
    }
}
