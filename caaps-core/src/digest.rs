//! The one digest of the workspace: 64-bit FNV-1a, for fingerprints of
//! configurations and weights that must stay the same across Rust releases
//! (checkpoints and model files outlive toolchains; std's `Hasher` makes
//! no such promise), and for folding small keys into seed indices.
//!
//! ```
//! use caaps_core::digest::Digest;
//! // FNV-1a's published test vector.
//! assert_eq!(Digest::new().bytes(b"a").finish(), 0xaf63_dc4c_8601_ec8c);
//! // A vector of floats by its bits: equal inputs, equal digests.
//! let d = |v: &[f64]| Digest::new().f64s(v).finish();
//! assert_eq!(d(&[1.0, 2.0]), d(&[1.0, 2.0]));
//! assert_ne!(d(&[1.0, 2.0]), d(&[2.0, 1.0]));
//! ```

/// FNV-1a's 64-bit offset basis.
const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a's 64-bit prime.
const PRIME: u64 = 0x0100_0000_01b3;

/// A running 64-bit FNV-1a digest.
///
/// # Examples
///
/// ```
/// use caaps_core::digest::Digest;
/// // A network shape folded into one seed index, one word per width.
/// let shape = |h: &[u64]| h.iter().fold(Digest::new(), |d, w| d.word(*w)).finish();
/// assert_ne!(shape(&[64, 64]), shape(&[64]));
/// // On a single byte, a word step and a byte step agree.
/// assert_eq!(Digest::new().word(7), Digest::new().bytes(&[7]));
/// // An `f32` is widened to eight bytes: the same as its `u64` bits.
/// assert_eq!(Digest::new().f32s(&[1.5]), Digest::new().u64(1.5f32.to_bits() as u64));
/// assert_eq!(Digest::default(), Digest::new());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Digest(u64);

impl Default for Digest {
    fn default() -> Self {
        Digest::new()
    }
}

impl Digest {
    /// The empty digest (FNV-1a's offset basis).
    pub const fn new() -> Self {
        Digest(OFFSET)
    }

    /// Takes in `bytes`, one FNV-1a step per byte.
    #[must_use]
    pub fn bytes(mut self, bytes: &[u8]) -> Self {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(PRIME);
        }
        self
    }

    /// Takes in the eight little-endian bytes of `x`.
    #[must_use]
    pub fn u64(self, x: u64) -> Self {
        self.bytes(&x.to_le_bytes())
    }

    /// Takes in the bits of every entry of `v` (eight bytes each).
    #[must_use]
    pub fn f64s(self, v: &[f64]) -> Self {
        v.iter().fold(self, |d, x| d.u64(x.to_bits()))
    }

    /// Takes in the bits of every entry of `v`, each widened to eight bytes.
    #[must_use]
    pub fn f32s(self, v: &[f32]) -> Self {
        v.iter().fold(self, |d, x| d.u64(x.to_bits() as u64))
    }

    /// One FNV-1a step on a whole word rather than on its bytes: the fold
    /// of short lists of small integers (a network shape) into one seed
    /// index, where the words themselves are the symbols.
    #[must_use]
    pub fn word(mut self, w: u64) -> Self {
        self.0 = (self.0 ^ w).wrapping_mul(PRIME);
        self
    }

    /// The digest so far.
    pub fn finish(self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_vectors() {
        // From the FNV reference (Fowler, Noll, Vo): "" and "foobar".
        assert_eq!(Digest::new().finish(), 0xcbf2_9ce4_8422_2325);
        assert_eq!(
            Digest::new().bytes(b"foobar").finish(),
            0x8594_4171_f739_67e8
        );
    }

    #[test]
    fn words_and_bytes_agree_on_single_bytes() {
        assert_eq!(
            Digest::new().word(7).finish(),
            Digest::new().bytes(&[7]).finish()
        );
        assert_ne!(
            Digest::new().word(300).finish(),
            Digest::new().u64(300).finish()
        );
    }
}
