//! The learned checker selector: it learns a CFA-determined split better
//! than the majority class, configs are rejected field by field, and the
//! experiment is deterministic in its seed whatever the thread count.

use caaps_core::{MlpSelector, Selector};
use caaps_obks::config::*;
use caaps_obks::error::ObksError;
use caaps_obks::experiments::*;
use caaps_obks::select::*;
use rand::RngExt;

/// Feature rows that depend on a hidden CFA (noisy, monotone, plus pure
/// noise columns) with the label "OBKS iff CFA >= 7 %", as in the rover
/// data; CFA uniform in [1, 20] % makes OBKS the majority (about 68 %).
fn synthetic(n: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<usize>) {
    let mut rng = caaps_core::rng::rng(seed);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for _ in 0..n {
        let cfa: f64 = 0.01 + 0.19 * rng.random::<f64>();
        let noise = |rng: &mut caaps_core::Rng, s: f64| s * (rng.random::<f64>() - 0.5);
        x.push(vec![
            cfa * (1.0 + noise(&mut rng, 0.3)),       // CFA estimate
            200.0 * cfa + noise(&mut rng, 4.0),       // rocks per 100 m^2
            0.02 + 2.0 * cfa + noise(&mut rng, 0.05), // roughness
            noise(&mut rng, 1.0),                     // slope: uninformative
            5.0 + noise(&mut rng, 10.0),              // uninformative
        ]);
        y.push((cfa >= 0.07) as usize);
    }
    (x, y)
}

fn majority_accuracy(train: &[usize], test: &[usize]) -> f64 {
    let ones = train.iter().filter(|&&l| l == 1).count();
    let maj = (2 * ones > train.len()) as usize;
    test.iter().filter(|&&l| l == maj).count() as f64 / test.len() as f64
}

/// The field a config rejection names (panics on anything else).
fn config_field<T>(r: Result<T, ObksError>) -> String {
    match r {
        Err(ObksError::Config(c)) => c.field,
        Err(other) => panic!("expected a config rejection, got {other}"),
        Ok(_) => panic!("expected a config rejection, got acceptance"),
    }
}

/// The gradient trainer at its defaults and a small CEM.
fn both_trainers() -> [SelectTrainer; 2] {
    let cem = caaps_cem::CemConfig::default()
        .samples(60)
        .elites(6)
        .epochs(25)
        .init_var(1.0);
    [
        SelectTrainer::Gradient(GradientTrainConfig::default()),
        SelectTrainer::Cem(cem),
    ]
}

#[test]
fn selector_beats_the_majority_class_on_a_cfa_split() {
    let (xtr, ytr) = synthetic(200, 1);
    let (xte, yte) = synthetic(300, 2);
    let base = majority_accuracy(&ytr, &yte);
    assert!(base > 0.55 && base < 0.8, "baseline {base}");
    for trainer in both_trainers() {
        let sel = train_selector(&xtr, &ytr, 2, &[8], &trainer, 5, 2).unwrap();
        let acc = accuracy(&sel, &xte, &yte);
        assert!(
            acc > base + 0.1 && acc > 0.85,
            "{trainer:?}: held-out accuracy {acc} vs majority {base}"
        );
    }
}

#[test]
fn training_data_is_checked() {
    let t = SelectTrainer::default();
    let err = |x: Vec<Vec<f64>>, y: Vec<usize>| train_selector(&x, &y, 2, &[4], &t, 0, 1);
    assert!(matches!(
        err(vec![], vec![]),
        Err(ObksError::InvalidDataset(_))
    ));
    assert!(matches!(
        err(vec![vec![1.0], vec![1.0, 2.0]], vec![0, 1]),
        Err(ObksError::InvalidDataset(_))
    ));
    assert!(matches!(
        err(vec![vec![f64::NAN]], vec![0]),
        Err(ObksError::InvalidDataset(_))
    ));
    assert!(matches!(
        err(vec![vec![1.0]], vec![2]),
        Err(ObksError::InvalidDataset(_))
    ));
    // Fewer than two classes is no choice.
    assert!(matches!(
        train_selector(&[vec![1.0]], &[0], 1, &[4], &t, 0, 1),
        Err(ObksError::InvalidDataset(_))
    ));
}

/// What each of two checkers costs at `cfa`: the first is free below
/// 7 % CFA and costs 10 above, the second costs 0.2 below and nothing
/// above (ACE and a careful checker, roughly).
/// `y` is the hidden "CFA >= 7 %" of [`synthetic`].
fn split_costs(y: &[usize]) -> Vec<Vec<f64>> {
    y.iter()
        .map(|&l| {
            if l == 1 {
                vec![10.0, 0.0]
            } else {
                vec![0.0, 0.2]
            }
        })
        .collect()
}

fn mean_cost(sel: &MlpSelector, x: &[Vec<f64>], c: &[Vec<f64>]) -> f64 {
    let p = predict(sel, x);
    p.iter().zip(c).map(|(&k, row)| row[k]).sum::<f64>() / x.len() as f64
}

#[test]
fn costs_steer_the_fit_away_from_the_expensive_mistakes() {
    // Only the noisy CFA estimate and the uninformative columns: the
    // boundary is blurred, so where a fit errs matters.
    let blur = |(x, y): (Vec<Vec<f64>>, Vec<usize>)| -> (Vec<Vec<f64>>, Vec<usize>) {
        (x.into_iter().map(|r| vec![r[0], r[3], r[4]]).collect(), y)
    };
    let (xtr, ytr) = blur(synthetic(300, 3));
    let (xte, yte) = blur(synthetic(600, 4));
    let (ctr, cte) = (split_costs(&ytr), split_costs(&yte));
    for trainer in both_trainers() {
        let by_label = train_selector(&xtr, &ytr, 2, &[8], &trainer, 5, 2).unwrap();
        let by_cost =
            train_selector_with_costs(&xtr, &ytr, Some(&ctr), 2, &[8], &trainer, 5, 2).unwrap();
        let (l, c) = (
            mean_cost(&by_label, &xte, &cte),
            mean_cost(&by_cost, &xte, &cte),
        );
        // The costed fit errs on the cheap side of the boundary.
        assert!(
            c < 0.7 * l,
            "{trainer:?}: held-out cost {c} (costs) vs {l} (labels)"
        );
    }
}

#[test]
fn costs_are_checked() {
    let (x, y) = synthetic(20, 1);
    let t = SelectTrainer::default();
    let err = |c: Vec<Vec<f64>>| train_selector_with_costs(&x, &y, Some(&c), 2, &[4], &t, 0, 1);
    let ok = split_costs(&y);
    for bad in [
        ok[1..].to_vec(),
        ok.iter().map(|r| vec![r[0]]).collect(),
        ok.iter().map(|r| vec![r[0], -1.0]).collect(),
        ok.iter().map(|r| vec![r[0], f64::NAN]).collect(),
    ] {
        assert!(matches!(err(bad), Err(ObksError::InvalidDataset(_))));
    }
    assert!(err(ok).is_ok());
}

fn tiny() -> SelectConfig {
    SelectConfig {
        train_maps: 8,
        train_cfa_range: [0.01, 0.2],
        test_cfas: vec![0.02, 0.15],
        test_maps_per_cfa: 2,
        terrain: TerrainConfig {
            size_x: 10.0,
            size_y: 8.0,
            resolution: 0.1,
            ..TerrainConfig::default()
        },
        planner: PlannerConfig {
            headings: 3,
            curvatures: 3,
            goal_distance: 4.0,
            ..PlannerConfig::default()
        },
        trainer: SelectTrainer::Gradient(GradientTrainConfig {
            epochs: 100,
            ..GradientTrainConfig::default()
        }),
        ..SelectConfig::default()
    }
}

/// Everything but the measured wall times.
fn deterministic_part(r: &SelectResults) -> String {
    let mut r = r.clone();
    r.train_time_s = 0.0;
    for m in &mut r.maps {
        for run in &mut m.runs {
            run.planning_time_s = 0.0;
            run.mean_cycle_time_s = 0.0;
        }
    }
    for run in r.maps.iter_mut().flat_map(|m| m.runs.iter_mut()) {
        run.prepare_time_s = 0.0;
        run.cost_map_time_s = 0.0;
    }
    for row in r.rows.iter_mut().chain(r.overall.iter_mut()) {
        row.mean_planning_time_s = 0.0;
        row.planning_time_ci95 = 0.0;
    }
    r.config.threads = 0;
    r.config.maps_from = None;
    serde_json::to_string(&r).unwrap()
}

#[test]
fn select_is_deterministic_across_threads_and_writes_its_outputs() {
    let one = run_select(
        &SelectConfig {
            threads: 1,
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap();
    let mut calls = 0;
    let two = run_select(
        &SelectConfig {
            threads: 2,
            ..tiny()
        },
        &mut |_| calls += 1,
    )
    .unwrap();
    assert!(calls >= 2);
    assert_eq!(deterministic_part(&one), deterministic_part(&two));
    assert_eq!(one.maps.len(), 8 + 4);
    // Per level: each of the three fixed checkers, the selector, the oracle.
    assert_eq!(one.checkers, vec![CheckerKind::Obks, CheckerKind::AceObks]);
    assert_eq!(one.rows.len(), 2 * 5);
    assert_eq!(one.train_label_counts.iter().sum::<usize>(), 8);
    // The oracle is never worse than either fixed checker.
    for cfa in [0.02, 0.15] {
        let row = |p| {
            one.rows
                .iter()
                .find(|r| r.cfa == Some(cfa) && r.policy == p)
                .unwrap()
        };
        let o = row(SelectPolicy::Oracle);
        assert_eq!(o.accuracy, 1.0);
        for k in CHECKERS {
            let fixed = row(SelectPolicy::Always(k));
            assert!(o.success_rate >= fixed.success_rate);
            if o.success_rate == fixed.success_rate {
                assert!(o.mean_modeled_time_s <= fixed.mean_modeled_time_s + 1e-12);
            }
            // A fixed checker the selector can pick picks itself on every map.
            if let Some(at) = one.checkers.iter().position(|&c| c == k) {
                assert_eq!(fixed.pick_fractions[at], 1.0);
            }
        }
    }
    // The cascade judges as OBKS does: it reaches the goal on the same maps
    // (up to a pose OBKS cannot settle, which these maps do not hold).
    for m in &one.maps {
        // The selector's checkers first, then ACE.
        let [obks, cascade, ace] = &m.runs[..] else {
            panic!("three runs a map")
        };
        assert_eq!(
            [obks.checker, cascade.checker, ace.checker],
            [CheckerKind::Obks, CheckerKind::AceObks, CheckerKind::Ace]
        );
        assert_eq!(obks.success, cascade.success, "map {}", m.seed);
        assert!(cascade.scans <= cascade.pose_checks);
    }
    let other_seed = run_select(
        &SelectConfig {
            seed: 99,
            threads: 2,
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_ne!(deterministic_part(&one), deterministic_part(&other_seed));

    let dir = tempfile::tempdir().unwrap();
    let files = write_select(&one, dir.path()).unwrap();
    // Tables, JSON, model file, and the figure (SVG, PNG) with `plots`.
    let figures = if cfg!(feature = "plots") { 2 } else { 0 };
    assert_eq!(files.len(), 3 + figures);
    assert_eq!(dir.path().join("fig4_3.svg").exists(), figures > 0);
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 0, "{f:?}");
    }
    // The pick fractions over the choices (OBKS / ACE>OBKS): always ACE,
    // not among them, shows a dash; always OBKS picks the first every time.
    let md = std::fs::read_to_string(dir.path().join("select.md")).unwrap();
    let last_cell = |policy: &str| -> Vec<String> {
        md.lines()
            .filter(|l| l.split(" | ").nth(1) == Some(policy))
            .map(|l| {
                l.trim_end_matches(" |")
                    .rsplit(" | ")
                    .next()
                    .unwrap()
                    .to_string()
            })
            .collect()
    };
    let ace = last_cell("always ACE");
    assert!(
        !ace.is_empty() && ace.iter().all(|c| c == "-"),
        "{ace:?}\n{md}"
    );
    let obks = last_cell("always OBKS");
    assert!(
        !obks.is_empty() && obks.iter().all(|c| c == "1.00 / 0.00"),
        "{obks:?}\n{md}"
    );
    let (sel, meta) =
        caaps_core::model::load_selector(&dir.path().join("selector.safetensors")).unwrap();
    assert_eq!(
        meta.candidates,
        Some(vec!["obks".to_string(), "ace_obks".to_string()])
    );
    let x: Vec<Vec<f64>> = one.maps.iter().map(|m| m.features.to_vec()).collect();
    let index = |k: CheckerKind| one.checkers.iter().position(|&c| c == k).unwrap();
    let chosen: Vec<usize> = one.maps.iter().map(|m| index(m.chosen)).collect();
    assert_eq!(predict(&sel, &x), chosen);
}

#[test]
fn select_over_the_thesis_pair_and_all_three() {
    let three = run_select(
        &SelectConfig {
            checkers: CHECKERS.to_vec(),
            threads: 2,
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(three.selector.num_candidates(), 3);
    assert!(three.maps.iter().all(|m| m.runs.len() == 3));
    assert_eq!(three.train_label_counts.len(), 3);
    let two = run_select(
        &SelectConfig {
            checkers: vec![CheckerKind::Ace, CheckerKind::Obks],
            threads: 2,
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap();
    // The three fixed checkers are reported whatever the selector picks
    // among; the selector and the oracle pick only its two.
    assert_eq!(two.rows.len(), 2 * 5);
    assert!(two.maps.iter().all(|m| m.runs.len() == 3));
    assert_eq!(two.selector.num_candidates(), 2);
    assert!(
        two.maps
            .iter()
            .all(|m| m.best != CheckerKind::AceObks && m.chosen != CheckerKind::AceObks)
    );
}

#[test]
fn select_config_rejections() {
    let ok = SelectConfig::default();
    ok.validate().unwrap();
    let bad = |c: SelectConfig| {
        let field = config_field(c.validate());
        field
            .strip_prefix("select.")
            .unwrap_or_else(|| panic!("{field} is not a select field"))
            .to_string()
    };
    assert_eq!(
        bad(SelectConfig {
            train_maps: 1,
            ..ok.clone()
        }),
        "train_maps"
    );
    assert_eq!(
        bad(SelectConfig {
            train_cfa_range: [0.1, 0.05],
            ..ok.clone()
        }),
        "train_cfa_range"
    );
    assert_eq!(
        bad(SelectConfig {
            test_cfas: vec![],
            ..ok.clone()
        }),
        "test_cfas"
    );
    assert_eq!(
        bad(SelectConfig {
            test_cfas: vec![0.9],
            ..ok.clone()
        }),
        "test_cfas"
    );
    assert_eq!(
        bad(SelectConfig {
            test_maps_per_cfa: 0,
            ..ok.clone()
        }),
        "test_maps_per_cfa"
    );
    assert_eq!(
        bad(SelectConfig {
            hidden: vec![8, 0],
            ..ok.clone()
        }),
        "hidden"
    );
    for checkers in [
        vec![CheckerKind::Obks],
        vec![CheckerKind::Ace, CheckerKind::Obks, CheckerKind::Ace],
    ] {
        assert_eq!(
            bad(SelectConfig {
                checkers,
                ..ok.clone()
            }),
            "checkers"
        );
    }
    assert_eq!(
        bad(SelectConfig {
            corridor_half_width: -1.0,
            ..ok.clone()
        }),
        "corridor_half_width"
    );
    assert_eq!(
        config_field(
            SelectConfig {
                planner: PlannerConfig {
                    costs: CostModels {
                        measured: PlanningCostModel {
                            obks_check_us: 0.0,
                            ..PlanningCostModel::default()
                        },
                        ..CostModels::default()
                    },
                    ..PlannerConfig::default()
                },
                ..ok.clone()
            }
            .validate()
        ),
        "planner.costs.measured.obks_check_us"
    );
    assert_eq!(
        config_field(
            SelectConfig {
                planner: PlannerConfig {
                    costs: CostModels {
                        flight: FlightCostModel {
                            obks_query_ms: -1.0,
                            ..FlightCostModel::default()
                        },
                        ..CostModels::default()
                    },
                    ..PlannerConfig::default()
                },
                ..ok.clone()
            }
            .validate()
        ),
        "planner.costs.flight.obks_query_ms"
    );
    // Wall time on this machine cannot label maps for the rover's computer.
    assert_eq!(
        bad(SelectConfig {
            time_basis: TimeBasis::Measured,
            ..ok.clone()
        }),
        "time_basis"
    );
    assert_eq!(
        bad(SelectConfig {
            trainer: SelectTrainer::Gradient(GradientTrainConfig {
                lr: f64::NAN,
                ..GradientTrainConfig::default()
            }),
            ..ok.clone()
        }),
        "trainer.lr"
    );
    assert!(matches!(
        SelectConfig {
            trainer: SelectTrainer::Cem(caaps_cem::CemConfig::default().elites(5000)),
            ..ok.clone()
        }
        .validate(),
        Err(ObksError::Cem(_))
    ));
    assert_eq!(
        config_field(
            SelectConfig {
                terrain: TerrainConfig {
                    resolution: 0.0,
                    ..TerrainConfig::default()
                },
                ..ok.clone()
            }
            .validate()
        ),
        "terrain.resolution"
    );
    assert_eq!(
        config_field(
            SelectConfig {
                planner: PlannerConfig {
                    goal_distance: 40.0,
                    ..PlannerConfig::default()
                },
                ..ok.clone()
            }
            .validate()
        ),
        "planner.goal_distance"
    );
    // run_select validates before any work.
    assert!(
        run_select(
            &SelectConfig {
                train_maps: 0,
                ..ok
            },
            &mut |_| {}
        )
        .is_err()
    );
}

#[test]
fn study_config_loads_from_toml_and_rejects_typos() {
    let c = StudyConfig::from_toml_str(
        r#"
[placement]
maps_per_cfa = 2

[traverse]
cfas = [0.01, 0.07]

[select]
train_maps = 50
time_basis = "measured"
trainer = { kind = "cem", samples = 100, elites = 10, epochs = 5 }

[select.planner]
cost_model = "measured"
costs.measured = { ace_check_us = 2.0 }
"#,
        "test",
    )
    .unwrap();
    assert_eq!(c.placement.maps_per_cfa, 2);
    assert_eq!(c.traverse.cfas, vec![0.01, 0.07]);
    assert_eq!(c.select.train_maps, 50);
    assert_eq!(c.select.time_basis, TimeBasis::Measured);
    assert_eq!(c.select.planner.cost_model, CostModelKind::Measured);
    assert_eq!(c.select.planner.costs.measured.ace_check_us, 2.0);
    assert_eq!(
        c.select.planner.costs.measured.obks_check_us,
        PlanningCostModel::default().obks_check_us
    );
    // The flight model follows the measured ratio ACE / OBKS.
    let f = c.select.planner.costs.model(CostModelKind::Flight);
    assert_eq!(f.obks_check_us, 1e3 * THESIS_OBKS_QUERY_MS);
    assert!(
        (f.ace_check_us - f.obks_check_us * 2.0 / PlanningCostModel::default().obks_check_us).abs()
            < 1e-9
    );
    match &c.select.trainer {
        SelectTrainer::Cem(cem) => assert_eq!(cem.samples, 100),
        t => panic!("{t:?}"),
    }
    // Empty file = defaults; the defaults round-trip through TOML.
    assert_eq!(
        StudyConfig::from_toml_str("", "empty").unwrap(),
        StudyConfig::default()
    );
    let text = StudyConfig::default().to_toml_string().unwrap();
    assert_eq!(
        StudyConfig::from_toml_str(&text, "round trip").unwrap(),
        StudyConfig::default()
    );
    for typo in [
        "[select]\ntrain_map = 3\n",
        "[selct]\n",
        "[select.trainer]\nkind = \"gradient\"\nepoch = 3\n",
        "[select]\ntrainer = { kind = \"sgd\" }\n",
        "[traverse.planner]\nheadngs = 3\n",
    ] {
        assert!(
            matches!(
                StudyConfig::from_toml_str(typo, "typo"),
                Err(ObksError::ConfigParse { .. })
            ),
            "{typo}"
        );
    }
    assert!(matches!(
        StudyConfig::load(Some(std::path::Path::new("/nonexistent/rover.toml"))),
        Err(ObksError::ConfigRead { .. })
    ));
    assert!(matches!(
        "selector".parse::<Experiment>(),
        Err(ObksError::UnknownExperiment(_))
    ));
}

#[test]
fn cli_entry_point_runs_an_experiment_from_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("rover.toml");
    std::fs::write(
        &cfg,
        r#"
[placement]
cfas = [0.02]
maps_per_cfa = 1
poses_per_map = 5
terrain = { size_x = 10.0, size_y = 8.0, resolution = 0.1 }
"#,
    )
    .unwrap();
    let out = dir.path().join("out");
    let files = run_experiment_from_file("placement", Some(&cfg), &out, &mut |_| {}).unwrap();
    assert!(files.iter().any(|f| f.ends_with("placement.md")));
    assert!(files.iter().any(|f| f.ends_with("placement_config.toml")));
    assert!(matches!(
        run_experiment_from_file("nope", None, &out, &mut |_| {}),
        Err(ObksError::UnknownExperiment(_))
    ));
}

#[test]
fn every_shipped_rover_config_loads() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/configs/rover");
    let mut n = 0;
    for f in std::fs::read_dir(&dir).unwrap() {
        let p = f.unwrap().path();
        // ace_before.toml is valid at commit b056ea2 only, as it says.
        if p.extension().is_some_and(|e| e == "toml") && !p.ends_with("ace_before.toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let c = StudyConfig::from_toml_str(&text, &p.display().to_string())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            c.select
                .validate()
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 4, "found only {n} rover configs");
}

#[test]
fn reused_maps_give_what_driving_them_again_gives() {
    let first = run_select(
        &SelectConfig {
            threads: 2,
            ..tiny()
        },
        &mut |_| {},
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    write_select(&first, dir.path()).unwrap();
    let json = dir.path().join("select.json");
    // Other checkers and another objective: the labels and the fit change,
    // the maps and their traversals do not.
    let other = SelectConfig {
        checkers: vec![CheckerKind::Ace, CheckerKind::Obks],
        objective: SelectObjective::ExpectedTime,
        threads: 2,
        ..tiny()
    };
    let fresh = run_select(&other, &mut |_| {}).unwrap();
    let mut reused = run_select(
        &SelectConfig {
            maps_from: Some(json.clone()),
            ..other.clone()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(
        reused.config.maps_from.take().as_deref(),
        Some(json.as_path())
    );
    assert_eq!(deterministic_part(&fresh), deterministic_part(&reused));
    assert_eq!(reused.checkers, other.checkers);

    // A field that shapes the maps must match, and is named.
    let e = run_select(
        &SelectConfig {
            seed: 4,
            maps_from: Some(json.clone()),
            ..tiny()
        },
        &mut |_| {},
    );
    let msg = e.as_ref().err().map(|e| e.to_string()).unwrap_or_default();
    assert_eq!(config_field(e), "select.maps_from");
    assert!(msg.contains("select.seed"), "{msg}");
    // So must the file be a select.json.
    std::fs::write(&json, "{}").unwrap();
    let e = run_select(
        &SelectConfig {
            maps_from: Some(json),
            ..tiny()
        },
        &mut |_| {},
    );
    assert_eq!(config_field(e), "select.maps_from");
}
