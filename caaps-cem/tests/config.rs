//! Every configuration rejection, the defaults, and the serde form.

use caaps_cem::{Cem, CemConfig, CemError, EliteWeights, NoiseSchedule};
use caaps_core::{
    BlackBox, ConfigReason, CoreError, Executor, FnObjective, SerialEvaluator, Trainer,
};

fn rejected(c: CemConfig) -> CemError {
    let e = c.clone().check().expect_err("should be rejected");
    // the trainer constructor refuses it the same way
    assert_eq!(Cem::new(c).unwrap_err().to_string(), e.to_string());
    e
}

fn reason(e: &CemError) -> &ConfigReason {
    match e {
        CemError::Config(c) => &c.reason,
        other => panic!("not a config rejection: {other}"),
    }
}

fn base() -> CemConfig {
    CemConfig::default().samples(10).elites(2).epochs(3)
}

#[test]
fn defaults_are_table_a2() {
    let c = CemConfig::default();
    assert_eq!((c.samples, c.elites, c.epochs), (1000, 20, 100));
    assert_eq!((c.init_mean, c.init_var), (0.0, 10.0));
    assert_eq!(c.noise, None);
    assert_eq!(c.weights, EliteWeights::Uniform);
    assert!(!c.antithetic && !c.elitism && !c.keep_best && !c.common_random_numbers);
    assert_eq!(c.var_floor, 0.0);
    assert!(c.check_ref().is_ok());
    let cem = Cem::default();
    assert_eq!(cem.name(), "cem");
    assert_eq!(cem.name(), CemConfig::KIND);
    assert_eq!(cem.max_iters(), 100);
    assert_eq!(cem.elite_weights(), &[1.0 / 20.0; 20][..]);
}

#[test]
fn every_rejection_is_typed_and_names_its_field() {
    let e = rejected(base().samples(0).elites(0));
    assert_eq!(reason(&e), &ConfigReason::Zero, "{e}");
    assert_eq!(e.field(), Some("samples"));

    let e = rejected(base().elites(0));
    assert_eq!(reason(&e), &ConfigReason::Zero, "{e}");
    assert_eq!(e.field(), Some("elites"));

    let e = rejected(base().elites(11));
    assert_eq!(
        reason(&e),
        &ConfigReason::Other("11 elites cannot be chosen from 10 samples".into())
    );
    assert_eq!(e.field(), Some("elites"));
    // as many elites as samples is allowed
    assert!(base().elites(10).check().is_ok());

    let e = rejected(base().epochs(0));
    assert_eq!(reason(&e), &ConfigReason::Zero, "{e}");
    assert_eq!(e.field(), Some("epochs"));

    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = rejected(base().init_mean(v));
        assert!(matches!(reason(&e), ConfigReason::NotFinite(_)), "{e}");
        assert_eq!(e.field(), Some("init_mean"));
    }

    for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = rejected(base().init_var(v));
        assert!(matches!(reason(&e), ConfigReason::NotPositive(_)), "{e}");
        assert_eq!(e.field(), Some("init_var"));
    }

    for v in [-1e-9, f64::NAN, f64::INFINITY] {
        let e = rejected(base().var_floor(v));
        assert!(matches!(reason(&e), ConfigReason::Negative(_)), "{e}");
        assert_eq!(e.field(), Some("var_floor"));
    }

    let e = rejected(base().samples(9).antithetic(true));
    assert!(e.to_string().ends_with("got 9"), "{e}");
    assert_eq!(e.field(), Some("antithetic"));

    let e = rejected(base().samples(1).elites(1).elitism(true));
    assert!(e.to_string().ends_with("got 1"), "{e}");
    assert_eq!(e.field(), Some("elitism"));

    let noise_cases = [
        (NoiseSchedule::Constant { value: -1.0 }, "noise.value"),
        (NoiseSchedule::Constant { value: f64::NAN }, "noise.value"),
        (
            NoiseSchedule::Linear {
                start: -5.0,
                decrease: 0.1,
            },
            "noise.start",
        ),
        (
            NoiseSchedule::Linear {
                start: 5.0,
                decrease: -0.1,
            },
            "noise.decrease",
        ),
        (
            NoiseSchedule::Exponential {
                start: f64::INFINITY,
                limit: 0.0,
                tau: 0.5,
            },
            "noise.start",
        ),
        (
            NoiseSchedule::Exponential {
                start: 1.0,
                limit: -1.0,
                tau: 0.5,
            },
            "noise.limit",
        ),
    ];
    for (n, field) in noise_cases {
        let e = rejected(base().noise(Some(n)));
        assert!(matches!(reason(&e), ConfigReason::Negative(_)), "{e}");
        assert_eq!(e.field(), Some(field), "{n:?}");
    }
    for tau in [1.0, -0.1, f64::NAN] {
        let e = rejected(base().noise(Some(NoiseSchedule::Exponential {
            start: 1.0,
            limit: 0.0,
            tau,
        })));
        assert!(matches!(reason(&e), ConfigReason::OutOfRange { .. }), "{e}");
        assert_eq!(e.field(), Some("noise.tau"));
    }

    let e = Cem::new(base())
        .unwrap()
        .with_initial_mean(vec![0.0, f64::NAN])
        .unwrap_err();
    assert!(e.to_string().contains("entry 1 "), "{e}");
    assert_eq!(e.field(), Some("init_mean"));

    // through core's error type the field survives
    let core: CoreError = rejected(base().epochs(0)).into();
    assert!(matches!(core, CoreError::Config(ref c) if c.field == "epochs"));
}

#[test]
fn problems_found_at_run_time_are_typed_too() {
    let obj = FnObjective::new(3, |x: &[f64], _| -x[0] * x[0]);
    let bb = BlackBox::new(&obj, &SerialEvaluator);
    let cem = Cem::new(base()).unwrap();

    let e = cem
        .clone()
        .with_initial_mean(vec![1.0; 2])
        .unwrap()
        .initial_state(3)
        .unwrap_err();
    assert!(
        matches!(
            e,
            CemError::InitialMeanLength {
                expected: 3,
                got: 2
            }
        ),
        "{e}"
    );
    // the executor reports it through core's error
    let e = Executor::new(cem.clone().with_initial_mean(vec![1.0; 2]).unwrap(), 0)
        .run(&bb)
        .unwrap_err();
    assert!(e.to_string().contains("initial mean"), "{e}");

    assert!(matches!(cem.initial_state(0), Err(CemError::ZeroDimension)));

    let mut s = cem.initial_state(3).unwrap();
    let pop = vec![vec![0.0; 3]; 4];
    assert!(matches!(
        cem.update(&mut s, &pop, &[0.0; 3]),
        Err(CemError::FitnessLength {
            members: 4,
            fitness: 3
        })
    ));
    assert!(matches!(
        cem.update(&mut s, &pop[..1], &[0.0]),
        Err(CemError::TooFewMembers {
            members: 1,
            elites: 2
        })
    ));
    let mut bad = pop.clone();
    bad[2] = vec![0.0; 5];
    assert!(matches!(
        cem.update(&mut s, &bad, &[0.0; 4]),
        Err(CemError::MemberLength {
            index: 2,
            expected: 3,
            got: 5
        })
    ));
    assert!(matches!(
        cem.update(&mut s, &pop, &[0.0, 1.0, f64::NAN, 0.0]),
        Err(CemError::NonFiniteFitness { index: 2, .. })
    ));
    assert_eq!(s.epoch, 0, "a refused update leaves the state alone");

    let mut wrong = cem.initial_state(4).unwrap();
    let e = cem
        .epoch(&bb, &mut wrong, &mut caaps_core::rng::rng(0))
        .unwrap_err();
    assert!(
        matches!(
            e,
            CemError::StateDimension {
                expected: 3,
                got: 4
            }
        ),
        "{e}"
    );

    let nan = FnObjective::new(2, |_: &[f64], _| f64::NAN);
    let e = Executor::new(cem, 0)
        .run(&BlackBox::new(&nan, &SerialEvaluator))
        .unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}

#[test]
fn serde_form() {
    // every field may be left out
    let c: CemConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, CemConfig::default());
    // unknown fields are refused
    let e = serde_json::from_str::<CemConfig>(r#"{"sample": 10}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    let c: CemConfig = toml::from_str(
        r#"
        samples = 200
        elites = 10
        weights = "log"
        antithetic = true
        noise = { kind = "linear", start = 5.0, decrease = 0.1 }
        "#,
    )
    .unwrap();
    assert_eq!(c.samples, 200);
    assert_eq!(c.weights, EliteWeights::Log);
    assert_eq!(c.noise, Some(NoiseSchedule::szita_lorincz()));
    let e = toml::from_str::<CemConfig>(r#"noise = { kind = "linear", start = 5.0, rate = 1 }"#)
        .unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    // round trip
    let back: CemConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);

    // as a variant of a `kind`-tagged trainer table
    #[derive(serde::Deserialize, Debug)]
    #[serde(tag = "kind", rename_all = "snake_case")]
    enum TrainerConfig {
        Cem(CemConfig),
    }
    let t: TrainerConfig = toml::from_str("kind = \"cem\"\nsamples = 50\nelites = 5").unwrap();
    let TrainerConfig::Cem(c) = t;
    assert_eq!((c.samples, c.elites, c.epochs), (50, 5, 100));
    assert!(toml::from_str::<TrainerConfig>("kind = \"cem\"\nbogus = 1").is_err());
}
