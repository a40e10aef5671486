//! Stage 3: every single policy and every meta-policy on the same episodes.
//!
//! The single policies (the candidates, then the distilled baselines) and
//! the meta-policies (one per `w`, or per budget) run on the same
//! validation episodes (what choices are made on) and the same test
//! episodes (what is reported); their inference is timed
//! ([`super::timing`]), the candidates' similarity measured, and one test
//! episode of the headline meta-policy (chosen on validation) recorded.
//! All of it is `evaluation.json`, reused by a later run under the same
//! protocol.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use caaps_core::model::load_policy;
use caaps_core::{
    Agent, EvalReport, MetaPolicy, PolicySet, RolloutSpec, SelectMode, SinglePolicyAgent,
    StepRecord, evaluate_on, run_episode, write_json_atomic,
};

use super::Study;
use super::observer::{StudyEvent, StudyObserver};
use super::timing::{time_agent, timing_observations};
use crate::experiment::config::SelectorConfig;
use crate::experiment::error::{ExperimentError, Result};
use crate::experiment::similarity::{Similarity, similarity};

/// One single-policy baseline, evaluated.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineEval {
    /// Candidate name.
    pub name: String,
    /// Hidden widths.
    pub shape: Vec<usize>,
    /// FLOPs per forward pass.
    pub flops: u64,
    /// Normalised cost `p` under the configured model (0 for a baseline
    /// that is not a candidate).
    pub cost: f64,
    /// Where it comes from: `"ppo"`, `"distilled"` or `"file"`.
    pub source: String,
    /// Whether it is one of the selector's candidates (else an extra
    /// baseline, `policies.baselines`).
    pub candidate: bool,
    /// Its model file, relative to the study folder.
    pub file: PathBuf,
    /// Results on the validation episodes (what choices are made on).
    pub validation: EvalReport,
    /// Results on the test episodes (what is reported).
    pub report: EvalReport,
    /// Wall-clock inference time per step, nanoseconds (median of repeats).
    pub ns_per_step: f64,
}

/// One meta-policy, evaluated.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaapsEval {
    /// The cost weight it was trained with.
    pub w: f64,
    /// The trainer kind.
    pub trainer: String,
    /// The selector's model file, relative to the study folder (plain
    /// selectors only).
    pub selector_file: Option<PathBuf>,
    /// The selector's minimum dwell.
    pub min_dwell: usize,
    /// Results on the validation episodes.
    pub validation: EvalReport,
    /// Results on the test episodes.
    pub report: EvalReport,
    /// Wall-clock inference time per step (selector + chosen policy), ns.
    pub ns_per_step: f64,
    /// Seconds its training took (0 when it was trained in an earlier run
    /// and the time was not recorded).
    pub train_seconds: f64,
}

/// Everything the evaluation stage measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Evaluation {
    /// Environment id.
    pub env: String,
    /// The episodes everything was measured on.
    pub protocol: Protocol,
    /// Candidate names in order.
    pub candidates: Vec<String>,
    /// Cost model name.
    pub cost_model: String,
    /// Cost model values `p`.
    pub costs: Vec<f64>,
    /// Raw cost model values before normalisation.
    pub raw_costs: Vec<f64>,
    /// Cost model warnings (collapsed costs).
    pub cost_warnings: Vec<String>,
    /// Selector FLOPs per evaluation.
    pub selector_flops: u64,
    /// Every single policy: the candidates in order, then the distilled
    /// baselines.
    pub baselines: Vec<BaselineEval>,
    /// Meta-policies, one per `w`.
    pub caaps: Vec<CaapsEval>,
    /// Candidate similarity.
    pub similarity: Similarity,
    /// The first test episode of the headline meta-policy, step by step.
    pub trajectory: Trajectory,
}

/// The evaluation protocol of a study: the validation and test episodes
/// (seed ranges) and the training seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// First seed of the validation episodes.
    pub validation_seed: u64,
    /// Number of validation episodes (seeds `validation_seed..+n`).
    pub validation_episodes: usize,
    /// First seed of the test episodes.
    pub test_seed: u64,
    /// Number of test episodes.
    pub test_episodes: usize,
    /// The training seeds.
    pub training_seeds: Vec<u64>,
}

/// A recorded episode of one meta-policy.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Trajectory {
    /// The `w` of the meta-policy.
    pub w: f64,
    /// The steps.
    pub steps: Vec<StepRecord>,
}

/// One single policy of a study, as the evaluation stage sees it.
struct SinglePolicy {
    name: String,
    policy: Arc<caaps_core::Mlp>,
    /// `"ppo"`, `"distilled"` or `"file"`.
    source: &'static str,
    /// Relative to the study folder.
    file: PathBuf,
    candidate: bool,
}

/// A constructor of one meta-policy agent.
type AgentMaker = Box<dyn Fn() -> caaps_core::Result<Box<dyn Agent>> + Sync>;

impl Study {
    /// The evaluation an earlier stage 3 wrote.
    pub(super) fn load_evaluation(&self) -> Result<Evaluation> {
        let file = self.layout().evaluation();
        let text = std::fs::read_to_string(&file).map_err(|e| ExperimentError::NotEvaluated {
            path: file.clone(),
            source: e,
        })?;
        serde_json::from_str(&text).map_err(|e| ExperimentError::Parse {
            path: file,
            source: e,
        })
    }

    /// The evaluation protocol of this study (one training seed).
    fn protocol(&self) -> Protocol {
        let ev = &self.cfg.evaluation;
        Protocol {
            validation_seed: ev.validation_seed,
            validation_episodes: ev.validation_episodes,
            test_seed: ev.test_seed,
            test_episodes: ev.test_episodes,
            training_seeds: vec![self.cfg.seed],
        }
    }

    /// The `w` values (or budgets) the study trains and evaluates.
    fn points(&self) -> Vec<f64> {
        match &self.cfg.selector {
            // Rounded so that 0.1 + 0.2 prints as 0.3 in tables and names.
            SelectorConfig::Budget(b) => b
                .curve_budgets()
                .iter()
                .map(|x| (x * 1e9).round() / 1e9)
                .collect(),
            _ => self.cfg.objective.w.clone(),
        }
    }

    /// Every single policy of the study, candidates first (in order), then
    /// the distilled baselines.
    fn single_policies(&self) -> Result<Vec<SinglePolicy>> {
        let set = self.policy_set()?;
        let shapes = &self.cfg.policies.shapes;
        let distill = self.cfg.policies.distill.as_ref();
        let teacher = distill.map(|d| self.teacher_index(d)).transpose()?;
        let l = self.layout();
        let mut out = Vec::new();
        for (i, f) in self.policy_files().iter().enumerate() {
            let source = if !self.cfg.policies.files.is_empty() {
                "file"
            } else if distill.is_some_and(|d| Some(i) != teacher && d.distils(&shapes[i])) {
                "distilled"
            } else {
                "ppo"
            };
            out.push(SinglePolicy {
                name: set.name(i).to_string(),
                policy: set.get_arc(i),
                source,
                file: l.relative(f),
                candidate: true,
            });
        }
        for (h, f) in self
            .cfg
            .policies
            .baselines
            .iter()
            .zip(self.baseline_files())
        {
            let (m, _) = load_policy(&f)
                .map_err(|e| ExperimentError::from(e).on_file("loading baseline", &f))?;
            out.push(SinglePolicy {
                name: Self::baseline_name(h),
                policy: Arc::new(m),
                source: "distilled",
                file: l.relative(&f),
                candidate: false,
            });
        }
        Ok(out)
    }

    /// One constructor of meta-policy agents per evaluation point (`w`,
    /// or budget for the budget-conditioned selector).
    fn agent_makers(
        &self,
        set: &Arc<PolicySet>,
        costs: &Arc<[f64]>,
        points: &[f64],
    ) -> Result<Vec<AgentMaker>> {
        let mut out: Vec<AgentMaker> = Vec::new();
        match &self.cfg.selector {
            SelectorConfig::Mlp {
                min_dwell,
                decision_period,
                ..
            } => {
                for w in points {
                    let sel = self.selector(*w)?;
                    let (set, costs, d, k) =
                        (set.clone(), costs.clone(), *min_dwell, *decision_period);
                    out.push(Box::new(move || {
                        Ok(Box::new(
                            MetaPolicy::new(
                                sel.clone(),
                                set.clone(),
                                costs.clone(),
                                SelectMode::Argmax,
                            )
                            .with_min_dwell(d)
                            .with_decision_period(k),
                        ) as Box<dyn Agent>)
                    }));
                }
            }
            SelectorConfig::Cascade(_) => {
                for w in points {
                    let task = self.task(set.clone(), *w)?;
                    let dir = self.layout().selector_dir(*w);
                    let trained = caaps_cascade::load_cascade(&dir, &task).map_err(|e| {
                        ExperimentError::NotTrained {
                            action: "loading the cascade in",
                            path: dir.clone(),
                            source: Box::new(e.into()),
                        }
                    })?;
                    out.push(Box::new(move || trained.agent().map_err(Into::into)));
                }
            }
            SelectorConfig::Budget(_) => {
                let file = self.selector_file(0.0);
                let trained = Arc::new(caaps_cascade::load_budget(&file).map_err(|e| {
                    ExperimentError::NotTrained {
                        action: "loading",
                        path: file.clone(),
                        source: Box::new(e.into()),
                    }
                })?);
                for b in points {
                    let (set, costs, trained, b) =
                        (set.clone(), costs.clone(), trained.clone(), *b);
                    out.push(Box::new(move || {
                        Ok(Box::new(caaps_cascade::budget_agent(
                            &trained,
                            set.clone(),
                            costs.clone(),
                            b,
                        )?) as Box<dyn Agent>)
                    }));
                }
            }
        }
        Ok(out)
    }

    /// Stage 3 for one training seed.
    pub(super) fn evaluate_one(&self, obs: &mut dyn StudyObserver) -> Result<Evaluation> {
        let file = self.layout().evaluation();
        // An evaluation made under another protocol (or an older format)
        // is redone.
        if !self.force
            && file.exists()
            && let Ok(e) = self.load_evaluation()
            && e.protocol == self.protocol()
        {
            obs.event(&StudyEvent::EvaluationReused { path: &file });
            return Ok(e);
        }
        let t = Instant::now();
        let set = self.policy_set()?;
        let costs = set.costs(&self.cfg.cost)?;
        let costs_arc: Arc<[f64]> = costs.p.clone().into();
        let maker = self.registry.maker(&self.cfg.env)?;
        let ev = &self.cfg.evaluation;
        let (val_seeds, test_seeds) = (ev.validation_seeds(), ev.test_seeds());
        let spec = RolloutSpec {
            w: 0.0,
            gamma: self.cfg.objective.gamma,
            switch_penalty: 0.0,
            max_steps: None,
        };
        // The episodes go through the study's evaluator: on this machine,
        // or spread over the ranks of an MPI job, with the same numbers.
        let (ev_on, execution) = (self.evaluator.as_ref(), self.cfg.execution.core());
        let both = |make: &(dyn Fn() -> caaps_core::Result<Box<dyn Agent>> + Sync)| -> Result<(EvalReport, EvalReport)> {
            Ok((
                evaluate_on(ev_on, &maker, make, &val_seeds, &spec, &execution)?,
                evaluate_on(ev_on, &maker, make, &test_seeds, &spec, &execution)?,
            ))
        };
        let timing_obs =
            timing_observations(&maker, &set, ev.validation_seed, ev.timing_steps, &spec)?;

        let mut baselines = Vec::new();
        for (i, sp) in self.single_policies()?.into_iter().enumerate() {
            let SinglePolicy {
                name,
                policy: p,
                source,
                file: f,
                candidate,
            } = sp;
            // A baseline that is not a candidate is charged nothing: its
            // cost only matters to a selector.
            let c = costs.p.get(i).copied().unwrap_or(0.0);
            let (validation, rep) =
                both(&|| Ok(Box::new(SinglePolicyAgent::new(p.clone(), i, c)) as Box<dyn Agent>))?;
            let mut agent = SinglePolicyAgent::new(p.clone(), i, c);
            let ns = time_agent(&mut agent, &timing_obs, set.action_dim());
            let b = BaselineEval {
                name,
                shape: p.hidden().to_vec(),
                flops: p.flops(),
                cost: c,
                source: source.to_string(),
                candidate,
                file: f,
                validation,
                report: rep,
                ns_per_step: ns,
            };
            obs.event(&StudyEvent::SinglePolicyEvaluated(&b));
            baselines.push(b);
        }

        let mut caaps = Vec::new();
        let mut selector_flops = 0;
        let points = self.points();
        let makers = self.agent_makers(&set, &costs_arc, &points)?;
        let is_mlp = matches!(self.cfg.selector, SelectorConfig::Mlp { .. });
        let budget = matches!(self.cfg.selector, SelectorConfig::Budget(_));
        for (w, make) in points.iter().zip(&makers) {
            let (validation, rep) = both(make.as_ref())?;
            let mut agent = make()?;
            let ns = time_agent(agent.as_mut(), &timing_obs, set.action_dim());
            let train_seconds = self.train_seconds(*w);
            if selector_flops == 0 {
                selector_flops = self.selector_flops(*w, &rep)?;
            }
            let c = CaapsEval {
                w: *w,
                trainer: format!("{} ({})", self.cfg.trainer.kind(), self.cfg.selector.kind()),
                selector_file: is_mlp.then(|| self.layout().relative(&self.selector_file(*w))),
                min_dwell: self.cfg.selector.min_dwell(),
                validation,
                report: rep,
                ns_per_step: ns,
                train_seconds,
            };
            obs.event(&StudyEvent::MetaPolicyEvaluated { eval: &c, budget });
            caaps.push(c);
        }

        let sim = similarity(&maker, &set, &val_seeds[..val_seeds.len().min(10)], &spec)?;
        let mut e = Evaluation {
            env: self.cfg.env.clone(),
            protocol: self.protocol(),
            candidates: set.names().to_vec(),
            cost_model: self.cfg.cost.name().into(),
            costs: costs.p.clone(),
            raw_costs: costs.raw.clone(),
            cost_warnings: costs.warnings.clone(),
            selector_flops,
            baselines,
            caaps,
            similarity: sim,
            trajectory: Trajectory {
                w: 0.0,
                steps: Vec::new(),
            },
        };
        let pick = crate::experiment::report::Decisions::of(&e)
            .headline
            .unwrap_or(0);
        let mut agent = makers[pick]()?;
        let mut env = maker()?;
        run_episode(
            env.as_mut(),
            agent.as_mut(),
            test_seeds[0],
            &spec,
            Some(&mut e.trajectory.steps),
        )?;
        e.trajectory.w = points[pick];
        write_json_atomic(&file, &e)?;
        obs.event(&StudyEvent::EvaluationDone {
            seconds: t.elapsed().as_secs_f64(),
            path: &file,
        });
        Ok(e)
    }
}
