//! Tiny runs of the experiments and their writers; config rejections.

use caaps_obks::config::*;
use caaps_obks::error::ObksError;
use caaps_obks::experiments::*;

fn tiny_terrain() -> TerrainConfig {
    TerrainConfig {
        size_x: 10.0,
        size_y: 8.0,
        resolution: 0.1,
        ..TerrainConfig::default()
    }
}

/// The field a config rejection names (panics on anything else).
fn config_field<T>(r: Result<T, ObksError>) -> String {
    match r {
        Err(ObksError::Config(c)) => c.field,
        Err(other) => panic!("expected a config rejection, got {other}"),
        Ok(_) => panic!("expected a config rejection, got acceptance"),
    }
}

#[test]
fn placement_runs_and_writes_tables_and_plots() {
    let cfg = PlacementConfig {
        cfas: vec![0.02, 0.15],
        maps_per_cfa: 1,
        poses_per_map: 12,
        terrain: tiny_terrain(),
        ..PlacementConfig::default()
    };
    let mut calls = 0;
    let r = run_placement(&cfg, &mut |_| calls += 1).unwrap();
    assert!(calls >= 2);
    assert_eq!(r.rows.len(), 4);
    assert_eq!(r.maps.len(), 2);
    for row in &r.rows {
        if let Some(u) = row.unsound {
            assert_eq!(u, 0, "ACE must be conservative");
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let files = write_placement(&r, dir.path()).unwrap();
    // Table and JSON, and the figure (SVG, PNG) with `plots`.
    assert_eq!(files.len(), if cfg!(feature = "plots") { 4 } else { 2 });
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 0, "{f:?}");
    }
    let back: PlacementResult =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("placement.json")).unwrap())
            .unwrap();
    assert_eq!(back, r);
}

#[test]
fn traverse_runs_and_records_features_and_outcomes() {
    let cfg = TraverseConfig {
        cfas: vec![0.01, 0.05],
        maps_per_cfa: 1,
        terrain: tiny_terrain(),
        planner: PlannerConfig {
            headings: 3,
            curvatures: 3,
            goal_distance: 4.0,
            ..PlannerConfig::default()
        },
        ..TraverseConfig::default()
    };
    let r = run_traverse(&cfg, &mut |_| {}).unwrap();
    assert_eq!(r.maps.len(), 2);
    for m in &r.maps {
        // ACE, OBKS and the ACE>OBKS cascade.
        assert_eq!(m.runs.len(), 3);
        assert!(m.features.rocks_per_100m2 >= 0.0);
        // On this easy ground the cascade finds OBKS's path: the same
        // checks, the same ending, with OBKS run only on the poses ACE's
        // square boxes do not pass. (On rocky ground the two can part: OBKS
        // warm-starts from the previous pose it settled, which the cascade
        // skips when ACE passes a pose, and a warm start can settle a pose
        // differently.)
        let (obks, cascade) = (&m.runs[1], &m.runs[2]);
        assert_eq!(
            (cascade.success, cascade.pose_checks, cascade.cycles),
            (obks.success, obks.pose_checks, obks.cycles)
        );
        assert!(cascade.scans <= cascade.pose_checks);
    }
    // Near-flat ground: every checker reaches the goal.
    assert!(
        r.maps[0].runs.iter().all(|run| run.success),
        "{:?}",
        r.maps[0].runs
    );
    let dir = tempfile::tempdir().unwrap();
    for f in write_traverse(&r, dir.path()).unwrap() {
        assert!(std::fs::metadata(&f).unwrap().len() > 0);
    }
}

#[test]
fn configs_round_trip_and_reject_unknown_fields() {
    let c = TraverseConfig::default();
    let s = serde_json::to_string(&c).unwrap();
    assert_eq!(serde_json::from_str::<TraverseConfig>(&s).unwrap(), c);
    assert!(serde_json::from_str::<ObksConfig>(r#"{"tolerence": 0.01}"#).is_err());
    let o: ObksConfig =
        serde_json::from_str(r#"{"step": "box_qp", "linear_solver": "faer"}"#).unwrap();
    assert_eq!(o.step, StepStrategy::BoxQp);
    let a: AceConfig = serde_json::from_str(r#"{"envelope": {"kind": "solver_box"}}"#).unwrap();
    assert_eq!(a.envelope, AceEnvelope::SolverBox);
}

#[test]
fn each_bad_value_names_its_field() {
    let t = TerrainConfig::default();
    assert_eq!(
        config_field(
            TerrainConfig {
                resolution: 0.0,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.resolution"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                size_x: f64::NAN,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.size_x"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                cfa: 0.9,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.cfa"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                d_min: 3.0,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.d_max"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                height_ratio: 0.0,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.height_ratio"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                aspect_max: 0.5,
                ..t.clone()
            }
            .validate()
        ),
        "terrain.aspect_max"
    );
    assert_eq!(
        config_field(
            TerrainConfig {
                slope_deg: 50.0,
                ..t
            }
            .validate()
        ),
        "terrain.slope_deg"
    );
    let g = RoverGeometry::default();
    assert_eq!(
        config_field(
            RoverGeometry {
                wheel_radius: -1.0,
                ..g.clone()
            }
            .validate()
        ),
        "rover.wheel_radius"
    );
    assert_eq!(
        config_field(
            RoverGeometry {
                wheel_width: 0.0,
                ..g.clone()
            }
            .validate()
        ),
        "rover.wheel_width"
    );
    assert_eq!(
        config_field(
            RoverGeometry {
                contact_patch_radius: -0.1,
                ..g
            }
            .validate()
        ),
        "rover.contact_patch_radius"
    );
    let b = SolverBounds::default();
    assert_eq!(
        config_field(
            SolverBounds {
                bogie_deg: 95.0,
                ..b.clone()
            }
            .validate()
        ),
        "bounds.bogie_deg"
    );
    assert_eq!(
        config_field(SolverBounds { z_range: 0.0, ..b }.validate()),
        "bounds.z_range"
    );
    let l = SafetyLimits::default();
    assert_eq!(
        config_field(
            SafetyLimits {
                max_tilt_deg: 0.0,
                ..l.clone()
            }
            .validate()
        ),
        "safety.max_tilt_deg"
    );
    assert_eq!(
        config_field(
            SafetyLimits {
                belly_x_max: -1.0,
                ..l
            }
            .validate()
        ),
        "safety.belly_x_max"
    );
    let o = ObksConfig::default();
    assert_eq!(
        config_field(
            ObksConfig {
                tolerance: 0.0,
                ..o.clone()
            }
            .validate()
        ),
        "obks.tolerance"
    );
    assert_eq!(
        config_field(
            ObksConfig {
                max_iters: 0,
                ..o.clone()
            }
            .validate()
        ),
        "obks.max_iters"
    );
    assert_eq!(
        config_field(
            ObksConfig {
                lambda_down: 2.0,
                ..o.clone()
            }
            .validate()
        ),
        "obks.lambda_down"
    );
    assert_eq!(
        config_field(
            ObksConfig {
                lambda_up: 0.5,
                ..o
            }
            .validate()
        ),
        "obks.lambda_up"
    );
    let a = AceConfig::default();
    assert_eq!(
        config_field(
            AceConfig {
                height_slack: -1.0,
                ..a.clone()
            }
            .validate()
        ),
        "ace.height_slack"
    );
    assert_eq!(
        config_field(
            AceConfig {
                roll_passes: 0,
                ..a
            }
            .validate()
        ),
        "ace.roll_passes"
    );
    let p = PlannerConfig::default();
    assert_eq!(
        config_field(
            PlannerConfig {
                headings: 0,
                ..p.clone()
            }
            .validate()
        ),
        "planner.headings"
    );
    assert_eq!(
        config_field(
            PlannerConfig {
                check_spacing: 0.0,
                ..p
            }
            .validate()
        ),
        "planner.check_spacing"
    );
    let e = PlacementConfig {
        cfas: vec![],
        ..PlacementConfig::default()
    };
    assert_eq!(config_field(run_placement(&e, &mut |_| {})), "cfas");
}
