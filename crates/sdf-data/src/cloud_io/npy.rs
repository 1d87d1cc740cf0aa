//! NumPy `.npy` point arrays: shape `(n, 3)`, `float32` or `float64` (either byte order), C order.
//!
//! Format (NumPy's `format.rst`): the magic `\x93NUMPY`, a major and minor version byte, the
//! header length (`u16` little-endian in version 1, `u32` in versions 2 and 3), then a Python
//! dict literal `{'descr': '<f8', 'fortran_order': False, 'shape': (n, 3), }`, then the raw
//! values. Written here rather than through `npyz` so that nothing is allocated before the shape
//! is checked against the file's length: the header may be at most [`MAX_NPY_HEADER`] bytes, the
//! data must be exactly `n · 3 · itemsize` bytes, and `n` at most [`crate::MAX_CLOUD_POINTS`].

use std::path::Path;

use nalgebra::Point3;

use crate::cloud_io::MAX_CLOUD_POINTS;
use crate::error::{Error, Result};

/// The largest `.npy` header this reader accepts (NumPy's own reader refuses headers over 10 000
/// bytes unless told otherwise).
pub const MAX_NPY_HEADER: usize = 65_536;

const MAGIC: &[u8] = b"\x93NUMPY";

/// A value of the header dict.
#[derive(Debug, PartialEq)]
enum Value {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

/// Parses the header dict literal; only the value kinds `.npy` headers use are understood.
fn parse_header(text: &str) -> std::result::Result<Vec<(String, Value)>, String> {
    let s = text.trim();
    let inner = s
        .strip_prefix('{')
        .and_then(|r| r.strip_suffix('}'))
        .ok_or_else(|| format!("header `{s}` is not a dict literal"))?;
    let mut out = Vec::new();
    let mut rest = inner.trim_start();
    while !rest.is_empty() {
        let (key, r) = parse_str(rest)?;
        let r = r
            .trim_start()
            .strip_prefix(':')
            .ok_or_else(|| format!("expected `:` after key `{key}`"))?
            .trim_start();
        let (value, r) = if r.starts_with('\'') || r.starts_with('"') {
            let (v, r) = parse_str(r)?;
            (Value::Str(v), r)
        } else if let Some(r) = r.strip_prefix("True") {
            (Value::Bool(true), r)
        } else if let Some(r) = r.strip_prefix("False") {
            (Value::Bool(false), r)
        } else if let Some(r) = r.strip_prefix('(') {
            let end = r
                .find(')')
                .ok_or_else(|| format!("unclosed tuple for `{key}`"))?;
            let dims = r[..end]
                .split(',')
                .map(str::trim)
                .filter(|t| !t.is_empty())
                .map(|t| {
                    t.parse::<u64>()
                        .map_err(|_| format!("dimension `{t}` of `{key}` is not an integer"))
                })
                .collect::<std::result::Result<Vec<u64>, String>>()?;
            (Value::Tuple(dims), &r[end + 1..])
        } else {
            return Err(format!("unsupported value for `{key}`"));
        };
        out.push((key, value));
        rest = r.trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
        if !(rest.is_empty() || rest.starts_with('\'') || rest.starts_with('"')) {
            return Err(format!(
                "unexpected `{}` in header",
                rest.chars().next().unwrap_or(' ')
            ));
        }
    }
    Ok(out)
}

/// A quoted string literal at the start of `s` (no escapes: `.npy` keys and dtypes have none).
fn parse_str(s: &str) -> std::result::Result<(String, &str), String> {
    let quote = s.chars().next().filter(|c| *c == '\'' || *c == '"');
    let q = quote.ok_or_else(|| "expected a quoted key".to_string())?;
    let body = &s[1..];
    let end = body
        .find(q)
        .ok_or_else(|| "unterminated string in header".to_string())?;
    Ok((body[..end].to_string(), &body[end + 1..]))
}

/// Parses `.npy` bytes holding an `(n, 3)` float array into points; `path` names the file in errors.
pub fn read_npy_points(bytes: &[u8], path: &Path) -> Result<Vec<Point3<f64>>> {
    let bad = |message: String| Error::parse(path, 0, message);
    if !bytes.starts_with(MAGIC) || bytes.len() < MAGIC.len() + 2 {
        return Err(bad("not a .npy file (no `\\x93NUMPY` magic)".into()));
    }
    let major = bytes[MAGIC.len()];
    let (len_bytes, start) = match major {
        1 => (2, MAGIC.len() + 4),
        2 | 3 => (4, MAGIC.len() + 6),
        v => {
            return Err(bad(format!(
                ".npy format version {v} (versions 1 to 3 are read)"
            )));
        }
    };
    if bytes.len() < start {
        return Err(bad(format!(
            "{} bytes, shorter than a .npy preamble",
            bytes.len()
        )));
    }
    let len_field = &bytes[MAGIC.len() + 2..start];
    let header_len = if len_bytes == 2 {
        usize::from(u16::from_le_bytes([len_field[0], len_field[1]]))
    } else {
        u32::from_le_bytes([len_field[0], len_field[1], len_field[2], len_field[3]]) as usize
    };
    if header_len > MAX_NPY_HEADER {
        return Err(bad(format!(
            "header of {header_len} bytes, more than the limit of {MAX_NPY_HEADER}"
        )));
    }
    let data_start = start + header_len;
    if data_start > bytes.len() {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            what: "header bytes",
            claimed: header_len as u64,
            needed_bytes: header_len as u64,
            available_bytes: (bytes.len() - start) as u64,
        });
    }
    let text = std::str::from_utf8(&bytes[start..data_start])
        .map_err(|_| bad("header is not utf-8 text".into()))?;
    let entries = parse_header(text).map_err(|m| bad(format!("malformed header: {m}")))?;
    let get = |key: &str| entries.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    let descr = match get("descr") {
        Some(Value::Str(d)) => d.as_str(),
        _ => return Err(bad("header has no string `descr`".into())),
    };
    let (size, little) = match descr {
        "<f4" => (4, true),
        "<f8" => (8, true),
        ">f4" => (4, false),
        ">f8" => (8, false),
        other => {
            return Err(bad(format!(
                "dtype `{other}`, expected float32 or float64 (`<f4`, `<f8`, `>f4`, `>f8`)"
            )));
        }
    };
    match get("fortran_order") {
        Some(Value::Bool(false)) => {}
        Some(Value::Bool(true)) => {
            return Err(bad("array is in Fortran order; save it in C order".into()));
        }
        _ => return Err(bad("header has no boolean `fortran_order`".into())),
    }
    let shape = match get("shape") {
        Some(Value::Tuple(s)) => s.clone(),
        _ => return Err(bad("header has no tuple `shape`".into())),
    };
    if shape.len() != 2 || shape[1] != 3 {
        return Err(bad(format!("shape {shape:?}, expected (n, 3)")));
    }
    let n = shape[0];
    let available = (bytes.len() - data_start) as u64;
    let needed = n.saturating_mul(3 * size as u64);
    if needed > available {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            what: "points",
            claimed: n,
            needed_bytes: needed,
            available_bytes: available,
        });
    }
    if needed != available {
        return Err(bad(format!(
            "shape ({n}, 3) needs {needed} bytes of data, the file has {available}"
        )));
    }
    if n > MAX_CLOUD_POINTS as u64 {
        return Err(bad(format!(
            "{n} points, more than the limit of {MAX_CLOUD_POINTS}"
        )));
    }
    let data = &bytes[data_start..];
    let value = |c: &[u8]| -> f64 {
        match (size, little) {
            (4, true) => f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            (4, false) => f64::from(f32::from_be_bytes([c[0], c[1], c[2], c[3]])),
            (_, true) => f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
            (_, false) => f64::from_be_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
        }
    };
    Ok(data
        .chunks_exact(3 * size)
        .map(|p| {
            Point3::new(
                value(&p[..size]),
                value(&p[size..2 * size]),
                value(&p[2 * size..]),
            )
        })
        .collect())
}

/// `.npy` bytes (version 1, `<f8`, C order) of an `(n, 3)` array.
pub(crate) fn write_npy_points(points: &[Point3<f64>]) -> Vec<u8> {
    let dict = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, 3), }}",
        points.len()
    );
    // Pad with spaces so that the data starts on a 64-byte boundary, ending with a newline.
    let unpadded = MAGIC.len() + 4 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header_len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(MAGIC.len() + 4 + header_len + points.len() * 24);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    for p in points {
        for c in [p.x, p.y, p.z] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_dict_parses() {
        let h = parse_header("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }  \n");
        assert_eq!(
            h.unwrap(),
            vec![
                ("descr".into(), Value::Str("<f4".into())),
                ("fortran_order".into(), Value::Bool(false)),
                ("shape".into(), Value::Tuple(vec![2, 3])),
            ]
        );
        assert!(parse_header("{'shape': (2, x)}").is_err());
        assert!(parse_header("'descr': '<f4'").is_err());
    }
}
