//! The `pipeline` framework: parameters, case directories, the stage graph,
//! the on-disk cache and the runner. Geometry lives in the `stages` crate.

pub mod cache;
pub mod case;
pub mod check;
pub mod compare;
pub mod error;
pub mod export;
pub mod gmsh;
pub mod h5;
pub mod params;
pub mod runner;
pub mod sections;
pub mod solve;
pub mod stage;
pub mod steps;
pub mod ui;

pub use error::{Error, Result};
