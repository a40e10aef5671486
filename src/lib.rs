//! # caaps
//!
//! Facade of the caaps workspace: re-exports every crate under one name.

pub use caaps_cascade as cascade;
pub use caaps_cem as cem;
pub use caaps_core as core;
pub use caaps_envs as envs;
pub use caaps_obks as obks;
pub use caaps_pg as pg;

pub mod experiment;
