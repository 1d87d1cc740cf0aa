//! CSV tables of numbers through the `csv` crate: the workspace's one joint-trajectory format
//! and the plain numeric tables beside it (task parameters, query results).
//!
//! The joint-trajectory CSV (read by [`read_joint_csv`], written by [`write_joint_csv`]) is
//! used by `robot-io` (`cargo xtask fk`, `ik --approach`) and by `nfmp` (demonstration
//! `trajectory.csv` files and inferred trajectories):
//!
//! ```text
//! time_s,panda_joint1,panda_joint2,...   header: optional time column, then the joint names
//! 0,0.1,-0.3,...                         one joint vector per row (rad or m), time in s
//! ```
//!
//! The first row is a header only if it names columns (every field a name: starts with a
//! letter or `_` and is not a number); a first field `time_s`, `time` or `t` makes the first
//! column the time, which must increase strictly. Blank lines and lines starting with `#` are
//! skipped; fields are trimmed. Every error names the file and the line.
//!
//! A reader refuses a file over [`MAX_CSV_BYTES`] with its size before reading it; nothing is
//! allocated from a count written in the file.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result, io};

/// Largest CSV file the readers of this module read (256 MiB).
pub const MAX_CSV_BYTES: u64 = 256 << 20;

/// Names a header may give the time column (the writer writes the first).
pub const TIME_COLUMN_NAMES: [&str; 3] = ["time_s", "time", "t"];

/// A joint trajectory read from CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct JointCsv {
    /// Joint names from the header line, if the file has one (without the time column).
    pub joint_names: Option<Vec<String>>,
    /// Times (s) when the header's first column is a time column.
    pub times_s: Option<Vec<f64>>,
    /// Joint vectors: `(n_rows, n_joints)`, rad or m.
    pub rows: Vec<Vec<f64>>,
}

/// A plain table of numbers read from CSV: an optional header of column names and the rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// Column names from the header line, if the file has one.
    pub names: Option<Vec<String>>,
    /// Rows, every one as wide as the first (and as the header).
    pub rows: Vec<Vec<f64>>,
}

/// Reads a whole file of at most `limit` bytes, refusing a larger one with its size before
/// anything is allocated (and a file that grows past the limit while being read).
pub fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let file = std::fs::File::open(path).map_err(io("opening", path))?;
    let size = file.metadata().map_err(io("reading", path))?.len();
    let too_large = |bytes| Error::TooLarge {
        path: path.to_path_buf(),
        bytes,
        limit,
    };
    if size > limit {
        return Err(too_large(size));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(io("reading", path))?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Reads a joint-trajectory CSV (at most [`MAX_CSV_BYTES`]); see the module docs for the
/// format.
///
/// A first row that is neither a header nor a row of numbers (a typo in a number, a mix of
/// names and numbers) is an error naming the file, the line and the field, never a dropped
/// point. With `expected_joints`, a header must list exactly those names in that order (after
/// an optional time column), and rows must have that many joint values.
pub fn read_joint_csv(path: &Path, expected_joints: Option<&[&str]>) -> Result<JointCsv> {
    parse_joint_csv(&read_limited(path, MAX_CSV_BYTES)?, path, expected_joints)
}

/// [`read_joint_csv`] on bytes already read; `path` names the source in errors.
pub fn parse_joint_csv(
    bytes: &[u8],
    path: &Path,
    expected_joints: Option<&[&str]>,
) -> Result<JointCsv> {
    let parsed = parse(bytes, path, expected_joints, true)?;
    Ok(JointCsv {
        joint_names: parsed.names,
        times_s: parsed.times,
        rows: parsed.rows,
    })
}

/// Reads a table of numbers (at most [`MAX_CSV_BYTES`]): an optional header of names, then
/// rows of finite numbers, all as wide as the first; no column is taken as time.
pub fn read_table(path: &Path) -> Result<Table> {
    parse_table(&read_limited(path, MAX_CSV_BYTES)?, path)
}

/// [`read_table`] on bytes already read; `path` names the source in errors.
pub fn parse_table(bytes: &[u8], path: &Path) -> Result<Table> {
    let parsed = parse(bytes, path, None, false)?;
    Ok(Table {
        names: parsed.names,
        rows: parsed.rows,
    })
}

/// The CSV bytes of a joint trajectory: a header (`time_s` first when `times_s` is given, then
/// the joint names, quoted where they hold commas or quotes) and one row per joint vector,
/// numbers printed so that they parse back exactly. `path` names the destination in errors.
pub fn joint_csv_bytes(
    path: &Path,
    joint_names: &[&str],
    times_s: Option<&[f64]>,
    rows: &[Vec<f64>],
) -> Result<Vec<u8>> {
    if let Some(t) = times_s
        && t.len() != rows.len()
    {
        return Err(shape(
            path,
            format!("{} times for {} joint vectors", t.len(), rows.len()),
        ));
    }
    let mut header: Vec<&str> = Vec::with_capacity(joint_names.len() + 1);
    if times_s.is_some() {
        header.push(TIME_COLUMN_NAMES[0]);
    }
    header.extend_from_slice(joint_names);
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer
        .write_record(&header)
        .map_err(|e| csv_error(e, path))?;
    let mut fields: Vec<String> = Vec::with_capacity(header.len());
    for (i, row) in rows.iter().enumerate() {
        if row.len() != joint_names.len() {
            return Err(shape(
                path,
                format!(
                    "joint vector {i} has {} values for {} joints",
                    row.len(),
                    joint_names.len()
                ),
            ));
        }
        fields.clear();
        fields.extend(times_s.map(|t| format!("{:?}", t[i])));
        fields.extend(row.iter().map(|v| format!("{v:?}")));
        writer
            .write_record(&fields)
            .map_err(|e| csv_error(e, path))?;
    }
    writer.into_inner().map_err(|e| Error::Csv {
        path: path.to_path_buf(),
        line: 0,
        message: e.to_string(),
    })
}

/// Writes a joint-trajectory CSV ([`joint_csv_bytes`]) atomically ([`crate::write_atomic`]).
pub fn write_joint_csv(
    path: &Path,
    joint_names: &[&str],
    times_s: Option<&[f64]>,
    rows: &[Vec<f64>],
) -> Result<()> {
    crate::write_atomic(path, &joint_csv_bytes(path, joint_names, times_s, rows)?)
}

/// The CSV bytes of a table of numbers: the header when given, then the rows (every one as
/// wide as the header), numbers printed so that they parse back exactly.
pub fn table_bytes(path: &Path, header: Option<&[&str]>, rows: &[Vec<f64>]) -> Result<Vec<u8>> {
    let mut writer = csv::WriterBuilder::new()
        .flexible(false)
        .from_writer(Vec::new());
    let width = header.map(<[&str]>::len).or(rows.first().map(Vec::len));
    if let Some(h) = header {
        writer.write_record(h).map_err(|e| csv_error(e, path))?;
    }
    for (i, row) in rows.iter().enumerate() {
        if Some(row.len()) != width {
            return Err(shape(
                path,
                format!("row {i} has {} values, expected {width:?}", row.len()),
            ));
        }
        writer
            .write_record(row.iter().map(|v| format!("{v:?}")))
            .map_err(|e| csv_error(e, path))?;
    }
    writer.into_inner().map_err(|e| Error::Csv {
        path: path.to_path_buf(),
        line: 0,
        message: e.to_string(),
    })
}

/// Writes a table of numbers ([`table_bytes`]) atomically ([`crate::write_atomic`]).
pub fn write_table(path: &Path, header: Option<&[&str]>, rows: &[Vec<f64>]) -> Result<()> {
    crate::write_atomic(path, &table_bytes(path, header, rows)?)
}

fn shape(path: &Path, message: String) -> Error {
    Error::Csv {
        path: path.to_path_buf(),
        line: 0,
        message,
    }
}

fn csv_error(e: csv::Error, path: &Path) -> Error {
    Error::Csv {
        path: path.to_path_buf(),
        line: e.position().map_or(0, |p| p.line() as usize),
        message: e.to_string(),
    }
}

/// A plausible column name for a header without a list of expected names.
fn looks_like_name(field: &str) -> bool {
    field
        .chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_')
        && field.parse::<f64>().is_err()
}

/// The header of a CSV, if `fields` (the first row) is one: `Some((has_time, names))`.
fn parse_header(
    fields: &csv::StringRecord,
    line: usize,
    path: &Path,
    expected: Option<&[&str]>,
    time_column: bool,
) -> Result<Option<(bool, Vec<String>)>> {
    let err = |message: String| Error::Csv {
        path: path.to_path_buf(),
        line,
        message,
    };
    let is_name = |f: &str| expected.is_some_and(|e| e.contains(&f)) || looks_like_name(f);
    let has_time = time_column && TIME_COLUMN_NAMES.contains(&&fields[0]);
    let first = usize::from(has_time);
    let names: Vec<&str> = fields.iter().skip(first).collect();
    if !has_time && !names.iter().all(|f| is_name(f)) {
        return Ok(None);
    }
    if let Some(c) = names.iter().position(|f| !is_name(f)) {
        return Err(err(format!(
            "header field {} `{}` is not a column name",
            c + first + 1,
            names[c]
        )));
    }
    if let Some(expected) = expected {
        if names.as_slice() != expected {
            return Err(err(format!(
                "header names joints {names:?}, expected {expected:?} (the URDF's joint order)"
            )));
        }
    } else if let Some(c) = (1..names.len()).find(|&c| names[..c].contains(&names[c])) {
        return Err(err(format!(
            "header field {} names column `{}` a second time",
            c + first + 1,
            names[c]
        )));
    }
    Ok(Some((
        has_time,
        names.iter().map(|s| s.to_string()).collect(),
    )))
}

/// What [`parse`] read.
struct Parsed {
    names: Option<Vec<String>>,
    times: Option<Vec<f64>>,
    rows: Vec<Vec<f64>>,
}

/// The one CSV parser of this module: header detection, numbers, widths and (with
/// `time_column`) a strictly increasing first time column.
fn parse(
    bytes: &[u8],
    path: &Path,
    expected: Option<&[&str]>,
    time_column: bool,
) -> Result<Parsed> {
    let err = |line: usize, message: String| Error::Csv {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(bytes);
    let mut record = csv::StringRecord::new();
    let (mut names, mut has_time, mut width) = (None, false, None);
    let mut first_row = true;
    let (mut rows, mut times) = (Vec::new(), Vec::new());
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_error(e, path))?
    {
        let line_no = record.position().map_or(0, |p| p.line() as usize);
        // Whitespace-only lines, and comments after leading whitespace.
        if record.iter().all(str::is_empty) || record[0].starts_with('#') {
            continue;
        }
        if std::mem::take(&mut first_row)
            && let Some((time, header)) =
                parse_header(&record, line_no, path, expected, time_column)?
        {
            has_time = time;
            width = Some(record.len());
            names = Some(header);
            continue;
        }
        let mut values = Vec::with_capacity(record.len());
        for (c, f) in record.iter().enumerate() {
            match f.parse::<f64>() {
                Ok(v) if v.is_finite() => values.push(v),
                _ => {
                    return Err(err(
                        line_no,
                        format!("field {} `{f}` is not a finite number", c + 1),
                    ));
                }
            }
        }
        let want = width.or_else(|| expected.map(<[&str]>::len));
        if let Some(want) = want
            && values.len() != want
        {
            return Err(err(
                line_no,
                format!("{} fields, expected {want}", values.len()),
            ));
        }
        width = Some(values.len());
        if has_time {
            let t = values.remove(0);
            if let Some(&prev) = times.last()
                && t <= prev
            {
                return Err(err(line_no, format!("time {t} s is not after {prev} s")));
            }
            times.push(t);
        }
        rows.push(values);
    }
    Ok(Parsed {
        names,
        times: has_time.then_some(times),
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_err(text: &str, expected: Option<&[&str]>, line: usize, needle: &str) {
        match parse_joint_csv(text.as_bytes(), Path::new("q.csv"), expected) {
            Err(e @ Error::Csv { line: l, .. }) => {
                let msg = e.to_string();
                assert_eq!(l, line, "{msg}");
                assert!(msg.contains(needle) && msg.contains("q.csv"), "{msg}");
            }
            other => panic!("expected a csv error, got {other:?}"),
        }
    }

    #[test]
    fn joint_csv_parses_and_reports_lines() {
        let ok = parse_joint_csv(
            b"# comment\ntime_s,a,b\n0,1,2\n\n0.5,3,4\n",
            Path::new("q.csv"),
            Some(&["a", "b"]),
        )
        .unwrap();
        assert_eq!(ok.rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_eq!(ok.times_s, Some(vec![0.0, 0.5]));
        let bare = parse_joint_csv(b"1,2\n3,4\n", Path::new("q.csv"), None).unwrap();
        assert_eq!(bare.joint_names, None);
        assert_eq!(bare.rows.len(), 2);
        check_err("1,2\n3,x\n", None, 2, "`x`");
        check_err("1,2\n3,4,5\n", None, 2, "3 fields, expected 2");
        check_err(
            "a,c\n1,2\n",
            Some(&["a", "b"]),
            1,
            "expected [\"a\", \"b\"]",
        );
        check_err("1,2,3\n", Some(&["a", "b"]), 1, "expected 2");
        check_err("time_s,a\n1,0\n0.5,0\n", None, 3, "not after");
        check_err("1,nan\n", None, 1, "not a finite number");
        check_err("a,a\n1,2\n", None, 1, "a second time");
    }

    #[test]
    fn written_files_read_back_exactly_with_quoted_names() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q.csv");
        // 0.1 + 0.2 has no short decimal form: it must still come back bit for bit.
        let rows = vec![vec![0.1 + 0.2, -1e-300], vec![std::f64::consts::PI, 2.0]];
        let names = ["a,b", "c\"d"];
        write_joint_csv(&p, &names, Some(&[0.0, 1.0 / 3.0]), &rows).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("time_s,\"a,b\",\"c\"\"d\"\n"), "{text}");
        let back = read_joint_csv(&p, Some(&names)).unwrap();
        assert_eq!(back.rows, rows);
        assert_eq!(back.times_s, Some(vec![0.0, 1.0 / 3.0]));
        let msg = write_joint_csv(&p, &names, None, &[vec![1.0]])
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("1 values for 2 joints") && msg.contains("q.csv"),
            "{msg}"
        );
    }

    #[test]
    fn tables_keep_a_t_column_as_data() {
        let t = parse_table(b"t,x\n0,1\n0,2\n", Path::new("p.csv")).unwrap();
        assert_eq!(t.names, Some(vec!["t".to_string(), "x".to_string()]));
        assert_eq!(t.rows, vec![vec![0.0, 1.0], vec![0.0, 2.0]]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("p.csv");
        write_table(&p, None, &[vec![0.25, 0.75]]).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "0.25,0.75\n");
        assert_eq!(read_table(&p).unwrap().rows, vec![vec![0.25, 0.75]]);
        let msg = table_bytes(&p, Some(&["a"]), &[vec![1.0, 2.0]])
            .unwrap_err()
            .to_string();
        assert!(msg.contains("row 0 has 2 values"), "{msg}");
    }

    #[test]
    fn a_file_over_the_limit_is_refused_with_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.csv");
        std::fs::write(&p, vec![b'1'; 64]).unwrap();
        let msg = read_limited(&p, 10).unwrap_err().to_string();
        assert!(msg.contains("big.csv") && msg.contains("64"), "{msg}");
    }
}
