//! Export a test terrain and query set for the SciPy peer
//! (`bench/scipy_obks_peer.py`) and time OBKS on the same queries.
//!
//! ```text
//! cargo run --release -p caaps-obks --example export_peer_case -- /tmp/obks_peer_case.json
//! ../obks-venv/bin/python caaps-obks/bench/scipy_obks_peer.py /tmp/obks_peer_case.json
//! ```

use std::time::Instant;

use caaps_obks::config::{RoverConfig, TerrainConfig};
use caaps_obks::obks::{Obks, ObksSolver};
use caaps_obks::rover::PlanarPose;
use caaps_obks::terrain::Terrain;
use rand::RngExt;
use serde_json::json;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "obks_peer_case.json".into());
    let tcfg = TerrainConfig {
        cfa: 0.07,
        size_x: 12.0,
        size_y: 12.0,
        ..TerrainConfig::default()
    };
    let terrain = Terrain::generate(&tcfg, 0.2, 42)?;
    let cfg = RoverConfig::default();
    let obks = Obks::new(&cfg)?;
    let rover = obks.rover();
    let mut rng = caaps_core::rng::rng(43);
    let mut queries = Vec::new();
    let mut times = Vec::new();
    for _ in 0..200 {
        let pose = PlanarPose::new(
            rng.random_range(2.5..9.5),
            rng.random_range(2.5..9.5),
            rng.random_range(-3.1..3.1),
        );
        let u0 = rover.plane_fit_guess(&terrain, &pose)?;
        let (lo, hi) = ObksSolver::box_around(obks.config(), &u0);
        // Best of 5 repeats per query, as the peer does.
        let mut best = f64::INFINITY;
        let mut s = None;
        for _ in 0..5 {
            let t0 = Instant::now();
            let r = obks.settle(&terrain, &pose, None)?;
            best = best.min(t0.elapsed().as_secs_f64());
            s = Some(r);
        }
        let s = s.expect("ran");
        times.push(best);
        queries.push(json!({
            "x": pose.x, "y": pose.y, "yaw": pose.yaw,
            "u0": u0, "lo": lo, "hi": hi,
            "u_rust": s.u, "converged_rust": s.converged, "iterations_rust": s.iterations,
        }));
    }
    let c = terrain.contact();
    let out = json!({
        "resolution": c.resolution(),
        "nx": c.nx(),
        "ny": c.ny(),
        "contact": c.data(),
        "wheel_radius": rover.wheel_radius(),
        "rocker_pivot": rover.rocker_pivot_body(),
        "bogie_pivot": rover.bogie_pivot_body(),
        "wheels": rover.wheels_body(),
        "tolerance": obks.config().tolerance,
        "rust_median_us": median(times.clone()) * 1e6,
        "queries": queries,
    });
    std::fs::write(&path, serde_json::to_string(&out)?)?;
    println!(
        "wrote {path}: {} queries, OBKS settle median {:.2} us/query",
        times.len(),
        median(times) * 1e6
    );
    Ok(())
}
