//! The folder of a study: every file name and path, in one place.
//!
//! ```text
//! <out>/
//!   .lock                                  the run's claim on the folder (`lock.rs`)
//!   config.toml                            the config the folder's files were trained with
//!   policies/
//!     <stem>.safetensors                   a candidate: PPO-trained, distilled or fine-tuned
//!                                          (`<stem>`: caaps_pg::shape_stem, `policy_64x64`)
//!     <stem>.ckpt.json, <stem>.jsonl       its PPO run's checkpoint and curve (caaps-pg)
//!     <stem>.distilled.safetensors         a fine-tuned student's DAgger result
//!     <stem>.finetune.ckpt.json, .jsonl    its PPO fine-tuning's checkpoint and curve
//!     <stem>.baseline.safetensors          a distilled baseline (not a candidate)
//!   selectors/
//!     w<w>/selector.safetensors            the plain selector of `w`
//!     w<w>/gate_<k>.safetensors            or a cascade's gates (caaps_cascade::gate_path)
//!     w<w>/checkpoint.json, metrics.jsonl  its trainer's checkpoint and curve
//!     budget/selector.safetensors          or the budget-conditioned selector (every `w`),
//!     budget/checkpoint.json, metrics.jsonl  with its checkpoint and curve
//!   evaluation.json                        stage 3's measurements
//!   report.md, report.json                 stage 4's report
//!   plots/return_vs_flops.{svg,png}, plots/trajectory.{svg,png}
//!   seed<k>/                               with `seeds = [...]`: one complete study per seed
//!                                          (the top level then holds the across-seed report)
//! ```
//!
//! [`Layout`] names the files of one folder; the [`Study`] methods at the
//! end combine it with the config (which candidates, which selector kind).

use std::path::{Path, PathBuf};

use super::Study;
use crate::experiment::config::SelectorConfig;

/// The lock file's name.
pub const LOCK: &str = ".lock";
/// The recorded config's name.
pub const CONFIG: &str = "config.toml";
/// The evaluation's name.
pub const EVALUATION: &str = "evaluation.json";
/// The markdown report's name.
pub const REPORT_MD: &str = "report.md";
/// The JSON report's name.
pub const REPORT_JSON: &str = "report.json";
/// A trained selector's name in its folder.
pub const SELECTOR: &str = "selector.safetensors";
/// A selector trainer's checkpoint's name in its folder.
pub const CHECKPOINT: &str = "checkpoint.json";
/// A selector trainer's metrics' name in its folder.
pub const METRICS: &str = "metrics.jsonl";
/// The suffix of a model file.
const MODEL_EXT: &str = ".safetensors";

/// `w<w>`: how a cost weight names its folder and its selector.
pub fn w_tag(w: f64) -> String {
    format!("w{w}")
}

/// The files of the study folder `root`.
#[derive(Clone, Copy, Debug)]
pub struct Layout<'a> {
    root: &'a Path,
}

impl<'a> Layout<'a> {
    /// The layout of the folder `root`.
    pub fn new(root: &'a Path) -> Self {
        Layout { root }
    }

    /// The folder.
    pub fn root(&self) -> &'a Path {
        self.root
    }

    /// `.lock`.
    pub fn lock(&self) -> PathBuf {
        self.root.join(LOCK)
    }

    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.root.join(CONFIG)
    }

    /// `seed<k>/`, the study of training seed `seed` of a multi-seed study.
    pub fn seed_dir(&self, seed: u64) -> PathBuf {
        self.root.join(format!("seed{seed}"))
    }

    /// `policies/`.
    pub fn policies_dir(&self) -> PathBuf {
        self.root.join("policies")
    }

    /// `policies/<stem>.safetensors`, the trained candidate of hidden
    /// widths `shape`.
    pub fn candidate(&self, shape: &[usize]) -> PathBuf {
        self.policies_dir()
            .join(format!("{}{MODEL_EXT}", caaps_pg::shape_stem(shape)))
    }

    /// `policies/<stem>.baseline.safetensors`, the distilled baseline of
    /// hidden widths `shape`.
    pub fn baseline(&self, shape: &[usize]) -> PathBuf {
        self.policies_dir().join(format!(
            "{}.baseline{MODEL_EXT}",
            caaps_pg::shape_stem(shape)
        ))
    }

    /// The stem of a student's model file (its name without
    /// `.safetensors`), `None` for another name.
    pub fn student_stem(file: &Path) -> Option<&str> {
        file.file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(MODEL_EXT))
    }

    /// `policies/<stem>.distilled.safetensors`, a fine-tuned student's
    /// DAgger result.
    pub fn dagger(&self, stem: &str) -> PathBuf {
        self.policies_dir()
            .join(format!("{stem}.distilled{MODEL_EXT}"))
    }

    /// `<stem>.finetune`, the stem of a student's PPO fine-tuning files
    /// (its checkpoint and curve, named by caaps-pg).
    pub fn finetune_stem(stem: &str) -> String {
        format!("{stem}.finetune")
    }

    /// `selectors/w<w>/`.
    pub fn selector_dir(&self, w: f64) -> PathBuf {
        self.root.join("selectors").join(w_tag(w))
    }

    /// `selectors/budget/`.
    pub fn budget_dir(&self) -> PathBuf {
        self.root.join("selectors").join("budget")
    }

    /// `dir/checkpoint.json`, a selector trainer's checkpoint.
    pub fn checkpoint(dir: &Path) -> PathBuf {
        dir.join(CHECKPOINT)
    }

    /// `dir/metrics.jsonl`, a selector trainer's curve.
    pub fn metrics(dir: &Path) -> PathBuf {
        dir.join(METRICS)
    }

    /// `evaluation.json`.
    pub fn evaluation(&self) -> PathBuf {
        self.root.join(EVALUATION)
    }

    /// `report.md`.
    pub fn report_md(&self) -> PathBuf {
        self.root.join(REPORT_MD)
    }

    /// `report.json`.
    pub fn report_json(&self) -> PathBuf {
        self.root.join(REPORT_JSON)
    }

    /// `plots/`.
    pub fn plots_dir(&self) -> PathBuf {
        self.root.join("plots")
    }

    /// `plots/<name>.<ext>`.
    pub fn plot(&self, name: &str, ext: &str) -> PathBuf {
        self.plots_dir().join(format!("{name}.{ext}"))
    }

    /// `path` relative to the folder where it lies inside it.
    pub fn relative(&self, path: &Path) -> PathBuf {
        path.strip_prefix(self.root)
            .map(Path::to_path_buf)
            .unwrap_or_else(|_| path.to_path_buf())
    }
}

impl Study {
    /// The files of this study's folder.
    pub fn layout(&self) -> Layout<'_> {
        Layout::new(&self.out)
    }

    /// The candidate model files, in order (trained or given).
    pub fn policy_files(&self) -> Vec<PathBuf> {
        if !self.cfg.policies.files.is_empty() {
            return self.cfg.policies.files.clone();
        }
        let l = self.layout();
        self.cfg
            .policies
            .shapes
            .iter()
            .map(|h| l.candidate(h))
            .collect()
    }

    /// The model files of the distilled baselines, in the order of
    /// `policies.baselines`.
    pub fn baseline_files(&self) -> Vec<PathBuf> {
        let l = self.layout();
        self.cfg
            .policies
            .baselines
            .iter()
            .map(|h| l.baseline(h))
            .collect()
    }

    /// The model file of `w`'s trained selector, the one that records how
    /// it was trained: the plain selector, a cascade's first gate, or the
    /// budget selector (one for every `w`).
    pub(super) fn selector_file(&self, w: f64) -> PathBuf {
        let l = self.layout();
        match &self.cfg.selector {
            SelectorConfig::Mlp { .. } => l.selector_dir(w).join(SELECTOR),
            SelectorConfig::Cascade(_) => caaps_cascade::gate_path(&l.selector_dir(w), 0),
            SelectorConfig::Budget(_) => l.budget_dir().join(SELECTOR),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_names_of_a_study_folder() {
        let l = Layout::new(Path::new("runs/x"));
        assert_eq!(
            l.candidate(&[64, 64]),
            Path::new("runs/x/policies/policy_64x64.safetensors")
        );
        assert_eq!(
            l.baseline(&[8]),
            Path::new("runs/x/policies/policy_8.baseline.safetensors")
        );
        let linear = l.candidate(&[]);
        let stem = Layout::student_stem(&linear).unwrap();
        assert_eq!(stem, "policy_linear");
        assert_eq!(
            l.dagger(stem),
            Path::new("runs/x/policies/policy_linear.distilled.safetensors")
        );
        assert_eq!(Layout::finetune_stem(stem), "policy_linear.finetune");
        assert_eq!(l.selector_dir(0.5), Path::new("runs/x/selectors/w0.5"));
        assert_eq!(
            Layout::checkpoint(&l.budget_dir()),
            Path::new("runs/x/selectors/budget/checkpoint.json")
        );
        assert_eq!(
            l.plot("trajectory", "svg"),
            Path::new("runs/x/plots/trajectory.svg")
        );
        assert_eq!(l.seed_dir(3), Path::new("runs/x/seed3"));
        assert_eq!(l.relative(&l.evaluation()), Path::new("evaluation.json"));
        assert_eq!(
            l.relative(Path::new("/elsewhere/m.safetensors")),
            Path::new("/elsewhere/m.safetensors")
        );
    }
}
