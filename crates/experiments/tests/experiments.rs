//! Integration tests of the experiments crate: the one grasp test-view protocol (its geometry
//! against its documented parameters, and `gen-data`'s files against the evaluation's views).

use experiments::grasp::dataset::write_test_object;
use experiments::grasp::{ViewProtocol, observe, render_views};
use experiments::{Size, grasp};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, PartKind};

fn mug(seed: u64) -> sdf_data::ProceduralObject {
    sdf_data::generate(Category::Mug, &mut ChaCha8Rng::seed_from_u64(seed))
}

#[test]
fn observation_sees_the_object_and_not_the_floor() {
    let protocol = ViewProtocol::new(48);
    let obs = observe(
        &mug(5),
        PartKind::Handle,
        &protocol,
        &mut ChaCha8Rng::seed_from_u64(6),
    )
    .unwrap();
    assert!(obs.cloud.len() > 200, "{} points", obs.cloud.len());
    assert!(obs.cloud.iter().all(|p| p.z > protocol.remove_below_m));
    // The part frame is within the object's extent.
    let c = obs.world_from_part.translation.vector;
    let near = obs
        .cloud
        .iter()
        .map(|p| (p.coords - c).norm())
        .fold(f64::MAX, f64::min);
    assert!(
        near < 0.03,
        "nearest observed point {near} m from the handle frame"
    );
}

#[test]
fn cameras_stand_where_the_protocol_says() {
    // Independent truth: the documented geometry. Each eye is `eye_radius_m` from the look-at
    // point horizontally and `eye_height_m` above it, the look-at point is `look_at_height_m`
    // above the object's origin, azimuths are 120° apart up to ±jitter, and every camera's
    // optical axis (OpenCV +z) points at the look-at point.
    let protocol = ViewProtocol::for_size(Size::Smoke);
    let v = render_views(&mug(1), &protocol, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    assert_eq!(v.views.len(), 3);
    let t = v.world_from_object.translation.vector;
    assert!(t.z == 0.0 && t.x.abs() <= 0.05 && t.y.abs() <= 0.05, "{t}");
    let centre = v.world_from_object * nalgebra::Point3::new(0.0, 0.0, 0.05);
    let mut azimuths = Vec::new();
    for view in &v.views {
        let c = &view.camera;
        assert_eq!(
            (c.intrinsics.width, c.intrinsics.height),
            (protocol.resolution, protocol.resolution)
        );
        let eye = c.world_from_camera.translation.vector;
        let d = eye - centre.coords;
        assert!(
            (d.xy().norm() - 0.45).abs() < 1e-9,
            "radius {}",
            d.xy().norm()
        );
        assert!((d.z - 0.35).abs() < 1e-9, "height {}", d.z);
        let axis = c.world_from_camera.rotation * nalgebra::Vector3::z();
        assert!((axis - (-d).normalize()).norm() < 1e-9, "axis {axis}");
        azimuths.push(d.y.atan2(d.x));
    }
    for k in 0..3 {
        let nominal = k as f64 * std::f64::consts::TAU / 3.0;
        let off = (azimuths[k] - nominal + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(
            off.abs() <= 0.3 + 1e-12,
            "view {k} off its azimuth by {off} rad"
        );
    }
    // The vertical field of view: the focal length in pixels is (h / 2) / tan(fov / 2).
    let c = &v.views[0].camera.intrinsics;
    let expected = 32.0 / 25f64.to_radians().tan();
    assert!((c.fy - expected).abs() < 1e-9, "fy {} vs {expected}", c.fy);
}

#[test]
fn gen_data_writes_the_views_the_evaluation_fits() {
    // One protocol: the clouds `gen-data grasp-transfer` writes for a test object are the views
    // `observe` (the evaluation's input) renders from the same random stream, point for point
    // (PCD stores f32), and `object.json` records the protocol.
    let protocol = ViewProtocol::for_size(Size::Smoke);
    let obj = mug(3);
    let dir = tempfile::tempdir().unwrap();
    let (json, total) = write_test_object(
        &dir.path().join("mug_000"),
        "mug_000",
        &obj,
        &protocol,
        &mut ChaCha8Rng::seed_from_u64(4),
    )
    .unwrap();
    assert_eq!(json, "mug_000/object.json");
    let obs = observe(
        &obj,
        PartKind::Handle,
        &protocol,
        &mut ChaCha8Rng::seed_from_u64(4),
    )
    .unwrap();
    let mut written = Vec::new();
    for k in 0..protocol.views {
        let cloud =
            sdf_data::read_cloud(&dir.path().join(format!("mug_000/view_{k}.pcd"))).unwrap();
        written.extend(cloud.points);
    }
    assert_eq!(written.len(), total);
    assert_eq!(written.len(), obs.cloud.len());
    for (a, b) in written.iter().zip(&obs.cloud) {
        assert!((a - b).norm() < 1e-6, "{a} vs {b}");
    }
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("mug_000/object.json")).unwrap(),
    )
    .unwrap();
    let recorded: ViewProtocol = serde_json::from_value(meta["view_protocol"].clone()).unwrap();
    assert_eq!(recorded, protocol);
    // The ground-truth frame in the file is the one the evaluation scores against.
    let m = &meta["parts_world"]["handle"]["matrix"];
    let t = obs.world_from_part.translation.vector;
    for r in 0..3 {
        assert!((m[r][3].as_f64().unwrap() - t[r]).abs() < 1e-12);
    }
}

#[test]
fn protocol_rejects_no_views() {
    let mut protocol = ViewProtocol::new(32);
    protocol.views = 0;
    let err = render_views(&mug(0), &protocol, &mut ChaCha8Rng::seed_from_u64(0)).unwrap_err();
    assert!(err.to_string().contains("at least one view"), "{err}");
}

#[test]
fn a_part_the_object_lacks_is_an_error_naming_both() {
    let bowl = sdf_data::generate(Category::Bowl, &mut ChaCha8Rng::seed_from_u64(0));
    let err = observe(
        &bowl,
        PartKind::Handle,
        &ViewProtocol::new(32),
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("bowl") && err.to_string().contains("handle"),
        "{err}"
    );
}

#[test]
fn presets_keep_the_cuboid_batch_of_the_official_run() {
    use grasp_transfer::parts::Part;
    assert_eq!(
        grasp::train_config(Size::Full, Part::Cuboid, 0).batch_size,
        4
    );
    assert!(!grasp::train_config(Size::Full, Part::Cuboid, 0).learn_pose);
    assert!(grasp::train_config(Size::Smoke, Part::Handle, 7).learn_pose);
    assert_eq!(grasp::transfer_config(Size::Quick, 9).seed, 9);
}
