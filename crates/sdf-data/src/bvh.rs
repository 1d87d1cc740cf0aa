//! A bounding-volume hierarchy over triangles for closest-point queries and the generalised
//! winding number (Jacobson et al. 2013) with the far-field dipole approximation of
//! Barill et al. 2018 ("Fast winding numbers for soups and clouds").
//!
//! Build: binned SAH (Wald 2007), up to `LEAF_SIZE` triangles per leaf.
//!
//! Written here rather than through parry's `TriMesh` because the winding number needs
//! per-node aggregates (area-weighted normal, centroid, radius) that parry's BVH does not carry,
//! and one tree then serves both queries; parry is kept as an independent check in the tests.

use nalgebra::{Point3, Vector3};

use crate::mesh::TriangleMesh;

/// Triangles per leaf.
const LEAF_SIZE: usize = 8;

/// Where on a triangle the closest point lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Region {
    /// Interior of the face.
    Face,
    /// On edge `k`: 0 = (v0, v1), 1 = (v1, v2), 2 = (v2, v0).
    Edge(u8),
    /// On vertex `k` of the face.
    Vertex(u8),
}

/// One node: leaf when `count > 0` (triangles `first .. first + count`), else internal with
/// the left child at `self + 1` and the right child at `first`.
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    first: u32,
    count: u32,
}

/// Far-field data of a node for the winding number.
#[derive(Clone, Copy, Debug)]
struct Dipole {
    /// Σ area · unit normal of the node's triangles.
    area_normal: Vector3<f64>,
    /// Area-weighted centroid.
    centre: Point3<f64>,
    /// Radius around `centre` enclosing the node's box.
    radius: f64,
}

/// The BVH: triangles reordered into leaves, with their original face ids.
#[derive(Clone, Debug)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    dipoles: Vec<Dipole>,
    /// Corners of the reordered triangles.
    tris: Vec<[Point3<f64>; 3]>,
    /// Original face id of each reordered triangle.
    face_ids: Vec<u32>,
    /// Bounding box of each reordered triangle (a cheap lower bound before the exact test).
    tri_boxes: Vec<([f64; 3], [f64; 3])>,
}

/// A traversal stack that lives on the call stack for the usual depths and spills to the heap.
struct SmallStack {
    inline: [(u32, f64); 64],
    len: usize,
    spill: Vec<(u32, f64)>,
}

impl SmallStack {
    #[inline(always)]
    fn new() -> Self {
        SmallStack {
            inline: [(0, 0.0); 64],
            len: 0,
            spill: Vec::new(),
        }
    }

    #[inline(always)]
    fn push(&mut self, v: (u32, f64)) {
        if self.len < self.inline.len() {
            self.inline[self.len] = v;
            self.len += 1;
        } else {
            self.spill.push(v);
        }
    }

    #[inline(always)]
    fn pop(&mut self) -> Option<(u32, f64)> {
        if let Some(v) = self.spill.pop() {
            return Some(v);
        }
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        Some(self.inline[self.len])
    }
}

/// Result of a closest-point query.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Closest {
    pub point: Point3<f64>,
    pub dist2: f64,
    /// Face id in the mesh.
    pub face: u32,
    /// Position in the BVH's triangle order (a hint for [`Bvh::closest_from`]).
    pub slot: u32,
    pub region: Region,
}

#[inline(always)]
fn box_dist2(lo: &[f64; 3], hi: &[f64; 3], p: &Point3<f64>) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        // Branch-free: at most one of the two differences is positive.
        let d = (lo[k] - p[k]).max(0.0) + (p[k] - hi[k]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// Closest point on segment `a b` to `p`, as the parameter `t ∈ [0, 1]`.
#[inline]
fn segment_param(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Closest point on triangle `t` to `p` and its region (Ericson, Real-Time Collision Detection, §5.1.5).
#[inline]
pub(crate) fn closest_on_triangle(p: &Point3<f64>, t: &[Point3<f64>; 3]) -> (Point3<f64>, Region) {
    let [a, b, c] = t;
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (*a, Region::Vertex(0));
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (*b, Region::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, Region::Edge(0));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (*c, Region::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, Region::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, Region::Edge(1));
    }
    let sum = va + vb + vc;
    if sum > 0.0 && sum.is_finite() {
        let v = vb / sum;
        let w = vc / sum;
        return (a + ab * v + ac * w, Region::Face);
    }
    // Degenerate (zero-area) triangle: the closest of its three edges.
    let mut best = (*a, Region::Vertex(0));
    let mut best_d2 = f64::INFINITY;
    for k in 0..3u8 {
        let (s, e) = (&t[k as usize], &t[(k as usize + 1) % 3]);
        let q = s + (e - s) * segment_param(p, s, e);
        let d2 = (p - q).norm_squared();
        if d2 < best_d2 {
            best_d2 = d2;
            best = (q, Region::Edge(k));
        }
    }
    best
}

/// Signed solid angle of triangle `t` seen from `p` (Van Oosterom & Strackee 1983); positive
/// when `p` is behind the counter-clockwise face, `4π` summed over a closed outward mesh around `p`.
#[inline]
pub(crate) fn solid_angle(p: &Point3<f64>, t: &[Point3<f64>; 3]) -> f64 {
    let a = t[0] - p;
    let b = t[1] - p;
    let c = t[2] - p;
    let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
    let num = a.dot(&b.cross(&c));
    let den = la * lb * lc + a.dot(&b) * lc + a.dot(&c) * lb + b.dot(&c) * la;
    2.0 * num.atan2(den)
}

impl Bvh {
    /// Builds the tree (binned SAH splits, median split where SAH finds none).
    ///
    /// `mesh` must be valid ([`TriangleMesh::validate`]).
    pub fn new(mesh: &TriangleMesh) -> Self {
        let n = mesh.faces.len();
        let tris_in: Vec<[Point3<f64>; 3]> = (0..n).map(|f| mesh.triangle(f)).collect();
        let centroids: Vec<Point3<f64>> = tris_in
            .iter()
            .map(|t| Point3::from((t[0].coords + t[1].coords + t[2].coords) / 3.0))
            .collect();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n / LEAF_SIZE + 1);
        build(&mut nodes, &mut order, 0, &tris_in, &centroids);
        let tris: Vec<_> = order.iter().map(|&i| tris_in[i as usize]).collect();
        let tri_boxes = tris
            .iter()
            .map(|t: &[Point3<f64>; 3]| {
                (
                    [0, 1, 2].map(|k| t[0][k].min(t[1][k]).min(t[2][k])),
                    [0, 1, 2].map(|k| t[0][k].max(t[1][k]).max(t[2][k])),
                )
            })
            .collect();
        let mut bvh = Bvh {
            tri_boxes,
            dipoles: Vec::new(),
            nodes,
            tris,
            face_ids: order,
        };
        bvh.dipoles = bvh.compute_dipoles();
        bvh
    }

    fn compute_dipoles(&self) -> Vec<Dipole> {
        let mut out = vec![
            Dipole {
                area_normal: Vector3::zeros(),
                centre: Point3::origin(),
                radius: 0.0,
            };
            self.nodes.len()
        ];
        // Children come after their parent, so a reverse sweep sees children first.
        let mut area = vec![0.0f64; self.nodes.len()];
        for i in (0..self.nodes.len()).rev() {
            let node = self.nodes[i];
            let (an, a, weighted) = if node.count > 0 {
                let mut an = Vector3::zeros();
                let mut a = 0.0;
                let mut weighted = Vector3::zeros();
                for t in &self.tris[node.first as usize..(node.first + node.count) as usize] {
                    let n2 = (t[1] - t[0]).cross(&(t[2] - t[0])) * 0.5;
                    let ar = n2.norm();
                    an += n2;
                    a += ar;
                    weighted += (t[0].coords + t[1].coords + t[2].coords) / 3.0 * ar;
                }
                (an, a, weighted)
            } else {
                let (l, r) = (i + 1, node.first as usize);
                (
                    out[l].area_normal + out[r].area_normal,
                    area[l] + area[r],
                    out[l].centre.coords * area[l] + out[r].centre.coords * area[r],
                )
            };
            let centre = if a > 0.0 {
                Point3::from(weighted / a)
            } else {
                Point3::from((Vector3::from(node.lo) + Vector3::from(node.hi)) * 0.5)
            };
            let mut radius: f64 = 0.0;
            for corner in 0..8 {
                let q = Point3::new(
                    if corner & 1 == 0 {
                        node.lo[0]
                    } else {
                        node.hi[0]
                    },
                    if corner & 2 == 0 {
                        node.lo[1]
                    } else {
                        node.hi[1]
                    },
                    if corner & 4 == 0 {
                        node.lo[2]
                    } else {
                        node.hi[2]
                    },
                );
                radius = radius.max((q - centre).norm());
            }
            area[i] = a;
            out[i] = Dipole {
                area_normal: an,
                centre,
                radius,
            };
        }
        out
    }

    /// The closest point on the mesh to `p`.
    pub fn closest(&self, p: &Point3<f64>) -> Closest {
        self.closest_from(p, None)
    }

    /// The closest point on the mesh to `p`, the search seeded with a previous answer `hint`
    /// (for a nearby query): the distance to the hint's triangle bounds the search from the start.
    pub fn closest_from(&self, p: &Point3<f64>, hint: Option<u32>) -> Closest {
        let mut best = Closest {
            point: *p,
            dist2: f64::INFINITY,
            face: u32::MAX,
            slot: u32::MAX,
            region: Region::Face,
        };
        if let Some(k) = hint {
            let (q, region) = closest_on_triangle(p, &self.tris[k as usize]);
            best = Closest {
                point: q,
                dist2: (p - q).norm_squared(),
                face: k,
                slot: k,
                region,
            };
        }
        // Fixed stack: depth ≤ 64 holds for any tree over < 2^32 triangles built by halving
        // boxes; a deeper (degenerate) tree falls back to a heap stack.
        let mut stack = SmallStack::new();
        let root = &self.nodes[0];
        stack.push((0, box_dist2(&root.lo, &root.hi, p)));
        while let Some((i, d)) = stack.pop() {
            if d >= best.dist2 {
                continue;
            }
            let node = &self.nodes[i as usize];
            if node.count > 0 {
                let start = node.first as usize;
                for k in start..start + node.count as usize {
                    let (blo, bhi) = &self.tri_boxes[k];
                    if box_dist2(blo, bhi, p) >= best.dist2 {
                        continue;
                    }
                    let (q, region) = closest_on_triangle(p, &self.tris[k]);
                    let d2 = (p - q).norm_squared();
                    if d2 < best.dist2 {
                        best = Closest {
                            point: q,
                            dist2: d2,
                            face: k as u32,
                            slot: k as u32,
                            region,
                        };
                    }
                }
            } else {
                let (l, r) = (i + 1, node.first);
                let nl = &self.nodes[l as usize];
                let nr = &self.nodes[r as usize];
                let dl = box_dist2(&nl.lo, &nl.hi, p);
                let dr = box_dist2(&nr.lo, &nr.hi, p);
                // Push the farther child first so the nearer one is searched first.
                if dl < dr {
                    if dr < best.dist2 {
                        stack.push((r, dr));
                    }
                    if dl < best.dist2 {
                        stack.push((l, dl));
                    }
                } else {
                    if dl < best.dist2 {
                        stack.push((l, dl));
                    }
                    if dr < best.dist2 {
                        stack.push((r, dr));
                    }
                }
            }
        }
        // Callers want the mesh's face id; `slot` stays as a hint for the next query.
        best.face = self.face_ids[best.slot as usize];
        best
    }

    /// Generalised winding number at `p`: ≈ 1 inside a closed outward surface, ≈ 0 outside.
    ///
    /// Nodes farther than `beta` times their radius are replaced by a dipole (first-order
    /// far-field term); `beta = ∞` gives the exact sum over all triangles.
    pub fn winding_number(&self, p: &Point3<f64>, beta: f64) -> f64 {
        let mut total = 0.0;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(i) = stack.pop() {
            let node = &self.nodes[i as usize];
            let dip = &self.dipoles[i as usize];
            let rel = dip.centre - p;
            let dist = rel.norm();
            if dist > beta * dip.radius {
                total += dip.area_normal.dot(&rel) / (dist * dist * dist);
            } else if node.count > 0 {
                let start = node.first as usize;
                for t in &self.tris[start..start + node.count as usize] {
                    total += solid_angle(p, t);
                }
            } else {
                stack.push(i + 1);
                stack.push(node.first);
            }
        }
        total / (4.0 * std::f64::consts::PI)
    }
}

/// Recursive build over `order[..]`; node `nodes.len()` is the one made by this call.
fn build(
    nodes: &mut Vec<Node>,
    order: &mut [u32],
    offset: usize,
    tris: &[[Point3<f64>; 3]],
    centroids: &[Point3<f64>],
) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut clo = [f64::INFINITY; 3];
    let mut chi = [f64::NEG_INFINITY; 3];
    for &i in order.iter() {
        for v in &tris[i as usize] {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let c = centroids[i as usize];
        for k in 0..3 {
            clo[k] = clo[k].min(c[k]);
            chi[k] = chi[k].max(c[k]);
        }
    }
    let me = nodes.len();
    nodes.push(Node {
        lo,
        hi,
        first: offset as u32,
        count: order.len() as u32,
    });
    if order.len() <= LEAF_SIZE {
        return;
    }
    let mid = sah_partition(order, &clo, &chi, tris, centroids).unwrap_or_else(|| {
        // No useful SAH split (e.g. all centroids equal): median on the longest axis.
        let axis = (0..3)
            .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
            .unwrap_or(0);
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| {
            centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis])
        });
        mid
    });
    let (left, right) = order.split_at_mut(mid);
    build(nodes, left, offset, tris, centroids);
    let right_index = nodes.len();
    build(nodes, right, offset + mid, tris, centroids);
    nodes[me].first = right_index as u32;
    nodes[me].count = 0;
}

/// Number of centroid bins per axis of the SAH build.
const BINS: usize = 16;

/// Surface area of a box (the SAH's probability that a query meets it).
fn half_area(lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    if d[0] < 0.0 {
        return 0.0;
    }
    d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
}

/// Binned surface-area-heuristic split (Wald 2007): partitions `order` in place and returns the
/// size of the left part, or `None` when no split separates the centroids.
fn sah_partition(
    order: &mut [u32],
    clo: &[f64; 3],
    chi: &[f64; 3],
    tris: &[[Point3<f64>; 3]],
    centroids: &[Point3<f64>],
) -> Option<usize> {
    let empty = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let grow = |b: &mut ([f64; 3], [f64; 3]), t: &[Point3<f64>; 3]| {
        for v in t {
            for k in 0..3 {
                b.0[k] = b.0[k].min(v[k]);
                b.1[k] = b.1[k].max(v[k]);
            }
        }
    };
    let merge = |a: &([f64; 3], [f64; 3]), b: &([f64; 3], [f64; 3])| {
        (
            [0, 1, 2].map(|k| a.0[k].min(b.0[k])),
            [0, 1, 2].map(|k| a.1[k].max(b.1[k])),
        )
    };
    let bin_of = |c: f64, axis: usize| {
        let e = chi[axis] - clo[axis];
        (((c - clo[axis]) / e * BINS as f64) as usize).min(BINS - 1)
    };
    let mut best: Option<(f64, usize, usize)> = None;
    for axis in 0..3 {
        if chi[axis] - clo[axis] <= 0.0 {
            continue;
        }
        let mut boxes = [empty; BINS];
        let mut counts = [0usize; BINS];
        for &i in order.iter() {
            let b = bin_of(centroids[i as usize][axis], axis);
            counts[b] += 1;
            grow(&mut boxes[b], &tris[i as usize]);
        }
        // Right-to-left sweep: cost of the right side of each split.
        let mut right_cost = [0.0; BINS];
        let (mut acc, mut n) = (empty, 0);
        for b in (1..BINS).rev() {
            acc = merge(&acc, &boxes[b]);
            n += counts[b];
            right_cost[b] = half_area(&acc.0, &acc.1) * n as f64;
        }
        let (mut acc, mut n) = (empty, 0);
        for b in 0..BINS - 1 {
            acc = merge(&acc, &boxes[b]);
            n += counts[b];
            if n == 0 || n == order.len() {
                continue;
            }
            let cost = half_area(&acc.0, &acc.1) * n as f64 + right_cost[b + 1];
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, b));
            }
        }
    }
    let (_, axis, split) = best?;
    let mut left = 0;
    for k in 0..order.len() {
        if bin_of(centroids[order[k] as usize][axis], axis) <= split {
            order.swap(left, k);
            left += 1;
        }
    }
    (left > 0 && left < order.len()).then_some(left)
}

/// Closest point by checking every triangle (test oracle and tiny meshes).
#[cfg(test)]
pub(crate) fn closest_brute_force(mesh: &TriangleMesh, p: &Point3<f64>) -> (Point3<f64>, f64) {
    (0..mesh.faces.len())
        .map(|f| {
            let (q, _) = closest_on_triangle(p, &mesh.triangle(f));
            (q, (p - q).norm())
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("mesh has faces")
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn closest_on_triangle_matches_dense_sampling() {
        // Independent truth: minimum over a fine barycentric grid.
        let t = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.2, 0.1),
            Point3::new(0.3, 0.9, -0.2),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let p = Point3::new(
                rng.random_range(-1.0..2.0),
                rng.random_range(-1.0..2.0),
                rng.random_range(-1.0..1.0),
            );
            let (q, _) = closest_on_triangle(&p, &t);
            let mut best = f64::INFINITY;
            let n = 300;
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    let s = t[0] + (t[1] - t[0]) * u + (t[2] - t[0]) * v;
                    best = best.min((p - s).norm());
                }
            }
            let d = (p - q).norm();
            assert!(d <= best + 1e-12, "closest {d} worse than grid {best}");
            assert!(best - d < 5e-3, "closest {d} vs grid {best}");
        }
    }

    #[test]
    fn degenerate_triangle_is_a_segment() {
        let t = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
        ];
        let (q, _) = closest_on_triangle(&Point3::new(1.5, 1.0, 0.0), &t);
        assert!((q - Point3::new(1.5, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn bvh_closest_equals_brute_force() {
        let mesh = TriangleMesh::torus(1.0, 0.3, 24, 12);
        let bvh = Bvh::new(&mesh);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..300 {
            let p = Point3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-1.0..1.0),
            );
            let c = bvh.closest(&p);
            let (_, d) = closest_brute_force(&mesh, &p);
            assert!((c.dist2.sqrt() - d).abs() < 1e-12);
            // Any hint, however bad, only changes where the search starts.
            let hinted = bvh.closest_from(&p, Some(rng.random_range(0..mesh.faces.len() as u32)));
            assert!((hinted.dist2.sqrt() - d).abs() < 1e-12);
            let (q, _) = closest_on_triangle(&p, &mesh.triangle(c.face as usize));
            assert!((q - c.point).norm() < 1e-12, "face id maps back");
        }
    }

    #[test]
    fn winding_number_fast_matches_exact() {
        let mesh = TriangleMesh::icosphere(1.0, 3);
        let bvh = Bvh::new(&mesh);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let p = Point3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let exact = bvh.winding_number(&p, f64::INFINITY);
            let fast = bvh.winding_number(&p, 2.0);
            let r = p.coords.norm();
            if (r - 1.0).abs() > 0.02 {
                let truth = if r < 1.0 { 1.0 } else { 0.0 };
                assert!((exact - truth).abs() < 1e-9, "exact {exact} at r {r}");
                assert!((fast - truth).abs() < 0.05, "fast {fast} at r {r}");
            }
        }
    }
}
