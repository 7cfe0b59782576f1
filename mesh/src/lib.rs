//! The meshes the pipeline exchanges, and their files.
//!
//! - [`surface::Surface`] (vertices, triangles, a group per face) and its
//!   lossless binary codec; [`msh::TetMesh`] (tetrahedra, tags, gmsh's
//!   `.msh`), [`curve::Curve`] (a sampled centreline) and polylines,
//!   [`ends::TubeEnd`] (an opened tube's end ring);
//! - topology: edge maps, boundary loops, components, neighbours;
//! - spatial queries: the BVH of a surface and its self-intersections;
//! - the surface file formats (STL, legacy VTK and VTK 9, VTP, OBJ, PLY),
//!   and the case mesh's ([`case::CaseMesh`]: gmsh `.msh`, VTU, XDMF,
//!   DOLFIN XML);
//! - idealised sample tubes with analytic centrelines, for the embedded
//!   cases and the tests.
//!
//! Nothing here knows about stages, physics or the command line.

pub mod case;
pub mod choice;
pub mod curve;
pub mod ends;
pub mod intersect;
pub mod io;
pub mod manifest;
pub mod material;
pub mod msh;
pub mod samples;
pub mod surface;
pub mod topology;
pub mod xdmf;

pub use surface::Surface;
