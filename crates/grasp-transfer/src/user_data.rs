//! Training sets from the user's own meshes: a folder of meshes of one category (OBJ, STL, PLY,
//! metres, one shared canonical pose) and one demonstrated grasp in the workspace's grasp-file
//! format (`robot_io::GraspFile`, the grasp on one named mesh, in that mesh's frame).
//!
//! Each mesh goes through the pipeline of the procedural instances ([`crate::parts`]):
//!
//! 1. **Checks**: the largest bounding-box side must lie in [`MESH_EXTENT_RANGE_M`] (a mesh in
//!    millimetres is refused, saying so); the watertightness check of `sdf-data`
//!    ([`sdf_data::WatertightMesh::new_outward`], inward meshes flipped). A mesh that is not
//!    watertight gets its sign from the generalised winding number instead, and
//!    [`UserMesh::warning`] names the file and the defect.
//! 2. **Normalisation** to the unit sphere about the bounding-box centre (spec §1.3,
//!    [`sdf_data::normalize_mesh`]).
//! 3. **Samples** ([`mesh_samples`]): area-uniform surface points, Gaussian near-surface points at
//!    the pool's σ's, uniform points in the unit ball, each with its exact signed distance
//!    (closest triangle) in unit-sphere units.
//! 4. **Local surface** around the demonstrated frame ([`sdf_data::local_surface`]): the samples
//!    are expressed in the grasp frame and those within [`POOL_RADIUS_FACTOR`] × the part
//!    radius are kept. Training then re-selects the ball of the part radius (default
//!    [`DEFAULT_PART_RADIUS`] = 0.5 unit-sphere units, the paper's) under each instance's
//!    learned pose every epoch; the pool's margin leaves the learned pose room to move.
//!
//! The demonstrated frame is applied to every mesh, as the official code does with ShapeNet's
//! category-aligned meshes; the learned per-instance SE(3) and scale absorb the remaining
//! misalignment. The demonstration's mesh is instance 0, whose learned pose defines the
//! canonical grasp.
//!
//! Nothing is ever written into the mesh folder: [`train_from_folder`] refuses an output folder
//! inside it before reading anything else.

use std::path::{Path, PathBuf};

use candle_core::Device;
use nalgebra::{Isometry3, Point3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{MeshSdf, SignRule, TriangleMesh, WatertightMesh};

use crate::checkpoint::{Opened, Start, open_for_training};
use crate::config::TrainConfig;
use crate::dataset::{PartDataset, PartInstance, to_f32_points};
use crate::error::{Error, Result};
use crate::part_model::{EpochStats, PartModel};
use crate::parts::PoolConfig;

/// Default radius of the local ball, unit-sphere units (the paper's 0.5, about half the object's
/// bounding radius).
pub const DEFAULT_PART_RADIUS: f64 = 0.5;
/// The sample pool of each instance keeps the points within this many part radii of the
/// demonstrated frame (the learned pose moves the ball during training; the official pool is the
/// whole object, which this margin approximates at the default radius).
pub const POOL_RADIUS_FACTOR: f64 = 2.0;
/// Plausible largest bounding-box side of a mesh, metres (the range of transfer's clouds).
pub const MESH_EXTENT_RANGE_M: (f64, f64) = (0.01, 2.0);
/// Farthest the demonstrated grasp frame's origin may lie from the demonstration mesh's
/// surface, metres: half the Panda hand's largest opening ([`crate::gripper::OPENING_M`]); a
/// grasp whose tool centre point is farther from every surface cannot touch the object.
pub const MAX_GRASP_SURFACE_DISTANCE_M: f64 = crate::gripper::OPENING_M / 2.0;
/// Most meshes one folder may hold.
pub const MAX_MESHES: usize = 4096;
/// The mesh extensions read (case-insensitive).
pub const MESH_EXTENSIONS: [&str; 3] = ["obj", "stl", "ply"];

/// What is wrong with a folder of meshes, a mesh or a demonstration: every variant names the
/// file and the field or value at fault.
#[derive(Debug, thiserror::Error)]
pub enum UserDataError {
    /// The folder could not be listed.
    #[error("cannot list the mesh folder `{dir}`: {cause}")]
    ListFolder {
        /// The folder.
        dir: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// The folder holds no mesh.
    #[error("the mesh folder `{dir}` holds no mesh (files ending in .obj, .stl or .ply)")]
    NoMeshes {
        /// The folder.
        dir: PathBuf,
    },
    /// The folder holds a single mesh; a part model needs at least two instances.
    #[error(
        "the mesh folder `{dir}` holds one mesh (`{file}`); a part model needs at least 2 meshes of the category"
    )]
    OneMesh {
        /// The folder.
        dir: PathBuf,
        /// The one mesh.
        file: String,
    },
    /// More meshes than [`MAX_MESHES`].
    #[error("the mesh folder `{dir}` holds {count} meshes; at most {max} are read")]
    TooManyMeshes {
        /// The folder.
        dir: PathBuf,
        /// Meshes found.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A mesh could not be read or is malformed.
    #[error("mesh `{file}`: {cause}")]
    Mesh {
        /// The mesh file.
        file: PathBuf,
        /// The cause.
        cause: sdf_data::Error,
    },
    /// A mesh's extent is not that of a tabletop object in metres.
    #[error(
        "mesh `{file}`: largest bounding-box side is {extent:.4}; expected {min_m} to {max_m} metres{hint}"
    )]
    ImplausibleMeshExtent {
        /// The mesh file.
        file: PathBuf,
        /// Its largest bounding-box side, in the file's units.
        extent: f64,
        /// Smallest plausible extent.
        min_m: f64,
        /// Largest plausible extent.
        max_m: f64,
        /// A guess at the cause (", is it in millimetres? ...").
        hint: String,
    },
    /// The grasp file could not be read or does not follow the format (wrong schema, a
    /// non-unit quaternion, ...).
    #[error("demonstration: {0}")]
    GraspFile(#[from] robot_io::Error),
    /// The grasp file holds no grasp or more than one.
    #[error(
        "demonstration `{file}`: `grasps` holds {count} grasps; a demonstration is exactly one grasp"
    )]
    NotOneGrasp {
        /// The grasp file.
        file: PathBuf,
        /// Grasps in it.
        count: usize,
    },
    /// The demonstrated grasp does not say which mesh it is on.
    #[error(
        "demonstration `{file}`: grasp 0 has no `mesh` field; name the mesh of `{dir}` the grasp is on"
    )]
    NoMeshField {
        /// The grasp file.
        file: PathBuf,
        /// The mesh folder.
        dir: PathBuf,
    },
    /// The demonstration names a mesh that is not in the folder.
    #[error(
        "demonstration `{file}`: grasp 0 `mesh` is `{mesh}`, which is not a mesh of `{dir}` (found: {found})"
    )]
    DemoMeshMissing {
        /// The grasp file.
        file: PathBuf,
        /// The name in the file.
        mesh: String,
        /// The mesh folder.
        dir: PathBuf,
        /// The meshes found, comma-separated (the first few).
        found: String,
    },
    /// The demonstrated grasp frame is far from every surface of its mesh.
    #[error(
        "demonstration `{file}`: grasp 0 `position` is {distance_m:.4} m from the nearest surface of `{mesh}`; at most {max_m} m is accepted (is the grasp in the mesh's frame and in metres?)"
    )]
    GraspFarFromSurface {
        /// The grasp file.
        file: PathBuf,
        /// The mesh.
        mesh: String,
        /// Distance from the frame's origin to the mesh, metres.
        distance_m: f64,
        /// The limit, [`MAX_GRASP_SURFACE_DISTANCE_M`].
        max_m: f64,
    },
    /// The part radius is not a finite positive number.
    #[error("part radius {radius_m} m is not a finite number > 0")]
    BadPartRadius {
        /// The radius asked for.
        radius_m: f64,
    },
    /// The local pool of a mesh around the demonstrated frame is empty.
    #[error(
        "mesh `{file}`: no surface or distance samples within {pool_radius:.3} unit-sphere units of the demonstrated frame (is the mesh in the category's shared pose?)"
    )]
    EmptyLocalSurface {
        /// The mesh file.
        file: PathBuf,
        /// The pool radius, unit-sphere units.
        pool_radius: f64,
    },
    /// The output folder lies inside the mesh folder.
    #[error(
        "the output folder `{out}` is inside the mesh folder `{dir}`; nothing is ever written there, choose another output"
    )]
    OutputInsideMeshes {
        /// The output folder.
        out: PathBuf,
        /// The mesh folder.
        dir: PathBuf,
    },
}

impl From<UserDataError> for Error {
    fn from(e: UserDataError) -> Self {
        Error::UserData(Box::new(e))
    }
}

/// One mesh of the user's folder, checked and normalised.
#[derive(Clone, Debug)]
pub struct UserMesh {
    /// The file it was read from.
    pub path: PathBuf,
    /// The mesh normalised to the unit sphere (outward faces when watertight).
    pub normalized: TriangleMesh,
    /// `normalized_from_object`: bounding-box centre to the origin, farthest vertex at radius 1.
    pub normalized_from_object: nalgebra::Similarity3<f64>,
    /// How signs of distances are decided: pseudo-normals when watertight and one piece, the
    /// generalised winding number otherwise (not watertight, or several closed shells, which
    /// may overlap).
    pub sign: SignRule,
    /// Largest bounding-box side, metres.
    pub extent_m: f64,
    /// A warning for the user (not watertight, or flipped), naming the file; `None` when clean.
    pub warning: Option<String>,
    sdf: MeshSdf,
}

impl UserMesh {
    /// Reads, checks and normalises a mesh file (steps 1–2 of the module docs).
    pub fn read(path: &Path) -> std::result::Result<Self, UserDataError> {
        let mesh = sdf_data::read_mesh(path).map_err(|cause| UserDataError::Mesh {
            file: path.to_path_buf(),
            cause,
        })?;
        Self::new(mesh, path)
    }

    /// Checks and normalises `mesh`; `path` names it in errors and warnings.
    pub fn new(mesh: TriangleMesh, path: &Path) -> std::result::Result<Self, UserDataError> {
        let mesh_err = |cause| UserDataError::Mesh {
            file: path.to_path_buf(),
            cause,
        };
        mesh.validate().map_err(mesh_err)?;
        let (lo, hi) = mesh.bounding_box().ok_or_else(|| {
            mesh_err(sdf_data::Error::InvalidArgument(
                "the mesh has no vertices".into(),
            ))
        })?;
        let extent = (hi - lo).max();
        let (min_m, max_m) = MESH_EXTENT_RANGE_M;
        if !(extent.is_finite() && (min_m..=max_m).contains(&extent)) {
            let hint = if (min_m..=max_m).contains(&(extent / 1000.0)) {
                format!(
                    ", is it in millimetres? (it would be {:.4} m; scale the file by 0.001)",
                    extent / 1000.0
                )
            } else if (min_m..=max_m).contains(&(extent / 100.0)) {
                format!(
                    ", is it in centimetres? (it would be {:.4} m; scale the file by 0.01)",
                    extent / 100.0
                )
            } else {
                String::new()
            };
            return Err(UserDataError::ImplausibleMeshExtent {
                file: path.to_path_buf(),
                extent,
                min_m,
                max_m,
                hint,
            });
        }
        let (normalized, normalized_from_object) =
            sdf_data::normalize_mesh(&mesh).map_err(mesh_err)?;
        let shells = shell_count(&normalized);
        let (normalized, sdf, sign, warning) = match WatertightMesh::new_outward(normalized.clone())
        {
            Ok((w, flipped)) if shells > 1 => {
                // Closed shells that may overlap (parts exported without a boolean union): the
                // nearest face can be a buried one, so pseudo-normals can give the wrong sign;
                // the winding number counts 2 in an overlap, which is inside.
                let warning = flipped
                    .then(|| format!("mesh `{}`: faces pointed inward; flipped", path.display()));
                let sdf = MeshSdf::with_winding_number(w.mesh()).map_err(mesh_err)?;
                (w.into_inner(), sdf, SignRule::WindingNumber, warning)
            }
            Ok((w, flipped)) => {
                let warning = flipped
                    .then(|| format!("mesh `{}`: faces pointed inward; flipped", path.display()));
                let sdf = MeshSdf::new(&w);
                (w.into_inner(), sdf, SignRule::PseudoNormal, warning)
            }
            Err(sdf_data::Error::NotWatertight { reason }) => {
                let sdf = MeshSdf::with_winding_number(&normalized).map_err(mesh_err)?;
                let warning = format!(
                    "mesh `{}` is not watertight ({reason}); signs of distances come from the generalised winding number",
                    path.display()
                );
                (normalized, sdf, SignRule::WindingNumber, Some(warning))
            }
            Err(e) => return Err(mesh_err(e)),
        };
        Ok(UserMesh {
            path: path.to_path_buf(),
            normalized,
            normalized_from_object,
            sign,
            extent_m: extent,
            warning,
            sdf,
        })
    }

    /// The file name (no folder).
    pub fn file_name(&self) -> String {
        self.path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    }

    /// Distance (metres) from `p` (object frame, metres) to the mesh's surface.
    pub fn distance_m(&self, p: &Point3<f64>) -> f64 {
        let q = self.normalized_from_object * p;
        self.sdf.unsigned_distance(&q) / self.normalized_from_object.scaling()
    }

    /// `normalized_from_grasp`: a grasp frame given in the object frame (metres), its origin
    /// mapped by the normalisation, its rotation kept.
    pub fn normalized_from_grasp(&self, object_from_grasp: &Isometry3<f64>) -> Isometry3<f64> {
        let origin =
            self.normalized_from_object * Point3::from(object_from_grasp.translation.vector);
        Isometry3::from_parts(origin.coords.into(), object_from_grasp.rotation)
    }
}

/// Number of connected pieces of `mesh` (faces sharing a vertex index are connected).
pub fn shell_count(mesh: &TriangleMesh) -> usize {
    let mut parent: Vec<u32> = (0..mesh.vertices.len() as u32).collect();
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    for f in &mesh.faces {
        let a = find(&mut parent, f[0]);
        for &v in &f[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let mut used = vec![false; mesh.vertices.len()];
    for f in &mesh.faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    (0..mesh.vertices.len() as u32)
        .filter(|&i| used[i as usize] && find(&mut parent, i) == i)
        .count()
}

/// Surface and signed-distance samples of a normalised mesh (step 3 of the module docs), all in
/// unit-sphere units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshSamples {
    /// Area-uniform points on the surface.
    pub surface: Vec<Point3<f64>>,
    /// Near-surface and uniform points.
    pub points: Vec<Point3<f64>>,
    /// The exact signed distance of each of `points` (negative inside).
    pub sdf: Vec<f64>,
}

/// Draws the pool mixture of `pools` on `mesh` (normalised): `pools.surface` surface points,
/// `pools.near_per_sigma` points per σ of `pools.sigmas` (a random surface point plus N(0, σ²)
/// on each axis), `pools.uniform` points uniform in the unit ball, and their exact signed
/// distances, from `rng` only.
pub fn mesh_samples(
    mesh: &UserMesh,
    pools: &PoolConfig,
    rng: &mut ChaCha8Rng,
) -> std::result::Result<MeshSamples, UserDataError> {
    let err = |cause| UserDataError::Mesh {
        file: mesh.path.clone(),
        cause,
    };
    let surface = sdf_data::sample_surface(
        &mesh.normalized,
        pools.surface,
        sdf_data::SurfaceNormals::Face,
        rng,
    )
    .map_err(err)?
    .points;
    let mut points = Vec::with_capacity(pools.near_per_sigma * pools.sigmas.len() + pools.uniform);
    for &sigma in &pools.sigmas {
        points.extend(
            sdf_data::sample_near_surface(&surface, pools.near_per_sigma, sigma, rng)
                .map_err(err)?,
        );
    }
    points.extend(sdf_data::sample_ball(pools.uniform, 1.0, rng));
    let sdf = mesh.sdf.signed_distances(&points);
    Ok(MeshSamples {
        surface,
        points,
        sdf,
    })
}

impl PartInstance {
    /// One training instance from a user's mesh and the demonstrated frame
    /// `object_from_grasp` (the mesh's frame, metres): samples of the normalised mesh
    /// ([`mesh_samples`]) expressed in the grasp frame, those within `pool_radius` (unit-sphere
    /// units; [`POOL_RADIUS_FACTOR`] × the part radius in [`user_dataset`]) kept.
    pub fn from_mesh(
        mesh: &UserMesh,
        object_from_grasp: &Isometry3<f64>,
        pools: &PoolConfig,
        pool_radius: f64,
        rng: &mut ChaCha8Rng,
    ) -> std::result::Result<PartInstance, UserDataError> {
        Self::from_mesh_normalized(
            mesh,
            &mesh.normalized_from_grasp(object_from_grasp),
            pools,
            pool_radius,
            rng,
        )
    }

    /// [`PartInstance::from_mesh`] with the grasp frame given in the mesh's normalised frame
    /// (`normalized_from_grasp`, unit-sphere units), as after [`align_meshes`].
    pub fn from_mesh_normalized(
        mesh: &UserMesh,
        normalized_from_grasp: &Isometry3<f64>,
        pools: &PoolConfig,
        pool_radius: f64,
        rng: &mut ChaCha8Rng,
    ) -> std::result::Result<PartInstance, UserDataError> {
        let s = mesh_samples(mesh, pools, rng)?;
        let err = |cause| UserDataError::Mesh {
            file: mesh.path.clone(),
            cause,
        };
        let surf =
            sdf_data::local_surface(&s.surface, normalized_from_grasp, pool_radius).map_err(err)?;
        let near =
            sdf_data::local_surface(&s.points, normalized_from_grasp, pool_radius).map_err(err)?;
        if surf.points.is_empty() || near.points.is_empty() {
            return Err(UserDataError::EmptyLocalSurface {
                file: mesh.path.clone(),
                pool_radius,
            });
        }
        Ok(PartInstance {
            surface: to_f32_points(&surf.points),
            sdf_points: to_f32_points(&near.points),
            sdf_values: near.indices.iter().map(|&i| s.sdf[i] as f32).collect(),
        })
    }
}

/// A checked folder of meshes and its demonstration.
#[derive(Clone, Debug)]
pub struct MeshFolder {
    /// The folder.
    pub dir: PathBuf,
    /// The meshes, the demonstration's first, then the others by file name.
    pub meshes: Vec<UserMesh>,
    /// The demonstrated grasp frame in the demonstration mesh's frame (metres).
    pub object_from_grasp: Isometry3<f64>,
    /// The demonstrated grasp as read (validated, quaternion normalised).
    pub demonstration: robot_io::Grasp,
    /// Distance of the demonstrated frame's origin from the demonstration mesh, metres.
    pub grasp_surface_distance_m: f64,
}

impl MeshFolder {
    /// The warnings of the meshes (not watertight, flipped), each naming its file.
    pub fn warnings(&self) -> Vec<String> {
        self.meshes
            .iter()
            .filter_map(|m| m.warning.clone())
            .collect()
    }
}

/// The mesh files of `dir` (not recursive), sorted by name.
pub fn mesh_files(dir: &Path) -> std::result::Result<Vec<PathBuf>, UserDataError> {
    let list = |cause| UserDataError::ListFolder {
        dir: dir.to_path_buf(),
        cause,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(list)? {
        let entry = entry.map_err(list)?;
        let path = entry.path();
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        if MESH_EXTENSIONS.contains(&ext.as_str()) && path.is_file() {
            files.push(path);
            if files.len() > MAX_MESHES {
                return Err(UserDataError::TooManyMeshes {
                    dir: dir.to_path_buf(),
                    count: files.len(),
                    max: MAX_MESHES,
                });
            }
        }
    }
    files.sort();
    Ok(files)
}

/// Reads the demonstration `grasp_file` and the meshes of `dir` and checks them (the "bad input"
/// of the module docs: no meshes, one mesh, implausible extents, a demonstration naming a
/// missing mesh, a grasp far from the surface, a malformed grasp file); reads and writes nothing
/// else.
pub fn read_mesh_folder(
    dir: &Path,
    grasp_file: &Path,
) -> std::result::Result<MeshFolder, UserDataError> {
    let file = robot_io::read_grasp_file(grasp_file)?;
    if file.grasps.len() != 1 {
        return Err(UserDataError::NotOneGrasp {
            file: grasp_file.to_path_buf(),
            count: file.grasps.len(),
        });
    }
    let demonstration = file.grasps[0].clone();
    let files = mesh_files(dir)?;
    match files.len() {
        0 => {
            return Err(UserDataError::NoMeshes {
                dir: dir.to_path_buf(),
            });
        }
        1 => {
            return Err(UserDataError::OneMesh {
                dir: dir.to_path_buf(),
                file: name_of(&files[0]),
            });
        }
        _ => {}
    }
    let Some(demo_name) = demonstration.mesh.clone() else {
        return Err(UserDataError::NoMeshField {
            file: grasp_file.to_path_buf(),
            dir: dir.to_path_buf(),
        });
    };
    let Some(demo_index) = files.iter().position(|f| name_of(f) == demo_name) else {
        let mut found: Vec<String> = files.iter().take(8).map(|f| name_of(f)).collect();
        if files.len() > 8 {
            found.push(format!("… {} in all", files.len()));
        }
        return Err(UserDataError::DemoMeshMissing {
            file: grasp_file.to_path_buf(),
            mesh: demo_name,
            dir: dir.to_path_buf(),
            found: found.join(", "),
        });
    };
    let object_from_grasp = demonstration.pose();
    let mut order = vec![demo_index];
    order.extend((0..files.len()).filter(|&i| i != demo_index));
    let mut meshes = Vec::with_capacity(files.len());
    for &i in &order {
        meshes.push(UserMesh::read(&files[i])?);
    }
    let distance = meshes[0].distance_m(&Point3::from(object_from_grasp.translation.vector));
    if distance.is_nan() || distance > MAX_GRASP_SURFACE_DISTANCE_M {
        return Err(UserDataError::GraspFarFromSurface {
            file: grasp_file.to_path_buf(),
            mesh: demo_name,
            distance_m: distance,
            max_m: MAX_GRASP_SURFACE_DISTANCE_M,
        });
    }
    Ok(MeshFolder {
        dir: dir.to_path_buf(),
        meshes,
        object_from_grasp,
        demonstration,
        grasp_surface_distance_m: distance,
    })
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The part dataset of a folder: one [`PartInstance::from_mesh`] per mesh (the demonstration's
/// first), with the demonstrated frame applied to every mesh, the pools of `pools`, the pool
/// radius [`POOL_RADIUS_FACTOR`] × `radius` (unit-sphere units), samples drawn from `seed`.
pub fn user_dataset(
    folder: &MeshFolder,
    pools: &PoolConfig,
    radius: f64,
    seed: u64,
) -> Result<PartDataset> {
    user_dataset_aligned(folder, None, pools, radius, seed)
}

/// [`user_dataset`] after [`align_meshes`]: mesh `i`'s grasp frame is the demonstration's
/// carried through `aligned[i]` (`normalized_0_from_normalized_i`) instead of applied in its
/// own frame; `None` is [`user_dataset`].
pub fn user_dataset_aligned(
    folder: &MeshFolder,
    aligned: Option<&[Isometry3<f64>]>,
    pools: &PoolConfig,
    radius: f64,
    seed: u64,
) -> Result<PartDataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let demo = folder.meshes[0].normalized_from_grasp(&folder.object_from_grasp);
    let instances = folder
        .meshes
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let frame = match aligned {
                Some(a) => a[i].inverse() * demo,
                None => m.normalized_from_grasp(&folder.object_from_grasp),
            };
            PartInstance::from_mesh_normalized(
                m,
                &frame,
                pools,
                POOL_RADIUS_FACTOR * radius,
                &mut rng,
            )
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    PartDataset::new(instances)
}

/// How far [`align_meshes`] moved one mesh into the demonstration mesh's frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MeshMove {
    /// The mesh file name.
    pub file: String,
    /// Rotation angle, degrees.
    pub angle_deg: f64,
    /// Shift of the bounding-box centre, metres (demonstration mesh's scale).
    pub shift_m: f64,
}

/// Whole-object self-alignment of the folder's meshes (the model of the paper's whole-object
/// experiment, [`crate::alignment`]): one model over every normalised mesh whole (ball radius
/// `config.train.radius`, poses without scale), whose learned rigid poses `P_i` bring the
/// meshes into one canonical frame; returns `normalized_0_from_normalized_i = P_0⁻¹ P_i` per
/// mesh (identity for the demonstration's) and how far each was moved. `config.train`'s
/// instances become the meshes, its batch at most their number. Progress goes to `progress`.
pub fn align_meshes(
    folder: &MeshFolder,
    config: &crate::alignment::AlignmentConfig,
    device: &Device,
    progress: &mut dyn FnMut(&EpochStats) -> bool,
) -> Result<(Vec<Isometry3<f64>>, Vec<MeshMove>)> {
    let n = folder.meshes.len();
    let mut tc = config.train.clone();
    tc.instances = n;
    tc.batch_size = tc.batch_size.clamp(1, n);
    let mut rng = ChaCha8Rng::seed_from_u64(tc.seed);
    let instances = folder
        .meshes
        .iter()
        .map(|m| {
            PartInstance::from_mesh_normalized(
                m,
                &Isometry3::identity(),
                &config.pools,
                1e9,
                &mut rng,
            )
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let dataset = PartDataset::new(instances)?;
    let mut model = PartModel::new("alignment", &tc, device)?;
    crate::train::train(&mut model, &dataset, None, progress)?;
    let rigid = |p: &crate::dataset::InstancePose| {
        Isometry3::from_parts(
            p.translation.into(),
            nalgebra::UnitQuaternion::from_matrix(&p.rotation),
        )
    };
    let poses = model.poses()?;
    let p0_inv = rigid(&poses[0]).inverse();
    let s0 = folder.meshes[0].normalized_from_object.scaling();
    let aligned: Vec<Isometry3<f64>> = poses.iter().map(|p| p0_inv * rigid(p)).collect();
    let moves = aligned
        .iter()
        .zip(&folder.meshes)
        .map(|(a, m)| MeshMove {
            file: m.file_name(),
            angle_deg: a.rotation.angle().to_degrees(),
            shift_m: a.translation.vector.norm() / s0,
        })
        .collect();
    Ok((aligned, moves))
}

/// The options of [`train_from_folder`].
#[derive(Clone, Debug)]
pub struct UserTraining {
    /// The preset's training configuration (model, learning rates, epochs, batch, seed); its
    /// `instances` becomes the number of meshes, `batch_size` at most that, and `epochs` is
    /// scaled so that the number of Adam steps is the preset's
    /// (`epochs · ⌊instances / batch⌋` steps).
    pub train: TrainConfig,
    /// The sample pools.
    pub pools: PoolConfig,
    /// Radius of the local ball in metres on the demonstration mesh (converted with its
    /// normalisation scale); `None`: [`DEFAULT_PART_RADIUS`] unit-sphere units.
    pub part_radius_m: Option<f64>,
    /// Move an existing, different checkpoint aside and start afresh (see
    /// [`open_for_training`]).
    pub restart: bool,
    /// The model's name (recorded in the checkpoint; a resume must use the same).
    pub name: String,
    /// Run the whole-object self-alignment ([`align_meshes`]) first with these settings, for
    /// meshes that are not in one shared pose; `None`: the meshes are taken as aligned. The
    /// alignment is not checkpointed: a resumed run aligns again (deterministically, from the
    /// same seed and thread count).
    pub align: Option<crate::alignment::AlignmentConfig>,
}

/// Which stage of [`train_from_folder`] a progress report is from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The whole-object self-alignment (`UserTraining::align`).
    Align,
    /// The part model.
    Part,
}

/// What [`train_from_folder`] did.
pub struct UserTrainReport {
    /// The trained (or resumed, or finished) model.
    pub model: PartModel,
    /// How the checkpoint folder was found.
    pub start: Start,
    /// Where an old checkpoint was moved (with `restart`).
    pub moved_aside: Option<PathBuf>,
    /// The folder as read (meshes in training order, warnings).
    pub folder: MeshFolder,
    /// The configuration trained with.
    pub config: TrainConfig,
    /// With `align`: how far each mesh was moved into the demonstration mesh's frame.
    pub moves: Option<Vec<MeshMove>>,
}

/// The training configuration [`train_from_folder`] uses for `folder`: see [`UserTraining`].
pub fn user_train_config(folder: &MeshFolder, options: &UserTraining) -> Result<TrainConfig> {
    let mut cfg = options.train.clone();
    let n = folder.meshes.len();
    let steps_per_epoch = (cfg.instances / cfg.batch_size.max(1)).max(1);
    cfg.batch_size = cfg.batch_size.clamp(1, n);
    let steps = cfg.epochs.saturating_mul(steps_per_epoch);
    let new_steps_per_epoch = (n / cfg.batch_size).max(1);
    cfg.epochs = steps.div_ceil(new_steps_per_epoch).max(1);
    cfg.instances = n;
    cfg.radius = match options.part_radius_m {
        None => DEFAULT_PART_RADIUS,
        Some(r) if r.is_finite() && r > 0.0 => {
            r * folder.meshes[0].normalized_from_object.scaling()
        }
        Some(r) => return Err(UserDataError::BadPartRadius { radius_m: r }.into()),
    };
    Ok(cfg)
}

/// Trains a part model from the meshes of `meshes_dir` and the one demonstrated grasp of
/// `grasp_file` into the checkpoint folder `out` (resumed through [`open_for_training`] when it
/// holds an unfinished run of the same configuration); `progress` sees every epoch's losses and
/// returns `false` to stop (the model is checkpointed and resumes later). `out` must not lie
/// inside `meshes_dir`: nothing is written there.
pub fn train_from_folder(
    meshes_dir: &Path,
    grasp_file: &Path,
    out: &Path,
    options: &UserTraining,
    device: &Device,
    progress: &mut dyn FnMut(Stage, &EpochStats) -> bool,
) -> Result<UserTrainReport> {
    if is_inside(out, meshes_dir) {
        return Err(UserDataError::OutputInsideMeshes {
            out: out.to_path_buf(),
            dir: meshes_dir.to_path_buf(),
        }
        .into());
    }
    let folder = read_mesh_folder(meshes_dir, grasp_file)?;
    let config = user_train_config(&folder, options)?;
    let Opened {
        mut model,
        start,
        moved_aside,
    } = open_for_training(out, &model_name(options), &config, options.restart, device)?;
    let mut moves = None;
    if model.epochs_done < config.epochs {
        let aligned = match &options.align {
            Some(a) => {
                let (aligned, m) =
                    align_meshes(&folder, a, device, &mut |s| progress(Stage::Align, s))?;
                moves = Some(m);
                Some(aligned)
            }
            None => None,
        };
        let dataset = user_dataset_aligned(
            &folder,
            aligned.as_deref(),
            &options.pools,
            config.radius,
            config.seed,
        )?;
        crate::train::train(&mut model, &dataset, Some(out), &mut |s| {
            progress(Stage::Part, s)
        })?;
    }
    Ok(UserTrainReport {
        model,
        start,
        moved_aside,
        folder,
        config,
        moves,
    })
}

/// The checkpoint's model name: `options.name`, with ` (aligned)` when the meshes are
/// self-aligned first (so that a resume with and without `align` cannot mix).
pub fn model_name(options: &UserTraining) -> String {
    if options.align.is_some() {
        format!("{} (aligned)", options.name)
    } else {
        options.name.clone()
    }
}

/// Whether `path` is `dir` or lies inside it (both resolved through their nearest existing
/// ancestor, so symbolic links and `..` do not hide it).
pub fn is_inside(path: &Path, dir: &Path) -> bool {
    fn resolve(p: &Path) -> PathBuf {
        // The nearest existing ancestor, canonicalised (a relative path's walk ends at `.`),
        // then the missing components appended.
        let mut existing = p;
        let mut rest = Vec::new();
        while !existing.as_os_str().is_empty() && !existing.exists() {
            match (existing.parent(), existing.file_name()) {
                (Some(parent), Some(name)) => {
                    rest.push(name.to_os_string());
                    existing = parent;
                }
                _ => break,
            }
        }
        let base = if existing.as_os_str().is_empty() {
            Path::new(".")
        } else {
            existing
        };
        let mut out = base.canonicalize().unwrap_or_else(|_| base.to_path_buf());
        for name in rest.iter().rev() {
            out.push(name);
        }
        out
    }
    resolve(path).starts_with(resolve(dir))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn millimetres_are_refused_with_a_hint() {
        let cube = TriangleMesh::cuboid(Vector3::new(40.0, 40.0, 50.0));
        let e = UserMesh::new(cube, Path::new("mug_mm.obj")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("mug_mm.obj") && msg.contains("millimetres"),
            "{msg}"
        );
        let ok = UserMesh::new(
            TriangleMesh::cuboid(Vector3::new(0.04, 0.04, 0.05)),
            Path::new("a.obj"),
        )
        .unwrap();
        assert_eq!(ok.sign, SignRule::PseudoNormal);
        assert!(ok.warning.is_none());
        // Independent truth: 1 cm outside the face at x = 0.04 m.
        let d = ok.distance_m(&Point3::new(0.05, 0.0, 0.0));
        assert!((d - 0.01).abs() < 1e-9, "{d}");
    }

    #[test]
    fn an_open_mesh_gets_the_winding_number_and_a_warning() {
        let mut open = TriangleMesh::cuboid(Vector3::new(0.04, 0.04, 0.05));
        open.faces.pop();
        let m = UserMesh::new(open, Path::new("open.obj")).unwrap();
        assert_eq!(m.sign, SignRule::WindingNumber);
        let w = m.warning.unwrap();
        assert!(w.contains("open.obj") && w.contains("winding"), "{w}");
    }

    #[test]
    fn instance_samples_are_exact_and_local() {
        // A 8 × 8 × 10 cm box; grasp frame at the centre of the +x face, approach −x.
        let m = UserMesh::new(
            TriangleMesh::cuboid(Vector3::new(0.04, 0.04, 0.05)),
            Path::new("box.obj"),
        )
        .unwrap();
        let object_from_grasp = Isometry3::new(
            Vector3::new(0.04, 0.0, 0.0),
            Vector3::new(0.0, 0.0, std::f64::consts::PI),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let inst =
            PartInstance::from_mesh(&m, &object_from_grasp, &PoolConfig::smoke(), 0.5, &mut rng)
                .unwrap();
        let s = m.normalized_from_object.scaling();
        // Independent truth: in the grasp frame the face is the plane x = 0 and the box lies at
        // x > 0 (approach points into it), so sdf = −x near the face (within the face).
        for (p, d) in inst.sdf_points.iter().zip(&inst.sdf_values) {
            let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!(norm < 0.5 + 1e-6);
            let half_face_y = 0.04 * s as f32;
            if p[1].abs() < half_face_y - p[0].abs() && p[2].abs() < half_face_y - p[0].abs() {
                assert!((d + p[0]).abs() < 1e-4, "sdf {d} at {p:?}");
            }
        }
        for p in &inst.surface {
            let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!(norm < 0.5 + 1e-6);
        }
        assert!(!inst.surface.is_empty() && !inst.sdf_points.is_empty());
    }

    #[test]
    fn outputs_inside_the_mesh_folder_are_detected() {
        let dir = tempfile::tempdir().unwrap();
        assert!(is_inside(&dir.path().join("model"), dir.path()));
        assert!(is_inside(&dir.path().join("a/../model"), dir.path()));
        assert!(!is_inside(&dir.path().with_extension("out"), dir.path()));
    }
}
