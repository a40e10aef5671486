//! Every configuration rejection, the defaults and the `kind` tags.

mod common;

use caaps_cascade::{
    BudgetConfig, BudgetTask, CascadeConfig, CascadeError, CascadeTrainer, SelectorVariant,
};
use caaps_cem::CemConfig;
use caaps_core::{ConfigReason, RolloutSpec};
use caaps_pg::ReinforceConfig;

fn cascade_field(c: CascadeConfig) -> String {
    c.validate().unwrap_err().field().unwrap().to_string()
}

fn budget_field(c: BudgetConfig) -> String {
    c.validate().unwrap_err().field().unwrap().to_string()
}

/// The reason of a config rejection (panics on any other error).
fn reason(e: &CascadeError) -> &ConfigReason {
    match e {
        CascadeError::Config(c) => &c.reason,
        other => panic!("not a config rejection: {other}"),
    }
}

#[test]
fn defaults_are_valid() {
    CascadeConfig::default().validate().unwrap();
    BudgetConfig::default().validate().unwrap();
    CascadeTrainer::default().validate().unwrap();
}

#[test]
fn each_cascade_rejection_names_its_field() {
    let e = CascadeConfig {
        stages: Some(vec![]),
        ..Default::default()
    };
    assert!(matches!(
        reason(&e.validate().unwrap_err()),
        ConfigReason::Other(r) if r == "a cascade needs at least one stage"
    ));
    assert_eq!(cascade_field(e), "stages");
    let e = CascadeConfig {
        gate_hidden: vec![4, 0],
        ..Default::default()
    };
    let err = e.validate().unwrap_err();
    assert_eq!(reason(&err), &ConfigReason::BadShape(vec![4, 0]));
    assert_eq!(err.field(), Some("gate_hidden"));
    let e = CascadeConfig {
        min_dwell: 0,
        ..Default::default()
    };
    assert_eq!(cascade_field(e), "min_dwell");
}

#[test]
fn stages_are_checked_against_the_candidates() {
    let set = common::sign_set(); // FLOPs 2 and 32
    let with = |s: Vec<usize>| CascadeConfig {
        stages: Some(s),
        ..Default::default()
    };
    let e = with(vec![0, 2]).stages_for(&set).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid config value for `stages`: stage 2 is not a candidate (the set has 2)"
    );
    assert_eq!(e.field(), Some("stages"));
    let e = with(vec![0, 0]).stages_for(&set).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid config value for `stages`: candidate 0 is listed twice"
    );
    assert_eq!(e.field(), Some("stages"));
    let e = with(vec![1, 0]).stages_for(&set).unwrap_err();
    assert!(
        e.to_string()
            .ends_with("candidate 0 (2 FLOPs) follows one of 32 FLOPs"),
        "{e}"
    );
    assert_eq!(e.field(), Some("stages"));
    assert_eq!(with(vec![1]).stages_for(&set).unwrap(), vec![1]);
    assert_eq!(
        CascadeConfig::default().stages_for(&set).unwrap(),
        vec![0, 1]
    );
}

#[test]
fn each_budget_rejection_names_its_field() {
    let d = BudgetConfig::default;
    for (c, field) in [
        (
            BudgetConfig {
                budget_min: 0.0,
                ..d()
            },
            "budget_min",
        ),
        (
            BudgetConfig {
                budget_min: f64::NAN,
                ..d()
            },
            "budget_min",
        ),
        (
            BudgetConfig {
                budget_max: -1.0,
                ..d()
            },
            "budget_max",
        ),
        (
            BudgetConfig {
                budget_min: 0.5,
                budget_max: 0.5,
                ..d()
            },
            "budget_max",
        ),
        (
            BudgetConfig {
                hidden: Some(vec![0]),
                ..d()
            },
            "hidden",
        ),
        (
            BudgetConfig {
                gap_penalty: 0.0,
                ..d()
            },
            "gap_penalty",
        ),
        (
            BudgetConfig {
                gap_penalty: f64::INFINITY,
                ..d()
            },
            "gap_penalty",
        ),
        (
            BudgetConfig {
                tolerance: -0.1,
                ..d()
            },
            "tolerance",
        ),
        (
            BudgetConfig {
                min_dwell: 0,
                ..d()
            },
            "min_dwell",
        ),
        (
            BudgetConfig {
                curve_points: 0,
                ..d()
            },
            "curve_points",
        ),
    ] {
        assert_eq!(budget_field(c.clone()), field, "{c:?}");
    }
    let e = BudgetConfig {
        budget_min: 0.5,
        budget_max: 0.4,
        ..d()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.field(), Some("budget_max"));
    assert!(
        e.to_string()
            .contains("the budget range [0.5, 0.4] is empty"),
        "{e}"
    );
}

#[test]
fn a_budget_above_the_largest_candidate_is_rejected_for_the_task() {
    let task = common::sign_task(RolloutSpec::default(), 1);
    let c = BudgetConfig {
        budget_max: 1.5,
        count_selector: false,
        ..Default::default()
    };
    let e = BudgetTask::new(&c, &task).err().unwrap();
    assert!(
        e.to_string()
            .ends_with("1.5 is above the largest achievable budget 1"),
        "{e}"
    );
    assert_eq!(e.field(), Some("budget_max"));
    // with the selector counted, a little more than 1 is achievable
    let ok = BudgetConfig {
        budget_max: 1.01,
        hidden: Some(vec![1]),
        ..Default::default()
    };
    BudgetTask::new(&ok, &task).unwrap();
}

#[test]
fn trainer_rejections_keep_their_field() {
    let e = CascadeTrainer::Cem(CemConfig::default().elites(5000))
        .validate()
        .unwrap_err();
    assert_eq!(e.field(), Some("elites"));
    let e = CascadeTrainer::Reinforce(ReinforceConfig {
        learning_rate: 0.0,
        ..Default::default()
    })
    .validate()
    .unwrap_err();
    assert_eq!(e.field(), Some("learning_rate"));
}

#[test]
fn kinds_parse_from_toml_and_unknown_keys_are_errors() {
    let v: SelectorVariant = toml::from_str(
        "kind = \"cascade\"\nstages = [0, 2]\ngate_hidden = []\ncharge_gates = false",
    )
    .unwrap();
    assert_eq!(
        v,
        SelectorVariant::Cascade(CascadeConfig {
            stages: Some(vec![0, 2]),
            gate_hidden: vec![],
            charge_gates: false,
            min_dwell: 1,
        })
    );
    let v: SelectorVariant = toml::from_str("kind = \"budget\"\nbudget_max = 0.7").unwrap();
    assert_eq!(
        v,
        SelectorVariant::Budget(BudgetConfig {
            budget_max: 0.7,
            ..Default::default()
        })
    );
    v.validate().unwrap();
    assert!(toml::from_str::<SelectorVariant>("kind = \"cascade\"\ngates = 3").is_err());
    assert!(toml::from_str::<BudgetConfig>("budget = 0.3").is_err());
    assert!(toml::from_str::<SelectorVariant>("kind = \"tree\"").is_err());
    let t: CascadeTrainer = toml::from_str("kind = \"reinforce\"\niterations = 5").unwrap();
    assert_eq!(t.kind(), "reinforce");
    let t: CascadeTrainer = toml::from_str("kind = \"cem\"\nsamples = 7\nelites = 2").unwrap();
    assert_eq!(t.kind(), "cem");
    t.validate().unwrap();
    assert_eq!(CascadeConfig::KIND, "cascade");
    assert_eq!(BudgetConfig::KIND, "budget");
}

#[test]
fn curve_budgets_span_the_range() {
    let c = BudgetConfig {
        budget_min: 0.2,
        budget_max: 0.6,
        curve_points: 5,
        ..Default::default()
    };
    let b = c.curve_budgets();
    assert_eq!(b.len(), 5);
    assert!((b[0] - 0.2).abs() < 1e-12 && (b[4] - 0.6).abs() < 1e-12);
    assert_eq!(
        BudgetConfig {
            curve_points: 1,
            ..c
        }
        .curve_budgets(),
        vec![0.4]
    );
}
