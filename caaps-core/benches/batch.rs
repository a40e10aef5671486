//! The roofline of the batched forward pass (issue 20): for each Pendulum
//! candidate shape and the selector, at batch 1, 16, 64 and 256, the time
//! per row and the throughput of the scalar per-row loop
//! ([`Mlp::forward`]), of [`Mlp::forward_batch`], and of the same layers
//! through faer's GEMM, as a fraction of the core's FMA peak measured in the
//! same run by a micro-benchmark.
//!
//! `cargo bench -p caaps-core --bench batch` (`BATCH_BENCH_ROUNDS=N` for more
//! rounds, default 5; `BATCH_BENCH_ONLY=sub` for the peak and the pieces of
//! a row only: each layer's `dense_batch` and faer product, the tanh, the
//! normaliser, and the networks with ReLU in place of tanh, at batch 256).
//! Results and their reading: docs/RESULTS.md, "Batched forward: the
//! roofline". A plain timing loop: every number is the median of
//! `rounds x 21` samples of about 0.1 ms each (short, so that most run
//! within one scheduler slice on a shared core), and the peak is re-measured in
//! every round, between the kernels, so that a load change on a shared
//! machine moves both alike. FLOPs follow the thesis (`2 fan_in fan_out` per
//! layer; biases, tanh and normalisation are not counted), so the fixed costs
//! show up as a lower fraction of the peak.

use std::hint::black_box;

use caaps_core::bench::{fma_flops as peak, median, time};
use caaps_core::math::{dense_batch, fast_tanh, tanh_inplace};
use caaps_core::{Activation, BatchBuf, ForwardBuf, Head, Mlp, RunningNorm, rng::rng};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// The same network through faer: per layer, the bias rows copied into the
/// output, `Y += X W` by faer's sequential `matmul`, then the activation.
struct FaerNet<'a> {
    net: &'a Mlp,
    input: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

impl<'a> FaerNet<'a> {
    fn new(net: &'a Mlp, batch: usize) -> Self {
        let w = net.max_width() * batch;
        FaerNet {
            net,
            input: vec![0.0; net.obs_dim() * batch],
            a: vec![0.0; w],
            b: vec![0.0; w],
        }
    }

    fn layer(l: &caaps_core::Layer, x: &[f32], y: &mut [f32], batch: usize) {
        for row in y.chunks_exact_mut(l.fan_out) {
            row.copy_from_slice(&l.b);
        }
        let lhs = MatRef::from_row_major_slice(x, batch, l.fan_in);
        let rhs = MatRef::from_row_major_slice(&l.w, l.fan_in, l.fan_out);
        let dst = MatMut::from_row_major_slice_mut(y, batch, l.fan_out);
        matmul(dst, Accum::Add, lhs, rhs, 1.0f32, Par::Seq);
    }

    fn forward(&mut self, obs: &[f64], out: &mut [f32]) {
        let (net, d) = (self.net, self.net.obs_dim());
        let batch = out.len() / net.out_dim();
        for (o, i) in obs.chunks_exact(d).zip(self.input.chunks_exact_mut(d)) {
            net.prepare_input(o, i);
        }
        let layers = net.layers();
        let n = layers.len();
        let (mut cur, mut nxt) = (&mut self.a, &mut self.b);
        Self::layer(
            &layers[0],
            &self.input[..batch * d],
            &mut cur[..batch * layers[0].fan_out],
            batch,
        );
        tanh_inplace(&mut cur[..batch * layers[0].fan_out]);
        for l in &layers[1..n - 1] {
            Self::layer(
                l,
                &cur[..batch * l.fan_in],
                &mut nxt[..batch * l.fan_out],
                batch,
            );
            tanh_inplace(&mut nxt[..batch * l.fan_out]);
            std::mem::swap(&mut cur, &mut nxt);
        }
        let last = &layers[n - 1];
        Self::layer(last, &cur[..batch * last.fan_in], out, batch);
    }
}

/// A network with random weights and biases and a normaliser, as a trained
/// candidate has.
fn network(obs: usize, hidden: &[usize], out: usize, head: Head) -> Mlp {
    let mut m = Mlp::new(obs, hidden, out, Activation::Tanh, head);
    m.init_normal(&mut rng(7));
    for (k, l) in m.layers_mut().iter_mut().enumerate() {
        l.b.iter_mut()
            .enumerate()
            .for_each(|(o, b)| *b = ((o + k) as f32 * 0.37).sin() * 0.1);
    }
    m.norm = Some(RunningNorm::from_stats(
        vec![0.1; obs],
        vec![2.0; obs],
        1000.0,
    ));
    m
}

struct Case {
    name: String,
    net: Mlp,
}

fn main() {
    // Criterion-style flags (`--bench`) are accepted and ignored.
    let rounds: usize = std::env::var("BATCH_BENCH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    const SAMPLES: usize = 21;
    const TARGET: f64 = 1e-4;
    let batches = [1usize, 16, 64, 256];
    let cases = vec![
        Case {
            name: "[64]".into(),
            net: network(3, &[64], 1, Head::Gaussian),
        },
        Case {
            name: "[64,64]".into(),
            net: network(3, &[64, 64], 1, Head::Gaussian),
        },
        Case {
            name: "[64,64,64]".into(),
            net: network(3, &[64, 64, 64], 1, Head::Gaussian),
        },
        Case {
            name: "selector [8] (3->8->4)".into(),
            net: network(3, &[8], 4, Head::Linear),
        },
        Case {
            name: "thesis selector [16] (3->16->4)".into(),
            net: network(3, &[16], 4, Head::Linear),
        },
    ];
    // `BATCH_BENCH_ONLY=sub`: the peak and the sub-kernels only.
    let only_sub = std::env::var("BATCH_BENCH_ONLY").is_ok_and(|v| v == "sub");
    let max_b = *batches.iter().max().expect("batches");
    let obs: Vec<f64> = (0..max_b * 3)
        .map(|k| (k as f64 * 0.731).sin() * 2.0)
        .collect();

    // Correctness first: the batched pass is the scalar one to the bit; faer
    // is close.
    for c in &cases {
        let (net, k) = (&c.net, c.net.out_dim());
        let mut out = vec![0.0f32; max_b * k];
        net.forward_batch(&obs, &mut BatchBuf::default(), &mut out);
        let mut fo = vec![0.0f32; max_b * k];
        FaerNet::new(net, max_b).forward(&obs, &mut fo);
        let mut one = vec![0.0f32; k];
        let mut worst = 0.0f32;
        for r in 0..max_b {
            net.forward(&obs[r * 3..r * 3 + 3], &mut ForwardBuf::default(), &mut one);
            for o in 0..k {
                assert_eq!(out[r * k + o].to_bits(), one[o].to_bits(), "{}", c.name);
                worst = worst.max((fo[r * k + o] - one[o]).abs());
            }
        }
        println!(
            "{}: forward_batch bit-identical to forward; faer max |diff| {worst:.1e}",
            c.name
        );
    }

    // [case][batch][method] samples of seconds per row; peak samples.
    let mut t = vec![vec![[Vec::new(), Vec::new(), Vec::new()]; batches.len()]; cases.len()];
    let mut peak_by_chains = [Vec::new(), Vec::new(), Vec::new()];
    // Sub-kernels at batch 256, for the diagnosis.
    let mut sub: Vec<(String, u64, Vec<f64>)> = Vec::new();
    for round in 0..rounds {
        let p8 = peak::<10>(SAMPLES, TARGET);
        let p12 = peak::<12>(SAMPLES, TARGET);
        let p16 = peak::<14>(SAMPLES, TARGET);
        for (k, p) in [p8, p12, p16].into_iter().enumerate() {
            peak_by_chains[k].extend(p);
        }
        for (ci, c) in cases.iter().enumerate().filter(|_| !only_sub) {
            let net = &c.net;
            let k = net.out_dim();
            for (bi, &batch) in batches.iter().enumerate() {
                let x = &obs[..batch * 3];
                let mut out = vec![0.0f32; batch * k];
                let mut fbuf = ForwardBuf::for_mlp(net);
                let s = time(
                    || {
                        for (r, o) in out.chunks_exact_mut(k).enumerate() {
                            net.forward(black_box(&x[r * 3..r * 3 + 3]), &mut fbuf, o);
                        }
                        black_box(&mut out);
                    },
                    SAMPLES,
                    TARGET,
                );
                t[ci][bi][0].extend(s.iter().map(|v| v / batch as f64));
                let mut bbuf = BatchBuf::for_mlp(net, batch);
                let s = time(
                    || {
                        net.forward_batch(black_box(x), &mut bbuf, &mut out);
                        black_box(&mut out);
                    },
                    SAMPLES,
                    TARGET,
                );
                t[ci][bi][1].extend(s.iter().map(|v| v / batch as f64));
                let mut fnet = FaerNet::new(net, batch);
                let s = time(
                    || {
                        fnet.forward(black_box(x), &mut out);
                        black_box(&mut out);
                    },
                    SAMPLES,
                    TARGET,
                );
                t[ci][bi][2].extend(s.iter().map(|v| v / batch as f64));
            }
        }
        // Sub-kernels of [64,64,64] at batch 256: each layer's dense_batch
        // and faer product alone, the tanh of one hidden layer, the
        // normaliser.
        let b = 256;
        let net = &cases[2].net;
        let mut k = 0;
        for (li, l) in net.layers().iter().enumerate().take(3) {
            if li == 2 {
                continue; // the two 64 x 64 layers are alike; keep the first
            }
            let x: Vec<f32> = (0..b * l.fan_in).map(|v| (v as f32 * 0.3).sin()).collect();
            let mut y = vec![0.0f32; b * l.fan_out];
            let s = time(
                || {
                    dense_batch(&l.w, &l.b, black_box(&x), &mut y);
                    black_box(&mut y);
                },
                SAMPLES,
                TARGET,
            );
            let flops = 2 * (l.fan_in * l.fan_out) as u64;
            push(
                &mut sub,
                k,
                format!("dense_batch {}x{}", l.fan_in, l.fan_out),
                flops,
                s,
                b,
            );
            k += 1;
            let s = time(
                || {
                    FaerNet::layer(l, black_box(&x), &mut y, b);
                    black_box(&mut y);
                },
                SAMPLES,
                TARGET,
            );
            push(
                &mut sub,
                k,
                format!("faer (bias copy + matmul) {}x{}", l.fan_in, l.fan_out),
                flops,
                s,
                b,
            );
            k += 1;
        }
        let last = &net.layers()[3];
        let x: Vec<f32> = (0..b * 64).map(|v| (v as f32 * 0.3).sin()).collect();
        let mut y = vec![0.0f32; b];
        let s = time(
            || {
                dense_batch(&last.w, &last.b, black_box(&x), &mut y);
                black_box(&mut y);
            },
            SAMPLES,
            TARGET,
        );
        push(
            &mut sub,
            k,
            "dense_batch 64x1 (output head)".into(),
            128,
            s,
            b,
        );
        k += 1;
        let mut h: Vec<f32> = (0..b * 64).map(|v| (v as f32 * 0.01).sin() * 3.0).collect();
        let s = time(
            || {
                tanh_inplace(black_box(&mut h));
                h[0] = 0.5;
            },
            SAMPLES,
            TARGET,
        );
        push(
            &mut sub,
            k,
            "tanh_inplace of 64 values (one hidden layer)".into(),
            0,
            s,
            b,
        );
        k += 1;
        // The loop `tanh_inplace` was before it went by blocks of 32: one
        // 8-lane vector at a time.
        let s = time(
            || {
                for v in black_box(&mut h).iter_mut() {
                    *v = fast_tanh(*v);
                }
                h[0] = 0.5;
            },
            SAMPLES,
            TARGET,
        );
        push(
            &mut sub,
            k,
            "tanh, one vector at a time (the old loop)".into(),
            0,
            s,
            b,
        );
        k += 1;
        // Whole networks with ReLU in place of tanh: what the layers alone
        // reach (ReLU costs next to nothing).
        for c in &cases[..3] {
            let mut relu = Mlp::new(3, c.net.hidden(), 1, Activation::Relu, Head::Gaussian);
            relu.layers_mut().clone_from_slice(c.net.layers());
            relu.norm = c.net.norm.clone();
            let mut bbuf = BatchBuf::for_mlp(&relu, b);
            let mut out = vec![0.0f32; b];
            let s = time(
                || {
                    relu.forward_batch(black_box(&obs[..b * 3]), &mut bbuf, &mut out);
                    black_box(&mut out);
                },
                SAMPLES,
                TARGET,
            );
            let name = format!("forward_batch `{}` with ReLU instead of tanh", c.name);
            push(&mut sub, k, name, relu.flops(), s, b);
            k += 1;
        }
        let mut inp = vec![0.0f32; b * 3];
        let s = time(
            || {
                for (o, i) in obs[..b * 3].chunks_exact(3).zip(inp.chunks_exact_mut(3)) {
                    net.prepare_input(black_box(o), i);
                }
                black_box(&mut inp);
            },
            SAMPLES,
            TARGET,
        );
        push(&mut sub, k, "normaliser (3 obs)".into(), 0, s, b);
        eprintln!("round {} of {rounds} done", round + 1);
    }

    // The peak: the best chain count's median.
    let by_chains: Vec<f64> = peak_by_chains.iter_mut().map(|v| median(v)).collect();
    let best = (0..3)
        .max_by(|a, b| by_chains[*a].total_cmp(&by_chains[*b]))
        .expect("three chain counts");
    let peak = by_chains[best];
    let peaks = peak_by_chains[best].clone();
    println!();
    println!(
        "FMA peak (median of {} samples, 8-lane FMAs): {:.1} GFLOP/s (10 / 12 / 14 chains: {:.1} / {:.1} / {:.1})",
        peaks.len(),
        peak / 1e9,
        by_chains[0] / 1e9,
        by_chains[1] / 1e9,
        by_chains[2] / 1e9
    );
    let q = |v: &mut Vec<f64>, f: f64| {
        v.sort_by(|a, b| a.partial_cmp(b).expect("no NaN"));
        v[((v.len() - 1) as f64 * f) as usize]
    };
    let mut pk = peaks.clone();
    println!(
        "peak samples: quartiles {:.1} / {:.1} / {:.1} GFLOP/s (spread = machine noise)",
        q(&mut pk, 0.25) / 1e9,
        q(&mut pk, 0.5) / 1e9,
        q(&mut pk, 0.75) / 1e9
    );
    println!();
    println!(
        "| shape | batch | FLOPs/row | scalar ns/row | GFLOP/s | % peak | forward_batch ns/row | GFLOP/s | % peak | faer ns/row | GFLOP/s | % peak |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (ci, c) in cases.iter().enumerate().filter(|_| !only_sub) {
        let f = c.net.flops() as f64;
        for (bi, &batch) in batches.iter().enumerate() {
            let mut row = format!("| `{}` | {batch} | {} |", c.name, c.net.flops());
            for samples in &t[ci][bi] {
                let s = median(&mut samples.clone());
                let g = f / s;
                row += &format!(
                    " {:.1} | {:.1} | {:.0}% |",
                    s * 1e9,
                    g / 1e9,
                    100.0 * g / peak
                );
            }
            println!("{row}");
        }
    }
    println!();
    println!("Sub-kernels at batch 256 (per row):");
    println!();
    println!("| kernel | ns/row | GFLOP/s | % peak |");
    println!("|---|---:|---:|---:|");
    for (name, flops, s) in &mut sub {
        let s = median(s);
        if *flops > 0 {
            let g = *flops as f64 / s;
            println!(
                "| {name} | {:.1} | {:.1} | {:.0}% |",
                s * 1e9,
                g / 1e9,
                100.0 * g / peak
            );
        } else {
            println!("| {name} | {:.1} | | |", s * 1e9);
        }
    }
}

/// Adds the per-row samples `s` (of a batch of `b`) to sub-kernel `k`.
fn push(
    sub: &mut Vec<(String, u64, Vec<f64>)>,
    k: usize,
    name: String,
    flops: u64,
    s: Vec<f64>,
    b: usize,
) {
    if sub.len() <= k {
        sub.push((name, flops, Vec::new()));
    }
    sub[k].2.extend(s.iter().map(|v| v / b as f64));
}
