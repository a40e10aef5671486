//! Per-query cost of the two checkers, the two step strategies and the
//! three 6x6 linear-solve backends.
//!
//! Each benchmark iteration is one query (cycling through a fixed query
//! set), so criterion's per-iteration median is the median per query.

use std::hint::black_box;

use caaps_obks::ace::Ace;
use caaps_obks::config::{LinearSolver, RoverConfig, StepStrategy, TerrainConfig};
use caaps_obks::obks::{Obks, solve_spd};
use caaps_obks::rover::PlanarPose;
use caaps_obks::terrain::Terrain;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::RngExt;

fn setup() -> (Terrain, Vec<PlanarPose>) {
    let cfg = TerrainConfig {
        cfa: 0.07,
        size_x: 12.0,
        size_y: 12.0,
        ..TerrainConfig::default()
    };
    let t = Terrain::generate(&cfg, 0.2, 42).unwrap();
    let mut rng = caaps_core::rng::rng(43);
    let poses = (0..256)
        .map(|_| {
            PlanarPose::new(
                rng.random_range(2.5..9.5),
                rng.random_range(2.5..9.5),
                rng.random_range(-3.1..3.1),
            )
        })
        .collect();
    (t, poses)
}

fn bench(c: &mut Criterion) {
    let (t, poses) = setup();
    let mut g = c.benchmark_group("per_query");
    for (name, step, lin) in [
        (
            "obks_settle_projected_fixed6",
            StepStrategy::Projected,
            LinearSolver::Fixed6,
        ),
        (
            "obks_settle_projected_faer",
            StepStrategy::Projected,
            LinearSolver::Faer,
        ),
        (
            "obks_settle_projected_nalgebra",
            StepStrategy::Projected,
            LinearSolver::Nalgebra,
        ),
        (
            "obks_settle_boxqp",
            StepStrategy::BoxQp,
            LinearSolver::Fixed6,
        ),
    ] {
        let mut cfg = RoverConfig::default();
        cfg.obks.step = step;
        cfg.obks.linear_solver = lin;
        let o = Obks::new(&cfg).unwrap();
        let mut i = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % poses.len();
                black_box(o.settle(&t, &poses[i], None).unwrap())
            })
        });
    }
    let cfg = RoverConfig::default();
    let o = Obks::new(&cfg).unwrap();
    let mut i = 0;
    g.bench_function("obks_check_default", |b| {
        b.iter(|| {
            i = (i + 1) % poses.len();
            black_box(o.check(&t, &poses[i], None).unwrap())
        })
    });
    let ace = Ace::new(&cfg).unwrap();
    let maps = ace.prepare(&t);
    let mut i = 0;
    g.bench_function("ace_check", |b| {
        b.iter(|| {
            i = (i + 1) % poses.len();
            black_box(ace.check(&t, &maps, &poses[i]).unwrap())
        })
    });
    g.finish();

    let mut g = c.benchmark_group("linear_solve_6x6");
    let mut m = [[0.0; 6]; 6];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = 1.0 / (1.0 + i as f64 + j as f64);
        }
        row[i] += 1.0;
    }
    let rhs = [1.0, -2.0, 0.5, 3.0, 0.0, 1.5];
    for (name, be) in [
        ("fixed6", LinearSolver::Fixed6),
        ("faer", LinearSolver::Faer),
        ("nalgebra", LinearSolver::Nalgebra),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| black_box(solve_spd(be, black_box(&m), black_box(&rhs))))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("per_map");
    g.sample_size(10);
    g.bench_function("ace_prepare_12m", |b| b.iter(|| black_box(ace.prepare(&t))));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2)).sample_size(30);
    targets = bench
}
criterion_main!(benches);
