//! Forward-pass time of the four thesis candidate shapes and the selector.
//!
//! `cargo bench -p caaps-core --bench mlp`; GFLOP/s = FLOPs / time.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

use caaps_core::{Activation, ForwardBuf, Head, Mlp, MlpSelector, Selector, rng::rng};

fn bench(c: &mut Criterion) {
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    // Hopper-sized (15 obs, 3 actions, the thesis' FLOPs) and Pendulum (3, 1).
    for (obs, act) in [(15usize, 3usize), (3, 1)] {
        for h in shapes {
            let mut m = Mlp::new(obs, h, act, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut rng(0));
            let mut buf = ForwardBuf::for_mlp(&m);
            let mut out = vec![0.0f32; act];
            let x: Vec<f64> = (0..obs).map(|i| (i as f64 * 0.3).sin()).collect();
            let name = format!("mlp obs{obs} act{act} {h:?} ({} FLOPs)", m.flops());
            c.bench_function(&name, |b| {
                b.iter(|| {
                    m.forward(black_box(&x), &mut buf, &mut out);
                    black_box(out[0])
                })
            });
        }
    }
    let mut v: Vec<f32> = (0..64).map(|i| (i as f32 - 32.0) * 0.1).collect();
    c.bench_function("kernel tanh x64", |b| {
        b.iter(|| {
            caaps_core::math::tanh_inplace(black_box(&mut v));
            v[0] += 0.001;
        })
    });
    let w: Vec<f32> = (0..64 * 64)
        .map(|i| ((i * 13 % 17) as f32 - 8.0) * 0.01)
        .collect();
    let bias = vec![0.1f32; 64];
    let x: Vec<f32> = (0..64).map(|i| i as f32 * 0.01).collect();
    let mut y = vec![0.0f32; 64];
    c.bench_function("kernel dense 64x64", |b| {
        b.iter(|| {
            caaps_core::math::dense(black_box(&w), &bias, black_box(&x), &mut y);
            black_box(y[0])
        })
    });
    let mut s = MlpSelector::thesis(3, 4);
    let p: Vec<f64> = (0..s.num_params())
        .map(|i| ((i * 7) as f64).sin())
        .collect();
    s.set_params_flat(&p).unwrap();
    let mut buf = ForwardBuf::default();
    let mut sc = vec![0.0f32; 4];
    c.bench_function(&format!("selector obs3 K4 ({} FLOPs)", s.flops()), |b| {
        b.iter(|| {
            s.scores(black_box(&[0.1, 0.2, 0.3]), &mut buf, &mut sc);
            black_box(sc[0])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
