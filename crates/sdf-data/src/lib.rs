//! Meshes and point clouds in; exact signed distances, samples, partial depth views and
//! procedural object categories out.
//!
//! The principal type in this crate is [`TriangleMesh`]; checked by [`WatertightMesh::new`] it
//! feeds [`MeshSdf`], the exact signed distance (negative inside).
//!
//! ```
//! use nalgebra::{Point3, Vector3};
//! use sdf_data::{MeshSdf, TriangleMesh, WatertightMesh};
//!
//! let cube = WatertightMesh::new(TriangleMesh::cuboid(Vector3::new(0.5, 0.5, 0.5)))?;
//! let sdf = MeshSdf::new(&cube);
//! let d = sdf.signed_distances(&[Point3::origin(), Point3::new(1.5, 0.0, 0.0)]);
//! assert!((d[0] + 0.5).abs() < 1e-12 && (d[1] - 1.0).abs() < 1e-12);
//! # Ok::<(), sdf_data::Error>(())
//! ```

mod bvh;
mod camera;
mod error;
mod mesh;
mod mesh_io;
mod procedural;
mod sdf;
mod watertight;

pub use crate::camera::{
    DepthCamera, DepthImage, DepthNoise, Intrinsics, PartialView, Scene, table_box,
};
pub use crate::error::{Error, Result};
pub use crate::mesh::TriangleMesh;
pub use crate::mesh_io::{MeshFormat, read_mesh, read_mesh_bytes, write_atomic, write_mesh};
pub use crate::procedural::{
    BasketParams, BottleParams, BowlParams, BoxParams, CanParams, Category, CupParams,
    CylinderParams, HandleParams, HandleShape, KettleParams, MugParams, PRIMITIVE_UNIT_M, PanParams,
    Params, PartKind, PotParams, ProceduralObject, cuboid_training_set, generate,
};
pub use crate::sdf::{MeshSdf, SdfSample, SignRule, signed_distances};
pub use crate::watertight::{EdgeDefects, WatertightMesh, check_watertight, edge_defects};
