//! The memory estimate of a study, made before anything is allocated.

use super::Study;
use crate::experiment::config::{MEMORY_LIMIT, PolicyTrainerConfig, SelectorTrainerConfig};
use crate::experiment::error::{ExperimentError, Result};

impl Study {
    /// Refuses a config whose networks and buffers would take more than
    /// [`MEMORY_LIMIT`] bytes, from an estimate made before
    /// anything is allocated (parameters with their gradients and Adam
    /// moments, PPO's rollout buffer and minibatch activations, a CEM
    /// population, the timing observations); the error names the key.
    pub fn check_memory(&self) -> Result<()> {
        let env = self.registry.make(&self.cfg.env)?;
        let (od, ad) = (
            env.observation_space().flat_dim() as f64,
            env.action_space().policy_output_dim() as f64,
        );
        let params = |h: &[usize], out: f64| {
            let mut dims = vec![od];
            dims.extend(h.iter().map(|w| *w as f64));
            dims.push(out);
            dims.windows(2).map(|w| w[0] * w[1] + w[1]).sum::<f64>()
        };
        let refuse = |key: &'static str, what: String, bytes: f64| -> Result<()> {
            if bytes > MEMORY_LIMIT {
                return Err(ExperimentError::Memory {
                    key,
                    what,
                    bytes,
                    limit: MEMORY_LIMIT,
                });
            }
            Ok(())
        };
        let p = &self.cfg.policies;
        let ppo = p.trainer.as_ref().map(|PolicyTrainerConfig::Ppo(c)| c);
        for (key, shapes) in [
            ("policies.shapes", &p.shapes),
            ("policies.baselines", &p.baselines),
        ] {
            for h in shapes {
                let n = params(h, ad);
                // weights, gradient, Adam's two moments (f32), and the f64
                // flat views the trainers take.
                let mut bytes = n * (4.0 * 4.0 + 8.0 * 2.0);
                if let Some(c) = ppo {
                    let v = params(&c.value_hidden, 1.0);
                    let mb = (c.frames_per_update / c.n_minibatches.max(1)) as f64;
                    let width: f64 = h.iter().chain(&c.value_hidden).map(|w| *w as f64).sum();
                    bytes += v * 32.0
                        + c.frames_per_update as f64 * (od + 2.0 * ad + 8.0) * 8.0
                        + mb * (od + width + ad) * 4.0 * 4.0;
                }
                refuse(
                    key,
                    format!("{h:?} ({n:.0} parameters) with its training buffers"),
                    bytes,
                )?;
            }
        }
        let k = p.shapes.len().max(p.files.len()) as f64;
        let sel_hidden = self
            .cfg
            .selector
            .hidden()
            .map(<[usize]>::to_vec)
            .unwrap_or_else(|| vec![(4.0 * k) as usize]);
        let sel = params(&sel_hidden, k);
        refuse("selector.hidden", format!("{sel_hidden:?}"), sel * 32.0)?;
        if let SelectorTrainerConfig::Cem(c) = &self.cfg.trainer {
            refuse(
                "trainer.samples",
                format!("{} samples of {sel:.0} parameters", c.samples),
                c.samples as f64 * sel * 8.0 * 3.0,
            )?;
        }
        let ev = &self.cfg.evaluation;
        refuse(
            "evaluation.timing_steps",
            format!("{} observations", ev.timing_steps),
            ev.timing_steps as f64 * (od * 8.0 + 24.0),
        )?;
        refuse(
            "evaluation.test_episodes",
            format!("{} episodes' statistics per agent", ev.test_episodes),
            (ev.test_episodes + ev.validation_episodes) as f64
                * (p.shapes.len() + p.baselines.len() + self.cfg.objective.w.len()) as f64
                * (96.0 + 8.0 * k),
        )
    }
}
