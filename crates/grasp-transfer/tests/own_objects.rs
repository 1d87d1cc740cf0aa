//! The user's path into method A: meshes written to disk as OBJ files (a CAD-style construction
//! of its own, not `sdf-data`'s procedural mugs) and one demonstrated grasp in the grasp-file
//! format, trained through the library entry point [`grasp_transfer::train_from_folder`], then
//! transferred onto a rendered partial view of a mug that was not in the folder; and every kind
//! of bad input refused with an error naming the file and the field, the folder untouched.

#[path = "support/cad_mug.rs"]
mod cad_mug;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cad_mug::CadMug;
use grasp_transfer::frames::{grasp_rotation_error, perturb, translation_error};
use grasp_transfer::parts::PoolConfig;
use grasp_transfer::user_data::{MAX_GRASP_SURFACE_DISTANCE_M, UserDataError};
use grasp_transfer::{Error, TrainConfig, TransferConfig, UserTraining, train_from_folder};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use robot_io::{Grasp, GraspFile};
use sdf_data::{DepthCamera, DepthNoise, Intrinsics, Scene, TriangleMesh};

/// Every file of `dir` (recursively) with its bytes: the folder's state, compared before/after.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// Writes mugs of `seeds` as `mug_<seed>.obj` into `dir`.
fn write_mugs(dir: &Path, seeds: &[u64]) {
    std::fs::create_dir_all(dir).unwrap();
    for &s in seeds {
        let name = format!("mug_{s:02}.obj");
        std::fs::write(dir.join(&name), CadMug::sample(s).obj(&name)).unwrap();
    }
}

/// The demonstration: the handle frame of mug `seed`, on its file, as a grasp file.
fn write_demo(path: &Path, seed: u64) {
    let mut g = Grasp::from_pose(&CadMug::sample(seed).handle_frame(), 0.02);
    g.mesh = Some(format!("mug_{seed:02}.obj"));
    robot_io::write_grasp_file(path, &GraspFile::new("object", vec![g])).unwrap();
}

fn smoke_training() -> UserTraining {
    let mut train = TrainConfig::smoke();
    train.epochs = 150;
    UserTraining {
        train,
        pools: PoolConfig::smoke(),
        part_radius_m: None,
        restart: false,
        name: "mug-handle".into(),
        align: None,
    }
}

/// Three depth views 120° apart of the mesh placed at `world_from_object` (0.45 m out, 0.35 m
/// up, 96 pixels, 1 mm noise), merged; points at z ≤ 2 mm removed.
fn three_views(
    mesh: &TriangleMesh,
    world_from_object: &Isometry3<f64>,
    seed: u64,
) -> Vec<Point3<f64>> {
    let scene = Scene::new(&[mesh.transformed(world_from_object)]).unwrap();
    let intr = Intrinsics::from_fov_y(50f64.to_radians(), 96, 96).unwrap();
    let centre = world_from_object * Point3::new(0.0, 0.0, 0.05);
    let noise = DepthNoise {
        sigma: 0.001,
        dropout: 0.0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cloud = Vec::new();
    for k in 0..3 {
        let az = 0.4 + k as f64 * 2.0 * std::f64::consts::PI / 3.0;
        let eye = centre + Vector3::new(0.45 * az.cos(), 0.45 * az.sin(), 0.35);
        let cam = DepthCamera::look_at(eye, centre, Vector3::z(), intr).unwrap();
        let view = scene.partial_view(&cam, &noise, &mut rng).unwrap();
        cloud.extend(view.points.into_iter().filter(|p| p.z > 0.002));
    }
    cloud
}

#[test]
fn trains_from_obj_files_and_transfers_to_an_unseen_mug() {
    let tmp = tempfile::tempdir().unwrap();
    let meshes = tmp.path().join("meshes");
    write_mugs(&meshes, &[0, 1, 2, 3]);
    let demo = tmp.path().join("demo.json");
    write_demo(&demo, 1);
    let before = snapshot(&meshes);
    let out = tmp.path().join("model");
    let mut epochs = 0;
    let report = train_from_folder(
        &meshes,
        &demo,
        &out,
        &smoke_training(),
        &candle_core::Device::Cpu,
        &mut |_, s| {
            epochs += 1;
            s.loss.is_finite()
        },
    )
    .unwrap();
    assert_eq!(snapshot(&meshes), before, "the mesh folder changed");
    // The demonstration's mesh is instance 0; every instance was trained.
    assert_eq!(report.folder.meshes[0].file_name(), "mug_01.obj");
    assert_eq!(report.config.instances, 4);
    assert_eq!(epochs, report.config.epochs);
    // The meshes are two overlapping closed shells: signs from the winding number, no warning.
    assert!(
        report.folder.warnings().is_empty(),
        "{:?}",
        report.folder.warnings()
    );
    // The checkpoint loads and resumes as finished.
    let again = train_from_folder(
        &meshes,
        &demo,
        &out,
        &smoke_training(),
        &candle_core::Device::Cpu,
        &mut |_, _| panic!("a finished model trains no more"),
    )
    .unwrap();
    assert_eq!(again.start, grasp_transfer::Start::Finished);
    let model = grasp_transfer::load_model(&out, &candle_core::Device::Cpu).unwrap();

    // An unseen mug (seed 7), turned and moved on the table, three partial views.
    let unseen = CadMug::sample(7);
    let obj = tmp.path().join("unseen.obj");
    std::fs::write(&obj, unseen.obj("unseen")).unwrap();
    let mesh = sdf_data::read_mesh(&obj).unwrap();
    let world_from_object =
        Isometry3::new(Vector3::new(0.03, -0.02, 0.0), Vector3::new(0.0, 0.0, 0.9));
    let cloud = three_views(&mesh, &world_from_object, 5);
    let truth = world_from_object * unseen.handle_frame();
    // A candidate 10 mm / 10° off the truth (the evaluation's protocol).
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let candidate = perturb(&truth, &mut rng, 10.0, 0.01);
    let mut cfg = TransferConfig::smoke();
    cfg.restarts = 12;
    cfg.steps = 40;
    cfg.filter_collisions = false;
    let r = grasp_transfer::transfer(&model, &cloud, &[candidate], &cfg).unwrap();
    let g = r.grasps[0].world_from_gripper;
    let (te, re) = (
        translation_error(&g, &truth),
        grasp_rotation_error(&g, &truth),
    );
    eprintln!(
        "unseen CAD mug, {} points: {:.1} mm, {:.1}° (candidate {:.1} mm, {:.1}°)",
        cloud.len(),
        te * 1e3,
        re.to_degrees(),
        translation_error(&candidate, &truth) * 1e3,
        grasp_rotation_error(&candidate, &truth).to_degrees()
    );
    // The bound: the evaluation's success criterion (10 mm, 15°).
    assert!(
        te < 0.010 && re < 15f64.to_radians(),
        "{:.1} mm, {:.1}°",
        te * 1e3,
        re.to_degrees()
    );
}

/// The error of training from `meshes` with the demonstration `demo`, the folder unchanged.
fn refused(meshes: &Path, demo: &Path) -> UserDataError {
    let before = snapshot(meshes);
    let out = meshes.parent().unwrap().join("never");
    let e = train_from_folder(
        meshes,
        demo,
        &out,
        &smoke_training(),
        &candle_core::Device::Cpu,
        &mut |_, _| panic!("bad input trains nothing"),
    )
    .err()
    .expect("bad input must be refused");
    assert_eq!(snapshot(meshes), before, "the mesh folder changed");
    assert!(!out.exists(), "an output was written for bad input");
    match e {
        Error::UserData(e) => *e,
        e => panic!("not a user-data error: {e}"),
    }
}

#[test]
fn bad_input_is_refused_naming_the_file_and_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let meshes = tmp.path().join("meshes");
    let demo = tmp.path().join("demo.json");

    // No meshes.
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::write(meshes.join("notes.txt"), "not a mesh").unwrap();
    write_demo(&demo, 0);
    let e = refused(&meshes, &demo);
    assert!(matches!(e, UserDataError::NoMeshes { .. }), "{e}");
    assert!(e.to_string().contains("meshes"), "{e}");

    // One mesh.
    write_mugs(&meshes, &[0]);
    let e = refused(&meshes, &demo);
    assert!(
        matches!(&e, UserDataError::OneMesh { file, .. } if file == "mug_00.obj"),
        "{e}"
    );

    // A mesh in millimetres.
    write_mugs(&meshes, &[1]);
    let mm = TriangleMesh::cuboid(Vector3::new(40.0, 40.0, 50.0));
    sdf_data::write_mesh(&meshes.join("mug_mm.obj"), &mm).unwrap();
    let e = refused(&meshes, &demo);
    assert!(
        matches!(&e, UserDataError::ImplausibleMeshExtent { file, .. } if file.ends_with("mug_mm.obj")),
        "{e}"
    );
    assert!(e.to_string().contains("millimetres"), "{e}");
    std::fs::remove_file(meshes.join("mug_mm.obj")).unwrap();

    // The demonstration names a mesh that is not in the folder.
    write_demo(&demo, 5);
    let e = refused(&meshes, &demo);
    assert!(
        matches!(&e, UserDataError::DemoMeshMissing { mesh, .. } if mesh == "mug_05.obj"),
        "{e}"
    );
    assert!(
        e.to_string().contains("demo.json") && e.to_string().contains("`mesh`"),
        "{e}"
    );

    // A grasp far from every surface: 30 cm above mug 0. Independent truth of the distance:
    // the top of the mug is at its height, so the frame is 0.3 − height... from the rim; the
    // nearest surface point is at least 0.3 − height away and at most 0.3 m.
    let m0 = CadMug::sample(0);
    let far = Isometry3::new(Vector3::new(0.0, 0.0, m0.height + 0.3), Vector3::zeros());
    let mut g = Grasp::from_pose(&far, 0.02);
    g.mesh = Some("mug_00.obj".into());
    robot_io::write_grasp_file(&demo, &GraspFile::new("object", vec![g])).unwrap();
    let e = refused(&meshes, &demo);
    match &e {
        UserDataError::GraspFarFromSurface {
            distance_m, max_m, ..
        } => {
            assert!(
                (0.3 - 1e-3..=0.3 + m0.r_top).contains(distance_m),
                "{distance_m}"
            );
            assert_eq!(*max_m, MAX_GRASP_SURFACE_DISTANCE_M);
        }
        e => panic!("{e}"),
    }
    assert!(
        e.to_string().contains("`position`") && e.to_string().contains("demo.json"),
        "{e}"
    );

    // A non-unit quaternion.
    std::fs::write(
        &demo,
        r#"{"frame": "object", "grasps": [{"mesh": "mug_00.obj", "position": [0.07, 0, 0.05], "orientation_xyzw": [0, 0, 0, 2], "width": 0.02}]}"#,
    )
    .unwrap();
    let e = refused(&meshes, &demo);
    assert!(matches!(e, UserDataError::GraspFile(_)), "{e}");
    assert!(
        e.to_string().contains("orientation_xyzw") && e.to_string().contains("demo.json"),
        "{e}"
    );

    // A grasp file of the wrong schema (a bare 4×4 as the old `transfer` wrote).
    std::fs::write(&demo, "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]").unwrap();
    let e = refused(&meshes, &demo);
    assert!(matches!(e, UserDataError::GraspFile(_)), "{e}");
    assert!(
        e.to_string().contains("demo.json") && e.to_string().contains("grasp file"),
        "{e}"
    );

    // No `mesh` field.
    let mut g = Grasp::from_pose(&m0.handle_frame(), 0.02);
    g.mesh = None;
    robot_io::write_grasp_file(&demo, &GraspFile::new("object", vec![g])).unwrap();
    let e = refused(&meshes, &demo);
    assert!(matches!(e, UserDataError::NoMeshField { .. }), "{e}");

    // An output folder inside the mesh folder is refused before anything is read.
    write_demo(&demo, 0);
    let before = snapshot(&meshes);
    let e = train_from_folder(
        &meshes,
        &demo,
        &meshes.join("model"),
        &smoke_training(),
        &candle_core::Device::Cpu,
        &mut |_, _| panic!("refused"),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("inside the mesh folder"), "{e}");
    assert_eq!(snapshot(&meshes), before);
}

/// The smallest approach-axis angle (degrees) among the automatic search's base frames within
/// 15 mm of `truth`, and the distance (mm) of the nearest one.
fn search_coverage(
    cloud: &[Point3<f64>],
    truth: &Isometry3<f64>,
    cfg: &TransferConfig,
) -> (f64, f64) {
    let frames = grasp_transfer::search_frames(cloud, cfg).unwrap();
    let nearest = frames
        .iter()
        .map(|f| translation_error(f, truth))
        .fold(f64::INFINITY, f64::min);
    let axis = frames
        .iter()
        .filter(|f| translation_error(f, truth) < 0.015)
        .map(|f| (f.rotation * Vector3::x()).angle(&(truth.rotation * Vector3::x())))
        .fold(f64::INFINITY, f64::min);
    (axis.to_degrees(), nearest * 1e3)
}

#[test]
fn the_automatic_search_starts_near_the_handle_of_a_thin_handled_mug() {
    // Independent truth: the construction's handle frame (approach towards the body, along the
    // handle's outward normal at its outermost point). On a ~900-point three-view cloud the
    // handle tube is a few points across, so the local PCA normal there is unreliable (measured
    // 76–85° off on the issue-13 scenes); the approach towards the centroid covers it.
    let mug = CadMug::sample(100);
    let mesh = sdf_data::read_mesh_bytes(
        mug.obj("unseen").as_bytes(),
        sdf_data::MeshFormat::Obj,
        Path::new("unseen.obj"),
    )
    .unwrap();
    let world_from_object = Isometry3::new(Vector3::new(0.02, -0.01, 0.0), Vector3::z() * 1.1);
    let cloud = three_views(&mesh, &world_from_object, 5);
    let truth = world_from_object * mug.handle_frame();
    let cfg = TransferConfig::quick();
    let (axis_deg, nearest_mm) = search_coverage(&cloud, &truth, &cfg);
    assert!(
        axis_deg < 15.0 && nearest_mm < 15.0,
        "nearest search centre {nearest_mm:.1} mm, best approach axis {axis_deg:.1}°"
    );
    // The normal alone misses it: the check can fail.
    let mut normal_only = cfg.clone();
    normal_only.search_approach = vec![grasp_transfer::SearchApproach::Normal];
    let (normal_deg, _) = search_coverage(&cloud, &truth, &normal_only);
    assert!(
        normal_deg > axis_deg,
        "normal alone {normal_deg:.1}° vs {axis_deg:.1}°"
    );
}
