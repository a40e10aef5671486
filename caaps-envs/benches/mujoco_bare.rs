//! The project's MuJoCo step against a bare `mj_step` loop of the same
//! model on the same trajectory (issue 17's "step time over a bare
//! `mj_step` loop", target within 10%).
//!
//!     MUJOCO_DYNAMIC_LINK_DIR=... cargo bench -p caaps-envs --features mujoco --bench mujoco_bare
//!
//! For every task, a trajectory is recorded first with [`MujocoEnv`]:
//! `CAAPS_BENCH_STEPS` steps (default 20 000) of random actions drawn
//! uniformly in the bounds, resetting on termination or truncation. Then two
//! loops replay it, alternated `CAAPS_BENCH_REPEATS` times (default 5):
//!
//! - **env**: `MujocoEnv::step` with the recorded actions, `reset` at the
//!   recorded episode starts (seeded as in the recording, so the states are
//!   the same);
//! - **bare**: an `MjData` of the same model (compiled from the same XML); at an episode start
//!   the recorded `qpos`/`qvel` are written and `mj_forward` runs (what a
//!   reset costs MuJoCo); every step writes `ctrl` and calls `mj_step`
//!   `frame_skip` times, and nothing else.
//!
//! Both loops therefore make MuJoCo simulate the same states, and the
//! difference is the environment's own work: the action check and float32
//! rounding, the observation, the reward, the termination test, the NaN
//! check, and, on Ant and Humanoid, the `mj_rnePostConstraint` their
//! observation's contact forces need (Gymnasium calls it on every task).
//! The bare loop checks it simulated the same trajectory: its final `qpos`
//! equals the environment's to the bit.
//!
//! Times are the CPU time of the bench thread (`/proc/thread-self/schedstat`),
//! which a shared machine disturbs much less than wall-clock time; the
//! best of the repeats is kept for each loop, and the ratio is what to read.

use std::hint::black_box;

use caaps_core::{Env, Space};
use caaps_envs::mujoco::{MujocoEnv, MujocoTask};
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel};
use rand::RngExt;

/// CPU time of the calling thread in nanoseconds.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("/proc/thread-self/schedstat is readable (Linux)")
}

fn env_usize(name: &str, default: usize) -> usize {
    match std::env::var(name) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{name}={v:?} is not a whole number")),
        Err(_) => default,
    }
}

/// One recorded episode: its start state and the actions of its steps.
struct Episode {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    actions: Vec<Vec<f64>>,
}

fn random_action(space: &Space, rng: &mut caaps_core::Rng) -> Vec<f64> {
    let Space::Box { low, high } = space else {
        unreachable!("MuJoCo tasks have box actions")
    };
    low.iter()
        .zip(high)
        .map(|(&lo, &hi)| (lo + (hi - lo) * rng.random::<f64>()) as f32 as f64)
        .collect()
}

/// Records `steps` steps of random actions, and the final `qpos`.
fn record(task: MujocoTask, steps: usize) -> (Vec<Episode>, Vec<f64>) {
    let mut env = MujocoEnv::new(task).expect("model compiles");
    let mut rng = caaps_core::rng::rng(0);
    let mut episodes = Vec::new();
    let mut k = 0u64;
    let mut left = steps;
    while left > 0 {
        env.reset(Some(k));
        k += 1;
        let mut ep = Episode {
            qpos: env.qpos().to_vec(),
            qvel: env.qvel().to_vec(),
            actions: Vec::new(),
        };
        while left > 0 {
            let a = random_action(env.action_space(), &mut rng);
            let s = env.step(&a).expect("finite step");
            let done = s.terminated || s.truncated;
            ep.actions.push(a);
            left -= 1;
            if done {
                break;
            }
        }
        episodes.push(ep);
    }
    (episodes, env.qpos().to_vec())
}

/// The environment loop; returns its CPU time and the final `qpos`.
fn run_env(task: MujocoTask, episodes: &[Episode]) -> (u64, Vec<f64>) {
    let mut env = MujocoEnv::new(task).expect("model compiles");
    let t = thread_cpu_ns();
    for (k, ep) in episodes.iter().enumerate() {
        env.reset(Some(k as u64));
        for a in &ep.actions {
            black_box(env.step(a).expect("finite step").reward);
        }
    }
    (thread_cpu_ns() - t, env.qpos().to_vec())
}

/// The bare loop (with `mj_rnePostConstraint` after every step when
/// `rne`); returns its CPU time and the final `qpos`.
fn run_bare(
    task: MujocoTask,
    episodes: &[Episode],
    model: &Arc<MjModel>,
    rne: bool,
) -> (u64, Vec<f64>) {
    let mut data = MjData::new(model.clone());
    let skip = task.frame_skip();
    let t = thread_cpu_ns();
    for ep in episodes {
        data.reset();
        data.qpos_mut().copy_from_slice(&ep.qpos);
        data.qvel_mut().copy_from_slice(&ep.qvel);
        data.forward();
        for a in &ep.actions {
            for (c, &x) in data.ctrl_mut().iter_mut().zip(a) {
                *c = x as f32 as f64;
            }
            for _ in 0..skip {
                data.step();
            }
            if rne {
                data.rne_post_constraint();
            }
        }
    }
    (thread_cpu_ns() - t, data.qpos().to_vec())
}

fn main() {
    // `cargo bench` passes `--bench`; a filter (any other argument) selects
    // tasks by id.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let steps = env_usize("CAAPS_BENCH_STEPS", 20_000);
    let repeats = env_usize("CAAPS_BENCH_REPEATS", 5).max(1);
    println!("{steps} steps per loop, best of {repeats} alternated runs, CPU time of the thread");
    println!();
    println!(
        "| env | env µs/step | bare mj_step µs/step | env / bare | bare + mj_rnePostConstraint µs/step | env / that |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for task in MujocoTask::ALL {
        if !filter.is_empty() && !filter.iter().any(|f| task.id().contains(f.as_str())) {
            continue;
        }
        let (episodes, want) = record(task, steps);
        let model = Arc::new(MjModel::from_xml_string(task.xml()).expect("model compiles"));
        // Ant's and Humanoid's observation reads the contact forces.
        let rne = matches!(task, MujocoTask::Ant | MujocoTask::Humanoid);
        let (mut best_env, mut best_bare, mut best_rne) = (u64::MAX, u64::MAX, u64::MAX);
        for _ in 0..repeats {
            let (te, qe) = run_env(task, &episodes);
            let (tb, qb) = run_bare(task, &episodes, &model, false);
            assert_eq!(
                qe,
                want,
                "{}: the env loop left the recorded trajectory",
                task.id()
            );
            assert_eq!(
                qb,
                want,
                "{}: the bare loop left the recorded trajectory",
                task.id()
            );
            best_env = best_env.min(te);
            best_bare = best_bare.min(tb);
            if rne {
                let (tr, qr) = run_bare(task, &episodes, &model, true);
                assert_eq!(qr, want, "{}: the bare loop left the trajectory", task.id());
                best_rne = best_rne.min(tr);
            }
        }
        let per = |ns: u64| ns as f64 / steps as f64 / 1e3;
        let with_rne = if rne {
            format!(
                "{:.2} | {:.3}",
                per(best_rne),
                best_env as f64 / best_rne as f64
            )
        } else {
            "(not needed) | ".to_string()
        };
        println!(
            "| {} | {:.2} | {:.2} | {:.3} | {with_rne} |",
            task.id(),
            per(best_env),
            per(best_bare),
            best_env as f64 / best_bare as f64
        );
    }
}
