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

#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctests;

mod bvh;
mod camera;
mod cloud;
mod cloud_io;
mod dataset;
mod error;
mod local_surface;
mod mesh;
mod mesh_io;
mod normalize;
mod procedural;
mod sampling;
mod scene_cloud;
mod sdf;
mod watertight;

pub use crate::camera::{
    DepthCamera, DepthImage, DepthNoise, Intrinsics, PartialView, Scene, table_box,
};
pub use crate::cloud::{
    CloudDistance, DEGENERATE_RATIO, PointCloud, RadiusOutlierConfig, check_not_degenerate,
    principal_spread, radius_inliers, radius_outlier_removal, voxel_downsample,
};
pub use crate::cloud_io::{
    CloudFormat, LZF_MAX_RATIO, MAX_CLOUD_POINTS, MAX_NPY_HEADER, MAX_PCD_COUNT,
    MAX_PCD_UNCOMPRESSED, PcdEncoding, lzf_decompress, read_cloud, read_cloud_bytes,
    read_cloud_dropping_non_finite, read_npy_points, write_cloud, write_cloud_with,
};
pub use crate::dataset::{
    DATASET_FORMAT_VERSION, DatasetMeta, NormalizationMeta, SdfDataset, read_dataset,
    read_dataset_bytes, write_dataset,
};
pub use crate::error::{Error, Result};
pub use crate::local_surface::{LocalSurface, local_surface, local_surface_with_normals};
pub use crate::mesh::TriangleMesh;
pub use crate::mesh_io::{MeshFormat, read_mesh, read_mesh_bytes, write_atomic, write_mesh};
pub use crate::normalize::{
    normalize_mesh, unit_sphere_transform, unit_sphere_transform_of_points,
};
pub use crate::procedural::{
    BasketParams, BottleParams, BowlParams, BoxParams, CanParams, Category, CupParams,
    CylinderParams, HandleParams, HandleShape, KettleParams, MugParams, PRIMITIVE_UNIT_M,
    PanParams, Params, PartKind, PotParams, ProceduralObject, UnionSdf, cuboid_training_set,
    generate,
};
pub use crate::sampling::{
    SdfSampleSet, SdfSamplingConfig, SurfaceNormals, SurfaceSamples, sample_ball, sample_box,
    sample_near_surface, sample_sdf, sample_surface, vertex_normals,
};
pub use crate::scene_cloud::{TablePlane, TablePlaneConfig, crop_box, remove_table_plane};
pub use crate::sdf::{MeshSdf, SdfSample, SignRule, signed_distances};
pub use crate::watertight::{EdgeDefects, WatertightMesh, check_watertight, edge_defects};
