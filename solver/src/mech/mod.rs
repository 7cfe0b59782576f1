//! Mechanics of the wall (SPEC §4.2): active-strain, fibre-reinforced,
//! fully incompressible mixed u–p on P1/P1 tetrahedra with pressure
//! stabilisation, sliding ends, Robin springs and a follower luminal
//! pressure, solved by Newton's method with a line search.

pub mod case;
pub mod element;
pub mod manometry;
pub mod material;
pub mod problem;

pub use material::{Activation, Fibres, Material};
pub use problem::{GammaAt, Newton, NewtonReport, Problem, ProblemError, Setup, Slide};

#[cfg(test)]
mod tests;
