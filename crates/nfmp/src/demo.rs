//! Demonstrations on disk: a scene image (PNG) and a joint trajectory (CSV) per demonstration.
//!
//! Layout of a demonstration folder (documented in the crate README):
//!
//! ```text
//! <dir>/<name>/scene.png        8-bit RGB, every demonstration the same size
//! <dir>/<name>/trajectory.csv   header `time_s,<joint names>`, then one row per step
//! <dir>/<name>/params.csv       optional: one row of task parameters (baselines only)
//! ```
//!
//! `trajectory.csv` is the workspace's one joint-trajectory CSV (`nf_io::table`, also read by
//! `robot-io` and `cargo xtask fk`); files of earlier versions (header `t,q1,...,qn`) read as
//! they are. Every CSV goes through the `csv` crate.
//!
//! Demonstrations are read in the byte order of their folder names.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result, io};

/// The most pixels a scene image may have (4096 × 4096; 48 MiB of RGB): a PNG header announcing
/// more is refused before anything is decoded or allocated.
pub const MAX_SCENE_PIXELS: u64 = 4096 * 4096;

/// An 8-bit RGB image, row-major, `rgb.len() == width * height * 3`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SceneImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major RGB bytes.
    rgb: Vec<u8>,
}

impl SceneImage {
    /// Wraps a row-major RGB buffer; fails if its length is not `width * height * 3`.
    pub fn new(width: usize, height: usize, rgb: Vec<u8>) -> Result<Self> {
        let expected = width.saturating_mul(height).saturating_mul(3);
        if rgb.len() != expected || width == 0 || height == 0 {
            return Err(Error::PixelBuffer {
                len: rgb.len(),
                width,
                height,
                expected,
            });
        }
        Ok(Self { width, height, rgb })
    }

    /// The row-major RGB bytes.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// The colour at (row, col) as bytes.
    pub fn pixel(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * self.width + col) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Reads an 8-bit RGB PNG; any other colour type or bit depth is an error naming the file.
    ///
    /// The header's dimensions are checked against [`MAX_SCENE_PIXELS`] before decoding.
    pub fn read_png(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(io("reading", path))?;
        Self::from_png_bytes(&bytes, path)
    }

    /// Decodes PNG `bytes` (8-bit RGB); `path` names the source in errors. See [`SceneImage::read_png`].
    pub fn from_png_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        // The decoder's own allocations (text chunks, palettes, the ICC profile) stay bounded too.
        decoder.set_limits(png::Limits {
            bytes: (MAX_SCENE_PIXELS * 4) as usize,
        });
        let mut reader = decoder.read_info().map_err(|e| Error::PngDecode {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let info = reader.info();
        let pixels = u64::from(info.width) * u64::from(info.height);
        if pixels > MAX_SCENE_PIXELS {
            return Err(Error::ImageTooLarge {
                path: path.to_path_buf(),
                width: info.width,
                height: info.height,
                max_pixels: MAX_SCENE_PIXELS,
            });
        }
        let (color, depth) = (info.color_type, info.bit_depth);
        if color != png::ColorType::Rgb || depth != png::BitDepth::Eight || info.interlaced {
            return Err(Error::ImageFormat {
                path: path.to_path_buf(),
                found: format!(
                    "{color:?} with {} bits per sample{}",
                    depth as u8,
                    if info.interlaced { ", interlaced" } else { "" }
                ),
            });
        }
        let mut buf = vec![0u8; reader.output_buffer_size()];
        let frame = reader.next_frame(&mut buf).map_err(|e| Error::PngDecode {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        buf.truncate(frame.buffer_size());
        Self::new(frame.width as usize, frame.height as usize, buf)
    }

    /// Encodes the image as an 8-bit RGB PNG.
    pub fn to_png_bytes(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let enc_err = |e: png::EncodingError| Error::PngEncode {
            path: PathBuf::from("<memory>"),
            message: e.to_string(),
        };
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(enc_err)?;
            w.write_image_data(&self.rgb).map_err(enc_err)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG, atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_png_bytes()?)
    }

    /// Fails unless the image is `width` × `height`; `what` names the image in the error.
    pub fn check_size(&self, width: usize, height: usize, what: &Path) -> Result<()> {
        if self.width != width || self.height != height {
            return Err(Error::ImageSize {
                path: what.to_path_buf(),
                width: self.width,
                height: self.height,
                expected_width: width,
                expected_height: height,
            });
        }
        Ok(())
    }
}

/// A joint trajectory: `steps` time stamps, a `steps × dof` row-major matrix of joint values
/// (rad) and the name of each joint (`q1`, …, `qn` unless given).
///
/// On disk it is the workspace's one joint-trajectory CSV (`nf_io::table`, the format that
/// `robot-io` and `cargo xtask fk` read): a header `time_s,<joint names>`, then one row per
/// step.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    t: Vec<f64>,
    q: Vec<f64>,
    dof: usize,
    names: Vec<String>,
}

/// The default joint names `q1`, …, `q<dof>`.
pub fn default_joint_names(dof: usize) -> Vec<String> {
    (1..=dof).map(|j| format!("q{j}")).collect()
}

impl Trajectory {
    /// Builds a trajectory with the joints named `q1`, …, `qn`; `q` is row-major `t.len() × dof`.
    /// Fails on fewer than 2 steps, zero joints, a length mismatch, a non-finite value or time that does not increase.
    pub fn new(t: Vec<f64>, q: Vec<f64>, dof: usize) -> Result<Self> {
        Self::checked(t, q, dof, default_joint_names(dof), Path::new("<memory>"))
    }

    /// The same trajectory with its joints named `names` (one per joint, distinct, non-empty).
    pub fn with_joint_names(self, names: Vec<String>) -> Result<Self> {
        let (t, q, dof) = (self.t, self.q, self.dof);
        Self::checked(t, q, dof, names, Path::new("<memory>"))
    }

    fn checked(
        t: Vec<f64>,
        q: Vec<f64>,
        dof: usize,
        names: Vec<String>,
        path: &Path,
    ) -> Result<Self> {
        let bad = |message: String| Error::Trajectory {
            path: path.to_path_buf(),
            message,
        };
        if dof == 0 {
            return Err(bad(
                "no joint columns (need time_s and at least one joint)".into()
            ));
        }
        if t.len() < 2 {
            return Err(bad(format!("{} steps; need at least 2", t.len())));
        }
        if q.len() != t.len() * dof {
            return Err(bad(format!(
                "{} joint values for {} steps of {dof} joints",
                q.len(),
                t.len()
            )));
        }
        if names.len() != dof {
            return Err(bad(format!("{} joint names for {dof} joints", names.len())));
        }
        if let Some(c) =
            (0..dof).find(|&c| names[c].trim().is_empty() || names[..c].contains(&names[c]))
        {
            return Err(bad(format!(
                "joint name {} `{}` is empty or repeated",
                c + 1,
                names[c]
            )));
        }
        if let Some(i) = t.iter().chain(q.iter()).position(|v| !v.is_finite()) {
            return Err(bad(format!("value {i} is not finite")));
        }
        if let Some(i) = t.windows(2).position(|w| w[1] <= w[0]) {
            return Err(bad(format!(
                "time does not increase at step {} ({} after {})",
                i + 1,
                t[i + 1],
                t[i]
            )));
        }
        Ok(Self { t, q, dof, names })
    }

    /// Number of time steps.
    pub fn steps(&self) -> usize {
        self.t.len()
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Time stamps (s, or any increasing unit).
    pub fn t(&self) -> &[f64] {
        &self.t
    }

    /// Row-major `steps × dof` joint values.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Joint values at step `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.q[i * self.dof..(i + 1) * self.dof]
    }

    /// The joint vectors, one per step.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        self.q.chunks(self.dof).map(<[f64]>::to_vec).collect()
    }

    /// The joint names, one per column.
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// Parses the joint-trajectory CSV `text` (see [`Trajectory::read_csv`]); `path` names the
    /// source in errors.
    pub fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        Self::from_joint_csv(nf_io::parse_joint_csv(text.as_bytes(), path, None)?, path)
    }

    /// Reads a trajectory file: the workspace's joint-trajectory CSV with a header naming the
    /// time column (`time_s`, `time` or `t`) and the joints. Files written by earlier versions
    /// (header `t,q1,...,qn`) read as they are; a file without a header, or without a time
    /// column, is refused with a message saying which header to add.
    pub fn read_csv(path: &Path) -> Result<Self> {
        Self::from_joint_csv(nf_io::read_joint_csv(path, None)?, path)
    }

    fn from_joint_csv(csv: nf_io::JointCsv, path: &Path) -> Result<Self> {
        let bad = |message: String| Error::Trajectory {
            path: path.to_path_buf(),
            message,
        };
        let cols = csv.rows.first().map_or(0, Vec::len);
        let Some(names) = csv.joint_names else {
            return Err(bad(format!(
                "no header: a trajectory starts with the line `time_s,<joint names>`; for a file whose first column is the time (the old header-less layout), add the line `t,{}` at the top",
                default_joint_names(cols.saturating_sub(1)).join(",")
            )));
        };
        let Some(t) = csv.times_s else {
            return Err(bad(format!(
                "no time column: the header `{}` must start with `time_s` (or `time`, `t`)",
                names.join(",")
            )));
        };
        let dof = names.len();
        let q = csv.rows.concat();
        Self::checked(t, q, dof, names, path)
    }

    /// The CSV text ([`nf_io::table::joint_csv_bytes`]): the header `time_s,<joint names>` and
    /// one row per step, values printed so they parse back exactly.
    pub fn to_csv(&self) -> Result<String> {
        let bytes = self.csv_bytes(Path::new("<memory>"))?;
        // Utf-8 names and ascii numbers: the lossy conversion never replaces anything.
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    fn csv_bytes(&self, path: &Path) -> Result<Vec<u8>> {
        let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
        Ok(nf_io::table::joint_csv_bytes(
            path,
            &names,
            Some(&self.t),
            &self.rows(),
        )?)
    }

    /// Writes the trajectory CSV atomically.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.csv_bytes(path)?)
    }
}

/// Parses a table of numbers (an optional header line of names, then rows as wide as the
/// first), through `nf_io::table`; `path` names the source in errors.
pub fn parse_numeric_csv(text: &str, path: &Path) -> Result<Vec<Vec<f64>>> {
    Ok(nf_io::table::parse_table(text.as_bytes(), path)?.rows)
}

/// One demonstration: a scene observation and the trajectory shown in it.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstration {
    /// Folder name (identifies the demonstration in reports).
    pub name: String,
    /// The scene image.
    pub scene: SceneImage,
    /// The joint trajectory.
    pub trajectory: Trajectory,
    /// The hidden task parameters, if known (`params.csv`); NFMP never reads them, the baselines do.
    pub task_params: Option<Vec<f64>>,
}

/// File name of the scene image inside a demonstration folder.
pub const SCENE_FILE: &str = "scene.png";
/// File name of the trajectory inside a demonstration folder.
pub const TRAJECTORY_FILE: &str = "trajectory.csv";
/// File name of the optional task parameters inside a demonstration folder.
pub const PARAMS_FILE: &str = "params.csv";

/// Reads one demonstration folder.
pub fn read_demo(dir: &Path) -> Result<Demonstration> {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let scene_path = dir.join(SCENE_FILE);
    let traj_path = dir.join(TRAJECTORY_FILE);
    for p in [&scene_path, &traj_path] {
        if !p.is_file() {
            return Err(Error::Demo {
                path: dir.to_path_buf(),
                message: format!(
                    "missing `{}` (a demonstration needs {SCENE_FILE} and {TRAJECTORY_FILE})",
                    p.file_name().unwrap_or_default().to_string_lossy()
                ),
            });
        }
    }
    let scene = SceneImage::read_png(&scene_path)?;
    let trajectory = Trajectory::read_csv(&traj_path)?;
    let params_path = dir.join(PARAMS_FILE);
    let task_params = if params_path.is_file() {
        let rows = nf_io::read_table(&params_path)?.rows;
        if rows.len() != 1 {
            return Err(Error::Demo {
                path: dir.to_path_buf(),
                message: format!("`{PARAMS_FILE}` has {} rows; expected one", rows.len()),
            });
        }
        rows.into_iter().next()
    } else {
        None
    };
    Ok(Demonstration {
        name,
        scene,
        trajectory,
        task_params,
    })
}

/// Reads every demonstration in `dir` (each sub-folder), sorted by name, and checks they agree:
/// same image size, same number of steps and joints, task parameters on all or none.
pub fn read_demos(dir: &Path) -> Result<Vec<Demonstration>> {
    let entries = std::fs::read_dir(dir).map_err(io("listing", dir))?;
    let mut dirs = Vec::new();
    for e in entries {
        let e = e.map_err(io("listing", dir))?;
        if e.path().is_dir() {
            dirs.push(e.path());
        }
    }
    dirs.sort();
    if dirs.is_empty() {
        return Err(Error::NoDemos {
            path: dir.to_path_buf(),
        });
    }
    let demos = dirs
        .iter()
        .map(|d| read_demo(d))
        .collect::<Result<Vec<_>>>()?;
    check_consistent(&demos, dir)?;
    Ok(demos)
}

/// Checks that demonstrations agree on image size, steps, joints and task-parameter count.
pub fn check_consistent(demos: &[Demonstration], dir: &Path) -> Result<()> {
    let Some(first) = demos.first() else {
        return Err(Error::NoDemos {
            path: dir.to_path_buf(),
        });
    };
    for d in demos {
        let path = dir.join(&d.name);
        d.scene.check_size(
            first.scene.width,
            first.scene.height,
            &path.join(SCENE_FILE),
        )?;
        if d.trajectory.steps() != first.trajectory.steps()
            || d.trajectory.dof() != first.trajectory.dof()
        {
            return Err(Error::Demo {
                path,
                message: format!(
                    "trajectory has {} steps of {} joints; `{}` has {} of {}",
                    d.trajectory.steps(),
                    d.trajectory.dof(),
                    first.name,
                    first.trajectory.steps(),
                    first.trajectory.dof()
                ),
            });
        }
        if d.trajectory.joint_names() != first.trajectory.joint_names() {
            return Err(Error::Demo {
                path,
                message: format!(
                    "trajectory names joints {:?}; `{}` names {:?}",
                    d.trajectory.joint_names(),
                    first.name,
                    first.trajectory.joint_names()
                ),
            });
        }
        if d.task_params.as_ref().map(Vec::len) != first.task_params.as_ref().map(Vec::len) {
            return Err(Error::Demo {
                path,
                message: format!(
                    "task parameters ({:?} values) disagree with `{}` ({:?})",
                    d.task_params.as_ref().map(Vec::len),
                    first.name,
                    first.task_params.as_ref().map(Vec::len)
                ),
            });
        }
    }
    Ok(())
}

/// Writes demonstrations under `dir` in the layout [`read_demos`] reads.
pub fn write_demos(dir: &Path, demos: &[Demonstration]) -> Result<()> {
    for d in demos {
        let sub = dir.join(&d.name);
        d.scene.write_png(&sub.join(SCENE_FILE))?;
        d.trajectory.write_csv(&sub.join(TRAJECTORY_FILE))?;
        if let Some(p) = &d.task_params {
            nf_io::write_table(&sub.join(PARAMS_FILE), None, std::slice::from_ref(p))?;
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically ([`nf_io::write_atomic`]: a temporary file in the same
/// folder, persisted by one rename, removed on every failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nf_io::write_atomic(path, bytes).map_err(|e| io("writing", path)(e.into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_and_blank_lines_skip_and_the_time_header_may_be_spelled_t() {
        let a = Trajectory::parse_csv("t,q1\n0,1\n1,2\n", Path::new("a")).unwrap();
        let b = Trajectory::parse_csv("# c\ntime_s,q1\n0,1\n\n1,2\n", Path::new("b")).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.q(), &[1.0, 2.0]);
    }
}
