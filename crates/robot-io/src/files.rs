//! Trajectory and grasp files: JSON (serde) with explicit frame names and SI units in the
//! field names, and CSV for joint trajectories. Writes are atomic (a temporary file in the same
//! folder, then a rename); parse errors name the file (and for CSV the line).
//!
//! Every reader refuses a file over its documented size limit ([`MAX_JSON_BYTES`],
//! [`MAX_GRASP_FILE_BYTES`], [`MAX_JOINT_CSV_BYTES`]) with its size, before reading it; nothing
//! is allocated from a count written in a file (the formats have none: arrays grow with the
//! data actually read), so memory stays within a small multiple of the limit.
//!
//! Poses in JSON are homogeneous 4×4 matrices, row-major (`[[r00, r01, r02, x], …, [0, 0, 0, 1]]`),
//! named `parent_from_child` after the frames they connect and validated on reading
//! (finite, orthonormal rotation, last row `[0, 0, 0, 1]`).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A homogeneous 4×4 pose matrix, row-major, as it appears in JSON files.
pub type PoseRows = [[f64; 4]; 4];

/// The rows of a pose's homogeneous matrix.
pub fn pose_to_rows(a_from_b: &Isometry3<f64>) -> PoseRows {
    let m = a_from_b.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

/// A validated pose from matrix rows (see `lie::se3::from_matrix`); `what` names it in errors.
pub fn pose_from_rows(rows: &PoseRows, path: &Path, what: &str) -> Result<Isometry3<f64>> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    lie::se3::from_matrix(&m).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        message: format!("{what} is not a rigid pose: {e}"),
    })
}

/// A joint trajectory: one joint vector per time, in the order of `joint_names`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointTrajectory {
    /// Robot name (URDF `<robot name>`).
    pub robot: String,
    /// Joint names, one per column of `positions`.
    pub joint_names: Vec<String>,
    /// Time of each sample (s), strictly increasing.
    pub times_s: Vec<f64>,
    /// Joint positions: `(n_times, n_joints)`, rad for revolute joints, m for prismatic ones.
    pub positions: Vec<Vec<f64>>,
}

impl JointTrajectory {
    /// Checks shapes, finiteness and increasing times; `path` names the file in errors.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |message: String| Error::Json {
            path: path.to_path_buf(),
            message,
        };
        if self.times_s.len() != self.positions.len() {
            return Err(bad(format!(
                "{} times but {} joint vectors",
                self.times_s.len(),
                self.positions.len()
            )));
        }
        for (i, row) in self.positions.iter().enumerate() {
            if row.len() != self.joint_names.len() {
                return Err(bad(format!(
                    "joint vector {i} has {} values for {} joints",
                    row.len(),
                    self.joint_names.len()
                )));
            }
            if row.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("joint vector {i} has a non-finite value")));
            }
        }
        for (i, w) in self.times_s.windows(2).enumerate() {
            if !(w[0].is_finite() && w[1] > w[0]) {
                return Err(bad(format!(
                    "times must be finite and strictly increasing (index {})",
                    i + 1
                )));
            }
        }
        Ok(())
    }
}

/// One grasp of a parallel-jaw gripper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspRecord {
    /// The grasp frame (approach +x, closing z) in the file's `frame`.
    pub frame_from_grasp: PoseRows,
    /// Finger opening (m).
    pub opening_m: f64,
    /// Optional quality score (higher is better; meaning set by the producer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

/// A set of grasps expressed in one named frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspFile {
    /// Name of the frame the poses are in (`world`, `object`, a URDF link name, ...).
    pub frame: String,
    /// Gripper name (e.g. `franka_hand`).
    pub gripper: String,
    /// The grasp-frame convention, stated in the file for readers: [`GRASP_CONVENTION`].
    pub convention: String,
    /// The grasps.
    pub grasps: Vec<GraspRecord>,
}

/// The grasp-frame convention string written into [`GraspFile::convention`].
pub const GRASP_CONVENTION: &str =
    "origin at the tcp between the fingertips, approach +x, fingers closing along z, metres";

impl GraspFile {
    /// The validated poses of the grasps.
    pub fn poses(&self, path: &Path) -> Result<Vec<Isometry3<f64>>> {
        self.grasps
            .iter()
            .enumerate()
            .map(|(i, g)| {
                if !g.opening_m.is_finite() || g.opening_m < 0.0 {
                    return Err(Error::Json {
                        path: path.to_path_buf(),
                        message: format!("grasp {i} has a bad opening {} m", g.opening_m),
                    });
                }
                pose_from_rows(&g.frame_from_grasp, path, &format!("grasp {i}"))
            })
            .collect()
    }
}

/// Largest JSON file [`read_json`] and [`read_trajectory_json`] read (256 MiB).
pub const MAX_JSON_BYTES: u64 = 256 << 20;
/// Largest grasp file [`read_grasp_file`] reads (64 MiB, about 200 000 grasps).
pub const MAX_GRASP_FILE_BYTES: u64 = 64 << 20;
/// Largest joint-trajectory CSV [`read_joint_csv`] reads (256 MiB).
pub const MAX_JOINT_CSV_BYTES: u64 = 256 << 20;

/// Reads a whole file of at most `limit` bytes, refusing a larger one with its size before
/// anything is allocated (and a file that grows past the limit while being read).
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    let too_large = |bytes| Error::TooLarge {
        path: path.to_path_buf(),
        bytes,
        limit,
    };
    if size > limit {
        return Err(too_large(size));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(limit + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

fn parse_json<T: for<'de> Deserialize<'de>>(bytes: &[u8], path: &Path) -> Result<T> {
    serde_json::from_slice(bytes).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Reads and parses a JSON file (at most [`MAX_JSON_BYTES`]) into `T`.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    parse_json(&read_limited(path, MAX_JSON_BYTES)?, path)
}

/// Writes `value` as pretty JSON, atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Reads a [`JointTrajectory`] JSON file and validates it.
pub fn read_trajectory_json(path: &Path) -> Result<JointTrajectory> {
    let t: JointTrajectory = read_json(path)?;
    t.validate(path)?;
    Ok(t)
}

/// Reads a [`GraspFile`] (at most [`MAX_GRASP_FILE_BYTES`]) and validates its poses.
pub fn read_grasp_file(path: &Path) -> Result<GraspFile> {
    let g: GraspFile = parse_json(&read_limited(path, MAX_GRASP_FILE_BYTES)?, path)?;
    g.poses(path)?;
    Ok(g)
}

/// Writes `bytes` to `path` atomically ([`nf_io::write_atomic`]: a temporary file in the same
/// folder, persisted by one rename, removed on every failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nf_io::write_atomic_with(path, |w: &mut dyn Write| w.write_all(bytes)).map_err(|e| Error::Io {
        path: PathBuf::from(path),
        source: e.into(),
    })
}

/// A joint trajectory read from CSV.
#[derive(Clone, Debug, PartialEq)]
pub struct JointCsv {
    /// Joint names from the header line, if the file has one.
    pub joint_names: Option<Vec<String>>,
    /// Times (s) when the first column is headed `time_s`.
    pub times_s: Option<Vec<f64>>,
    /// Joint vectors: `(n_rows, n_joints)`, rad or m.
    pub rows: Vec<Vec<f64>>,
}

/// Reads a joint-trajectory CSV (at most [`MAX_JOINT_CSV_BYTES`], parsed with the `csv`
/// crate): comma-separated numbers, one joint vector per line; blank lines and lines starting
/// with `#` are skipped.
///
/// The first row is a header only if it names joints: every field a joint name (one of
/// `expected_joints` when given, otherwise a name that starts with a letter or `_` and is not
/// a number), optionally after a first field `time_s`, `time` or `t` that makes the first
/// column the time in s.
/// A first row that is neither a header nor a row of numbers (a typo in a number, a mix of
/// names and numbers) is an error naming the file, the line and the field, never a dropped
/// point.
/// With `expected_joints`, a header must list exactly those names in that order, and rows must
/// have that many joint values.
pub fn read_joint_csv(path: &Path, expected_joints: Option<&[&str]>) -> Result<JointCsv> {
    let bytes = read_limited(path, MAX_JOINT_CSV_BYTES)?;
    parse_joint_csv(&bytes, path, expected_joints)
}

/// Names a header may give the time column.
const TIME_COLUMN_NAMES: [&str; 3] = ["time_s", "time", "t"];

/// A plausible joint name for a header without a list of expected names.
fn looks_like_name(field: &str) -> bool {
    field
        .chars()
        .next()
        .is_some_and(|c| c.is_alphabetic() || c == '_')
        && field.parse::<f64>().is_err()
}

/// The header of a joint CSV, if `fields` (the first row) is one: `Some((has_time, names))`.
fn parse_header(
    fields: &csv::StringRecord,
    line: usize,
    path: &Path,
    expected_joints: Option<&[&str]>,
) -> Result<Option<(bool, Vec<String>)>> {
    let err = |message: String| Error::Csv {
        path: path.to_path_buf(),
        line,
        message,
    };
    let is_name = |f: &str| expected_joints.is_some_and(|e| e.contains(&f)) || looks_like_name(f);
    let has_time = TIME_COLUMN_NAMES.contains(&&fields[0]);
    let first_joint = usize::from(has_time);
    let joint_fields: Vec<&str> = fields.iter().skip(first_joint).collect();
    if !has_time && !joint_fields.iter().all(|f| is_name(f)) {
        return Ok(None);
    }
    if let Some(c) = joint_fields.iter().position(|f| !is_name(f)) {
        return Err(err(format!(
            "header field {} `{}` is not a joint name",
            c + first_joint + 1,
            joint_fields[c]
        )));
    }
    if let Some(expected) = expected_joints {
        if joint_fields.as_slice() != expected {
            return Err(err(format!(
                "header names joints {joint_fields:?}, expected {expected:?} (the URDF's joint order)"
            )));
        }
    } else if let Some(c) =
        (1..joint_fields.len()).find(|&c| joint_fields[..c].contains(&joint_fields[c]))
    {
        return Err(err(format!(
            "header field {} names joint `{}` a second time",
            c + first_joint + 1,
            joint_fields[c]
        )));
    }
    Ok(Some((
        has_time,
        joint_fields.iter().map(|s| s.to_string()).collect(),
    )))
}

fn csv_error(e: csv::Error, path: &Path) -> Error {
    Error::Csv {
        path: path.to_path_buf(),
        line: e.position().map_or(0, |p| p.line() as usize),
        message: e.to_string(),
    }
}

fn parse_joint_csv(
    bytes: &[u8],
    path: &Path,
    expected_joints: Option<&[&str]>,
) -> Result<JointCsv> {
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
    let mut names: Option<Vec<String>> = None;
    let mut has_time = false;
    let mut width: Option<usize> = None;
    let mut first_row = true;
    let mut rows = Vec::new();
    let mut times = Vec::new();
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
            && let Some((time, header)) = parse_header(&record, line_no, path, expected_joints)?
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
        let want = width.or_else(|| expected_joints.map(<[&str]>::len));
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
    Ok(JointCsv {
        joint_names: names,
        times_s: has_time.then_some(times),
        rows,
    })
}

/// Writes a joint-trajectory CSV with a header (`time_s` first when `times_s` is given),
/// atomically, through the `csv` crate (names with commas or quotes are quoted).
pub fn write_joint_csv(
    path: &Path,
    joint_names: &[&str],
    times_s: Option<&[f64]>,
    rows: &[Vec<f64>],
) -> Result<()> {
    if let Some(t) = times_s
        && t.len() != rows.len()
    {
        return Err(Error::Length {
            what: "csv times",
            got: t.len(),
            expected: rows.len(),
        });
    }
    let csv_err = |e: csv::Error| Error::Csv {
        path: path.to_path_buf(),
        line: e.position().map_or(0, |p| p.line() as usize),
        message: e.to_string(),
    };
    let mut writer = csv::Writer::from_writer(Vec::new());
    let mut header: Vec<&str> = Vec::with_capacity(joint_names.len() + 1);
    if times_s.is_some() {
        header.push("time_s");
    }
    header.extend_from_slice(joint_names);
    writer.write_record(&header).map_err(csv_err)?;
    let mut fields: Vec<String> = Vec::with_capacity(joint_names.len() + 1);
    for (i, row) in rows.iter().enumerate() {
        if row.len() != joint_names.len() {
            return Err(Error::Length {
                what: "csv row",
                got: row.len(),
                expected: joint_names.len(),
            });
        }
        fields.clear();
        if let Some(t) = times_s {
            fields.push(format!("{}", t[i]));
        }
        fields.extend(row.iter().map(|v| format!("{v}")));
        writer.write_record(&fields).map_err(csv_err)?;
    }
    let bytes = writer.into_inner().map_err(|e| Error::Csv {
        path: path.to_path_buf(),
        line: 0,
        message: e.to_string(),
    })?;
    write_atomic(path, &bytes)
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
    fn csv_parses_and_reports_lines() {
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
    }

    #[test]
    fn json_round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.json");
        let traj = JointTrajectory {
            robot: "panda".into(),
            joint_names: vec!["a".into(), "b".into()],
            times_s: vec![0.0, 0.1],
            positions: vec![vec![0.0, 1.0], vec![0.5, 1.5]],
        };
        write_json(&path, &traj).unwrap();
        assert_eq!(read_trajectory_json(&path).unwrap(), traj);
        let mut bad = traj.clone();
        bad.times_s = vec![0.1, 0.1];
        write_json(&path, &bad).unwrap();
        let msg = read_trajectory_json(&path).unwrap_err().to_string();
        assert!(
            msg.contains("strictly increasing") && msg.contains("t.json"),
            "{msg}"
        );
        let mut grasps = GraspFile {
            frame: "object".into(),
            gripper: "franka_hand".into(),
            convention: GRASP_CONVENTION.into(),
            grasps: vec![GraspRecord {
                frame_from_grasp: pose_to_rows(&Isometry3::new(
                    nalgebra::Vector3::new(0.1, 0.0, 0.2),
                    nalgebra::Vector3::new(0.0, 1.0, 0.0),
                )),
                opening_m: 0.05,
                score: None,
            }],
        };
        let gpath = dir.path().join("g.json");
        write_json(&gpath, &grasps).unwrap();
        assert_eq!(read_grasp_file(&gpath).unwrap(), grasps);
        grasps.grasps[0].frame_from_grasp[0][0] = 2.0;
        write_json(&gpath, &grasps).unwrap();
        let msg = read_grasp_file(&gpath).unwrap_err().to_string();
        assert!(msg.contains("grasp 0 is not a rigid pose"), "{msg}");
        std::fs::write(&gpath, "{").unwrap();
        assert!(matches!(read_grasp_file(&gpath), Err(Error::Json { .. })));
    }
}
