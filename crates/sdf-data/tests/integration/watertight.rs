//! The watertightness check: each kind of defect is found and named.

use nalgebra::Vector3;
use sdf_data::{Error, TriangleMesh, WatertightMesh, edge_defects};

fn reason(mesh: TriangleMesh) -> String {
    match WatertightMesh::new(mesh) {
        Err(Error::NotWatertight { reason }) => reason,
        Err(e) => panic!("other error: {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn closed_shapes_pass_with_positive_volume() {
    let pi = std::f64::consts::PI;
    let h = Vector3::new(0.1, 0.2, 0.3);
    let cube = WatertightMesh::new(TriangleMesh::cuboid(h)).unwrap();
    assert!((cube.mesh().signed_volume() - 8.0 * 0.1 * 0.2 * 0.3).abs() < 1e-12);
    let sphere = WatertightMesh::new(TriangleMesh::icosphere(1.0, 4)).unwrap();
    let v = sphere.mesh().signed_volume();
    assert!(v > 0.99 * 4.0 / 3.0 * pi && v < 4.0 / 3.0 * pi, "{v}");
    let torus = WatertightMesh::new(TriangleMesh::torus(1.0, 0.25, 128, 64)).unwrap();
    let v = torus.mesh().signed_volume();
    let truth = 2.0 * pi * pi * 1.0 * 0.25 * 0.25;
    assert!((v - truth).abs() < 0.01 * truth, "{v} vs {truth}");
    assert!(edge_defects(torus.mesh()).is_empty());
}

#[test]
fn each_defect_is_named() {
    let cube = TriangleMesh::cuboid(Vector3::new(1.0, 1.0, 1.0));

    let mut hole = cube.clone();
    hole.faces.pop();
    assert!(reason(hole.clone()).contains("only one face"));
    assert_eq!(edge_defects(&hole).boundary, 3);

    let mut flipped_one = cube.clone();
    let f = flipped_one.faces[0];
    flipped_one.faces[0] = [f[0], f[2], f[1]];
    assert!(reason(flipped_one.clone()).contains("inconsistently oriented"));
    assert_eq!(edge_defects(&flipped_one).inconsistent, 3);

    let mut doubled = cube.clone();
    let f = doubled.faces[0];
    doubled.faces.push([f[0], f[2], f[1]]);
    doubled.faces.push(f);
    assert!(reason(doubled.clone()).contains("faces"));
    assert_eq!(edge_defects(&doubled).non_manifold, 3);

    assert!(reason(cube.flipped()).contains("inward"));

    let mut degenerate = cube.clone();
    degenerate.faces.push([0, 0, 1]);
    assert!(reason(degenerate).contains("repeats a vertex"));
}

/// Exact signed distance of the axis-aligned box `[-h, h]` (negative inside): independent truth.
fn box_sdf(p: &nalgebra::Point3<f64>, h: &Vector3<f64>) -> f64 {
    let q = p.coords.abs() - h;
    let outside = q.map(|v| v.max(0.0)).norm();
    let inside = q.max().min(0.0);
    outside + inside
}

#[test]
fn inward_oriented_closed_mesh_is_flipped_for_real() {
    // Issue 18: an inward-oriented closed mesh reported its inside as outside after a warning
    // that implied the sign was fixed. Written as a file with reversed winding and read back.
    let h = Vector3::new(0.3, 0.5, 0.7);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("inward.obj");
    sdf_data::write_mesh(&path, &TriangleMesh::cuboid(h).flipped()).unwrap();
    let inward = sdf_data::read_mesh(&path).unwrap();
    assert!(inward.signed_volume() < 0.0);
    assert!(reason(inward.clone()).contains("inward"));
    let (mesh, flipped) = WatertightMesh::new_outward(inward.clone()).unwrap();
    assert!(flipped);
    let (_, again) = WatertightMesh::new_outward(mesh.mesh().clone()).unwrap();
    assert!(!again, "an outward mesh is left as it is");
    let pseudo = sdf_data::MeshSdf::new(&mesh);
    let winding = sdf_data::MeshSdf::with_winding_number(&inward).unwrap();
    let points = super::common::random_points(3, 400, 1.2);
    let (mut inside, mut checked) = (0, 0);
    for p in &points {
        let truth = box_sdf(p, &h);
        if truth.abs() < 1e-6 {
            continue;
        }
        checked += 1;
        inside += usize::from(truth < 0.0);
        let d = pseudo.signed_distance(p);
        assert!(
            (d - truth).abs() < 1e-9,
            "pseudo-normal at {p:?}: {d} vs {truth}"
        );
        let w = winding.signed_distance(p);
        assert!(
            (w - truth).abs() < 1e-9,
            "winding number at {p:?}: {w} vs {truth}"
        );
    }
    assert!(
        inside > 20 && checked - inside > 20,
        "{inside} of {checked} inside"
    );
}
