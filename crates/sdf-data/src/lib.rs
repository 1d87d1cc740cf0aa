//! Meshes and point clouds in; exact signed distances, samples, partial depth views and
//! procedural object categories out.
//!
//! The principal type in this crate is [`TriangleMesh`].
//!
//! Being filled by the sdf-data issue (#4).

mod mesh;

pub use crate::mesh::TriangleMesh;
