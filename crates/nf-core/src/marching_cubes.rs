//! Iso-surface extraction from a scalar field sampled on a regular grid (a reconstructed SDF to a mesh).
//!
//! The algorithm is marching tetrahedra, the table-free member of the marching-cubes family
//! (Lorensen and Cline 1987; tetrahedral variant after Doi and Koide 1991), chosen over classic marching
//! cubes and surface nets because its output is closed *by construction*:
//!
//! - every grid cube is split into the six tetrahedra of the Freudenthal (Kuhn) triangulation, which
//!   splits each cube face along the same diagonal as the neighbouring cube does, so the tetrahedra of
//!   the whole grid form one conforming triangulation;
//! - inside one tetrahedron the field is interpolated linearly, so its level set is one triangle or one
//!   quad (two triangles) with no ambiguous cases (classic marching cubes must resolve ambiguous faces
//!   consistently between cubes or it leaves holes; surface nets can join four faces at one edge on a
//!   checkerboard face);
//! - a vertex is created once per crossed grid edge and shared by every tetrahedron around that edge.
//!
//! Hence every mesh edge that does not lie on the grid's boundary is shared by exactly two triangles,
//! with opposite directions: whenever the field is at or above the iso value on the whole boundary of
//! the grid (an SDF whose zero set lies strictly inside the bounds), the mesh is closed and
//! consistently oriented.
//! Vertices lie on grid edges at the linearly interpolated crossing, so for a smooth field the distance
//! of a vertex to the true surface is O(h²) in the grid spacing h.
//! The price against marching cubes is about twice as many (and less regular) triangles.
//!
//! Conventions: *inside* is `value < iso` (negative SDF), *outside* is `value >= iso`; triangles are
//! counter-clockwise seen from outside, i.e. their normals point towards increasing field values
//! (outward for an SDF). A node exactly at the iso value counts as outside, which may produce
//! zero-area triangles but never breaks the edge pairing.
//!
//! The entry point is [`extract_isosurface`] on a [`ScalarGrid`].

use std::collections::HashMap;

/// Errors of grid construction and iso-surface extraction; messages carry the offending data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// A grid needs at least two nodes along each axis.
    #[error("grid dims {dims:?} need at least 2 nodes per axis")]
    TooFewNodes {
        /// The requested node counts.
        dims: [usize; 3],
    },
    /// The bounds are not finite or not strictly increasing.
    #[error("grid bounds min {min:?} max {max:?} must be finite with min < max on every axis")]
    BadBounds {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
    },
    /// The number of values does not match the node count.
    #[error("grid dims {dims:?} need {expected} values, got {found}")]
    WrongLength {
        /// The node counts.
        dims: [usize; 3],
        /// `dims[0] * dims[1] * dims[2]`.
        expected: usize,
        /// Values supplied.
        found: usize,
    },
    /// A sampled value is NaN or infinite.
    #[error("grid value at node {node:?} (point {point:?}) is {value}, not a finite number")]
    NonFinite {
        /// Node index `(i, j, k)`.
        node: [usize; 3],
        /// Its position.
        point: [f64; 3],
        /// The value.
        value: f32,
    },
    /// The iso value is NaN or infinite.
    #[error("iso value {iso} is not a finite number")]
    NonFiniteIso {
        /// The iso value.
        iso: f32,
    },
    /// The mesh would have more vertices than `u32` indices can address.
    #[error("the surface needs more than {max} vertices; use a coarser grid", max = u32::MAX)]
    TooManyVertices,
}

/// A scalar field sampled at the nodes of a regular axis-aligned grid, all values finite.
///
/// Node `(i, j, k)` sits at `min + (i, j, k) ⊙ spacing` with `spacing = (max − min) / (dims − 1)`,
/// and its value is `values[i + dims[0] * (j + dims[1] * k)]` (x fastest, then y, then z).
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarGrid {
    dims: [usize; 3],
    min: [f64; 3],
    max: [f64; 3],
    values: Vec<f32>,
}

impl ScalarGrid {
    /// A grid from precomputed values in the documented order (x fastest).
    pub fn new(
        values: Vec<f32>,
        dims: [usize; 3],
        min: [f64; 3],
        max: [f64; 3],
    ) -> Result<Self, GridError> {
        check_layout(dims, min, max)?;
        let expected = dims[0] * dims[1] * dims[2];
        if values.len() != expected {
            return Err(GridError::WrongLength {
                dims,
                expected,
                found: values.len(),
            });
        }
        let grid = Self {
            dims,
            min,
            max,
            values,
        };
        if let Some(n) = grid.values.iter().position(|v| !v.is_finite()) {
            let node = grid.node_of(n);
            return Err(GridError::NonFinite {
                node,
                point: grid.point(node),
                value: grid.values[n],
            });
        }
        Ok(grid)
    }

    /// Samples `field` at every node, one point at a time.
    pub fn from_fn(
        dims: [usize; 3],
        min: [f64; 3],
        max: [f64; 3],
        mut field: impl FnMut([f64; 3]) -> f32,
    ) -> Result<Self, GridError> {
        Self::from_batch_fn(dims, min, max, |points| {
            points.iter().map(|&p| field(p)).collect()
        })
    }

    /// Samples `field` one z-slice at a time: each call receives the `dims[0] * dims[1]` points of one
    /// slice (x fastest) and must return one value per point. This suits neural fields, which are
    /// evaluated in batches.
    pub fn from_batch_fn(
        dims: [usize; 3],
        min: [f64; 3],
        max: [f64; 3],
        mut field: impl FnMut(&[[f64; 3]]) -> Vec<f32>,
    ) -> Result<Self, GridError> {
        check_layout(dims, min, max)?;
        let layout = Self {
            dims,
            min,
            max,
            values: Vec::new(),
        };
        let slice = dims[0] * dims[1];
        let mut values = Vec::with_capacity(slice * dims[2]);
        let mut points = Vec::with_capacity(slice);
        for k in 0..dims[2] {
            points.clear();
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    points.push(layout.point([i, j, k]));
                }
            }
            let out = field(&points);
            if out.len() != slice {
                return Err(GridError::WrongLength {
                    dims: [dims[0], dims[1], 1],
                    expected: slice,
                    found: out.len(),
                });
            }
            values.extend_from_slice(&out);
        }
        Self::new(values, dims, min, max)
    }

    /// Node counts along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Lower corner (the position of node `(0, 0, 0)`).
    pub fn min(&self) -> [f64; 3] {
        self.min
    }

    /// Upper corner (the position of the last node).
    pub fn max(&self) -> [f64; 3] {
        self.max
    }

    /// Distance between neighbouring nodes along each axis.
    pub fn spacing(&self) -> [f64; 3] {
        std::array::from_fn(|a| (self.max[a] - self.min[a]) / (self.dims[a] - 1) as f64)
    }

    /// All values, x fastest.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Position of node `(i, j, k)`.
    pub fn point(&self, node: [usize; 3]) -> [f64; 3] {
        let h = self.spacing();
        std::array::from_fn(|a| {
            if node[a] + 1 == self.dims[a] {
                self.max[a] // exact at the upper bound, not min + (n-1)·h rounded
            } else {
                self.min[a] + node[a] as f64 * h[a]
            }
        })
    }

    fn node_of(&self, n: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        [n % nx, (n / nx) % ny, n / (nx * ny)]
    }
}

fn check_layout(dims: [usize; 3], min: [f64; 3], max: [f64; 3]) -> Result<(), GridError> {
    if dims.iter().any(|&d| d < 2) {
        return Err(GridError::TooFewNodes { dims });
    }
    let ok = (0..3).all(|a| min[a].is_finite() && max[a].is_finite() && min[a] < max[a]);
    if !ok {
        return Err(GridError::BadBounds { min, max });
    }
    Ok(())
}

/// A triangle mesh: vertex positions (same frame and units as the grid) and faces indexing them,
/// counter-clockwise seen from outside (the side of larger field values).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IsoMesh {
    /// Vertex positions.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles, as indices into `vertices`.
    pub faces: Vec<[u32; 3]>,
}

impl IsoMesh {
    /// Signed enclosed volume, Σ a·(b×c)/6 over the faces: the enclosed volume for a closed
    /// outward-oriented mesh (negative if inward).
    pub fn signed_volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize]);
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| norm(self.face_normal_scaled(f)) / 2.0)
            .sum()
    }

    /// `(b − a) × (c − a)` of a face: its normal, with length twice its area.
    fn face_normal_scaled(&self, f: &[u32; 3]) -> [f64; 3] {
        let [a, b, c] = f.map(|i| self.vertices[i as usize]);
        cross(sub(b, a), sub(c, a))
    }
}

/// The six tetrahedra of the Freudenthal triangulation of the unit cube: one per axis permutation,
/// each the monotone path (0,0,0) → +e_p0 → +e_p1 → +e_p2 = (1,1,1). Corners as bit masks (x = 1, y = 2, z = 4).
const TETS: [[u8; 4]; 6] = {
    const PERMS: [[u8; 3]; 6] = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut tets = [[0u8; 4]; 6];
    let mut t = 0;
    while t < 6 {
        let p = PERMS[t];
        let v1 = 1 << p[0];
        let v2 = v1 | (1 << p[1]);
        tets[t] = [0, v1, v2, 7];
        t += 1;
    }
    tets
};

/// Extracts the surface `field = iso` from `grid` as a triangle mesh (see the module docs for the
/// algorithm, the inside/outside convention and the closedness guarantee).
pub fn extract_isosurface(grid: &ScalarGrid, iso: f32) -> Result<IsoMesh, GridError> {
    if !iso.is_finite() {
        return Err(GridError::NonFiniteIso { iso });
    }
    let [nx, ny, nz] = grid.dims;
    let index = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
    let mut mesh = IsoMesh::default();
    let mut edge_vertex: HashMap<(usize, usize), u32> = HashMap::new();

    // The vertex on the grid edge between nodes `a` and `b` (one inside, one outside), created once.
    let mut vertex_on = |a: usize, b: usize, mesh: &mut IsoMesh| -> Result<u32, GridError> {
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        if let Some(&v) = edge_vertex.get(&(a, b)) {
            return Ok(v);
        }
        let (fa, fb) = (f64::from(grid.values[a]), f64::from(grid.values[b]));
        // fa and fb lie on different sides of iso, so fb != fa and t ∈ [0, 1].
        let t = ((f64::from(iso) - fa) / (fb - fa)).clamp(0.0, 1.0);
        let (pa, pb) = (grid.point(grid.node_of(a)), grid.point(grid.node_of(b)));
        let id = u32::try_from(mesh.vertices.len()).map_err(|_| GridError::TooManyVertices)?;
        mesh.vertices
            .push(std::array::from_fn(|d| pa[d] + t * (pb[d] - pa[d])));
        edge_vertex.insert((a, b), id);
        Ok(id)
    };

    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let corner = |m: u8| {
                    let (di, dj, dk) = (
                        usize::from(m & 1),
                        usize::from((m >> 1) & 1),
                        usize::from((m >> 2) & 1),
                    );
                    (
                        index(i + di, j + dj, k + dk),
                        [di as i64, dj as i64, dk as i64],
                    )
                };
                let inside_mask = (0u8..8).fold(0u8, |acc, m| {
                    acc | (u8::from(grid.values[corner(m).0] < iso) << m)
                });
                if inside_mask == 0 || inside_mask == 0xff {
                    continue;
                }
                for tet in TETS {
                    let nodes = tet.map(corner);
                    let inside: Vec<usize> =
                        (0..4).filter(|&v| inside_mask >> tet[v] & 1 == 1).collect();
                    let outside: Vec<usize> =
                        (0..4).filter(|&v| inside_mask >> tet[v] & 1 == 0).collect();
                    // Polygons as lists of crossed edges (inside vertex, outside vertex), in cyclic order.
                    let polygon: Vec<(usize, usize)> = match (inside.as_slice(), outside.as_slice())
                    {
                        ([a], [b, c, d]) => vec![(*a, *b), (*a, *c), (*a, *d)],
                        ([b, c, d], [a]) => vec![(*b, *a), (*c, *a), (*d, *a)],
                        ([a, b], [c, d]) => vec![(*a, *c), (*a, *d), (*b, *d), (*b, *c)],
                        _ => continue,
                    };
                    // Orientation from the edge midpoints in doubled lattice coordinates (exact integers):
                    // the polygon through the midpoints crosses the same edges in the same order as the
                    // interpolated one, and its normal must point from the inside to the outside corners.
                    let mid = |(a, b): (usize, usize)| -> [i64; 3] {
                        std::array::from_fn(|d| nodes[a].1[d] + nodes[b].1[d])
                    };
                    let m: Vec<[i64; 3]> = polygon.iter().map(|&e| mid(e)).collect();
                    let normal = cross_i(sub_i(m[1], m[0]), sub_i(m[2], m[0]));
                    let centroid = |set: &[usize]| -> [i64; 3] {
                        // Scaled by 12 so the mean over 1, 2 or 3 corners stays an integer.
                        std::array::from_fn(|d| {
                            set.iter().map(|&v| nodes[v].1[d]).sum::<i64>() * 12 / set.len() as i64
                        })
                    };
                    let towards_out = sub_i(centroid(&outside), centroid(&inside));
                    let flip = dot_i(normal, towards_out) < 0;
                    let mut ids = Vec::with_capacity(polygon.len());
                    for &(a, b) in &polygon {
                        ids.push(vertex_on(nodes[a].0, nodes[b].0, &mut mesh)?);
                    }
                    let mut push = |x: u32, y: u32, z: u32| {
                        mesh.faces.push(if flip { [x, z, y] } else { [x, y, z] });
                    };
                    push(ids[0], ids[1], ids[2]);
                    if ids.len() == 4 {
                        push(ids[0], ids[2], ids[3]);
                    }
                }
            }
        }
    }
    Ok(mesh)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn sub_i(a: [i64; 3], b: [i64; 3]) -> [i64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot_i(a: [i64; 3], b: [i64; 3]) -> i64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross_i(a: [i64; 3], b: [i64; 3]) -> [i64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::f64::consts::PI;

    const CENTER: [f64; 3] = [0.05, -0.03, 0.02];

    fn sphere_sdf(r: f64) -> impl Fn([f64; 3]) -> f32 {
        move |p| (norm(sub(p, CENTER)) - r) as f32
    }

    fn cube_grid(n: usize, field: impl Fn([f64; 3]) -> f32) -> ScalarGrid {
        ScalarGrid::from_fn([n; 3], [-1.0; 3], [1.0; 3], field).unwrap()
    }

    /// Directed edge counts: a closed, consistently oriented mesh has every directed edge once and its
    /// reverse once. Returns (number of undirected edges, number of edges violating that).
    fn edge_pairing(mesh: &IsoMesh) -> (usize, usize) {
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &mesh.faces {
            for e in 0..3 {
                *directed.entry((f[e], f[(e + 1) % 3])).or_default() += 1;
            }
        }
        let bad = directed
            .iter()
            .filter(|&(&(a, b), &n)| n != 1 || directed.get(&(b, a)) != Some(&1))
            .count();
        (directed.len() / 2, bad)
    }

    #[test]
    fn sphere_is_accurate_closed_and_outward() {
        let r = 0.6;
        let n = 33;
        let mesh = extract_isosurface(&cube_grid(n, sphere_sdf(r)), 0.0).unwrap();
        assert!(mesh.faces.len() > 1000);
        let h = 2.0 / (n - 1) as f64;

        // Distance to the sphere. Linear interpolation along an edge of length L ≤ √3·h of a function
        // whose second derivative along the edge is at most 1/ρ (ρ ≥ r − √3·h, the Hessian of |x| is
        // (I − x̂x̂ᵀ)/|x|) errs by at most L²/(8ρ) in value; the SDF is 1-Lipschitz, so that bounds the
        // distance too (plus f32 rounding of the samples).
        let bound = 3.0 * h * h / (8.0 * (r - 3f64.sqrt() * h)) + 1e-6;
        let worst = mesh
            .vertices
            .iter()
            .map(|&v| (norm(sub(v, CENTER)) - r).abs())
            .fold(0.0, f64::max);
        assert!(worst <= bound, "worst distance {worst} > bound {bound}");
        assert!(bound < 0.1 * h);

        let (n_edges, bad) = edge_pairing(&mesh);
        assert_eq!(bad, 0, "edges not shared by exactly two opposite faces");
        // Euler characteristic of a sphere.
        let chi = mesh.vertices.len() as i64 - n_edges as i64 + mesh.faces.len() as i64;
        assert_eq!(chi, 2);

        // Every non-degenerate face points away from the centre.
        for f in &mesh.faces {
            let nrm = mesh.face_normal_scaled(f);
            if norm(nrm) > 1e-12 {
                let [a, b, c] = f.map(|i| mesh.vertices[i as usize]);
                let centroid: [f64; 3] = std::array::from_fn(|d| (a[d] + b[d] + c[d]) / 3.0);
                assert!(dot(nrm, sub(centroid, CENTER)) > 0.0, "inward face {f:?}");
            }
        }

        let volume = 4.0 / 3.0 * PI * r.powi(3);
        let area = 4.0 * PI * r * r;
        let dv = (mesh.signed_volume() - volume).abs() / volume;
        let da = (mesh.area() - area).abs() / area;
        assert!(dv < 0.01, "volume error {dv}");
        assert!(da < 0.02, "area error {da}");

        // Convergence: halving the resolution makes both errors larger.
        let coarse = extract_isosurface(&cube_grid(17, sphere_sdf(r)), 0.0).unwrap();
        let dv_coarse = (coarse.signed_volume() - volume).abs() / volume;
        let da_coarse = (coarse.area() - area).abs() / area;
        assert!(
            dv_coarse > dv && da_coarse > da,
            "{dv_coarse} {dv} {da_coarse} {da}"
        );
    }

    #[test]
    fn torus_has_genus_one_and_its_volume() {
        let (big, small) = (0.55, 0.25);
        let torus = |p: [f64; 3]| {
            let q = (p[0] * p[0] + p[1] * p[1]).sqrt() - big;
            ((q * q + p[2] * p[2]).sqrt() - small) as f32
        };
        let mesh = extract_isosurface(&cube_grid(41, torus), 0.0).unwrap();
        let (n_edges, bad) = edge_pairing(&mesh);
        assert_eq!(bad, 0);
        let chi = mesh.vertices.len() as i64 - n_edges as i64 + mesh.faces.len() as i64;
        assert_eq!(chi, 0, "a torus has Euler characteristic 0");
        let volume = 2.0 * PI * PI * big * small * small;
        let dv = (mesh.signed_volume() - volume).abs() / volume;
        assert!(dv < 0.02, "torus volume error {dv}");
    }

    #[test]
    fn plane_is_exact_and_open_at_the_boundary() {
        // A linear field is reproduced exactly by linear interpolation: every vertex lies on the plane,
        // and the area is that of the grid's cross-section.
        let grid = ScalarGrid::from_fn([9, 7, 5], [-1.0, -0.5, 0.0], [1.0, 0.5, 2.0], |p| {
            (p[0] - 0.3) as f32
        })
        .unwrap();
        let mesh = extract_isosurface(&grid, 0.0).unwrap();
        for v in &mesh.vertices {
            assert!((v[0] - 0.3).abs() < 1e-6, "{v:?}");
        }
        assert!((mesh.area() - 1.0 * 2.0).abs() < 1e-5, "{}", mesh.area());
        for f in &mesh.faces {
            let nrm = mesh.face_normal_scaled(f);
            assert!(nrm[0] > 0.0, "normal points to increasing x");
        }
        let (_, bad) = edge_pairing(&mesh);
        assert!(
            bad > 0,
            "a surface cut by the grid boundary has boundary edges"
        );
    }

    #[test]
    fn iso_value_shifts_the_surface() {
        // The sphere of radius 0.4 as the 0.1-level set of the SDF of radius 0.3, and of |x − c|² (not an SDF).
        let mesh = extract_isosurface(&cube_grid(25, sphere_sdf(0.3)), 0.1).unwrap();
        let h = 2.0 / 24.0;
        for v in &mesh.vertices {
            assert!((norm(sub(v.to_owned(), CENTER)) - 0.4).abs() < 0.1 * h);
        }
        // |x − c|² is convex, so its linear interpolant along an edge lies above it: every crossing of
        // the interpolant with 0.16 is at or inside the true sphere of radius 0.4, and the value error
        // is at most L²/4 (L ≤ √3·h, second derivative 2), i.e. at most 3h²/(4·0.4) in radius.
        let squared = |p: [f64; 3]| dot(sub(p, CENTER), sub(p, CENTER)) as f32;
        let mesh = extract_isosurface(&cube_grid(25, squared), 0.16).unwrap();
        let bound = 3.0 * h * h / (4.0 * 0.4);
        for v in &mesh.vertices {
            let r = norm(sub(*v, CENTER));
            assert!(
                r <= 0.4 + 1e-6 && 0.4 - r <= bound,
                "radius {r}, bound {bound}"
            );
        }
        assert!(mesh.signed_volume() < 4.0 / 3.0 * PI * 0.4f64.powi(3));
    }

    #[test]
    fn empty_when_the_surface_is_absent() {
        for c in [-1.0, 1.0] {
            let mesh = extract_isosurface(&cube_grid(5, |_| c), 0.0).unwrap();
            assert!(mesh.vertices.is_empty() && mesh.faces.is_empty());
        }
    }

    #[test]
    fn batch_sampling_visits_nodes_in_the_documented_order() {
        let dims = [4, 3, 5];
        let f = |p: [f64; 3]| (p[0] + 10.0 * p[1] + 100.0 * p[2]) as f32;
        let mut calls = 0;
        let grid = ScalarGrid::from_batch_fn(dims, [0.0; 3], [3.0, 2.0, 4.0], |pts| {
            calls += 1;
            pts.iter().map(|&p| f(p)).collect()
        })
        .unwrap();
        assert_eq!(calls, 5);
        for k in 0..5 {
            for j in 0..3 {
                for i in 0..4 {
                    let expected = i as f32 + 10.0 * j as f32 + 100.0 * k as f32;
                    assert_eq!(grid.values()[i + 4 * (j + 3 * k)], expected);
                }
            }
        }
        assert_eq!(grid.spacing(), [1.0; 3]);
    }

    #[test]
    fn bad_input_is_refused_with_the_data() {
        let ok = [0.0; 8];
        assert_eq!(
            ScalarGrid::new(ok.to_vec(), [2, 2, 1], [0.0; 3], [1.0; 3]).unwrap_err(),
            GridError::TooFewNodes { dims: [2, 2, 1] }
        );
        assert!(matches!(
            ScalarGrid::new(ok.to_vec(), [2; 3], [0.0; 3], [1.0, 0.0, 1.0]).unwrap_err(),
            GridError::BadBounds { .. }
        ));
        assert!(matches!(
            ScalarGrid::new(ok.to_vec(), [2; 3], [0.0; 3], [f64::NAN, 1.0, 1.0]).unwrap_err(),
            GridError::BadBounds { .. }
        ));
        assert_eq!(
            ScalarGrid::new(vec![0.0; 7], [2; 3], [0.0; 3], [1.0; 3]).unwrap_err(),
            GridError::WrongLength {
                dims: [2; 3],
                expected: 8,
                found: 7
            }
        );
        let err = ScalarGrid::from_fn([3; 3], [0.0; 3], [2.0; 3], |p| {
            if p == [2.0, 1.0, 0.0] { f32::NAN } else { 1.0 }
        })
        .unwrap_err();
        match err {
            GridError::NonFinite { node, point, .. } => {
                assert_eq!(node, [2, 1, 0]);
                assert_eq!(point, [2.0, 1.0, 0.0]);
            }
            e => panic!("{e}"),
        }
        let err = ScalarGrid::from_batch_fn([3; 3], [0.0; 3], [2.0; 3], |_| vec![0.0; 2]);
        assert!(matches!(err, Err(GridError::WrongLength { found: 2, .. })));
        let grid = cube_grid(3, |_| 1.0);
        assert_eq!(
            extract_isosurface(&grid, f32::INFINITY).unwrap_err(),
            GridError::NonFiniteIso { iso: f32::INFINITY }
        );
    }

    #[test]
    fn volume_and_area_of_a_known_mesh() {
        // Unit right tetrahedron, outward: volume 1/6, area 3·(1/2) + √3/2.
        let mesh = IsoMesh {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        };
        assert!((mesh.signed_volume() - 1.0 / 6.0).abs() < 1e-15);
        assert!((mesh.area() - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-15);
    }
}
