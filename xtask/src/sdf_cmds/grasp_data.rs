//! `cargo xtask render` and `cargo xtask gen-data grasp-transfer`: partial views of meshes
//! with the virtual depth camera, and the procedural training and test sets of grasp transfer.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdf_data::{
    Category, DepthCamera, DepthNoise, Intrinsics, Params, PartKind, PointCloud, ProceduralObject,
    Scene, SdfDataset, SdfSamplingConfig, WatertightMesh, cuboid_training_set, generate, read_mesh,
    sample_sdf, table_box, write_cloud, write_dataset, write_mesh,
};
use serde::Serialize;

use super::{GenDataArgs, RenderArgs};
use crate::util::{git_commit, write_atomic};

/// Depth noise of the test views (issue 6: 1 mm).
const TEST_SIGMA_M: f64 = 0.001;
/// Points at or below `table top + this` are removed as table (5 σ of the test noise).
const TABLE_MARGIN_M: f64 = 0.005;

// ---------------------------------------------------------------------------------------------
// render

/// A parsed `--camera` spec.
struct CameraSpec {
    eye: Point3<f64>,
    target: Point3<f64>,
    up: Vector3<f64>,
    fov_deg: f64,
    width: u32,
    height: u32,
}

fn parse_vec3(key: &str, s: &str) -> anyhow::Result<[f64; 3]> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        bail!("camera `{key}` needs three comma-separated numbers, got `{s}`");
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .with_context(|| format!("camera `{key}`: `{p}` is not a finite number"))?;
    }
    Ok(out)
}

/// Parses `eye=X,Y,Z target=X,Y,Z [up=X,Y,Z] [fov=DEG] [size=WxH]`.
fn parse_camera(spec: &str) -> anyhow::Result<CameraSpec> {
    let mut eye = None;
    let mut target = None;
    let mut cam = CameraSpec {
        eye: Point3::origin(),
        target: Point3::origin(),
        up: Vector3::z(),
        fov_deg: 45.0,
        width: 640,
        height: 480,
    };
    for tok in spec.split_whitespace() {
        let (key, value) = tok
            .split_once('=')
            .with_context(|| format!("camera spec item `{tok}` is not `key=value`"))?;
        match key {
            "eye" => eye = Some(Point3::from(parse_vec3(key, value)?)),
            "target" => target = Some(Point3::from(parse_vec3(key, value)?)),
            "up" => cam.up = Vector3::from(parse_vec3(key, value)?),
            "fov" => {
                cam.fov_deg = value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| *v > 0.0 && *v < 180.0)
                    .with_context(|| {
                        format!("camera `fov` must be in (0, 180) degrees, got `{value}`")
                    })?
            }
            "size" => {
                let (w, h) = value.split_once('x').with_context(|| {
                    format!("camera `size` must be `WIDTHxHEIGHT`, got `{value}`")
                })?;
                let parse = |v: &str| {
                    v.parse::<u32>()
                        .ok()
                        .filter(|n| (1..=8192).contains(n))
                        .with_context(|| {
                            format!("camera `size`: `{v}` is not a pixel count in 1..=8192")
                        })
                };
                cam.width = parse(w)?;
                cam.height = parse(h)?;
            }
            other => {
                bail!("unknown camera spec key `{other}` (expected eye, target, up, fov, size)")
            }
        }
    }
    cam.eye = eye.context("camera spec needs `eye=X,Y,Z`")?;
    cam.target = target.context("camera spec needs `target=X,Y,Z`")?;
    Ok(cam)
}

pub fn render(args: RenderArgs) -> anyhow::Result<()> {
    let spec = parse_camera(&args.camera)?;
    let mut meshes = Vec::new();
    for path in &args.meshes {
        let mesh = read_mesh(path).with_context(|| format!("reading mesh `{}`", path.display()))?;
        let (lo, hi) = mesh.bounding_box().context("mesh without vertices")?;
        println!(
            "read `{}`: {} vertices, {} faces, bounding box [{:.4}, {:.4}, {:.4}] – [{:.4}, {:.4}, {:.4}]",
            path.display(),
            mesh.vertices.len(),
            mesh.faces.len(),
            lo.x,
            lo.y,
            lo.z,
            hi.x,
            hi.y,
            hi.z
        );
        meshes.push(mesh);
    }
    if let Some(h) = args.table_height {
        anyhow::ensure!(h.is_finite(), "--table-height must be finite");
        meshes.push(table_box(1.0, 1.0, 0.04, h));
    }
    let intrinsics = Intrinsics::from_fov_y(spec.fov_deg.to_radians(), spec.width, spec.height)?;
    let camera = DepthCamera::look_at(spec.eye, spec.target, spec.up, intrinsics)?;
    let noise = DepthNoise {
        sigma: args.noise,
        dropout: args.dropout,
    };
    let scene = Scene::new(&meshes)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let t0 = Instant::now();
    let mut view = scene.partial_view(&camera, &noise, &mut rng)?;
    let seen = view.points.len();
    if let Some(h) = args.table_height {
        let threshold = h + TABLE_MARGIN_M.max(5.0 * args.noise);
        view.remove_below(threshold);
        let removed = seen - view.points.len();
        println!(
            "table: top at z = {h} m (2 m × 2 m), removed {removed} points at z ≤ {threshold:.4} m"
        );
    }
    println!(
        "camera: eye ({}, {}, {}), target ({}, {}, {}), fov {}°, {}×{} px; noise σ = {} m, dropout {}, seed {}",
        spec.eye.x,
        spec.eye.y,
        spec.eye.z,
        spec.target.x,
        spec.target.y,
        spec.target.z,
        spec.fov_deg,
        spec.width,
        spec.height,
        args.noise,
        args.dropout,
        args.seed
    );
    for (i, path) in args.meshes.iter().enumerate() {
        let n = view.mesh_index.iter().filter(|&&m| m == i as u32).count();
        println!("  {} points on `{}`", n, path.display());
    }
    if view.points.is_empty() {
        bail!("the camera sees none of the meshes: nothing to write (check eye, target and fov)");
    }
    write_cloud(&args.out, &PointCloud::from_points(view.points.clone()))
        .with_context(|| format!("writing `{}`", args.out.display()))?;
    println!(
        "wrote {} points (world frame, m) to `{}` in {:.2} s",
        view.points.len(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// gen-data grasp-transfer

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
    table_points_removed: usize,
}

/// Metadata of one held-out test object on the table (world frame).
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
    table_top_z: f64,
    removed_at_or_below_z: f64,
    views: Vec<ViewJson>,
}

#[derive(Serialize)]
struct ManifestJson {
    format: &'static str,
    version: u32,
    seed: u64,
    quick: bool,
    git_commit: String,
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

fn write_json(path: &Path, value: &impl Serialize) -> anyhow::Result<()> {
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
) -> anyhow::Result<()> {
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
) -> anyhow::Result<String> {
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

/// Intrinsics of the test views: 640 × 480, 45° vertical field of view (a RealSense-like sensor).
fn test_intrinsics() -> anyhow::Result<Intrinsics> {
    Ok(Intrinsics::from_fov_y(45f64.to_radians(), 640, 480)?)
}

/// Places `obj` on the table (random yaw, offset up to 5 cm) and renders three views
/// 120° apart in azimuth, elevation 25–55°, 0.45–0.75 m from the object's centre.
fn write_test_object(
    dir: &Path,
    name: &str,
    obj: &ProceduralObject,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<(String, usize)> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let world_from_object = Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            0.0,
        ),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let (lo, hi) = obj.mesh.bounding_box().context("empty procedural mesh")?;
    let centre_object = Point3::from((lo.coords + hi.coords) / 2.0);
    let centre = world_from_object * centre_object;
    let table_top = 0.0;
    let world_mesh = obj.mesh.transformed(&world_from_object);
    let scene = Scene::new(&[world_mesh, table_box(0.6, 0.6, 0.03, table_top)])?;
    let intrinsics = test_intrinsics()?;
    let noise = DepthNoise {
        sigma: TEST_SIGMA_M,
        dropout: 0.0,
    };
    let threshold = table_top + TABLE_MARGIN_M;
    let az0 = rng.random_range(0.0..std::f64::consts::TAU);
    let mut views = Vec::new();
    let mut total = 0;
    for k in 0..3 {
        let az = az0 + k as f64 * std::f64::consts::TAU / 3.0;
        let el = rng.random_range(25f64.to_radians()..55f64.to_radians());
        let dist = rng.random_range(0.45..0.75);
        let eye = centre + Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin()) * dist;
        let camera = DepthCamera::look_at(eye, centre, Vector3::z(), intrinsics)?;
        let mut view = scene.partial_view(&camera, &noise, rng)?;
        let before = view.points.len();
        view.remove_below(threshold);
        let cloud_file = format!("view_{k}.pcd");
        if view.points.is_empty() {
            bail!("{name}: view {k} sees nothing of the object");
        }
        write_cloud(
            &dir.join(&cloud_file),
            &PointCloud::from_points(view.points.clone()),
        )?;
        total += view.points.len();
        views.push(ViewJson {
            cloud: cloud_file,
            world_from_camera: FrameJson::new(&camera.world_from_camera),
            intrinsics,
            noise,
            points: view.points.len(),
            table_points_removed: before - view.points.len(),
        });
    }
    write_mesh(&dir.join("mesh.obj"), &obj.mesh)?;
    let meta = TestObjectJson {
        name: name.to_string(),
        category: obj.category.name(),
        mesh: "mesh.obj".into(),
        units: "m",
        params: &obj.params,
        world_from_object: FrameJson::new(&world_from_object),
        parts_world: parts_json(&obj.parts, &world_from_object),
        parts_object: parts_json(&obj.parts, &Isometry3::identity()),
        table_top_z: table_top,
        removed_at_or_below_z: threshold,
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

pub fn gen_data(args: GenDataArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let out = &args.out;
    let (n_mugs, grid, n_test) = if args.quick {
        (16, (4, 2), 3)
    } else {
        (64, (8, 4), 10)
    };
    let sdf_config = args.sdf_samples.then(|| {
        if args.quick {
            SdfSamplingConfig::official().scaled_down(10)
        } else {
            SdfSamplingConfig::official()
        }
    });
    let mut train: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();
    let mut test: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();

    // Training mugs (handle and rim models).
    let mug_dir = out.join("train/mug");
    std::fs::create_dir_all(&mug_dir)
        .with_context(|| format!("creating `{}`", mug_dir.display()))?;
    let mut mug_files = Vec::new();
    for i in 0..n_mugs {
        let obj = generate(Category::Mug, &mut rng_for(args.seed, 1_000 + i as u64));
        let name = format!("mug_{i:03}");
        let sdf = sdf_config
            .as_ref()
            .map(|c| (c, args.seed ^ (1_000 + i as u64)));
        let json = write_train_object(&mug_dir, &name, &obj, sdf)?;
        mug_files.push(format!("train/mug/{json}"));
    }
    println!(
        "wrote {n_mugs} training mugs (mesh .obj + part frames .json) to `{}`",
        mug_dir.display()
    );
    train.insert("handle", mug_files.clone());
    train.insert("rim", mug_files);

    // Training primitives (cuboid model): the official grid, PRIMITIVE_UNIT_M metres per unit.
    let prim_dir = out.join("train/cuboid");
    std::fs::create_dir_all(&prim_dir)
        .with_context(|| format!("creating `{}`", prim_dir.display()))?;
    let prims = cuboid_training_set(grid.0, grid.1, sdf_data::PRIMITIVE_UNIT_M);
    let mut prim_files = Vec::new();
    for (i, obj) in prims.iter().enumerate() {
        let name = format!("{}_{i:03}", obj.category.name());
        let sdf = sdf_config
            .as_ref()
            .map(|c| (c, args.seed ^ (2_000 + i as u64)));
        let json = write_train_object(&prim_dir, &name, obj, sdf)?;
        prim_files.push(format!("train/cuboid/{json}"));
    }
    println!(
        "wrote {} training primitives ({} radii × {} heights × box/cylinder, {} m per official unit) to `{}`",
        prims.len(),
        grid.0,
        grid.1,
        sdf_data::PRIMITIVE_UNIT_M,
        prim_dir.display()
    );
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
                let obj = generate(c, &mut rng_for(args.seed, stream));
                let name = format!("{}_{k:03}", c.name());
                let dir = out.join("test").join(&name);
                let mut view_rng = rng_for(args.seed, stream + 50_000);
                let (json, pts) = write_test_object(&dir, &name, &obj, &mut view_rng)?;
                cat_files.push(format!("test/{json}"));
                n_objects += 1;
                n_points += pts;
            }
            done.insert(c, cat_files.clone());
            files.extend(cat_files);
        }
        test.insert(model, files);
    }
    println!(
        "wrote {n_objects} held-out test objects × 3 views (σ = {TEST_SIGMA_M} m, table removed at z ≤ {TABLE_MARGIN_M} m), {n_points} points in all, to `{}`",
        out.join("test").display()
    );

    if let Some(dir) = &args.previews {
        write_previews(dir, args.seed)?;
    }

    let manifest = ManifestJson {
        format: "grasp-transfer-procedural",
        version: 1,
        seed: args.seed,
        quick: args.quick,
        git_commit: git_commit(),
        units: "m",
        conventions: CONVENTIONS,
        train,
        test,
        sdf_sampling: sdf_config.map(|c| c.name),
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_json(&out.join("manifest.json"), &manifest)?;
    println!(
        "wrote `{}` ({:.1} s)",
        out.join("manifest.json").display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Preview pictures.

/// One shaded picture per category (`<category>.png`, 320 × 240): the object on a table seen
/// from the front left, its part frames drawn as axes (x red, y green, z blue).
fn write_previews(dir: &Path, seed: u64) -> anyhow::Result<()> {
    let (w, h) = (320u32, 240u32);
    for c in Category::ALL {
        let obj = generate(c, &mut rng_for(seed, 900_000 + category_index(c)));
        let (lo, hi) = obj.mesh.bounding_box().context("empty procedural mesh")?;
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
        println!("wrote preview `{}`", path.display());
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

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> anyhow::Result<()> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
    }
    write_atomic(path, &buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_spec_parses_and_rejects_bad_input() {
        let c = parse_camera("eye=0.5,0,0.4 target=0,0,0.05 fov=60 size=320x200 up=0,1,0").unwrap();
        assert_eq!((c.eye.x, c.target.z, c.up.y), (0.5, 0.05, 1.0));
        assert_eq!((c.fov_deg, c.width, c.height), (60.0, 320, 200));
        let d = parse_camera("target=1,2,3 eye=0,0,1").unwrap();
        assert_eq!(
            (d.fov_deg, d.width, d.height, d.up.z),
            (45.0, 640, 480, 1.0)
        );
        for bad in [
            "target=0,0,0",
            "eye=0,0,1",
            "eye=0,0 target=0,0,0",
            "eye=0,0,x target=0,0,0",
            "eye=0,0,1 target=0,0,0 fov=0",
            "eye=0,0,1 target=0,0,0 size=640",
            "eye=0,0,1 target=0,0,0 size=0x10",
            "eye=0,0,1 target=0,0,0 zoom=2",
            "eye=0,0,nan target=0,0,0",
        ] {
            assert!(parse_camera(bad).is_err(), "accepted `{bad}`");
        }
    }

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
