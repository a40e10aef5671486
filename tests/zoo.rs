//! The model zoo (`models/`): every shipped file is what its manifest says,
//! and a study that names a set starts from it, refusing a changed file or
//! a set made for another environment or seed by name.

use std::path::{Path, PathBuf};

use caaps::experiment::zoo::{MANIFEST, ZooSet, set_for};
use caaps::experiment::{ExperimentConfig, ExperimentError, Quiet, Study, StudyEvent};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

#[test]
fn every_shipped_file_matches_its_manifest() {
    let sets = ZooSet::find(&root().join("models")).unwrap();
    assert!(sets.len() >= 5, "the five Pendulum seeds at least");
    let mut files = 0;
    for set in &sets {
        set.verify().unwrap();
        files += set.manifest.model.len();
        // Every file of the set's folder is in its manifest (nothing
        // shipped unlisted), apart from the manifest and the config.
        let mut stack = vec![set.dir.clone()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                    continue;
                }
                let rel = p.strip_prefix(&set.dir).unwrap();
                if rel == Path::new(MANIFEST) || rel == Path::new("config.toml") {
                    continue;
                }
                assert!(
                    set.manifest.model.iter().any(|m| m.file == rel),
                    "{}: not in its manifest",
                    p.display()
                );
            }
        }
    }
    // The test data of caaps-envs has a manifest too.
    ZooSet::load(&root().join("caaps-envs/tests/data"))
        .unwrap()
        .verify()
        .unwrap();
    assert!(files >= 50, "{files}");
    // The whole zoo stays small (issue 17: under 20 MB).
    fn size(d: &Path) -> u64 {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                if p.is_dir() {
                    size(&p)
                } else {
                    p.metadata().unwrap().len()
                }
            })
            .sum()
    }
    let bytes = size(&root().join("models"));
    assert!(bytes < 20 << 20, "models/ is {bytes} bytes");
}

/// The five-seed Pendulum config, writing to `out`, starting from `zoo`.
fn seeds_config(out: &Path, zoo: &Path) -> ExperimentConfig {
    let path = root().join("examples/configs/pendulum_seeds.toml");
    let mut cfg = ExperimentConfig::from_file(&path).unwrap();
    cfg.out_dir = Some(out.to_path_buf());
    cfg.zoo = Some(zoo.to_path_buf());
    cfg
}

#[test]
fn a_study_starts_from_its_zoo_set_and_trains_nothing_shipped() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("study");
    let cfg = seeds_config(&out, &root().join("models/pendulum_seeds"));
    let mut study = Study::new(cfg, false).unwrap();
    let mut seeded = Vec::new();
    let mut obs = |e: &StudyEvent<'_>| {
        if let StudyEvent::ZooSeeded {
            copied, shipped, ..
        } = e
        {
            seeded.push((*copied, *shipped));
        }
    };
    study.open(&mut obs).unwrap();
    assert_eq!(seeded, vec![(10, 10); 5]);
    // The files are the shipped ones, byte for byte.
    let a = std::fs::read(out.join("seed3/policies/policy_64x64.safetensors")).unwrap();
    let b =
        std::fs::read(root().join("models/pendulum_seeds/seed3/policies/policy_64x64.safetensors"))
            .unwrap();
    assert_eq!(a, b);
    // Stages 1 and 2 find every file and train nothing.
    let mut trained = 0;
    let mut count = |e: &StudyEvent<'_>| {
        if matches!(
            e,
            StudyEvent::Distilled { .. } | StudyEvent::SelectorTrained { .. }
        ) {
            trained += 1;
        }
    };
    study.train_policies(&mut count).unwrap();
    study.train_selectors(&mut count).unwrap();
    assert_eq!(trained, 0);
    drop(study);
    // A second open copies nothing: the folder holds its own files now.
    let cfg = seeds_config(&out, &root().join("models/pendulum_seeds"));
    let mut again = Study::new(cfg, false).unwrap();
    let mut copied = 0;
    again
        .open(&mut |e: &StudyEvent<'_>| {
            if let StudyEvent::ZooSeeded { copied: c, .. } = e {
                copied += c;
            }
        })
        .unwrap();
    assert_eq!(copied, 0);
}

fn zoo_error(e: ExperimentError) -> String {
    let mut s = e.to_string();
    let mut src = std::error::Error::source(&e);
    while let Some(c) = src {
        s += &format!(": {c}");
        src = c.source();
    }
    s
}

#[test]
fn a_changed_file_or_a_foreign_set_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let zoo = tmp.path().join("zoo");
    copy_dir(&root().join("models/pendulum_seeds"), &zoo);
    // One byte of one selector changed: the study refuses, naming the set
    // and the file, and copies nothing of that set.
    let f = zoo.join("seed2/selectors/w1/selector.safetensors");
    let mut bytes = std::fs::read(&f).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&f, bytes).unwrap();
    let out = tmp.path().join("study");
    let mut study = Study::new(seeds_config(&out, &zoo), false).unwrap();
    let e = zoo_error(study.open(&mut Quiet).unwrap_err());
    assert!(
        e.contains("seed2")
            && e.contains("selectors/w1/selector.safetensors")
            && e.contains("sha256"),
        "{e}"
    );
    assert!(
        !out.join("seed2/policies").exists(),
        "nothing of seed 2 copied"
    );
    drop(study);

    // A set of another seed, or another environment.
    let set = set_for(&zoo, 1, true).unwrap();
    let e = set.check_for("Pendulum-v1", 7).unwrap_err().to_string();
    assert!(
        e.contains("training seed 1") && e.contains("seed is 7"),
        "{e}"
    );
    let e = set.check_for("CartPole-v1", 1).unwrap_err().to_string();
    assert!(
        e.contains("Pendulum-v1") && e.contains("CartPole-v1"),
        "{e}"
    );
    // A folder with no set for the seed.
    let e = set_for(&zoo, 9, true).unwrap_err().to_string();
    assert!(e.contains("no set for training seed 9"), "{e}");
    // One set where the study has several seeds.
    let e = set_for(&zoo.join("seed0"), 0, true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("several training seeds"), "{e}");

    // Manifests that cannot be right.
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for (text, want) in [
        (
            "[[model]]\nfile = \"../x\"\nsha256 = \"00\"\n",
            "inside the set's folder",
        ),
        (
            "[[model]]\nfile = \"x\"\nsha256 = \"00\"\n",
            "64 lowercase hexadecimal",
        ),
        ("env = \"Pendulum-v1\"\n", "lists no model"),
        ("[[model]]\nfile = 3\n", "MANIFEST.toml"),
    ] {
        std::fs::write(bad.join(MANIFEST), text).unwrap();
        let e = ZooSet::load(&bad).unwrap_err().to_string();
        assert!(e.contains(want), "{text:?}: {e}");
    }
}

#[test]
fn a_fresh_evaluation_of_a_shipped_set_ships_the_same_manifest() {
    // The main job's config on the shipped seed-0 set: nothing is trained,
    // the evaluation is redone, and `zoo add` writes a manifest whose
    // files and returns are those of the shipped one, entry by entry.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("study");
    let shipped = root().join("models/pendulum_seeds/seed0");
    let mut cfg =
        ExperimentConfig::from_file(&root().join("examples/configs/pendulum.toml")).unwrap();
    cfg.out_dir = Some(out.clone());
    cfg.zoo = Some(shipped.clone());
    let mut study = Study::new(cfg, false).unwrap();
    study.open(&mut Quiet).unwrap();
    study.evaluate(&mut Quiet).unwrap();
    let dest = tmp.path().join("set");
    let sets = caaps::experiment::zoo::ship(&out, &dest).unwrap();
    assert_eq!(sets.len(), 1);
    let old = ZooSet::load(&shipped).unwrap().manifest;
    let new = &sets[0].manifest;
    assert_eq!(new.env, old.env);
    assert_eq!(new.training_seed, Some(0));
    assert_eq!(new.model.len(), old.model.len());
    for m in &old.model {
        let n = new.model.iter().find(|n| n.file == m.file).unwrap();
        assert_eq!(n.sha256, m.sha256, "{}", m.file.display());
        assert_eq!(
            (n.test_return, n.test_ci95, n.validation_return),
            (m.test_return, m.test_ci95, m.validation_return),
            "{}",
            m.file.display()
        );
        assert_eq!((&n.kind, &n.shape), (&m.kind, &m.shape));
    }
    // A set is not shipped over another.
    let e = caaps::experiment::zoo::ship(&out, &dest)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not overwritten"), "{e}");
    // A study that was not evaluated has nothing to ship.
    let e = caaps::experiment::zoo::ship(tmp.path(), &tmp.path().join("x"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("run `caaps evaluate`"), "{e}");
}
