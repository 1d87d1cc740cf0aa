//! Trajectory and grasp files: JSON (serde) with explicit frame names and SI units in the
//! field names, and CSV for joint trajectories. Writes are atomic (a temporary file in the same
//! folder, then a rename); parse errors name the file (and for CSV the line).
//!
//! Poses in JSON are homogeneous 4×4 matrices, row-major (`[[r00, r01, r02, x], …, [0, 0, 0, 1]]`),
//! named `parent_from_child` after the frames they connect and validated on reading
//! (finite, orthonormal rotation, last row `[0, 0, 0, 1]`).

use std::io::Write;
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

/// Reads and parses a JSON file into `T`.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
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

/// Reads a [`GraspFile`] and validates its poses.
pub fn read_grasp_file(path: &Path) -> Result<GraspFile> {
    let g: GraspFile = read_json(path)?;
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

/// Reads a joint-trajectory CSV: comma-separated numbers, one joint vector per line; an
/// optional header line of joint names (if its first field is `time_s`, the first column is
/// time in s); blank lines and lines starting with `#` are skipped.
/// With `expected_joints`, a header must list exactly those names and rows must have that many
/// joint values. Errors name the file and line.
pub fn read_joint_csv(path: &Path, expected_joints: Option<&[&str]>) -> Result<JointCsv> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_joint_csv(&text, path, expected_joints)
}

fn parse_joint_csv(text: &str, path: &Path, expected_joints: Option<&[&str]>) -> Result<JointCsv> {
    let err = |line: usize, message: String| Error::Csv {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut names: Option<Vec<String>> = None;
    let mut has_time = false;
    let mut width: Option<usize> = None;
    let mut rows = Vec::new();
    let mut times = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let first_is_number = fields[0].parse::<f64>().is_ok();
        if !first_is_number && rows.is_empty() && names.is_none() {
            has_time = fields[0] == "time_s";
            let joint_fields = if has_time { &fields[1..] } else { &fields[..] };
            let header: Vec<String> = joint_fields.iter().map(|s| s.to_string()).collect();
            if let Some(expected) = expected_joints
                && header
                    .iter()
                    .map(String::as_str)
                    .ne(expected.iter().copied())
            {
                return Err(err(
                    line_no,
                    format!(
                        "header names joints {header:?}, expected {expected:?} (the URDF's joint order)"
                    ),
                ));
            }
            width = Some(fields.len());
            names = Some(header);
            continue;
        }
        let mut values = Vec::with_capacity(fields.len());
        for (c, f) in fields.iter().enumerate() {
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

/// Writes a joint-trajectory CSV with a header (`time_s` first when `times_s` is given), atomically.
pub fn write_joint_csv(
    path: &Path,
    joint_names: &[&str],
    times_s: Option<&[f64]>,
    rows: &[Vec<f64>],
) -> Result<()> {
    let mut out = String::new();
    if times_s.is_some() {
        out.push_str("time_s,");
    }
    out.push_str(&joint_names.join(","));
    out.push('\n');
    for (i, row) in rows.iter().enumerate() {
        if row.len() != joint_names.len() {
            return Err(Error::Length {
                what: "csv row",
                got: row.len(),
                expected: joint_names.len(),
            });
        }
        let mut fields: Vec<String> = Vec::with_capacity(row.len() + 1);
        if let Some(t) = times_s {
            let Some(t) = t.get(i) else {
                return Err(Error::Length {
                    what: "csv times",
                    got: t.len(),
                    expected: rows.len(),
                });
            };
            fields.push(format!("{t}"));
        }
        fields.extend(row.iter().map(|v| format!("{v}")));
        out.push_str(&fields.join(","));
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_err(text: &str, expected: Option<&[&str]>, line: usize, needle: &str) {
        match parse_joint_csv(text, Path::new("q.csv"), expected) {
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
            "# comment\ntime_s,a,b\n0,1,2\n\n0.5,3,4\n",
            Path::new("q.csv"),
            Some(&["a", "b"]),
        )
        .unwrap();
        assert_eq!(ok.rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
        assert_eq!(ok.times_s, Some(vec![0.0, 0.5]));
        let bare = parse_joint_csv("1,2\n3,4\n", Path::new("q.csv"), None).unwrap();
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
