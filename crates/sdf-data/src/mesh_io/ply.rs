//! PLY, ASCII and binary little-endian, read through `ply-rs-bw`; written here (binary little-endian or ASCII).
//!
//! Shared by meshes (`vertex` + `face` elements) and point clouds (`vertex` only, optional normals).

use std::io::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{DefaultElement, Encoding, Header, Property, PropertyType, ScalarType};

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

/// The geometric content of a PLY file.
pub(crate) struct PlyData {
    /// `vertex` element positions.
    pub vertices: Vec<Point3<f64>>,
    /// Normals when the vertices carry `nx`, `ny`, `nz`.
    pub normals: Option<Vec<Vector3<f64>>>,
    /// Polygons of the `face` element (raw indices), empty without one.
    pub polygons: Vec<Vec<i64>>,
}

impl PlyData {
    /// Fan-triangulates the polygons, checking every index.
    pub fn into_mesh(self, path: &Path) -> Result<TriangleMesh> {
        let n = self.vertices.len();
        let mut faces = Vec::with_capacity(self.polygons.len());
        for poly in &self.polygons {
            for &i in poly {
                if i < 0 || i as usize >= n {
                    return Err(Error::FaceIndexOutOfRange {
                        path: path.to_path_buf(),
                        face: faces.len(),
                        index: i,
                        n_vertices: n,
                    });
                }
            }
            if poly.len() < 3 {
                return Err(Error::parse(
                    path,
                    0,
                    format!(
                        "face {} has {} vertices, expected at least 3",
                        faces.len(),
                        poly.len()
                    ),
                ));
            }
            for k in 1..poly.len() - 1 {
                faces.push([poly[0] as u32, poly[k] as u32, poly[k + 1] as u32]);
            }
        }
        Ok(TriangleMesh {
            vertices: self.vertices,
            faces,
        })
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Byte offset just after the `end_header` line, if any.
fn header_end(bytes: &[u8]) -> Option<usize> {
    let key = b"end_header";
    let pos = bytes.windows(key.len()).position(|w| w == key)?;
    let nl = bytes[pos..].iter().position(|&b| b == b'\n')?;
    Some(pos + nl + 1)
}

/// Refuses headers whose element counts cannot fit in the bytes that follow.
fn check_sizes(header: &Header, available: u64, path: &Path) -> Result<()> {
    let mut needed: u64 = 0;
    for el in header.elements.values() {
        // Minimum bytes one element takes: binary = its scalars (lists may be empty, so only their
        // count); ASCII = one character and one separator per value.
        let per: u64 = el
            .properties
            .values()
            .map(|p| match (&header.encoding, &p.data_type) {
                (Encoding::Ascii, _) => 2,
                (_, PropertyType::Scalar(t)) => scalar_size(t),
                (_, PropertyType::List(count, _)) => scalar_size(count),
            })
            .sum::<u64>()
            .max(1);
        let el_needed = (el.count as u64).saturating_mul(per);
        needed = needed.saturating_add(el_needed);
        if needed > available {
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                what: if el.name == "face" {
                    "faces"
                } else if el.name == "vertex" {
                    "vertices"
                } else {
                    "elements"
                },
                claimed: el.count as u64,
                needed_bytes: needed,
                available_bytes: available,
            });
        }
    }
    Ok(())
}

fn as_f64(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => f64::from(v),
        Property::UChar(v) => f64::from(v),
        Property::Short(v) => f64::from(v),
        Property::UShort(v) => f64::from(v),
        Property::Int(v) => f64::from(v),
        Property::UInt(v) => f64::from(v),
        Property::Float(v) => f64::from(v),
        Property::Double(v) => v,
        _ => return None,
    })
}

fn as_index_list(p: &Property) -> Option<Vec<i64>> {
    Some(match p {
        Property::ListChar(v) => v.iter().map(|&i| i64::from(i)).collect(),
        Property::ListUChar(v) => v.iter().map(|&i| i64::from(i)).collect(),
        Property::ListShort(v) => v.iter().map(|&i| i64::from(i)).collect(),
        Property::ListUShort(v) => v.iter().map(|&i| i64::from(i)).collect(),
        Property::ListInt(v) => v.iter().map(|&i| i64::from(i)).collect(),
        Property::ListUInt(v) => v.iter().map(|&i| i64::from(i)).collect(),
        _ => return None,
    })
}

/// Parses PLY bytes into vertices, optional normals and polygons.
pub(crate) fn read_ply_data(bytes: &[u8], path: &Path) -> Result<PlyData> {
    if !bytes.starts_with(b"ply") {
        return Err(Error::parse(path, 1, "file does not start with `ply`"));
    }
    let end = header_end(bytes).ok_or_else(|| Error::parse(path, 0, "no `end_header` line"))?;
    let parser = Parser::<DefaultElement>::new();
    let mut reader = Reader::new(std::io::Cursor::new(bytes));
    let header = parser
        .read_header(&mut reader)
        .map_err(|e| Error::parse(path, e.line().unwrap_or(0), format!("bad header: {e}")))?;
    if header.encoding == Encoding::BinaryBigEndian {
        return Err(Error::parse(
            path,
            0,
            "binary big-endian ply is not supported (ascii and binary little-endian are)",
        ));
    }
    check_sizes(&header, (bytes.len() - end) as u64, path)?;
    let vertex_def = header
        .elements
        .get("vertex")
        .ok_or_else(|| Error::parse(path, 0, "no `vertex` element"))?;
    for axis in ["x", "y", "z"] {
        match vertex_def.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            _ => {
                return Err(Error::parse(
                    path,
                    0,
                    format!("`vertex` element has no scalar property `{axis}`"),
                ));
            }
        }
    }
    let has_normals = ["nx", "ny", "nz"]
        .iter()
        .all(|a| vertex_def.properties.contains_key(*a));
    let payload = parser
        .read_payload(&mut reader, &header)
        .map_err(|e| Error::parse(path, e.line().unwrap_or(0), format!("bad data: {e}")))?;

    let get = |el: &DefaultElement, key: &str, i: usize| -> Result<f64> {
        el.get(key)
            .and_then(as_f64)
            .ok_or_else(|| Error::parse(path, 0, format!("vertex {i} has no numeric `{key}`")))
    };
    let empty = Vec::new();
    let vertex_els = payload.get("vertex").unwrap_or(&empty);
    let mut vertices = Vec::with_capacity(vertex_els.len());
    let mut normals = Vec::with_capacity(if has_normals { vertex_els.len() } else { 0 });
    for (i, el) in vertex_els.iter().enumerate() {
        vertices.push(Point3::new(
            get(el, "x", i)?,
            get(el, "y", i)?,
            get(el, "z", i)?,
        ));
        if has_normals {
            normals.push(Vector3::new(
                get(el, "nx", i)?,
                get(el, "ny", i)?,
                get(el, "nz", i)?,
            ));
        }
    }
    let mut polygons = Vec::new();
    if let Some(face_els) = payload.get("face") {
        polygons.reserve(face_els.len());
        for (f, el) in face_els.iter().enumerate() {
            let list = el
                .get("vertex_indices")
                .or_else(|| el.get("vertex_index"))
                .and_then(as_index_list)
                .ok_or_else(|| {
                    Error::parse(
                        path,
                        0,
                        format!("face {f} has no integer list `vertex_indices`"),
                    )
                })?;
            polygons.push(list);
        }
    }
    Ok(PlyData {
        vertices,
        normals: has_normals.then_some(normals),
        polygons,
    })
}

/// PLY bytes: `double` vertices (and normals), `uchar`/`uint` face lists; binary little-endian or ASCII.
pub(crate) fn write_ply_bytes(
    vertices: &[Point3<f64>],
    normals: Option<&[Vector3<f64>]>,
    faces: Option<&[[u32; 3]]>,
    binary: bool,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(256 + vertices.len() * 48 + faces.map_or(0, |f| f.len() * 13));
    let _ = writeln!(out, "ply");
    let _ = writeln!(
        out,
        "format {} 1.0",
        if binary {
            "binary_little_endian"
        } else {
            "ascii"
        }
    );
    let _ = writeln!(out, "comment written by sdf-data");
    let _ = writeln!(out, "element vertex {}", vertices.len());
    for a in ["x", "y", "z"] {
        let _ = writeln!(out, "property double {a}");
    }
    if normals.is_some() {
        for a in ["nx", "ny", "nz"] {
            let _ = writeln!(out, "property double {a}");
        }
    }
    if let Some(faces) = faces {
        let _ = writeln!(out, "element face {}", faces.len());
        let _ = writeln!(out, "property list uchar uint vertex_indices");
    }
    let _ = writeln!(out, "end_header");
    for (i, v) in vertices.iter().enumerate() {
        let n = normals.map(|n| n[i]);
        if binary {
            for c in [v.x, v.y, v.z] {
                out.extend_from_slice(&c.to_le_bytes());
            }
            if let Some(n) = n {
                for c in [n.x, n.y, n.z] {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
        } else {
            let _ = write!(out, "{:?} {:?} {:?}", v.x, v.y, v.z);
            if let Some(n) = n {
                let _ = write!(out, " {:?} {:?} {:?}", n.x, n.y, n.z);
            }
            let _ = writeln!(out);
        }
    }
    for f in faces.unwrap_or(&[]) {
        if binary {
            out.push(3);
            for i in f {
                out.extend_from_slice(&i.to_le_bytes());
            }
        } else {
            let _ = writeln!(out, "3 {} {} {}", f[0], f[1], f[2]);
        }
    }
    out
}
