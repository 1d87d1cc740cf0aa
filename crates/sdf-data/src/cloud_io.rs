//! Reading and writing point clouds: PCD (ASCII and binary), PLY (vertices, optional normals),
//! XYZ text (`x y z [nx ny nz]` per line, spaces or commas, `#` comments) and NumPy `.npy`
//! arrays of shape `(n, 3)` (`float32` or `float64`, C order).
//!
//! Every count a header announces is checked against the bytes that follow it and against
//! [`MAX_CLOUD_POINTS`] before anything is allocated for it, so memory stays proportional to the
//! file's length.
//!
//! Readers refuse non-finite coordinates ([`read_cloud`]); depth sensors mark missing returns with
//! NaN, and [`read_cloud_dropping_non_finite`] drops those points and says how many it dropped.

mod npy;
mod pcd;

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Vector3};

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::mesh::check_finite;
use crate::mesh_io::{extension, read_bytes, read_ply_data, write_atomic, write_ply_bytes};

pub use self::npy::{MAX_NPY_HEADER, read_npy_points};
pub use self::pcd::{
    LZF_MAX_RATIO, MAX_PCD_COUNT, MAX_PCD_UNCOMPRESSED, PcdEncoding, lzf_decompress,
};

/// The most points a cloud file may announce (2^28 ≈ 268 million, 6.4 GB as `f64` points); a
/// header announcing more is refused before any allocation.
pub const MAX_CLOUD_POINTS: usize = 1 << 28;

/// Point-cloud file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudFormat {
    /// Point Cloud Library `.pcd`: ASCII, binary or `binary_compressed` (LZF).
    Pcd,
    /// `.ply` vertices (faces ignored).
    Ply,
    /// `.xyz` / `.txt`: one point per line.
    Xyz,
    /// NumPy `.npy`, shape `(n, 3)`, `float32` or `float64`, C order (no normals).
    Npy,
}

impl CloudFormat {
    /// The format named by the extension of `path` (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = extension(path);
        match ext.as_str() {
            "pcd" => Ok(CloudFormat::Pcd),
            "ply" => Ok(CloudFormat::Ply),
            "xyz" | "txt" => Ok(CloudFormat::Xyz),
            "npy" => Ok(CloudFormat::Npy),
            _ => Err(Error::UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
                expected: "`.pcd`, `.ply`, `.xyz`, `.txt` or `.npy`",
            }),
        }
    }
}

/// Reads a point cloud without checking finiteness.
fn read_raw(path: &Path) -> Result<PointCloud> {
    let format = CloudFormat::from_path(path)?;
    let bytes = read_bytes(path)?;
    read_raw_bytes(&bytes, format, path)
}

/// Parses a point cloud without checking finiteness; errors on an empty cloud.
fn read_raw_bytes(bytes: &[u8], format: CloudFormat, path: &Path) -> Result<PointCloud> {
    let cloud = match format {
        CloudFormat::Pcd => pcd::read(bytes, path)?,
        CloudFormat::Ply => {
            let d = read_ply_data(bytes, path)?;
            PointCloud {
                points: d.vertices,
                normals: d.normals,
            }
        }
        CloudFormat::Xyz => read_xyz(bytes, path)?,
        CloudFormat::Npy => PointCloud::from_points(npy::read_npy_points(bytes, path)?),
    };
    if cloud.points.is_empty() {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            what: "points",
        });
    }
    Ok(cloud)
}

/// Reads a point cloud, the format chosen by the extension; errors on empty clouds and on any
/// non-finite coordinate.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    let cloud = read_raw(path)?;
    checked_finite(cloud, path)
}

/// Parses point-cloud `bytes` of the given format; `path` is only used in error messages.
/// The same checks as [`read_cloud`].
pub fn read_cloud_bytes(bytes: &[u8], format: CloudFormat, path: &Path) -> Result<PointCloud> {
    let cloud = read_raw_bytes(bytes, format, path)?;
    checked_finite(cloud, path)
}

fn checked_finite(cloud: PointCloud, path: &Path) -> Result<PointCloud> {
    check_finite(path, "point", &cloud.points)?;
    if let Some(n) = &cloud.normals {
        let as_points: Vec<Point3<f64>> = n.iter().map(|v| Point3::from(*v)).collect();
        check_finite(path, "normal", &as_points)?;
    }
    Ok(cloud)
}

/// Reads a point cloud and drops the points with a non-finite coordinate (or normal); returns the
/// cloud and the number dropped. Errors when nothing finite is left.
pub fn read_cloud_dropping_non_finite(path: &Path) -> Result<(PointCloud, usize)> {
    let cloud = read_raw(path)?;
    let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            finite(&cloud.points[i].coords) && cloud.normals.as_ref().is_none_or(|n| finite(&n[i]))
        })
        .collect();
    let dropped = cloud.len() - keep.len();
    if keep.is_empty() {
        return Err(Error::Empty {
            path: path.to_path_buf(),
            what: "finite points",
        });
    }
    Ok((cloud.select(&keep), dropped))
}

/// Writes a point cloud atomically, the format chosen by the extension (PCD binary `float32`,
/// `SIZE 4`, as PCL's `PointXYZ` loaders expect; PLY binary little-endian `f64`, XYZ text with
/// full precision, `.npy` `float64` without the normals). For an exact PCD round trip write
/// [`PcdEncoding::Binary`] (`f64`) with [`write_cloud_with`].
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    write_cloud_with(path, cloud, PcdEncoding::BinaryF32)
}

/// [`write_cloud`] with a choice of PCD encoding (ignored for other formats).
pub fn write_cloud_with(path: &Path, cloud: &PointCloud, pcd_encoding: PcdEncoding) -> Result<()> {
    cloud.validate()?;
    let bytes = match CloudFormat::from_path(path)? {
        CloudFormat::Pcd => pcd::write(cloud, pcd_encoding),
        CloudFormat::Ply => write_ply_bytes(&cloud.points, cloud.normals.as_deref(), None, true),
        CloudFormat::Xyz => write_xyz(cloud),
        CloudFormat::Npy => npy::write_npy_points(&cloud.points),
    };
    write_atomic(path, &bytes)
}

fn read_xyz(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| Error::parse(path, 0, format!("not utf-8 text: {e}")))?;
    let mut points = Vec::new();
    let mut normals = Vec::new();
    let mut width = None;
    for (l, line) in text.lines().enumerate() {
        let line_no = l + 1;
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let values = line
            .split(|c: char| c == ',' || c.is_ascii_whitespace())
            .filter(|t| !t.is_empty())
            .map(|t| {
                t.parse::<f64>()
                    .map_err(|_| Error::parse(path, line_no, format!("malformed number `{t}`")))
            })
            .collect::<Result<Vec<f64>>>()?;
        if values.len() != 3 && values.len() != 6 {
            return Err(Error::parse(
                path,
                line_no,
                format!(
                    "{} values, expected 3 (x y z) or 6 (x y z nx ny nz)",
                    values.len()
                ),
            ));
        }
        if *width.get_or_insert(values.len()) != values.len() {
            return Err(Error::parse(
                path,
                line_no,
                format!(
                    "{} values, but earlier lines have {}",
                    values.len(),
                    width.unwrap_or(0)
                ),
            ));
        }
        points.push(Point3::new(values[0], values[1], values[2]));
        if values.len() == 6 {
            normals.push(Vector3::new(values[3], values[4], values[5]));
        }
    }
    Ok(PointCloud {
        points,
        normals: (width == Some(6)).then_some(normals),
    })
}

fn write_xyz(cloud: &PointCloud) -> Vec<u8> {
    let mut s = String::with_capacity(cloud.len() * 64);
    for (i, p) in cloud.points.iter().enumerate() {
        let _ = write!(s, "{:?} {:?} {:?}", p.x, p.y, p.z);
        if let Some(n) = &cloud.normals {
            let _ = write!(s, " {:?} {:?} {:?}", n[i].x, n[i].y, n[i].z);
        }
        s.push('\n');
    }
    s.into_bytes()
}
