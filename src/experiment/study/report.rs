//! Stage 4: the report of each training seed and, with several, the
//! across-seed report in the study folder.
//!
//! The report is written from `evaluation.json` alone
//! ([`crate::experiment::report`] holds what it says and how it is
//! decided), so it can be rewritten without evaluating again.

use super::Study;
use super::observer::{StudyEvent, StudyObserver};
use crate::experiment::error::Result;
use crate::experiment::report::{write_report, write_seeds_report};

impl Study {
    /// Stage 4 for one training seed.
    pub(super) fn report_one(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        let e = self.load_evaluation()?;
        write_report(&self.out, &self.cfg, &e)?;
        obs.event(&StudyEvent::ReportWritten {
            path: &self.layout().report_md(),
        });
        Ok(())
    }

    /// With several training seeds, the across-seed report from every
    /// seed's evaluation (nothing for one seed).
    pub(super) fn write_seeds_report(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        if !self.is_multi() {
            return Ok(());
        }
        let evals = self
            .seed_studies()
            .iter()
            .map(Study::load_evaluation)
            .collect::<Result<Vec<_>>>()?;
        write_seeds_report(&self.out, &self.cfg, &evals)?;
        obs.event(&StudyEvent::ReportWritten {
            path: &self.layout().report_md(),
        });
        Ok(())
    }
}
