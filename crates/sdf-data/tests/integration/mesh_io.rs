//! Mesh IO: round trips, STL/PLY variants written by hand, and every malformed case per format.

use std::path::Path;

use nalgebra::Vector3;
use sdf_data::{Error, TriangleMesh, WatertightMesh, read_mesh, write_mesh};

use super::common::{ascii_stl, binary_stl, write};

fn cube_triangles() -> Vec<[[f32; 3]; 3]> {
    let m = TriangleMesh::cuboid(Vector3::new(0.5, 1.0, 1.5));
    (0..m.faces.len())
        .map(|f| m.triangle(f).map(|p| [p.x as f32, p.y as f32, p.z as f32]))
        .collect()
}

/// The volume of the 1 × 2 × 3 box, an independent check that faces and orientation survived.
const CUBE_VOLUME: f64 = 6.0;

fn assert_cube(mesh: &TriangleMesh) {
    assert_eq!(mesh.faces.len(), 12);
    assert_eq!(mesh.vertices.len(), 8, "corners welded");
    assert!((mesh.signed_volume() - CUBE_VOLUME).abs() < 1e-9);
    WatertightMesh::new(mesh.clone()).expect("welded cube is watertight");
}

#[test]
fn obj_and_ply_round_trip_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let torus = TriangleMesh::torus(1.0, 0.3, 17, 9);
    for name in ["t.obj", "t.ply", "T.PLY"] {
        let p = dir.path().join(name);
        write_mesh(&p, &torus).unwrap();
        let back = read_mesh(&p).unwrap();
        assert_eq!(back, torus, "{name}");
    }
}

#[test]
fn obj_polygons_negative_indices_and_slashes() {
    let dir = tempfile::tempdir().unwrap();
    let text = "# a unit square as one quad, plus a triangle with negative indices\n\
                o sq\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\n\
                g part\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -3//1 -1//1\n";
    let p = write(dir.path(), "sq.obj", text.as_bytes());
    let m = read_mesh(&p).unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3], [0, 1, 3]]);
    assert!((m.area() - 1.5).abs() < 1e-12);
}

#[test]
fn stl_binary_ascii_and_binary_with_solid_header() {
    let dir = tempfile::tempdir().unwrap();
    let tris = cube_triangles();
    let b = write(dir.path(), "b.stl", &binary_stl(b"binary", &tris, None));
    assert_cube(&read_mesh(&b).unwrap());
    // Many exporters start binary files with "solid": the size decides.
    let bs = write(
        dir.path(),
        "bs.stl",
        &binary_stl(b"solid exported", &tris, None),
    );
    assert_cube(&read_mesh(&bs).unwrap());
    let a = write(dir.path(), "a.stl", ascii_stl(&tris).as_bytes());
    assert_cube(&read_mesh(&a).unwrap());
}

#[test]
fn ply_written_by_hand_ascii_and_binary_floats() {
    let dir = tempfile::tempdir().unwrap();
    let cube = TriangleMesh::cuboid(Vector3::new(0.5, 1.0, 1.5));
    // ASCII with a quad face list and an extra property.
    let mut s = String::from(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for v in &cube.vertices {
        s.push_str(&format!("{} {} {} 255\n", v.x, v.y, v.z));
    }
    for f in &cube.faces {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    assert_cube(&read_mesh(&write(dir.path(), "a.ply", s.as_bytes())).unwrap());
    // Binary little-endian, float32 vertices, uchar/int lists.
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for v in &cube.vertices {
        for c in [v.x, v.y, v.z] {
            b.extend_from_slice(&(c as f32).to_le_bytes());
        }
    }
    for f in &cube.faces {
        b.push(3);
        for i in f {
            b.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    assert_cube(&read_mesh(&write(dir.path(), "b.ply", &b)).unwrap());
}

fn err(path: &Path) -> Error {
    match read_mesh(path) {
        Ok(m) => panic!("`{}` read as {} faces", path.display(), m.faces.len()),
        Err(e) => e,
    }
}

/// The message names the file.
fn names_file(e: &Error, path: &Path) {
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "`{msg}` does not name `{}`",
        path.display()
    );
}

#[test]
fn missing_and_unknown_files() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["obj", "stl", "ply"] {
        let p = dir.path().join(format!("nope.{ext}"));
        let e = err(&p);
        assert!(matches!(e, Error::NotFound { .. }), "{e}");
        names_file(&e, &p);
    }
    let p = write(dir.path(), "m.off", b"OFF\n");
    let e = err(&p);
    assert!(matches!(e, Error::UnknownFormat { .. }), "{e}");
    names_file(&e, &p);
    let p = write(dir.path(), "noext", b"");
    assert!(matches!(err(&p), Error::UnknownFormat { .. }));
}

#[test]
fn malformed_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write(
        dir.path(),
        "m.obj",
        b"v 0 0 0\nv 1 0x 0\nv 0 1 0\nf 1 2 3\n",
    );
    let e = err(&obj);
    assert!(matches!(e, Error::Parse { line: 2, .. }), "{e}");
    assert!(e.to_string().contains("0x"));
    names_file(&e, &obj);
    let obj2 = write(
        dir.path(),
        "f.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n",
    );
    assert!(matches!(err(&obj2), Error::Parse { line: 4, .. }));

    let mut text = ascii_stl(&cube_triangles());
    text = text.replacen("vertex ", "vertex 1..5 ", 1);
    let stl = write(dir.path(), "m.stl", text.as_bytes());
    let e = err(&stl);
    assert!(matches!(e, Error::Parse { line: 4, .. }), "{e}");
    names_file(&e, &stl);

    let ply = write(
        dir.path(),
        "m.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 zz 0\n0 1 0\n3 0 1 2\n",
    );
    let e = err(&ply);
    assert!(matches!(e, Error::Parse { .. }), "{e}");
    names_file(&e, &ply);
}

#[test]
fn face_indices_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in [
        ("hi.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"),
        ("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
        ("neg.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n"),
    ] {
        let p = write(dir.path(), name, text.as_bytes());
        let e = err(&p);
        assert!(
            matches!(e, Error::FaceIndexOutOfRange { n_vertices: 3, .. }),
            "{name}: {e}"
        );
        names_file(&e, &p);
    }
    let ply = write(
        dir.path(),
        "m.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
    );
    let e = err(&ply);
    assert!(
        matches!(e, Error::FaceIndexOutOfRange { index: 7, .. }),
        "{e}"
    );
    names_file(&e, &ply);
    // STL stores corners, not indices: nothing can be out of range there.
}

#[test]
fn non_finite_vertices() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write(
        dir.path(),
        "m.obj",
        b"v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n",
    );
    let e = err(&obj);
    assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
    names_file(&e, &obj);
    let obj_inf = write(
        dir.path(),
        "i.obj",
        b"v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n",
    );
    assert!(matches!(err(&obj_inf), Error::NonFinite { index: 2, .. }));

    let mut tris = cube_triangles();
    tris[3][1][2] = f32::NAN;
    let stl = write(dir.path(), "b.stl", &binary_stl(b"x", &tris, None));
    let e = err(&stl);
    assert!(matches!(e, Error::NonFinite { .. }), "{e}");
    names_file(&e, &stl);
    let mut tris = cube_triangles();
    tris[0][0][0] = f32::INFINITY;
    let stla = write(dir.path(), "a.stl", ascii_stl(&tris).as_bytes());
    assert!(matches!(err(&stla), Error::NonFinite { .. }));

    // Binary PLY with a NaN coordinate (ply-rs refuses `nan` in ASCII PLY as a parse error).
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for c in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, f32::NAN, 0.0] {
        b.extend_from_slice(&c.to_le_bytes());
    }
    b.push(3);
    for i in [0i32, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    let ply = write(dir.path(), "m.ply", &b);
    let e = err(&ply);
    assert!(matches!(e, Error::NonFinite { index: 2, .. }), "{e}");
    names_file(&e, &ply);
}

#[test]
fn zero_faces() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write(dir.path(), "m.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    let e = err(&obj);
    assert!(matches!(e, Error::Empty { what: "faces", .. }), "{e}");
    names_file(&e, &obj);
    let stl = write(dir.path(), "b.stl", &binary_stl(b"x", &[], None));
    assert!(matches!(err(&stl), Error::Empty { .. }));
    let stla = write(dir.path(), "a.stl", b"solid x\nendsolid x\n");
    assert!(matches!(err(&stla), Error::Empty { .. }));
    let ply = write(
        dir.path(),
        "m.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
    );
    assert!(matches!(err(&ply), Error::Empty { .. }));
}

#[test]
fn absurd_header_sizes_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    // 84-byte header + 116 bytes, announcing a billion triangles.
    let mut bytes = binary_stl(b"x", &cube_triangles()[..3], Some(1_000_000_000));
    bytes.truncate(200);
    let stl = write(dir.path(), "big.stl", &bytes);
    let e = err(&stl);
    assert!(
        matches!(
            e,
            Error::Truncated {
                claimed: 1_000_000_000,
                available_bytes: 116,
                ..
            }
        ),
        "{e}"
    );
    names_file(&e, &stl);
    let tiny = write(dir.path(), "tiny.stl", b"\x00\x01");
    assert!(matches!(err(&tiny), Error::Parse { .. }));

    for (name, enc) in [("b.ply", "binary_little_endian"), ("a.ply", "ascii")] {
        let text = format!(
            "ply\nformat {enc} 1.0\nelement vertex 1000000000\nproperty float x\nproperty float y\nproperty float z\nelement face 4000000000\nproperty list uchar int vertex_indices\nend_header\n0000000000000"
        );
        let p = write(dir.path(), name, text.as_bytes());
        let e = err(&p);
        assert!(
            matches!(
                e,
                Error::Truncated {
                    claimed: 1_000_000_000,
                    ..
                }
            ),
            "{name}: {e}"
        );
        names_file(&e, &p);
    }
}

#[test]
fn truncated_binary_ply_data_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let torus = TriangleMesh::torus(1.0, 0.3, 8, 6);
    let p = dir.path().join("t.ply");
    write_mesh(&p, &torus).unwrap();
    let mut bytes = std::fs::read(&p).unwrap();
    // Keep the vertices, cut the face list in half: the size check passes only for lists of
    // length zero, so the parser itself must report the missing data.
    bytes.truncate(bytes.len() - torus.faces.len() * 13 / 2);
    let q = write(dir.path(), "cut.ply", &bytes);
    assert!(read_mesh(&q).is_err());
}
