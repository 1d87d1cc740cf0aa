//! Triangle meshes: the one mesh type of the workspace.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Similarity3, Vector3};

use crate::error::{Error, Result, memory_path};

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

impl TriangleMesh {
    /// A mesh from vertices and faces, checked with [`TriangleMesh::validate`].
    pub fn new(vertices: Vec<Point3<f64>>, faces: Vec<[u32; 3]>) -> Result<Self> {
        let mesh = TriangleMesh { vertices, faces };
        mesh.validate()?;
        Ok(mesh)
    }

    /// Checks that there is at least one face, every index is in range and every vertex is finite.
    pub fn validate(&self) -> Result<()> {
        self.validate_named(&memory_path())
    }

    /// [`TriangleMesh::validate`] with `path` named in the error.
    pub(crate) fn validate_named(&self, path: &Path) -> Result<()> {
        if self.faces.is_empty() {
            return Err(Error::Empty {
                path: path.to_path_buf(),
                what: "faces",
            });
        }
        check_finite(path, "vertex", &self.vertices)?;
        let n = self.vertices.len();
        for (f, face) in self.faces.iter().enumerate() {
            for &i in face {
                if i as usize >= n {
                    return Err(Error::FaceIndexOutOfRange {
                        path: path.to_path_buf(),
                        face: f,
                        index: i64::from(i),
                        n_vertices: n,
                    });
                }
            }
        }
        Ok(())
    }

    /// The three corners of face `f`.
    ///
    /// Panics if `f` or one of its indices is out of range (a broken invariant after [`TriangleMesh::validate`]).
    #[inline]
    pub fn triangle(&self, f: usize) -> [Point3<f64>; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Area-weighted normal of face `f`: `(b − a) × (c − a) / 2`, length = area.
    #[inline]
    pub fn face_area_normal(&self, f: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(&(c - a)) * 0.5
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| self.face_area_normal(f).norm())
            .sum()
    }

    /// Enclosed volume by the divergence theorem (positive for outward-oriented closed meshes).
    pub fn signed_volume(&self) -> f64 {
        (0..self.faces.len())
            .map(|f| {
                let [a, b, c] = self.triangle(f);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum()
    }

    /// Axis-aligned bounding box `(min, max)` of the vertices, `None` without vertices.
    pub fn bounding_box(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        bounding_box(&self.vertices)
    }

    /// The mesh with every vertex mapped by `b_from_a` (the mesh must be in frame `a`).
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> TriangleMesh {
        TriangleMesh {
            vertices: self.vertices.iter().map(|p| b_from_a * p).collect(),
            faces: self.faces.clone(),
        }
    }

    /// The mesh with every vertex mapped by the similarity `b_from_a` (positive scale keeps the orientation).
    pub fn transformed_similarity(&self, b_from_a: &Similarity3<f64>) -> TriangleMesh {
        TriangleMesh {
            vertices: self.vertices.iter().map(|p| b_from_a * p).collect(),
            faces: self.faces.clone(),
        }
    }

    /// Appends `other` (its indices shifted), e.g. to put an object and a table into one scene.
    pub fn append(&mut self, other: &TriangleMesh) {
        let offset = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.faces.extend(
            other
                .faces
                .iter()
                .map(|f| [f[0] + offset, f[1] + offset, f[2] + offset]),
        );
    }

    /// The mesh with every face's orientation reversed.
    pub fn flipped(&self) -> TriangleMesh {
        TriangleMesh {
            vertices: self.vertices.clone(),
            faces: self.faces.iter().map(|f| [f[0], f[2], f[1]]).collect(),
        }
    }

    /// An axis-aligned box centred at the origin with the given half extents (12 outward faces).
    pub fn cuboid(half_extents: Vector3<f64>) -> TriangleMesh {
        let h = half_extents;
        let vertices = (0..8)
            .map(|i| {
                Point3::new(
                    if i & 1 == 0 { -h.x } else { h.x },
                    if i & 2 == 0 { -h.y } else { h.y },
                    if i & 4 == 0 { -h.z } else { h.z },
                )
            })
            .collect();
        // Quads as (v0, v1, v2, v3) counter-clockwise from outside.
        let quads: [[u32; 4]; 6] = [
            [0, 2, 3, 1], // z = -h
            [4, 5, 7, 6], // z = +h
            [0, 1, 5, 4], // y = -h
            [2, 6, 7, 3], // y = +h
            [0, 4, 6, 2], // x = -h
            [1, 3, 7, 5], // x = +h
        ];
        let faces = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        TriangleMesh { vertices, faces }
    }

    /// An icosphere of `radius` at the origin: an icosahedron subdivided `subdivisions` times,
    /// vertices projected onto the sphere (`20 · 4^subdivisions` faces, outward).
    pub fn icosphere(radius: f64, subdivisions: u32) -> TriangleMesh {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let mut vertices: Vec<Point3<f64>> = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ]
        .iter()
        .map(|v| Point3::from(Vector3::from(*v).normalize()))
        .collect();
        let mut faces: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut midpoint = std::collections::HashMap::new();
            let mut mid = |a: u32, b: u32, vertices: &mut Vec<Point3<f64>>| -> u32 {
                let key = (a.min(b), a.max(b));
                *midpoint.entry(key).or_insert_with(|| {
                    let m = (vertices[a as usize].coords + vertices[b as usize].coords).normalize();
                    vertices.push(Point3::from(m));
                    (vertices.len() - 1) as u32
                })
            };
            let mut next = Vec::with_capacity(faces.len() * 4);
            for &[a, b, c] in &faces {
                let ab = mid(a, b, &mut vertices);
                let bc = mid(b, c, &mut vertices);
                let ca = mid(c, a, &mut vertices);
                next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            faces = next;
        }
        for v in &mut vertices {
            v.coords *= radius;
        }
        TriangleMesh { vertices, faces }
    }

    /// A torus around the z axis: tube of radius `minor` around a circle of radius `major`,
    /// `n_major × n_minor` quads split in two (outward).
    pub fn torus(major: f64, minor: f64, n_major: u32, n_minor: u32) -> TriangleMesh {
        let mut vertices = Vec::with_capacity((n_major * n_minor) as usize);
        for i in 0..n_major {
            let u = std::f64::consts::TAU * f64::from(i) / f64::from(n_major);
            for j in 0..n_minor {
                let v = std::f64::consts::TAU * f64::from(j) / f64::from(n_minor);
                let r = major + minor * v.cos();
                vertices.push(Point3::new(r * u.cos(), r * u.sin(), minor * v.sin()));
            }
        }
        let idx = |i: u32, j: u32| (i % n_major) * n_minor + (j % n_minor);
        let mut faces = Vec::with_capacity((2 * n_major * n_minor) as usize);
        for i in 0..n_major {
            for j in 0..n_minor {
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            }
        }
        TriangleMesh { vertices, faces }
    }
}

/// Axis-aligned bounding box `(min, max)` of points, `None` when empty.
pub(crate) fn bounding_box(points: &[Point3<f64>]) -> Option<(Point3<f64>, Point3<f64>)> {
    let first = *points.first()?;
    Some(
        points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
    )
}

/// Fails on the first non-finite point.
pub(crate) fn check_finite(path: &Path, what: &'static str, points: &[Point3<f64>]) -> Result<()> {
    for (index, p) in points.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(Error::NonFinite {
                path: path.to_path_buf(),
                what,
                index,
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
    }
    Ok(())
}
