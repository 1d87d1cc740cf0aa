//! Exact signed distance to a triangle mesh, negative inside.
//!
//! Distance: the closest point over all triangles, found through a BVH (exact up to rounding).
//! Sign, two rules:
//! - [`MeshSdf::new`] on a [`WatertightMesh`]: the angle-weighted pseudo-normal of the closest
//!   feature (face, edge or vertex), `sign((p − c)·n)` (Bærentzen & Aanæs 2005), exact on closed,
//!   consistently oriented meshes;
//! - [`MeshSdf::with_winding_number`] on any valid mesh: inside where the generalised winding
//!   number exceeds ½ in magnitude (Jacobson et al. 2013), which stays correct away from holes
//!   and self-intersections of real-world meshes; the magnitude makes it independent of the
//!   faces' orientation (an inward-oriented closed mesh has winding number −1 inside).

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use crate::bvh::{Bvh, Region};
use crate::error::Result;
use crate::mesh::TriangleMesh;
use crate::watertight::WatertightMesh;

/// Far-field factor of the fast winding number: nodes beyond `BETA` radii use the dipole term.
const BETA: f64 = 2.0;

/// How [`MeshSdf`] decides inside from outside.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignRule {
    /// Angle-weighted pseudo-normals (watertight meshes).
    PseudoNormal,
    /// Generalised winding number of magnitude > ½ (any mesh, either orientation).
    WindingNumber,
}

/// The result of one closest-point query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SdfSample {
    /// Signed distance, negative inside.
    pub distance: f64,
    /// Closest point on the mesh.
    pub closest: Point3<f64>,
    /// Index of the face holding the closest point.
    pub face: u32,
}

/// Pseudo-normals per face: the face's, its three edges' (0 = v0v1, 1 = v1v2, 2 = v2v0) and its three vertices'.
#[derive(Clone, Copy, Debug)]
struct FaceNormals {
    face: Vector3<f64>,
    edges: [Vector3<f64>; 3],
    vertices: [Vector3<f64>; 3],
}

/// A mesh prepared for signed-distance queries (BVH plus sign data).
///
/// The principal query is [`MeshSdf::signed_distances`] (parallel over points).
#[derive(Clone, Debug)]
pub struct MeshSdf {
    bvh: Bvh,
    normals: Vec<FaceNormals>,
    rule: SignRule,
}

impl MeshSdf {
    /// Prepares a watertight mesh; signs come from pseudo-normals.
    pub fn new(mesh: &WatertightMesh) -> Self {
        let m = mesh.mesh();
        MeshSdf {
            bvh: Bvh::new(m),
            normals: pseudo_normals(m),
            rule: SignRule::PseudoNormal,
        }
    }

    /// Prepares any valid mesh (holes allowed); signs come from the generalised winding number.
    pub fn with_winding_number(mesh: &TriangleMesh) -> Result<Self> {
        mesh.validate()?;
        Ok(MeshSdf {
            bvh: Bvh::new(mesh),
            normals: Vec::new(),
            rule: SignRule::WindingNumber,
        })
    }

    /// The sign rule in use.
    pub fn sign_rule(&self) -> SignRule {
        self.rule
    }

    /// Closest point, its face and the signed distance at `p`.
    pub fn sample(&self, p: &Point3<f64>) -> SdfSample {
        self.sample_from(p, &mut None)
    }

    /// [`MeshSdf::sample`] seeded with the previous query's triangle (`hint`, updated).
    fn sample_from(&self, p: &Point3<f64>, hint: &mut Option<u32>) -> SdfSample {
        let c = self.bvh.closest_from(p, *hint);
        *hint = Some(c.slot);
        let d = c.dist2.sqrt();
        let inside = match self.rule {
            SignRule::PseudoNormal => {
                let n = &self.normals[c.face as usize];
                let normal = match c.region {
                    Region::Face => n.face,
                    Region::Edge(k) => n.edges[k as usize],
                    Region::Vertex(k) => n.vertices[k as usize],
                };
                (p - c.point).dot(&normal) < 0.0
            }
            SignRule::WindingNumber => self.bvh.winding_number(p, BETA).abs() > 0.5,
        };
        SdfSample {
            distance: if inside { -d } else { d },
            closest: c.point,
            face: c.face,
        }
    }

    /// Signed distance at `p`, negative inside.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.sample(p).distance
    }

    /// Unsigned distance at `p` (no sign computed).
    pub fn unsigned_distance(&self, p: &Point3<f64>) -> f64 {
        self.bvh.closest(p).dist2.sqrt()
    }

    /// Generalised winding number at `p` (≈ 1 inside, ≈ 0 outside; fast far-field approximation).
    pub fn winding_number(&self, p: &Point3<f64>) -> f64 {
        self.bvh.winding_number(p, BETA)
    }

    /// Signed distances at many points, in parallel on the current rayon pool; same order as `points`.
    ///
    /// Equal to [`MeshSdf::signed_distance`] at each point; queries run in Morton order, each
    /// seeded with its predecessor's triangle, which prunes the search early.
    pub fn signed_distances(&self, points: &[Point3<f64>]) -> Vec<f64> {
        self.samples(points)
            .into_iter()
            .map(|s| s.distance)
            .collect()
    }

    /// [`MeshSdf::sample`] at many points, in parallel; same order as `points`.
    pub fn samples(&self, points: &[Point3<f64>]) -> Vec<SdfSample> {
        let order = morton_order(points);
        let mut sorted: Vec<SdfSample> = order
            .par_chunks(CHUNK)
            .flat_map_iter(|chunk| {
                let mut hint = None;
                chunk
                    .iter()
                    .map(move |&i| self.sample_from(&points[i], &mut hint))
                    .collect::<Vec<_>>()
            })
            .collect();
        // Scatter back to input order.
        let mut out = vec![
            SdfSample {
                distance: 0.0,
                closest: Point3::origin(),
                face: 0,
            };
            points.len()
        ];
        for (s, &i) in sorted.drain(..).zip(&order) {
            out[i] = s;
        }
        out
    }
}

/// Queries per parallel work item of the batch functions.
const CHUNK: usize = 512;

/// Indices of `points` sorted along a Z-order (Morton) curve of their bounding box, 21 bits per axis.
fn morton_order(points: &[Point3<f64>]) -> Vec<usize> {
    fn spread(v: u64) -> u64 {
        // Insert two zero bits between the 21 low bits of `v`.
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        x = (x | x << 2) & 0x1249249249249249;
        x
    }
    let Some((lo, hi)) = crate::mesh::bounding_box(points) else {
        return Vec::new();
    };
    let scale = (hi - lo).map(|e| if e > 0.0 { 2_097_151.0 / e } else { 0.0 });
    let mut keyed: Vec<(u64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // Non-finite coordinates map to cell 0 (`as` saturates NaN to 0); they still get an answer.
            let q = (p - lo).component_mul(&scale).map(|v| v as u64);
            (spread(q.x) | spread(q.y) << 1 | spread(q.z) << 2, i)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Signed distances of `points` to a watertight mesh (builds a [`MeshSdf`] once).
pub fn signed_distances(mesh: &WatertightMesh, points: &[Point3<f64>]) -> Vec<f64> {
    MeshSdf::new(mesh).signed_distances(points)
}

/// Angle-weighted pseudo-normals (Bærentzen & Aanæs 2005) of a watertight mesh.
fn pseudo_normals(mesh: &TriangleMesh) -> Vec<FaceNormals> {
    let nf = mesh.faces.len();
    let face_n: Vec<Vector3<f64>> = (0..nf)
        .map(|f| {
            let an = mesh.face_area_normal(f);
            let l = an.norm();
            if l > 0.0 { an / l } else { Vector3::zeros() }
        })
        .collect();
    let mut vertex_n = vec![Vector3::zeros(); mesh.vertices.len()];
    let mut edge_sum: HashMap<(u32, u32), Vector3<f64>> = HashMap::with_capacity(nf * 3 / 2);
    for (f, face) in mesh.faces.iter().enumerate() {
        let t = mesh.triangle(f);
        for k in 0..3 {
            let e1 = t[(k + 1) % 3] - t[k];
            let e2 = t[(k + 2) % 3] - t[k];
            let denom = e1.norm() * e2.norm();
            let angle = if denom > 0.0 {
                (e1.dot(&e2) / denom).clamp(-1.0, 1.0).acos()
            } else {
                0.0
            };
            vertex_n[face[k] as usize] += face_n[f] * angle;
            let (a, b) = (face[k], face[(k + 1) % 3]);
            *edge_sum
                .entry((a.min(b), a.max(b)))
                .or_insert_with(Vector3::zeros) += face_n[f];
        }
    }
    (0..nf)
        .map(|f| {
            let face = mesh.faces[f];
            let edge = |k: usize| {
                let (a, b) = (face[k], face[(k + 1) % 3]);
                edge_sum[&(a.min(b), a.max(b))]
            };
            FaceNormals {
                face: face_n[f],
                edges: [edge(0), edge(1), edge(2)],
                vertices: [
                    vertex_n[face[0] as usize],
                    vertex_n[face[1] as usize],
                    vertex_n[face[2] as usize],
                ],
            }
        })
        .collect()
}
