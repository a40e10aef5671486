//! The crate's error type: one variant per way a terrain, pose or config can
//! be wrong, each naming the offending value.

use caaps_core::ConfigError;
use thiserror::Error;

/// Everything that can go wrong in `caaps-obks`.
///
/// # Examples
///
/// ```
/// use caaps_obks::config::TerrainConfig;
/// use caaps_obks::ObksError;
///
/// let bad = TerrainConfig { cfa: 0.7, ..Default::default() };
/// let err = bad.validate().unwrap_err();
/// assert!(matches!(&err, ObksError::Config(c) if c.field == "terrain.cfa"));
/// assert_eq!(err.to_string(), "invalid config value for `terrain.cfa`: 0.7 is not in [0, 0.5]");
/// ```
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
    /// A config value that cannot be used, naming its field as a dotted
    /// path (`terrain.cfa`, `obks.tolerance`, `select.train_maps`, ...):
    /// the shared [`ConfigError`].
    #[error(transparent)]
    Config(#[from] ConfigError),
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
