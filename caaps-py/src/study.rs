//! The `caaps run` study from Python.

use std::path::PathBuf;

use caaps::experiment::{
    Channel, ExperimentConfig, ExperimentError, Study, StudyEvent, StudyObserver,
};
use pyo3::prelude::*;

use crate::error;

/// With `progress`, prints the lines of the `caaps` command
/// ([`StudyEvent::line`], the command's own formatting) through Python's
/// `sys.stdout` and `sys.stderr`, and draws the trainers' progress bars;
/// without, nothing.
struct Lines(bool);

impl StudyObserver for Lines {
    fn event(&mut self, event: &StudyEvent<'_>) {
        if !self.0 {
            return;
        }
        if let Some((channel, line)) = event.line() {
            print_line(channel, &line);
        }
    }
    fn progress_bars(&self) -> bool {
        self.0
    }
}

/// Writes `line` and a newline to Python's `sys.stdout` (or `sys.stderr`)
/// and flushes it, so that the lines of a study show where Python's own
/// output goes (a terminal, a notebook, pytest's capture) in order with
/// it. A write that raises is reported through `sys.unraisablehook` and
/// does not stop the study.
pub fn print_line(channel: Channel, line: &str) {
    Python::attach(|py| {
        let name = match channel {
            Channel::Stdout => "stdout",
            Channel::Stderr => "stderr",
        };
        let write = || -> PyResult<()> {
            let stream = py.import("sys")?.getattr(name)?;
            if stream.is_none() {
                return Ok(());
            }
            stream.call_method1("write", (format!("{line}\n"),))?;
            stream.call_method0("flush")?;
            Ok(())
        };
        if let Err(e) = write() {
            e.write_unraisable(py, None);
        }
    });
}

/// Runs the study of a config and returns its report.json as text, with
/// the study folder.
///
/// `toml` is the text of a study config (`origin` names it in errors; a
/// config file's relative model paths are resolved against `base`), or
/// `json`, the same config as a JSON object. `out_dir` overrides the
/// config's output folder; `force` redoes every stage. `progress` prints
/// the command's line per event (Python's `sys.stdout`, the lock and torn
/// file lines on `sys.stderr`) and draws the trainers' progress bars. The
/// GIL is released while the study runs (taken for each line).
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
        let mut obs = Lines(progress);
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
