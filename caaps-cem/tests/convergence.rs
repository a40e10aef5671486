//! Convergence on standard test functions within a stated budget.
//!
//! The functions are noise-free and maximised as their negation; the
//! optimum value is 0. Budgets are counted in fitness evaluations
//! (samples x epochs); three seeds each.

use caaps_cem::{Cem, CemConfig, EliteWeights, NoiseSchedule};
use caaps_core::{BlackBox, Executor, FnObjective, SerialEvaluator};

/// Sphere centred at 0.5 (so the initial mean 0 is not the answer).
fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| (v - 0.5) * (v - 0.5)).sum()
}

/// Rosenbrock's banana, minimum 0 at (1, ..., 1).
fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

/// Runs CEM and returns `f` at the returned solution.
fn solve(config: CemConfig, dim: usize, f: fn(&[f64]) -> f64, seed: u64) -> f64 {
    let objective = FnObjective::new(dim, move |x: &[f64], _| -f(x));
    let cem = Cem::new(config).unwrap();
    let keep = cem.clone();
    let out = Executor::new(cem, seed)
        .run(&BlackBox::new(&objective, &SerialEvaluator))
        .unwrap();
    f(keep.solution(&out.state))
}

#[test]
fn sphere_10d_plain_algorithm_2() {
    // 100 samples x 60 epochs = 6000 evaluations, 20% elites, Table A.2's
    // initial variance 10.
    for seed in 0..3 {
        let v = solve(
            CemConfig::default().samples(100).elites(20).epochs(60),
            10,
            sphere,
            seed,
        );
        assert!(v < 1e-12, "seed {seed}: f(mean) = {v:e}");
    }
}

#[test]
fn sphere_10d_with_every_sampling_option() {
    // Same budget with sepCEM's log weights, antithetic pairs, elitism,
    // best-so-far and common random numbers (the noise option is for
    // problems like Rosenbrock below: on the sphere it only adds a floor to
    // the precision).
    for seed in 0..3 {
        let cfg = CemConfig::default()
            .samples(100)
            .elites(20)
            .epochs(60)
            .weights(EliteWeights::Log)
            .antithetic(true)
            .elitism(true)
            .keep_best(true)
            .common_random_numbers(true);
        let v = solve(cfg, 10, sphere, seed);
        assert!(v < 1e-10, "seed {seed}: f(best) = {v:e}");
    }
}

#[test]
fn rosenbrock_2d_needs_the_noise() {
    // Plain CEM collapses its variance before it has followed the curved
    // valley (Szita & Lorincz's motivation for the noise): with 200 x 150
    // = 30000 evaluations it stalls far from the optimum...
    for seed in 0..3 {
        let v = solve(
            CemConfig::default().samples(200).elites(20).epochs(150),
            2,
            rosenbrock,
            seed,
        );
        assert!(v > 1e-2, "seed {seed}: plain CEM got to {v:e}");
    }
    // ...while log weights and a decaying noise reach it with half that
    // budget: 100 x 150 = 15000 evaluations.
    for seed in 0..3 {
        let cfg = CemConfig::default()
            .samples(100)
            .elites(20)
            .epochs(150)
            .weights(EliteWeights::Log)
            .noise(Some(NoiseSchedule::Exponential {
                start: 1e-2,
                limit: 1e-8,
                tau: 0.95,
            }));
        let v = solve(cfg, 2, rosenbrock, seed);
        assert!(v < 1e-5, "seed {seed}: f(mean) = {v:e}");
    }
}

#[test]
fn rosenbrock_4d() {
    // 100 samples x 600 epochs = 60000 evaluations; a diagonal Gaussian
    // follows the 4-D valley slowly, so the bar is lower than in 2-D.
    for seed in 0..3 {
        let cfg = CemConfig::default()
            .samples(100)
            .elites(20)
            .epochs(600)
            .weights(EliteWeights::Log)
            .var_floor(1e-10)
            .noise(Some(NoiseSchedule::Exponential {
                start: 1e-2,
                limit: 0.0,
                tau: 0.98,
            }));
        let v = solve(cfg, 4, rosenbrock, seed);
        assert!(v < 2e-3, "seed {seed}: f(mean) = {v:e}");
    }
}
