//! The crate's error type: one variant per way a terrain, pose or config can
//! be wrong, each naming the offending value.

use thiserror::Error;

/// Everything that can go wrong in `caaps-obks`.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ObksError {
    /// A height-map cell holds NaN or an infinity.
    #[error("height map cell ({ix}, {iy}) is not finite ({value})")]
    NonFiniteHeight {
        /// Column of the cell.
        ix: usize,
        /// Row of the cell.
        iy: usize,
        /// The offending value.
        value: f64,
    },
    /// A height map's data length does not match its dimensions.
    #[error("height map has {len} values, expected {nx} x {ny}")]
    HeightMapShape {
        /// Columns.
        nx: usize,
        /// Rows.
        ny: usize,
        /// Values given.
        len: usize,
    },
    /// A queried point lies outside the height map.
    #[error("point ({x:.3}, {y:.3}) is off the map [{x0:.3}, {x1:.3}] x [{y0:.3}, {y1:.3}]")]
    OffMap {
        /// Queried x (m).
        x: f64,
        /// Queried y (m).
        y: f64,
        /// Map extent, low x.
        x0: f64,
        /// Map extent, high x.
        x1: f64,
        /// Map extent, low y.
        y0: f64,
        /// Map extent, high y.
        y1: f64,
    },
    /// The map cannot hold the rover at all.
    #[error(
        "map of {width:.2} m x {height:.2} m is smaller than the rover footprint ({needed:.2} m)"
    )]
    MapTooSmall {
        /// Map width (m).
        width: f64,
        /// Map height (m).
        height: f64,
        /// Smallest side that fits the rover and its checking margin (m).
        needed: f64,
    },
    /// A pose component is NaN or infinite.
    #[error("pose component `{name}` is not finite ({value})")]
    NonFinitePose {
        /// Which component.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `terrain.resolution` must be finite and > 0.
    #[error("terrain.resolution must be > 0 and finite, got {0}")]
    InvalidResolution(f64),
    /// `terrain.size_x` / `terrain.size_y` must be finite and at least two cells.
    #[error("terrain.{name} must be finite and span at least two cells, got {value}")]
    InvalidMapSize {
        /// `size_x` or `size_y`.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `terrain.cfa` must lie in [0, 0.5].
    #[error("terrain.cfa must lie in [0, 0.5], got {0}")]
    InvalidCfa(f64),
    /// Rock diameter range must satisfy 0 < d_min < d_max.
    #[error("terrain rock diameters need 0 < d_min < d_max, got d_min = {d_min}, d_max = {d_max}")]
    InvalidRockDiameters {
        /// Smallest rock diameter (m).
        d_min: f64,
        /// Largest rock diameter (m).
        d_max: f64,
    },
    /// `terrain.height_ratio` must lie in (0, 2].
    #[error("terrain.height_ratio must lie in (0, 2], got {0}")]
    InvalidHeightRatio(f64),
    /// `terrain.aspect_max` must be >= 1.
    #[error("terrain.aspect_max must be >= 1, got {0}")]
    InvalidAspect(f64),
    /// `terrain.slope_deg` must lie in [0, 45).
    #[error("terrain.slope_deg must lie in [0, 45), got {0}")]
    InvalidSlope(f64),
    /// `rover.wheel_radius` must be > 0.
    #[error("rover.wheel_radius must be > 0, got {0}")]
    InvalidWheelRadius(f64),
    /// `rover.wheel_width` must be > 0.
    #[error("rover.wheel_width must be > 0, got {0}")]
    InvalidWheelWidth(f64),
    /// `rover.contact_patch_radius` must be >= 0.
    #[error("rover.contact_patch_radius must be >= 0, got {0}")]
    InvalidPatchRadius(f64),
    /// A solver-box half-width must lie in (0, 90) degrees.
    #[error("bounds.{name} must lie in (0, 90) degrees, got {value}")]
    InvalidBound {
        /// Which bound.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A safety limit is out of range.
    #[error("safety.{name} is out of range: {value}")]
    InvalidSafetyLimit {
        /// Which limit.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `obks.tolerance` must be > 0.
    #[error("obks.tolerance must be > 0, got {0}")]
    InvalidTolerance(f64),
    /// `obks.max_iters` must be >= 1.
    #[error("obks.max_iters must be >= 1, got {0}")]
    InvalidMaxIters(u64),
    /// A Levenberg-Marquardt damping parameter is out of range.
    #[error("obks.{name} is out of range: {value}")]
    InvalidDamping {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// An ACE parameter is out of range.
    #[error("ace.{name} is out of range: {value}")]
    InvalidAce {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A planner parameter is out of range.
    #[error("planner.{name} is out of range: {value}")]
    InvalidPlanner {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// An experiment parameter is out of range.
    #[error("experiment.{name} is out of range: {value}")]
    InvalidExperiment {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A selector-experiment parameter is out of range.
    #[error("select.{name} is out of range: {value}")]
    InvalidSelect {
        /// Which parameter.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The selector's training data cannot be used (empty, ragged, a label
    /// out of range, a non-finite feature).
    #[error("selector training data: {0}")]
    InvalidDataset(String),
    /// A config file could not be read.
    #[error("cannot read config {path}: {source}")]
    ConfigRead {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A config file is not valid TOML for [`crate::config::StudyConfig`]
    /// (syntax, a misspelt key, a wrong type).
    #[error("config {path}: {message}")]
    ConfigParse {
        /// The file (or `<string>`).
        path: String,
        /// The parser's message (it names the key and line).
        message: String,
    },
    /// An experiment name the CLI does not know.
    #[error("unknown rover experiment {0:?} (expected placement, traverse or select)")]
    UnknownExperiment(String),
    /// caaps-core failed (model file, trainer loop, evaluator).
    #[error("core: {0}")]
    Core(#[from] caaps_core::CoreError),
    /// The CEM configuration was rejected.
    #[error("cem: {0}")]
    Cem(#[from] caaps_cem::CemError),
    /// The box-constrained QP step could not be solved.
    #[error("box QP step failed: {0}")]
    QpFailed(String),
    /// The argmin executor reported an error.
    #[error("solver error: {0}")]
    Solver(String),
    /// File output failed.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// JSON (de)serialisation failed.
    #[error("json error: {0}")]
    Json(#[from] serde_json::Error),
    /// Plot rendering failed.
    #[error("plot error: {0}")]
    Plot(String),
}

/// `Result` with [`ObksError`].
pub type Result<T> = std::result::Result<T, ObksError>;
