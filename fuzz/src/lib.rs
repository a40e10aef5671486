//! The bodies of the fuzz targets, written once: `fuzz/fuzz_targets/*.rs`
//! (cargo-fuzz, nightly) call them on libFuzzer's inputs, and the root
//! package's `tests/fuzz_corpus.rs` (stable) includes this file and replays
//! every input of `fuzz/corpus/<target>/` and `fuzz/artifacts/<target>/`.
//!
//! Each body hands the bytes to one parser of the project and, when it
//! accepts them, uses the result the way the project would (a forward pass
//! of every network read, the checks a run makes on a config), so that a
//! value the parser lets through but the code after it cannot handle shows
//! up as a crash here. Every body returns whether the parser accepted the
//! input; the fuzz targets ignore it, the corpus test checks it for the
//! seeds that are valid files. Nothing here may panic, abort or allocate
//! without bound: every bad input must be an error.

use caaps_core::{ForwardBuf, Mlp};

/// The names of the targets, as in `fuzz/fuzz_targets/<name>.rs` and
/// `fuzz/corpus/<name>/`.
pub const TARGETS: [&str; 5] = [
    "study_config",
    "model_file",
    "checkpoint",
    "rover_config",
    "trace",
];

/// Runs the target named `name` on `data`; `None` for an unknown name.
pub fn run(name: &str, data: &[u8]) -> Option<bool> {
    Some(match name {
        "study_config" => study_config(data),
        "model_file" => model_file(data),
        "checkpoint" => checkpoint(data),
        "rover_config" => rover_config(data),
        "trace" => trace(data),
        _ => return None,
    })
}

/// A forward pass and the deterministic action of `m` on a fixed input, and
/// its summary numbers: what every user of a loaded network does first.
fn exercise_mlp(m: &Mlp) {
    let _ = (
        m.flops(),
        m.num_params(),
        m.max_width(),
        m.find_non_finite(),
    );
    let obs: Vec<f64> = (0..m.obs_dim()).map(|i| i as f64 * 0.25 - 1.0).collect();
    let mut buf = ForwardBuf::for_mlp(m);
    let mut out = vec![0.0_f32; m.out_dim()];
    let mut action = vec![0.0_f64; m.action_dim()];
    m.act_with(&obs, &mut buf, &mut out, &mut action);
    let _ = m.params_flat();
}

/// The study config parser with its validation
/// (`caaps::experiment::ExperimentConfig::from_toml`), then what a study
/// derives from an accepted config before it touches the disk: the seeds
/// of both episode sets, the training seeds, the output folder, and the
/// [`caaps::experiment::Study`] itself (`Study::new` checks the environment
/// id and the memory estimate and writes nothing), with its per-seed
/// studies.
pub fn study_config(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(cfg) = caaps::experiment::ExperimentConfig::from_toml(text, "<fuzz>") else {
        return false;
    };
    let _ = cfg.evaluation.validation_seeds();
    let _ = cfg.evaluation.test_seeds();
    let _ = cfg.training_seeds();
    let _ = cfg.out_dir();
    let _ = toml::to_string(&cfg);
    if let Ok(study) = caaps::experiment::Study::new(cfg, false) {
        let _ = study.seed_studies().len();
    }
    true
}

/// The model-file loader (`caaps_core::model::parse_mlp`, what `load_mlp`
/// runs on a file's bytes), then a forward pass of the network read and,
/// for a selector file, the selector built from it.
pub fn model_file(data: &[u8]) -> bool {
    let Ok((mlp, kind, _meta)) = caaps_core::model::parse_mlp(data, "<fuzz>") else {
        return false;
    };
    exercise_mlp(&mlp);
    if kind == caaps_core::model::ModelKind::Selector {
        let _ = caaps_core::MlpSelector::from_mlp(mlp);
    }
    true
}

/// The checkpoint reader (`caaps_core::trainer::parse_checkpoint`, what a
/// resumed run reads) with the state of every public trainer: CEM, PPO,
/// REINFORCE, the hybrid and cascade REINFORCE; every network a state
/// holds gets a forward pass. True if some state type accepted the input.
pub fn checkpoint(data: &[u8]) -> bool {
    use caaps_core::trainer::parse_checkpoint;
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let mut ok = false;
    if let Ok((_, s)) = parse_checkpoint::<caaps_cem::CemState>(text, "<fuzz>") {
        let _ = (s.dim(), s.mean_var());
        ok = true;
    }
    if let Ok((_, s)) = parse_checkpoint::<caaps_pg::PpoState>(text, "<fuzz>") {
        exercise_mlp(&s.policy);
        exercise_mlp(&s.value);
        exercise_mlp(s.selected_policy());
        ok = true;
    }
    if let Ok((_, s)) = parse_checkpoint::<caaps_pg::ReinforceState>(text, "<fuzz>") {
        exercise_mlp(s.selector.net());
        let _ = s.params();
        ok = true;
    }
    if let Ok((_, s)) = parse_checkpoint::<caaps_pg::HybridState>(text, "<fuzz>") {
        let _ = s.cem.mean_var();
        ok = true;
    }
    if let Ok((_, s)) = parse_checkpoint::<caaps_cascade::CascadeReinforceState>(text, "<fuzz>") {
        s.gates.iter().for_each(exercise_mlp);
        let _ = s.params();
        ok = true;
    }
    ok
}

/// The rover study config (`caaps_obks::config::StudyConfig::from_toml_str`),
/// then the checks each experiment makes on its section before it runs, and
/// the TOML a run writes back.
pub fn rover_config(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(cfg) = caaps_obks::config::StudyConfig::from_toml_str(text, "<fuzz>") else {
        return false;
    };
    let _ = cfg.select.validate();
    let _ = cfg.placement.terrain.validate();
    let _ = cfg.placement.rover.validate();
    let _ = cfg.traverse.terrain.validate();
    let _ = cfg.traverse.rover.validate();
    let _ = cfg.traverse.planner.validate();
    let _ = cfg.to_toml_string();
    true
}

/// The Gymnasium trace reader (`caaps_envs::trace`), in both layouts, then
/// a one-step replay of the first steps of every classic-control episode
/// (`set_state` to the recorded state, `step` with the recorded action), as
/// the conformance test does. True if every line is an episode of one
/// layout (and there is at least one).
pub fn trace(data: &[u8]) -> bool {
    use caaps_envs::trace::{Episode, MujocoEpisode, episodes};
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let classic = episodes::<Episode>(text);
    let mujoco = episodes::<MujocoEpisode>(text);
    let all_ok = !classic.is_empty()
        && classic
            .iter()
            .zip(&mujoco)
            .all(|((_, c), (_, m))| c.is_ok() || m.is_ok());
    let reg = caaps_envs::registry();
    for ep in classic.into_iter().filter_map(|(_, e)| e.ok()) {
        if caaps_envs::MUJOCO_IDS.contains(&ep.env.as_str()) {
            continue;
        }
        let Ok(mut env) = reg.make(&ep.env) else {
            continue;
        };
        env.reset(ep.seed);
        let mut state = &ep.init_state;
        for s in ep.steps.iter().take(64) {
            let _ = env.set_state(state);
            let _ = env.step(&s.action.to_vec());
            state = &s.state;
        }
    }
    all_ok
}
