//! ACE is conservative with respect to OBKS.

use caaps_obks::ace::Ace;
use caaps_obks::config::{RoverConfig, TerrainConfig};
use caaps_obks::obks::Obks;
use caaps_obks::rover::PlanarPose;
use caaps_obks::terrain::Terrain;
use proptest::prelude::*;

fn random_terrain(cfa: f64, slope: f64, seed: u64) -> Terrain {
    let cfg = TerrainConfig {
        cfa,
        size_x: 8.0,
        size_y: 8.0,
        slope_deg: slope,
        ..TerrainConfig::default()
    };
    Terrain::generate(&cfg, 0.2, seed).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn ace_never_calls_safe_what_obks_settles_unsafe(
        cfa in 0.0f64..0.2,
        slope in 0.0f64..12.0,
        seed in 0u64..1_000_000,
        poses in proptest::collection::vec((2.2f64..5.8, 2.2f64..5.8, -3.2f64..3.2), 8),
    ) {
        let cfg = RoverConfig::default();
        let ace = Ace::new(&cfg).unwrap();
        let obks = Obks::new(&cfg).unwrap();
        let t = random_terrain(cfa, slope, seed);
        let maps = ace.prepare(&t);
        for &(x, y, yaw) in &poses {
            let pose = PlanarPose::new(x, y, yaw);
            let a = ace.check(&t, &maps, &pose).unwrap();
            let o = obks.check(&t, &pose, None).unwrap();
            if a.verdict.safe {
                prop_assert!(o.verdict.safe, "ACE safe, OBKS unsafe at {pose:?}: ace {a:?} obks {o:?}");
            }
        }
    }
}

/// Not an assertion on a number from the thesis: prints the false-rejection
/// rate by CFA (ACE unsafe while OBKS safe, over OBKS-safe poses) and checks
/// only that ACE is not vacuous on easy ground.
#[test]
fn false_rejection_rate_by_cfa() {
    let cfg = RoverConfig::default();
    let ace = Ace::new(&cfg).unwrap();
    let obks = Obks::new(&cfg).unwrap();
    let mut rng = caaps_core::rng::rng(7);
    use rand::RngExt;
    for (ci, cfa) in [0.01, 0.05, 0.10, 0.20].into_iter().enumerate() {
        let (mut obks_safe, mut false_rej, mut ace_safe, mut n) = (0, 0, 0, 0);
        for m in 0..3 {
            let t = random_terrain(cfa, 0.0, 100 * ci as u64 + m);
            let maps = ace.prepare(&t);
            for _ in 0..40 {
                let pose = PlanarPose::new(
                    rng.random_range(2.2..5.8),
                    rng.random_range(2.2..5.8),
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                );
                let a = ace.check(&t, &maps, &pose).unwrap().verdict.safe;
                let o = obks.check(&t, &pose, None).unwrap().verdict.safe;
                n += 1;
                ace_safe += a as usize;
                obks_safe += o as usize;
                false_rej += (o && !a) as usize;
                assert!(!a || o);
            }
        }
        eprintln!(
            "cfa {:>4.0}%: n {n}, OBKS safe {obks_safe}, ACE safe {ace_safe}, false-rejection rate {:.2}",
            cfa * 100.0,
            false_rej as f64 / obks_safe.max(1) as f64
        );
        if cfa <= 0.01 {
            assert!(
                ace_safe * 2 > n,
                "ACE should pass most poses on near-flat ground"
            );
        }
    }
}
