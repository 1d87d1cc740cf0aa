//! Triangle meshes: the one mesh type of the workspace.

use nalgebra::Point3;

/// An indexed triangle mesh in `f64`, counter-clockwise faces seen from outside.
///
/// Units are whatever the source file used; [`crate`] functions that need metres or the
/// unit sphere say so.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices`, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
}
