//! The experiment command end to end on a tiny budget: stages, resume,
//! report files, and config errors that name the key and line.

use caaps::experiment::{ExperimentConfig, ExperimentError, Quiet, Study, StudyEvent};

/// A study of `cfg`, opened (its folder claimed, checked and recorded).
fn open(cfg: ExperimentConfig, force: bool) -> Result<Study, ExperimentError> {
    let mut s = Study::new(cfg, force)?;
    s.open(&mut Quiet)?;
    Ok(s)
}

/// An error with its causes, `: `-separated.
fn chain(e: ExperimentError) -> String {
    format!("{:#}", anyhow::Error::from(e))
}

fn tiny(out: &std::path::Path, trainer: &str) -> String {
    format!(
        r#"
name = "tiny"
env = "Pendulum-v1"
out_dir = "{}"
[policies]
shapes = [[], [64]]
[policies.trainer]
kind = "ppo"
frames_per_update = 1000
updates = 2
n_minibatches = 4
[trainer]
{trainer}
[objective]
w = [0.0, 2.0]
rollouts_per_sample = 2
[evaluation]
validation_episodes = 4
test_episodes = 4
timing_steps = 400
"#,
        out.display()
    )
}

const CEM: &str = "kind = \"cem\"\nsamples = 16\nelites = 4\nepochs = 2";

#[test]
fn a_tiny_study_runs_resumes_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ExperimentConfig::from_toml(&tiny(dir.path(), CEM), "tiny.toml").unwrap();
    let s = open(cfg.clone(), false).unwrap();
    s.run(&mut Quiet).unwrap();
    for f in [
        "report.md",
        "report.json",
        "evaluation.json",
        "plots/return_vs_flops.svg",
        "plots/return_vs_flops.png",
        "plots/trajectory.svg",
        "plots/trajectory.png",
        "policies/policy_linear.safetensors",
        "selectors/w2/selector.safetensors",
        "selectors/w2/metrics.jsonl",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    let b = &report["baselines"][0];
    for k in ["name", "shape", "flops", "return_mean", "return_ci95"] {
        assert!(!b[k].is_null(), "baselines[0].{k}");
    }
    let c = &report["caaps"][1];
    for k in [
        "w",
        "trainer",
        "policy_flops",
        "selector_flops",
        "return_mean",
        "return_ci95",
        "usage",
    ] {
        assert!(!c[k].is_null(), "caaps[1].{k}");
    }
    assert_eq!(c["w"], 2.0);
    let usage: f64 = c["usage"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u.as_f64().unwrap())
        .sum();
    assert!((usage - 1.0).abs() < 1e-9);

    // A second run finds every stage done and reproduces the report.
    let before = std::fs::read_to_string(dir.path().join("evaluation.json")).unwrap();
    let sel = std::fs::metadata(dir.path().join("selectors/w2/selector.safetensors"))
        .unwrap()
        .modified()
        .unwrap();
    let s2 = open(cfg, false).unwrap();
    let mut reused = Vec::new();
    s2.run(&mut |e: &StudyEvent<'_>| match e {
        StudyEvent::SelectorReused { w, .. } => reused.push(format!("selector w={w}")),
        StudyEvent::EvaluationReused { .. } => reused.push("evaluation".into()),
        StudyEvent::PoliciesDone {
            trained, reused: r, ..
        } => reused.push(format!("policies {trained} trained, {r} reused")),
        _ => {}
    })
    .unwrap();
    assert_eq!(
        reused,
        [
            "policies 0 trained, 2 reused",
            "selector w=0",
            "selector w=2",
            "evaluation"
        ]
    );
    let sel2 = std::fs::metadata(dir.path().join("selectors/w2/selector.safetensors"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(sel, sel2, "the selector was retrained");
    assert_eq!(
        before,
        std::fs::read_to_string(dir.path().join("evaluation.json")).unwrap()
    );

    // Files trained with other settings than the config's are refused,
    // naming what differs, instead of being reused.
    // The study is refused before any stage runs, and the folder's
    // `config.toml` still records the config its files were trained with.
    let recorded = std::fs::read_to_string(dir.path().join("config.toml")).unwrap();
    let other_cem = tiny(dir.path(), CEM).replace("epochs = 2", "epochs = 3");
    let cfg3 = ExperimentConfig::from_toml(&other_cem, "tiny.toml").unwrap();
    let e = chain(open(cfg3.clone(), false).err().unwrap());
    assert!(
        e.contains("selector.safetensors") && e.contains("trainer.epochs: 2 -> 3"),
        "{e}"
    );
    let other_ppo = tiny(dir.path(), CEM).replace("updates = 2", "updates = 3");
    let cfg4 = ExperimentConfig::from_toml(&other_ppo, "tiny.toml").unwrap();
    let e = chain(open(cfg4.clone(), false).err().unwrap());
    assert!(e.contains("updates: 2 -> 3"), "{e}");
    assert_eq!(
        recorded,
        std::fs::read_to_string(dir.path().join("config.toml")).unwrap()
    );
    // The stages refuse too, for a study opened without the check.
    let s3 = Study {
        force: false,
        ..open(cfg3, true).unwrap()
    };
    let e = chain(s3.train_selectors(&mut Quiet).unwrap_err());
    assert!(e.contains("trainer"), "{e}");
    let s4 = Study {
        force: false,
        ..open(cfg4, true).unwrap()
    };
    let e = chain(s4.train_policies(&mut Quiet).unwrap_err());
    assert!(e.contains("updates: 2 -> 3"), "{e}");
}

#[test]
fn a_new_study_writes_nothing_until_it_is_opened() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("study");
    let cfg = ExperimentConfig::from_toml(&tiny(&out, CEM), "tiny.toml").unwrap();
    let mut s = Study::new(cfg, false).unwrap();
    assert!(!out.exists(), "Study::new wrote the folder");
    // A stage refuses to run before the folder is claimed.
    let e = chain(s.train_policies(&mut Quiet).unwrap_err());
    assert!(e.contains("not open"), "{e}");
    assert!(!out.exists());
    // Opening claims the folder, sweeps it and records the config.
    std::fs::create_dir_all(out.join("policies")).unwrap();
    std::fs::write(out.join("policies/x.safetensors"), "torn").unwrap();
    let mut aside = Vec::new();
    s.open(&mut |e: &StudyEvent<'_>| {
        if let StudyEvent::SetAside { moved_to, .. } = e {
            aside.push(moved_to.to_path_buf());
        }
    })
    .unwrap();
    assert_eq!(aside, [out.join("policies/x.safetensors.corrupt")]);
    assert!(out.join(".lock").exists() && out.join("config.toml").exists());
    drop(s);
    assert!(!out.join(".lock").exists());
}

#[test]
fn config_errors_name_the_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = tiny(dir.path(), CEM).replace(
        "rollouts_per_sample = 2",
        "rollouts_per_sample = 2\nroll_outs = 3",
    );
    let e = ExperimentConfig::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("roll_outs") && e.contains("line"), "{e}");

    let text = tiny(dir.path(), "kind = \"cem\"\nsamples = 4\nelites = 8");
    let e = chain(ExperimentConfig::from_toml(&text, "x.toml").unwrap_err());
    assert!(e.contains("elites"), "{e}");

    let text = tiny(dir.path(), "kind = \"annealing\"");
    let e = ExperimentConfig::from_toml(&text, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("annealing"), "{e}");

    let text = tiny(dir.path(), CEM).replace("w = [0.0, 2.0]", "w = []");
    let e = chain(ExperimentConfig::from_toml(&text, "x.toml").unwrap_err());
    assert!(e.contains("objective.w"), "{e}");

    let text = tiny(dir.path(), CEM).replace("Pendulum-v1", "Pendulum-v9");
    let cfg = ExperimentConfig::from_toml(&text, "x.toml").unwrap();
    let e = chain(Study::new(cfg, false).err().unwrap());
    assert!(e.contains("Pendulum-v9"), "{e}");
}

#[test]
fn the_embedded_main_job_config_parses() {
    let text = include_str!("../examples/configs/pendulum.toml");
    ExperimentConfig::from_toml(text, "pendulum.toml").unwrap();
}

#[test]
fn cascade_and_budget_variants_run_through_the_same_command() {
    for (variant, rows) in [
        ("[selector]\nkind = \"cascade\"\n", 2usize),
        ("[selector]\nkind = \"budget\"\ncurve_points = 3\n", 3),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let text = tiny(dir.path(), CEM).replace("[trainer]", &format!("{variant}[trainer]"));
        let cfg = ExperimentConfig::from_toml(&text, "tiny.toml").unwrap();
        let s = open(cfg, false).unwrap();
        s.run(&mut Quiet).unwrap();
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
                .unwrap();
        let caaps = report["caaps"].as_array().unwrap();
        assert_eq!(caaps.len(), rows, "{variant}");
        for c in caaps {
            let usage: f64 = c["usage"]
                .as_array()
                .unwrap()
                .iter()
                .map(|u| u.as_f64().unwrap())
                .sum();
            assert!((usage - 1.0).abs() < 1e-9);
            assert!(c["policy_flops"].as_f64().unwrap() > 0.0);
        }
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(md.contains("Table B.2"));
        // the selectors are reused when only what the evaluation reads
        // changes, refused when what they were trained with does
        let eval_only = text.replace("curve_points = 3", "curve_points = 5");
        let s = open(
            ExperimentConfig::from_toml(&eval_only, "t.toml").unwrap(),
            false,
        )
        .unwrap();
        s.train_selectors(&mut Quiet).unwrap();
        let trained_otherwise = text.replace("epochs = 2", "epochs = 3");
        let e = chain(
            open(
                ExperimentConfig::from_toml(&trained_otherwise, "t.toml").unwrap(),
                false,
            )
            .err()
            .unwrap(),
        );
        assert!(
            e.contains("differing: trainer.epochs: 2 -> 3)"),
            "{variant}: {e}"
        );
    }
    // a budget selector needs CEM
    let dir = tempfile::tempdir().unwrap();
    let text = tiny(dir.path(), "kind = \"reinforce\"")
        .replace("[trainer]", "[selector]\nkind = \"budget\"\n[trainer]");
    let e = chain(ExperimentConfig::from_toml(&text, "x.toml").unwrap_err());
    assert!(e.contains("cem"), "{e}");
}

#[test]
fn reinforce_and_hybrid_train_selectors_through_the_same_command() {
    for trainer in [
        "kind = \"reinforce\"\niterations = 2\nepisodes_per_iter = 2",
        "kind = \"hybrid\"\npg_steps = 1\n[trainer.cem]\nsamples = 8\nelites = 2\nepochs = 2",
    ] {
        let dir = tempfile::tempdir().unwrap();
        let text = tiny(dir.path(), trainer);
        let cfg = match ExperimentConfig::from_toml(&text, "tiny.toml") {
            Ok(c) => c,
            Err(e) => panic!("{trainer}: {}", chain(e)),
        };
        let s = open(cfg, false).unwrap();
        s.train_policies(&mut Quiet).unwrap();
        s.train_selectors(&mut Quiet).unwrap();
        assert!(
            dir.path()
                .join("selectors/w2/selector.safetensors")
                .exists(),
            "{trainer}"
        );
    }
}

/// An evaluator that counts the calls of the hybrid's seam
/// (`Evaluator::gather`) and serves them one item at a time, as a
/// distributed evaluator splits them.
struct CountingGather(std::sync::atomic::AtomicUsize);

impl caaps::core::Evaluator for CountingGather {
    fn evaluate(
        &self,
        objective: &dyn caaps::core::Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> caaps::core::Result<Vec<f64>> {
        caaps::core::SerialEvaluator.evaluate(objective, population, seeds)
    }
    fn workers(&self) -> usize {
        1
    }
    fn gather(
        &self,
        n: usize,
        run: &caaps::core::ItemBlock<'_>,
    ) -> caaps::core::Result<Vec<Vec<u8>>> {
        self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.extend(run(i..i + 1)?);
        }
        Ok(out)
    }
}

#[test]
fn the_hybrid_trains_through_the_study_evaluator() {
    let trainer =
        "kind = \"hybrid\"\npg_steps = 1\n[trainer.cem]\nsamples = 6\nelites = 2\nepochs = 2";
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cfg =
        |d: &std::path::Path| ExperimentConfig::from_toml(&tiny(d, trainer), "tiny.toml").unwrap();
    let local = open(cfg(a.path()), false).unwrap();
    local.train_policies(&mut Quiet).unwrap();
    local.train_selectors(&mut Quiet).unwrap();
    // the same candidates, the selectors trained through another evaluator
    fn copy(from: &std::path::Path, to: &std::path::Path) {
        std::fs::create_dir_all(to).unwrap();
        for f in std::fs::read_dir(from).unwrap() {
            let f = f.unwrap();
            if f.file_type().unwrap().is_dir() {
                copy(&f.path(), &to.join(f.file_name()));
            } else {
                std::fs::copy(f.path(), to.join(f.file_name())).unwrap();
            }
        }
    }
    copy(&a.path().join("policies"), &b.path().join("policies"));
    let counter = std::sync::Arc::new(CountingGather(Default::default()));
    let other = open(cfg(b.path()), false)
        .unwrap()
        .with_evaluator(counter.clone());
    other.train_policies(&mut Quiet).unwrap();
    other.train_selectors(&mut Quiet).unwrap();
    // two collective steps a generation, 2 generations, 2 values of w
    assert_eq!(
        counter.0.load(std::sync::atomic::Ordering::Relaxed),
        2 * 2 * 2
    );
    for w in [0.0, 2.0] {
        let bits = |s: &Study| -> Vec<u64> {
            s.selector(w)
                .unwrap()
                .params_flat()
                .iter()
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(bits(&other), bits(&local), "w = {w}");
    }
}

#[test]
fn every_shipped_config_parses() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs");
    let mut n = 0;
    for dir in [root.clone(), root.join("ablations")] {
        for f in std::fs::read_dir(&dir).unwrap() {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                if let Err(e) = ExperimentConfig::from_file(&p) {
                    panic!("{}: {}", p.display(), chain(e));
                }
                n += 1;
            }
        }
    }
    assert!(n >= 5, "found only {n} configs");
}

#[test]
fn a_distillation_teacher_must_be_one_of_the_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let text = tiny(dir.path(), CEM).replace(
        "[trainer]",
        "[policies.distill]\nteacher = [32]\nstudents = [[]]\n[trainer]",
    );
    let e = chain(ExperimentConfig::from_toml(&text, "tiny.toml").unwrap_err());
    assert!(e.contains("policies.distill.teacher"), "{e}");
    // keep per student needs one value per student
    let text = tiny(dir.path(), CEM).replace(
        "[trainer]",
        "[policies.distill]\nstudents = [[]]\nstudent_keep = [0.3, 1.0]\n[trainer]",
    );
    let e = ExperimentConfig::from_toml(&text, "tiny.toml")
        .and_then(|c| open(c, false))
        .err()
        .map(chain)
        .unwrap_or_default();
    assert!(e.contains("student_keep"), "{e}");
}

#[test]
fn the_best_teacher_is_chosen_on_validation_episodes_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let text = tiny(dir.path(), CEM)
        .replace("shapes = [[], [64]]", "shapes = [[], [8], [16]]")
        .replace(
            "[trainer]",
            "[policies.distill]\nteacher = \"best\"\nstudents = [[]]\nrounds = 1\nepisodes_per_round = 1\nepochs = 1\n[trainer]",
        );
    let cfg = ExperimentConfig::from_toml(&text, "tiny.toml").unwrap();
    let s = open(cfg.clone(), false).unwrap();
    let mut chosen = Vec::new();
    let mut distilled_from = Vec::new();
    s.run(&mut |e: &StudyEvent<'_>| match e {
        StudyEvent::TeacherChosen {
            teacher, returns, ..
        } => chosen.push((teacher.to_string(), returns.to_vec())),
        StudyEvent::Distilled { teacher, .. } => distilled_from.push(teacher.to_string()),
        _ => {}
    })
    .unwrap();
    assert_eq!(chosen.len(), 1, "{chosen:?}");
    let (teacher, returns) = &chosen[0];
    // The two trained shapes, in order; the best of them is the teacher.
    let names: Vec<&str> = returns.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["[8]", "[16]"]);
    let best = if returns[1].1 > returns[0].1 {
        "[16]"
    } else {
        "[8]"
    };
    assert_eq!(teacher, best);
    assert_eq!(distilled_from, [best]);
    // The evaluation stage's own validation means give the same choice.
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
            .unwrap();
    for (name, r) in returns {
        let row = report["baselines"]
            .as_array()
            .unwrap()
            .iter()
            .find(|b| b["name"] == name.as_str())
            .unwrap_or_else(|| panic!("{name} not in the report"));
        assert_eq!(
            row["validation"]["return_mean"].as_f64(),
            Some(*r),
            "{name}"
        );
        assert_eq!(row["source"], "ppo", "{name}");
    }
    let rec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("policies/teacher.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(rec["name"], best.to_string());
    // A rerun chooses again, the same, and reuses the student.
    let s = open(cfg, false).unwrap();
    let mut again = 0;
    s.run(&mut |e: &StudyEvent<'_>| match e {
        StudyEvent::TeacherChosen { teacher, .. } => {
            assert_eq!(*teacher, best);
            again += 1;
        }
        StudyEvent::Distilled { .. } => panic!("the student was distilled again"),
        _ => {}
    })
    .unwrap();
    assert_eq!(again, 1);
}

#[test]
fn the_best_teacher_needs_students_and_a_trained_shape() {
    let dir = tempfile::tempdir().unwrap();
    for (distill, want) in [
        ("teacher = \"best\"", "needs `students`"),
        ("teacher = \"best\"\nstudents = [[], [64]]", "every shape"),
        (
            "teacher = \"largest\"\nstudents = [[]]",
            "unknown teacher rule `largest`",
        ),
    ] {
        let text = tiny(dir.path(), CEM).replace(
            "[trainer]",
            &format!("[policies.distill]\n{distill}\n[trainer]"),
        );
        let e = chain(ExperimentConfig::from_toml(&text, "tiny.toml").unwrap_err());
        assert!(e.contains(want), "{distill}: {e}");
        assert!(e.contains("teacher"), "{distill}: {e}");
    }
}

#[test]
fn a_distilled_student_with_another_recipe_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let distil = |rounds: usize| {
        tiny(dir.path(), CEM).replace(
            "[trainer]",
            &format!(
                "[policies.distill]\nstudents = [[]]\nrounds = {rounds}\nepisodes_per_round = 1\nepochs = 1\n[trainer]"
            ),
        )
    };
    let cfg = ExperimentConfig::from_toml(&distil(1), "tiny.toml").unwrap();
    let s = open(cfg.clone(), false).unwrap();
    s.train_policies(&mut Quiet).unwrap();
    let student = dir.path().join("policies/policy_linear.safetensors");
    let bytes = std::fs::read(&student).unwrap();
    // The same recipe reuses the file.
    let again = open(cfg, false).unwrap();
    again.train_policies(&mut Quiet).unwrap();
    assert_eq!(bytes, std::fs::read(&student).unwrap());
    // Another recipe is refused up front and by the stage, naming the field.
    let other = ExperimentConfig::from_toml(&distil(2), "tiny.toml").unwrap();
    let e = chain(open(other.clone(), false).err().unwrap());
    assert!(
        e.contains("policy_linear") && e.contains("distill.rounds: 1 -> 2"),
        "{e}"
    );
    let s2 = Study {
        force: false,
        ..open(other, true).unwrap()
    };
    let e = chain(s2.train_policies(&mut Quiet).unwrap_err());
    assert!(e.contains("distill.rounds: 1 -> 2"), "{e}");
}

#[test]
fn a_distilled_student_can_be_finetuned_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let text = |updates: usize| {
        tiny(dir.path(), CEM).replace(
            "[trainer]",
            &format!(
                "[policies.distill]\nstudents = [[]]\nrounds = 1\nepisodes_per_round = 1\nepochs = 1\n\
                 [policies.distill.finetune]\nlog_std = -1.0\n\
                 [policies.distill.finetune.ppo]\nframes_per_update = 1000\nn_minibatches = 4\nupdates = {updates}\nvalue_warmup = 1\n[trainer]"
            ),
        )
    };
    let cfg = ExperimentConfig::from_toml(&text(3), "tiny.toml").unwrap();
    let s = open(cfg.clone(), false).unwrap();
    s.train_policies(&mut Quiet).unwrap();
    let p = dir.path().join("policies");
    let (tuned, meta) =
        caaps_core::model::load_policy(&p.join("policy_linear.safetensors")).unwrap();
    let (dagger, _) =
        caaps_core::model::load_policy(&p.join("policy_linear.distilled.safetensors")).unwrap();
    assert_eq!(meta.extra["finetune_frames"], "3000");
    let record = meta
        .trained_with
        .expect("a student records what it was trained with");
    assert!(!record.settings["finetune"].is_null(), "{record:?}");
    assert_eq!(tuned.log_std.len(), 1);
    assert_ne!(tuned.params_flat(), dagger.params_flat());
    // A run killed after its fine-tuning's checkpoint resumes from it (the
    // checkpoint is refused if the starting policy read back differs) and
    // gives the file of the uninterrupted run.
    let bytes = std::fs::read(p.join("policy_linear.safetensors")).unwrap();
    assert!(p.join("policy_linear.finetune.ckpt.json").exists());
    std::fs::remove_file(p.join("policy_linear.safetensors")).unwrap();
    let again = open(cfg, false).unwrap();
    again.train_policies(&mut Quiet).unwrap();
    assert_eq!(
        bytes,
        std::fs::read(p.join("policy_linear.safetensors")).unwrap()
    );
    // Another fine-tuning is refused, naming it.
    let other = ExperimentConfig::from_toml(&text(4), "tiny.toml").unwrap();
    let e = chain(open(other, false).err().unwrap());
    assert!(
        e.contains("policy_linear") && e.contains("distill.finetune.ppo.updates: 3 -> 4"),
        "{e}"
    );
    // A fine-tuning of a shape that is not a student is a config error.
    let bad = text(3).replace(
        "[policies.distill.finetune]\n",
        "[policies.distill.finetune]\nstudents = [[64]]\n",
    );
    let e = ExperimentConfig::from_toml(&bad, "tiny.toml")
        .and_then(|c| open(c, false))
        .err()
        .map(chain)
        .unwrap_or_default();
    assert!(e.contains("finetune.students"), "{e}");
}
