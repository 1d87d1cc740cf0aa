//! The user's own-objects path through the command line (issue 13): meshes on disk and one
//! demonstrated grasp → `train grasp-transfer --meshes` → a cloud → `transfer` (a grasp file)
//! → `ik --approach` (a joint trajectory CSV) → `fk`: the tool centre point of the last
//! trajectory row is where the transferred grasp says, to < 1 mm.

#[path = "support/xtask_bin.rs"]
mod support;

use support::ok;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, DepthCamera, DepthNoise, Intrinsics, PartKind, Scene};

#[test]
fn grasp_file_round_trips_through_transfer_ik_and_fk() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Four mugs as OBJ files, the demonstration on the handle of the first.
    std::fs::create_dir(dir.join("meshes")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mugs: Vec<_> = (0..5)
        .map(|_| sdf_data::generate(Category::Mug, &mut rng))
        .collect();
    for (i, m) in mugs.iter().take(4).enumerate() {
        sdf_data::write_mesh(&dir.join(format!("meshes/mug_{i}.obj")), &m.mesh).unwrap();
    }
    let mut demo = robot_io::Grasp::from_pose(&mugs[0].part(PartKind::Handle).unwrap(), 0.02);
    demo.mesh = Some("mug_0.obj".into());
    robot_io::write_grasp_file(
        &dir.join("demo.json"),
        &robot_io::GraspFile::new("object", vec![demo]),
    )
    .unwrap();
    let out = ok(
        dir,
        &[
            "train",
            "grasp-transfer",
            "--meshes",
            "meshes",
            "--grasp",
            "demo.json",
            "--out",
            "model",
            "--preset",
            "smoke",
        ],
    );
    assert!(out.contains("on 4 meshes"), "{out}");

    // The fifth mug 0.5 m in front of the Panda, handle towards the robot; one view from above
    // the robot's side; the cloud in the robot's base frame.
    let base_from_object = Isometry3::new(
        Vector3::new(0.5, 0.0, 0.0),
        Vector3::new(0.0, 0.0, std::f64::consts::PI),
    );
    let scene = Scene::new(&[mugs[4].mesh.transformed(&base_from_object)]).unwrap();
    let cam = DepthCamera::look_at(
        Point3::new(0.1, 0.1, 0.4),
        Point3::new(0.5, 0.0, 0.05),
        Vector3::z(),
        Intrinsics::from_fov_y(50f64.to_radians(), 96, 96).unwrap(),
    )
    .unwrap();
    let view = scene
        .partial_view(&cam, &DepthNoise::NONE, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    let cloud = sdf_data::PointCloud::from_points(view.points);
    sdf_data::write_cloud(&dir.join("cloud.pcd"), &cloud).unwrap();
    // The true handle frame as the candidate, in the same grasp-file format.
    let truth = base_from_object * mugs[4].part(PartKind::Handle).unwrap();
    robot_io::write_grasp_file(
        &dir.join("candidates.json"),
        &robot_io::GraspFile::new(
            "panda_link0",
            vec![robot_io::Grasp::from_pose(&truth, 0.08)],
        ),
    )
    .unwrap();
    ok(
        dir,
        &[
            "transfer",
            "--model",
            "model",
            "--cloud",
            "cloud.pcd",
            "--candidates",
            "candidates.json",
            "--frame",
            "panda_link0",
            "--preset",
            "smoke",
            "--out",
            "grasps.json",
        ],
    );
    let grasps = robot_io::read_grasp_file(&dir.join("grasps.json")).unwrap();
    assert_eq!(grasps.frame, "panda_link0");
    let g = &grasps.grasps[0];
    assert!(g.fit_loss.is_some() && g.score.is_some() && g.matrix.is_some());
    assert!((0.0..=0.08).contains(&g.width));
    ok(
        dir,
        &[
            "ik",
            "--target",
            "grasps.json",
            "--approach",
            "0.1",
            "--out",
            "traj.csv",
        ],
    );
    ok(dir, &["fk", "--joints", "traj.csv", "--out", "fk.json"]);
    let fk: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("fk.json")).unwrap()).unwrap();
    let names = fk["link_names"].as_array().unwrap();
    let tcp = names
        .iter()
        .position(|n| n == robot_io::PANDA_TCP_LINK)
        .unwrap();
    let rows = fk["rows"].as_array().unwrap();
    let last = &rows[rows.len() - 1]["base_from_link"][tcp];
    let p = Vector3::from_fn(|i, _| last[i][3].as_f64().unwrap());
    let want = Vector3::from(g.position);
    let err = (p - want).norm();
    assert!(
        err < 1e-3,
        "tcp at {p:?}, the grasp at {want:?}: {:.3} mm",
        err * 1e3
    );
}
