//! A small binary encoding of values by their bits, for results that leave
//! the process ([`crate::Evaluator::gather`]: a distributed evaluator sends
//! each worker's results to every process).
//!
//! Every number is written little-endian by its bits (`f64::to_bits`,
//! `f32::to_bits`), so a value read back is the value written, to the bit:
//! `-0.0`, subnormals and NaN payloads included, which a decimal format
//! does not promise. `usize` travels as a `u64`, a `bool` as one byte, a
//! `Vec` as its length then its elements, a tuple as its fields in order.
//! The encoding carries no type tags: reader and writer agree on the type.
//!
//! # Examples
//!
//! ```
//! use caaps_core::wire::{Wire, from_bytes, to_bytes};
//!
//! let v: (Vec<f64>, Vec<f32>) = (vec![0.1 + 0.2, -0.0, f64::MIN_POSITIVE / 3.0], vec![1.5]);
//! let back: (Vec<f64>, Vec<f32>) = from_bytes(&to_bytes(&v))?;
//! assert_eq!(back, v);
//! assert_eq!(back.0[1].to_bits(), (-0.0f64).to_bits());
//! // a record cut short, or with bytes left over, is refused
//! assert!(from_bytes::<(Vec<f64>, Vec<f32>)>(&to_bytes(&v)[..9]).is_err());
//! assert!(from_bytes::<u64>(&[0; 9]).is_err());
//! # Ok::<(), caaps_core::CoreError>(())
//! ```

use crate::error::{CoreError, Result};
use crate::rollout::EpisodeStats;

/// A value that can be written as bytes and read back to the bit.
///
/// # Examples
///
/// A type of one's own, field by field:
///
/// ```
/// use caaps_core::Result;
/// use caaps_core::wire::{Wire, WireReader, from_bytes, to_bytes};
///
/// #[derive(Debug, PartialEq)]
/// struct Step { reward: f64, done: bool }
/// impl Wire for Step {
///     fn encode(&self, out: &mut Vec<u8>) {
///         self.reward.encode(out);
///         self.done.encode(out);
///     }
///     fn decode(r: &mut WireReader<'_>) -> Result<Self> {
///         Ok(Step { reward: f64::decode(r)?, done: bool::decode(r)? })
///     }
/// }
/// let s = Step { reward: -1.25, done: true };
/// assert_eq!(from_bytes::<Step>(&to_bytes(&s))?, s);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait Wire: Sized {
    /// Appends the value's bytes to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// Reads a value written by [`Wire::encode`] from `r`, moving past it.
    ///
    /// # Errors
    ///
    /// [`CoreError::External`] when the bytes run out before the value
    /// ends, or do not form one (a `bool` byte other than 0 or 1).
    fn decode(r: &mut WireReader<'_>) -> Result<Self>;
}

/// A cursor over encoded bytes (see [`Wire`]).
#[derive(Clone, Debug)]
pub struct WireReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> WireReader<'a> {
    /// Reads `bytes` from the start.
    pub fn new(bytes: &'a [u8]) -> Self {
        WireReader { bytes, at: 0 }
    }

    /// The next `n` bytes, moving past them.
    ///
    /// # Errors
    ///
    /// [`CoreError::External`] when fewer than `n` are left.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self
            .at
            .checked_add(n)
            .filter(|e| *e <= self.bytes.len())
            .ok_or_else(|| {
                malformed(format!(
                    "{n} bytes wanted at byte {} of {}: the record is truncated",
                    self.at,
                    self.bytes.len()
                ))
            })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    /// The bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.bytes.len() - self.at
    }

    /// Refuses bytes left over after the last value.
    ///
    /// # Errors
    ///
    /// [`CoreError::External`] naming how many are left.
    pub fn finish(&self) -> Result<()> {
        match self.remaining() {
            0 => Ok(()),
            n => Err(malformed(format!(
                "{n} bytes left over after the record's {} (a reader of another type?)",
                self.at
            ))),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
}

fn malformed(what: String) -> CoreError {
    CoreError::External(format!("malformed wire record: {what}").into())
}

/// The bytes of `value`.
pub fn to_bytes<T: Wire>(value: &T) -> Vec<u8> {
    let mut b = Vec::new();
    value.encode(&mut b);
    b
}

/// The value `bytes` hold, all of them.
///
/// # Errors
///
/// As [`Wire::decode`], and [`WireReader::finish`]'s for bytes left over.
pub fn from_bytes<T: Wire>(bytes: &[u8]) -> Result<T> {
    let mut r = WireReader::new(bytes);
    let v = T::decode(&mut r)?;
    r.finish()?;
    Ok(v)
}

impl Wire for u64 {
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        Ok(u64::from_le_bytes(r.array()?))
    }
}

impl Wire for usize {
    fn encode(&self, out: &mut Vec<u8>) {
        (*self as u64).encode(out);
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        let v = u64::decode(r)?;
        usize::try_from(v).map_err(|_| malformed(format!("{v} does not fit a usize here")))
    }
}

impl Wire for f64 {
    fn encode(&self, out: &mut Vec<u8>) {
        self.to_bits().encode(out);
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        Ok(f64::from_bits(u64::decode(r)?))
    }
}

impl Wire for f32 {
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_bits().to_le_bytes());
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        Ok(f32::from_bits(u32::from_le_bytes(r.array()?)))
    }
}

impl Wire for bool {
    fn encode(&self, out: &mut Vec<u8>) {
        out.push(u8::from(*self));
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        match r.array::<1>()?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(malformed(format!("{b} is not a bool (0 or 1)"))),
        }
    }
}

impl<T: Wire> Wire for Vec<T> {
    fn encode(&self, out: &mut Vec<u8>) {
        self.len().encode(out);
        for v in self {
            v.encode(out);
        }
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        let n = usize::decode(r)?;
        // Every element takes at least a byte: a length beyond what is
        // left is a corrupt record, not an allocation to try.
        if n > r.remaining() {
            return Err(malformed(format!(
                "a list of {n} elements in {} bytes",
                r.remaining()
            )));
        }
        (0..n).map(|_| T::decode(r)).collect()
    }
}

impl<A: Wire, B: Wire> Wire for (A, B) {
    fn encode(&self, out: &mut Vec<u8>) {
        self.0.encode(out);
        self.1.encode(out);
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        Ok((A::decode(r)?, B::decode(r)?))
    }
}

impl Wire for EpisodeStats {
    fn encode(&self, out: &mut Vec<u8>) {
        for f in [
            self.task_return,
            self.augmented_return,
            self.policy_flops,
            self.selector_flops,
        ] {
            f.encode(out);
        }
        self.length.encode(out);
        self.terminated.encode(out);
        self.switches.encode(out);
        self.usage.encode(out);
    }
    fn decode(r: &mut WireReader<'_>) -> Result<Self> {
        let (task_return, augmented_return, policy_flops, selector_flops) = (
            f64::decode(r)?,
            f64::decode(r)?,
            f64::decode(r)?,
            f64::decode(r)?,
        );
        Ok(EpisodeStats {
            task_return,
            augmented_return,
            policy_flops,
            selector_flops,
            length: usize::decode(r)?,
            terminated: bool::decode(r)?,
            switches: u64::decode(r)?,
            usage: Vec::decode(r)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Floats whose bits a decimal round trip may lose or normalise.
    fn awkward() -> Vec<f64> {
        vec![
            0.1 + 0.2,
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            f64::from_bits(1),
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::from_bits(0x7ff8_0000_dead_beef),
            f64::from_bits(0xfff0_0000_0000_0001),
            1.0 / 3.0,
        ]
    }

    #[test]
    fn floats_round_trip_to_the_bit() {
        let v = awkward();
        let back: Vec<f64> = from_bytes(&to_bytes(&v)).unwrap();
        assert_eq!(
            back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        let w: Vec<f32> = v
            .iter()
            .map(|x| *x as f32)
            .chain([f32::from_bits(0x7fc0_0123)])
            .collect();
        let back: Vec<f32> = from_bytes(&to_bytes(&w)).unwrap();
        assert_eq!(
            back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            w.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(to_bytes(&w).len(), 8 + 4 * w.len());
    }

    #[test]
    fn nested_values_and_their_layout() {
        let v: (Vec<(u64, bool)>, usize) = (vec![(u64::MAX, true), (0, false)], 7);
        let b = to_bytes(&v);
        assert_eq!(b.len(), 8 + 2 * 9 + 8);
        assert_eq!(&b[..8], &2u64.to_le_bytes());
        assert_eq!(from_bytes::<(Vec<(u64, bool)>, usize)>(&b).unwrap(), v);
        let empty: Vec<Vec<f64>> = vec![vec![], vec![]];
        assert_eq!(
            from_bytes::<Vec<Vec<f64>>>(&to_bytes(&empty)).unwrap(),
            empty
        );
    }

    #[test]
    fn episodes_round_trip_to_the_bit() {
        let eps = vec![
            EpisodeStats {
                task_return: -0.1 - 0.2,
                augmented_return: f64::MIN_POSITIVE / 3.0,
                length: 200,
                terminated: true,
                policy_flops: 1e300,
                selector_flops: -0.0,
                usage: vec![1, 2, u64::MAX],
                switches: 7,
            },
            EpisodeStats::default(),
        ];
        let back: Vec<EpisodeStats> = from_bytes(&to_bytes(&eps)).unwrap();
        assert_eq!(back, eps);
        assert_eq!(back[0].selector_flops.to_bits(), (-0.0f64).to_bits());
    }

    #[test]
    fn malformed_records_are_refused() {
        let b = to_bytes(&awkward());
        // cut inside the length, then inside the elements (a length beyond
        // the bytes left is refused before any element is read)
        for cut in [0, 7, 8, 9, b.len() - 1] {
            let e = from_bytes::<Vec<f64>>(&b[..cut]).unwrap_err().to_string();
            let why = if cut < 8 || cut == b.len() - 1 {
                "truncated"
            } else {
                "elements in"
            };
            assert!(e.contains(why), "{cut}: {e}");
        }
        let e = from_bytes::<(u64, u64)>(&b[..12]).unwrap_err().to_string();
        assert!(e.contains("8 bytes wanted at byte 8 of 12"), "{e}");
        let mut extra = b.clone();
        extra.push(0);
        let e = from_bytes::<Vec<f64>>(&extra).unwrap_err().to_string();
        assert!(e.contains("1 bytes left over"), "{e}");
        assert!(
            from_bytes::<bool>(&[2])
                .unwrap_err()
                .to_string()
                .contains("not a bool")
        );
        // a huge length is refused before anything is allocated
        let e = from_bytes::<Vec<u64>>(&u64::MAX.to_le_bytes()).unwrap_err();
        assert!(e.to_string().contains("elements in 0 bytes"), "{e}");
    }
}
