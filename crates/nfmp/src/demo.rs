//! Demonstrations on disk: a scene image (PNG) and a joint trajectory (CSV) per demonstration.
//!
//! Layout of a demonstration folder (documented in the crate README):
//!
//! ```text
//! <dir>/<name>/scene.png        8-bit RGB, every demonstration the same size
//! <dir>/<name>/trajectory.csv   header `t,q1,...,qn` (optional), then one row per step
//! <dir>/<name>/params.csv       optional: one row of task parameters (baselines only)
//! ```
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

/// A joint trajectory: `steps` time stamps and a `steps × dof` row-major matrix of joint values (rad).
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    t: Vec<f64>,
    q: Vec<f64>,
    dof: usize,
}

impl Trajectory {
    /// Builds a trajectory; `q` is row-major `t.len() × dof`.
    /// Fails on fewer than 2 steps, zero joints, a length mismatch, a non-finite value or time that does not increase.
    pub fn new(t: Vec<f64>, q: Vec<f64>, dof: usize) -> Result<Self> {
        Self::checked(t, q, dof, Path::new("<memory>"))
    }

    fn checked(t: Vec<f64>, q: Vec<f64>, dof: usize, path: &Path) -> Result<Self> {
        let bad = |message: String| Error::Trajectory {
            path: path.to_path_buf(),
            message,
        };
        if dof == 0 {
            return Err(bad("no joint columns (need t and at least q1)".into()));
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
        Ok(Self { t, q, dof })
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

    /// Parses CSV text; `path` names the source in errors.
    pub fn parse_csv(text: &str, path: &Path) -> Result<Self> {
        let rows = parse_numeric_csv(text, path)?;
        let cols = rows.first().map(|r| r.len()).unwrap_or(0);
        if cols < 2 {
            return Err(Error::Trajectory {
                path: path.to_path_buf(),
                message: format!("{cols} columns; need t and at least one joint"),
            });
        }
        let t = rows.iter().map(|r| r[0]).collect();
        let q = rows.iter().flat_map(|r| r[1..].iter().copied()).collect();
        Self::checked(t, q, cols - 1, path)
    }

    /// Reads a trajectory CSV (`t,q1,...,qn`).
    pub fn read_csv(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(io("reading", path))?;
        Self::parse_csv(&text, path)
    }

    /// The CSV text: a header `t,q1,...,qn` and one row per step, values printed so they parse back exactly.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("t");
        for j in 0..self.dof {
            s.push_str(&format!(",q{}", j + 1));
        }
        s.push('\n');
        for i in 0..self.steps() {
            s.push_str(&format!("{:?}", self.t[i]));
            for v in self.row(i) {
                s.push_str(&format!(",{v:?}"));
            }
            s.push('\n');
        }
        s
    }

    /// Writes the trajectory CSV atomically.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_csv().as_bytes())
    }
}

/// Parses comma-separated numbers; an optional first line that is not numeric is a header.
/// Blank lines and lines starting with `#` are skipped. Every row must have as many cells as the first.
pub fn parse_numeric_csv(text: &str, path: &Path) -> Result<Vec<Vec<f64>>> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut seen_first = false;
    for (k, line) in text.lines().enumerate() {
        let line_no = k + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let first_line = !seen_first;
        seen_first = true;
        if first_line && cells.iter().any(|c| c.parse::<f64>().is_err()) {
            // A header: all cells must be non-numeric labels.
            continue;
        }
        let mut row = Vec::with_capacity(cells.len());
        for (c, cell) in cells.iter().enumerate() {
            let v: f64 = cell.parse().map_err(|_| Error::CsvNumber {
                path: path.to_path_buf(),
                line: line_no,
                column: c + 1,
                cell: cell.to_string(),
            })?;
            if !v.is_finite() {
                return Err(Error::CsvNotFinite {
                    path: path.to_path_buf(),
                    line: line_no,
                    column: c + 1,
                    cell: cell.to_string(),
                });
            }
            row.push(v);
        }
        if let Some(first) = rows.first()
            && first.len() != row.len()
        {
            return Err(Error::CsvRagged {
                path: path.to_path_buf(),
                line: line_no,
                found: row.len(),
                expected: first.len(),
            });
        }
        rows.push(row);
    }
    Ok(rows)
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
        let text = std::fs::read_to_string(&params_path).map_err(io("reading", &params_path))?;
        let rows = parse_numeric_csv(&text, &params_path)?;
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
            let line: Vec<String> = p.iter().map(|v| format!("{v:?}")).collect();
            write_atomic(
                &sub.join(PARAMS_FILE),
                format!("{}\n", line.join(",")).as_bytes(),
            )?;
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
    fn header_is_optional_and_comments_skip() {
        let a = Trajectory::parse_csv("t,q1\n0,1\n1,2\n", Path::new("a")).unwrap();
        let b = Trajectory::parse_csv("# c\n0,1\n\n1,2\n", Path::new("b")).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.q(), &[1.0, 2.0]);
    }
}
