//! Small numeric kernels used on the hot path: a vectorisable `tanh`, dense
//! layer application and summary statistics.
//!
//! `f32::tanh` calls libm one element at a time; a `[64, 64, 64]` policy
//! needs 192 of them per step, which would cost more than the matrix
//! products (the forward pass per shape: docs/RESULTS.md, "MLP forward pass
//! per shape"). [`tanh_inplace`] evaluates an odd Taylor
//! polynomial near zero and `(1 - e) / (1 + e)` with `e = exp(-2|x|)`
//! elsewhere, with a branch-free `exp` (Cody-Waite range reduction and a
//! degree-7 polynomial), so LLVM vectorises it. Maximum absolute error
//! against `f64::tanh` is below 4e-7 (tested).

/// `tanh` of one `f32`, vectorisable when called in a loop.
///
/// # Examples
///
/// ```
/// use caaps_core::math::fast_tanh;
/// for x in [-5.0f32, -0.3, 1e-6, 0.7, 2.0] {
///     assert!((fast_tanh(x) as f64 - (x as f64).tanh()).abs() < 4e-7, "{x}");
/// }
/// assert_eq!(fast_tanh(100.0), 1.0);
/// assert!(fast_tanh(-0.0).is_sign_negative()); // odd, down to the zero's sign
/// ```
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    let a = x.abs().min(9.0);
    // exp(-2a) by range reduction: -2a = n ln2 + r, |r| <= ln2 / 2.
    let y = -2.0 * a;
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: rounds to nearest integer
    // t holds n in its low mantissa bits: 1.5 * 2^23 + n, exactly.
    let t = y * LOG2E + MAGIC;
    let n = t - MAGIC;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let r = (y - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0
                        + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // 2^n from the bits of t: no float-to-int conversion, whose saturating
    // semantics would keep LLVM from vectorising the loop.
    let scale = f32::from_bits(t.to_bits().wrapping_sub(0x4B40_0000).wrapping_add(127) << 23);
    let e = p * scale;
    let big = (1.0 - e) / (1.0 + e);
    // Odd Taylor series of tanh for |x| < 0.4, where 1 - e would cancel.
    let a2 = a * a;
    let small = a
        * (1.0
            + a2 * (-1.0 / 3.0
                + a2 * (2.0 / 15.0
                    + a2 * (-17.0 / 315.0
                        + a2 * (62.0 / 2835.0
                            + a2 * (-1382.0 / 155_925.0 + a2 * (21_844.0 / 6_081_075.0)))))));
    let t = if a < 0.4 { small } else { big };
    t.copysign(x)
}

/// Applies [`fast_tanh`] to every element.
///
/// # Examples
///
/// ```
/// use caaps_core::math::{fast_tanh, tanh_inplace};
/// let mut x = [-1.0f32, 0.0, 0.5];
/// tanh_inplace(&mut x);
/// assert_eq!(x, [fast_tanh(-1.0), 0.0, fast_tanh(0.5)]);
/// ```
#[inline]
pub fn tanh_inplace(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = fast_tanh(*v);
    }
}

/// `y = b + x W` for `W` stored input-major (`w[i * out + o]`), the layout
/// in which the inner loop is an axpy over outputs and vectorises.
///
/// Outputs are processed in blocks of 64 (then 32, then 8, then one by one) whose
/// accumulators are a local array, so that LLVM keeps them in vector
/// registers for the whole pass over the inputs instead of reloading `y`.
///
/// # Panics
///
/// With debug assertions on, if `w` is not `x.len() * b.len()` long or
/// `y` not `b.len()` long; in any build, if `w` or `y` is too short.
///
/// # Examples
///
/// ```
/// use caaps_core::math::dense;
/// // Two inputs, three outputs: w[i * 3 + o] is the weight of input i on output o.
/// let w = [1.0, 0.0, 2.0, /* input 1: */ 0.0, 1.0, -1.0];
/// let mut y = [0.0f32; 3];
/// dense(&w, &[0.5, 0.5, 0.5], &[3.0, 4.0], &mut y);
/// assert_eq!(y, [3.5, 4.5, 2.5]); // b + x W
/// ```
#[inline]
pub fn dense(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let out = b.len();
    debug_assert_eq!(w.len(), x.len() * out);
    debug_assert_eq!(y.len(), out);
    let mut o0 = 0;
    while o0 + 64 <= out {
        dense_block::<64>(w, b, x, y, o0, out);
        o0 += 64;
    }
    while o0 + 32 <= out {
        dense_block::<32>(w, b, x, y, o0, out);
        o0 += 32;
    }
    while o0 + 8 <= out {
        dense_block::<8>(w, b, x, y, o0, out);
        o0 += 8;
    }
    // Remaining outputs (all of them for a small action head): dot
    // products with eight independent partial sums, so the adds do not
    // wait on each other.
    for o in o0..out {
        let mut part = [0.0f32; 8];
        let full = x.len() / 8 * 8;
        for i0 in (0..full).step_by(8) {
            for (j, p) in part.iter_mut().enumerate() {
                *p = w[(i0 + j) * out + o].mul_add(x[i0 + j], *p);
            }
        }
        let mut acc = b[o];
        for i in full..x.len() {
            acc = w[i * out + o].mul_add(x[i], acc);
        }
        y[o] = acc
            + ((part[0] + part[4]) + (part[1] + part[5]))
            + ((part[2] + part[6]) + (part[3] + part[7]));
    }
}

#[inline(always)]
fn dense_block<const B: usize>(
    w: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    o0: usize,
    out: usize,
) {
    let mut acc = [0.0f32; B];
    acc.copy_from_slice(&b[o0..o0 + B]);
    for (i, xi) in x.iter().enumerate() {
        let row: &[f32; B] = w[i * out + o0..i * out + o0 + B]
            .try_into()
            .expect("block in range");
        for j in 0..B {
            acc[j] = row[j].mul_add(*xi, acc[j]);
        }
    }
    y[o0..o0 + B].copy_from_slice(&acc);
}

/// Index of the largest element (the first one on ties). NaN never wins.
///
/// # Examples
///
/// ```
/// use caaps_core::math::argmax;
/// assert_eq!(argmax(&[1.0, 3.0, 3.0, f32::NAN]), 1);
/// assert_eq!(argmax(&[f32::NAN, 0.0]), 1);
/// assert_eq!(argmax(&[]), 0);
/// ```
#[inline]
pub fn argmax(x: &[f32]) -> usize {
    let mut best = 0;
    let mut bv = f32::NEG_INFINITY;
    for (i, v) in x.iter().enumerate() {
        if *v > bv {
            bv = *v;
            best = i;
        }
    }
    best
}

/// Softmax probabilities of `logits` into `p` (numerically stable).
///
/// # Examples
///
/// ```
/// use caaps_core::math::softmax;
/// let mut p = [0.0f32; 3];
/// softmax(&[1000.0, 1000.0, f32::NEG_INFINITY], &mut p); // no overflow
/// assert_eq!(p, [0.5, 0.5, 0.0]);
/// softmax(&[0.0, 2f32.ln()], &mut p[..2]);
/// assert!((p[0] - 1.0 / 3.0).abs() < 1e-6 && (p[1] - 2.0 / 3.0).abs() < 1e-6);
/// ```
pub fn softmax(logits: &[f32], p: &mut [f32]) {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut s = 0.0;
    for (pi, l) in p.iter_mut().zip(logits) {
        *pi = (l - m).exp();
        s += *pi;
    }
    for pi in p.iter_mut() {
        *pi /= s;
    }
}

/// Mean, sample standard deviation and a 95% confidence interval
/// half-width of a sample.
///
/// # Examples
///
/// ```
/// use caaps_core::Summary;
/// use caaps_core::stats::t975;
/// let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]);
/// assert_eq!((s.n, s.mean, s.min, s.max), (4, 2.5, 1.0, 4.0));
/// assert!((s.std - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
/// assert_eq!(s.ci95, t975(3) * s.std / 2.0); // t quantile x std / sqrt(n)
/// assert_eq!(Summary::of(&[7.0]).ci95, f64::INFINITY); // one value: no interval
/// assert!(Summary::of(&[]).mean.is_nan());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Sample standard deviation (n - 1 in the denominator; 0 for n < 2).
    pub std: f64,
    /// Half-width of the 95% confidence interval of the mean, with
    /// Student's t quantile for n - 1 degrees of freedom.
    pub ci95: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Summary {
    /// Summarises `xs`. An empty slice gives NaN mean.
    pub fn of(xs: &[f64]) -> Self {
        let n = xs.len();
        if n == 0 {
            return Summary {
                n,
                mean: f64::NAN,
                std: f64::NAN,
                ci95: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let std = if n > 1 {
            (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        let ci95 = if n > 1 {
            t975(n - 1) * std / (n as f64).sqrt()
        } else {
            f64::INFINITY
        };
        Summary {
            n,
            mean,
            std,
            ci95,
            min: xs.iter().copied().fold(f64::INFINITY, f64::min),
            max: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// The 0.975 quantile of Student's t distribution with `df` degrees of
/// freedom (exact table to 30, then the Cornish-Fisher expansion, within
/// 1e-4 of the true value).
///
/// # Examples
///
/// ```
/// use caaps_core::stats::t975;
/// assert_eq!(t975(1), 12.7062);
/// assert_eq!(t975(9), 2.2622);
/// assert!((t975(1000) - 1.9623).abs() < 1e-4); // towards the normal's 1.96
/// assert_eq!(t975(0), f64::INFINITY);
/// ```
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010,
        2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739,
        2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
    ];
    if df == 0 {
        return f64::INFINITY;
    }
    if df <= 30 {
        return T[df - 1];
    }
    let z: f64 = 1.959_963_984_540_054;
    let v = df as f64;
    let g1 = (z.powi(3) + z) / 4.0;
    let g2 = (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / 96.0;
    let g3 = (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / 384.0;
    z + g1 / v + g2 / (v * v) + g3 / (v * v * v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -12.0f32;
        while x < 12.0 {
            let e = (fast_tanh(x) as f64 - (x as f64).tanh()).abs();
            worst = worst.max(e);
            x += 1e-3;
        }
        assert!(worst < 4e-7, "max abs error {worst}");
        assert_eq!(fast_tanh(0.0), 0.0);
        assert!(fast_tanh(-0.0).is_sign_negative());
        // tiny arguments keep their relative accuracy
        assert!((fast_tanh(1e-6) - 1e-6).abs() < 1e-12);
    }

    #[test]
    fn dense_matches_naive() {
        let (i, o) = (5, 7);
        let w: Vec<f32> = (0..i * o).map(|k| (k as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..o).map(|k| k as f32 * 0.1).collect();
        let x: Vec<f32> = (0..i).map(|k| 1.0 - k as f32 * 0.3).collect();
        let mut y = vec![0.0; o];
        dense(&w, &b, &x, &mut y);
        for oo in 0..o {
            let mut s = b[oo] as f64;
            for ii in 0..i {
                s += w[ii * o + oo] as f64 * x[ii] as f64;
            }
            assert!((s - y[oo] as f64).abs() < 1e-5);
        }
    }

    #[test]
    fn summary_and_t() {
        let s = Summary::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.std - 1.290_994_4).abs() < 1e-6);
        assert!((s.ci95 - 3.1824 * s.std / 2.0).abs() < 1e-9);
        assert!((t975(100) - 1.98397).abs() < 2e-4);
        assert!((t975(31) - 2.0395).abs() < 2e-4);
        assert_eq!(argmax(&[1.0, 3.0, 3.0, f32::NAN]), 1);
    }
}
