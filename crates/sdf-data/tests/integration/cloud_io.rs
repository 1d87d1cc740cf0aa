//! Point-cloud IO: round trips in every format, hand-written PCD variants, malformed files.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use sdf_data::{
    Error, PcdEncoding, PointCloud, read_cloud, read_cloud_dropping_non_finite, write_cloud,
    write_cloud_with,
};

use super::common::{random_points, write};

fn cloud(with_normals: bool) -> PointCloud {
    let points = random_points(20, 100, 1.0);
    let normals = with_normals.then(|| {
        points
            .iter()
            .map(|p| p.coords.normalize())
            .collect::<Vec<Vector3<f64>>>()
    });
    PointCloud { points, normals }
}

#[test]
fn round_trips_are_exact() {
    let dir = tempfile::tempdir().unwrap();
    for normals in [false, true] {
        let c = cloud(normals);
        for name in ["c.pcd", "c.ply", "c.xyz", "c.txt"] {
            let p = dir.path().join(name);
            write_cloud(&p, &c).unwrap();
            assert_eq!(read_cloud(&p).unwrap(), c, "{name} normals={normals}");
        }
        let p = dir.path().join("a.pcd");
        write_cloud_with(&p, &c, PcdEncoding::Ascii).unwrap();
        assert!(std::fs::read_to_string(&p).unwrap().contains("DATA ascii"));
        assert_eq!(read_cloud(&p).unwrap(), c);
    }
}

/// A PCD written the way PCL / Open3D write them: float32 x y z plus an rgb field.
fn pcl_style(data: &str, n: usize, body: &[u8]) -> Vec<u8> {
    let mut b = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    .into_bytes();
    b.extend_from_slice(body);
    b
}

#[test]
fn pcl_style_float_files() {
    let dir = tempfile::tempdir().unwrap();
    let pts = [[0.5f32, -1.25, 2.0], [1.0, 2.0, 3.0], [-0.125, 0.0, 7.5]];
    let mut body = Vec::new();
    for p in &pts {
        for c in p {
            body.extend_from_slice(&c.to_le_bytes());
        }
        body.extend_from_slice(&0xff00ffu32.to_le_bytes());
    }
    let b = write(dir.path(), "b.pcd", &pcl_style("binary", 3, &body));
    let ascii: String = pts
        .iter()
        .map(|p| format!("{} {} {} 4278190335\n", p[0], p[1], p[2]))
        .collect();
    let a = write(
        dir.path(),
        "a.pcd",
        &pcl_style("ascii", 3, ascii.as_bytes()),
    );
    for path in [b, a] {
        let c = read_cloud(&path).unwrap();
        assert!(c.normals.is_none());
        let expect: Vec<Point3<f64>> = pts
            .iter()
            .map(|p| Point3::new(p[0].into(), p[1].into(), p[2].into()))
            .collect();
        assert_eq!(c.points, expect);
    }
}

fn err(path: &Path) -> Error {
    match read_cloud(path) {
        Ok(c) => panic!("`{}` read as {} points", path.display(), c.len()),
        Err(e) => e,
    }
}

#[test]
fn malformed_clouds() {
    let dir = tempfile::tempdir().unwrap();
    let e = err(&dir.path().join("missing.pcd"));
    assert!(matches!(e, Error::NotFound { .. }));
    assert!(matches!(
        err(&write(dir.path(), "c.las", b"")),
        Error::UnknownFormat { .. }
    ));
    // Absurd header: a billion points in a few bytes, both encodings.
    for data in ["binary", "ascii"] {
        let p = write(
            dir.path(),
            &format!("big_{data}.pcd"),
            &pcl_style(data, 1_000_000_000, b"0 0 0 0\n"),
        );
        let e = err(&p);
        assert!(
            matches!(
                e,
                Error::Truncated {
                    claimed: 1_000_000_000,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains(&p.display().to_string()));
    }
    // Malformed number, with its line.
    let p = write(
        dir.path(),
        "bad.pcd",
        &pcl_style("ascii", 2, b"0 0 0 0\n1 2,5 3 0\n"),
    );
    let e = err(&p);
    assert!(matches!(e, Error::Parse { line: 13, .. }), "{e}");
    let p = write(dir.path(), "bad.xyz", b"0 0 0\n1 abc 3\n");
    assert!(matches!(err(&p), Error::Parse { line: 2, .. }));
    let p = write(dir.path(), "ragged.xyz", b"0 0 0\n1 2 3 0 0 1\n");
    assert!(matches!(err(&p), Error::Parse { line: 2, .. }));
    // Missing coordinates, compressed data, empty clouds.
    let p = write(
        dir.path(),
        "noz.pcd",
        b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n0 0\n",
    );
    assert!(err(&p).to_string().contains("`z`"));
    let p = write(
        dir.path(),
        "lzf.pcd",
        &pcl_style("binary_compressed", 1, b"\0\0\0\0"),
    );
    assert!(err(&p).to_string().contains("binary_compressed"));
    let p = write(dir.path(), "empty.xyz", b"# nothing\n");
    assert!(matches!(err(&p), Error::Empty { .. }));
}

#[test]
fn non_finite_points_are_refused_or_dropped_with_a_count() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "nan.pcd",
        &pcl_style("ascii", 3, b"0 0 0 0\nnan nan nan 0\n1 1 1 0\n"),
    );
    let e = err(&p);
    assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
    let (c, dropped) = read_cloud_dropping_non_finite(&p).unwrap();
    assert_eq!((c.len(), dropped), (2, 1));
    assert_eq!(c.points[1], Point3::new(1.0, 1.0, 1.0));
}
