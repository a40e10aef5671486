//! NumPy's summation order, so that rewards agree with Gymnasium to the last
//! bit rather than to a few ulps.
//!
//! `np.sum` of a contiguous array uses pairwise summation: below 8 elements
//! a plain left-to-right loop, up to 128 elements eight interleaved partial
//! sums combined as a balanced tree and then the tail, and above that a
//! recursive split. Gymnasium's control cost is such a sum over a `float32`
//! action (so it is rounded in `f32`); at the 1e-8 tolerance of the
//! reference traces a different order or precision is visible.

use std::ops::Add;

/// NumPy's `PW_BLOCKSIZE`.
const BLOCK: usize = 128;

/// The sum of `f(0), ..., f(n - 1)` in NumPy's pairwise order.
pub(crate) fn pairwise_sum<T, F>(n: usize, f: &F) -> T
where
    T: Copy + Default + Add<Output = T>,
    F: Fn(usize) -> T,
{
    pairwise_range(0, n, f)
}

fn pairwise_range<T, F>(start: usize, n: usize, f: &F) -> T
where
    T: Copy + Default + Add<Output = T>,
    F: Fn(usize) -> T,
{
    if n < 8 {
        let mut res = T::default();
        for i in 0..n {
            res = res + f(start + i);
        }
        res
    } else if n <= BLOCK {
        let mut r = [T::default(); 8];
        for (j, rj) in r.iter_mut().enumerate() {
            *rj = f(start + j);
        }
        let whole = n - n % 8;
        let mut i = 8;
        while i < whole {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj = *rj + f(start + i + j);
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res = res + f(start + i);
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_range(start, n2, f) + pairwise_range(start + n2, n - n2, f)
    }
}

/// `np.sum(np.square(x))` for a `float32` array `x`, in `f32`.
pub(crate) fn sum_squares_f32(x: &[f32]) -> f32 {
    pairwise_sum(x.len(), &|i| x[i] * x[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_sums_are_left_to_right() {
        let x = [1.0e8f32, 1.0, -1.0e8, 1.0];
        // (((0 + 1e8) + 1) - 1e8) + 1 in f32: the first 1 is absorbed.
        assert_eq!(pairwise_sum(4, &|i| x[i]), 1.0);
    }

    #[test]
    fn blocked_sums_use_eight_partials() {
        // 9 elements: partials r[j] = x[j], tree, then + x[8].
        let x: Vec<f64> = (0..9).map(|i| 0.1 * (i as f64 + 1.0)).collect();
        let r = &x[..8];
        let want = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7])) + x[8];
        assert_eq!(pairwise_sum(9, &|i| x[i]), want);
        // Large arrays still add up.
        let n = 1000;
        let s: f64 = pairwise_sum(n, &|i| i as f64);
        assert_eq!(s, (n * (n - 1) / 2) as f64);
    }

    #[test]
    fn squares_in_f32() {
        assert_eq!(sum_squares_f32(&[0.5, -0.5, 1.0]), 1.5);
        assert_eq!(sum_squares_f32(&[]), 0.0);
    }
}
