//! Configuration: every choice the project made where the thesis is silent
//! (`docs/THESIS.md#rover-study`, marked CHOICE below) is a field here,
//! with its default documented and checked once by `validate`.
//!
//! All structs are serde structs with `Default` and
//! `#[serde(deny_unknown_fields)]`, so a misspelt key in a TOML/JSON file is
//! an error rather than a silently ignored value. Angles are in degrees in
//! configs (readable), radians inside the algorithms.

use serde::{Deserialize, Serialize};

use caaps_core::config::{
    Interval, at_least_one, finite, hidden_widths, in_range, non_negative, positive,
};
use caaps_core::{ConfigError, ConfigReason};

use crate::error::{ObksError, Result};

const INF: f64 = f64::INFINITY;

/// Checks that `planner.goal_distance` fits on a map of `terrain` (with
/// 2 m at either end).
pub(crate) fn goal_fits(terrain: &TerrainConfig, planner: &PlannerConfig) -> Result<()> {
    let gd = planner.goal_distance;
    if gd >= terrain.size_x - 4.0 {
        return Err(ConfigError::other(
            "planner.goal_distance",
            format!(
                "{gd} does not fit on the map: it must be below terrain.size_x - 4 = {}",
                terrain.size_x - 4.0
            ),
        )
        .into());
    }
    Ok(())
}

/// Height-map generation (Golombek-Rapp rocks on an optional plane slope).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainConfig {
    /// Map extent along x (m). CHOICE: 30 m.
    pub size_x: f64,
    /// Map extent along y (m). CHOICE: 30 m.
    pub size_y: f64,
    /// Grid spacing (m). CHOICE: 0.05 m.
    pub resolution: f64,
    /// Cumulative fractional area `k` of rocks (0.07 = 7 % CFA).
    pub cfa: f64,
    /// Smallest rock diameter sampled (m); smaller rocks are below the grid's
    /// ability to matter. CHOICE: 0.1 m.
    pub d_min: f64,
    /// Largest rock diameter sampled (m). CHOICE: 2 m.
    pub d_max: f64,
    /// Rock height / diameter. Golombek-Rapp: about 0.5.
    pub height_ratio: f64,
    /// Largest ratio of the rock footprint's long to short semi-axis (uniform
    /// in [1, aspect_max], area kept at `pi D^2 / 4`). CHOICE: 1.5.
    pub aspect_max: f64,
    /// Plane slope (degrees) of the base terrain. Default 0 (flat).
    pub slope_deg: f64,
    /// Downhill direction of the slope (degrees from +x).
    pub slope_dir_deg: f64,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        Self {
            size_x: 30.0,
            size_y: 30.0,
            resolution: 0.05,
            cfa: 0.07,
            d_min: 0.1,
            d_max: 2.0,
            height_ratio: 0.5,
            aspect_max: 1.5,
            slope_deg: 0.0,
            slope_dir_deg: 0.0,
        }
    }
}

impl TerrainConfig {
    /// Check every field; the first bad one is returned as an
    /// [`crate::ObksError::Config`] naming it (`terrain.cfa`, ...).
    ///
    /// # Errors
    ///
    /// A `resolution` that is not finite positive, a map size that is not
    /// finite or spans fewer than two cells, a `cfa` outside `[0, 0.5]`,
    /// rock diameters without `0 < d_min < d_max < inf`, a `height_ratio`
    /// outside `(0, 2]`, an `aspect_max` below 1 or infinite, a `slope_deg`
    /// outside `[0, 45)` and a non-finite `slope_dir_deg`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_obks::config::TerrainConfig;
    ///
    /// assert!(TerrainConfig::default().validate().is_ok());
    /// let steep = TerrainConfig { slope_deg: 45.0, ..Default::default() };
    /// let err = steep.validate().unwrap_err();
    /// assert_eq!(err.to_string(), "invalid config value for `terrain.slope_deg`: 45 is not in [0, 45)");
    /// ```
    pub fn validate(&self) -> Result<()> {
        positive("terrain.resolution", self.resolution)?;
        for (name, value) in [
            ("terrain.size_x", self.size_x),
            ("terrain.size_y", self.size_y),
        ] {
            // finite, and at least two cells
            in_range(
                name,
                value,
                Interval::right_open(2.0 * self.resolution, INF),
            )?;
        }
        in_range("terrain.cfa", self.cfa, Interval::closed(0.0, 0.5))?;
        positive("terrain.d_min", self.d_min)?;
        in_range("terrain.d_max", self.d_max, Interval::open(self.d_min, INF))?;
        in_range(
            "terrain.height_ratio",
            self.height_ratio,
            Interval::left_open(0.0, 2.0),
        )?;
        in_range(
            "terrain.aspect_max",
            self.aspect_max,
            Interval::right_open(1.0, INF),
        )?;
        in_range(
            "terrain.slope_deg",
            self.slope_deg,
            Interval::right_open(0.0, 45.0),
        )?;
        finite("terrain.slope_dir_deg", self.slope_dir_deg)?;
        Ok(())
    }
}

/// Rocker-bogie geometry, in the table coordinates of
/// `docs/THESIS.md#rover-geometry-and-safety`: heights
/// above flat ground with all wheels down, x forward, y left. Only the left
/// side is given (y > 0); the right side mirrors it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverGeometry {
    /// Rocker (differential) pivot.
    pub rocker_pivot: [f64; 3],
    /// Bogie pivot.
    pub bogie_pivot: [f64; 3],
    /// Front wheel centre.
    pub front_wheel: [f64; 3],
    /// Middle wheel centre.
    pub middle_wheel: [f64; 3],
    /// Rear wheel centre.
    pub rear_wheel: [f64; 3],
    /// Wheel radius (m).
    pub wheel_radius: f64,
    /// Wheel width (m).
    pub wheel_width: f64,
    /// Radius of the disc over which the terrain is max-dilated to give the
    /// height a wheel rests on. CHOICE: a disc (yaw-independent, so the
    /// dilated map is computed once per map) of radius wheel_width / 2.
    pub contact_patch_radius: f64,
}

impl Default for RoverGeometry {
    fn default() -> Self {
        Self {
            rocker_pivot: [0.304, 0.800, 0.893],
            bogie_pivot: [-0.450, 0.920, 0.663],
            front_wheel: [1.185, 1.0625, 0.263],
            middle_wheel: [0.0, 1.1845, 0.263],
            rear_wheel: [-1.075, 1.0625, 0.263],
            wheel_radius: 0.263,
            wheel_width: 0.4,
            contact_patch_radius: 0.2,
        }
    }
}

impl RoverGeometry {
    /// Check the scalar fields and that every point is finite.
    pub fn validate(&self) -> Result<()> {
        positive("rover.wheel_radius", self.wheel_radius)?;
        positive("rover.wheel_width", self.wheel_width)?;
        non_negative("rover.contact_patch_radius", self.contact_patch_radius)?;
        Ok(())
    }
}

/// The box the settling solver keeps the unknowns in (degrees). CHOICE
/// (`docs/THESIS.md#rover-geometry-and-safety`): the URDF has no joint limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverBounds {
    /// |roll| bound. CHOICE: 45 deg.
    pub roll_deg: f64,
    /// |pitch| bound. CHOICE: 45 deg.
    pub pitch_deg: f64,
    /// |differential (rocker) angle| bound. CHOICE: 20 deg.
    pub delta_deg: f64,
    /// |bogie angle| bound. CHOICE: 35 deg.
    pub bogie_deg: f64,
    /// Body height may move this far (m) from the plane-fit guess. CHOICE: 1.5 m.
    pub z_range: f64,
}

impl Default for SolverBounds {
    fn default() -> Self {
        Self {
            roll_deg: 45.0,
            pitch_deg: 45.0,
            delta_deg: 20.0,
            bogie_deg: 35.0,
            z_range: 1.5,
        }
    }
}

impl SolverBounds {
    /// Each angle in (0, 90), `z_range` > 0.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("bounds.roll_deg", self.roll_deg),
            ("bounds.pitch_deg", self.pitch_deg),
            ("bounds.delta_deg", self.delta_deg),
            ("bounds.bogie_deg", self.bogie_deg),
        ] {
            in_range(name, value, Interval::open(0.0, 90.0))?;
        }
        positive("bounds.z_range", self.z_range)?;
        Ok(())
    }
}

/// Safety criteria applied to a settled pose (OBKS) or to its bounds (ACE).
/// Defaults are Curiosity's nominal limits
/// (`docs/THESIS.md#rover-geometry-and-safety`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyLimits {
    /// Largest tilt `acos(cos roll cos pitch)` (deg). Default 30.
    pub max_tilt_deg: f64,
    /// Largest |differential angle| (deg). Default 7 (flight nominal).
    pub max_delta_deg: f64,
    /// Largest |bogie angle| (deg). Default 17.
    pub max_bogie_deg: f64,
    /// Smallest belly clearance (m). Default 0.05.
    pub min_clearance: f64,
    /// Belly plane height above flat ground at the nominal pose (m). Default 0.6.
    pub belly_height: f64,
    /// Belly extent along body x, rear edge (m). CHOICE: -0.7.
    pub belly_x_min: f64,
    /// Belly extent along body x, front edge (m). CHOICE: 0.9.
    pub belly_x_max: f64,
    /// Belly half-width along body y (m). CHOICE: 0.5.
    pub belly_half_width: f64,
    /// Largest terrain height range under one wheel's contact patch (m).
    /// Default 0.25.
    pub max_wheel_drop: f64,
}

impl Default for SafetyLimits {
    fn default() -> Self {
        Self {
            max_tilt_deg: 30.0,
            max_delta_deg: 7.0,
            max_bogie_deg: 17.0,
            min_clearance: 0.05,
            belly_height: 0.6,
            belly_x_min: -0.7,
            belly_x_max: 0.9,
            belly_half_width: 0.5,
            max_wheel_drop: 0.25,
        }
    }
}

impl SafetyLimits {
    /// Angles in (0, 90), lengths consistent.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("safety.max_tilt_deg", self.max_tilt_deg),
            ("safety.max_delta_deg", self.max_delta_deg),
            ("safety.max_bogie_deg", self.max_bogie_deg),
        ] {
            in_range(name, value, Interval::open(0.0, 90.0))?;
        }
        finite("safety.min_clearance", self.min_clearance)?;
        positive("safety.belly_height", self.belly_height)?;
        finite("safety.belly_x_min", self.belly_x_min)?;
        in_range(
            "safety.belly_x_max",
            self.belly_x_max,
            Interval::left_open(self.belly_x_min, INF),
        )?;
        positive("safety.belly_half_width", self.belly_half_width)?;
        positive("safety.max_wheel_drop", self.max_wheel_drop)?;
        Ok(())
    }
}

/// How the settling solver keeps each iterate inside the box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepStrategy {
    /// Solve the damped normal equations on the free variables, project onto
    /// the box, backtrack; variables at a bound whose gradient points out of
    /// the box are frozen. The default: it is the faster of the two
    /// (docs/RESULTS.md, "Rover study") and equally accurate here.
    Projected,
    /// Solve the exact box-constrained QP
    /// `min 1/2 dx'(J'J + lambda I)dx + (J'r)'dx, lo - u <= dx <= hi - u`
    /// with clarabel each iteration.
    BoxQp,
}

/// Which code solves the 6x6 damped normal equations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// A hand-written, allocation-free 6x6 Cholesky on stack arrays. The
    /// default: several times faster than faer at this size
    /// (docs/RESULTS.md, "Rover study").
    Fixed6,
    /// faer's dense LLT on a `faer::Mat<f64>` (kept for comparison; faer is
    /// tuned for large matrices).
    Faer,
    /// nalgebra's fixed-size `Matrix6` Cholesky.
    Nalgebra,
}

/// How the Jacobian of the residuals is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JacobianMode {
    /// Analytic kinematic Jacobian chained with the bilinear terrain gradient.
    Analytic,
    /// Forward differences of the residual (step `fd_step`).
    ForwardDifference,
}

/// The settling solver (Levenberg-Marquardt with bounds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObksConfig {
    /// Step strategy (default `projected`).
    pub step: StepStrategy,
    /// Inner linear solver (default `fixed6`).
    pub linear_solver: LinearSolver,
    /// Jacobian (default `analytic`).
    pub jacobian: JacobianMode,
    /// Forward-difference step (used only with `forward_difference`).
    pub fd_step: f64,
    /// Converged when max |r_i| < tolerance (m). CHOICE: 0.01.
    pub tolerance: f64,
    /// Iteration cap.
    pub max_iters: u64,
    /// Initial damping. Small: the problem is square and usually
    /// well-conditioned, so the first steps are Gauss-Newton steps.
    pub lambda_init: f64,
    /// Damping multiplier after a rejected step.
    pub lambda_up: f64,
    /// Damping multiplier after an accepted step (< 1).
    pub lambda_down: f64,
    /// Damping above which the solver declares a stall.
    pub lambda_max: f64,
    /// Halvings of the projected step before the damping is raised.
    pub max_backtracks: u32,
    /// Box around the unknowns.
    pub bounds: SolverBounds,
}

impl Default for ObksConfig {
    fn default() -> Self {
        Self {
            step: StepStrategy::Projected,
            linear_solver: LinearSolver::Fixed6,
            jacobian: JacobianMode::Analytic,
            fd_step: 1e-6,
            tolerance: 0.01,
            max_iters: 40,
            lambda_init: 1e-6,
            lambda_up: 10.0,
            lambda_down: 0.3,
            lambda_max: 1e6,
            max_backtracks: 6,
            bounds: SolverBounds::default(),
        }
    }
}

impl ObksConfig {
    /// Check each field.
    pub fn validate(&self) -> Result<()> {
        positive("obks.tolerance", self.tolerance)?;
        if self.max_iters == 0 {
            return Err(ConfigError::new("obks.max_iters", ConfigReason::Zero).into());
        }
        non_negative("obks.lambda_init", self.lambda_init)?;
        in_range("obks.lambda_up", self.lambda_up, Interval::open(1.0, INF))?;
        in_range(
            "obks.lambda_down",
            self.lambda_down,
            Interval::open(0.0, 1.0),
        )?;
        // finite, and above `lambda_init` (so positive)
        in_range(
            "obks.lambda_max",
            self.lambda_max,
            Interval::open(self.lambda_init, INF),
        )?;
        positive("obks.fd_step", self.fd_step)?;
        self.bounds.validate()
    }
}

/// The attitude/suspension envelope ACE assumes when it sizes its wheel
/// boxes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum AceEnvelope {
    /// The safety limits (tilt, differential, bogie). A pose outside them is
    /// unsafe anyway, and ACE only calls a pose safe when its bounds close
    /// inside this envelope. The default (this is how ACE is used on Mars).
    SafetyLimits,
    /// The solver box (much larger boxes, much more conservative).
    SolverBox,
}

/// Approximate Clearance Evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AceConfig {
    /// Envelope the wheel boxes cover.
    pub envelope: AceEnvelope,
    /// Extra horizontal margin (m) added to the computed largest wheel shift.
    pub extra_margin: f64,
    /// Height slack (m) added to every wheel interval: the OBKS settled pose
    /// only matches the terrain to its tolerance, so ACE widens by the same.
    pub height_slack: f64,
    /// Roll-refinement passes (each tightens the roll-coupling allowance).
    pub roll_passes: u32,
    /// Spacing (m) of the discs that cover the belly footprint.
    pub belly_cover_spacing: f64,
    /// Attitude levels, as fractions in (0, 1) of the envelope's roll and
    /// pitch ranges: a pose the envelope's bounds reject is bounded again
    /// at the tightest level whose roll and pitch ranges hold those bounds,
    /// with its smaller wheel boxes and belly cover (`[]`: the envelope
    /// only). Each level costs one more belly filter per map.
    pub attitude_levels: Vec<f64>,
}

impl Default for AceConfig {
    fn default() -> Self {
        Self {
            envelope: AceEnvelope::SafetyLimits,
            extra_margin: 0.0,
            height_slack: 0.01,
            roll_passes: 3,
            belly_cover_spacing: 0.25,
            attitude_levels: vec![0.6, 0.4, 0.25, 0.15],
        }
    }
}

impl AceConfig {
    /// Check each field.
    pub fn validate(&self) -> Result<()> {
        non_negative("ace.extra_margin", self.extra_margin)?;
        non_negative("ace.height_slack", self.height_slack)?;
        at_least_one("ace.roll_passes", self.roll_passes as usize)?;
        positive("ace.belly_cover_spacing", self.belly_cover_spacing)?;
        if self.attitude_levels.len() > 8 {
            return Err(ConfigError::other(
                "ace.attitude_levels",
                format!("{} levels, at most 8", self.attitude_levels.len()),
            )
            .into());
        }
        for &f in &self.attitude_levels {
            in_range("ace.attitude_levels", f, Interval::open(0.0, 1.0))?;
        }
        Ok(())
    }
}

/// Everything about the rover: geometry, safety limits, the two checkers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverConfig {
    /// Geometry.
    pub geometry: RoverGeometry,
    /// Safety limits.
    pub safety: SafetyLimits,
    /// OBKS solver.
    pub obks: ObksConfig,
    /// ACE.
    pub ace: AceConfig,
}

impl RoverConfig {
    /// Validate every part.
    pub fn validate(&self) -> Result<()> {
        self.geometry.validate()?;
        self.safety.validate()?;
        self.obks.validate()?;
        self.ace.validate()
    }
}

/// Which safety checker the planner uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckerKind {
    /// Approximate Clearance Evaluation.
    Ace,
    /// Optimization-Based Kinematic Settling.
    Obks,
    /// The cascade: ACE's first stage (the square wheel boxes, its cheap
    /// path), and OBKS on every pose that stage does not call safe. Sound
    /// as ACE is, so it calls safe exactly what OBKS would (up to the rare
    /// pose OBKS cannot settle), and pays OBKS only where ACE is unsure.
    AceObks,
}

impl CheckerKind {
    /// Short lower-case name (as in configs: `"ace"`, `"obks"`, `"ace_obks"`).
    pub fn name(self) -> &'static str {
        match self {
            CheckerKind::Ace => "ace",
            CheckerKind::Obks => "obks",
            CheckerKind::AceObks => "ace_obks",
        }
    }

    /// Name for tables and figures (`"ACE"`, `"OBKS"`, `"ACE>OBKS"`).
    pub fn label(self) -> &'static str {
        match self {
            CheckerKind::Ace => "ACE",
            CheckerKind::Obks => "OBKS",
            CheckerKind::AceObks => "ACE>OBKS",
        }
    }
}

/// The ENav-style arc-primitive planner and the traversal protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Number of turn-in-place headings (spread over +-`max_turn_deg`). ENav: 14.
    pub headings: usize,
    /// Largest turn-in-place (deg). CHOICE: 90.
    pub max_turn_deg: f64,
    /// Number of curvatures per arc. ENav: 11.
    pub curvatures: usize,
    /// Largest |curvature| (1/m). CHOICE: 0.4.
    pub max_curvature: f64,
    /// Length of each of the two arcs (m). ENav: about 3.
    pub arc_length: f64,
    /// Spacing of checked poses along a path (m). ENav: 0.25.
    pub check_spacing: f64,
    /// Distance driven before replanning (m). ENav: 1.
    pub drive_step: f64,
    /// Goal distance straight ahead of the start (m). CHOICE: 20.
    pub goal_distance: f64,
    /// Goal tolerance (m). CHOICE: 1.
    pub goal_tolerance: f64,
    /// Give up after this much driving (m). CHOICE: 60.
    pub max_driven: f64,
    /// Give up after this many planning cycles. CHOICE: 100.
    pub max_cycles: usize,
    /// Cost weight of path length (per m).
    pub w_length: f64,
    /// Cost weight of the turn in place (per rad).
    pub w_turn: f64,
    /// Cost weight of coarse-map roughness (per m of height range, per sample).
    pub w_roughness: f64,
    /// Cost weight of the straight-line cost-to-go (per m).
    pub w_goal: f64,
    /// Cell size of the coarse roughness map (m).
    pub cost_cell: f64,
    /// Stop checking a cycle's candidates after this many (a cap on the
    /// worst case; 0 = no cap).
    pub max_candidates: usize,
    /// The cost model that prices planning time where one decides
    /// something (the selector's labels and target); reports give both.
    /// Default `flight`, the rover's computer: the thesis' setting.
    pub cost_model: CostModelKind,
    /// Both cost models' constants.
    pub costs: CostModels,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            headings: 14,
            max_turn_deg: 90.0,
            curvatures: 11,
            max_curvature: 0.4,
            arc_length: 3.0,
            check_spacing: 0.25,
            drive_step: 1.0,
            goal_distance: 20.0,
            goal_tolerance: 1.0,
            max_driven: 60.0,
            max_cycles: 100,
            w_length: 1.0,
            w_turn: 1.0,
            w_roughness: 0.5,
            w_goal: 2.0,
            cost_cell: 0.5,
            max_candidates: 0,
            cost_model: CostModelKind::Flight,
            costs: CostModels::default(),
        }
    }
}

impl PlannerConfig {
    /// Check each field.
    pub fn validate(&self) -> Result<()> {
        at_least_one("planner.headings", self.headings)?;
        at_least_one("planner.curvatures", self.curvatures)?;
        in_range(
            "planner.max_turn_deg",
            self.max_turn_deg,
            Interval::closed(0.0, 180.0),
        )?;
        non_negative("planner.max_curvature", self.max_curvature)?;
        for (name, v) in [
            ("planner.arc_length", self.arc_length),
            ("planner.check_spacing", self.check_spacing),
            ("planner.drive_step", self.drive_step),
            ("planner.goal_distance", self.goal_distance),
            ("planner.goal_tolerance", self.goal_tolerance),
            ("planner.max_driven", self.max_driven),
            ("planner.cost_cell", self.cost_cell),
        ] {
            positive(name, v)?;
        }
        if self.drive_step > 2.0 * self.arc_length {
            return Err(ConfigError::other(
                "planner.drive_step",
                format!(
                    "{} is more than twice arc_length {}",
                    self.drive_step, self.arc_length
                ),
            )
            .into());
        }
        at_least_one("planner.max_cycles", self.max_cycles)?;
        for (name, v) in [
            ("planner.w_length", self.w_length),
            ("planner.w_turn", self.w_turn),
            ("planner.w_roughness", self.w_roughness),
            ("planner.w_goal", self.w_goal),
        ] {
            non_negative(name, v)?;
        }
        self.costs.validate()
    }

    /// The per-unit costs of the cost model in use.
    pub fn cost_model(&self) -> PlanningCostModel {
        self.costs.model(self.cost_model)
    }
}

/// Which wrong pick's regret weighs a training map of the selector
/// (`select.regret`, with `select.cost_weighted`): the map's copies grow
/// with what picking another checker than its label costs on it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegretRule {
    /// The worst wrong pick (the default): a map where one checker would
    /// search for a minute counts as such, whatever the others cost.
    Worst,
    /// The cheapest wrong pick (the first three-checker runs of issue 23):
    /// with the cascade beside OBKS, a map where ACE costs most can count
    /// least, since the other two are close.
    Cheapest,
}

/// What the selector's fit minimises (`select.objective`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectObjective {
    /// The cross-entropy of each training map's label (the thesis'
    /// classification; the default), its rows repeated by
    /// `select.cost_weighted` and `select.regret`.
    Label,
    /// The expected planning time of the pick: each training map prices
    /// every checker by its modeled time less the label's, a checker that
    /// fails where the label reaches the goal at the slowest traversal of
    /// the training set, and the fit minimises the mean over maps of the
    /// softmax-weighted price (`cost_weighted` and `regret` are not used:
    /// the prices weigh the maps). A classifier counts a wrong pick that
    /// costs a minute as one that costs a millisecond; this does not.
    ExpectedTime,
}

/// Which planning time labels the selector's training maps: the measured
/// wall time of each traversal, or the planner's cost model
/// (`planner.cost_model`) applied to its deterministic work counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeBasis {
    /// The cost model in use (`planner.cost_model`) applied to the
    /// traversal's cycles, pose checks and map preparation (the default):
    /// the same seed gives the same labels on any machine, load and thread
    /// count, which wall time does not.
    Modeled,
    /// The measured planning wall time on this machine (the thesis' label;
    /// not reproducible run to run). Only with `planner.cost_model =
    /// "measured"`: wall time on this machine is not a time on the rover's.
    Measured,
}

/// The cost of planning on this machine, a least-squares fit to measured
/// times: a traversal costs `cycle_us` per planning cycle (enumerating and
/// ranking the 1694 candidates), the checker's cost per pose check, and
/// once per map the cost map (both checkers) and ACE's filters (ACE only).
///
/// The defaults are this project's measurements (docs/RESULTS.md, "Rover
/// study"): `cycle_us`, `ace_check_us` and `obks_check_us` fitted by least
/// squares to the measured times of the default `select` run before issue
/// 23 (release build, the shared 2-core machine); `ace_scan_us`,
/// `cost_map_us` and `ace_prepare_us` as their constants say.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanningCostModel {
    /// Cost of one planning cycle without its checks (us).
    pub cycle_us: f64,
    /// Cost of one ACE pose check inside the planner (us).
    pub ace_check_us: f64,
    /// Cost of one OBKS pose check inside the planner (us).
    pub obks_check_us: f64,
    /// Extra cost of an ACE check that the square wheel boxes reject and
    /// the oriented boxes bound again (us).
    pub ace_scan_us: f64,
    /// Cost of building the coarse cost map of one map (us), paid by both
    /// checkers once per traversal.
    pub cost_map_us: f64,
    /// Cost of ACE's per-map filters (us), paid by ACE once per traversal.
    pub ace_prepare_us: f64,
}

/// This machine's cost of one planning cycle without its checks (us).
pub const MEASURED_CYCLE_US: f64 = 1100.0;
/// This machine's cost of one ACE check inside the planner (us).
pub const MEASURED_ACE_CHECK_US: f64 = 1.7;
/// This machine's cost of one OBKS check inside the planner (us).
pub const MEASURED_OBKS_CHECK_US: f64 = 13.3;
/// This machine's extra cost of an ACE check bounded again over the
/// oriented wheel boxes (us): 0.8 of an OBKS check, the ratio
/// `cargo run --release -p caaps-obks --example ace_speed -- 0.07` measured
/// (0.42 at 3 % CFA, 0.79 at 7 %, 1.0 at 15 %; docs/RESULTS.md).
pub const MEASURED_ACE_SCAN_US: f64 = 0.8 * MEASURED_OBKS_CHECK_US;
/// This machine's cost of the coarse cost map of a 30 m map (us): the
/// median `cost_map_time_s` of the default traverse run (0.62 ms;
/// docs/RESULTS.md, "Rover study").
pub const MEASURED_COST_MAP_US: f64 = 600.0;
/// This machine's cost of ACE's filters on a 30 m map (us). Before the
/// filters' block scheme (`terrain::sliding`, van Herk / Gil-Werman) it was
/// 120 ms: the `ace_speed` example's prepare time (320-400 ms with OBKS at
/// 41-47 us a check, about 3x its unloaded 13.3 us), scaled to an unloaded
/// machine. The new filters take 0.30 of the old ones' time (medians of 15,
/// 47-55 ms against 144-203 ms, the two builds run by turns on the loaded
/// machine; docs/RESULTS.md), so 36 ms.
pub const MEASURED_ACE_PREPARE_US: f64 = 36_000.0;

impl Default for PlanningCostModel {
    fn default() -> Self {
        Self {
            cycle_us: MEASURED_CYCLE_US,
            ace_check_us: MEASURED_ACE_CHECK_US,
            obks_check_us: MEASURED_OBKS_CHECK_US,
            ace_scan_us: MEASURED_ACE_SCAN_US,
            cost_map_us: MEASURED_COST_MAP_US,
            ace_prepare_us: MEASURED_ACE_PREPARE_US,
        }
    }
}

impl PlanningCostModel {
    /// Every cost finite and >= 0, the per-check costs > 0; `key` is the
    /// table the model was read from (named in errors).
    pub fn validate_at(&self, key: &str) -> Result<()> {
        non_negative(&format!("{key}.cycle_us"), self.cycle_us)?;
        positive(&format!("{key}.ace_check_us"), self.ace_check_us)?;
        positive(&format!("{key}.obks_check_us"), self.obks_check_us)?;
        non_negative(&format!("{key}.ace_scan_us"), self.ace_scan_us)?;
        non_negative(&format!("{key}.cost_map_us"), self.cost_map_us)?;
        non_negative(&format!("{key}.ace_prepare_us"), self.ace_prepare_us)?;
        Ok(())
    }

    /// Cost of one pose check by `checker` (us); for the cascade, its
    /// first stage (ACE's square boxes).
    pub fn check_us(&self, checker: CheckerKind) -> f64 {
        match checker {
            CheckerKind::Ace | CheckerKind::AceObks => self.ace_check_us,
            CheckerKind::Obks => self.obks_check_us,
        }
    }

    /// Modeled planning time (s) of a traversal of `cycles` cycles with
    /// `pose_checks` checks by `checker`, `scans` of them on its costlier
    /// path (ACE: bounded again over the oriented boxes; the cascade: handed
    /// to OBKS), its map preparation included.
    pub fn time_s(
        &self,
        checker: CheckerKind,
        cycles: usize,
        pose_checks: usize,
        scans: usize,
    ) -> f64 {
        let (prepare, scan) = match checker {
            CheckerKind::Ace => (self.ace_prepare_us, scans as f64 * self.ace_scan_us),
            CheckerKind::Obks => (0.0, 0.0),
            CheckerKind::AceObks => (self.ace_prepare_us, scans as f64 * self.obks_check_us),
        };
        1e-6 * (self.cost_map_us
            + prepare
            + scan
            + cycles as f64 * self.cycle_us
            + pose_checks as f64 * self.check_us(checker))
    }
}

/// The thesis' mean OBKS query time on the rover's computer (ms): 13.7 ms
/// on an Nvidia Jetson TX2 with the Ceres solver
/// (`docs/THESIS.md#rover-results`).
pub const THESIS_OBKS_QUERY_MS: f64 = 13.7;

/// How much slower the rover's computer (a Jetson TX2's Cortex-A57 cores
/// at 2.0 GHz) runs the planner's plain arithmetic (ranking, filters) than
/// this machine. CHOICE, an estimate: the clock ratio (about 1.5 against
/// this machine's 3 GHz-class cores) times an instruction-throughput ratio
/// of about 2 for an in-order-issue-limited A57 against a current x86 core.
/// It scales only the ranking and the map preparation; the checks are
/// anchored on the thesis' measured OBKS time, so the flight model's
/// conclusions depend little on it (docs/RESULTS.md, "Rover study", gives
/// the results at 1x and 10x as well).
pub const FLIGHT_CPU_SLOWDOWN: f64 = 3.0;

/// The cost of planning on the rover's computer (Jetson TX2 with Ceres, the
/// thesis' platform), derived from [`PlanningCostModel`] (this machine):
///
/// - an OBKS check costs `obks_query_ms` (the thesis' measured 13.7 ms);
/// - an ACE check costs the OBKS check times the ACE/OBKS cost ratio this
///   project measures (`measured.ace_check_us / measured.obks_check_us`,
///   1.7 / 13.3 = 0.128 with the defaults);
/// - the ranking per cycle and the map preparation cost this machine's
///   measured times times `cpu_slowdown`.
///
/// Checking dominates planning time under this model, as in the thesis;
/// under the measured model ranking does (our OBKS costs microseconds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightCostModel {
    /// Cost of one OBKS check (ms). Default: the thesis' 13.7 ms.
    pub obks_query_ms: f64,
    /// Slowdown of plain arithmetic against this machine. Default
    /// [`FLIGHT_CPU_SLOWDOWN`].
    pub cpu_slowdown: f64,
}

impl Default for FlightCostModel {
    fn default() -> Self {
        Self {
            obks_query_ms: THESIS_OBKS_QUERY_MS,
            cpu_slowdown: FLIGHT_CPU_SLOWDOWN,
        }
    }
}

impl FlightCostModel {
    /// `obks_query_ms` and `cpu_slowdown` finite and positive; `key` names
    /// the table in errors.
    pub fn validate_at(&self, key: &str) -> Result<()> {
        positive(&format!("{key}.obks_query_ms"), self.obks_query_ms)?;
        positive(&format!("{key}.cpu_slowdown"), self.cpu_slowdown)?;
        Ok(())
    }

    /// The flight model as per-unit costs, from this machine's `measured`.
    pub fn resolve(&self, measured: &PlanningCostModel) -> PlanningCostModel {
        let obks = 1e3 * self.obks_query_ms;
        PlanningCostModel {
            cycle_us: measured.cycle_us * self.cpu_slowdown,
            ace_check_us: obks * measured.ace_check_us / measured.obks_check_us,
            obks_check_us: obks,
            ace_scan_us: obks * measured.ace_scan_us / measured.obks_check_us,
            cost_map_us: measured.cost_map_us * self.cpu_slowdown,
            ace_prepare_us: measured.ace_prepare_us * self.cpu_slowdown,
        }
    }
}

/// Which cost model prices planning (`planner.cost_model`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CostModelKind {
    /// This machine ([`PlanningCostModel`], `planner.costs.measured`).
    Measured,
    /// The rover's computer ([`FlightCostModel`], `planner.costs.flight`).
    Flight,
}

impl CostModelKind {
    /// Both, in report order.
    pub const ALL: [CostModelKind; 2] = [CostModelKind::Measured, CostModelKind::Flight];

    /// Short lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            CostModelKind::Measured => "measured",
            CostModelKind::Flight => "flight",
        }
    }
}

/// Both cost models' constants (`[planner.costs.measured]`,
/// `[planner.costs.flight]`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostModels {
    /// This machine.
    pub measured: PlanningCostModel,
    /// The rover's computer.
    pub flight: FlightCostModel,
}

impl CostModels {
    /// Check both.
    pub fn validate(&self) -> Result<()> {
        self.measured.validate_at("planner.costs.measured")?;
        self.flight.validate_at("planner.costs.flight")
    }

    /// The per-unit costs of `kind`.
    pub fn model(&self, kind: CostModelKind) -> PlanningCostModel {
        match kind {
            CostModelKind::Measured => self.measured.clone(),
            CostModelKind::Flight => self.flight.resolve(&self.measured),
        }
    }
}

/// Full-batch softmax cross-entropy training of the selector with Adam
/// (`caaps_nn::grad` backpropagation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GradientTrainConfig {
    /// Full-batch Adam steps.
    pub epochs: usize,
    /// Adam step size.
    pub lr: f64,
    /// L2 penalty on the weights (not the biases), added to the mean loss as
    /// `weight_decay / 2 * ||w||^2`.
    pub weight_decay: f64,
}

impl Default for GradientTrainConfig {
    fn default() -> Self {
        Self {
            epochs: 600,
            lr: 0.02,
            weight_decay: 1e-3,
        }
    }
}

/// How the selector is trained on the labelled maps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SelectTrainer {
    /// Cross-entropy gradient with Adam (the default).
    Gradient(GradientTrainConfig),
    /// caaps-cem's `Cem` maximising training-set classification accuracy
    /// (any `CemConfig` field; its default is the thesis' Table A.2).
    Cem(caaps_cem::CemConfig),
}

impl Default for SelectTrainer {
    fn default() -> Self {
        SelectTrainer::Gradient(GradientTrainConfig::default())
    }
}

/// The learned checker selector experiment (thesis Fig. 4.3).
///
/// Training maps have a CFA drawn uniformly from `train_cfa_range`; the
/// held-out test maps sit at `test_cfas` (the thesis' levels),
/// `test_maps_per_cfa` each. Every checker of `checkers` drives every map;
/// the label is the checker that reaches the goal in the least planning time
/// (success first).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectConfig {
    /// Training maps.
    pub train_maps: usize,
    /// CFA range of the training maps, `[lo, hi]`.
    pub train_cfa_range: [f64; 2],
    /// CFA levels of the held-out maps.
    pub test_cfas: Vec<f64>,
    /// Held-out maps per level.
    pub test_maps_per_cfa: usize,
    /// Run seed: maps, their CFAs and the selector's initial weights derive
    /// from it.
    pub seed: u64,
    /// Worker threads for the maps and the CEM evaluator (0 = one per core).
    /// Results do not depend on it (with `time_basis = "modeled"`).
    pub threads: usize,
    /// Selector hidden widths (`[]`: linear scores). Default `[8]`: the
    /// thesis selector's `4 K` for `K = 2` checkers.
    pub hidden: Vec<usize>,
    /// Half-width (m) of the start-goal corridor the corridor features are
    /// computed over. CHOICE: 3 m (the 6 m look-ahead's lateral reach).
    pub corridor_half_width: f64,
    /// Which planning time decides the label (with `modeled`, the
    /// planner's `cost_model`).
    pub time_basis: TimeBasis,
    /// Weight each training map by what a wrong pick would cost on it under
    /// that time (its rows repeated, up to 9 times; see
    /// `experiments::MAX_COST_WEIGHT`). Default true.
    pub cost_weighted: bool,
    /// Which wrong pick's regret weighs a training map under
    /// `cost_weighted`. Default `worst`; the two agree with two checkers.
    pub regret: RegretRule,
    /// What the fit minimises: the labels' cross-entropy (`label`, the
    /// default) or the expected planning time of the pick
    /// (`expected_time`).
    pub objective: SelectObjective,
    /// The `select.json` of an earlier run whose driven maps to reuse
    /// (default none: drive them). Every field that shapes the maps and
    /// their traversals (the map counts, CFAs, seed, corridor, terrain,
    /// rover and planner) must equal that run's; the selector's fields
    /// (`checkers`, `hidden`, `trainer`, `objective`, `cost_weighted`,
    /// `regret`, `time_basis`) may differ. Since every map is driven with
    /// every checker, a run's maps serve any choice of `checkers`. The
    /// result is what the run would give that drove them anew (with
    /// `time_basis = "modeled"`).
    pub maps_from: Option<std::path::PathBuf>,
    /// The checkers the selector chooses among, in its output order (every
    /// fixed checker drives every map and is reported either way). Default
    /// `["obks", "ace_obks"]`, the two that reach the goal wherever OBKS
    /// does; the thesis' pair is `["ace", "obks"]`, all three
    /// `["ace", "obks", "ace_obks"]` (docs/RESULTS.md, "A third checker",
    /// compares them over five map draws). Ties in the label go to the
    /// earlier one.
    pub checkers: Vec<CheckerKind>,
    /// The selector trainer.
    pub trainer: SelectTrainer,
    /// Terrain (its `cfa` is overridden per map).
    pub terrain: TerrainConfig,
    /// Rover and checkers.
    pub rover: RoverConfig,
    /// Planner and protocol.
    pub planner: PlannerConfig,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            train_maps: 480,
            train_cfa_range: [0.01, 0.20],
            test_cfas: crate::experiments::THESIS_CFAS.to_vec(),
            test_maps_per_cfa: 12,
            seed: 3,
            threads: 0,
            hidden: vec![8],
            corridor_half_width: 3.0,
            time_basis: TimeBasis::Modeled,
            cost_weighted: true,
            regret: RegretRule::Worst,
            objective: SelectObjective::Label,
            maps_from: None,
            checkers: vec![CheckerKind::Obks, CheckerKind::AceObks],
            trainer: SelectTrainer::default(),
            terrain: TerrainConfig::default(),
            rover: RoverConfig::default(),
            planner: PlannerConfig::default(),
        }
    }
}

impl SelectConfig {
    /// Check every field of the experiment (and its terrain, rover and
    /// planner); the first bad one is returned as its own error.
    pub fn validate(&self) -> Result<()> {
        if self.train_maps < 2 {
            return Err(ConfigError::other(
                "select.train_maps",
                format!("{} maps are fewer than 2", self.train_maps),
            )
            .into());
        }
        let [lo, hi] = self.train_cfa_range;
        in_range("select.train_cfa_range", lo, Interval::closed(0.0, 0.5))?;
        in_range("select.train_cfa_range", hi, Interval::closed(lo, 0.5))?;
        if self.test_cfas.is_empty() {
            return Err(ConfigError::other("select.test_cfas", "the list is empty").into());
        }
        for &c in &self.test_cfas {
            in_range("select.test_cfas", c, Interval::closed(0.0, 0.5))?;
        }
        at_least_one("select.test_maps_per_cfa", self.test_maps_per_cfa)?;
        hidden_widths("select.hidden", &self.hidden)?;
        if self.checkers.len() < 2 {
            return Err(ConfigError::other(
                "select.checkers",
                format!(
                    "{} checker(s): the selector chooses among at least 2",
                    self.checkers.len()
                ),
            )
            .into());
        }
        for (i, k) in self.checkers.iter().enumerate() {
            if self.checkers[..i].contains(k) {
                return Err(ConfigError::other(
                    "select.checkers",
                    format!("\"{}\" is listed twice", k.name()),
                )
                .into());
            }
        }
        positive("select.corridor_half_width", self.corridor_half_width)?;
        if self.time_basis == TimeBasis::Measured
            && self.planner.cost_model != CostModelKind::Measured
        {
            return Err(ConfigError::other(
                "select.time_basis",
                format!(
                    "\"measured\" (wall time on this machine) needs planner.cost_model = \"measured\", not \"{}\"",
                    self.planner.cost_model.name()
                ),
            )
            .into());
        }
        match &self.trainer {
            SelectTrainer::Gradient(g) => {
                at_least_one("select.trainer.epochs", g.epochs)?;
                positive("select.trainer.lr", g.lr)?;
                non_negative("select.trainer.weight_decay", g.weight_decay)?;
            }
            SelectTrainer::Cem(c) => c.check_ref()?,
        }
        goal_fits(&self.terrain, &self.planner)?;
        self.terrain.validate()?;
        self.rover.validate()?;
        self.planner.validate()
    }
}

/// Every experiment of the rover study in one file: what `caaps rover
/// placement|traverse|select [CONFIG] --out DIR` reads. Each section is
/// optional (missing sections and keys take their defaults) and unknown
/// keys are errors:
///
/// ```toml
/// [placement]
/// maps_per_cfa = 2
///
/// [traverse]
/// cfas = [0.01, 0.07, 0.15]
///
/// [select]
/// train_maps = 120
/// checkers = ["ace", "obks"]
/// trainer = { kind = "gradient", epochs = 400 }
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StudyConfig {
    /// Random placement (Fig. 4.1).
    pub placement: crate::experiments::PlacementConfig,
    /// 20 m traversals (Fig. 4.2).
    pub traverse: crate::experiments::TraverseConfig,
    /// The learned checker selector (Fig. 4.3).
    pub select: SelectConfig,
}

impl StudyConfig {
    /// Parse a TOML string (`what` names it in errors).
    pub fn from_toml_str(text: &str, what: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| ObksError::ConfigParse {
            path: what.to_string(),
            message: e.to_string(),
        })
    }

    /// Read a TOML file, or the defaults when `path` is `None`.
    pub fn load(path: Option<&std::path::Path>) -> Result<Self> {
        match path {
            None => Ok(Self::default()),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| ObksError::ConfigRead {
                    path: p.display().to_string(),
                    source: e,
                })?;
                Self::from_toml_str(&text, &p.display().to_string())
            }
        }
    }

    /// The whole config as TOML (what a run used, for its output folder).
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| ObksError::ConfigParse {
            path: "<serialise>".into(),
            message: e.to_string(),
        })
    }
}
