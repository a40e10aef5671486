//! Times ACE and OBKS checks on one generated 30 m map at a given CFA, each
//! checker in a loop of its own over the same random poses (warm caches),
//! and prints the mean per check: ACE's on its square-box path, its extra
//! cost when the oriented boxes bound a pose again, OBKS's, and the ratios
//! to OBKS that the flight cost model uses (`config::PlanningCostModel`;
//! docs/RESULTS.md, "Rover study", gives the runs behind its defaults).
//!
//! ```text
//! cargo run --release -p caaps-obks --example ace_speed -- [CFA] [POSES]
//! ```

use std::time::Instant;

use caaps_obks::ace::Ace;
use caaps_obks::config::{RoverConfig, TerrainConfig};
use caaps_obks::obks::Obks;
use caaps_obks::rover::PlanarPose;
use caaps_obks::terrain::Terrain;
use rand::RngExt;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let cfa: f64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(0.07);
    let n: usize = args
        .next()
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(20_000);
    let cfg = RoverConfig::default();
    let tcfg = TerrainConfig {
        cfa,
        ..TerrainConfig::default()
    };
    let terrain = Terrain::generate(&tcfg, cfg.geometry.contact_patch_radius, 5)?;
    let ace = Ace::new(&cfg)?;
    let obks = Obks::new(&cfg)?;
    let mut rng = caaps_core::rng::rng(9);
    let poses: Vec<PlanarPose> = (0..n)
        .map(|_| {
            PlanarPose::new(
                rng.random_range(3.0..27.0),
                rng.random_range(3.0..27.0),
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            )
        })
        .collect();
    // The filters' time in OBKS checks: 15 rounds of one preparation beside
    // 300 OBKS checks, the median of the rounds' ratios (the machine is
    // shared; a round's two timings see the same load).
    let mut ratios = Vec::new();
    let mut prepares = Vec::new();
    for r in 0..15 {
        let t0 = Instant::now();
        std::hint::black_box(ace.prepare(&terrain));
        let prepare = t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        for p in poses.iter().cycle().skip(300 * r).take(300) {
            std::hint::black_box(obks.check(&terrain, p, None)?);
        }
        ratios.push(prepare / (t0.elapsed().as_secs_f64() / 300.0));
        prepares.push(prepare);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (prepare, prepare_checks) = (median(&mut prepares), median(&mut ratios));
    let maps = ace.prepare(&terrain);
    let (mut t_square, mut n_square, mut t_scan, mut n_scan, mut safe_a) = (0.0, 0, 0.0, 0, 0);
    for p in &poses {
        let t0 = Instant::now();
        let rep = ace.check(&terrain, &maps, p)?;
        let t = t0.elapsed().as_secs_f64();
        safe_a += rep.verdict.safe as usize;
        if rep.scanned {
            t_scan += t;
            n_scan += 1;
        } else {
            t_square += t;
            n_square += 1;
        }
    }
    let t0 = Instant::now();
    let mut safe_o = 0;
    for p in &poses {
        safe_o += obks.check(&terrain, p, None)?.verdict.safe as usize;
    }
    let to = t0.elapsed().as_secs_f64() / n as f64;
    let square = t_square / n_square.max(1) as f64;
    let scan = t_scan / n_scan.max(1) as f64;
    println!(
        "cfa {:.0} %: ACE square path {:.2} us ({n_square} checks), scanned {:.2} us ({n_scan} checks, extra {:.2} us), {safe_a} safe; \
         OBKS {:.2} us ({safe_o} safe); ratios to OBKS: square {:.3}, extra scan {:.3}; ACE prepare {:.1} ms, {:.0} OBKS checks (medians of 15 rounds)",
        100.0 * cfa,
        1e6 * square,
        1e6 * scan,
        1e6 * (scan - square),
        1e6 * to,
        square / to,
        (scan - square) / to,
        1e3 * prepare,
        prepare_checks
    );
    Ok(())
}
