//! Settling-solver tests: exact poses on hand-computable terrain, bounds and
//! monotone cost (property tests), typed errors.

use caaps_obks::config::{RoverConfig, StepStrategy, TerrainConfig};
use caaps_obks::error::ObksError;
use caaps_obks::obks::{HistoryObserver, Obks};
use caaps_obks::rover::{PlanarPose, U_BOGIE_L, U_BOGIE_R, U_DELTA, U_PITCH, U_ROLL, U_Z};
use caaps_obks::terrain::{HeightMap, Terrain};
use proptest::prelude::*;

fn obks(step: StepStrategy) -> Obks {
    let mut cfg = RoverConfig::default();
    cfg.obks.step = step;
    Obks::new(&cfg).unwrap()
}

const STEPS: [StepStrategy; 2] = [StepStrategy::Projected, StepStrategy::BoxQp];

#[test]
fn flat_ground_gives_zero_angles_and_exact_height() {
    let h0 = 0.37;
    let raw = HeightMap::flat(161, 161, 0.05, h0).unwrap();
    let t = Terrain::from_height_map(raw, 0.2).unwrap();
    for step in STEPS {
        let o = obks(step);
        for yaw in [0.0, 0.6, -2.0, 3.1] {
            let s = o.settle(&t, &PlanarPose::new(4.0, 4.0, yaw), None).unwrap();
            assert!(s.converged);
            for k in [U_ROLL, U_PITCH, U_DELTA, U_BOGIE_L, U_BOGIE_R] {
                assert!(
                    s.u[k].abs() < 1e-9,
                    "{step:?} yaw {yaw}: u[{k}] = {}",
                    s.u[k]
                );
            }
            assert!((s.u[U_Z] - (h0 + 0.263)).abs() < 1e-9, "z = {}", s.u[U_Z]);
        }
    }
}

/// Closed form for a symmetric step, from the side-plane triangles (a
/// different route from the solver's forward kinematics): returns (pitch,
/// bogie, z). Rover at the origin of a flat ground at 0; `front_h` under both
/// front wheels, `rear_h` under both rear wheels, middle wheels at 0.
fn hand_settle(front_h: f64, rear_h: f64) -> (f64, f64, f64) {
    let rw = 0.263;
    // Bogie: middle -> rear offset (-1.075, 0): z_r - z_m = 1.075 sin(kb).
    let kb = (rear_h / 1.075f64).asin();
    // Bogie pivot from the middle wheel, offset (-0.45, 0.4).
    let zb = rw + 0.45 * kb.sin() + 0.4 * kb.cos();
    // Rocker: bogie pivot -> front wheel offset (1.635, -0.4):
    // z_f - z_B = -1.635 sin(kr) - 0.4 cos(kr).
    let zf = rw + front_h;
    let (a, b) = (1.635f64, 0.4f64);
    let l = a.hypot(b);
    let psi = b.atan2(a);
    let kr = ((zb - zf) / l).asin() - psi;
    // Rocker pivot from the front wheel, offset (-0.881, 0.63); body origin
    // from the pivot: z = z_P + sin(p) 0.304 - cos(p) 0.63.
    let zp = zf + 0.881 * kr.sin() + 0.63 * kr.cos();
    let z = zp + kr.sin() * 0.304 - kr.cos() * 0.63;
    (kr, kb - kr, z)
}

fn step_terrain(front_h: f64, rear_h: f64) -> Terrain {
    // Rover at (5, 5) heading +x: front wheels near x = 6.19, rear near 3.93.
    let raw = HeightMap::from_fn(201, 201, 0.05, |x, _| {
        if x > 5.6 {
            front_h
        } else if x < 4.5 {
            rear_h
        } else {
            0.0
        }
    })
    .unwrap();
    Terrain::from_height_map(raw, 0.2).unwrap()
}

#[test]
fn block_under_rear_wheels_gives_hand_computed_bogie_angle() {
    let h = 0.12;
    let t = step_terrain(0.0, h);
    let (pitch, bogie, z) = hand_settle(0.0, h);
    for step in STEPS {
        let s = obks(step)
            .settle(&t, &PlanarPose::new(5.0, 5.0, 0.0), None)
            .unwrap();
        assert!(s.converged, "{s:?}");
        let tol = 1e-3;
        assert!(
            (s.u[U_PITCH] - pitch).abs() < tol,
            "pitch {} vs {pitch}",
            s.u[U_PITCH]
        );
        assert!(
            (s.u[U_BOGIE_L] - bogie).abs() < tol,
            "bogie {} vs {bogie}",
            s.u[U_BOGIE_L]
        );
        assert!((s.u[U_BOGIE_R] - bogie).abs() < tol);
        assert!(s.u[U_ROLL].abs() < tol && s.u[U_DELTA].abs() < tol);
        assert!((s.u[U_Z] - z).abs() < 0.01, "z {} vs {z}", s.u[U_Z]);
        // Rear raised: the bogie rotates nose-down, a positive angle.
        assert!(bogie > 0.05);
    }
}

#[test]
fn block_under_front_wheels_gives_hand_computed_rocker_angle() {
    let h = 0.2;
    let t = step_terrain(h, 0.0);
    let (pitch, bogie, z) = hand_settle(h, 0.0);
    for step in STEPS {
        let s = obks(step)
            .settle(&t, &PlanarPose::new(5.0, 5.0, 0.0), None)
            .unwrap();
        assert!(s.converged, "{s:?}");
        assert!(
            (s.u[U_PITCH] - pitch).abs() < 1e-3,
            "pitch {} vs {pitch}",
            s.u[U_PITCH]
        );
        assert!((s.u[U_BOGIE_L] - bogie).abs() < 1e-3);
        assert!((s.u[U_Z] - z).abs() < 0.01);
        assert!(pitch < -0.05, "nose up is negative pitch: {pitch}");
    }
}

#[test]
fn block_under_one_wheel_tilts_that_side_and_settles() {
    // A single raised pad under the left middle wheel only.
    let raw = HeightMap::from_fn(201, 201, 0.05, |x, y| {
        if (x - 5.0).abs() < 0.35 && (y - 6.1845).abs() < 0.35 {
            0.15
        } else {
            0.0
        }
    })
    .unwrap();
    let t = Terrain::from_height_map(raw, 0.2).unwrap();
    for step in STEPS {
        let s = obks(step)
            .settle(&t, &PlanarPose::new(5.0, 5.0, 0.0), None)
            .unwrap();
        assert!(s.converged, "{s:?}");
        assert!(s.max_residual() < 0.01);
        // The left bogie rotates nose-up (middle wheel raised) and the
        // differential lets the left rocker follow.
        assert!(s.u[U_BOGIE_L] < -0.02 && s.u[U_BOGIE_R].abs() < s.u[U_BOGIE_L].abs());
        assert!(s.u[U_ROLL] > 0.0);
    }
}

#[test]
fn typed_errors_for_bad_inputs() {
    let o = obks(StepStrategy::Projected);
    // NaN in the map.
    let mut d = vec![0.0; 161 * 161];
    d[500] = f64::NAN;
    assert!(matches!(
        HeightMap::new(161, 161, 0.05, d),
        Err(ObksError::NonFiniteHeight { .. })
    ));
    // Pose off the map.
    let t = Terrain::from_height_map(HeightMap::flat(161, 161, 0.05, 0.0).unwrap(), 0.2).unwrap();
    assert!(matches!(
        o.settle(&t, &PlanarPose::new(7.5, 4.0, 0.0), None),
        Err(ObksError::OffMap { .. })
    ));
    assert!(matches!(
        o.settle(&t, &PlanarPose::new(f64::NAN, 4.0, 0.0), None),
        Err(ObksError::NonFinitePose { name: "x", .. })
    ));
    // Map smaller than the rover.
    let small = Terrain::from_height_map(HeightMap::flat(41, 41, 0.05, 0.0).unwrap(), 0.2).unwrap();
    assert!(matches!(
        o.settle(&small, &PlanarPose::new(1.0, 1.0, 0.0), None),
        Err(ObksError::MapTooSmall { .. })
    ));
    let ace = caaps_obks::ace::Ace::new(&RoverConfig::default()).unwrap();
    let maps = ace.prepare(&small);
    assert!(matches!(
        ace.check(&small, &maps, &PlanarPose::new(1.0, 1.0, 0.0)),
        Err(ObksError::MapTooSmall { .. })
    ));
    let maps = ace.prepare(&t);
    assert!(matches!(
        ace.check(&t, &maps, &PlanarPose::new(0.5, 4.0, 0.0)),
        Err(ObksError::OffMap { .. })
    ));
}

#[test]
fn warm_start_converges_in_fewer_iterations() {
    let cfg = TerrainConfig {
        cfa: 0.1,
        size_x: 10.0,
        size_y: 10.0,
        ..TerrainConfig::default()
    };
    let t = Terrain::generate(&cfg, 0.2, 21).unwrap();
    let o = obks(StepStrategy::Projected);
    let (mut cold, mut warm) = (0, 0);
    let mut prev = None;
    for k in 0..20 {
        let pose = PlanarPose::new(3.0 + 0.25 * k as f64, 5.0, 0.0);
        let c = o.settle(&t, &pose, None).unwrap();
        let w = o.settle(&t, &pose, prev).unwrap();
        cold += c.iterations;
        warm += w.iterations;
        prev = Some(w.u);
    }
    assert!(warm <= cold, "warm {warm} cold {cold}");
}

fn random_terrain(cfa: f64, seed: u64) -> Terrain {
    let cfg = TerrainConfig {
        cfa,
        size_x: 8.0,
        size_y: 8.0,
        ..TerrainConfig::default()
    };
    Terrain::generate(&cfg, 0.2, seed).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn iterates_stay_in_bounds_and_cost_never_rises(
        cfa in 0.0f64..0.25,
        seed in 0u64..1_000_000,
        poses in proptest::collection::vec((2.2f64..5.8, 2.2f64..5.8, -3.2f64..3.2), 4),
    ) {
        let t = random_terrain(cfa, seed);
        for step in STEPS {
            let o = obks(step);
            for &(x, y, yaw) in &poses {
                let obs = HistoryObserver::default();
                let records = obs.records.clone();
                let s = o.settle_observed(&t, &PlanarPose::new(x, y, yaw), None, Some(obs)).unwrap();
                let recs = records.lock().unwrap();
                prop_assert!(!recs.is_empty());
                for w in recs.windows(2) {
                    prop_assert!(w[1].cost <= w[0].cost, "{step:?}: cost rose {} -> {}", w[0].cost, w[1].cost);
                }
                for r in recs.iter() {
                    for i in 0..6 {
                        prop_assert!(r.u[i] >= s.lo[i] && r.u[i] <= s.hi[i], "{step:?}: u[{i}] = {} outside [{}, {}]", r.u[i], s.lo[i], s.hi[i]);
                    }
                }
            }
        }
    }
}
