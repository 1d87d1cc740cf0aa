//! Property tests (proptest) of the geometry queries: the signed distance of a box mesh against
//! the analytic box, of a sphere mesh against the analytic sphere within the mesh's faceting, and
//! the invariance of distance and sign when mesh and point move together (rigid motions).

use std::sync::OnceLock;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use sdf_data::{MeshSdf, TriangleMesh, WatertightMesh};

/// Exact SDF of an axis-aligned box with half extents `h` (independent truth).
fn box_sdf(p: &Point3<f64>, h: &Vector3<f64>) -> f64 {
    let q = p.coords.abs() - h;
    q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
}

const SPHERE_R: f64 = 0.6;

/// The sphere mesh, its SDF and its faceting (radius minus inscribed radius).
fn sphere() -> &'static (MeshSdf, f64) {
    static S: OnceLock<(MeshSdf, f64)> = OnceLock::new();
    S.get_or_init(|| {
        let mesh = TriangleMesh::icosphere(SPHERE_R, 3);
        let inner = (0..mesh.faces.len())
            .map(|f| {
                let n = mesh.face_area_normal(f).normalize();
                n.dot(&mesh.triangle(f)[0].coords).abs()
            })
            .fold(f64::INFINITY, f64::min);
        (
            MeshSdf::new(&WatertightMesh::new(mesh).unwrap()),
            SPHERE_R - inner,
        )
    })
}

fn motion(axis: [f64; 3], angle: f64, t: [f64; 3]) -> Isometry3<f64> {
    let axis = Vector3::from(axis);
    let rotation = if axis.norm() > 1e-6 {
        UnitQuaternion::from_scaled_axis(axis.normalize() * angle)
    } else {
        UnitQuaternion::identity()
    };
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rotation)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn box_mesh_distance_is_the_analytic_box_distance(
        h in prop::array::uniform3(0.05..2.0f64),
        p in prop::array::uniform3(-3.0..3.0f64),
    ) {
        let h = Vector3::from(h);
        let sdf = MeshSdf::new(&WatertightMesh::new(TriangleMesh::cuboid(h)).unwrap());
        let p = Point3::from(p);
        let (d, truth) = (sdf.signed_distance(&p), box_sdf(&p, &h));
        prop_assert!((d - truth).abs() < 1e-9, "at {p}: {d} vs {truth}");
    }

    #[test]
    fn sphere_mesh_distance_is_within_the_faceting(p in prop::array::uniform3(-1.5..1.5f64)) {
        let (sdf, tol) = sphere();
        let p = Point3::from(p);
        let (d, truth) = (sdf.signed_distance(&p), p.coords.norm() - SPHERE_R);
        prop_assert!((d - truth).abs() <= tol + 1e-12, "at {p}: {d} vs {truth} (faceting {tol})");
        if truth.abs() > *tol {
            prop_assert_eq!(d.signum(), truth.signum());
        }
    }

    #[test]
    fn distance_and_sign_move_with_the_mesh(
        h in prop::array::uniform3(0.05..1.0f64),
        p in prop::array::uniform3(-2.0..2.0f64),
        axis in prop::array::uniform3(-1.0..1.0f64),
        angle in -3.1..3.1f64,
        t in prop::array::uniform3(-50.0..50.0f64),
    ) {
        let mesh = TriangleMesh::cuboid(Vector3::from(h));
        let moved_from_mesh = motion(axis, angle, t);
        let moved = mesh.transformed(&moved_from_mesh);
        let here = MeshSdf::new(&WatertightMesh::new(mesh).unwrap());
        let there = MeshSdf::new(&WatertightMesh::new(moved).unwrap());
        let p = Point3::from(p);
        let (a, b) = (here.signed_distance(&p), there.signed_distance(&(moved_from_mesh * p)));
        // Rounding of coordinates up to |t| ≈ 50 bounds the agreement.
        prop_assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        if a.abs() > 1e-9 {
            prop_assert_eq!(a.signum(), b.signum());
        }
    }
}
