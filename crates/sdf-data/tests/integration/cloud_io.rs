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
        for name in ["c.ply", "c.xyz", "c.txt"] {
            let p = dir.path().join(name);
            write_cloud(&p, &c).unwrap();
            assert_eq!(read_cloud(&p).unwrap(), c, "{name} normals={normals}");
        }
        // PCD: float32 by default (`SIZE 4`, PCL's PointXYZ), exact after rounding to f32;
        // f64 (`SIZE 8`) on request, exact.
        let p = dir.path().join("c.pcd");
        write_cloud(&p, &c).unwrap();
        let text = std::fs::read(&p).unwrap();
        let header = String::from_utf8_lossy(&text[..text.len().min(300)]).into_owned();
        assert!(
            header.contains("SIZE 4 4 4") && header.contains("TYPE F F F"),
            "{header}"
        );
        let rounded = PointCloud {
            points: c
                .points
                .iter()
                .map(|q| q.map(|v| f64::from(v as f32)))
                .collect(),
            normals: c
                .normals
                .as_ref()
                .map(|n| n.iter().map(|v| v.map(|x| f64::from(x as f32))).collect()),
        };
        assert_eq!(
            read_cloud(&p).unwrap(),
            rounded,
            "pcd f32 normals={normals}"
        );
        write_cloud_with(&p, &c, PcdEncoding::Binary).unwrap();
        assert_eq!(read_cloud(&p).unwrap(), c, "pcd f64 normals={normals}");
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
    assert!(matches!(err(&p), Error::Truncated { .. }), "{}", err(&p));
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

/// The header reproductions of issue 18: each must be a clear error naming the file, never a
/// panic or an allocation sized by the header.
fn pcd_header(count: &str, points: &str, data: &str) -> Vec<u8> {
    format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT {count}\nWIDTH 1\nHEIGHT 1\nPOINTS {points}\nDATA {data}\n"
    )
    .into_bytes()
}

fn pcd_error(bytes: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "bad.pcd", bytes);
    let e = read_cloud(&p).expect_err("a malformed header must be refused");
    let msg = e.to_string();
    assert!(msg.contains("bad.pcd"), "error names the file: {msg}");
    msg
}

#[test]
fn pcd_count_zero_is_refused_not_an_index_out_of_bounds() {
    // Was: index out of bounds in cloud_io/pcd.rs (the ASCII values of `z` do not exist).
    let mut b = pcd_header("1 1 0", "1", "ascii");
    b.extend_from_slice(b"1 2\n");
    let msg = pcd_error(&b);
    assert!(msg.contains("COUNT 0"), "{msg}");
    let mut b = pcd_header("1 1 0", "1", "binary");
    b.extend_from_slice(&[0u8; 8]);
    assert!(pcd_error(&b).contains("COUNT 0"));
}

#[test]
fn pcd_wrapping_count_is_refused_not_a_slice_panic() {
    // Was: `size * count` wrapped to a tiny record and a slice out of range panicked.
    // 4 · 2^62 = 2^64 ≡ 0.
    let mut b = pcd_header("1 1 4611686018427387904", "1", "binary");
    b.extend_from_slice(&[0u8; 12]);
    let msg = pcd_error(&b);
    assert!(msg.contains("COUNT 4611686018427387904"), "{msg}");
}

#[test]
fn pcd_huge_points_with_empty_records_is_refused_before_allocating() {
    // Was: `COUNT 0 0 0` made records of 0 bytes, so 10^11 points "fit" in 143 bytes and the
    // reader aborted allocating 2.4 TB.
    let b = pcd_header("0 0 0", "100000000000", "binary");
    assert!(pcd_error(&b).contains("COUNT 0"));
    // With valid counts the same announcement is compared with the bytes that follow.
    let b = pcd_header("1 1 1", "100000000000", "binary");
    let msg = pcd_error(&b);
    assert!(msg.contains("100000000000 points"), "{msg}");
}

/// `.npy` bytes written the way NumPy 1.x writes `np.save` (version 1.0 header, 64-byte aligned).
fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&((dict.len() + pad + 1) as u16).to_le_bytes());
    b.extend_from_slice(dict.as_bytes());
    b.extend(std::iter::repeat_n(b' ', pad));
    b.push(b'\n');
    b.extend_from_slice(data);
    b
}

#[test]
fn npy_float32_and_float64_clouds_read() {
    let dir = tempfile::tempdir().unwrap();
    let v = [0.5f64, -1.25, 2.0, 1.0, 2.0, 3.0];
    let f8: Vec<u8> = v.iter().flat_map(|c| c.to_le_bytes()).collect();
    let f4: Vec<u8> = v.iter().flat_map(|c| (*c as f32).to_le_bytes()).collect();
    let f4be: Vec<u8> = v.iter().flat_map(|c| (*c as f32).to_be_bytes()).collect();
    let expected = vec![Point3::new(0.5, -1.25, 2.0), Point3::new(1.0, 2.0, 3.0)];
    for (descr, data) in [("<f8", &f8), ("<f4", &f4), (">f4", &f4be)] {
        let p = write(dir.path(), "c.npy", &npy(descr, "(2, 3)", data));
        assert_eq!(read_cloud(&p).unwrap().points, expected, "{descr}");
    }
    // Round trip through the writer.
    let c = PointCloud::from_points(expected.clone());
    let p = dir.path().join("w.npy");
    write_cloud(&p, &c).unwrap();
    assert_eq!(read_cloud(&p).unwrap(), c);
}

#[test]
fn npy_headers_are_checked_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(Vec<u8>, &str); 6] = [
        (
            npy("<f8", "(100000000000, 3)", &[0u8; 48]),
            "100000000000 points",
        ),
        (npy("<f8", "(2, 4)", &[0u8; 64]), "expected (n, 3)"),
        (npy("<i8", "(2, 3)", &[0u8; 48]), "dtype `<i8`"),
        (npy("<f8", "(2, 3)", &[0u8; 40]), "points"),
        (npy("<f8", "(1, 3)", &[0u8; 48]), "needs 24 bytes"),
        (b"\x93NUMPY\x01\x00\xff\xff{".to_vec(), "header"),
    ];
    for (bytes, needle) in cases {
        let p = write(dir.path(), "bad.npy", &bytes);
        let msg = read_cloud(&p).expect_err(needle).to_string();
        assert!(
            msg.contains("bad.npy") && msg.contains(needle),
            "{needle}: {msg}"
        );
    }
    let p = write(dir.path(), "f.npy", &npy("<f8", "(1, 3)", &[0u8; 24]));
    assert_eq!(read_cloud(&p).unwrap().len(), 1);
    let fortran = std::fs::read(&p)
        .unwrap()
        .windows(5)
        .position(|w| w == b"False")
        .unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b.splice(fortran..fortran + 5, *b"True ");
    let p = write(dir.path(), "bad.npy", &b);
    assert!(read_cloud(&p).unwrap_err().to_string().contains("Fortran"));
}

#[test]
fn lzf_decodes_by_the_format_and_refuses_malformed_streams() {
    // By hand from the format: literal run of 3 ("abc"), then a back-reference of length 9
    // (top bits 7, extra length byte 0) from 3 back.
    let out = sdf_data::lzf_decompress(&[0x02, b'a', b'b', b'c', 0xE0, 0x00, 0x02], 12).unwrap();
    assert_eq!(out, b"abcabcabcabc");
    // A back-reference before the start, a literal past the end, too much and too little data.
    assert!(
        sdf_data::lzf_decompress(&[0x20, 0x05], 3)
            .unwrap_err()
            .contains("before the start")
    );
    assert!(
        sdf_data::lzf_decompress(&[0x05, 1, 2], 6)
            .unwrap_err()
            .contains("end")
    );
    assert!(sdf_data::lzf_decompress(&[0x02, 1, 2, 3], 2).is_err());
    assert!(sdf_data::lzf_decompress(&[0x02, 1, 2, 3], 4).is_err());
}

/// The PCL layout of `binary_compressed`: fields one after the other, LZF with a header of
/// compressed and uncompressed sizes.
fn compressed_pcd(lzf: &[u8], uncompressed: u32, n: usize) -> Vec<u8> {
    let mut body = (lzf.len() as u32).to_le_bytes().to_vec();
    body.extend_from_slice(&uncompressed.to_le_bytes());
    body.extend_from_slice(lzf);
    pcl_style("binary_compressed", n, &body)
}

#[test]
fn pcd_binary_compressed_reads_the_pcl_layout() {
    let dir = tempfile::tempdir().unwrap();
    let pts = [[0.5f32, -1.25, 2.0], [1.0, 2.0, 3.0], [-0.125, 0.0, 7.5]];
    // Field-major: x of every point, then y, then z, then rgb.
    let mut raw = Vec::new();
    for k in 0..3 {
        for p in &pts {
            raw.extend_from_slice(&p[k].to_le_bytes());
        }
    }
    // 36 bytes of coordinates as literal runs of 32 and 4, then rgb: one 4-byte literal and a
    // back-reference of 8 bytes from 4 back (the three rgb values are equal).
    let mut lzf = vec![31u8];
    lzf.extend_from_slice(&raw[..32]);
    lzf.push(3);
    lzf.extend_from_slice(&raw[32..]);
    lzf.push(3);
    lzf.extend_from_slice(&0xff00ffu32.to_le_bytes());
    lzf.extend_from_slice(&[6 << 5, 3]);
    let p = write(dir.path(), "c.pcd", &compressed_pcd(&lzf, 48, 3));
    let c = read_cloud(&p).unwrap();
    let expect: Vec<Point3<f64>> = pts
        .iter()
        .map(|p| Point3::new(p[0].into(), p[1].into(), p[2].into()))
        .collect();
    assert_eq!(c.points, expect);

    // The uncompressed size must be points × record.
    let p = write(dir.path(), "size.pcd", &compressed_pcd(&lzf, 44, 3));
    assert!(err(&p).to_string().contains("48"), "{}", err(&p));
    // A huge claim (4 G points' worth from 10 bytes) is refused before anything is allocated.
    let p = write(
        dir.path(),
        "huge.pcd",
        &compressed_pcd(&[0u8; 10], u32::MAX - 15, (u32::MAX / 16) as usize),
    );
    let e = err(&p).to_string();
    assert!(e.contains("points") || e.contains("compressed"), "{e}");
    // More compressed bytes announced than follow.
    let mut bad = compressed_pcd(&lzf, 48, 3);
    bad.truncate(bad.len() - 5);
    let p = write(dir.path(), "short.pcd", &bad);
    assert!(matches!(err(&p), Error::Truncated { .. }), "{}", err(&p));
    // A malformed stream names the problem.
    let mut broken = lzf.clone();
    let last = broken.len() - 1;
    broken[last] = 200; // a back-reference far before the start
    let p = write(dir.path(), "broken.pcd", &compressed_pcd(&broken, 48, 3));
    assert!(
        err(&p).to_string().contains("before the start"),
        "{}",
        err(&p)
    );
}
