//! The solvers that run on a case: electrophysiology (the two-layer Aliev
//! model of SPEC §4.1, its time loop and the analysis of its probe traces,
//! `ep`, `ep_run`) and the active-strain mechanics of SPEC §4.2 (`mech`:
//! the passive inflation and, driven by the EP's activation, the
//! electromechanics and its simulated manometry). Contact is next.
//!
//! Data in, data out: meshes and fields come in as slices, results go out
//! through `std::io::Write` and callbacks. Nothing here knows about paths,
//! the cache or the command line.

pub mod ep;
pub mod ep_run;
pub mod mech;
