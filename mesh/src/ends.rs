//! The ends of an opened tube: the rings the open stage leaves, which the
//! wall and the centreline are built from.

use serde::{Deserialize, Serialize};

/// One end of the opened tube.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TubeEnd {
    /// Centre of the end ring.
    pub centre: [f64; 3],
    /// Unit normal of the ring's plane, pointing out of the tube.
    pub normal: [f64; 3],
    /// Mean distance of the ring's vertices from its centre.
    pub radius: f64,
    /// Largest distance of a ring vertex from the ring's plane.
    pub planarity: f64,
    /// "opening" (was open and planar), "squared" (was open and ragged,
    /// cut square here), "cap" (was closed, cut open here), "pouch" (a
    /// blind end widening from its tip like a bowl, cut open near its
    /// bottom) or "fold" (the cut across the fold of a double-walled
    /// surface).
    pub kind: String,
    /// Ring vertices in order (following the faces' orientation).
    pub ring: Vec<u32>,
}
