//! Every rejected configuration value is a typed error naming its field.

use caaps_pg::{PgConfig, PgError, PpoConfig, ReinforceConfig};

/// A field name and a change that makes the config invalid in it.
type Case<C> = (&'static str, Box<dyn Fn(&mut C)>);

fn field_of(r: Result<(), PgError>) -> String {
    r.expect_err("should be rejected")
        .field()
        .expect("names a field")
        .to_string()
}

#[test]
fn ppo_defaults_are_table_a1() {
    let c = PpoConfig::default();
    c.validate().unwrap();
    assert_eq!(
        (
            c.gamma,
            c.gae_lambda,
            c.learning_rate,
            c.clip_range,
            c.clip_range_vf
        ),
        (0.99, 0.95, 3e-4, 0.2, Some(0.2))
    );
    assert_eq!((c.vf_coef, c.ent_coef, c.max_grad_norm), (0.5, 0.0, 0.5));
    assert_eq!(
        (c.n_epochs, c.n_minibatches, c.frames_per_update, c.updates),
        (10, 32, 32000, 600)
    );
    assert_eq!(c.value_hidden, vec![64, 64]);
}

#[test]
fn ppo_rejections_name_their_field() {
    let cases: Vec<Case<PpoConfig>> = vec![
        ("gamma", Box::new(|c| c.gamma = 0.0)),
        ("gamma", Box::new(|c| c.gamma = 1.5)),
        ("gae_lambda", Box::new(|c| c.gae_lambda = -0.1)),
        ("learning_rate", Box::new(|c| c.learning_rate = 0.0)),
        ("learning_rate", Box::new(|c| c.learning_rate = f64::NAN)),
        ("clip_range", Box::new(|c| c.clip_range = -0.2)),
        ("clip_range_vf", Box::new(|c| c.clip_range_vf = Some(0.0))),
        ("vf_coef", Box::new(|c| c.vf_coef = -1.0)),
        ("ent_coef", Box::new(|c| c.ent_coef = f64::INFINITY)),
        ("max_grad_norm", Box::new(|c| c.max_grad_norm = 0.0)),
        ("n_epochs", Box::new(|c| c.n_epochs = 0)),
        ("n_minibatches", Box::new(|c| c.n_minibatches = 0)),
        ("frames_per_update", Box::new(|c| c.frames_per_update = 0)),
        ("updates", Box::new(|c| c.updates = 0)),
        ("num_envs", Box::new(|c| c.num_envs = 0)),
        ("num_envs", Box::new(|c| c.num_envs = 7)),
        ("value_hidden", Box::new(|c| c.value_hidden = vec![64, 0])),
        ("adam_eps", Box::new(|c| c.adam_eps = 0.0)),
        ("init_log_std", Box::new(|c| c.init_log_std = f64::NAN)),
        ("target_kl", Box::new(|c| c.target_kl = Some(-0.01))),
        (
            "n_minibatches",
            Box::new(|c| {
                c.frames_per_update = 16;
                c.n_minibatches = 32
            }),
        ),
    ];
    for (field, f) in cases {
        let mut c = PpoConfig::default();
        f(&mut c);
        assert_eq!(field_of(c.validate()), field, "{c:?}");
        // the core error the trainer loop sees names the field too
        let core: caaps_core::CoreError = c.validate().unwrap_err().into();
        assert!(core.to_string().contains(field), "{core}");
    }
    assert_eq!(
        caaps_pg::Ppo::new(PpoConfig::default(), &[64, 0])
            .err()
            .and_then(|e| e.field().map(str::to_owned))
            .as_deref(),
        Some("hidden")
    );
}

#[test]
fn reinforce_rejections_name_their_field() {
    ReinforceConfig::default().validate().unwrap();
    let cases: Vec<Case<ReinforceConfig>> = vec![
        ("iterations", Box::new(|c| c.iterations = 0)),
        ("episodes_per_iter", Box::new(|c| c.episodes_per_iter = 0)),
        ("learning_rate", Box::new(|c| c.learning_rate = -1.0)),
        ("temperature", Box::new(|c| c.temperature = 0.0)),
        ("baseline_decay", Box::new(|c| c.baseline_decay = 1.0)),
        ("value_hidden", Box::new(|c| c.value_hidden = vec![0])),
        (
            "value_learning_rate",
            Box::new(|c| c.value_learning_rate = 0.0),
        ),
        ("value_epochs", Box::new(|c| c.value_epochs = 0)),
        ("entropy_coef", Box::new(|c| c.entropy_coef = -0.1)),
        ("max_grad_norm", Box::new(|c| c.max_grad_norm = f64::NAN)),
        ("init_gain", Box::new(|c| c.init_gain = -1.0)),
        ("gae_lambda", Box::new(|c| c.gae_lambda = 1.1)),
    ];
    for (field, f) in cases {
        let mut c = ReinforceConfig::default();
        f(&mut c);
        assert_eq!(field_of(c.validate()), field, "{c:?}");
    }
}

#[test]
fn configs_deserialise_by_kind_and_refuse_unknown_fields() {
    let c: PgConfig =
        serde_json::from_str(r#"{"kind": "ppo", "updates": 3, "clip_range_vf": null}"#).unwrap();
    assert_eq!(
        c,
        PgConfig::Ppo(PpoConfig {
            updates: 3,
            clip_range_vf: None,
            ..Default::default()
        })
    );
    let r: PgConfig = serde_json::from_str(r#"{"kind": "reinforce", "baseline": "mean"}"#).unwrap();
    assert!(matches!(
        r,
        PgConfig::Reinforce(ReinforceConfig {
            baseline: caaps_pg::Baseline::Mean,
            ..
        })
    ));
    let h: PgConfig = serde_json::from_str(r#"{"kind": "hybrid"}"#).unwrap();
    h.validate().unwrap();
    assert!(serde_json::from_str::<PgConfig>(r#"{"kind": "ppo", "gama": 0.9}"#).is_err());
    assert!(serde_json::from_str::<PgConfig>(r#"{"kind": "reinforce", "lr": 0.1}"#).is_err());
    assert!(serde_json::from_str::<PgConfig>(r#"{"kind": "sac"}"#).is_err());
    let bad: PgConfig = serde_json::from_str(r#"{"kind": "ppo", "gamma": 2.0}"#).unwrap();
    assert_eq!(bad.validate().unwrap_err().field(), Some("gamma"));
}
