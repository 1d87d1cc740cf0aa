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

/// Largest departure of a grasp's `orientation_xyzw` from unit norm, `|‖q‖ − 1|`, that
/// [`read_grasp_file`] accepts (and normalises); beyond it the file is refused.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;
/// Largest distance (m) between a grasp's `matrix` translation and its `position`, and largest
/// angle (rad) between the `matrix` rotation and `orientation_xyzw`, that [`read_grasp_file`]
/// accepts.
pub const GRASP_MATRIX_TOLERANCE: f64 = 1e-4;

/// One grasp of a parallel-jaw gripper in the workspace's grasp file (see the crate README):
/// the grasp frame (origin at the tool centre point between the fingertips, approach +x,
/// fingers closing along z) in the file's `frame`, and the finger opening.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grasp {
    /// The mesh the grasp is on (demonstrations only; a file name in the mesh folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<String>,
    /// Origin of the grasp frame in the file's frame (m).
    pub position: [f64; 3],
    /// Rotation of the grasp frame in the file's frame, as a unit quaternion `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
    /// Finger opening, between the inner finger faces (m).
    pub width: f64,
    /// Quality score (higher is better; meaning set by the producer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// Loss of the fit that produced the grasp (lower is better; grasp transfer's energy).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_loss: Option<f64>,
    /// Points of the cloud in the closing region between the fingers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support: Option<u64>,
    /// Points of the cloud inside the open gripper's collision boxes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collisions: Option<u64>,
    /// The same pose as a homogeneous 4×4 matrix, row-major (`frame_from_grasp`); when given it
    /// must agree with `position` and `orientation_xyzw` ([`GRASP_MATRIX_TOLERANCE`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix: Option<PoseRows>,
    /// Producer-specific details (free-form JSON; readers ignore it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub details: Option<serde_json::Value>,
}

impl Grasp {
    /// A grasp at `frame_from_grasp` with opening `width_m`, its `matrix` filled in and no
    /// optional fields.
    pub fn from_pose(frame_from_grasp: &Isometry3<f64>, width_m: f64) -> Grasp {
        let t = frame_from_grasp.translation.vector;
        let q = frame_from_grasp.rotation.coords;
        Grasp {
            mesh: None,
            position: [t.x, t.y, t.z],
            orientation_xyzw: [q.x, q.y, q.z, q.w],
            width: width_m,
            score: None,
            fit_loss: None,
            support: None,
            collisions: None,
            matrix: Some(pose_to_rows(frame_from_grasp)),
            details: None,
        }
    }

    /// The pose `frame_from_grasp` (quaternion normalised).
    pub fn pose(&self) -> Isometry3<f64> {
        let [x, y, z, w] = self.orientation_xyzw;
        let [px, py, pz] = self.position;
        Isometry3::from_parts(
            nalgebra::Translation3::new(px, py, pz),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }

    /// Checks the grasp (finite values, a unit quaternion within
    /// [`QUATERNION_NORM_TOLERANCE`], which is then normalised, a non-negative width, a
    /// `matrix` that is a rigid pose agreeing with the position and orientation); errors name
    /// `path` and the grasp `index`.
    pub fn validate(&mut self, path: &Path, index: usize) -> Result<()> {
        let bad = |message: String| Error::Json {
            path: path.to_path_buf(),
            message: format!("grasp {index}: {message}"),
        };
        if let Some(c) = self.position.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!(
                "`position` has a non-finite value at index {c}"
            )));
        }
        if let Some(c) = self.orientation_xyzw.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!(
                "`orientation_xyzw` has a non-finite value at index {c}"
            )));
        }
        let norm = self
            .orientation_xyzw
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(bad(format!(
                "`orientation_xyzw` {:?} has norm {norm}, not 1 (tolerance {QUATERNION_NORM_TOLERANCE})",
                self.orientation_xyzw
            )));
        }
        for v in &mut self.orientation_xyzw {
            *v /= norm;
        }
        if !(self.width.is_finite() && self.width >= 0.0) {
            return Err(bad(format!(
                "`width` {} m is not a finite non-negative opening",
                self.width
            )));
        }
        for (name, v) in [("score", self.score), ("fit_loss", self.fit_loss)] {
            if v.is_some_and(|v| !v.is_finite()) {
                return Err(bad(format!("`{name}` is not finite")));
            }
        }
        if let Some(rows) = &self.matrix {
            let m = pose_from_rows(rows, path, &format!("grasp {index} `matrix`"))?;
            let p = self.pose();
            let dp = (m.translation.vector - p.translation.vector).norm();
            let da = (m.rotation.inverse() * p.rotation).angle();
            if dp > GRASP_MATRIX_TOLERANCE || da > GRASP_MATRIX_TOLERANCE {
                return Err(bad(format!(
                    "`matrix` disagrees with `position`/`orientation_xyzw` by {dp:.3e} m and {da:.3e} rad (tolerance {GRASP_MATRIX_TOLERANCE})"
                )));
            }
        }
        Ok(())
    }
}

/// A set of grasps expressed in one named frame: the workspace's one grasp-file format (JSON,
/// SI units), read by [`read_grasp_file`] and written by [`write_grasp_file`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspFile {
    /// Name of the frame the poses are in (`world`, `object`, a URDF link name such as
    /// `panda_link0`, ...).
    pub frame: String,
    /// Gripper name (e.g. `franka_hand`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<String>,
    /// The grasp-frame convention, stated in the file for readers: [`GRASP_CONVENTION`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub convention: Option<String>,
    /// The grasps (a producer that ranks them writes the best first).
    pub grasps: Vec<Grasp>,
    /// Producer-specific details about the whole file (free-form JSON; readers ignore it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub details: Option<serde_json::Value>,
}

/// The grasp-frame convention string written into [`GraspFile::convention`].
pub const GRASP_CONVENTION: &str =
    "origin at the tcp between the fingertips, approach +x, fingers closing along z, metres";

impl GraspFile {
    /// A file in `frame` for the Franka Hand, with the convention stated, holding `grasps`.
    pub fn new(frame: &str, grasps: Vec<Grasp>) -> GraspFile {
        GraspFile {
            frame: frame.to_string(),
            gripper: Some("franka_hand".to_string()),
            convention: Some(GRASP_CONVENTION.to_string()),
            grasps,
            details: None,
        }
    }

    /// The poses `frame_from_grasp` of the grasps.
    pub fn poses(&self) -> Vec<Isometry3<f64>> {
        self.grasps.iter().map(Grasp::pose).collect()
    }

    /// Validates every grasp ([`Grasp::validate`]); `path` names the file in errors.
    pub fn validate(&mut self, path: &Path) -> Result<()> {
        if self.frame.trim().is_empty() {
            return Err(Error::Json {
                path: path.to_path_buf(),
                message: "`frame` is empty".to_string(),
            });
        }
        for (i, g) in self.grasps.iter_mut().enumerate() {
            g.validate(path, i)?;
        }
        Ok(())
    }
}

/// The top level of a grasp file, before each grasp is parsed on its own (so that an error
/// names the grasp).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGraspFile {
    frame: String,
    #[serde(default)]
    gripper: Option<String>,
    #[serde(default)]
    convention: Option<String>,
    grasps: Vec<serde_json::Value>,
    #[serde(default)]
    details: Option<serde_json::Value>,
}

fn parse_grasp_file(bytes: &[u8], path: &Path) -> Result<GraspFile> {
    let json = |message: String| Error::Json {
        path: path.to_path_buf(),
        message,
    };
    let raw: RawGraspFile = serde_json::from_slice(bytes)
        .map_err(|e| json(format!("not a grasp file ({{\"frame\", \"grasps\"}}): {e}")))?;
    let grasps = raw
        .grasps
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            serde_json::from_value::<Grasp>(v).map_err(|e| json(format!("grasp {i}: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut file = GraspFile {
        frame: raw.frame,
        gripper: raw.gripper,
        convention: raw.convention,
        grasps,
        details: raw.details,
    };
    file.validate(path)?;
    Ok(file)
}

/// Largest JSON file [`read_json`] and [`read_trajectory_json`] read (256 MiB).
pub const MAX_JSON_BYTES: u64 = 256 << 20;
/// Largest grasp file [`read_grasp_file`] reads (64 MiB, about 200 000 grasps).
pub const MAX_GRASP_FILE_BYTES: u64 = 64 << 20;
/// Largest joint-trajectory CSV [`read_joint_csv`] reads (256 MiB).
pub const MAX_JOINT_CSV_BYTES: u64 = nf_io::MAX_CSV_BYTES;

/// Reads a whole file of at most `limit` bytes ([`nf_io::table::read_limited`]: a larger one is
/// refused with its size before anything is allocated, as is a file that grows past the limit
/// while being read).
pub(crate) fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>> {
    nf_io::table::read_limited(path, limit).map_err(from_nf_io(path))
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

/// Reads a [`GraspFile`] (at most [`MAX_GRASP_FILE_BYTES`]) and validates it
/// ([`GraspFile::validate`]: quaternions within [`QUATERNION_NORM_TOLERANCE`] of unit norm are
/// normalised); errors name the file, and the grasp and the field where there is one.
pub fn read_grasp_file(path: &Path) -> Result<GraspFile> {
    parse_grasp_file(&read_limited(path, MAX_GRASP_FILE_BYTES)?, path)
}

/// Validates `file` and writes it as pretty JSON, atomically.
pub fn write_grasp_file(path: &Path, file: &GraspFile) -> Result<()> {
    let mut checked = file.clone();
    checked.validate(path)?;
    write_json(path, &checked)
}

/// Writes `bytes` to `path` atomically ([`nf_io::write_atomic`]: a temporary file in the same
/// folder, persisted by one rename, removed on every failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nf_io::write_atomic_with(path, |w: &mut dyn Write| w.write_all(bytes)).map_err(|e| Error::Io {
        path: PathBuf::from(path),
        source: e.into(),
    })
}

/// A joint trajectory read from CSV (the workspace's one joint-trajectory format, `nf-io`'s).
pub use nf_io::JointCsv;

/// Reads a joint-trajectory CSV (at most [`MAX_JOINT_CSV_BYTES`]), the workspace's one
/// format (`nf_io::table`, parsed with the `csv` crate; NFMP's demonstrations and inferred
/// trajectories are the same files): comma-separated numbers, one joint vector per line; blank
/// lines and lines starting with `#` are skipped.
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
    nf_io::read_joint_csv(path, expected_joints).map_err(from_nf_io(path))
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
    if let Some(row) = rows.iter().find(|r| r.len() != joint_names.len()) {
        return Err(Error::Length {
            what: "csv row",
            got: row.len(),
            expected: joint_names.len(),
        });
    }
    let bytes = nf_io::table::joint_csv_bytes(path, joint_names, times_s, rows)
        .map_err(from_nf_io(path))?;
    write_atomic(path, &bytes)
}

/// This crate's error for one of `nf-io`'s (CSV, size limit, OS) about `path`.
fn from_nf_io(path: &Path) -> impl FnOnce(nf_io::Error) -> Error + '_ {
    move |e| match e {
        nf_io::Error::Csv {
            path,
            line,
            message,
        } => Error::Csv {
            path,
            line,
            message,
        },
        nf_io::Error::TooLarge { path, bytes, limit } => Error::TooLarge { path, bytes, limit },
        nf_io::Error::Io { path, source, .. } => Error::Io { path, source },
        other => Error::Io {
            path: path.to_path_buf(),
            source: other.into(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
    }

    /// The error message of reading `text` as the grasp file `g.json`.
    fn grasp_err(text: &str) -> String {
        let e = parse_grasp_file(text.as_bytes(), Path::new("g.json")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("g.json"), "{msg}");
        msg
    }

    const ONE: &str = r#""position": [0.1, 0, 0.2], "width": 0.05"#;

    #[test]
    fn grasp_file_round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let pose = Isometry3::new(
            nalgebra::Vector3::new(0.1, 0.0, 0.2),
            nalgebra::Vector3::new(0.0, 1.0, 0.0),
        );
        let mut g = Grasp::from_pose(&pose, 0.05);
        g.score = Some(0.5);
        g.support = Some(12);
        let file = GraspFile::new("object", vec![g]);
        let gpath = dir.path().join("g.json");
        write_grasp_file(&gpath, &file).unwrap();
        let back = read_grasp_file(&gpath).unwrap();
        assert_eq!(back, file);
        let p = back.poses()[0];
        assert!((p.translation.vector - pose.translation.vector).norm() < 1e-15);
        assert!((p.rotation.inverse() * pose.rotation).angle() < 1e-12);

        // The minimal form of the crate README: frame, position, orientation, width.
        let min = parse_grasp_file(
            format!(r#"{{"frame": "panda_link0", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 1]}}]}}"#).as_bytes(),
            Path::new("g.json"),
        )
        .unwrap();
        assert_eq!(min.grasps[0].position, [0.1, 0.0, 0.2]);
        assert_eq!(min.gripper, None);

        // Within the tolerance: normalised (0.9995² ≈ 0.999).
        let near = parse_grasp_file(
            format!(
                r#"{{"frame": "o", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 0.9995]}}]}}"#
            )
            .as_bytes(),
            Path::new("g.json"),
        )
        .unwrap();
        assert_eq!(near.grasps[0].orientation_xyzw, [0.0, 0.0, 0.0, 1.0]);
        // Beyond it: refused, naming the grasp.
        let msg = grasp_err(&format!(
            r#"{{"frame": "o", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 1]}}, {{{ONE}, "orientation_xyzw": [0, 0, 0, 2]}}]}}"#
        ));
        assert!(msg.contains("grasp 1") && msg.contains("norm 2"), "{msg}");
        // A missing field, an unknown field, a wrong top level.
        let msg = grasp_err(&format!(r#"{{"frame": "o", "grasps": [{{{ONE}}}]}}"#));
        assert!(
            msg.contains("grasp 0") && msg.contains("`orientation_xyzw`"),
            "{msg}"
        );
        let msg = grasp_err(&format!(
            r#"{{"frame": "o", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 1], "opening_m": 1}}]}}"#
        ));
        assert!(
            msg.contains("grasp 0") && msg.contains("`opening_m`"),
            "{msg}"
        );
        let msg = grasp_err(r#"[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]"#);
        assert!(msg.contains("not a grasp file"), "{msg}");
        let msg = grasp_err(r#"{"grasps": []}"#);
        assert!(msg.contains("`frame`"), "{msg}");
        let msg = grasp_err(
            r#"{"frame": "o", "grasps": [{"position": [0, 0], "width": 0.05, "orientation_xyzw": [0, 0, 0, 1]}]}"#,
        );
        assert!(msg.contains("grasp 0") && msg.contains("length 3"), "{msg}");
        let msg = grasp_err(
            r#"{"frame": "o", "grasps": [{"position": [0, 0, 0], "width": -0.05, "orientation_xyzw": [0, 0, 0, 1]}]}"#,
        );
        assert!(msg.contains("grasp 0") && msg.contains("`width`"), "{msg}");
        // A matrix that disagrees with the position (x 0.3 instead of 0.1), and one that is
        // not a rigid pose.
        let msg = grasp_err(&format!(
            r#"{{"frame": "o", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 1],
                "matrix": [[1, 0, 0, 0.3], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]]}}]}}"#
        ));
        assert!(
            msg.contains("grasp 0") && msg.contains("`matrix` disagrees"),
            "{msg}"
        );
        let msg = grasp_err(&format!(
            r#"{{"frame": "o", "grasps": [{{{ONE}, "orientation_xyzw": [0, 0, 0, 1],
                "matrix": [[2, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]]}}]}}"#
        ));
        assert!(
            msg.contains("grasp 0 `matrix` is not a rigid pose"),
            "{msg}"
        );
        assert!(grasp_err("{").contains("not a grasp file"));
    }
}
