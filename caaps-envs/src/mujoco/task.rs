//! The six tasks, their model files and their Gymnasium 1.4 v5 defaults.

use std::fmt;

/// One of the MuJoCo locomotion tasks, with Gymnasium 1.4's v5 definition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MujocoTask {
    /// `Hopper-v5`: a one-legged hopper in the x-z plane.
    Hopper,
    /// `HalfCheetah-v5`: a planar two-legged runner; never terminates.
    HalfCheetah,
    /// `Humanoid-v5`: a 3D humanoid with the full 348-dimensional observation.
    Humanoid,
    /// `Walker2d-v5`: a planar biped.
    Walker2d,
    /// `Ant-v5`: a 3D quadruped, contact forces in the observation.
    Ant,
    /// `InvertedPendulum-v5`: a pole on a cart.
    InvertedPendulum,
}

/// How the reset noise of a velocity is drawn (Gymnasium's `reset_model`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Noise {
    /// `uniform(-scale, scale)`.
    Uniform,
    /// `scale * standard_normal()`.
    Normal,
}

/// The v5 constructor defaults of one task.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Params {
    /// MuJoCo steps per environment step.
    pub frame_skip: usize,
    /// `forward_reward_weight`.
    pub forward_reward_weight: f64,
    /// `ctrl_cost_weight`.
    pub ctrl_cost_weight: f64,
    /// `contact_cost_weight` (Ant, Humanoid; zero otherwise).
    pub contact_cost_weight: f64,
    /// `healthy_reward`.
    pub healthy_reward: f64,
    /// `healthy_z_range` (for Hopper `qpos[1]`, Ant and Humanoid `qpos[2]`).
    pub healthy_z_range: (f64, f64),
    /// `healthy_angle_range` of `qpos[2]` (Hopper, Walker2d).
    pub healthy_angle_range: (f64, f64),
    /// `healthy_state_range` of `state_vector()[2:]` (Hopper).
    pub healthy_state_range: (f64, f64),
    /// `contact_force_range`: the clip of `cfrc_ext` (Ant).
    pub contact_force_range: (f64, f64),
    /// Upper end of `contact_cost_range` (Humanoid).
    pub contact_cost_max: f64,
    /// `reset_noise_scale`.
    pub reset_noise_scale: f64,
    /// Distribution of the velocity noise (positions are always uniform).
    pub qvel_noise: Noise,
}

const BASE: Params = Params {
    frame_skip: 1,
    forward_reward_weight: 1.0,
    ctrl_cost_weight: 0.0,
    contact_cost_weight: 0.0,
    healthy_reward: 0.0,
    healthy_z_range: (f64::NEG_INFINITY, f64::INFINITY),
    healthy_angle_range: (f64::NEG_INFINITY, f64::INFINITY),
    healthy_state_range: (f64::NEG_INFINITY, f64::INFINITY),
    contact_force_range: (f64::NEG_INFINITY, f64::INFINITY),
    contact_cost_max: f64::INFINITY,
    reset_noise_scale: 0.0,
    qvel_noise: Noise::Uniform,
};

impl MujocoTask {
    /// Every task, in registration order.
    pub const ALL: [MujocoTask; 6] = [
        MujocoTask::Hopper,
        MujocoTask::HalfCheetah,
        MujocoTask::Humanoid,
        MujocoTask::Walker2d,
        MujocoTask::Ant,
        MujocoTask::InvertedPendulum,
    ];

    /// The Gymnasium id, such as `"Hopper-v5"`.
    pub fn id(self) -> &'static str {
        match self {
            MujocoTask::Hopper => "Hopper-v5",
            MujocoTask::HalfCheetah => "HalfCheetah-v5",
            MujocoTask::Humanoid => "Humanoid-v5",
            MujocoTask::Walker2d => "Walker2d-v5",
            MujocoTask::Ant => "Ant-v5",
            MujocoTask::InvertedPendulum => "InvertedPendulum-v5",
        }
    }

    /// The task with Gymnasium id `id`.
    pub fn from_id(id: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.id() == id)
    }

    /// One-line description (for the registry).
    pub fn description(self) -> &'static str {
        match self {
            MujocoTask::Hopper => "MuJoCo one-legged hopper, run forward (Gymnasium v5)",
            MujocoTask::HalfCheetah => "MuJoCo planar cheetah, run forward (Gymnasium v5)",
            MujocoTask::Humanoid => "MuJoCo humanoid, walk forward, 348-dim obs (Gymnasium v5)",
            MujocoTask::Walker2d => "MuJoCo planar biped, walk forward (Gymnasium v5)",
            MujocoTask::Ant => {
                "MuJoCo quadruped, walk forward, contact forces in obs (Gymnasium v5)"
            }
            MujocoTask::InvertedPendulum => "MuJoCo cart-pole, keep the pole up (Gymnasium v5)",
        }
    }

    /// The file name of the model under `assets/mujoco/` (Gymnasium's
    /// default `xml_file` of the v5 class).
    pub fn xml_file(self) -> &'static str {
        match self {
            MujocoTask::Hopper => "hopper.xml",
            MujocoTask::HalfCheetah => "half_cheetah.xml",
            MujocoTask::Humanoid => "humanoid.xml",
            MujocoTask::Walker2d => "walker2d_v5.xml",
            MujocoTask::Ant => "ant.xml",
            MujocoTask::InvertedPendulum => "inverted_pendulum.xml",
        }
    }

    /// The model file's text, built into the library.
    pub fn xml(self) -> &'static str {
        match self {
            MujocoTask::Hopper => include_str!("../../assets/mujoco/hopper.xml"),
            MujocoTask::HalfCheetah => include_str!("../../assets/mujoco/half_cheetah.xml"),
            MujocoTask::Humanoid => include_str!("../../assets/mujoco/humanoid.xml"),
            MujocoTask::Walker2d => include_str!("../../assets/mujoco/walker2d_v5.xml"),
            MujocoTask::Ant => include_str!("../../assets/mujoco/ant.xml"),
            MujocoTask::InvertedPendulum => {
                include_str!("../../assets/mujoco/inverted_pendulum.xml")
            }
        }
    }

    /// MuJoCo steps per environment step (Gymnasium's `frame_skip`).
    pub fn frame_skip(self) -> usize {
        self.params().frame_skip
    }

    /// Position of the task in [`MujocoTask::ALL`].
    pub(crate) fn index(self) -> usize {
        self as usize
    }

    /// The v5 defaults.
    pub(crate) fn params(self) -> Params {
        match self {
            MujocoTask::Hopper => Params {
                frame_skip: 4,
                ctrl_cost_weight: 1e-3,
                healthy_reward: 1.0,
                healthy_z_range: (0.7, f64::INFINITY),
                healthy_angle_range: (-0.2, 0.2),
                healthy_state_range: (-100.0, 100.0),
                reset_noise_scale: 5e-3,
                ..BASE
            },
            MujocoTask::HalfCheetah => Params {
                frame_skip: 5,
                ctrl_cost_weight: 0.1,
                reset_noise_scale: 0.1,
                qvel_noise: Noise::Normal,
                ..BASE
            },
            MujocoTask::Humanoid => Params {
                frame_skip: 5,
                forward_reward_weight: 1.25,
                ctrl_cost_weight: 0.1,
                contact_cost_weight: 5e-7,
                contact_cost_max: 10.0,
                healthy_reward: 5.0,
                healthy_z_range: (1.0, 2.0),
                reset_noise_scale: 1e-2,
                ..BASE
            },
            MujocoTask::Walker2d => Params {
                frame_skip: 4,
                ctrl_cost_weight: 1e-3,
                healthy_reward: 1.0,
                healthy_z_range: (0.8, 2.0),
                healthy_angle_range: (-1.0, 1.0),
                reset_noise_scale: 5e-3,
                ..BASE
            },
            MujocoTask::Ant => Params {
                frame_skip: 5,
                ctrl_cost_weight: 0.5,
                contact_cost_weight: 5e-4,
                healthy_reward: 1.0,
                healthy_z_range: (0.2, 1.0),
                contact_force_range: (-1.0, 1.0),
                reset_noise_scale: 0.1,
                qvel_noise: Noise::Normal,
                ..BASE
            },
            MujocoTask::InvertedPendulum => Params {
                frame_skip: 2,
                reset_noise_scale: 1e-2,
                ..BASE
            },
        }
    }
}

impl fmt::Display for MujocoTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}
