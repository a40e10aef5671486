//! Batched forward + backward of the candidate shapes: the library's
//! backpropagation (faer 0.24's `matmul` for the products) against the same
//! backpropagation with a hand-written register-tiled kernel: the benchmark
//! behind the choice in the crate docs.
//!
//! `cargo bench -p caaps-nn --bench grad`

use caaps_core::rng::rng;
use caaps_core::{Activation, Head, Mlp};
use caaps_nn::grad::{self, MlpGrad, Tape};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

/// `C += A B`, hand-written: a `4 x 16` register tile of `C` (eight AVX2
/// vectors), rows of `B` streamed, axpy tails.
fn hand_gemm(c: &mut [f32], a: &[f32], at: bool, np: usize, nq: usize, b: &[f32], n: usize) {
    const MR: usize = 4;
    const NR: usize = 16;
    let (sp, sq) = if at { (1, np) } else { (nq, 1) };
    let n_main = n / NR * NR;
    let p_main = np / MR * MR;
    for p0 in (0..p_main).step_by(MR) {
        for o0 in (0..n_main).step_by(NR) {
            let mut acc = [[0f32; NR]; MR];
            for (j, row) in acc.iter_mut().enumerate() {
                row.copy_from_slice(&c[(p0 + j) * n + o0..][..NR]);
            }
            for q in 0..nq {
                let brow: &[f32; NR] = b[q * n + o0..][..NR].try_into().unwrap();
                let base = p0 * sp + q * sq;
                let av = [a[base], a[base + sp], a[base + 2 * sp], a[base + 3 * sp]];
                for (row, av) in acc.iter_mut().zip(av) {
                    for (x, bv) in row.iter_mut().zip(brow) {
                        *x = bv.mul_add(av, *x);
                    }
                }
            }
            for (j, row) in acc.iter().enumerate() {
                c[(p0 + j) * n + o0..][..NR].copy_from_slice(row);
            }
        }
    }
    for p in 0..np {
        let o_start = if p < p_main { n_main } else { 0 };
        if o_start == n {
            continue;
        }
        let crow = &mut c[p * n + o_start..(p + 1) * n];
        for q in 0..nq {
            let av = a[p * sp + q * sq];
            for (x, bv) in crow.iter_mut().zip(&b[q * n + o_start..(q + 1) * n]) {
                *x = bv.mul_add(av, *x);
            }
        }
    }
}

/// Forward and backward with the hand kernel (same math as `grad`).
fn hand_fwd_bwd(
    m: &Mlp,
    x: &[f32],
    rows: usize,
    dout: &[f32],
    acts: &mut Vec<Vec<f32>>,
    g: &mut MlpGrad,
) {
    let layers = m.layers();
    let n = layers.len();
    acts.resize_with(n + 1, Vec::new);
    acts[0] = x.to_vec();
    for (k, l) in layers.iter().enumerate() {
        let mut y = vec![0.0f32; rows * l.fan_out];
        for row in y.chunks_exact_mut(l.fan_out) {
            row.copy_from_slice(&l.b);
        }
        hand_gemm(&mut y, &acts[k], false, rows, l.fan_in, &l.w, l.fan_out);
        if k + 1 < n {
            y.iter_mut()
                .for_each(|v| *v = caaps_core::math::fast_tanh(*v));
        }
        acts[k + 1] = y;
    }
    let mut delta = dout.to_vec();
    for k in (0..n).rev() {
        let l = &layers[k];
        for row in delta.chunks_exact(l.fan_out) {
            for (gb, d) in g.layers[k].b.iter_mut().zip(row) {
                *gb += d;
            }
        }
        hand_gemm(
            &mut g.layers[k].w,
            &acts[k],
            true,
            l.fan_in,
            rows,
            &delta,
            l.fan_out,
        );
        if k == 0 {
            break;
        }
        let mut wt = vec![0.0f32; l.fan_in * l.fan_out];
        for i in 0..l.fan_in {
            for o in 0..l.fan_out {
                wt[o * l.fan_in + i] = l.w[i * l.fan_out + o];
            }
        }
        let mut din = vec![0.0f32; rows * l.fan_in];
        hand_gemm(&mut din, &delta, false, rows, l.fan_out, &wt, l.fan_in);
        for (d, h) in din.iter_mut().zip(&acts[k]) {
            *d *= 1.0 - h * h;
        }
        delta = din;
    }
}

fn bench(c: &mut Criterion) {
    let rows = 250; // SB3 peer: 8000 frames / 32 minibatches
    for hidden in [vec![64, 64, 64], vec![64, 64]] {
        let mut m = Mlp::new(3, &hidden, 1, Activation::Tanh, Head::Gaussian);
        m.init_orthogonal(1.0, &mut rng(0));
        let x: Vec<f32> = (0..rows * 3).map(|i| (i as f32 * 0.37).sin()).collect();
        let dout: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.11).cos()).collect();
        let name = format!("{hidden:?}x{rows}");
        let mut tape = Tape::new();
        let mut g = MlpGrad::zeros_like(&m);
        c.bench_function(&format!("caaps-pg (faer) fwd+bwd {name}"), |bch| {
            bch.iter(|| {
                grad::forward(&m, black_box(&x), rows, &mut tape);
                grad::backward(&m, &mut tape, black_box(&dout), &mut g);
            })
        });
        let mut acts = Vec::new();
        c.bench_function(&format!("hand-tiled fwd+bwd {name}"), |bch| {
            bch.iter(|| hand_fwd_bwd(&m, black_box(&x), rows, black_box(&dout), &mut acts, &mut g))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
