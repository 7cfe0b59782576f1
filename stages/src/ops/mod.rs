//! Surface operations more than one stage uses: cutting along a plane's
//! contour, filling holes, isotropic remeshing, untangling crumples.
//! A stage imports these, never another stage.

pub mod cut;
pub mod holes;
pub mod remesh;
pub mod untangle;
