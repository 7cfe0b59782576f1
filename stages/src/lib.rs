//! The computations of the intestinal digital-twin pipeline.
//!
//! One module per stage, named as on the command line (`ingest`, `repair`,
//! …), plus the shared mesh types, file formats and geometry helpers they
//! exchange. Nothing here knows about the command line, the cache or where
//! files live: every function takes data and parameters and returns data and
//! a report, or a typed error carrying the evidence.

pub mod balloon;
pub mod centreline;
pub mod fibres;
pub mod fields;
pub mod ingest;
pub mod interior;
pub mod layers;
pub mod measure;
pub mod open;
pub mod ops;
pub mod preview;
pub mod progress;
pub mod regions;
pub mod repair;
pub mod thicken;

// The mesh types, topology, spatial queries and file formats live in
// `gut_mesh`; they are re-exported under their old paths.
pub use gut_mesh::case as bundle;
pub use gut_mesh::surface as mesh;
pub use gut_mesh::{curve, ends, intersect, io, msh, samples, topology};
// The finite elements and sparse solvers live in `gut_fem`.
pub use gut_fem as fem;
pub use ops::cut;
pub use thicken::envelope;

pub use mesh::Surface;
