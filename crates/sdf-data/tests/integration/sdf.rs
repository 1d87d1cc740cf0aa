//! Signed distance against analytic shapes, brute force, parry3d and the winding-number rule.

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::PointQueryWithLocation;
use parry3d_f64::shape::{TriMesh, TriMeshFlags};
use sdf_data::{MeshSdf, SignRule, TriangleMesh, WatertightMesh};

use super::common::random_points;

/// Minimum distance from the origin to the plane of any face (the inscribed radius of a polyhedron
/// whose vertices lie on the unit sphere): the mesh lies between this radius and 1.
fn inner_radius(mesh: &TriangleMesh) -> f64 {
    (0..mesh.faces.len())
        .map(|f| {
            let n = mesh.face_area_normal(f).normalize();
            n.dot(&mesh.triangle(f)[0].coords).abs()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn icosphere_matches_the_analytic_sphere_within_its_faceting() {
    let r = 0.7;
    let mesh = TriangleMesh::icosphere(r, 4);
    let tol = r - inner_radius(&mesh);
    assert!(tol > 0.0 && tol < 2e-3, "faceting {tol}");
    let sdf = MeshSdf::new(&WatertightMesh::new(mesh).unwrap());
    let points = random_points(10, 2000, 1.5);
    let d = sdf.signed_distances(&points);
    for (p, d) in points.iter().zip(&d) {
        let truth = p.coords.norm() - r;
        assert!((d - truth).abs() <= tol + 1e-12, "at {p}: {d} vs {truth}");
        if truth.abs() > tol {
            assert_eq!(d.signum(), truth.signum(), "sign at {p}");
        }
    }
}

/// Exact SDF of an axis-aligned box with half extents `h`.
fn box_sdf(p: &Point3<f64>, h: &Vector3<f64>) -> f64 {
    let q = p.coords.abs() - h;
    let outside = q.map(|v| v.max(0.0)).norm();
    let inside = q.x.max(q.y).max(q.z).min(0.0);
    outside + inside
}

#[test]
fn box_is_exact() {
    let h = Vector3::new(0.3, 0.5, 0.8);
    let sdf = MeshSdf::new(&WatertightMesh::new(TriangleMesh::cuboid(h)).unwrap());
    let points = random_points(11, 3000, 1.2);
    for (p, d) in points.iter().zip(sdf.signed_distances(&points)) {
        let truth = box_sdf(p, &h);
        assert!((d - truth).abs() < 1e-12, "at {p}: {d} vs {truth}");
    }
    // Points straight out from edges and corners, where the pseudo-normal matters most.
    for p in [
        Point3::new(0.31, 0.51, 0.0),
        Point3::new(0.29, 0.49, 0.0),
        Point3::new(0.4, 0.6, 0.9),
        Point3::new(0.299, 0.499, 0.799),
    ] {
        let truth = box_sdf(&p, &h);
        assert!((sdf.signed_distance(&p) - truth).abs() < 1e-12, "at {p}");
    }
}

#[test]
fn torus_matches_the_analytic_torus_within_its_faceting() {
    let (big, small) = (1.0, 0.3);
    let (nu, nv) = (96u32, 48u32);
    let mesh = TriangleMesh::torus(big, small, nu, nv);
    // Sagittas of the two polygonal circles bound how far the facets leave the true torus.
    let pi = std::f64::consts::PI;
    let tol = 1.5
        * ((big + small) * (1.0 - (pi / f64::from(nu)).cos())
            + small * (1.0 - (pi / f64::from(nv)).cos()));
    let sdf = MeshSdf::new(&WatertightMesh::new(mesh).unwrap());
    let points = random_points(12, 2000, 1.5);
    for (p, d) in points.iter().zip(sdf.signed_distances(&points)) {
        let truth = ((p.x.hypot(p.y) - big).hypot(p.z)) - small;
        assert!(
            (d - truth).abs() <= tol,
            "at {p}: {d} vs {truth} (tol {tol})"
        );
        if truth.abs() > tol {
            assert_eq!(d.signum(), truth.signum(), "sign at {p}");
        }
    }
}

/// Brute force over all triangles (Ericson's closest point written again here, from the same
/// book but without the BVH), and the sign from parry3d's oriented `TriMesh`.
fn brute_force_distance(mesh: &TriangleMesh, p: &Point3<f64>) -> f64 {
    (0..mesh.faces.len())
        .map(|f| {
            let [a, b, c] = mesh.triangle(f);
            // Minimum of the plane projection (if inside the triangle) and the three edges.
            let n = (b - a).cross(&(c - a));
            let mut best = f64::INFINITY;
            if n.norm() > 0.0 {
                let n = n.normalize();
                let q = p - n * n.dot(&(p - a));
                let inside = [(a, b), (b, c), (c, a)]
                    .iter()
                    .all(|(s, e)| (e - s).cross(&(q - s)).dot(&n) >= 0.0);
                if inside {
                    best = (p - q).norm();
                }
            }
            for (s, e) in [(a, b), (b, c), (c, a)] {
                let t = ((p - s).dot(&(e - s)) / (e - s).norm_squared()).clamp(0.0, 1.0);
                best = best.min((p - (s + (e - s) * t)).norm());
            }
            best
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn small_meshes_match_brute_force_and_parry() {
    let meshes = [
        TriangleMesh::torus(0.5, 0.2, 12, 8),
        TriangleMesh::icosphere(0.6, 1),
        TriangleMesh::cuboid(Vector3::new(0.2, 0.4, 0.3)),
    ];
    for mesh in meshes {
        let parry = TriMesh::with_flags(
            mesh.vertices.clone(),
            mesh.faces.clone(),
            TriMeshFlags::ORIENTED,
        )
        .unwrap();
        let sdf = MeshSdf::new(&WatertightMesh::new(mesh.clone()).unwrap());
        let points = random_points(13, 500, 1.0);
        let d = sdf.signed_distances(&points);
        for (p, d) in points.iter().zip(d) {
            let brute = brute_force_distance(&mesh, p);
            assert!((d.abs() - brute).abs() < 1e-12, "at {p}: {d} vs {brute}");
            let (proj, _) = parry.project_local_point_and_get_location(p, false);
            let parry_d = (p - proj.point).norm();
            assert!((d.abs() - parry_d).abs() < 1e-12);
            if brute > 1e-9 {
                assert_eq!(d < 0.0, proj.is_inside, "sign at {p} vs parry");
            }
        }
    }
}

#[test]
fn winding_number_rule_agrees_on_closed_meshes_and_survives_holes() {
    let closed = TriangleMesh::torus(0.5, 0.2, 32, 16);
    let by_normal = MeshSdf::new(&WatertightMesh::new(closed.clone()).unwrap());
    let by_winding = MeshSdf::with_winding_number(&closed).unwrap();
    assert_eq!(by_winding.sign_rule(), SignRule::WindingNumber);
    let points = random_points(14, 1000, 0.8);
    for p in &points {
        let a = by_normal.signed_distance(p);
        let b = by_winding.signed_distance(p);
        if a.abs() > 1e-6 {
            assert_eq!(a, b, "at {p}");
        }
    }
    // A sphere with its top cap removed: not watertight, yet away from the hole the sign is right.
    let mut open = TriangleMesh::icosphere(1.0, 3);
    open.faces.retain(|f| {
        let c = (open.vertices[f[0] as usize].coords
            + open.vertices[f[1] as usize].coords
            + open.vertices[f[2] as usize].coords)
            / 3.0;
        c.z < 0.9
    });
    assert!(WatertightMesh::new(open.clone()).is_err());
    let sdf = MeshSdf::with_winding_number(&open).unwrap();
    for p in random_points(15, 1000, 1.5) {
        let r = p.coords.norm();
        if p.z < 0.5 && (r - 1.0).abs() > 0.05 {
            assert_eq!(sdf.signed_distance(&p) < 0.0, r < 1.0, "at {p}");
        }
    }
}

#[test]
fn parallel_batch_equals_single_queries() {
    let sdf = MeshSdf::new(&WatertightMesh::new(TriangleMesh::icosphere(1.0, 3)).unwrap());
    let points = random_points(16, 5000, 1.5);
    let batch = sdf.signed_distances(&points);
    for (p, d) in points.iter().zip(&batch) {
        assert_eq!(*d, sdf.signed_distance(p));
    }
    let s = sdf.sample(&Point3::new(0.0, 0.0, 2.0));
    assert!((s.closest.coords.norm() - 1.0).abs() < 1e-2);
    assert!((s.distance - (2.0 - s.closest.z)).abs() < 1e-12);
}
