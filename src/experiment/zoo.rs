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
//! with their manifests' numbers and checks every file.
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
            let inside = m.file.is_relative()
                && m.file
                    .components()
                    .all(|c| matches!(c, std::path::Component::Normal(_)));
            if !inside {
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
