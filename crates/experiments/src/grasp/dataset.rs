//! The procedural training and test sets of grasp transfer (`cargo xtask gen-data
//! grasp-transfer`): training objects as meshes with part frames (and optionally SDF samples),
//! held-out test objects observed by the one [`ViewProtocol`] of the evaluation, a manifest.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

use crate::error::Context;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{
    Category, DepthCamera, DepthNoise, Intrinsics, Params, PartKind, PointCloud, ProceduralObject,
    Scene, SdfDataset, SdfSamplingConfig, WatertightMesh, cuboid_training_set, generate,
    sample_sdf, table_box, write_cloud, write_dataset, write_mesh,
};
use serde::Serialize;

use super::{ViewProtocol, render_views};
use crate::{Progress, Size};

/// What to generate.
#[derive(Clone, Debug, Serialize)]
pub struct DatasetConfig {
    /// 16 training mugs, 16 primitives, 3 test objects per category and the quick view protocol
    /// (96 px); otherwise 64, 64, 10 and the full protocol (160 px).
    pub quick: bool,
    /// Seed of every random choice.
    pub seed: u64,
    /// Also write SDF samples (safetensors) of each training object: the official mixture
    /// (divided by 10 when `quick`).
    pub sdf_samples: bool,
}

impl DatasetConfig {
    /// The view protocol of the test objects.
    pub fn view_protocol(&self) -> ViewProtocol {
        ViewProtocol::for_size(if self.quick { Size::Quick } else { Size::Full })
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    Ok(nf_io::write_atomic(path, bytes)?)
}

/// A pose in the metadata files: translation, quaternion `[x, y, z, w]` and the row-major 4×4 matrix.
#[derive(Serialize)]
struct FrameJson {
    translation: [f64; 3],
    rotation_xyzw: [f64; 4],
    matrix: [[f64; 4]; 4],
}

impl FrameJson {
    fn new(iso: &Isometry3<f64>) -> Self {
        let m = iso.to_homogeneous();
        let q = iso.rotation.coords;
        FrameJson {
            translation: iso.translation.vector.into(),
            rotation_xyzw: [q.x, q.y, q.z, q.w],
            matrix: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])),
        }
    }
}

fn parts_json(
    parts: &[(PartKind, Isometry3<f64>)],
    pre: &Isometry3<f64>,
) -> BTreeMap<String, FrameJson> {
    parts
        .iter()
        .map(|(k, f)| (k.name().to_string(), FrameJson::new(&(pre * f))))
        .collect()
}

/// Metadata of one training object (object frame).
#[derive(Serialize)]
struct TrainObjectJson<'a> {
    name: String,
    category: &'static str,
    mesh: String,
    units: &'static str,
    params: &'a Params,
    /// `object_from_part` per part.
    parts: BTreeMap<String, FrameJson>,
    /// Faces of each closed solid, in mesh order (body first): the union's signed distance is
    /// the minimum over these solids (`sdf_data::UnionSdf`).
    solid_faces: Vec<usize>,
    sdf_samples: Option<String>,
}

/// One rendered view of a test object.
#[derive(Serialize)]
struct ViewJson {
    cloud: String,
    world_from_camera: FrameJson,
    intrinsics: Intrinsics,
    noise: DepthNoise,
    points: usize,
    /// Points at or below the protocol's height that were removed.
    points_removed: usize,
}

/// Metadata of one held-out test object (world frame).
#[derive(Serialize)]
struct TestObjectJson<'a> {
    name: String,
    category: &'static str,
    /// The mesh in its object frame.
    mesh: String,
    units: &'static str,
    params: &'a Params,
    world_from_object: FrameJson,
    /// Ground truth `world_from_part` per part.
    parts_world: BTreeMap<String, FrameJson>,
    /// `object_from_part` per part.
    parts_object: BTreeMap<String, FrameJson>,
    /// How the object was placed and observed.
    view_protocol: &'a ViewProtocol,
    views: Vec<ViewJson>,
}

#[derive(Serialize)]
struct ManifestJson {
    format: &'static str,
    version: u32,
    seed: u64,
    quick: bool,
    git_commit: String,
    /// The protocol of every test object's views.
    view_protocol: ViewProtocol,
    units: &'static str,
    conventions: &'static str,
    /// Training objects (metadata JSON paths, relative to the folder) per part model.
    train: BTreeMap<&'static str, Vec<String>>,
    /// Held-out test objects per part model.
    test: BTreeMap<&'static str, Vec<String>>,
    sdf_sampling: Option<String>,
    seconds: f64,
}

const CONVENTIONS: &str = "object frame: origin at the centre of the base on the table plane, +z up, handle in the xz plane on +x; part frames: gripper approaches along +x, fingers close along z (method spec §5); see sdf-data's procedural module docs";

/// One RNG per (seed, stream): objects do not depend on each other's draws.
fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn category_index(c: Category) -> u64 {
    Category::ALL.iter().position(|&x| x == c).unwrap_or(0) as u64
}

fn write_json(path: &Path, value: &impl Serialize) -> crate::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    write_atomic(path, text.as_bytes())
}

/// SDF samples of a procedural object through `sdf-data`'s sampler and dataset writer, with the
/// signed distances replaced by the union's ([`sdf_data::UnionSdf`]; the sampler's own sign on the
/// concatenated mesh is wrong where the solids overlap) and the surface samples that lie on
/// faces buried inside another solid dropped (the surface pool is then a little smaller than
/// the preset's count).
fn write_sdf_samples(
    obj: &ProceduralObject,
    config: &SdfSamplingConfig,
    seed: u64,
    mesh_name: &str,
    path: &Path,
) -> crate::Result<()> {
    let watertight = WatertightMesh::new(obj.mesh.clone())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut samples = sample_sdf(&watertight, config, &mut rng)?;
    let object_from_normalized = samples.normalized_from_object.inverse();
    let scale = samples.normalized_from_object.scaling();
    let in_object: Vec<Point3<f64>> = samples
        .points
        .iter()
        .map(|p| object_from_normalized * p)
        .collect();
    let union = obj.sdf()?;
    // Surface samples on faces buried inside another solid are not on the union's surface.
    let surface_object: Vec<Point3<f64>> = samples
        .surface
        .points
        .iter()
        .map(|p| object_from_normalized * p)
        .collect();
    let keep: Vec<bool> = union
        .signed_distances(&surface_object)
        .iter()
        .map(|&d| d > -1e-9)
        .collect();
    let mut k = keep.iter();
    samples
        .surface
        .points
        .retain(|_| *k.next().unwrap_or(&false));
    let mut k = keep.iter();
    samples
        .surface
        .normals
        .retain(|_| *k.next().unwrap_or(&false));
    samples.sdf = union
        .signed_distances(&in_object)
        .into_iter()
        .map(|d| d * scale)
        .collect();
    let dataset = SdfDataset::new(samples, mesh_name, config.clone(), seed);
    write_dataset(path, &dataset)?;
    Ok(())
}

fn write_train_object(
    dir: &Path,
    name: &str,
    obj: &ProceduralObject,
    sdf: Option<(&SdfSamplingConfig, u64)>,
) -> crate::Result<String> {
    let mesh_file = format!("{name}.obj");
    write_mesh(&dir.join(&mesh_file), &obj.mesh)?;
    let sdf_file = match sdf {
        Some((config, seed)) => {
            let f = format!("{name}.sdf.safetensors");
            write_sdf_samples(obj, config, seed, &mesh_file, &dir.join(&f))?;
            Some(f)
        }
        None => None,
    };
    let meta = TrainObjectJson {
        name: name.to_string(),
        category: obj.category.name(),
        mesh: mesh_file,
        units: "m",
        params: &obj.params,
        parts: parts_json(&obj.parts, &Isometry3::identity()),
        solid_faces: obj.solids.iter().map(|s| s.faces.len()).collect(),
        sdf_samples: sdf_file,
    };
    let json = format!("{name}.json");
    write_json(&dir.join(&json), &meta)?;
    Ok(json)
}

/// Observes `obj` by `protocol` (random draws from `rng`, as [`render_views`]) and writes its views, mesh and
/// `object.json` into `dir`; returns the JSON's path relative to `dir`'s parent and the number
/// of points.
pub fn write_test_object(
    dir: &Path,
    name: &str,
    obj: &ProceduralObject,
    protocol: &ViewProtocol,
    rng: &mut ChaCha8Rng,
) -> crate::Result<(String, usize)> {
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io("creating", dir, e))?;
    let placed = render_views(obj, protocol, rng).with_context(|| format!("rendering {name}"))?;
    let mut views = Vec::new();
    let mut total = 0;
    for (k, view) in placed.views.iter().enumerate() {
        let cloud_file = format!("view_{k}.pcd");
        if view.points.is_empty() {
            return Err(crate::Error::EmptyView {
                name: name.to_string(),
                view: k,
                dir: dir.to_path_buf(),
            });
        }
        write_cloud(
            &dir.join(&cloud_file),
            &PointCloud::from_points(view.points.clone()),
        )?;
        total += view.points.len();
        views.push(ViewJson {
            cloud: cloud_file,
            world_from_camera: FrameJson::new(&view.camera.world_from_camera),
            intrinsics: view.camera.intrinsics,
            noise: protocol.noise(),
            points: view.points.len(),
            points_removed: view.removed,
        });
    }
    write_mesh(&dir.join("mesh.obj"), &obj.mesh)?;
    let world_from_object = placed.world_from_object;
    let meta = TestObjectJson {
        name: name.to_string(),
        category: obj.category.name(),
        mesh: "mesh.obj".into(),
        units: "m",
        params: &obj.params,
        world_from_object: FrameJson::new(&world_from_object),
        parts_world: parts_json(&obj.parts, &world_from_object),
        parts_object: parts_json(&obj.parts, &Isometry3::identity()),
        view_protocol: protocol,
        views,
    };
    write_json(&dir.join("object.json"), &meta)?;
    Ok((
        format!(
            "{}/object.json",
            dir.file_name().unwrap_or_default().to_string_lossy()
        ),
        total,
    ))
}

/// Writes the dataset into `out` (`train/`, `test/`, `manifest.json`; with `previews`, one
/// shaded picture per category into that folder), recording `commit` in the manifest.
pub fn generate_dataset(
    out: &Path,
    config: &DatasetConfig,
    previews: Option<&Path>,
    commit: &str,
    progress: Progress,
) -> crate::Result<()> {
    let t0 = Instant::now();
    let protocol = config.view_protocol();
    let (n_mugs, grid, n_test) = if config.quick {
        (16, (4, 2), 3)
    } else {
        (64, (8, 4), 10)
    };
    let sdf_config = config.sdf_samples.then(|| {
        if config.quick {
            SdfSamplingConfig::official().scaled_down(10)
        } else {
            SdfSamplingConfig::official()
        }
    });
    let mut train: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();
    let mut test: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();

    // Training mugs (handle and rim models).
    let mug_dir = out.join("train/mug");
    std::fs::create_dir_all(&mug_dir).map_err(|e| crate::Error::io("creating", &mug_dir, e))?;
    let mut mug_files = Vec::new();
    for i in 0..n_mugs {
        let obj = generate(Category::Mug, &mut rng_for(config.seed, 1_000 + i as u64));
        let name = format!("mug_{i:03}");
        let sdf = sdf_config
            .as_ref()
            .map(|c| (c, config.seed ^ (1_000 + i as u64)));
        let json = write_train_object(&mug_dir, &name, &obj, sdf)?;
        mug_files.push(format!("train/mug/{json}"));
    }
    progress(&format!(
        "wrote {n_mugs} training mugs (mesh .obj + part frames .json) to `{}`",
        mug_dir.display()
    ));
    train.insert("handle", mug_files.clone());
    train.insert("rim", mug_files);

    // Training primitives (cuboid model): the official grid, PRIMITIVE_UNIT_M metres per unit.
    let prim_dir = out.join("train/cuboid");
    std::fs::create_dir_all(&prim_dir).map_err(|e| crate::Error::io("creating", &prim_dir, e))?;
    let prims = cuboid_training_set(grid.0, grid.1, sdf_data::PRIMITIVE_UNIT_M);
    let mut prim_files = Vec::new();
    for (i, obj) in prims.iter().enumerate() {
        let name = format!("{}_{i:03}", obj.category.name());
        let sdf = sdf_config
            .as_ref()
            .map(|c| (c, config.seed ^ (2_000 + i as u64)));
        let json = write_train_object(&prim_dir, &name, obj, sdf)?;
        prim_files.push(format!("train/cuboid/{json}"));
    }
    progress(&format!(
        "wrote {} training primitives ({} radii × {} heights × box/cylinder, {} m per official unit) to `{}`",
        prims.len(),
        grid.0,
        grid.1,
        sdf_data::PRIMITIVE_UNIT_M,
        prim_dir.display()
    ));
    train.insert("cuboid", prim_files);

    // Held-out test objects with partial views.
    let test_sets: [(&'static str, &[Category]); 3] = [
        (
            "handle",
            &[
                Category::Mug,
                Category::Kettle,
                Category::Pan,
                Category::Basket,
            ],
        ),
        (
            "rim",
            &[Category::Mug, Category::Bowl, Category::Cup, Category::Pot],
        ),
        ("cuboid", &[Category::Box, Category::Can, Category::Bottle]),
    ];
    let mut done: HashMap<Category, Vec<String>> = HashMap::new();
    let mut n_objects = 0;
    let mut n_points = 0;
    for (model, cats) in test_sets {
        let mut files = Vec::new();
        for &c in cats {
            if let Some(f) = done.get(&c) {
                files.extend(f.iter().cloned());
                continue;
            }
            let mut cat_files = Vec::new();
            for k in 0..n_test {
                let stream = 100_000 * (1 + category_index(c)) + k as u64;
                let obj = generate(c, &mut rng_for(config.seed, stream));
                let name = format!("{}_{k:03}", c.name());
                let dir = out.join("test").join(&name);
                let mut view_rng = rng_for(config.seed, stream + 50_000);
                let (json, pts) = write_test_object(&dir, &name, &obj, &protocol, &mut view_rng)?;
                cat_files.push(format!("test/{json}"));
                n_objects += 1;
                n_points += pts;
            }
            done.insert(c, cat_files.clone());
            files.extend(cat_files);
        }
        test.insert(model, files);
    }
    progress(&format!(
        "wrote {n_objects} held-out test objects × {} views ({} px, σ = {} m, points at z ≤ {} m removed), {n_points} points in all, to `{}`",
        protocol.views,
        protocol.resolution,
        protocol.noise_sigma_m,
        protocol.remove_below_m,
        out.join("test").display()
    ));

    if let Some(dir) = previews {
        write_previews(dir, config.seed, progress)?;
    }

    let manifest = ManifestJson {
        format: "grasp-transfer-procedural",
        version: 1,
        seed: config.seed,
        quick: config.quick,
        git_commit: commit.to_string(),
        view_protocol: protocol,
        units: "m",
        conventions: CONVENTIONS,
        train,
        test,
        sdf_sampling: sdf_config.map(|c| c.name),
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_json(&out.join("manifest.json"), &manifest)?;
    progress(&format!(
        "wrote `{}` ({:.1} s)",
        out.join("manifest.json").display(),
        t0.elapsed().as_secs_f64()
    ));
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Preview pictures.

/// One shaded picture per category (`<category>.png`, 320 × 240): the object on a table seen
/// from the front left, its part frames drawn as axes (x red, y green, z blue).
fn write_previews(dir: &Path, seed: u64, progress: Progress) -> crate::Result<()> {
    let (w, h) = (320u32, 240u32);
    for c in Category::ALL {
        let obj = generate(c, &mut rng_for(seed, 900_000 + category_index(c)));
        let (lo, hi) = obj
            .mesh
            .bounding_box()
            .ok_or(crate::Error::EmptyMesh { category: c.name() })?;
        let centre = Point3::from((lo.coords + hi.coords) / 2.0);
        let radius = (hi - lo).norm() / 2.0;
        let fov = 35f64.to_radians();
        let dist = 1.25 * radius / (fov / 2.0).tan();
        let (az, el) = (-55f64.to_radians(), 28f64.to_radians());
        let eye = centre + Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * dist;
        let camera = DepthCamera::look_at(
            eye,
            centre,
            Vector3::z(),
            Intrinsics::from_fov_y(fov, w, h)?,
        )?;
        let table = table_box(4.0 * radius, 4.0 * radius, 0.01, 0.0);
        let scene = Scene::new(&[obj.mesh.clone(), table])?;
        let light = Vector3::new(0.4, 0.6, -1.0);
        let mut rgb = scene.shade(&camera, &light, &[[230, 150, 70], [200, 200, 205]])?;
        let camera_from_world = camera.world_from_camera.inverse();
        for (_, object_from_part) in &obj.parts {
            let o = Point3::from(object_from_part.translation.vector);
            let axes = object_from_part.rotation.to_rotation_matrix();
            for (k, color) in [[220u8, 30, 30], [30, 170, 30], [40, 70, 230]]
                .iter()
                .enumerate()
            {
                let tip = o + axes.matrix().column(k).into_owned() * (0.35 * radius);
                let pa = camera.intrinsics.project(&(camera_from_world * o));
                let pb = camera.intrinsics.project(&(camera_from_world * tip));
                if let (Some(a), Some(b)) = (pa, pb) {
                    draw_line(&mut rgb, w, h, a, b, *color);
                }
            }
        }
        let path = dir.join(format!("{}.png", c.name()));
        write_png(&path, w, h, &rgb)?;
        progress(&format!("wrote preview `{}`", path.display()));
    }
    Ok(())
}

/// A 2-pixel-wide line from `a` to `b` (image coordinates) into an RGB8 buffer.
fn draw_line(rgb: &mut [u8], w: u32, h: u32, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let steps = (len * 2.0).ceil().max(1.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            let (px, py) = ((x - 0.5 + dx).floor(), (y - 0.5 + dy).floor());
            if px >= 0.0 && py >= 0.0 && (px as u32) < w && (py as u32) < h {
                let i = 3 * (py as usize * w as usize + px as usize);
                rgb[i..i + 3].copy_from_slice(&color);
            }
        }
    }
}

/// Writes an RGB8 buffer as a PNG (`crate::figure::RgbImage`, the `png` crate).
fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> crate::Result<()> {
    let image = crate::figure::RgbImage::new(w as usize, h as usize, rgb.to_vec())?;
    write_atomic(path, &image.to_png()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn frame_json_matrix_matches_the_pose() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1),
        );
        let f = FrameJson::new(&iso);
        let p = Point3::new(0.7, 0.2, -0.4);
        let q = iso * p;
        for r in 0..3 {
            let v =
                f.matrix[r][0] * p.x + f.matrix[r][1] * p.y + f.matrix[r][2] * p.z + f.matrix[r][3];
            assert!((v - q[r]).abs() < 1e-12);
        }
        let [x, y, z, w] = f.rotation_xyzw;
        let back = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        assert!(back.angle_to(&iso.rotation) < 1e-12);
        assert_eq!(f.translation, [0.1, -0.2, 0.3]);
    }
}
