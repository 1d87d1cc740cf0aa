//! STL, ASCII and binary. Corners are welded by exact equality so closed solids share their edges.
//!
//! Written here rather than through `stl_io`, whose format probe takes any file starting with
//! `solid ` for ASCII (many binary exporters write that header) and which cannot check the
//! announced triangle count against the file size up front.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Point3;

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

/// Parses STL bytes, ASCII or binary.
///
/// A file is binary when its size is exactly `84 + 50·n` for the `n` in its header, or when it
/// does not start with `solid`; anything else is ASCII.
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<TriangleMesh> {
    let binary_size_matches = bytes.len() >= 84 && {
        let n = u64::from(u32::from_le_bytes([
            bytes[80], bytes[81], bytes[82], bytes[83],
        ]));
        84 + 50 * n == bytes.len() as u64
    };
    let starts_solid = bytes
        .iter()
        .skip_while(|b| b.is_ascii_whitespace())
        .take(5)
        .eq(b"solid".iter());
    if binary_size_matches || !starts_solid {
        read_binary(bytes, path)
    } else {
        read_ascii(bytes, path)
    }
}

fn read_binary(bytes: &[u8], path: &Path) -> Result<TriangleMesh> {
    if bytes.len() < 84 {
        return Err(Error::parse(
            path,
            0,
            format!(
                "binary stl needs an 84-byte header, the file has {} bytes",
                bytes.len()
            ),
        ));
    }
    let n = u64::from(u32::from_le_bytes([
        bytes[80], bytes[81], bytes[82], bytes[83],
    ]));
    let available = bytes.len() as u64 - 84;
    if 50 * n > available {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            what: "triangles",
            claimed: n,
            needed_bytes: 50 * n,
            available_bytes: available,
        });
    }
    let mut welder = Welder::default();
    let mut faces = Vec::with_capacity(n as usize);
    for t in 0..n as usize {
        let rec = &bytes[84 + 50 * t..84 + 50 * (t + 1)];
        let f = |k: usize| {
            f64::from(f32::from_le_bytes([
                rec[4 * k],
                rec[4 * k + 1],
                rec[4 * k + 2],
                rec[4 * k + 3],
            ]))
        };
        // Skip the stored facet normal (floats 0..3): it is recomputed from the corners.
        let mut face = [0u32; 3];
        for (c, slot) in face.iter_mut().enumerate() {
            let base = 3 + 3 * c;
            *slot = welder.index(Point3::new(f(base), f(base + 1), f(base + 2)));
        }
        faces.push(face);
    }
    Ok(TriangleMesh {
        vertices: welder.vertices,
        faces,
    })
}

fn read_ascii(bytes: &[u8], path: &Path) -> Result<TriangleMesh> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| Error::parse(path, 0, format!("ascii stl is not utf-8 text: {e}")))?;
    let mut welder = Welder::default();
    let mut faces = Vec::new();
    let mut corners: Vec<u32> = Vec::with_capacity(3);
    let mut facet_line = 0;
    for (l, line) in text.lines().enumerate() {
        let line_no = l + 1;
        let mut tokens = line.split_ascii_whitespace();
        match tokens.next() {
            Some("facet") => {
                corners.clear();
                facet_line = line_no;
            }
            Some("vertex") => {
                let c = super::parse_xyz(&mut tokens, path, line_no)?;
                if corners.len() == 3 {
                    return Err(Error::parse(
                        path,
                        line_no,
                        "facet has more than 3 vertices",
                    ));
                }
                corners.push(welder.index(Point3::new(c[0], c[1], c[2])));
            }
            Some("endfacet") => {
                if corners.len() != 3 {
                    return Err(Error::parse(
                        path,
                        facet_line,
                        format!("facet has {} vertices, expected 3", corners.len()),
                    ));
                }
                faces.push([corners[0], corners[1], corners[2]]);
                corners.clear();
            }
            Some("solid" | "endsolid" | "outer" | "endloop") | None => {}
            Some(other) => {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!("unexpected keyword `{other}`"),
                ));
            }
        }
    }
    Ok(TriangleMesh {
        vertices: welder.vertices,
        faces,
    })
}

/// Merges bit-identical corners into one vertex.
#[derive(Default)]
struct Welder {
    vertices: Vec<Point3<f64>>,
    index_of: HashMap<[u64; 3], u32>,
}

impl Welder {
    fn index(&mut self, p: Point3<f64>) -> u32 {
        // +0.0 and −0.0 are the same point.
        let key = [p.x + 0.0, p.y + 0.0, p.z + 0.0].map(f64::to_bits);
        *self.index_of.entry(key).or_insert_with(|| {
            self.vertices.push(p);
            (self.vertices.len() - 1) as u32
        })
    }
}
