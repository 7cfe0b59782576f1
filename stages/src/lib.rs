//! The computations of the intestinal digital-twin pipeline.
//!
//! One module per stage, named as on the command line (`ingest`, `repair`,
//! …), plus the shared mesh types, file formats and geometry helpers they
//! exchange. Nothing here knows about the command line, the cache or where
//! files live: every function takes data and parameters and returns data and
//! a report, or a typed error carrying the evidence.

pub mod balloon;
pub mod bundle;
pub mod centreline;
pub mod curve;
pub mod cut;
pub mod envelope;
pub mod ep;
pub mod fem;
pub mod fibres;
pub mod fields;
pub mod ingest;
pub mod intersect;
pub mod io;
pub mod measure;
pub mod mesh;
pub mod msh;
pub mod open;
pub mod preview;
pub mod progress;
pub mod regions;
pub mod repair;
pub mod samples;
pub mod thicken;
pub mod topology;

pub use mesh::Surface;
