//! ACE is conservative with respect to OBKS.

use caaps_obks::ace::Ace;
use caaps_obks::config::{RoverConfig, TerrainConfig};
use caaps_obks::obks::Obks;
use caaps_obks::planner::{AceObksChecker, SafetyChecker};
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
        poses in proptest::collection::vec((2.3f64..5.7, 2.3f64..5.7, -3.2f64..3.2), 8),
    ) {
        let cfg = RoverConfig::default();
        let ace = Ace::new(&cfg).unwrap();
        let obks = Obks::new(&cfg).unwrap();
        let t = random_terrain(cfa, slope, seed);
        let maps = ace.prepare(&t);
        let mut cascade = AceObksChecker::new(&cfg).unwrap();
        cascade.prepare(&t).unwrap();
        for &(x, y, yaw) in &poses {
            let pose = PlanarPose::new(x, y, yaw);
            let a = ace.check(&t, &maps, &pose).unwrap();
            let o = obks.check(&t, &pose, None).unwrap();
            // A pose OBKS cannot settle (a stall, no joint at a bound) has
            // no settled verdict to be sound against; see the sweep below.
            if a.verdict.safe && !o.unsettled() {
                prop_assert!(o.verdict.safe, "ACE safe, OBKS unsafe at {pose:?}: ace {a:?} obks {o:?}");
            }
            // The square boxes alone are sound too, and call no pose safe
            // that the whole of ACE rejects.
            let sq = ace.check_square(&t, &maps, &pose).unwrap();
            prop_assert!(!sq.verdict.safe || a.verdict.safe, "square safe, ACE unsafe at {pose:?}");
            // The cascade judges as OBKS does (from a cold start, as here).
            cascade.begin_path();
            let c = cascade.check(&t, &pose).unwrap();
            if !o.unsettled() {
                prop_assert_eq!(c.safe, o.verdict.safe, "cascade against OBKS at {:?}", pose);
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
                    rng.random_range(2.3..5.7),
                    rng.random_range(2.3..5.7),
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

/// The soundness sweep: random poses on generated maps at every thesis CFA
/// level (and on slopes), each checked by both; ACE must never call safe a
/// pose that OBKS settles unsafe (a pose OBKS cannot settle, a solver stall
/// with no joint at a bound, is counted apart and printed, see
/// `ObksReport::unsettled`). The CI budget is small; the full count of
/// docs/RESULTS.md is
/// `CAAPS_ACE_SWEEP_POSES=100000 cargo test --release -p caaps-obks --test ace sweep`.
/// Also checks that [`Ace::crossed_terms`] agrees with the verdict: a pose is
/// safe exactly when no term crosses its limit.
#[test]
fn sweep_finds_no_unsound_pose_at_any_cfa() {
    use caaps_obks::ace::ACE_TERMS;
    let total: usize = std::env::var("CAAPS_ACE_SWEEP_POSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1600);
    let cfas = caaps_obks::experiments::THESIS_CFAS;
    let per_map = 100;
    let maps = total.div_ceil(per_map);
    let cfg = RoverConfig::default();
    let ace = Ace::new(&cfg).unwrap();
    let obks = Obks::new(&cfg).unwrap();
    let mut rng = caaps_core::rng::rng(20_261_220);
    use rand::RngExt;
    let (mut n, mut unsound, mut obks_safe, mut ace_safe, mut unsettled) = (0, 0, 0, 0, 0);
    let mut crossed_when_rejected = [0usize; ACE_TERMS.len()];
    for m in 0..maps {
        let cfa = cfas[m % cfas.len()];
        let slope = if m % 3 == 2 { 8.0 } else { 0.0 };
        let t = random_terrain(cfa, slope, 1_000 + m as u64);
        let maps = ace.prepare(&t);
        for _ in 0..per_map.min(total - n) {
            let pose = PlanarPose::new(
                rng.random_range(2.3..5.7),
                rng.random_range(2.3..5.7),
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            );
            let a = ace.check(&t, &maps, &pose).unwrap();
            let orep = obks.check(&t, &pose, None).unwrap();
            let o = orep.verdict.safe;
            let crossed = ace.crossed_terms(&a);
            assert_eq!(
                a.verdict.safe,
                !crossed.iter().any(|&c| c),
                "terms {crossed:?} against verdict {:?}",
                a.verdict
            );
            for (k, &c) in crossed.iter().enumerate() {
                crossed_when_rejected[k] += c as usize;
            }
            n += 1;
            ace_safe += a.verdict.safe as usize;
            obks_safe += o as usize;
            if a.verdict.safe && !o {
                if orep.unsettled() {
                    unsettled += 1;
                    eprintln!("OBKS could not settle at cfa {cfa} map {m}: {pose:?}");
                } else {
                    unsound += 1;
                    eprintln!("unsound at cfa {cfa} map {m}: {pose:?}");
                }
            }
        }
    }
    eprintln!(
        "{n} poses over {maps} maps: OBKS safe {obks_safe}, ACE safe {ace_safe}, unsound {unsound}, \
         ACE safe where OBKS could not settle {unsettled}, terms crossed {crossed_when_rejected:?}"
    );
    assert_eq!(n, total);
    assert_eq!(unsound, 0, "{unsound} poses ACE calls safe and OBKS unsafe");
    // Not vacuous: both verdicts occur, so the sweep exercised both sides.
    assert!(
        ace_safe > 0 && ace_safe < n,
        "ACE safe on {ace_safe} of {n}"
    );
}
