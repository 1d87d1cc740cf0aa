//! PCD (Point Cloud Library) files, version 0.7: `DATA ascii`, `DATA binary` and
//! `DATA binary_compressed` (what PCL and Open3D write by default).
//!
//! Fields `x y z` are required, `normal_x normal_y normal_z` are read when present, every other
//! field is skipped. Types `F` (4 or 8 bytes), `I` and `U` (1, 2, 4 or 8 bytes) are understood.
//!
//! The header is trusted for nothing: every `COUNT` must be between 1 and [`MAX_PCD_COUNT`], the
//! record size and the number of values per point are computed with checked arithmetic, and the
//! announced number of points must fit in the bytes that follow the header (at least one byte per
//! value in binary, one character and one separator per value in ASCII) and stay below
//! [`crate::MAX_CLOUD_POINTS`] before anything is allocated for them.
//!
//! `binary_compressed` (PCL's `PCDWriter::writeBinaryCompressed`): after the header, the
//! compressed and the uncompressed size (two little-endian `u32`), then the LZF-compressed
//! data, which uncompressed is the records' fields one after the other (all points' `x`, then
//! all `y`, ...). The uncompressed size must be exactly points × record size, at most
//! [`MAX_PCD_UNCOMPRESSED`] bytes and at most [`LZF_MAX_RATIO`] × the compressed size (the most
//! LZF can expand), all checked before the output is allocated; the decoder ([`lzf_decompress`])
//! refuses a back-reference before the start, a run past the end and a short result.
//! LZF is decoded here by hand (about 40 lines): the crates.io `lzf` crate is marked deprecated
//! by its author, and the format is small and fully specified (liblzf's `lzf_d.c`).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::cloud::PointCloud;
use crate::cloud_io::MAX_CLOUD_POINTS;
use crate::error::{Error, Result};

/// The largest `COUNT` (values of one field per point) a PCD header may declare; real files use
/// 1 for coordinates and at most a few hundred for descriptors (FPFH: 33, SHOT: 352).
pub const MAX_PCD_COUNT: u64 = 4096;

/// Largest uncompressed data of a `binary_compressed` PCD (1 GiB).
pub const MAX_PCD_UNCOMPRESSED: u64 = 1 << 30;
/// The most LZF expands: a 3-byte back-reference copies 264 bytes.
pub const LZF_MAX_RATIO: u64 = 88;

/// How a PCD file stores its points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PcdEncoding {
    /// One text line per point, full `f64` precision.
    Ascii,
    /// Packed little-endian `f64` records (`SIZE 8`): exact round trips.
    Binary,
    /// Packed little-endian `f32` records (`SIZE 4`, `TYPE F`): what PCL's `PointXYZ` loaders
    /// expect; coordinates are rounded to `f32` (about 0.06 µm at 1 m).
    BinaryF32,
}

/// Decompresses LZF `input` into exactly `out_len` bytes (liblzf's format: a control byte
/// below 32 starts a literal run of `ctrl + 1` bytes; otherwise its top 3 bits are the
/// back-reference length − 2 (7: one more length byte follows), its low 5 bits and the next
/// byte the offset − 1). Errors on a malformed stream, never reads or writes out of bounds, and
/// allocates `out_len` bytes once.
pub fn lzf_decompress(input: &[u8], out_len: usize) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(out_len);
    let mut i = 0;
    while i < input.len() {
        let ctrl = input[i] as usize;
        i += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let run = input.get(i..i + len).ok_or_else(|| {
                format!(
                    "literal run of {len} bytes at byte {} passes the end of the data",
                    i - 1
                )
            })?;
            if out.len() + len > out_len {
                return Err(format!(
                    "data decompress to more than the announced {out_len} bytes"
                ));
            }
            out.extend_from_slice(run);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input
                    .get(i)
                    .ok_or("back-reference length passes the end of the data")?
                    as usize;
                i += 1;
            }
            len += 2;
            let low = *input
                .get(i)
                .ok_or("back-reference offset passes the end of the data")?
                as usize;
            i += 1;
            let offset = ((ctrl & 0x1f) << 8 | low) + 1;
            if offset > out.len() {
                return Err(format!(
                    "back-reference {offset} bytes back at output byte {} reaches before the start",
                    out.len()
                ));
            }
            if out.len() + len > out_len {
                return Err(format!(
                    "data decompress to more than the announced {out_len} bytes"
                ));
            }
            let start = out.len() - offset;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != out_len {
        return Err(format!(
            "data decompress to {} bytes, the header announces {out_len}",
            out.len()
        ));
    }
    Ok(out)
}

#[derive(Clone, Debug)]
struct Field {
    name: String,
    size: usize,
    kind: u8,
    /// Byte offset in a binary record / value offset in an ASCII line.
    offset: usize,
    value_offset: usize,
    /// Values per point.
    count: usize,
}

fn decode(bytes: &[u8], kind: u8, size: usize) -> Option<f64> {
    let b = |n: usize| bytes.get(..n);
    Some(match (kind, size) {
        (b'F', 4) => f64::from(f32::from_le_bytes(b(4)?.try_into().ok()?)),
        (b'F', 8) => f64::from_le_bytes(b(8)?.try_into().ok()?),
        (b'I', 1) => f64::from(i8::from_le_bytes(b(1)?.try_into().ok()?)),
        (b'I', 2) => f64::from(i16::from_le_bytes(b(2)?.try_into().ok()?)),
        (b'I', 4) => f64::from(i32::from_le_bytes(b(4)?.try_into().ok()?)),
        (b'I', 8) => i64::from_le_bytes(b(8)?.try_into().ok()?) as f64,
        (b'U', 1) => f64::from(b(1)?[0]),
        (b'U', 2) => f64::from(u16::from_le_bytes(b(2)?.try_into().ok()?)),
        (b'U', 4) => f64::from(u32::from_le_bytes(b(4)?.try_into().ok()?)),
        (b'U', 8) => u64::from_le_bytes(b(8)?.try_into().ok()?) as f64,
        _ => return None,
    })
}

/// Parses PCD bytes: `Header::parse`, `Layout::of` (the record layout, checked), the size
/// checks against the bytes present, then `read_binary` or `read_ascii`.
pub(crate) fn read(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let header = Header::parse(bytes, path)?;
    let line_no = header.lines;
    let layout = Layout::of(&header, path)?;
    let body = &bytes[header.body_start.min(bytes.len())..];
    let available = body.len() as u64;
    let n = layout.points;
    let (needed, what) = match header.data.as_str() {
        "binary" => ((layout.record as u64).saturating_mul(n), "points"),
        // At least one character and one separator per value.
        "ascii" => ((2 * layout.values as u64).saturating_mul(n), "points"),
        // The two sizes; the rest is checked in `read_binary_compressed`.
        "binary_compressed" => (8, "compressed sizes"),
        other => {
            return Err(Error::parse(
                path,
                line_no,
                format!("unknown DATA `{other}`"),
            ));
        }
    };
    if needed > available {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            what,
            claimed: n,
            needed_bytes: needed,
            available_bytes: available,
        });
    }
    if n > MAX_CLOUD_POINTS as u64 {
        return Err(Error::parse(
            path,
            line_no,
            format!("header announces {n} points, more than the limit of {MAX_CLOUD_POINTS}"),
        ));
    }
    match header.data.as_str() {
        "binary" => Ok(read_binary(body, n as usize, &layout)),
        "binary_compressed" => read_binary_compressed(body, n as usize, &layout, line_no, path),
        _ => read_ascii(body, n as usize, &layout, line_no, path),
    }
}

/// A PCD header as read, before any check of its consistency.
struct Header {
    names: Vec<String>,
    sizes: Vec<usize>,
    kinds: Vec<u8>,
    counts: Vec<usize>,
    n_points: Option<u64>,
    width_height: (Option<u64>, Option<u64>),
    /// The `DATA` value, lowercase.
    data: String,
    /// Byte offset of the data after the header.
    body_start: usize,
    /// Lines of the header (the `DATA` line is the last).
    lines: usize,
}

impl Header {
    /// Reads header lines up to and including `DATA`; unknown keywords and malformed values are
    /// errors naming the line.
    fn parse(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut h = Header {
            names: Vec::new(),
            sizes: Vec::new(),
            kinds: Vec::new(),
            counts: Vec::new(),
            n_points: None,
            width_height: (None, None),
            data: String::new(),
            body_start: 0,
            lines: 0,
        };
        let mut pos = 0;
        loop {
            if pos >= bytes.len() {
                return Err(Error::parse(
                    path,
                    h.lines,
                    "header ends without a `DATA` line",
                ));
            }
            let end = bytes[pos..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(bytes.len(), |e| pos + e);
            let line = std::str::from_utf8(&bytes[pos..end])
                .map_err(|_| Error::parse(path, h.lines + 1, "header line is not utf-8"))?;
            pos = (end + 1).min(bytes.len());
            h.lines += 1;
            if h.line(line, path)? {
                h.body_start = pos;
                return Ok(h);
            }
        }
    }

    /// Takes one header line; true at the `DATA` line.
    fn line(&mut self, line: &str, path: &Path) -> Result<bool> {
        let line_no = self.lines;
        let line = line.split('#').next().unwrap_or("").trim();
        let mut tok = line.split_ascii_whitespace();
        let Some(key) = tok.next() else {
            return Ok(false);
        };
        let rest: Vec<&str> = tok.collect();
        let ints = |what: &str| -> Result<Vec<u64>> {
            rest.iter()
                .map(|t| {
                    t.parse::<u64>().map_err(|_| {
                        Error::parse(path, line_no, format!("malformed {what} value `{t}`"))
                    })
                })
                .collect()
        };
        match key.to_ascii_uppercase().as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => self.names = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => self.sizes = ints("SIZE")?.into_iter().map(|v| v as usize).collect(),
            "TYPE" => {
                self.kinds = rest
                    .iter()
                    .map(|t| match t.as_bytes() {
                        [k @ (b'F' | b'I' | b'U')] => Ok(*k),
                        _ => Err(Error::parse(path, line_no, format!("unknown TYPE `{t}`"))),
                    })
                    .collect::<Result<_>>()?
            }
            "COUNT" => self.counts = ints("COUNT")?.into_iter().map(|v| v as usize).collect(),
            "WIDTH" => self.width_height.0 = ints("WIDTH")?.first().copied(),
            "HEIGHT" => self.width_height.1 = ints("HEIGHT")?.first().copied(),
            "POINTS" => self.n_points = ints("POINTS")?.first().copied(),
            "DATA" => {
                self.data = rest
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                return Ok(true);
            }
            other => {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!("unknown header keyword `{other}`"),
                ));
            }
        }
        Ok(false)
    }
}

/// The record layout a consistent header declares.
struct Layout {
    fields: Vec<Field>,
    /// The `x`, `y`, `z` fields (indices into `fields`).
    xyz: [usize; 3],
    /// The `normal_x`, `normal_y`, `normal_z` fields, when all three are present.
    normals: Option<[usize; 3]>,
    /// Bytes per binary record.
    record: usize,
    /// Values per ASCII line.
    values: usize,
    /// Points announced.
    points: u64,
}

impl Layout {
    /// Checks the header's lengths, counts, types and point count, and lays out the fields
    /// with checked arithmetic.
    fn of(h: &Header, path: &Path) -> Result<Self> {
        let line_no = h.lines;
        let names = &h.names;
        let counts = if h.counts.is_empty() {
            vec![1; names.len()]
        } else {
            h.counts.clone()
        };
        if names.is_empty()
            || h.sizes.len() != names.len()
            || h.kinds.len() != names.len()
            || counts.len() != names.len()
        {
            return Err(Error::parse(
                path,
                line_no,
                format!(
                    "FIELDS ({}), SIZE ({}), TYPE ({}) and COUNT ({}) must have the same length",
                    names.len(),
                    h.sizes.len(),
                    h.kinds.len(),
                    counts.len()
                ),
            ));
        }
        let points = match (h.n_points, h.width_height) {
            (Some(n), _) => n,
            (None, (Some(w), Some(h))) => w.saturating_mul(h),
            _ => {
                return Err(Error::parse(
                    path,
                    line_no,
                    "header has neither POINTS nor WIDTH and HEIGHT",
                ));
            }
        };
        let mut fields = Vec::with_capacity(names.len());
        let (mut offset, mut value_offset) = (0usize, 0usize);
        for i in 0..names.len() {
            let (size, kind) = (h.sizes[i], h.kinds[i]);
            if counts[i] == 0 || counts[i] as u64 > MAX_PCD_COUNT {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!(
                        "field `{}` has COUNT {}, expected 1 to {MAX_PCD_COUNT}",
                        names[i], counts[i]
                    ),
                ));
            }
            if decode(&[0u8; 8], kind, size).is_none() {
                return Err(Error::parse(
                    path,
                    line_no,
                    format!(
                        "field `{}` has unsupported TYPE {} SIZE {size}",
                        names[i], kind as char
                    ),
                ));
            }
            fields.push(Field {
                name: names[i].clone(),
                size,
                kind,
                offset,
                value_offset,
                count: counts[i],
            });
            // Bounded above: sizes ≤ 8 (checked by `decode`), counts ≤ MAX_PCD_COUNT, and at
            // most one field per header token.
            offset = size
                .checked_mul(counts[i])
                .and_then(|b| offset.checked_add(b))
                .ok_or_else(|| Error::parse(path, line_no, "record size overflows"))?;
            value_offset = value_offset
                .checked_add(counts[i])
                .ok_or_else(|| Error::parse(path, line_no, "values per point overflow"))?;
        }
        let find = |name: &str| fields.iter().position(|f| f.name == name);
        let [Some(x), Some(y), Some(z)] = [find("x"), find("y"), find("z")] else {
            return Err(Error::parse(
                path,
                0,
                "fields `x`, `y` and `z` are required",
            ));
        };
        let normals = match [find("normal_x"), find("normal_y"), find("normal_z")] {
            [Some(a), Some(b), Some(c)] => Some([a, b, c]),
            _ => None,
        };
        Ok(Self {
            fields,
            xyz: [x, y, z],
            normals,
            record: offset,
            values: value_offset,
            points,
        })
    }

    /// The point and (if declared) the normal of one record, each field read by `get`.
    fn point(
        &self,
        get: impl Fn(&Field) -> f64,
        points: &mut Vec<Point3<f64>>,
        normals: Option<&mut Vec<Vector3<f64>>>,
    ) {
        let v = |i: usize| get(&self.fields[i]);
        let [x, y, z] = self.xyz;
        points.push(Point3::new(v(x), v(y), v(z)));
        if let (Some([a, b, c]), Some(out)) = (self.normals, normals) {
            out.push(Vector3::new(v(a), v(b), v(c)));
        }
    }
}

/// `n` packed little-endian records (the caller checked that `body` holds them).
fn read_binary(body: &[u8], n: usize, layout: &Layout) -> PointCloud {
    let mut points = Vec::with_capacity(n);
    let mut normals = layout.normals.map(|_| Vec::with_capacity(n));
    let record = layout.record;
    for i in 0..n {
        let rec = &body[i * record..(i + 1) * record];
        let get = |f: &Field| decode(&rec[f.offset..], f.kind, f.size).unwrap_or(f64::NAN);
        layout.point(get, &mut points, normals.as_mut());
    }
    PointCloud { points, normals }
}

/// `n` records stored as PCL's `binary_compressed`: two little-endian `u32` sizes, then LZF data
/// that uncompressed is field-major (all points' first field, then the second, ...). Every size
/// is checked against the layout and the bytes present before the output is allocated.
fn read_binary_compressed(
    body: &[u8],
    n: usize,
    layout: &Layout,
    line_no: usize,
    path: &Path,
) -> Result<PointCloud> {
    let word =
        |k: usize| u32::from_le_bytes([body[k], body[k + 1], body[k + 2], body[k + 3]]) as u64;
    let (compressed, uncompressed) = (word(0), word(4));
    let data_bytes = &body[8..];
    let bad = |message: String| Error::parse(path, line_no, message);
    if compressed > data_bytes.len() as u64 {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            what: "compressed bytes",
            claimed: compressed,
            needed_bytes: compressed,
            available_bytes: data_bytes.len() as u64,
        });
    }
    let record = layout.record;
    let want = (record as u64).saturating_mul(n as u64);
    if uncompressed != want {
        return Err(bad(format!(
            "binary_compressed data announce {uncompressed} uncompressed bytes; {n} points of {record} bytes are {want}"
        )));
    }
    if uncompressed > MAX_PCD_UNCOMPRESSED
        || uncompressed > compressed.saturating_mul(LZF_MAX_RATIO).saturating_add(264)
    {
        return Err(bad(format!(
            "binary_compressed data announce {uncompressed} uncompressed bytes from {compressed} compressed; at most {LZF_MAX_RATIO} × the compressed size and {MAX_PCD_UNCOMPRESSED} bytes are accepted"
        )));
    }
    let raw = lzf_decompress(&data_bytes[..compressed as usize], uncompressed as usize)
        .map_err(|m| bad(format!("binary_compressed data: {m}")))?;
    let mut points = Vec::with_capacity(n);
    let mut normals = layout.normals.map(|_| Vec::with_capacity(n));
    for i in 0..n {
        // Field-major: field f's values of all points start at n · offset.
        let get = |f: &Field| {
            let at = n * f.offset + i * f.size * f.count;
            decode(&raw[at..], f.kind, f.size).unwrap_or(f64::NAN)
        };
        layout.point(get, &mut points, normals.as_mut());
    }
    Ok(PointCloud { points, normals })
}

/// `n` text lines of values (blank lines skipped); `header_lines` numbers the data lines in
/// errors.
fn read_ascii(
    body: &[u8],
    n: usize,
    layout: &Layout,
    header_lines: usize,
    path: &Path,
) -> Result<PointCloud> {
    let mut points = Vec::with_capacity(n);
    let mut normals = layout.normals.map(|_| Vec::with_capacity(n));
    let n_values = layout.values;
    let text = std::str::from_utf8(body)
        .map_err(|_| Error::parse(path, header_lines + 1, "ascii data is not utf-8"))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let mut values = Vec::with_capacity(n_values);
    for _ in 0..n {
        let Some((k, line)) = lines.next() else {
            return Err(Error::parse(
                path,
                0,
                format!("header announces {n} points, the data has {}", points.len()),
            ));
        };
        let data_line = header_lines + 1 + k;
        values.clear();
        for t in line.split_ascii_whitespace() {
            values.push(
                t.parse::<f64>().map_err(|_| {
                    Error::parse(path, data_line, format!("malformed number `{t}`"))
                })?,
            );
        }
        if values.len() != n_values {
            return Err(Error::parse(
                path,
                data_line,
                format!("{} values, the header declares {n_values}", values.len()),
            ));
        }
        layout.point(|f| values[f.value_offset], &mut points, normals.as_mut());
    }
    Ok(PointCloud { points, normals })
}

/// PCD bytes: `F 8` (double) fields for [`PcdEncoding::Binary`] and [`PcdEncoding::Ascii`], so
/// a round trip is exact; `F 4` for [`PcdEncoding::BinaryF32`].
pub(crate) fn write(cloud: &PointCloud, encoding: PcdEncoding) -> Vec<u8> {
    let n = cloud.len();
    let with_normals = cloud.normals.is_some();
    let names = if with_normals {
        "x y z normal_x normal_y normal_z"
    } else {
        "x y z"
    };
    let k = if with_normals { 6 } else { 3 };
    let rep = |s: &str| vec![s; k].join(" ");
    let mut h = String::new();
    let _ = writeln!(
        h,
        "# .PCD v0.7 - Point Cloud Data file format (written by sdf-data)"
    );
    let _ = writeln!(h, "VERSION 0.7");
    let _ = writeln!(h, "FIELDS {names}");
    let f32_data = encoding == PcdEncoding::BinaryF32;
    let _ = writeln!(h, "SIZE {}", rep(if f32_data { "4" } else { "8" }));
    let _ = writeln!(h, "TYPE {}", rep("F"));
    let _ = writeln!(h, "COUNT {}", rep("1"));
    let _ = writeln!(h, "WIDTH {n}");
    let _ = writeln!(h, "HEIGHT 1");
    let _ = writeln!(h, "VIEWPOINT 0 0 0 1 0 0 0");
    let _ = writeln!(h, "POINTS {n}");
    let _ = writeln!(
        h,
        "DATA {}",
        match encoding {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary | PcdEncoding::BinaryF32 => "binary",
        }
    );
    let mut out = h.into_bytes();
    for i in 0..n {
        let p = cloud.points[i];
        let mut vals = vec![p.x, p.y, p.z];
        if let Some(nr) = &cloud.normals {
            vals.extend_from_slice(&[nr[i].x, nr[i].y, nr[i].z]);
        }
        match encoding {
            PcdEncoding::Binary => {
                for v in vals {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            PcdEncoding::BinaryF32 => {
                for v in vals {
                    out.extend_from_slice(&(v as f32).to_le_bytes());
                }
            }
            PcdEncoding::Ascii => {
                let line: Vec<String> = vals.iter().map(|v| format!("{v:?}")).collect();
                out.extend_from_slice(line.join(" ").as_bytes());
                out.push(b'\n');
            }
        }
    }
    out
}
