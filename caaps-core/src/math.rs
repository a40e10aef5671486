//! Small numeric kernels used on the hot path: a vectorisable `tanh`, dense
//! layer application (one input, [`dense`], or a batch of them,
//! [`dense_batch`], bit-identical row by row) and summary statistics.
//!
//! `f32::tanh` calls libm one element at a time; a `[64, 64, 64]` policy
//! needs 192 of them per step, which would cost more than the matrix
//! products (the forward pass per shape: docs/RESULTS.md, "MLP forward pass
//! per shape"). [`fast_tanh`] is a rational function, `x P(x^2) / Q(x^2)`
//! with `P` and `Q` of degree 4 in `x^2` (`P(0) = Q(0) = 1`, so the slope at
//! 0 is exact), fitted by this project (iteratively reweighted least squares
//! towards the minimax error on `[0, 9]`), on an argument clamped to
//! `[-9, 9]` and a result clamped to `[-1, 1]`: eight products and eight
//! sums (written `a + x2 * b`, which Rust never contracts into a fused
//! multiply-add, so the bits do not depend on the target's FMA), two more
//! products and a division, which LLVM vectorises over eight lanes. Maximum absolute error
//! against `f64::tanh` below 3.6e-7 and against `f32::tanh` below 4e-7
//! (tested on a grid of 240 000 points), odd down to the zero's sign, NaN in
//! NaN out. It replaced an `exp`-based form (error 4e-7), being 3.0x to 3.3x
//! faster per value (docs/RESULTS.md, "Batched rollouts").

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
    // Beyond 9, tanh is 1 to within f32's half ulp of 1 (3e-8).
    let x = x.clamp(-9.0, 9.0);
    let x2 = x * x;
    let p = 1.0
        + x2 * (0.133_803_26
            + x2 * (0.003_494_768_6 + x2 * (2.059_624_4e-5 + x2 * 1.333_826_3e-8)));
    let q =
        1.0 + x2 * (0.467_136_44 + x2 * (0.025_873_832 + x2 * (3.284_321e-4 + x2 * 7.769_546e-7)));
    (x * p / q).clamp(-1.0, 1.0)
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
    // Blocks of 32 (four 8-lane vectors side by side): each element's
    // arithmetic is that of `fast_tanh`, to the bit (tested), but the four
    // vectors' dependency chains (two Horner polynomials and a division)
    // can overlap.
    let mut blocks = x.chunks_exact_mut(32);
    for blk in &mut blocks {
        let blk: &mut [f32; 32] = blk.try_into().expect("block of 32");
        let mut t = *blk;
        for v in t.iter_mut() {
            *v = fast_tanh(*v);
        }
        *blk = t;
    }
    for v in blocks.into_remainder() {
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

/// Batched [`dense`]: `Y = 1 b + X W` for a batch of inputs, the rows of
/// `x` (row-major, `batch x fan_in`) giving the rows of `y` (row-major,
/// `batch x out`), with `out = b.len()`, `fan_in = w.len() / out` and
/// `batch = y.len() / out`.
///
/// Every output is **bit-identical** to what [`dense`] gives for that row:
/// each `(row, output)` pair goes through exactly the FMAs of [`dense`], in
/// the same order, and the same final combination (the sequential chain
/// from the bias for the first `out / 8 * 8` outputs; for the others, the
/// eight partial sums over inputs and their fixed tree). What changes is how
/// the pairs are scheduled: the chains run in register tiles of
/// [`BATCH_TILE_ROWS`] rows by 16 outputs, so every load of `W` serves six
/// rows and twelve independent 8-lane accumulators hide the FMA latency;
/// the remaining outputs run eight rows at a time, each `W` chunk gathered
/// once for the eight.
///
/// Written in plain Rust over fixed-size arrays (the crate forbids `unsafe`),
/// which LLVM vectorises on x86-64-v3 (AVX2 + FMA, `.cargo/config.toml`) and
/// compiles, slower, anywhere else.
///
/// # Panics
///
/// If `w.len()` is not a multiple of `b.len()`, `y.len()` not a multiple of
/// `b.len()`, or `x.len()` not `batch * fan_in` (nothing is checked, and
/// nothing written, when `b` is empty).
///
/// # Examples
///
/// ```
/// use caaps_core::math::{dense, dense_batch};
/// // Two inputs, three outputs (w[i * 3 + o]), three rows.
/// let w = [1.0, 0.0, 2.0, /* input 1: */ 0.0, 1.0, -1.0];
/// let b = [0.5, 0.5, 0.5];
/// let x = [3.0, 4.0, /* row 1: */ 0.0, 1.0, /* row 2: */ -1.0, 0.25];
/// let mut y = [0.0f32; 9];
/// dense_batch(&w, &b, &x, &mut y);
/// assert_eq!(y[..3], [3.5, 4.5, 2.5]);
/// for r in 0..3 {
///     let mut one = [0.0f32; 3];
///     dense(&w, &b, &x[r * 2..r * 2 + 2], &mut one);
///     assert_eq!(y[r * 3..r * 3 + 3], one); // row by row, to the bit
/// }
/// ```
#[inline]
pub fn dense_batch(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32]) {
    let out = b.len();
    if out == 0 {
        return;
    }
    let fan_in = w.len() / out;
    assert_eq!(w.len(), fan_in * out, "dense_batch: w is not fan_in x out");
    assert_eq!(y.len() % out, 0, "dense_batch: y is not batch x out");
    let batch = y.len() / out;
    assert_eq!(
        x.len(),
        batch * fan_in,
        "dense_batch: x is not batch x fan_in"
    );
    let out8 = out / 8 * 8;
    let shape = Shape { fan_in, out, out8 };
    if out8 > 0 {
        let mut r0 = 0;
        while r0 + BATCH_TILE_ROWS <= batch {
            chain_rows::<BATCH_TILE_ROWS>(w, b, x, y, r0, shape);
            r0 += BATCH_TILE_ROWS;
        }
        match batch - r0 {
            0 => {}
            1 => chain_rows::<1>(w, b, x, y, r0, shape),
            2 => chain_rows::<2>(w, b, x, y, r0, shape),
            3 => chain_rows::<3>(w, b, x, y, r0, shape),
            4 => chain_rows::<4>(w, b, x, y, r0, shape),
            _ => chain_rows::<5>(w, b, x, y, r0, shape),
        }
    }
    if out8 < out {
        let mut r0 = 0;
        while r0 + 8 <= batch {
            partial_rows::<8>(w, b, x, y, r0, shape);
            r0 += 8;
        }
        for r in r0..batch {
            partial_rows::<1>(w, b, x, y, r, shape);
        }
    }
}

/// Rows per register tile of [`dense_batch`]'s chained outputs: six rows by
/// sixteen outputs is twelve 8-lane accumulators, with two registers for the
/// row of `W` and one for the broadcast input (AVX2 has sixteen). A batch
/// need not be a multiple of it: the last rows take a smaller tile.
///
/// # Examples
///
/// ```
/// use caaps_core::math::{BATCH_TILE_ROWS, dense, dense_batch};
/// let (fan_in, out, batch) = (5, 16, BATCH_TILE_ROWS + 1);
/// let w: Vec<f32> = (0..fan_in * out).map(|k| (k as f32).cos()).collect();
/// let b = vec![0.25f32; out];
/// let x: Vec<f32> = (0..batch * fan_in).map(|k| (k as f32).sin()).collect();
/// let mut y = vec![0.0f32; batch * out];
/// dense_batch(&w, &b, &x, &mut y);
/// let mut last = vec![0.0f32; out];
/// dense(&w, &b, &x[(batch - 1) * fan_in..], &mut last);
/// assert_eq!(y[(batch - 1) * out..], last[..]); // the odd row out, too
/// ```
pub const BATCH_TILE_ROWS: usize = 6;

/// The widths [`dense_batch`]'s sub-kernels need.
#[derive(Clone, Copy)]
struct Shape {
    fan_in: usize,
    out: usize,
    /// Outputs computed as chains from the bias: `out / 8 * 8`.
    out8: usize,
}

/// Outputs `0..out8` of rows `r0..r0 + R`: tiles of 16 outputs, then 8;
/// one or two rows (a small batch's remainder) take wider tiles first, 64 or
/// 32 outputs, so that they too keep eight accumulators in flight.
#[inline(always)]
fn chain_rows<const R: usize>(w: &[f32], b: &[f32], x: &[f32], y: &mut [f32], r0: usize, s: Shape) {
    let xs = &x[r0 * s.fan_in..(r0 + R) * s.fan_in];
    let ys = &mut y[r0 * s.out..(r0 + R) * s.out];
    let mut o0 = 0;
    if R == 1 {
        while o0 + 64 <= s.out8 {
            chain_tile::<R, 64>(w, b, xs, ys, o0, s);
            o0 += 64;
        }
    }
    if R <= 2 {
        while o0 + 32 <= s.out8 {
            chain_tile::<R, 32>(w, b, xs, ys, o0, s);
            o0 += 32;
        }
    }
    while o0 + 16 <= s.out8 {
        chain_tile::<R, 16>(w, b, xs, ys, o0, s);
        o0 += 16;
    }
    if o0 < s.out8 {
        chain_tile::<R, 8>(w, b, xs, ys, o0, s);
    }
}

/// One register tile: `R` rows by `C` outputs starting at `o0`, each a
/// chain `acc = w[i][o] * x[r][i] + acc` from the bias, inputs in order
/// (as [`dense`]'s blocks).
#[inline(always)]
fn chain_tile<const R: usize, const C: usize>(
    w: &[f32],
    b: &[f32],
    xs: &[f32],
    ys: &mut [f32],
    o0: usize,
    s: Shape,
) {
    let bias: &[f32; C] = b[o0..o0 + C].try_into().expect("tile in range");
    let mut acc = [*bias; R];
    // Slices of exactly `fan_in`, so that indexing them by `i < fan_in`
    // needs no bounds check in the loop.
    let xr: [&[f32]; R] = std::array::from_fn(|r| &xs[r * s.fan_in..][..s.fan_in]);
    for (i, wrow) in w.chunks_exact(s.out).take(s.fan_in).enumerate() {
        let row: &[f32; C] = wrow[o0..o0 + C].try_into().expect("tile in range");
        for (a, x) in acc.iter_mut().zip(&xr) {
            let xi = x[i];
            for j in 0..C {
                a[j] = row[j].mul_add(xi, a[j]);
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        ys[r * s.out + o0..r * s.out + o0 + C].copy_from_slice(a);
    }
}

/// Outputs `out8..out` of rows `r0..r0 + R`, as [`dense`]'s remainder:
/// eight partial sums (input `i0 + j` into partial `j`), the inputs past the
/// last multiple of eight chained from the bias, then the fixed tree.
#[inline(always)]
fn partial_rows<const R: usize>(
    w: &[f32],
    b: &[f32],
    x: &[f32],
    y: &mut [f32],
    r0: usize,
    s: Shape,
) {
    let full = s.fan_in / 8 * 8;
    let xs = &x[r0 * s.fan_in..(r0 + R) * s.fan_in];
    for o in s.out8..s.out {
        let mut part = [[0.0f32; 8]; R];
        for i0 in (0..full).step_by(8) {
            let wc: [f32; 8] = std::array::from_fn(|j| w[(i0 + j) * s.out + o]);
            for (r, p) in part.iter_mut().enumerate() {
                let xc: &[f32; 8] = xs[r * s.fan_in + i0..r * s.fan_in + i0 + 8]
                    .try_into()
                    .expect("chunk in range");
                for j in 0..8 {
                    p[j] = wc[j].mul_add(xc[j], p[j]);
                }
            }
        }
        for (r, p) in part.iter().enumerate() {
            let mut acc = b[o];
            for i in full..s.fan_in {
                acc = w[i * s.out + o].mul_add(xs[r * s.fan_in + i], acc);
            }
            y[(r0 + r) * s.out + o] =
                acc + ((p[0] + p[4]) + (p[1] + p[5])) + ((p[2] + p[6]) + (p[3] + p[7]));
        }
    }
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
        assert!(worst < 3.6e-7, "max abs error {worst}");
        // Against f32's own tanh (libm, correctly rounded to within an ulp).
        let mut worst32 = 0.0f32;
        let mut x = -12.0f32;
        while x < 12.0 {
            worst32 = worst32.max((fast_tanh(x) - x.tanh()).abs());
            x += 1e-4;
        }
        assert!(worst32 < 4e-7, "max abs error against f32::tanh {worst32}");
        // Never outside [-1, 1], saturated far out, NaN kept.
        assert!((-200..=200).all(|k| fast_tanh(k as f32 * 0.1).abs() <= 1.0));
        assert_eq!((fast_tanh(50.0), fast_tanh(-1e30)), (1.0, -1.0));
        assert!(fast_tanh(f32::NAN).is_nan());
        assert_eq!(fast_tanh(0.0), 0.0);
        assert!(fast_tanh(-0.0).is_sign_negative());
        // tiny arguments keep their relative accuracy
        assert!((fast_tanh(1e-6) - 1e-6).abs() < 1e-12);
    }

    #[test]
    fn tanh_inplace_is_fast_tanh_elementwise() {
        // Blocks of 32 and the remainder alike, to the bit (NaN included).
        let mut x: Vec<f32> = (0..1000).map(|k| (k as f32 - 500.0) * 0.013).collect();
        x[7] = f32::NAN;
        x[40] = -0.0;
        x[999] = f32::INFINITY;
        let want: Vec<u32> = x.iter().map(|v| fast_tanh(*v).to_bits()).collect();
        for len in [0, 1, 31, 32, 33, 64, 100, 1000] {
            let mut y = x[..len].to_vec();
            tanh_inplace(&mut y);
            let got: Vec<u32> = y.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want[..len], "length {len}");
        }
        // Every 97th bit pattern: both signs, every exponent, NaNs, infinities.
        let xs: Vec<f32> = (0..=u32::MAX / 97)
            .map(|k| f32::from_bits(k * 97))
            .collect();
        let mut got = xs.clone();
        tanh_inplace(&mut got);
        for (x, g) in xs.iter().zip(&got) {
            assert_eq!(g.to_bits(), fast_tanh(*x).to_bits(), "at {x:e}");
        }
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

    /// `dense_batch` against `dense` row by row, compared as bits.
    fn check_dense_batch(fan_in: usize, out: usize, batch: usize, seed: u64) {
        let val = |k: usize, salt: u64| {
            // splitmix64 of (k, salt, seed): values in [-3, 3] on a 3e-4 grid.
            let mut h = (k as u64).wrapping_add(seed.wrapping_mul(salt) ^ salt << 32);
            h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            h ^= h >> 31;
            ((h % 20_001) as f32 - 10_000.0) * 3e-4
        };
        let w: Vec<f32> = (0..fan_in * out).map(|k| val(k, 3)).collect();
        let b: Vec<f32> = (0..out).map(|k| val(k, 5)).collect();
        let x: Vec<f32> = (0..batch * fan_in).map(|k| val(k, 7)).collect();
        let mut y = vec![f32::NAN; batch * out];
        dense_batch(&w, &b, &x, &mut y);
        let mut one = vec![0.0f32; out];
        for r in 0..batch {
            dense(&w, &b, &x[r * fan_in..(r + 1) * fan_in], &mut one);
            for o in 0..out {
                assert_eq!(
                    y[r * out + o].to_bits(),
                    one[o].to_bits(),
                    "fan_in {fan_in} out {out} batch {batch}: row {r} output {o}"
                );
            }
        }
    }

    #[test]
    fn dense_batch_edge_shapes() {
        for (fan_in, out) in [(0, 3), (0, 16), (3, 64), (64, 1), (16, 4), (1, 1), (9, 23)] {
            for batch in [0, 1, 5, 6, 7, 8, 13] {
                check_dense_batch(fan_in, out, batch, 11);
            }
        }
        // Nothing to do without outputs, whatever the rest.
        dense_batch(&[], &[], &[1.0, 2.0], &mut []);
        // A bias of -0.0 comes out of the remainder path as +0.0, in both.
        let mut y = [1.0f32; 2];
        dense_batch(&[], &[-0.0], &[], &mut y);
        let mut one = [1.0f32];
        dense(&[], &[-0.0], &[], &mut one);
        assert_eq!(
            (y[0].to_bits(), y[1].to_bits()),
            (one[0].to_bits(), one[0].to_bits())
        );
    }

    proptest::proptest! {
        #[test]
        fn dense_batch_is_dense_row_by_row(
            fan_in in 0usize..80,
            out in 1usize..80,
            batch in 0usize..40,
            seed in proptest::prelude::any::<u64>(),
        ) {
            check_dense_batch(fan_in, out, batch, seed);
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
