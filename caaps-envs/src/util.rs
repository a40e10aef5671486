//! Small helpers shared by the environments.

use caaps_core::{CoreError, Result, Rng};
use rand::RngExt;

/// Rounds through `f32`, as `np.array(..., dtype=np.float32)` does.
#[inline]
pub(crate) fn f32_round(x: f64) -> f64 {
    x as f32 as f64
}

/// `low + (high - low) * u` with `u` uniform in `[0, 1)`: numpy's
/// `Generator.uniform` formula (the stream itself is ChaCha8, not PCG64).
#[inline]
pub(crate) fn uniform(rng: &mut Rng, low: f64, high: f64) -> f64 {
    let u: f64 = rng.random();
    low + (high - low) * u
}

/// Checks a state handed to `set_state`: right length, all finite.
pub(crate) fn check_state(id: &str, state: &[f64], len: usize) -> Result<()> {
    if state.len() != len {
        return Err(CoreError::Dimension {
            what: format!("{id} state"),
            expected: len,
            got: state.len(),
        });
    }
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::NonFinite {
            what: format!("{id} state element {i}"),
        });
    }
    Ok(())
}
