//! Wavefront OBJ: `v` and `f` records (other records ignored), polygons fan-triangulated.
//!
//! Written here rather than through `tobj` because `tobj` splits vertices per group/object
//! (which breaks the shared edges a watertightness check needs) and reports no line numbers.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Point3;

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

/// Parses an OBJ file's bytes.
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<TriangleMesh> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| Error::parse(path, 0, format!("not utf-8 text: {e}")))?;
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    let mut polygon: Vec<u32> = Vec::new();
    for (l, line) in text.lines().enumerate() {
        let line_no = l + 1;
        let line = line.split('#').next().unwrap_or("");
        let mut tokens = line.split_ascii_whitespace();
        match tokens.next() {
            Some("v") => {
                let c = super::parse_xyz(&mut tokens, path, line_no)?;
                vertices.push(Point3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                polygon.clear();
                for tok in tokens {
                    let first = tok.split('/').next().unwrap_or("");
                    let idx: i64 = first.parse().map_err(|_| {
                        Error::parse(path, line_no, format!("malformed face index `{tok}`"))
                    })?;
                    let n = vertices.len() as i64;
                    // OBJ indices are 1-based; negative ones count back from the last vertex so far.
                    let resolved = if idx > 0 { idx - 1 } else { n + idx };
                    if idx == 0 || resolved < 0 || resolved >= n {
                        return Err(Error::FaceIndexOutOfRange {
                            path: path.to_path_buf(),
                            face: faces.len(),
                            index: idx,
                            n_vertices: vertices.len(),
                        });
                    }
                    polygon.push(resolved as u32);
                }
                if polygon.len() < 3 {
                    return Err(Error::parse(
                        path,
                        line_no,
                        format!("face has {} vertices, expected at least 3", polygon.len()),
                    ));
                }
                for k in 1..polygon.len() - 1 {
                    faces.push([polygon[0], polygon[k], polygon[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(TriangleMesh { vertices, faces })
}

/// OBJ text of a mesh (full `f64` precision, 1-based faces).
pub(crate) fn write(mesh: &TriangleMesh) -> Vec<u8> {
    let mut s = String::with_capacity(mesh.vertices.len() * 60 + mesh.faces.len() * 24);
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {:?} {:?} {:?}", v.x, v.y, v.z);
    }
    for f in &mesh.faces {
        let _ = writeln!(s, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    s.into_bytes()
}
