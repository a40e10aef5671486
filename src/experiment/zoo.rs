//! The model zoo: trained models shipped in the repository (`models/`),
//! one folder per training seed of a study, each with a `MANIFEST.toml`
//! that names every file with its sha256, what trained it and the returns
//! the project measured with it.
//!
//! A study starts from a zoo set with `zoo = "FOLDER"` in its config
//! ([`ExperimentConfig::zoo`](super::ExperimentConfig::zoo)): when the
//! study's folder is opened, every file of the set that the folder does
//! not hold yet is checked against its manifest's sha256 (a mismatch is
//! refused, naming the file) and copied in; then the study's usual checks
//! run on it (a model trained otherwise than the config asks is refused,
//! naming the differing settings), and the stages that find their files
//! skip their training. For a study with several training seeds, `FOLDER`
//! holds one set per seed, `seed<k>/MANIFEST.toml`.
//!
//! `caaps zoo [FOLDER]` lists the sets under a folder (default `models`)
//! with their manifests' numbers and checks every file; `caaps zoo add
//! STUDY DEST` ships an evaluated study's models as sets ([`ship`]).
//!
//! ```
//! use caaps::experiment::zoo::{ZooSet, sha256_hex};
//!
//! let dir = tempfile::tempdir()?;
//! std::fs::write(dir.path().join("a.bin"), b"abc")?;
//! let digest = sha256_hex(b"abc");
//! assert_eq!(&digest[..8], "ba7816bf");
//! std::fs::write(
//!     dir.path().join("MANIFEST.toml"),
//!     format!("env = \"Pendulum-v1\"\n[[model]]\nfile = \"a.bin\"\nsha256 = \"{digest}\"\n"),
//! )?;
//! let set = ZooSet::load(dir.path())?;
//! set.verify()?; // every file as the manifest says
//! std::fs::write(dir.path().join("a.bin"), b"abd")?;
//! let e = set.verify().unwrap_err().to_string();
//! assert!(e.contains("a.bin") && e.contains("sha256"), "{e}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::error::{ExperimentError, Result};

/// The manifest's file name in every set's folder.
pub const MANIFEST: &str = "MANIFEST.toml";

/// A set's `MANIFEST.toml`.
#[derive(Clone, Debug, Deserialize)]
pub struct Manifest {
    /// The environment every model of the set was trained on.
    pub env: Option<String>,
    /// The study's training seed the set comes from.
    pub training_seed: Option<u64>,
    /// The files.
    #[serde(default)]
    pub model: Vec<ZooModel>,
}

/// One file of a set, as its manifest describes it.
#[derive(Clone, Debug, Deserialize)]
pub struct ZooModel {
    /// Path inside the set's folder (as inside a study's folder:
    /// `policies/policy_64.safetensors`, `selectors/w2/selector.safetensors`).
    pub file: PathBuf,
    /// sha256 of the file, 64 lowercase hexadecimal digits.
    pub sha256: String,
    /// `policy` or `selector`.
    pub kind: Option<String>,
    /// The name the study's report gives it.
    pub name: Option<String>,
    /// Hidden widths.
    pub shape: Option<Vec<usize>>,
    /// What trained it (`ppo`, `distill`, `cem`, ...).
    pub trainer: Option<String>,
    /// Environment frames of its training, where the trainer counts them.
    pub frames: Option<u64>,
    /// Mean undiscounted return over the study's test episodes.
    pub test_return: Option<f64>,
    /// 95% half-width of `test_return` (Student t).
    pub test_ci95: Option<f64>,
    /// Mean undiscounted return over the study's validation episodes.
    pub validation_return: Option<f64>,
}

/// A set: a folder and its manifest.
#[derive(Clone, Debug)]
pub struct ZooSet {
    /// The folder holding `MANIFEST.toml`.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: Manifest,
}

/// sha256 of `bytes` as 64 lowercase hexadecimal digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(64);
    for b in Sha256::digest(bytes) {
        write!(s, "{b:02x}").expect("writing to a String");
    }
    s
}

/// Whether `p` is a path inside a folder: relative, with no `..`, `.`
/// or root component.
fn inside_folder(p: &Path) -> bool {
    p.is_relative()
        && p.components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

fn zoo_error(dir: &Path, file: Option<&Path>, message: String) -> ExperimentError {
    ExperimentError::Zoo {
        set: dir.to_path_buf(),
        file: file.map(Path::to_path_buf),
        message,
    }
}

impl ZooSet {
    /// Reads `dir/MANIFEST.toml`.
    ///
    /// # Errors
    ///
    /// [`ExperimentError::Io`] if it cannot be read; [`ExperimentError::Zoo`]
    /// if it does not parse, lists no file, or lists a file with a path
    /// outside the folder, twice, or with a malformed sha256.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST);
        let text =
            std::fs::read_to_string(&path).map_err(|e| ExperimentError::io("reading", &path, e))?;
        let manifest: Manifest = toml::from_str(&text)
            .map_err(|e| zoo_error(dir, Some(Path::new(MANIFEST)), e.to_string()))?;
        if manifest.model.is_empty() {
            return Err(zoo_error(
                dir,
                Some(Path::new(MANIFEST)),
                "lists no model ([[model]] tables with `file` and `sha256`)".into(),
            ));
        }
        for (i, m) in manifest.model.iter().enumerate() {
            if !inside_folder(&m.file) {
                return Err(zoo_error(
                    dir,
                    Some(&m.file),
                    "is not a path inside the set's folder".into(),
                ));
            }
            if m.sha256.len() != 64
                || !m
                    .sha256
                    .bytes()
                    .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
            {
                return Err(zoo_error(
                    dir,
                    Some(&m.file),
                    format!(
                        "sha256 {:?} is not 64 lowercase hexadecimal digits",
                        m.sha256
                    ),
                ));
            }
            if manifest.model[..i].iter().any(|o| o.file == m.file) {
                return Err(zoo_error(dir, Some(&m.file), "is listed twice".into()));
            }
        }
        Ok(ZooSet {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Every set under `root` (`root` itself included), in path order.
    ///
    /// # Errors
    ///
    /// A folder that cannot be listed, or a manifest that does not load
    /// ([`ZooSet::load`]).
    pub fn find(root: &Path) -> Result<Vec<ZooSet>> {
        let mut sets = Vec::new();
        let mut todo = vec![root.to_path_buf()];
        while let Some(dir) = todo.pop() {
            if dir.join(MANIFEST).is_file() {
                sets.push(ZooSet::load(&dir)?);
            }
            let entries =
                std::fs::read_dir(&dir).map_err(|e| ExperimentError::io("listing", &dir, e))?;
            for e in entries {
                let e = e.map_err(|e| ExperimentError::io("listing", &dir, e))?;
                if e.file_type()
                    .map_err(|err| ExperimentError::io("listing", e.path(), err))?
                    .is_dir()
                {
                    todo.push(e.path());
                }
            }
        }
        sets.sort_by(|a, b| a.dir.cmp(&b.dir));
        Ok(sets)
    }

    /// Reads one file of the set and checks it against its sha256.
    ///
    /// # Errors
    ///
    /// [`ExperimentError::Io`] if it cannot be read, [`ExperimentError::Zoo`]
    /// naming the file and both digests if it is not what the manifest says.
    pub fn read_checked(&self, m: &ZooModel) -> Result<Vec<u8>> {
        let path = self.dir.join(&m.file);
        let bytes = std::fs::read(&path).map_err(|e| ExperimentError::io("reading", &path, e))?;
        let got = sha256_hex(&bytes);
        if got != m.sha256 {
            return Err(zoo_error(
                &self.dir,
                Some(&m.file),
                format!(
                    "sha256 {got} is not the manifest's {}: the file was changed after the manifest was written",
                    m.sha256
                ),
            ));
        }
        Ok(bytes)
    }

    /// Checks every file of the set against its sha256.
    ///
    /// # Errors
    ///
    /// The first file that cannot be read or does not match
    /// ([`ZooSet::read_checked`]).
    pub fn verify(&self) -> Result<()> {
        for m in &self.manifest.model {
            self.read_checked(m)?;
        }
        Ok(())
    }

    /// Refuses a set made for another environment or training seed than a
    /// study's.
    ///
    /// # Errors
    ///
    /// [`ExperimentError::Zoo`] naming what differs.
    pub fn check_for(&self, env: &str, seed: u64) -> Result<()> {
        if let Some(e) = &self.manifest.env
            && e != env
        {
            return Err(zoo_error(
                &self.dir,
                None,
                format!("holds models of {e}, but the study's env is {env}"),
            ));
        }
        if let Some(s) = self.manifest.training_seed
            && s != seed
        {
            return Err(zoo_error(
                &self.dir,
                None,
                format!("holds models of training seed {s}, but the study's seed is {seed}"),
            ));
        }
        Ok(())
    }

    /// Copies every file of the set that `study_dir` does not hold yet into
    /// it (at the same path), each checked against its sha256 first; a file
    /// already there is the study's own and stays. Returns how many were
    /// copied.
    ///
    /// # Errors
    ///
    /// A file that does not match its sha256 (nothing of the set is copied
    /// then: all are checked before the first is written), or one that
    /// cannot be written.
    pub fn seed_into(&self, study_dir: &Path) -> Result<usize> {
        let mut todo = Vec::new();
        for m in &self.manifest.model {
            let target = study_dir.join(&m.file);
            if !target.exists() {
                todo.push((target, self.read_checked(m)?));
            }
        }
        for (target, bytes) in &todo {
            if let Some(parent) = target.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(|e| ExperimentError::io("creating", parent, e))?;
            }
            caaps_core::write_atomic(target, bytes)
                .map_err(|e| ExperimentError::from(e).on_file("writing", target))?;
        }
        Ok(todo.len())
    }

    /// The set's table for `caaps zoo`: one line per file with its kind,
    /// name, trainer, frames and returns, and whether its sha256 matches.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        let m = &self.manifest;
        let _ = writeln!(
            s,
            "{}  env {}  training seed {}",
            self.dir.display(),
            m.env.as_deref().unwrap_or("?"),
            m.training_seed
                .map_or_else(|| "?".to_string(), |k| k.to_string())
        );
        let _ = writeln!(
            s,
            "  {:<9} {:<22} {:<8} {:>9} {:>18} {:>11}  sha256",
            "kind", "name", "trainer", "frames", "test return", "validation"
        );
        for f in &m.model {
            let ok = match self.read_checked(f) {
                Ok(_) => "ok".to_string(),
                Err(e) => format!("MISMATCH ({e})"),
            };
            let test = match (f.test_return, f.test_ci95) {
                (Some(r), Some(c)) => format!("{r:.2} ± {c:.2}"),
                (Some(r), None) => format!("{r:.2}"),
                _ => "-".into(),
            };
            let _ = writeln!(
                s,
                "  {:<9} {:<22} {:<8} {:>9} {:>18} {:>11}  {ok}",
                f.kind.as_deref().unwrap_or("-"),
                f.name
                    .clone()
                    .unwrap_or_else(|| f.file.display().to_string()),
                f.trainer.as_deref().unwrap_or("-"),
                f.frames.map_or_else(|| "-".into(), |n| n.to_string()),
                test,
                f.validation_return
                    .map_or_else(|| "-".into(), |r| format!("{r:.2}")),
            );
        }
        s
    }
}

/// The set a study of training seed `seed` starts from, given the
/// config's `zoo` folder: the folder itself when it holds a manifest and
/// the study has one training seed, else `zoo/seed<k>`.
///
/// # Errors
///
/// [`ExperimentError::Zoo`] if neither holds a manifest, or a manifest
/// does not load.
pub fn set_for(zoo: &Path, seed: u64, multi: bool) -> Result<ZooSet> {
    let per_seed = zoo.join(format!("seed{seed}"));
    if !multi && zoo.join(MANIFEST).is_file() {
        return ZooSet::load(zoo);
    }
    if per_seed.join(MANIFEST).is_file() {
        return ZooSet::load(&per_seed);
    }
    if multi && zoo.join(MANIFEST).is_file() {
        return Err(zoo_error(
            zoo,
            None,
            format!(
                "is one set, but the study has several training seeds: it needs a set per seed, {}",
                per_seed.join(MANIFEST).display()
            ),
        ));
    }
    Err(zoo_error(
        zoo,
        None,
        format!(
            "holds no set for training seed {seed}: neither {} nor {} exists",
            zoo.join(MANIFEST).display(),
            per_seed.join(MANIFEST).display()
        ),
    ))
}

/// Ships a study's trained models as zoo sets: `caaps zoo add STUDY DEST`.
///
/// For a study of one training seed (`STUDY/evaluation.json`), one set in
/// `dest`; for a multi-seed study, one per seed (`dest/seed<k>`). Each set
/// holds every single policy and selector the evaluation measured, at the
/// study's own paths, the study's `config.toml`, and a `MANIFEST.toml`
/// written from the files (sha256, what trained them, from their
/// `trained_with` record) and from `evaluation.json` (test and
/// validation returns). The sets are loaded back and verified before
/// returning.
///
/// # Errors
///
/// A study without an evaluation (run `caaps evaluate` first), a model
/// file outside the study's folder (given by `policies.files`: ship those
/// files themselves), a file that cannot be read or written, or `dest`
/// already holding a manifest (a shipped set is not overwritten).
pub fn ship(study: &Path, dest: &Path) -> Result<Vec<ZooSet>> {
    if study.join("evaluation.json").is_file() {
        return Ok(vec![ship_one(study, dest)?]);
    }
    let mut seeds = Vec::new();
    if let Ok(entries) = std::fs::read_dir(study) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(k) = name
                .strip_prefix("seed")
                .and_then(|k| k.parse::<u64>().ok())
                && e.path().join("evaluation.json").is_file()
            {
                seeds.push((k, name));
            }
        }
    }
    if seeds.is_empty() {
        return Err(zoo_error(
            study,
            None,
            "holds no evaluation.json, nor do seed<k> folders in it: run `caaps evaluate` on the study first".into(),
        ));
    }
    seeds.sort();
    seeds
        .iter()
        .map(|(_, name)| ship_one(&study.join(name), &dest.join(name)))
        .collect()
}

/// One model of a set being shipped: its path in the study and what the
/// manifest says of it.
struct Shipped {
    file: PathBuf,
    kind: &'static str,
    name: String,
    validation: f64,
    test: (f64, f64),
}

fn ship_one(study: &Path, dest: &Path) -> Result<ZooSet> {
    use super::study::Evaluation;
    if dest.join(MANIFEST).exists() {
        return Err(zoo_error(
            dest,
            Some(Path::new(MANIFEST)),
            "exists: a shipped set is not overwritten (remove it first)".into(),
        ));
    }
    let eval_path = study.join("evaluation.json");
    let text =
        std::fs::read(&eval_path).map_err(|e| ExperimentError::io("reading", &eval_path, e))?;
    let eval: Evaluation = serde_json::from_slice(&text)?;
    let cfg_path = study.join(super::study::layout::CONFIG);
    let cfg_text = std::fs::read_to_string(&cfg_path).ok();
    let seed = cfg_text
        .as_deref()
        .and_then(|t| super::ExperimentConfig::from_toml(t, &cfg_path.display().to_string()).ok())
        .map(|c| c.seed);

    let mut models: Vec<Shipped> = eval
        .baselines
        .iter()
        .map(|b| Shipped {
            file: b.file.clone(),
            kind: "policy",
            name: b.name.clone(),
            validation: b.validation.task_return.mean,
            test: (b.report.task_return.mean, b.report.task_return.ci95),
        })
        .collect();
    for c in &eval.caaps {
        if let Some(f) = &c.selector_file {
            models.push(Shipped {
                file: f.clone(),
                kind: "selector",
                name: format!("selector w{}", c.w),
                validation: c.validation.task_return.mean,
                test: (c.report.task_return.mean, c.report.task_return.ci95),
            });
        }
    }
    models.dedup_by(|a, b| a.file == b.file);

    let mut manifest = String::new();
    let _ = writeln!(
        manifest,
        "# Trained models of the study in {}, shipped by `caaps zoo add`.\n\
         # Returns: the study's test episodes ({} from seed {}) and validation episodes\n\
         # ({} from seed {}), undiscounted; test_ci95 is the 95% half-width (Student t).\n",
        study.display(),
        eval.protocol.test_episodes,
        eval.protocol.test_seed,
        eval.protocol.validation_episodes,
        eval.protocol.validation_seed,
    );
    let _ = writeln!(manifest, "env = {:?}", eval.env);
    if let Some(s) = seed {
        let _ = writeln!(manifest, "training_seed = {s}");
    }
    let mut copies = Vec::new();
    for m in &models {
        if !inside_folder(&m.file) {
            return Err(zoo_error(
                study,
                Some(&m.file),
                "is outside the study's folder (given by `policies.files`?): ship those files themselves".into(),
            ));
        }
        let src = study.join(&m.file);
        let bytes = std::fs::read(&src).map_err(|e| ExperimentError::io("reading", &src, e))?;
        let info = caaps_core::model::inspect(&src)
            .map_err(|e| ExperimentError::from(e).on_file("reading", &src))?;
        let tw = info.meta.trained_with.as_ref();
        let _ = writeln!(manifest, "\n[[model]]");
        let _ = writeln!(
            manifest,
            "file = {:?}",
            m.file.to_string_lossy().replace('\\', "/")
        );
        let _ = writeln!(manifest, "sha256 = {:?}", sha256_hex(&bytes));
        let _ = writeln!(manifest, "kind = {:?}", m.kind);
        let _ = writeln!(manifest, "name = {:?}", m.name);
        let _ = writeln!(manifest, "shape = {:?}", info.hidden);
        if let Some(t) = tw.and_then(|t| t.trainer.as_deref()) {
            let _ = writeln!(manifest, "trainer = {t:?}");
        }
        if let Some(s) = tw.and_then(|t| t.seed) {
            let _ = writeln!(manifest, "trainer_seed = {s}");
        }
        if let Some(f) = info
            .meta
            .extra
            .get("frames")
            .and_then(|f| f.parse::<u64>().ok())
        {
            let _ = writeln!(manifest, "frames = {f}");
        }
        let _ = writeln!(manifest, "test_return = {:.2}", m.test.0);
        let _ = writeln!(manifest, "test_ci95 = {:.2}", m.test.1);
        let _ = writeln!(manifest, "validation_return = {:.2}", m.validation);
        let _ = writeln!(
            manifest,
            "# the full training settings: the file's `trained_with` record (`caaps info FILE`)"
        );
        copies.push((dest.join(&m.file), bytes));
    }
    if let Some(t) = &cfg_text {
        copies.push((
            dest.join(super::study::layout::CONFIG),
            t.clone().into_bytes(),
        ));
    }
    copies.push((dest.join(MANIFEST), manifest.into_bytes()));
    for (target, bytes) in &copies {
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| ExperimentError::io("creating", parent, e))?;
        }
        caaps_core::write_atomic(target, bytes)
            .map_err(|e| ExperimentError::from(e).on_file("writing", target))?;
    }
    let set = ZooSet::load(dest)?;
    set.verify()?;
    Ok(set)
}
