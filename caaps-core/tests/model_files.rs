//! Model files: round trip and every rejection.

use std::path::Path;

use caaps_core::model::{ModelMeta, load_policy, load_selector, save_policy, save_selector};
use caaps_core::{Activation, Head, Mlp, MlpSelector, RunningNorm, rng::rng};

fn policy() -> Mlp {
    let mut m = Mlp::new(3, &[8, 8], 2, Activation::Tanh, Head::Gaussian);
    m.init_orthogonal(0.01, &mut rng(1));
    m.log_std = vec![-0.5, 0.25];
    let mut n = RunningNorm::new(3);
    n.update(&[1.0, 2.0, 3.0, 2.0, 0.0, -1.0]);
    m.norm = Some(n);
    m
}

fn meta() -> ModelMeta {
    ModelMeta {
        env_id: Some("Pendulum-v1".into()),
        name: Some("[8,8]".into()),
        ..Default::default()
    }
}

#[test]
fn policy_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p.safetensors");
    let m = policy();
    save_policy(&p, &m, &meta()).unwrap();
    let (back, md) = load_policy(&p).unwrap();
    assert_eq!(md.env_id.as_deref(), Some("Pendulum-v1"));
    assert_eq!(back.layers(), m.layers());
    assert_eq!(back.log_std, m.log_std);
    let (a, b) = (back.norm.unwrap(), m.norm.unwrap());
    assert_eq!(a.mean, b.mean);
    assert_eq!(a.var, b.var);
    // a selector file is not a policy
    assert!(
        load_selector(&p)
            .unwrap_err()
            .to_string()
            .contains("policy file")
    );
}

#[test]
fn equal_models_give_equal_bytes() {
    // The metadata goes through a HashMap, whose order differs between
    // instances; the saved header is sorted, so ten saves are one file.
    let dir = tempfile::tempdir().unwrap();
    let mut md = meta();
    for k in 0..12 {
        md.extra.insert(format!("key{k}"), format!("value {k}"));
    }
    let files: Vec<Vec<u8>> = (0..10)
        .map(|i| {
            let p = dir.path().join(format!("p{i}.safetensors"));
            save_policy(&p, &policy(), &md).unwrap();
            std::fs::read(&p).unwrap()
        })
        .collect();
    assert!(files.iter().all(|f| f == &files[0]));
    let (back, md2) = load_policy(&dir.path().join("p3.safetensors")).unwrap();
    assert_eq!(back.layers(), policy().layers());
    assert_eq!(md2.extra.get("key7").map(String::as_str), Some("value 7"));
}

#[test]
fn selector_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s.safetensors");
    let mut s = MlpSelector::thesis(3, 4);
    let params: Vec<f64> = (0..s.num_params()).map(|i| i as f64 * 0.01).collect();
    s.set_params_flat(&params).unwrap();
    let md = ModelMeta {
        candidates: Some(vec!["a".into(), "b".into(), "c".into(), "d".into()]),
        ..Default::default()
    };
    save_selector(&p, &s, &md).unwrap();
    let (back, md2) = load_selector(&p).unwrap();
    assert_eq!(back.net().layers(), s.net().layers());
    assert_eq!(md2.candidates, md.candidates);
}

/// Rewrites a saved policy file with one tensor or metadata entry changed.
fn tamper(src: &Path, dst: &Path, f: impl Fn(&mut serde_json::Value)) {
    let bytes = std::fs::read(src).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    f(&mut header);
    let h = serde_json::to_vec(&header).unwrap();
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    std::fs::write(dst, out).unwrap();
}

#[test]
fn bad_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    save_policy(&good, &policy(), &meta()).unwrap();
    let bad = dir.path().join("bad.safetensors");

    // truncated
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_policy(&bad).unwrap_err().to_string();
    assert!(e.contains("truncated or corrupt"), "{e}");

    // missing file
    assert!(load_policy(&dir.path().join("nope")).is_err());

    // metadata says another shape than the tensors have
    tamper(&good, &bad, |h| {
        h["__metadata__"]["hidden"] = "[8, 9]".into()
    });
    let e = load_policy(&bad).unwrap_err().to_string();
    assert!(e.contains("shape"), "{e}");

    // a missing tensor
    tamper(&good, &bad, |h| {
        let t = h["log_std"].clone();
        h.as_object_mut().unwrap().remove("log_std");
        h["renamed"] = t;
    });
    let e = load_policy(&bad).unwrap_err().to_string();
    assert!(e.contains("missing tensor `log_std`"), "{e}");

    // not a caaps file
    tamper(&good, &bad, |h| {
        h["__metadata__"]["format"] = "other".into()
    });
    assert!(
        load_policy(&bad)
            .unwrap_err()
            .to_string()
            .contains("format")
    );

    // NaN weight
    let mut m = policy();
    m.layers_mut()[1].w[3] = f32::NAN;
    save_policy(&bad, &m, &meta()).unwrap();
    let e = load_policy(&bad).unwrap_err().to_string();
    assert!(
        e.contains("layers.1.weight") && e.contains("non-finite"),
        "{e}"
    );
}

#[test]
fn a_file_of_the_older_keys_loads_into_the_record() {
    use caaps_core::TrainedWith;
    let dir = tempfile::tempdir().unwrap();
    // A PPO file as written before the record: its keys in `extra`.
    let p = dir.path().join("old.safetensors");
    let mut old = meta();
    for (k, v) in [
        ("trainer", "ppo"),
        ("seed", "12"),
        ("ppo_config", r#"{"updates":4,"gamma":0.99}"#),
        ("frames", "2048"),
    ] {
        old.extra.insert(k.into(), v.into());
    }
    save_policy(&p, &policy(), &old).unwrap();
    let (_, back) = load_policy(&p).unwrap();
    let want = TrainedWith::new("ppo")
        .seed(12)
        .settings(&serde_json::json!({"updates": 4, "gamma": 0.99}));
    let want = TrainedWith {
        env_id: back.env_id.clone(),
        ..want
    };
    assert_eq!(back.trained_with, Some(want.clone()));
    // Only the informational keys stay in `extra`.
    assert_eq!(back.extra.keys().collect::<Vec<_>>(), ["frames"]);
    // Written again, it is one key, and reads back the same.
    let q = dir.path().join("new.safetensors");
    save_policy(&q, &policy(), &back).unwrap();
    let (_, again) = load_policy(&q).unwrap();
    assert_eq!(again, back);

    // A student and a selector of the older keys.
    let mut student = meta();
    for (k, v) in [
        ("trainer", "distill"),
        ("teacher", "[64]"),
        ("seed", "3"),
        ("distill_config", r#"{"rounds":8}"#),
    ] {
        student.extra.insert(k.into(), v.into());
    }
    save_policy(&p, &policy(), &student).unwrap();
    let rec = load_policy(&p).unwrap().1.trained_with.unwrap();
    assert_eq!(
        (rec.trainer.as_deref(), rec.teacher.as_deref(), rec.seed),
        (Some("distill"), Some("[64]"), Some(3))
    );
    assert_eq!(rec.settings["rounds"], 8);
    let mut sel = meta();
    sel.extra.insert("settings".into(), r#"{"seed":1}"#.into());
    save_policy(&p, &policy(), &sel).unwrap();
    let rec = load_policy(&p).unwrap().1.trained_with.unwrap();
    assert_eq!(
        (rec.trainer, rec.settings["seed"].as_u64()),
        (None, Some(1))
    );

    // Settings that do not parse are an error naming the key.
    let mut bad = meta();
    bad.extra.insert("ppo_config".into(), "{ torn".into());
    save_policy(&p, &policy(), &bad).unwrap();
    let e = load_policy(&p).unwrap_err().to_string();
    assert!(e.contains("ppo_config"), "{e}");
    // And so does a record that does not parse.
    let mut bad = meta();
    bad.extra.insert("trained_with".into(), "[1]".into());
    save_policy(&p, &policy(), &bad).unwrap();
    let e = load_policy(&p).unwrap_err().to_string();
    assert!(e.contains("trained_with"), "{e}");
    // A file without any of the keys has no record.
    save_policy(&p, &policy(), &meta()).unwrap();
    assert_eq!(load_policy(&p).unwrap().1.trained_with, None);
}
