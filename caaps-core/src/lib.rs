//! # caaps-core
//!
//! The vocabulary every caaps crate speaks.
#![doc = "See ARCHITECTURE.md at the workspace root for the data flow."]

pub mod env;
pub mod error;
pub mod rng;
pub mod space;

pub use env::{Env, EnvMaker, EnvRegistry, EnvSpec, Step};
pub use error::{CoreError, Result};
pub use rng::{Rng, derive_seed};
pub use space::Space;
