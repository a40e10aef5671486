//! OBKS: kinematic settling as bounded least squares, solved by a
//! Levenberg-Marquardt [`Solver`] that keeps every iterate inside the box.
//!
//! # Problem
//!
//! For a query `(x, y, yaw)` the unknowns are
//! `u = (z, roll, pitch, delta, bogie_l, bogie_r)` and the residual of wheel
//! `i` is
//!
//! ```text
//! r_i(u) = (wheel_centre_z_i(u) - R_wheel) - h_c(wheel_centre_x_i(u), wheel_centre_y_i(u))
//! ```
//!
//! with `h_c` the contact map (raw terrain max-dilated over the wheel's
//! contact patch, bilinearly interpolated). The solver minimises
//! `1/2 ||r(u)||^2` subject to `lo <= u <= hi`.
//!
//! # Iteration
//!
//! With `J` the Jacobian at `u` and `g = J'r`, each iteration proposes a step
//! `dx` by one of two [`StepStrategy`]s:
//!
//! - **projected**: variables at a bound whose `-g` points out of the box are
//!   frozen; the free block of `(J'J + lambda I) dx = -g` is solved, the
//!   trial `clamp(u + alpha dx)` is halved in `alpha` until the cost drops;
//! - **box QP**: `min 1/2 dx'(J'J + lambda I)dx + g'dx` subject to
//!   `lo - u <= dx <= hi - u`, solved exactly by clarabel.
//!
//! A step is accepted only when it lowers the cost, so the cost never rises;
//! otherwise `lambda` grows. The solver stops when `max |r_i| < tolerance`
//! (converged), when the projected gradient vanishes or `lambda` exceeds its
//! cap (stalled: a wheel cannot reach the ground, so the pose is unsafe), or
//! at the iteration cap. The loop itself is argmin's [`Executor`].

// Index loops are the clearest form of these small dense kernels.
#![allow(clippy::needless_range_loop)]

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{
    Error as ArgminError, Executor, Jacobian, KV, Operator, Problem, Solver, State,
    TerminationReason, TerminationStatus,
};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::config::{
    JacobianMode, LinearSolver, ObksConfig, RoverConfig, SafetyLimits, StepStrategy,
};
use crate::error::{ObksError, Result};
use crate::rover::{
    PlanarPose, Rover, SafetyQuantities, U_BOGIE_L, U_BOGIE_R, U_DELTA, U_PITCH, U_ROLL, U_Z,
    UnsafeReason, Verdict, tilt,
};
use crate::terrain::Terrain;

/// A 6-vector.
pub type Vec6 = [f64; 6];
/// A 6x6 matrix, row-major.
pub type Mat6 = [[f64; 6]; 6];

/// The settling problem of one pose query.
#[derive(Clone, Copy, Debug)]
pub struct SettleProblem<'a> {
    rover: &'a Rover,
    terrain: &'a Terrain,
    pose: PlanarPose,
    jacobian: JacobianMode,
    fd_step: f64,
}

impl<'a> SettleProblem<'a> {
    /// The problem for `pose` on `terrain`.
    pub fn new(rover: &'a Rover, terrain: &'a Terrain, pose: PlanarPose, cfg: &ObksConfig) -> Self {
        Self {
            rover,
            terrain,
            pose,
            jacobian: cfg.jacobian,
            fd_step: cfg.fd_step,
        }
    }

    /// The query.
    pub fn pose(&self) -> PlanarPose {
        self.pose
    }

    /// The six residuals `r(u)`.
    #[inline]
    pub fn residuals(&self, u: &Vec6) -> Result<Vec6> {
        let w = self.rover.wheel_centres(&self.pose, u);
        let rw = self.rover.wheel_radius();
        let mut r = [0.0; 6];
        for i in 0..6 {
            r[i] = w[i][2] - rw - self.terrain.contact().interpolate(w[i][0], w[i][1])?;
        }
        Ok(r)
    }

    /// Residuals and Jacobian `dr/du` (row `i` = wheel `i`).
    #[inline]
    pub fn residuals_jacobian(&self, u: &Vec6) -> Result<(Vec6, Mat6)> {
        match self.jacobian {
            JacobianMode::Analytic => {
                let (w, dw) = self.rover.wheel_centres_jacobian(&self.pose, u);
                let rw = self.rover.wheel_radius();
                let mut r = [0.0; 6];
                let mut j = [[0.0; 6]; 6];
                for i in 0..6 {
                    let (h, hx, hy) = self.terrain.contact().interpolate_grad(w[i][0], w[i][1])?;
                    r[i] = w[i][2] - rw - h;
                    for k in 0..6 {
                        j[i][k] = dw[i][2][k] - hx * dw[i][0][k] - hy * dw[i][1][k];
                    }
                }
                Ok((r, j))
            }
            JacobianMode::ForwardDifference => {
                let r = self.residuals(u)?;
                let mut j = [[0.0; 6]; 6];
                for k in 0..6 {
                    let mut up = *u;
                    up[k] += self.fd_step;
                    let rp = self.residuals(&up)?;
                    for i in 0..6 {
                        j[i][k] = (rp[i] - r[i]) / self.fd_step;
                    }
                }
                Ok((r, j))
            }
        }
    }
}

impl Operator for SettleProblem<'_> {
    type Param = Vec6;
    type Output = Vec6;
    fn apply(&self, u: &Vec6) -> std::result::Result<Vec6, ArgminError> {
        Ok(self.residuals(u)?)
    }
}

impl Jacobian for SettleProblem<'_> {
    type Param = Vec6;
    type Jacobian = Mat<f64>;
    fn jacobian(&self, u: &Vec6) -> std::result::Result<Mat<f64>, ArgminError> {
        let (_, j) = self.residuals_jacobian(u)?;
        Ok(Mat::from_fn(6, 6, |a, b| j[a][b]))
    }
}

/// The solver state: current iterate, its residuals and Jacobian, damping.
#[derive(Clone, Debug)]
pub struct ObksState {
    /// Current unknowns.
    pub u: Vec6,
    /// Residuals at `u`.
    pub r: Vec6,
    /// Jacobian at `u`.
    pub jac: Mat6,
    /// `1/2 ||r||^2` at `u`.
    pub cost: f64,
    /// Cost before the last iteration.
    pub prev_cost: f64,
    /// Levenberg-Marquardt damping.
    pub lambda: f64,
    /// Variables at a bound (after the last iteration).
    pub active: [bool; 6],
    /// Whether the last iteration accepted its step.
    pub accepted: bool,
    /// Infinity norm of the projected gradient `u - clamp(u - g)`.
    pub projected_gradient: f64,
    iter: u64,
    max_iters: u64,
    last_best_iter: u64,
    best_cost: f64,
    best_u: Vec6,
    status: TerminationStatus,
    counts: HashMap<String, u64>,
    evaluations: u64,
    time: Option<std::time::Duration>,
}

impl ObksState {
    /// Set the starting point.
    #[must_use]
    pub fn param(mut self, u: Vec6) -> Self {
        self.u = u;
        self
    }
    /// Set the iteration cap.
    #[must_use]
    pub fn max_iters(mut self, n: u64) -> Self {
        self.max_iters = n;
        self
    }
    /// Set the initial damping.
    #[must_use]
    pub fn lambda(mut self, l: f64) -> Self {
        self.lambda = l;
        self
    }
    /// Largest |r_i|.
    pub fn max_residual(&self) -> f64 {
        self.r.iter().fold(0.0, |a, &b| a.max(b.abs()))
    }
    /// Residual evaluations so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }
}

impl State for ObksState {
    type Param = Vec6;
    type Float = f64;

    fn new() -> Self {
        Self {
            u: [0.0; 6],
            r: [0.0; 6],
            jac: [[0.0; 6]; 6],
            cost: f64::INFINITY,
            prev_cost: f64::INFINITY,
            lambda: 1e-6,
            active: [false; 6],
            accepted: false,
            projected_gradient: f64::INFINITY,
            iter: 0,
            max_iters: u64::MAX,
            last_best_iter: 0,
            best_cost: f64::INFINITY,
            best_u: [0.0; 6],
            status: TerminationStatus::NotTerminated,
            counts: HashMap::new(),
            evaluations: 0,
            time: None,
        }
    }

    fn update(&mut self) {
        // The cost never rises, so the current iterate is the best one.
        if self.cost < self.best_cost {
            self.best_cost = self.cost;
            self.best_u = self.u;
            self.last_best_iter = self.iter;
        }
    }

    fn get_param(&self) -> Option<&Vec6> {
        Some(&self.u)
    }
    fn get_best_param(&self) -> Option<&Vec6> {
        Some(&self.best_u)
    }
    fn get_max_iters(&self) -> u64 {
        self.max_iters
    }
    fn increment_iter(&mut self) {
        self.iter += 1;
    }
    fn get_iter(&self) -> u64 {
        self.iter
    }
    fn get_cost(&self) -> f64 {
        self.cost
    }
    fn get_best_cost(&self) -> f64 {
        self.best_cost
    }
    fn get_target_cost(&self) -> f64 {
        f64::NEG_INFINITY
    }
    fn func_counts<O>(&mut self, problem: &Problem<O>) {
        // Summed rather than copied key by key: this runs every iteration
        // and a per-key String copy would cost more than the iteration.
        self.evaluations = problem.counts.values().sum();
    }
    fn get_func_counts(&self) -> &HashMap<String, u64> {
        &self.counts
    }
    fn time(&mut self, time: Option<std::time::Duration>) -> &mut Self {
        self.time = time;
        self
    }
    fn get_time(&self) -> Option<std::time::Duration> {
        self.time
    }
    fn get_last_best_iter(&self) -> u64 {
        self.last_best_iter
    }
    fn is_best(&self) -> bool {
        self.last_best_iter == self.iter
    }
    fn terminate_with(mut self, reason: TerminationReason) -> Self {
        self.status = TerminationStatus::Terminated(reason);
        self
    }
    fn get_termination_status(&self) -> &TerminationStatus {
        &self.status
    }
    fn get_termination_reason(&self) -> Option<&TerminationReason> {
        match &self.status {
            TerminationStatus::Terminated(r) => Some(r),
            TerminationStatus::NotTerminated => None,
        }
    }
}

/// Bounded Levenberg-Marquardt for [`SettleProblem`].
#[derive(Clone, Debug)]
pub struct ObksSolver {
    lo: Vec6,
    hi: Vec6,
    step: StepStrategy,
    linear: LinearSolver,
    tolerance: f64,
    lambda_up: f64,
    lambda_down: f64,
    lambda_max: f64,
    max_backtracks: u32,
}

impl ObksSolver {
    /// A solver with box `[lo, hi]`.
    pub fn new(cfg: &ObksConfig, lo: Vec6, hi: Vec6) -> Self {
        Self {
            lo,
            hi,
            step: cfg.step,
            linear: cfg.linear_solver,
            tolerance: cfg.tolerance,
            lambda_up: cfg.lambda_up,
            lambda_down: cfg.lambda_down,
            lambda_max: cfg.lambda_max,
            max_backtracks: cfg.max_backtracks,
        }
    }

    /// The box `(lo, hi)`.
    pub fn bounds(&self) -> (Vec6, Vec6) {
        (self.lo, self.hi)
    }

    /// The box for a start `u0`: angles from the config, body height
    /// `u0.z +- z_range`.
    pub fn box_around(cfg: &ObksConfig, u0: &Vec6) -> (Vec6, Vec6) {
        let b = &cfg.bounds;
        let hi = [
            u0[U_Z] + b.z_range,
            b.roll_deg.to_radians(),
            b.pitch_deg.to_radians(),
            b.delta_deg.to_radians(),
            b.bogie_deg.to_radians(),
            b.bogie_deg.to_radians(),
        ];
        let mut lo = hi.map(|v| -v);
        lo[U_Z] = u0[U_Z] - b.z_range;
        (lo, hi)
    }

    fn clamp(&self, u: &Vec6) -> Vec6 {
        std::array::from_fn(|i| u[i].clamp(self.lo[i], self.hi[i]))
    }

    fn eval(
        problem: &mut Problem<SettleProblem<'_>>,
        u: &Vec6,
    ) -> std::result::Result<(Vec6, Mat6), ObksError> {
        // The closure cannot fail at the argmin level: the typed error is
        // passed through so a failed trial stays distinguishable.
        match problem.problem("jacobian_count", |p| Ok(p.residuals_jacobian(u))) {
            Ok(r) => r,
            Err(e) => Err(ObksError::Solver(e.to_string())),
        }
    }

    fn normal_equations(jac: &Mat6, r: &Vec6) -> (Mat6, Vec6) {
        let mut a = [[0.0; 6]; 6];
        let mut g = [0.0; 6];
        for i in 0..6 {
            for k in 0..6 {
                g[k] += jac[i][k] * r[i];
            }
        }
        for k in 0..6 {
            for l in k..6 {
                let mut s = 0.0;
                for i in 0..6 {
                    s += jac[i][k] * jac[i][l];
                }
                a[k][l] = s;
                a[l][k] = s;
            }
        }
        (a, g)
    }

    fn projected_gradient(&self, u: &Vec6, g: &Vec6) -> f64 {
        (0..6).fold(0.0, |m, i| {
            let p = (u[i] - g[i]).clamp(self.lo[i], self.hi[i]);
            m.max((p - u[i]).abs())
        })
    }

    /// Step of the projection strategy (free block of the damped normal
    /// equations).
    fn projected_step(&self, u: &Vec6, a: &Mat6, g: &Vec6, lambda: f64) -> Option<Vec6> {
        let eps = 1e-12;
        let mut m = *a;
        let mut rhs = [0.0; 6];
        for i in 0..6 {
            let frozen = (u[i] <= self.lo[i] + eps && g[i] > 0.0)
                || (u[i] >= self.hi[i] - eps && g[i] < 0.0);
            if frozen {
                for k in 0..6 {
                    m[i][k] = 0.0;
                    m[k][i] = 0.0;
                }
                m[i][i] = 1.0;
            } else {
                m[i][i] += lambda;
                rhs[i] = -g[i];
            }
        }
        solve_spd(self.linear, &m, &rhs)
    }

    /// Step of the exact box-QP strategy.
    fn qp_step(&self, u: &Vec6, a: &Mat6, g: &Vec6, lambda: f64) -> Option<Vec6> {
        box_qp(
            a,
            g,
            lambda,
            &std::array::from_fn(|i| self.lo[i] - u[i]),
            &std::array::from_fn(|i| self.hi[i] - u[i]),
        )
    }
}

/// Solve the symmetric positive definite 6x6 system `m x = b` with the chosen
/// backend; `None` if it is not positive definite.
pub fn solve_spd(backend: LinearSolver, m: &Mat6, b: &Vec6) -> Option<Vec6> {
    match backend {
        LinearSolver::Fixed6 => chol6(m, b),
        LinearSolver::Faer => {
            let a = Mat::from_fn(6, 6, |i, j| m[i][j]);
            let llt = a.llt(faer::Side::Lower).ok()?;
            let rhs = faer::Col::from_fn(6, |i| b[i]);
            use faer::linalg::solvers::Solve;
            let x = llt.solve(&rhs);
            Some(std::array::from_fn(|i| x[i]))
        }
        LinearSolver::Nalgebra => {
            let a = nalgebra::Matrix6::from_fn(|i, j| m[i][j]);
            let c = a.cholesky()?;
            let x = c.solve(&nalgebra::Vector6::from_column_slice(b));
            Some(std::array::from_fn(|i| x[i]))
        }
    }
}

/// Hand-written 6x6 Cholesky solve on the stack.
#[inline]
fn chol6(a: &Mat6, b: &Vec6) -> Option<Vec6> {
    let mut l = [[0.0; 6]; 6];
    for j in 0..6 {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in j + 1..6 {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            l[i][j] = s / ljj;
        }
    }
    let mut y = [0.0; 6];
    for i in 0..6 {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [0.0; 6];
    for i in (0..6).rev() {
        let mut s = y[i];
        for k in i + 1..6 {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    Some(x)
}

/// `min 1/2 dx'(a + lambda I)dx + g'dx` subject to `lo <= dx <= hi`, by
/// clarabel (`None` if it does not report a solution).
pub fn box_qp(a: &Mat6, g: &Vec6, lambda: f64, lo: &Vec6, hi: &Vec6) -> Option<Vec6> {
    // Upper triangle of P in CSC.
    let mut colptr = Vec::with_capacity(7);
    let mut rowval = Vec::with_capacity(21);
    let mut nzval = Vec::with_capacity(21);
    colptr.push(0);
    for j in 0..6 {
        for (i, row) in a.iter().enumerate().take(j + 1) {
            rowval.push(i);
            nzval.push(if i == j { row[j] + lambda } else { row[j] });
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(6, 6, colptr, rowval, nzval);
    // [I; -I] dx + s = [hi; -lo], s >= 0.
    let mut colptr = Vec::with_capacity(7);
    let mut rowval = Vec::with_capacity(12);
    let mut nzval = Vec::with_capacity(12);
    colptr.push(0);
    for j in 0..6 {
        rowval.push(j);
        nzval.push(1.0);
        rowval.push(6 + j);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let amat = CscMatrix::new(12, 6, colptr, rowval, nzval);
    let mut b = Vec::with_capacity(12);
    b.extend_from_slice(hi);
    b.extend(lo.iter().map(|v| -v));
    let cones = [SupportedConeT::NonnegativeConeT(12)];
    let settings = DefaultSettings {
        verbose: false,
        presolve_enable: false,
        equilibrate_enable: false,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, g, &amat, &b, &cones, settings).ok()?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Some(std::array::from_fn(|i| {
            solver.solution.x[i].clamp(lo[i], hi[i])
        })),
        _ => None,
    }
}

impl<'a> Solver<SettleProblem<'a>, ObksState> for ObksSolver {
    fn name(&self) -> &str {
        match self.step {
            StepStrategy::Projected => "obks-lm-projected",
            StepStrategy::BoxQp => "obks-lm-boxqp",
        }
    }

    fn init(
        &mut self,
        problem: &mut Problem<SettleProblem<'a>>,
        mut state: ObksState,
    ) -> std::result::Result<(ObksState, Option<KV>), ArgminError> {
        state.u = self.clamp(&state.u);
        let (r, jac) = Self::eval(problem, &state.u)?;
        state.r = r;
        state.jac = jac;
        state.cost = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
        state.prev_cost = state.cost;
        Ok((state, None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<SettleProblem<'a>>,
        mut state: ObksState,
    ) -> std::result::Result<(ObksState, Option<KV>), ArgminError> {
        let (a, g) = Self::normal_equations(&state.jac, &state.r);
        state.prev_cost = state.cost;
        state.accepted = false;
        state.projected_gradient = self.projected_gradient(&state.u, &g);
        let dx = match self.step {
            StepStrategy::Projected => self.projected_step(&state.u, &a, &g, state.lambda),
            StepStrategy::BoxQp => self.qp_step(&state.u, &a, &g, state.lambda),
        };
        if let Some(dx) = dx {
            let mut alpha = 1.0;
            for _ in 0..=self.max_backtracks {
                let trial = self.clamp(&std::array::from_fn(|i| state.u[i] + alpha * dx[i]));
                // A trial whose wheels leave the map is a failed trial, not
                // an error: the start was on the map.
                if let Ok((r, jac)) = Self::eval(problem, &trial) {
                    let cost = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
                    if cost < state.cost {
                        state.u = trial;
                        state.r = r;
                        state.jac = jac;
                        state.cost = cost;
                        state.accepted = true;
                        break;
                    }
                }
                alpha *= 0.5;
            }
        }
        if state.accepted {
            state.lambda = (state.lambda * self.lambda_down).max(1e-12);
        } else {
            state.lambda = (state.lambda * self.lambda_up).max(1e-9);
        }
        let eps = 1e-9;
        state.active = std::array::from_fn(|i| {
            state.u[i] <= self.lo[i] + eps || state.u[i] >= self.hi[i] - eps
        });
        Ok((state, None))
    }

    fn terminate(&mut self, state: &ObksState) -> TerminationStatus {
        if state.max_residual() < self.tolerance {
            return TerminationStatus::Terminated(TerminationReason::SolverConverged);
        }
        if state.lambda > self.lambda_max || state.projected_gradient < 1e-13 {
            return TerminationStatus::Terminated(TerminationReason::SolverExit("stalled".into()));
        }
        TerminationStatus::NotTerminated
    }
}

/// One recorded iteration (for tests and diagnostics).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration number.
    pub iter: u64,
    /// Cost after the iteration.
    pub cost: f64,
    /// Unknowns after the iteration.
    pub u: Vec6,
}

/// An argmin observer that records every iterate.
#[derive(Clone, Debug, Default)]
pub struct HistoryObserver {
    /// The recorded iterations (shared so the caller keeps a handle).
    pub records: Arc<Mutex<Vec<IterationRecord>>>,
}

impl Observe<ObksState> for HistoryObserver {
    fn observe_init(
        &mut self,
        _name: &str,
        state: &ObksState,
        _kv: &KV,
    ) -> std::result::Result<(), ArgminError> {
        self.push(state);
        Ok(())
    }
    fn observe_iter(
        &mut self,
        state: &ObksState,
        _kv: &KV,
    ) -> std::result::Result<(), ArgminError> {
        self.push(state);
        Ok(())
    }
}

impl HistoryObserver {
    fn push(&self, state: &ObksState) {
        if let Ok(mut r) = self.records.lock() {
            r.push(IterationRecord {
                iter: state.get_iter(),
                cost: state.cost,
                u: state.u,
            });
        }
    }
}

/// The result of settling one pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settled {
    /// Settled unknowns.
    pub u: Vec6,
    /// Residuals there.
    pub residuals: Vec6,
    /// Iterations used.
    pub iterations: u64,
    /// `max |r_i| < tolerance`.
    pub converged: bool,
    /// Variables at a bound.
    pub active: [bool; 6],
    /// The box used, low side.
    pub lo: Vec6,
    /// The box used, high side.
    pub hi: Vec6,
}

impl Settled {
    /// Largest |r_i|.
    pub fn max_residual(&self) -> f64 {
        self.residuals.iter().fold(0.0, |a, &b| a.max(b.abs()))
    }
}

/// An OBKS answer: the settled pose, its safety quantities and the verdict.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObksReport {
    /// The settled pose.
    pub settled: Settled,
    /// Safety quantities (when the settle converged).
    pub quantities: Option<SafetyQuantities>,
    /// The verdict.
    pub verdict: Verdict,
}

impl ObksReport {
    /// The solver stopped short of a settled state without any joint at a
    /// bound (a stall at a least-squares minimum whose largest residual is
    /// above the tolerance): the pose is called unsafe as unsupported, but
    /// no settled state says so. ACE's soundness is counted against settled
    /// verdicts; these poses are counted apart.
    pub fn unsettled(&self) -> bool {
        !self.settled.converged && !self.settled.active.iter().any(|&a| a)
    }
}

/// The OBKS checker: settle, then apply the safety criteria.
#[derive(Clone, Debug)]
pub struct Obks {
    rover: Rover,
    cfg: ObksConfig,
    limits: SafetyLimits,
}

impl Obks {
    /// Build from a rover config (validated here).
    pub fn new(cfg: &RoverConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            rover: Rover::new(cfg.geometry.clone())?,
            cfg: cfg.obks.clone(),
            limits: cfg.safety.clone(),
        })
    }

    /// The rover.
    pub fn rover(&self) -> &Rover {
        &self.rover
    }

    /// The solver config.
    pub fn config(&self) -> &ObksConfig {
        &self.cfg
    }

    /// Typed errors for a bad pose or a map that cannot hold the rover.
    pub fn check_query(&self, terrain: &Terrain, pose: &PlanarPose) -> Result<()> {
        pose.check_finite()?;
        let needed = 2.0 * (self.rover.reach() + terrain.patch_radius());
        let (w, h) = (terrain.raw().width(), terrain.raw().height());
        if w < needed || h < needed {
            return Err(ObksError::MapTooSmall {
                width: w,
                height: h,
                needed,
            });
        }
        Ok(())
    }

    /// Settle `pose`, starting from `start` (a warm start) or the plane fit.
    pub fn settle(
        &self,
        terrain: &Terrain,
        pose: &PlanarPose,
        start: Option<Vec6>,
    ) -> Result<Settled> {
        self.settle_observed(terrain, pose, start, None)
    }

    /// [`Obks::settle`] with an optional observer recording every iterate.
    pub fn settle_observed(
        &self,
        terrain: &Terrain,
        pose: &PlanarPose,
        start: Option<Vec6>,
        observer: Option<HistoryObserver>,
    ) -> Result<Settled> {
        self.check_query(terrain, pose)?;
        let guess = self.rover.plane_fit_guess(terrain, pose)?;
        let u0 = match start {
            Some(mut s) => {
                // Keep the warm attitude and suspension; a z far from the
                // local plane would only cost iterations.
                if (s[U_Z] - guess[U_Z]).abs() > 0.5 {
                    s[U_Z] = guess[U_Z];
                }
                s
            }
            None => guess,
        };
        let (lo, hi) = ObksSolver::box_around(&self.cfg, &guess);
        let problem = SettleProblem::new(&self.rover, terrain, *pose, &self.cfg);
        let solver = ObksSolver::new(&self.cfg, lo, hi);
        let max_iters = self.cfg.max_iters;
        let lambda = self.cfg.lambda_init;
        let mut exec = Executor::new(problem, solver)
            .configure(|s| s.param(u0).max_iters(max_iters).lambda(lambda));
        if let Some(o) = observer {
            exec = exec.add_observer(o, ObserverMode::Always);
        }
        let res = exec.run().map_err(|e| match e.downcast::<ObksError>() {
            Ok(o) => o,
            Err(e) => ObksError::Solver(e.to_string()),
        })?;
        let st = res.state;
        Ok(Settled {
            u: st.u,
            residuals: st.r,
            iterations: st.get_iter(),
            converged: st.max_residual() < self.cfg.tolerance,
            active: std::array::from_fn(|i| st.u[i] <= lo[i] + 1e-9 || st.u[i] >= hi[i] - 1e-9),
            lo,
            hi,
        })
    }

    /// Safety quantities of a settled pose.
    pub fn quantities(
        &self,
        terrain: &Terrain,
        pose: &PlanarPose,
        u: &Vec6,
    ) -> Result<SafetyQuantities> {
        let centres = self.rover.wheel_centres(pose, u);
        Ok(SafetyQuantities {
            tilt: tilt(u[U_ROLL], u[U_PITCH]),
            delta: u[U_DELTA].abs(),
            bogie: u[U_BOGIE_L].abs().max(u[U_BOGIE_R].abs()),
            clearance: self.rover.belly_clearance(terrain, &self.limits, pose, u)?,
            wheel_drop: self.rover.wheel_drop(terrain, &centres)?,
        })
    }

    /// Settle and judge. An unconverged settle is unsafe (a wheel is
    /// unsupported).
    pub fn check(
        &self,
        terrain: &Terrain,
        pose: &PlanarPose,
        start: Option<Vec6>,
    ) -> Result<ObksReport> {
        let settled = self.settle(terrain, pose, start)?;
        if !settled.converged {
            let wheel = (0..6)
                .max_by(|&a, &b| {
                    settled.residuals[a]
                        .abs()
                        .total_cmp(&settled.residuals[b].abs())
                })
                .unwrap_or(0);
            return Ok(ObksReport {
                settled,
                quantities: None,
                verdict: Verdict::unsafe_because(UnsafeReason::Unsupported { wheel }),
            });
        }
        let q = self.quantities(terrain, pose, &settled.u)?;
        Ok(ObksReport {
            settled,
            quantities: Some(q),
            verdict: self.limits.judge(&q),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::HeightMap;

    #[test]
    fn linear_backends_agree() {
        let mut m = [[0.0; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                m[i][j] = 1.0 / (1.0 + i as f64 + j as f64);
            }
            m[i][i] += 1.0;
        }
        let b = [1.0, -2.0, 0.5, 3.0, 0.0, 1.5];
        let x = solve_spd(LinearSolver::Fixed6, &m, &b).unwrap();
        for be in [LinearSolver::Faer, LinearSolver::Nalgebra] {
            let y = solve_spd(be, &m, &b).unwrap();
            for i in 0..6 {
                assert!((x[i] - y[i]).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn box_qp_respects_bounds_and_matches_unconstrained() {
        let mut a = [[0.0; 6]; 6];
        for (i, row) in a.iter_mut().enumerate() {
            row[i] = 2.0 + i as f64;
        }
        let g = [1.0, -1.0, 0.5, -0.7, 2.0, -2.0];
        let big = [10.0; 6];
        let x = box_qp(&a, &g, 0.0, &big.map(|v| -v), &big).unwrap();
        for i in 0..6 {
            assert!((x[i] + g[i] / a[i][i]).abs() < 1e-6);
        }
        let lim = [0.1; 6];
        let x = box_qp(&a, &g, 0.0, &lim.map(|v| -v), &lim).unwrap();
        for i in 0..6 {
            assert!(x[i].abs() <= 0.1 + 1e-12);
            assert!((x[i] - (-g[i] / a[i][i]).clamp(-0.1, 0.1)).abs() < 1e-5);
        }
    }

    #[test]
    fn analytic_residual_jacobian_matches_forward_differences() {
        let raw = HeightMap::from_fn(161, 161, 0.05, |x, y| {
            0.1 * (1.3 * x).sin() + 0.05 * (0.7 * y).cos()
        })
        .unwrap();
        let t = Terrain::from_height_map(raw, 0.0).unwrap();
        let cfg = RoverConfig::default();
        let o = Obks::new(&cfg).unwrap();
        let pose = PlanarPose::new(4.0, 4.0, 0.3);
        let p = SettleProblem::new(o.rover(), &t, pose, &cfg.obks);
        let u = [0.5, 0.05, -0.04, 0.03, 0.1, -0.08];
        let (_, ja) = p.residuals_jacobian(&u).unwrap();
        let r0 = p.residuals(&u).unwrap();
        for k in 0..6 {
            let mut up = u;
            up[k] += 1e-7;
            let r1 = p.residuals(&up).unwrap();
            for i in 0..6 {
                let fd = (r1[i] - r0[i]) / 1e-7;
                assert!(
                    (fd - ja[i][k]).abs() < 1e-3,
                    "r{i}/u{k}: {fd} vs {}",
                    ja[i][k]
                );
            }
        }
    }
}
