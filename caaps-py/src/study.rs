//! The `caaps run` study from Python.

use std::path::PathBuf;

use caaps::experiment::{ExperimentConfig, ExperimentError, Study, StudyEvent, StudyObserver};
use pyo3::prelude::*;

use crate::error;

/// Draws the trainers' progress bars, as the command does, when asked.
struct Bars(bool);

impl StudyObserver for Bars {
    fn event(&mut self, _event: &StudyEvent<'_>) {}
    fn progress_bars(&self) -> bool {
        self.0
    }
}

/// Runs the study of a config and returns its report.json as text, with
/// the study folder.
///
/// `toml` is the text of a study config (`origin` names it in errors; a
/// config file's relative model paths are resolved against `base`), or
/// `json`, the same config as a JSON object. `out_dir` overrides the
/// config's output folder; `force` redoes every stage. The GIL is released
/// while the study runs.
#[pyfunction]
#[pyo3(signature = (text, origin, is_json = false, base = None, out_dir = None, force = false, progress = false))]
#[allow(clippy::too_many_arguments)]
pub fn run_study(
    py: Python<'_>,
    text: &str,
    origin: &str,
    is_json: bool,
    base: Option<PathBuf>,
    out_dir: Option<PathBuf>,
    force: bool,
    progress: bool,
) -> PyResult<(String, String)> {
    let mut cfg = if is_json {
        let cfg: ExperimentConfig =
            serde_json::from_str(text).map_err(|e| error::value_error(format!("{origin}: {e}")))?;
        cfg.validate()
            .map_err(|e| ExperimentError::InvalidConfig {
                origin: origin.to_string(),
                source: Box::new(e),
            })
            .map_err(error::experiment)?;
        cfg
    } else {
        ExperimentConfig::from_toml(text, origin).map_err(error::experiment)?
    };
    if let Some(b) = base {
        for f in &mut cfg.policies.files {
            if f.is_relative() {
                *f = b.join(&*f);
            }
        }
    }
    if let Some(o) = out_dir {
        cfg.out_dir = Some(o);
    }
    let root = cfg.out_dir();
    let report = py.detach(|| -> Result<PathBuf, ExperimentError> {
        let mut s = Study::new(cfg, force)?;
        let mut obs = Bars(progress);
        s.open(&mut obs)?;
        s.run(&mut obs)?;
        Ok(s.layout().report_json())
    });
    let report = report.map_err(error::experiment)?;
    let text = std::fs::read_to_string(&report).map_err(|e| {
        error::core(caaps_core::CoreError::Io {
            path: report.display().to_string(),
            source: e,
        })
    })?;
    Ok((text, root.display().to_string()))
}
