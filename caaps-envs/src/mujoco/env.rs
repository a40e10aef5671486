//! [`MujocoEnv`]: one simulation of one task, on a model shared by all
//! environments of the task.

use std::sync::{Arc, Mutex, OnceLock};

use caaps_core::env::check_finite;
use caaps_core::{CoreError, Env, Result, Rng, Space, Step};
use mujoco_rs::prelude::{MjData, MjModel};
use rand::RngExt;

use super::numpy::{pairwise_sum, sum_squares_f32};
use super::task::{MujocoTask, Noise, Params};

/// Gymnasium's `max_episode_steps` for every v5 locomotion task.
pub const MAX_EPISODE_STEPS: usize = 1000;

/// Largest action dimension of the six tasks (Humanoid: 17).
const MAX_NU: usize = 32;

/// Gymnasium clips Hopper's and Walker2d's velocities in the observation.
const QVEL_OBS_CLIP: f64 = 10.0;

/// What every environment of one task shares: the compiled model and the
/// constants derived from it.
struct Shared {
    model: Arc<MjModel>,
    observation_space: Space,
    action_space: Space,
    /// `timestep * frame_skip`, as Gymnasium's `dt`.
    dt: f64,
    nq: usize,
    nv: usize,
    nu: usize,
    /// `qpos0` of the model (Gymnasium's `init_qpos`).
    init_qpos: Vec<f64>,
    /// Body masses, for Humanoid's centre of mass.
    body_mass: Vec<f64>,
    /// `model.body_mass.sum()` in NumPy's order.
    total_mass: f64,
}

/// One cell per task: each XML file is parsed and compiled once per process.
static SHARED: [OnceLock<Arc<Shared>>; 6] = [const { OnceLock::new() }; 6];

/// Serialises model compilation (MuJoCo's XML parser is not documented as
/// thread-safe); stepping needs no lock.
static COMPILE: Mutex<()> = Mutex::new(());

fn model_error(task: MujocoTask, reason: impl Into<String>) -> CoreError {
    CoreError::Model {
        path: format!("assets/mujoco/{} ({})", task.xml_file(), task.id()),
        reason: reason.into(),
    }
}

fn shared(task: MujocoTask) -> Result<Arc<Shared>> {
    let cell = &SHARED[task.index()];
    if let Some(s) = cell.get() {
        return Ok(s.clone());
    }
    let _guard = COMPILE
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(s) = cell.get() {
        return Ok(s.clone());
    }
    let built = Arc::new(build_shared(task)?);
    Ok(cell.get_or_init(|| built).clone())
}

fn build_shared(task: MujocoTask) -> Result<Shared> {
    let model =
        MjModel::from_xml_string(task.xml()).map_err(|e| model_error(task, e.to_string()))?;
    let nq = model.nq() as usize;
    let nv = model.nv() as usize;
    let nu = model.nu() as usize;
    let nbody = model.nbody() as usize;
    if nu > MAX_NU {
        return Err(model_error(
            task,
            format!("{nu} actuators, at most {MAX_NU} supported"),
        ));
    }
    let obs_dim = match task {
        MujocoTask::Hopper | MujocoTask::HalfCheetah | MujocoTask::Walker2d => nq - 1 + nv,
        MujocoTask::Ant => nq - 2 + nv + 6 * (nbody - 1),
        MujocoTask::Humanoid => {
            nq - 2 + nv + 10 * (nbody - 1) + 6 * (nbody - 1) + (nv - 6) + 6 * (nbody - 1)
        }
        MujocoTask::InvertedPendulum => nq + nv,
    };
    // Gymnasium's action space: `actuator_ctrlrange` as float32.
    let ranges = model.actuator_ctrlrange();
    let action_space = Space::Box {
        low: ranges.iter().map(|r| r[0] as f32 as f64).collect(),
        high: ranges.iter().map(|r| r[1] as f32 as f64).collect(),
    };
    let body_mass = model.body_mass().to_vec();
    let total_mass = pairwise_sum(nbody, &|b| body_mass[b]);
    Ok(Shared {
        observation_space: Space::uniform_box(obs_dim, f64::NEG_INFINITY, f64::INFINITY),
        action_space,
        dt: model.opt().timestep * task.frame_skip() as f64,
        nq,
        nv,
        nu,
        init_qpos: model.qpos0().to_vec(),
        body_mass,
        total_mass,
        model: Arc::new(model),
    })
}

/// A MuJoCo locomotion environment with Gymnasium 1.4's v5 semantics
/// (default constructor arguments; see the [module docs](super)).
///
/// The compiled model is shared (`Arc`) by every environment of the same
/// task in the process; each environment owns only its `mjData`, so making
/// one environment per thread is cheap.
pub struct MujocoEnv {
    task: MujocoTask,
    params: Params,
    shared: Arc<Shared>,
    data: MjData<Arc<MjModel>>,
    obs: Vec<f64>,
    rng: Rng,
    elapsed: usize,
}

impl std::fmt::Debug for MujocoEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoEnv")
            .field("task", &self.task)
            .field("elapsed", &self.elapsed)
            .finish_non_exhaustive()
    }
}

impl MujocoEnv {
    /// A new environment of `task`, already reset with seed 0 (like the
    /// classic-control environments of this crate), so `step` works
    /// without a first `reset`.
    ///
    /// The first call for a task compiles its model; later calls share it.
    /// Errors if MuJoCo cannot compile the model.
    pub fn new(task: MujocoTask) -> Result<Self> {
        let shared = shared(task)?;
        let data = MjData::new(shared.model.clone());
        let obs = vec![0.0; shared.observation_space.flat_dim()];
        let mut env = MujocoEnv {
            task,
            params: task.params(),
            shared,
            data,
            obs,
            rng: caaps_core::rng::rng(0),
            elapsed: 0,
        };
        env.reset(Some(0));
        Ok(env)
    }

    /// The environment for the Gymnasium id `id` (such as `"Ant-v5"`).
    pub fn from_id(id: &str) -> Result<Self> {
        let task = MujocoTask::from_id(id).ok_or_else(|| CoreError::UnknownEnv {
            id: id.to_string(),
            known: MujocoTask::ALL.map(|t| t.id()).join(", "),
        })?;
        Self::new(task)
    }

    /// The task.
    pub fn task(&self) -> MujocoTask {
        self.task
    }

    /// Simulated time of one step in seconds (`timestep * frame_skip`).
    pub fn dt(&self) -> f64 {
        self.shared.dt
    }

    /// The generalised positions (`mjData.qpos`).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// The generalised velocities (`mjData.qvel`).
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Steps since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    /// Whether Gymnasium's `mj_rnePostConstraint` after the steps is needed:
    /// it fills `cfrc_ext`, which only Ant's and Humanoid's observations and
    /// rewards read, and changes nothing in the simulated state.
    fn needs_contact_forces(&self) -> bool {
        matches!(self.task, MujocoTask::Ant | MujocoTask::Humanoid)
    }

    /// The x coordinate (and, for Ant and Humanoid, y) that the forward
    /// reward differentiates: `qpos[0]` for the planar robots, the torso's
    /// `xpos` for Ant, the centre of mass (`xipos` weighted by
    /// `body_mass`) for Humanoid.
    fn forward_position(&self) -> f64 {
        match self.task {
            MujocoTask::Hopper | MujocoTask::HalfCheetah | MujocoTask::Walker2d => {
                self.data.qpos()[0]
            }
            MujocoTask::Ant => self.data.xpos()[1][0],
            MujocoTask::Humanoid => {
                let xipos = self.data.xipos();
                let mass = &self.shared.body_mass;
                let mut num = 0.0;
                for (m, p) in mass.iter().zip(xipos) {
                    num += m * p[0];
                }
                num / self.shared.total_mass
            }
            MujocoTask::InvertedPendulum => 0.0,
        }
    }

    /// Fills `self.obs` from the simulation (Gymnasium's `_get_obs`).
    fn write_obs(&mut self) {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let obs = &mut self.obs;
        let mut k = 0;
        let mut put = |v: f64| {
            obs[k] = v;
            k += 1;
        };
        match self.task {
            MujocoTask::Hopper | MujocoTask::Walker2d => {
                qpos[1..].iter().for_each(|&v| put(v));
                qvel.iter()
                    .for_each(|&v| put(v.clamp(-QVEL_OBS_CLIP, QVEL_OBS_CLIP)));
            }
            MujocoTask::HalfCheetah => {
                qpos[1..].iter().for_each(|&v| put(v));
                qvel.iter().for_each(|&v| put(v));
            }
            MujocoTask::Ant => {
                let (lo, hi) = self.params.contact_force_range;
                qpos[2..].iter().for_each(|&v| put(v));
                qvel.iter().for_each(|&v| put(v));
                for f in &self.data.cfrc_ext()[1..] {
                    f.iter().for_each(|&v| put(v.clamp(lo, hi)));
                }
            }
            MujocoTask::Humanoid => {
                qpos[2..].iter().for_each(|&v| put(v));
                qvel.iter().for_each(|&v| put(v));
                for c in &self.data.cinert()[1..] {
                    c.iter().for_each(|&v| put(v));
                }
                for c in &self.data.cvel()[1..] {
                    c.iter().for_each(|&v| put(v));
                }
                self.data.qfrc_actuator()[6..].iter().for_each(|&v| put(v));
                for f in &self.data.cfrc_ext()[1..] {
                    f.iter().for_each(|&v| put(v));
                }
            }
            MujocoTask::InvertedPendulum => {
                qpos.iter().for_each(|&v| put(v));
                qvel.iter().for_each(|&v| put(v));
            }
        }
        debug_assert_eq!(k, self.obs.len());
    }

    /// Gymnasium's `is_healthy` (true for the tasks that have none).
    fn is_healthy(&self) -> bool {
        let p = &self.params;
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let open = |(lo, hi): (f64, f64), v: f64| lo < v && v < hi;
        match self.task {
            MujocoTask::Hopper => {
                let state_ok = qpos[2..]
                    .iter()
                    .chain(qvel)
                    .all(|&v| open(p.healthy_state_range, v));
                state_ok && open(p.healthy_z_range, qpos[1]) && open(p.healthy_angle_range, qpos[2])
            }
            MujocoTask::Walker2d => {
                open(p.healthy_z_range, qpos[1]) && open(p.healthy_angle_range, qpos[2])
            }
            MujocoTask::Ant => {
                let (lo, hi) = p.healthy_z_range;
                qpos.iter().chain(qvel).all(|v| v.is_finite()) && lo <= qpos[2] && qpos[2] <= hi
            }
            MujocoTask::Humanoid => open(p.healthy_z_range, qpos[2]),
            MujocoTask::HalfCheetah | MujocoTask::InvertedPendulum => true,
        }
    }

    /// Gymnasium's `control_cost`: `w * np.sum(np.square(action))` over the
    /// float32 action, so in `f32` (NumPy keeps the scalar float32), except
    /// for Humanoid, which sums the float64 `data.ctrl`.
    fn control_cost(&self, action32: &[f32]) -> f64 {
        let w = self.params.ctrl_cost_weight;
        match self.task {
            MujocoTask::Humanoid => {
                let ctrl = self.data.ctrl();
                w * pairwise_sum(ctrl.len(), &|i| ctrl[i] * ctrl[i])
            }
            _ => ((w as f32) * sum_squares_f32(action32)) as f64,
        }
    }

    /// Ant's and Humanoid's contact cost from `cfrc_ext` (all bodies).
    fn contact_cost(&self) -> f64 {
        let cfrc = self.data.cfrc_ext();
        let w = self.params.contact_cost_weight;
        match self.task {
            MujocoTask::Ant => {
                let (lo, hi) = self.params.contact_force_range;
                w * pairwise_sum(cfrc.len() * 6, &|i| {
                    let v = cfrc[i / 6][i % 6].clamp(lo, hi);
                    v * v
                })
            }
            MujocoTask::Humanoid => {
                let c = w * pairwise_sum(cfrc.len() * 6, &|i| {
                    let v = cfrc[i / 6][i % 6];
                    v * v
                });
                c.min(self.params.contact_cost_max)
            }
            _ => 0.0,
        }
    }

    /// Reward and termination after a step, given the forward position
    /// before it (Gymnasium's `step` / `_get_rew`, same operation order).
    fn reward_and_termination(&self, before: f64, action32: &[f32]) -> (f64, bool) {
        let p = &self.params;
        match self.task {
            MujocoTask::InvertedPendulum => {
                let terminated = !self.obs.iter().all(|v| v.is_finite()) || self.obs[1].abs() > 0.2;
                (if terminated { 0.0 } else { 1.0 }, terminated)
            }
            MujocoTask::HalfCheetah => {
                let x_velocity = (self.forward_position() - before) / self.shared.dt;
                let forward = p.forward_reward_weight * x_velocity;
                (forward - self.control_cost(action32), false)
            }
            _ => {
                let x_velocity = (self.forward_position() - before) / self.shared.dt;
                let forward = p.forward_reward_weight * x_velocity;
                let healthy = self.is_healthy();
                let rewards = forward + if healthy { p.healthy_reward } else { 0.0 };
                let ctrl = self.control_cost(action32);
                let costs = match self.task {
                    MujocoTask::Ant | MujocoTask::Humanoid => ctrl + self.contact_cost(),
                    _ => ctrl,
                };
                (rewards - costs, !healthy)
            }
        }
    }

    fn uniform(rng: &mut Rng, scale: f64) -> f64 {
        // numpy's `uniform(low, high)`: low + (high - low) * u, u in [0, 1).
        let u: f64 = rng.random();
        -scale + (scale - -scale) * u
    }

    fn standard_normal(rng: &mut Rng) -> f64 {
        // Marsaglia's polar method; one of the pair is discarded so that
        // each draw depends only on the generator's state.
        loop {
            let u = 2.0 * rng.random::<f64>() - 1.0;
            let v = 2.0 * rng.random::<f64>() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                return u * (-2.0 * s.ln() / s).sqrt();
            }
        }
    }

    /// Gymnasium's `set_state`: writes qpos and qvel, then `mj_forward`.
    fn write_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }
}

impl Env for MujocoEnv {
    fn id(&self) -> &str {
        self.task.id()
    }

    fn observation_space(&self) -> &Space {
        &self.shared.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.shared.action_space
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_EPISODE_STEPS)
    }

    /// `mj_resetData`, then `qpos0` plus uniform noise and zero velocity
    /// plus uniform or normal noise (per task, as v5), then `mj_forward`.
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        let scale = self.params.reset_noise_scale;
        let qvel_noise = self.params.qvel_noise;
        self.data.reset();
        // `init_qpos + uniform(-s, s, nq)`, then `init_qvel (= 0) + noise`.
        for (q, q0) in self.data.qpos_mut().iter_mut().zip(&self.shared.init_qpos) {
            *q = q0 + Self::uniform(&mut self.rng, scale);
        }
        for v in self.data.qvel_mut() {
            *v = match qvel_noise {
                Noise::Uniform => Self::uniform(&mut self.rng, scale),
                Noise::Normal => scale * Self::standard_normal(&mut self.rng),
            };
        }
        self.data.forward();
        self.elapsed = 0;
        self.write_obs();
        &self.obs
    }

    /// Sets `ctrl` to the action (rounded to `f32`: Gymnasium's action space
    /// is float32) and advances `frame_skip` MuJoCo steps.
    ///
    /// As in Gymnasium, the action is not clipped before it reaches MuJoCo:
    /// MuJoCo clamps `ctrl` to `ctrlrange` in the dynamics (every actuator of
    /// these models is `ctrllimited`), while the control cost is computed
    /// from the action as given.
    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.shared.action_space.check_action(action)?;
        let nu = self.shared.nu;
        let mut action32 = [0.0f32; MAX_NU];
        for (a32, &a) in action32.iter_mut().zip(action) {
            *a32 = a as f32;
        }
        let action32 = &action32[..nu];
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action32) {
            *c = a as f64;
        }
        let before = self.forward_position();
        for _ in 0..self.params.frame_skip {
            self.data.step();
        }
        if self.needs_contact_forces() {
            self.data.rne_post_constraint();
        }
        self.write_obs();
        let (reward, terminated) = self.reward_and_termination(before, action32);
        self.elapsed += 1;
        let truncated = self.elapsed >= MAX_EPISODE_STEPS;
        check_finite(self.task.id(), &self.obs, reward, self.elapsed)?;
        Ok(Step {
            obs: &self.obs,
            reward,
            terminated,
            truncated,
        })
    }

    /// `qpos` followed by `qvel`.
    fn state(&self) -> Vec<f64> {
        let mut s = Vec::with_capacity(self.shared.nq + self.shared.nv);
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s
    }

    /// Sets `qpos` (the first `nq` values) and `qvel` (the other `nv`), runs
    /// `mj_forward` and recomputes the observation, like Gymnasium's
    /// `set_state` followed by `_get_obs`. As there, the contact forces
    /// (`cfrc_ext`) in Ant's and Humanoid's observation are not recomputed by
    /// `mj_forward`: they keep the values of the last step (zero after a
    /// reset).
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        let (nq, nv) = (self.shared.nq, self.shared.nv);
        if state.len() != nq + nv {
            return Err(CoreError::Dimension {
                what: format!("{} state (qpos then qvel)", self.task.id()),
                expected: nq + nv,
                got: state.len(),
            });
        }
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: format!("{} state element {i}", self.task.id()),
            });
        }
        self.write_state(&state[..nq], &state[nq..]);
        self.write_obs();
        Ok(())
    }

    fn obs(&self) -> &[f64] {
        &self.obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn env_is_send_and_model_is_shared() {
        assert_send::<MujocoEnv>();
        let a = MujocoEnv::new(MujocoTask::Hopper).unwrap();
        let b = MujocoEnv::new(MujocoTask::Hopper).unwrap();
        assert!(Arc::ptr_eq(&a.shared.model, &b.shared.model));
    }

    #[test]
    fn dimensions_match_gymnasium() {
        let want = [
            (MujocoTask::Hopper, 11, 3, 6, 6),
            (MujocoTask::HalfCheetah, 17, 6, 9, 9),
            (MujocoTask::Humanoid, 348, 17, 24, 23),
            (MujocoTask::Walker2d, 17, 6, 9, 9),
            (MujocoTask::Ant, 105, 8, 15, 14),
            (MujocoTask::InvertedPendulum, 4, 1, 2, 2),
        ];
        for (task, obs, act, nq, nv) in want {
            let mut env = MujocoEnv::new(task).unwrap();
            assert_eq!(env.observation_space().flat_dim(), obs, "{task} obs");
            assert_eq!(env.action_space().flat_dim(), act, "{task} act");
            assert_eq!(env.reset(Some(3)).len(), obs, "{task} reset obs");
            assert_eq!(env.state().len(), nq + nv, "{task} state");
            assert_eq!(env.qpos().len(), nq, "{task} nq");
            assert_eq!(env.max_episode_steps(), Some(1000));
        }
    }

    #[test]
    fn reset_is_seeded_and_noisy() {
        let mut a = MujocoEnv::new(MujocoTask::Ant).unwrap();
        let mut b = MujocoEnv::new(MujocoTask::Ant).unwrap();
        let oa = a.reset(Some(7)).to_vec();
        assert_eq!(oa, b.reset(Some(7)));
        assert_ne!(oa, b.reset(Some(8)));
        assert_ne!(a.reset(None), &oa[..]);
        // Noise stays within the v5 scale for the uniform positions.
        let init = a.shared.init_qpos.clone();
        for (q, q0) in a.qpos().iter().zip(&init) {
            assert!((q - q0).abs() <= 0.1);
        }
    }

    #[test]
    fn state_round_trips_and_errors_are_reported() {
        let mut env = MujocoEnv::new(MujocoTask::Walker2d).unwrap();
        env.reset(Some(1));
        let s = env.state();
        env.step(&[0.5; 6]).unwrap();
        assert_ne!(env.state(), s);
        env.set_state(&s).unwrap();
        assert_eq!(env.state(), s);
        assert!(env.set_state(&s[1..]).is_err());
        assert!(env.step(&[0.0; 5]).is_err());
        assert!(env.step(&[f64::NAN; 6]).is_err());
    }

    #[test]
    fn time_limit_truncates_half_cheetah() {
        let mut env = MujocoEnv::new(MujocoTask::HalfCheetah).unwrap();
        env.reset(Some(0));
        for i in 1..=MAX_EPISODE_STEPS {
            let s = env.step(&[0.1, -0.1, 0.2, -0.2, 0.3, -0.3]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == MAX_EPISODE_STEPS, "step {i}");
        }
    }
}
