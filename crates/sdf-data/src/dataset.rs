//! SDF dataset files: one safetensors file per object with the arrays of an [`SdfSampleSet`] and
//! JSON metadata (format version, source mesh, normalisation, sampling preset, seed).
//!
//! Arrays, all `f32`, all in the unit-sphere frame of `normalized_from_object`:
//! `points` `(n, 3)`, `sdf` `(n)`, `surface_points` `(m, 3)`, `surface_normals` `(m, 3)`.
//! The metadata is the JSON of [`DatasetMeta`] under the safetensors metadata key `sdf_data`.
//! Files are written atomically; reading checks the version and every shape.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use nalgebra::{Point3, Similarity3, Translation3, UnitQuaternion, Vector3};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh_io::{read_bytes, write_atomic};
use crate::sampling::{SdfSampleSet, SdfSamplingConfig, SurfaceSamples};

/// The on-disk format version this build writes and reads.
pub const DATASET_FORMAT_VERSION: u32 = 1;

/// Metadata key inside the safetensors header.
const META_KEY: &str = "sdf_data";

/// The similarity `normalized_from_object` as stored: `x' = scale · x + translation`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormalizationMeta {
    /// Translation applied after scaling (`s · t` in the official `(x + t) · s`).
    pub translation: [f64; 3],
    /// Uniform scale `s`.
    pub scale: f64,
}

impl NormalizationMeta {
    /// From a similarity without rotation (as [`crate::unit_sphere_transform`] returns).
    pub fn from_similarity(normalized_from_object: &Similarity3<f64>) -> Self {
        let t = normalized_from_object.isometry.translation.vector;
        NormalizationMeta {
            translation: [t.x, t.y, t.z],
            scale: normalized_from_object.scaling(),
        }
    }

    /// Back to the similarity.
    pub fn to_similarity(&self) -> Similarity3<f64> {
        Similarity3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::identity(),
            self.scale,
        )
    }
}

/// Everything about how a dataset file was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// Format version ([`DATASET_FORMAT_VERSION`] when written by this build).
    pub version: u32,
    /// Where the mesh came from: a file path or a procedural description.
    pub source_mesh: String,
    /// The map from the mesh's frame to the frame of the arrays.
    pub normalized_from_object: NormalizationMeta,
    /// The sampling preset and sizes.
    pub sampling: SdfSamplingConfig,
    /// The seed of the `ChaCha8Rng` that drew the samples.
    pub seed: u64,
    /// Free-form extra information (e.g. category, parameters, part frames), kept verbatim.
    #[serde(default)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One object's dataset file in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfDataset {
    /// Metadata.
    pub meta: DatasetMeta,
    /// Samples (the normalisation inside equals `meta.normalized_from_object`).
    pub samples: SdfSampleSet,
}

impl SdfDataset {
    /// Pairs samples with metadata, taking the normalisation from the samples.
    pub fn new(
        samples: SdfSampleSet,
        source_mesh: impl Into<String>,
        sampling: SdfSamplingConfig,
        seed: u64,
    ) -> Self {
        SdfDataset {
            meta: DatasetMeta {
                version: DATASET_FORMAT_VERSION,
                source_mesh: source_mesh.into(),
                normalized_from_object: NormalizationMeta::from_similarity(
                    &samples.normalized_from_object,
                ),
                sampling,
                seed,
                extra: BTreeMap::new(),
            },
            samples,
        }
    }
}

fn to_f32_bytes(values: impl Iterator<Item = f64>) -> Vec<u8> {
    values.flat_map(|v| (v as f32).to_le_bytes()).collect()
}

fn flatten(points: &[Point3<f64>]) -> Vec<u8> {
    to_f32_bytes(points.iter().flat_map(|p| [p.x, p.y, p.z]))
}

fn flatten_v(vs: &[Vector3<f64>]) -> Vec<u8> {
    to_f32_bytes(vs.iter().flat_map(|p| [p.x, p.y, p.z]))
}

/// Writes the dataset atomically (temporary file + rename).
pub fn write_dataset(path: &Path, dataset: &SdfDataset) -> Result<()> {
    let s = &dataset.samples;
    if s.points.len() != s.sdf.len() || s.surface.points.len() != s.surface.normals.len() {
        return Err(Error::InvalidArgument(format!(
            "dataset arrays disagree: {} points, {} sdf values, {} surface points, {} normals",
            s.points.len(),
            s.sdf.len(),
            s.surface.points.len(),
            s.surface.normals.len()
        )));
    }
    let arrays: Vec<(&str, Vec<u8>, Vec<usize>)> = vec![
        ("points", flatten(&s.points), vec![s.points.len(), 3]),
        (
            "sdf",
            to_f32_bytes(s.sdf.iter().copied()),
            vec![s.sdf.len()],
        ),
        (
            "surface_points",
            flatten(&s.surface.points),
            vec![s.surface.points.len(), 3],
        ),
        (
            "surface_normals",
            flatten_v(&s.surface.normals),
            vec![s.surface.normals.len(), 3],
        ),
    ];
    let views = arrays
        .iter()
        .map(|(name, bytes, shape)| {
            TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map(|v| (*name, v))
                .map_err(|e| Error::InvalidArgument(format!("array `{name}`: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    let meta_json = serde_json::to_string(&dataset.meta)
        .map_err(|e| Error::InvalidArgument(format!("metadata does not serialise: {e}")))?;
    let mut info = HashMap::new();
    info.insert(META_KEY.to_string(), meta_json);
    let bytes = safetensors::serialize(views, Some(info)).map_err(|e| {
        Error::InvalidArgument(format!("cannot serialise `{}`: {e}", path.display()))
    })?;
    write_atomic(path, &bytes)
}

/// Reads an `f32` array, checking its dtype and that its shape is `(rows, 3)` or `(rows)`.
fn read_array(
    st: &SafeTensors<'_>,
    path: &Path,
    name: &str,
    columns: Option<usize>,
) -> Result<Vec<f32>> {
    let view = st.tensor(name).map_err(|e| {
        Error::parse(
            path,
            0,
            format!("array `{name}` missing or unreadable: {e}"),
        )
    })?;
    let shape = view.shape().to_vec();
    let ok = match columns {
        Some(c) => shape.len() == 2 && shape[1] == c,
        None => shape.len() == 1,
    };
    if !ok || view.dtype() != Dtype::F32 {
        return Err(Error::ShapeMismatch {
            path: path.to_path_buf(),
            name: name.to_string(),
            found: shape,
            expected: match columns {
                Some(c) => format!("(n, {c}) f32 (found dtype {:?})", view.dtype()),
                None => format!("(n) f32 (found dtype {:?})", view.dtype()),
            },
        });
    }
    Ok(view
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn points_of(flat: &[f32]) -> Vec<Point3<f64>> {
    flat.chunks_exact(3)
        .map(|c| Point3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
        .collect()
}

/// Reads a dataset file, checking the format version and every array's shape.
pub fn read_dataset(path: &Path) -> Result<SdfDataset> {
    let bytes = read_bytes(path)?;
    read_dataset_bytes(&bytes, path)
}

/// Parses the bytes of a dataset file; `path` is only used in error messages. The same checks as
/// [`read_dataset`]; safetensors itself checks every array's byte range against the buffer, so
/// nothing is allocated beyond the file's length.
pub fn read_dataset_bytes(bytes: &[u8], path: &Path) -> Result<SdfDataset> {
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| Error::parse(path, 0, format!("not a safetensors file: {e}")))?;
    let (_, header) = SafeTensors::read_metadata(bytes)
        .map_err(|e| Error::parse(path, 0, format!("not a safetensors file: {e}")))?;
    let json = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(META_KEY))
        .ok_or_else(|| {
            Error::parse(
                path,
                0,
                format!("no `{META_KEY}` metadata: not an sdf-data dataset"),
            )
        })?;
    let value: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| Error::parse(path, 0, format!("metadata is not json: {e}")))?;
    let found = value
        .get("version")
        .and_then(serde_json::Value::as_u64)
        .ok_or_else(|| Error::parse(path, 0, "metadata has no integer `version`"))?;
    if found != u64::from(DATASET_FORMAT_VERSION) {
        return Err(Error::VersionMismatch {
            path: path.to_path_buf(),
            found: u32::try_from(found).unwrap_or(u32::MAX),
            expected: DATASET_FORMAT_VERSION,
        });
    }
    let meta: DatasetMeta = serde_json::from_value(value)
        .map_err(|e| Error::parse(path, 0, format!("bad metadata: {e}")))?;
    // `Similarity3::from_parts` panics on a zero scale (found by nf-fuzz), and a negative or
    // non-finite one is no normalisation.
    let norm = &meta.normalized_from_object;
    let finite_translation = norm.translation.iter().all(|t| t.is_finite());
    if !(norm.scale.is_finite() && norm.scale > 0.0 && finite_translation) {
        return Err(Error::parse(
            path,
            0,
            format!(
                "metadata `normalized_from_object` has scale {} and translation {:?}; the scale must be finite and > 0, the translation finite",
                norm.scale, norm.translation
            ),
        ));
    }
    let points = read_array(&st, path, "points", Some(3))?;
    let sdf = read_array(&st, path, "sdf", None)?;
    let surface_points = read_array(&st, path, "surface_points", Some(3))?;
    let surface_normals = read_array(&st, path, "surface_normals", Some(3))?;
    if sdf.len() * 3 != points.len() {
        return Err(Error::ShapeMismatch {
            path: path.to_path_buf(),
            name: "sdf".into(),
            found: vec![sdf.len()],
            expected: format!("({}) to match `points`", points.len() / 3),
        });
    }
    if surface_normals.len() != surface_points.len() {
        return Err(Error::ShapeMismatch {
            path: path.to_path_buf(),
            name: "surface_normals".into(),
            found: vec![surface_normals.len() / 3, 3],
            expected: format!(
                "({}, 3) to match `surface_points`",
                surface_points.len() / 3
            ),
        });
    }
    let samples = SdfSampleSet {
        normalized_from_object: meta.normalized_from_object.to_similarity(),
        surface: SurfaceSamples {
            points: points_of(&surface_points),
            normals: points_of(&surface_normals)
                .into_iter()
                .map(|p| p.coords)
                .collect(),
        },
        points: points_of(&points),
        sdf: sdf.iter().map(|&v| f64::from(v)).collect(),
    };
    Ok(SdfDataset { meta, samples })
}
