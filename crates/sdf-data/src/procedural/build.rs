//! Closed-solid mesh builders for the procedural categories: surfaces of revolution (lathe),
//! swept tubes with capped ends, boxes, and the frame helpers the categories share.
//!
//! Every builder returns one closed, consistently oriented solid (counter-clockwise faces seen
//! from outside, positive signed volume): the orientation is fixed by construction and checked
//! once more by [`orient_outward`], which flips the faces of a solid built inside out.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::mesh::TriangleMesh;

/// A point of a profile in the half-plane `(r, z)`: `r ≥ 0` is the distance from the `z` axis.
pub(crate) type Rz = (f64, f64);

/// Surface of revolution about the `z` axis of a closed profile.
///
/// `profile` starts and ends on the axis (`r = 0`, the two poles) and runs counter-clockwise in
/// the `(r, z)` half-plane (solid on its left); every point in between has `r > 0`.
/// `segments` is the number of angular steps (the first one at azimuth 0, i.e. on `+x`).
pub(crate) fn lathe(profile: &[Rz], segments: usize) -> TriangleMesh {
    assert!(
        profile.len() >= 3,
        "a lathe profile needs two poles and a point between them"
    );
    assert!(
        profile[0].0 == 0.0 && profile[profile.len() - 1].0 == 0.0,
        "a lathe profile starts and ends on the axis"
    );
    assert!(
        profile[1..profile.len() - 1].iter().all(|p| p.0 > 0.0),
        "a lathe profile leaves the axis only at its ends"
    );
    let m = profile.len();
    let rings = m - 2;
    let mut vertices = Vec::with_capacity(rings * segments + 2);
    vertices.push(Point3::new(0.0, 0.0, profile[0].1));
    for &(r, z) in &profile[1..m - 1] {
        for j in 0..segments {
            let th = 2.0 * PI * j as f64 / segments as f64;
            vertices.push(Point3::new(r * th.cos(), r * th.sin(), z));
        }
    }
    let last_pole = vertices.len() as u32;
    vertices.push(Point3::new(0.0, 0.0, profile[m - 1].1));
    let ring = |i: usize, j: usize| (1 + i * segments + j % segments) as u32;
    let mut faces = Vec::with_capacity(2 * rings * segments);
    for j in 0..segments {
        faces.push([0, ring(0, j + 1), ring(0, j)]);
    }
    for i in 0..rings - 1 {
        for j in 0..segments {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j + 1),
                ring(i + 1, j),
            );
            faces.push([a, b, c]);
            faces.push([a, c, d]);
        }
    }
    for j in 0..segments {
        faces.push([ring(rings - 1, j), ring(rings - 1, j + 1), last_pole]);
    }
    let mut mesh = TriangleMesh { vertices, faces };
    orient_outward(&mut mesh);
    mesh
}

/// A tube swept along a polyline `path`, with an elliptic cross-section and flat caps.
///
/// The path lies in a plane whose normal is `plane_normal` (unit); the cross-section has
/// semi-axis `half_width[i]` in that plane (perpendicular to the path) and `half_depth[i]`
/// along `plane_normal`, at each path point `i`.
/// `around` is the number of cross-section vertices.
pub(crate) fn tube(
    path: &[Point3<f64>],
    plane_normal: &Vector3<f64>,
    half_width: &[f64],
    half_depth: &[f64],
    around: usize,
) -> TriangleMesh {
    assert!(path.len() >= 2, "a tube path needs two points");
    assert!(
        half_width.len() == path.len() && half_depth.len() == path.len(),
        "one cross-section size per path point"
    );
    let n = path.len();
    let mut vertices = Vec::with_capacity(n * around + 2);
    for i in 0..n {
        let prev = path[i.saturating_sub(1)];
        let next = path[(i + 1).min(n - 1)];
        let tangent = (next - prev).normalize();
        let in_plane = plane_normal.cross(&tangent).normalize();
        for k in 0..around {
            let phi = 2.0 * PI * k as f64 / around as f64;
            vertices.push(
                path[i]
                    + in_plane * (half_width[i] * phi.cos())
                    + plane_normal * (half_depth[i] * phi.sin()),
            );
        }
    }
    let start = vertices.len() as u32;
    vertices.push(path[0]);
    let end = vertices.len() as u32;
    vertices.push(path[n - 1]);
    let v = |i: usize, k: usize| (i * around + k % around) as u32;
    let mut faces = Vec::with_capacity(2 * n * around);
    for i in 0..n - 1 {
        for k in 0..around {
            faces.push([v(i, k), v(i + 1, k), v(i + 1, k + 1)]);
            faces.push([v(i, k), v(i + 1, k + 1), v(i, k + 1)]);
        }
    }
    for k in 0..around {
        faces.push([start, v(0, k), v(0, k + 1)]);
        faces.push([end, v(n - 1, k + 1), v(n - 1, k)]);
    }
    let mut mesh = TriangleMesh { vertices, faces };
    orient_outward(&mut mesh);
    mesh
}

/// An axis-aligned box `[-hx, hx] × [-hy, hy] × [z0, z0 + h]` as 12 triangles.
pub(crate) fn cuboid(hx: f64, hy: f64, z0: f64, h: f64) -> TriangleMesh {
    let mut vertices = Vec::with_capacity(8);
    for k in 0..8 {
        let x = if k & 1 == 0 { -hx } else { hx };
        let y = if k & 2 == 0 { -hy } else { hy };
        let z = if k & 4 == 0 { z0 } else { z0 + h };
        vertices.push(Point3::new(x, y, z));
    }
    // Counter-clockwise seen from outside, checked by the signed-volume tests.
    let faces = vec![
        [0, 2, 3],
        [0, 3, 1], // z = z0 (outward −z)
        [4, 5, 7],
        [4, 7, 6], // z = z0 + h
        [0, 1, 5],
        [0, 5, 4], // y = −hy
        [2, 6, 7],
        [2, 7, 3], // y = +hy
        [0, 4, 6],
        [0, 6, 2], // x = −hx
        [1, 3, 7],
        [1, 7, 5], // x = +hx
    ];
    let mut mesh = TriangleMesh { vertices, faces };
    orient_outward(&mut mesh);
    mesh
}

/// Signed volume of a closed mesh, `Σ a · (b × c) / 6` over its faces: positive when the faces
/// are counter-clockwise seen from outside.
pub(crate) fn signed_volume(mesh: &TriangleMesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Flips every face of a closed solid whose signed volume is negative.
pub(crate) fn orient_outward(mesh: &mut TriangleMesh) {
    if signed_volume(mesh) < 0.0 {
        for f in &mut mesh.faces {
            f.swap(1, 2);
        }
    }
}

/// Concatenates solids into one mesh (a union of closed solids; vertices are not merged).
pub(crate) fn concat(solids: &[TriangleMesh]) -> TriangleMesh {
    let mut out = TriangleMesh::default();
    for s in solids {
        let base = out.vertices.len() as u32;
        out.vertices.extend_from_slice(&s.vertices);
        out.faces.extend(
            s.faces
                .iter()
                .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
        );
    }
    out
}

/// The frame whose axes, in object coordinates, are `x` and `z` (unit, orthogonal) and
/// `y = z × x`, placed at `origin`: a right-handed `object_from_part`.
pub(crate) fn frame(origin: Point3<f64>, x: Vector3<f64>, z: Vector3<f64>) -> Isometry3<f64> {
    let x = x.normalize();
    let z = (z - x * x.dot(&z)).normalize();
    let y = z.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(origin.coords),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Points of a circular arc in the `(x, z)` plane: centre `c`, radius `r`, from angle `a0` to
/// `a1` (radians, measured from `+x` towards `+z`), `n + 1` points including both ends.
pub(crate) fn arc(c: (f64, f64), r: f64, a0: f64, a1: f64, n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

/// Appends `pts` to `path`, skipping a first point that repeats the path's last one.
pub(crate) fn extend_path(path: &mut Vec<(f64, f64)>, pts: &[(f64, f64)]) {
    for &p in pts {
        if let Some(&q) = path.last()
            && (p.0 - q.0).abs() < 1e-12
            && (p.1 - q.1).abs() < 1e-12
        {
            continue;
        }
        path.push(p);
    }
}

/// Points along the straight segment from `a` to `b` with spacing at most `step`, both ends included.
pub(crate) fn segment(a: (f64, f64), b: (f64, f64), step: f64) -> Vec<(f64, f64)> {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let n = ((len / step).ceil() as usize).max(1);
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t)
        })
        .collect()
}

/// An open container's closed profile (for [`lathe`]): the outer wall `outer` runs from the
/// foot `(r0 > 0, 0)` upwards to the wall top; the inner wall is `outer` offset inwards by
/// `wall` along its normals, cut at the inner bottom height `bottom` (`bottom ≥ wall`);
/// the rim is a half circle of diameter `wall` joining the two walls.
///
/// Returns the profile and the rim's peak point `(r, z)` with the wall's upward unit tangent
/// `(τr, τz)` there (for the rim-grasp frame).
pub(crate) fn open_container(outer: &[Rz], wall: f64, bottom: f64) -> (Vec<Rz>, Rz, Rz) {
    assert!(outer.len() >= 2, "an outer wall needs two points");
    let n = outer.len();
    // Outward normals of the wall polyline at each point (averaged over adjacent segments).
    let seg_normal = |i: usize| {
        let (a, b) = (outer[i], outer[i + 1]);
        let (dr, dz) = (b.0 - a.0, b.1 - a.1);
        let l = (dr * dr + dz * dz).sqrt();
        // Walking up the wall, the solid is on the left, so outward is the right: (dz, −dr).
        (dz / l, -dr / l)
    };
    let normals: Vec<Rz> = (0..n)
        .map(|i| {
            let (a, b) = match i {
                0 => (seg_normal(0), seg_normal(0)),
                i if i == n - 1 => (seg_normal(n - 2), seg_normal(n - 2)),
                i => (seg_normal(i - 1), seg_normal(i)),
            };
            let (r, z) = (a.0 + b.0, a.1 + b.1);
            let l = (r * r + z * z).sqrt();
            (r / l, z / l)
        })
        .collect();
    let inner: Vec<Rz> = outer
        .iter()
        .zip(&normals)
        .map(|(p, nn)| (p.0 - wall * nn.0, p.1 - wall * nn.1))
        .collect();
    let mut profile = vec![(0.0, 0.0)];
    profile.extend_from_slice(outer);
    // Rim: half circle from the outer wall top over to the inner wall top.
    let o = outer[n - 1];
    let i_top = inner[n - 1];
    let c = ((o.0 + i_top.0) / 2.0, (o.1 + i_top.1) / 2.0);
    let nrm = normals[n - 1];
    let tau = (-nrm.1, nrm.0); // upward tangent: normal rotated by +90°
    let k = 8;
    for s in 1..k {
        let phi = PI * s as f64 / k as f64;
        profile.push((
            c.0 + wall / 2.0 * (phi.cos() * nrm.0 + phi.sin() * tau.0),
            c.1 + wall / 2.0 * (phi.cos() * nrm.1 + phi.sin() * tau.1),
        ));
    }
    let peak = (c.0 + wall / 2.0 * tau.0, c.1 + wall / 2.0 * tau.1);
    // Inner wall downwards, cut at z = bottom.
    for idx in (0..n).rev() {
        let p = inner[idx];
        if p.1 > bottom {
            profile.push(p);
        } else {
            let q = inner[idx + 1];
            let t = (bottom - q.1) / (p.1 - q.1);
            profile.push((q.0 + (p.0 - q.0) * t, bottom));
            break;
        }
    }
    profile.push((0.0, bottom));
    (profile, peak, tau)
}
