//! The fuzz targets: one per reader of outside data, each executing an input through the
//! reader's public entry point (in memory where the reader has one, through a scratch file
//! otherwise).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};

use crate::seeds;

/// A reader of outside data, one fuzz target each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reader {
    /// Wavefront OBJ meshes (`sdf_data::read_mesh_bytes`).
    Obj,
    /// STL meshes, ASCII and binary.
    Stl,
    /// PLY meshes and clouds, ASCII and binary (both `read_mesh_bytes` and `read_cloud_bytes`).
    Ply,
    /// PCD point clouds, ASCII and binary.
    Pcd,
    /// XYZ text point clouds.
    Xyz,
    /// NumPy `.npy` point arrays (`sdf_data::read_npy_points`, used by `xtask sdf` too).
    Npy,
    /// URDF robots (`robot_io::Chain::from_urdf_str`).
    Urdf,
    /// Joint-trajectory CSV (`robot_io::read_joint_csv`, with and without expected joints).
    JointCsv,
    /// NFMP scene images (`nfmp::SceneImage::from_png_bytes`).
    ScenePng,
    /// Grasp files and joint-trajectory JSON (`robot_io::read_grasp_file`, `read_trajectory_json`).
    Grasp,
    /// SDF dataset files (`sdf_data::read_dataset_bytes`).
    Dataset,
    /// NFMP demonstration trajectories (`nfmp::Trajectory::parse_csv`).
    DemoCsv,
    /// nf-core checkpoints: the config JSON and the safetensors weights
    /// (`nf_core::checkpoint::read_config`, `load_vars`).
    Checkpoint,
    /// Grasp-transfer part models (`grasp_transfer::load_model`).
    GraspModel,
    /// NFMP models (`nfmp::NfmpModel::load`).
    NfmpModel,
}

impl Reader {
    /// Every reader, in the order `all` runs them.
    pub const ALL: [Reader; 15] = [
        Reader::Obj,
        Reader::Stl,
        Reader::Ply,
        Reader::Pcd,
        Reader::Xyz,
        Reader::Npy,
        Reader::Urdf,
        Reader::JointCsv,
        Reader::ScenePng,
        Reader::Grasp,
        Reader::Dataset,
        Reader::DemoCsv,
        Reader::Checkpoint,
        Reader::GraspModel,
        Reader::NfmpModel,
    ];

    /// The reader's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Reader::Obj => "obj",
            Reader::Stl => "stl",
            Reader::Ply => "ply",
            Reader::Pcd => "pcd",
            Reader::Xyz => "xyz",
            Reader::Npy => "npy",
            Reader::Urdf => "urdf",
            Reader::JointCsv => "joint-csv",
            Reader::ScenePng => "scene-png",
            Reader::Grasp => "grasp",
            Reader::Dataset => "dataset",
            Reader::DemoCsv => "demo-csv",
            Reader::Checkpoint => "checkpoint",
            Reader::GraspModel => "grasp-model",
            Reader::NfmpModel => "nfmp-model",
        }
    }

    /// The reader named `name`, if any.
    pub fn from_name(name: &str) -> Option<Reader> {
        Reader::ALL.into_iter().find(|r| r.name() == name)
    }

    /// Keywords of the format that the mutators insert and substitute (header fields, tags).
    pub fn dictionary(self) -> &'static [&'static [u8]] {
        match self {
            Reader::Obj => &[b"v", b"f", b"vn", b"vt", b"o", b"g", b"-1", b"0", b"//", b"/"],
            Reader::Stl => &[
                b"solid", b"facet normal 0 0 1", b"outer loop", b"vertex 0 0 0", b"endloop",
                b"endfacet", b"endsolid",
            ],
            Reader::Ply => &[
                b"ply",
                b"format ascii 1.0",
                b"format binary_little_endian 1.0",
                b"format binary_big_endian 1.0",
                b"element vertex 3",
                b"element face 1",
                b"property float x",
                b"property double nx",
                b"property uchar red",
                b"property list uchar int vertex_indices",
                b"property list uint uint vertex_indices",
                b"property list int int vertex_index",
                b"comment x",
                b"end_header",
            ],
            Reader::Pcd => &[
                b"VERSION 0.7", b"FIELDS x y z", b"FIELDS x y z normal_x normal_y normal_z",
                b"SIZE 4 4 4", b"SIZE 8 8 8", b"TYPE F F F", b"TYPE U I F", b"COUNT 1 1 1",
                b"COUNT 0", b"WIDTH", b"HEIGHT", b"POINTS", b"DATA ascii", b"DATA binary",
                b"DATA binary_compressed", b"VIEWPOINT 0 0 0 1 0 0 0",
            ],
            Reader::Xyz => &[b"#", b",", b"nan", b"inf", b"1e308", b"-0"],
            Reader::Npy => &[
                b"'descr':", b"'<f4'", b"'<f8'", b"'>f8'", b"'<i8'", b"'fortran_order':",
                b"True", b"False", b"'shape':", b"(", b")", b",", b"(0, 3)", b"(1, 3)",
                b"(3,)",
            ],
            Reader::Urdf => &[
                b"<robot name=\"r\">",
                b"</robot>",
                b"<link name=\"a\"/>",
                b"<link name=\"b\"><visual><geometry><box size=\"1 1 1\"/></geometry></visual></link>",
                b"<joint name=\"j\" type=\"revolute\">",
                b"<joint name=\"k\" type=\"continuous\">",
                b"type=\"prismatic\"",
                b"type=\"fixed\"",
                b"type=\"floating\"",
                b"</joint>",
                b"<parent link=\"a\"/>",
                b"<child link=\"b\"/>",
                b"<child link=\"a\"/>",
                b"<axis xyz=\"0 0 0\"/>",
                b"<origin xyz=\"0 0 1\" rpy=\"0 0 0\"/>",
                b"<limit lower=\"1\" upper=\"-1\" effort=\"1\" velocity=\"1\"/>",
                b"<mimic joint=\"j\" multiplier=\"2\" offset=\"0\"/>",
                b"<mimic joint=\"k\"/>",
                b"<mesh filename=\"package://x/y.stl\" scale=\"1 1 1\"/>",
                b"<!--",
                b"-->",
            ],
            Reader::JointCsv | Reader::DemoCsv => &[
                b"time_s", b"t", b"j1", b"j2", b"q1", b",", b"#", b"nan", b"inf", b"\n",
            ],
            Reader::ScenePng => &[b"IHDR", b"IDAT", b"IEND", b"PLTE", b"tEXt", b"zTXt", b"iCCP"],
            Reader::Grasp => &[
                b"{", b"}", b"[", b"]", b",", b"null", b"1e999", b"\"frame\"", b"\"grasps\"",
                b"\"frame_from_grasp\"", b"\"opening_m\"", b"\"score\"", b"\"times_s\"",
                b"\"positions\"", b"\"joint_names\"",
            ],
            Reader::Dataset => &[
                b"\"dtype\":\"F32\"", b"\"dtype\":\"F64\"", b"\"dtype\":\"I64\"", b"\"shape\":[",
                b"\"data_offsets\":[", b"\"__metadata__\"", b"\"sdf_data\"", b"\\\"version\\\"",
                b"[]", b"{}",
            ],
            Reader::Checkpoint | Reader::GraspModel | Reader::NfmpModel => &[
                b"\"config\"", b"\"weights_fnv1a64\"", b"\"version\"", b"\"format\"",
                b"\"kind\"", b"\"dtype\":\"F32\"", b"\"dtype\":\"BF16\"", b"\"shape\":[",
                b"\"data_offsets\":[", b"null", b"[]", b"{}",
            ],
        }
    }
}

/// What one execution did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Execution {
    /// The reader accepted the input.
    Accepted,
    /// The reader refused it with an error (the intended outcome for a bad file).
    Refused,
    /// The reader panicked; the panic's message.
    Panicked(String),
}

/// A reader ready to execute inputs: its seeds, its scratch folder, and for checkpoints the
/// variables they load into.
pub struct Target {
    reader: Reader,
    seeds: Vec<Vec<u8>>,
    dir: tempfile::TempDir,
    vars: Vec<(String, Var)>,
}

/// Splits a two-file input: a `u32` little-endian length, the first file, then the second.
pub(crate) fn split_pair(data: &[u8]) -> (&[u8], &[u8]) {
    if data.len() < 4 {
        return (data, &[]);
    }
    let n = u32::from_le_bytes([data[0], data[1], data[2], data[3]]) as usize;
    let rest = &data[4..];
    let n = n.min(rest.len());
    (&rest[..n], &rest[n..])
}

/// Joins two files into one input (see [`split_pair`]).
pub(crate) fn join_pair(first: &[u8], second: &[u8]) -> Vec<u8> {
    let mut out = (first.len() as u32).to_le_bytes().to_vec();
    out.extend_from_slice(first);
    out.extend_from_slice(second);
    out
}

/// The variables of the nf-core checkpoint seed: two small tensors.
pub(crate) fn checkpoint_vars() -> Result<Vec<(String, Var)>, String> {
    let dev = Device::Cpu;
    let w = Tensor::arange(0f32, 6.0, &dev)
        .and_then(|t| t.reshape((2, 3)))
        .map_err(|e| e.to_string())?;
    let b = Tensor::zeros(3, DType::F32, &dev).map_err(|e| e.to_string())?;
    Ok(vec![
        (
            "layer.weight".into(),
            Var::from_tensor(&w).map_err(|e| e.to_string())?,
        ),
        (
            "layer.bias".into(),
            Var::from_tensor(&b).map_err(|e| e.to_string())?,
        ),
    ])
}

/// Writes a model-folder input (manifest, then config and weights, joined by [`join_pair`])
/// as `manifest.json`, `model.<g>.json` and `model.<g>.safetensors` in a fresh `dir`, with
/// `g` the (possibly mutated) manifest's `generation` where it is a small number, else 1.
fn write_model_folder(dir: &Path, data: &[u8]) -> bool {
    let (manifest, rest) = split_pair(data);
    let (config, weights) = split_pair(rest);
    let g = serde_json::from_slice::<serde_json::Value>(manifest)
        .ok()
        .and_then(|v| v.get("generation").and_then(|g| g.as_u64()))
        .filter(|g| *g < 1 << 20)
        .unwrap_or(1);
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).is_ok()
        && write(&dir.join("manifest.json"), manifest)
        && write(&dir.join(format!("model.{g}.json")), config)
        && write(&dir.join(format!("model.{g}.safetensors")), weights)
}

fn write(path: &Path, bytes: &[u8]) -> bool {
    std::fs::write(path, bytes).is_ok()
}

impl Target {
    /// Prepares `reader`: generates its seeds and a scratch folder in the system's temporary folder.
    pub fn new(reader: Reader) -> Result<Target, String> {
        let dir = tempfile::tempdir().map_err(|e| format!("scratch folder: {e}"))?;
        Target::with_scratch(reader, dir)
    }

    /// [`Target::new`] with the scratch folder (for the readers that only read files) under
    /// `parent`; a memory-backed folder (`/dev/shm`) makes those executions tens of times faster.
    pub fn with_scratch_in(reader: Reader, parent: &Path) -> Result<Target, String> {
        let dir = tempfile::Builder::new()
            .prefix("nf-fuzz-")
            .tempdir_in(parent)
            .map_err(|e| format!("scratch folder in `{}`: {e}", parent.display()))?;
        Target::with_scratch(reader, dir)
    }

    fn with_scratch(reader: Reader, dir: tempfile::TempDir) -> Result<Target, String> {
        std::fs::create_dir_all(dir.path().join("part"))
            .map_err(|e| format!("scratch folder: {e}"))?;
        let seeds = seeds::seeds(reader, dir.path())?;
        let vars = if reader == Reader::Checkpoint {
            checkpoint_vars()?
        } else {
            Vec::new()
        };
        Ok(Target {
            reader,
            seeds,
            dir,
            vars,
        })
    }

    /// The reader.
    pub fn reader(&self) -> Reader {
        self.reader
    }

    /// The seeds (valid files of the format).
    pub fn seeds(&self) -> &[Vec<u8>] {
        &self.seeds
    }

    /// The input of execution `index` (see [`crate::input`]).
    pub fn input(&self, seed: u64, index: u64) -> Vec<u8> {
        crate::input(&self.seeds, self.reader.dictionary(), seed, index)
    }

    fn scratch(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Runs `data` through the reader, catching a panic.
    pub fn execute(&self, data: &[u8]) -> Execution {
        match catch_unwind(AssertUnwindSafe(|| self.run(data))) {
            Ok(true) => Execution::Accepted,
            Ok(false) => Execution::Refused,
            Err(payload) => Execution::Panicked(
                payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "panic with a non-string payload".into()),
            ),
        }
    }

    /// `true` when the reader accepted `data`.
    fn run(&self, data: &[u8]) -> bool {
        use sdf_data::{CloudFormat, MeshFormat};
        match self.reader {
            Reader::Obj => {
                sdf_data::read_mesh_bytes(data, MeshFormat::Obj, Path::new("fuzz.obj")).is_ok()
            }
            Reader::Stl => {
                sdf_data::read_mesh_bytes(data, MeshFormat::Stl, Path::new("fuzz.stl")).is_ok()
            }
            Reader::Ply => {
                let p = Path::new("fuzz.ply");
                let mesh = sdf_data::read_mesh_bytes(data, MeshFormat::Ply, p).is_ok();
                let cloud = sdf_data::read_cloud_bytes(data, CloudFormat::Ply, p).is_ok();
                mesh || cloud
            }
            Reader::Pcd => {
                sdf_data::read_cloud_bytes(data, CloudFormat::Pcd, Path::new("fuzz.pcd")).is_ok()
            }
            Reader::Xyz => {
                sdf_data::read_cloud_bytes(data, CloudFormat::Xyz, Path::new("fuzz.xyz")).is_ok()
            }
            Reader::Npy => {
                sdf_data::read_cloud_bytes(data, CloudFormat::Npy, Path::new("fuzz.npy")).is_ok()
            }
            Reader::Urdf => {
                let Ok(text) = std::str::from_utf8(data) else {
                    return false;
                };
                robot_io::Chain::from_urdf_str(text, "fuzz.urdf").is_ok()
            }
            Reader::JointCsv => {
                let p = self.scratch("fuzz.csv");
                if !write(&p, data) {
                    return false;
                }
                let free = robot_io::read_joint_csv(&p, None).is_ok();
                let named = robot_io::read_joint_csv(&p, Some(&["j1", "j2"])).is_ok();
                free || named
            }
            Reader::ScenePng => {
                nfmp::SceneImage::from_png_bytes(data, Path::new("fuzz.png")).is_ok()
            }
            Reader::Grasp => {
                let p = self.scratch("fuzz.json");
                if !write(&p, data) {
                    return false;
                }
                let grasp = robot_io::read_grasp_file(&p).is_ok();
                let traj = robot_io::read_trajectory_json(&p).is_ok();
                grasp || traj
            }
            Reader::Dataset => {
                sdf_data::read_dataset_bytes(data, Path::new("fuzz.safetensors")).is_ok()
            }
            Reader::DemoCsv => {
                let Ok(text) = std::str::from_utf8(data) else {
                    return false;
                };
                nfmp::Trajectory::parse_csv(text, Path::new("trajectory.csv")).is_ok()
            }
            Reader::Checkpoint => {
                let (json, weights) = split_pair(data);
                let w = self.scratch("m.safetensors");
                if !(write(&self.scratch("m.json"), json) && write(&w, weights)) {
                    return false;
                }
                match nf_core::checkpoint::read_config::<serde_json::Value>(&w) {
                    Ok(config) => nf_core::checkpoint::load_vars(&w, &self.vars, &config).is_ok(),
                    Err(_) => false,
                }
            }
            Reader::GraspModel => {
                let dir = self.scratch("part");
                write_model_folder(&dir, data)
                    && grasp_transfer::load_model(&dir, &Device::Cpu).is_ok()
            }
            Reader::NfmpModel => {
                let dir = self.scratch("nfmp");
                write_model_folder(&dir, data) && nfmp::NfmpModel::load(&dir, &Device::Cpu).is_ok()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_seed_is_accepted_by_its_reader() {
        // A seed the reader refuses would make the fuzzing start from nothing valid.
        for reader in Reader::ALL {
            let t = Target::new(reader).unwrap();
            assert!(!t.seeds().is_empty(), "{reader:?}");
            for (i, s) in t.seeds().iter().enumerate() {
                // robot-io's `two_link/meshes/fore.stl` is an empty solid, rightly refused.
                let expected = if reader == Reader::Stl && s.len() == 25 {
                    Execution::Refused
                } else {
                    Execution::Accepted
                };
                assert_eq!(t.execute(s), expected, "{reader:?} seed {i}");
            }
        }
    }

    #[test]
    fn pairs_split_back() {
        let j = join_pair(b"{}", b"weights");
        assert_eq!(split_pair(&j), (&b"{}"[..], &b"weights"[..]));
        assert_eq!(split_pair(b"\xff\xff\xff\xffab"), (&b"ab"[..], &b""[..]));
    }
}
