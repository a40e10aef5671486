//! Measurement helpers of the benches: a timing loop of short samples and
//! the core's FMA peak, the roof every throughput is read against
//! (`caaps-core/benches/batch.rs`, `caaps-cem/benches/pendulum.rs`).

use std::hint::black_box;
use std::time::Instant;

/// Independent FMA chains on 8-lane vectors (the AVX2 width), `CHAINS` of
/// them to hide the FMA latency; returns a value so nothing is elided. Plain
/// arrays, which LLVM turns into `vfmadd` on `ymm` registers (the crate
/// forbids `unsafe`, which the `std::arch` intrinsics would need here); the
/// peak is the best of a few chain counts, so one that LLVM compiles badly
/// (or that spills) does not lower it. (With rustc 1.95, 10 chains run about
/// 20 times slower than 12 or 14, which agree.)
#[inline(never)]
pub fn fma_chains<const CHAINS: usize>(iters: usize, a: [f32; 8], b: [f32; 8]) -> f32 {
    let mut acc = [[0.0f32; 8]; CHAINS];
    for (k, c) in acc.iter_mut().enumerate() {
        c.iter_mut().for_each(|v| *v = k as f32 * 0.01);
    }
    // No `black_box` inside the loop: it would force the accumulators to
    // memory. FMAs do not reassociate, so LLVM cannot shorten the chains.
    for _ in 0..iters {
        for c in acc.iter_mut() {
            for j in 0..8 {
                c[j] = c[j].mul_add(a[j], b[j]);
            }
        }
    }
    acc.iter().flatten().sum()
}

/// Seconds per call of `f`: `samples` timings of enough calls for about
/// `target` seconds each. Samples are kept short (0.1 ms, well under a
/// scheduler time slice) so that on a shared core most of them run
/// uninterrupted and their median is the kernel's own speed. (The kernel of
/// this machine reports no per-thread CPU time to use instead.)
pub fn time<F: FnMut()>(mut f: F, samples: usize, target: f64) -> Vec<f64> {
    // Calibrate: calls per sample.
    let mut n = 1usize;
    loop {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        let e = t.elapsed().as_secs_f64();
        if e > target / 4.0 || n > 1 << 30 {
            n = ((n as f64 * target / e.max(1e-9)).ceil() as usize).max(1);
            break;
        }
        n *= 4;
    }
    (0..samples)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..n {
                f();
            }
            t.elapsed().as_secs_f64() / n as f64
        })
        .collect()
}

/// The median of `v` (sorted in place).
///
/// # Panics
///
/// If `v` is empty or holds a NaN.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).expect("no NaN timings"));
    v[v.len() / 2]
}

/// FLOP/s of the FMA micro-benchmark with `CHAINS` chains, one value per
/// sample of [`time`].
pub fn fma_flops<const CHAINS: usize>(samples: usize, target: f64) -> Vec<f64> {
    const ITERS: usize = 4096;
    let (a, b) = ([0.999_f32; 8], [1e-3_f32; 8]);
    let t = time(
        || {
            black_box(fma_chains::<CHAINS>(ITERS, black_box(a), black_box(b)));
        },
        samples,
        target,
    );
    t.iter()
        .map(|s| (ITERS * CHAINS * 8 * 2) as f64 / s)
        .collect()
}

/// The core's FMA peak in FLOP/s: the best median over 12 and 14 chains of
/// `samples` samples of about `target` seconds each (one thread).
///
/// # Examples
///
/// ```
/// let peak = caaps_core::bench::fma_peak(3, 1e-4);
/// assert!(peak > 1e8, "{peak}"); // any core of this century
/// ```
pub fn fma_peak(samples: usize, target: f64) -> f64 {
    let mut a = fma_flops::<12>(samples, target);
    let mut b = fma_flops::<14>(samples, target);
    median(&mut a).max(median(&mut b))
}
