//! Validation of the grasp simulation on cases with a known answer, its determinism, and its
//! refusals of bad input.

use grasp_sim::{
    DecompositionCache, DecompositionConfig, Error, Hand, ObjectShape, Obstacle, Outcome, Shake,
    StartPose, Trial, TrialConfig, decompose, run_trial,
};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use sdf_data::TriangleMesh;

/// A box of half extents `h` standing on the table (mesh frame at its centre).
fn standing_box(h: Vector3<f64>) -> (TriangleMesh, Isometry3<f64>) {
    (
        TriangleMesh::cuboid(h),
        Isometry3::translation(0.0, 0.0, h.z),
    )
}

/// A top-down grasp: approach (grasp x) along world −z, fingers closing along world y, the tool
/// centre point at `tcp`.
fn top_down(tcp: Vector3<f64>) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(Matrix3::<f64>::new(
        0.0, -1.0, 0.0, //
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0,
    ));
    assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    Isometry3::from_parts(tcp.into(), UnitQuaternion::from_rotation_matrix(&r))
}

fn shape(mesh: &TriangleMesh) -> ObjectShape {
    decompose(mesh, &DecompositionConfig::default(), "test box").unwrap()
}

fn trial(h: Vector3<f64>, tcp: Vector3<f64>, cfg: &TrialConfig, seed: u64) -> Trial {
    let hand = Hand::panda().unwrap();
    let (mesh, world_from_object) = standing_box(h);
    run_trial(
        &hand,
        &shape(&mesh),
        &world_from_object,
        &top_down(tcp),
        cfg,
        seed,
    )
    .unwrap()
}

/// A 4 × 4 × 8 cm box, grasped 3 cm below its top.
const NARROW: Vector3<f64> = Vector3::new(0.02, 0.02, 0.04);
const CENTRED_TCP: Vector3<f64> = Vector3::new(0.0, 0.0, 0.05);

#[test]
fn centred_grasp_of_a_box_succeeds_and_lifts_it() {
    let t = trial(NARROW, CENTRED_TCP, &TrialConfig::default(), 1);
    assert_eq!(t.outcome, Outcome::Success, "{t:#?}");
    // Lifted the full 20 cm with the hand (it is 1 mm above the table before settling).
    assert!(
        (t.lift_achieved_m - 0.2).abs() < 0.01,
        "lift {}",
        t.lift_achieved_m
    );
    let (slip_m, slip_rad) = (t.slip_m.unwrap(), t.slip_rad.unwrap());
    assert!(
        slip_m < 0.005 && slip_rad < 0.05,
        "slip {slip_m} m {slip_rad} rad"
    );
    let close = &t.phases[2];
    assert!(close.finger_contacts.iter().all(|&c| c > 0), "{close:?}");
    // The fingers stop at the box faces: 2 cm travel each (the box is 4 cm wide).
    for tr in close.finger_travel_m.unwrap() {
        assert!((tr - 0.02).abs() < 0.002, "finger travel {tr}");
    }
    // Mass = density × volume of the 4 × 4 × 8 cm box.
    let mass = 500.0 * 0.04 * 0.04 * 0.08;
    assert!(
        (t.object_mass_kg - mass).abs() < 0.03 * mass,
        "mass {}",
        t.object_mass_kg
    );
}

#[test]
fn grasp_five_centimetres_off_the_object_fails() {
    // 5 cm beside the box across the fingers' width: the fingers close on air.
    let t = trial(
        NARROW,
        CENTRED_TCP + Vector3::new(0.05, 0.0, 0.0),
        &TrialConfig::default(),
        1,
    );
    assert_eq!(t.outcome, Outcome::Missed, "{t:#?}");
    assert!(t.lift_achieved_m.abs() < 0.005);
    // 5 cm above the box: the fingertips are 1 cm above its top.
    let t = trial(
        NARROW,
        CENTRED_TCP + Vector3::new(0.0, 0.0, 0.05),
        &TrialConfig::default(),
        1,
    );
    assert_eq!(t.outcome, Outcome::Missed, "{t:#?}");
}

#[test]
fn box_wider_than_the_open_hand_fails() {
    // 10 cm across the closing direction, the hand opens to 8 cm.
    let hand = Hand::panda().unwrap();
    assert!((hand.max_opening_m() - 0.08).abs() < 1e-12);
    let t = trial(
        Vector3::new(0.02, 0.05, 0.04),
        CENTRED_TCP,
        &TrialConfig::default(),
        1,
    );
    assert!(!t.outcome.is_success());
    match &t.outcome {
        Outcome::StartsInCollision {
            pose,
            obstacle,
            link,
        } => {
            assert_eq!(*pose, StartPose::Grasp);
            assert_eq!(*obstacle, Obstacle::Object);
            assert!(link.contains("finger"), "{link}");
        }
        o => panic!("expected a start collision, got {o:?}"),
    }
    // 7.6 cm across (2 mm clearance per side) still fits and is held.
    let t = trial(
        Vector3::new(0.02, 0.038, 0.04),
        CENTRED_TCP,
        &TrialConfig::default(),
        1,
    );
    assert_eq!(t.outcome, Outcome::Success, "{t:#?}");
}

#[test]
fn fingers_inside_the_object_at_the_start_are_flagged_not_simulated() {
    // Shifted 3 cm along the closing direction: one finger inside the 4 cm box.
    let t = trial(
        NARROW,
        CENTRED_TCP + Vector3::new(0.0, 0.03, 0.0),
        &TrialConfig::default(),
        1,
    );
    assert!(t.outcome.is_flagged(), "{:?}", t.outcome);
    assert!(t.after.is_none());
    assert_eq!(t.phases.len(), 1, "only the settling ran");
    // Away from the box, fingertips 4 mm into the table: flagged as a table collision.
    let t = trial(
        NARROW,
        Vector3::new(0.2, 0.0, 0.005),
        &TrialConfig::default(),
        1,
    );
    match &t.outcome {
        Outcome::StartsInCollision { obstacle, .. } => assert_eq!(*obstacle, Obstacle::Table),
        o => panic!("expected a start collision, got {o:?}"),
    }
}

#[test]
fn friction_decides_against_the_coulomb_bound() {
    // Held iff 2 μ F ≥ m g (two fingers, F = 20 N each, the URDF effort).
    // A 4 × 4 × 8 cm box at 8000 kg/m³: m = 1.024 kg, m g = 10.0 N.
    let heavy = TrialConfig {
        density_kg_m3: 8000.0,
        ..TrialConfig::default()
    };
    // μ = 0.1: capacity 4 N < 10 N: it slides out.
    let t = trial(
        NARROW,
        CENTRED_TCP,
        &TrialConfig {
            friction: 0.1,
            ..heavy.clone()
        },
        1,
    );
    assert_eq!(t.outcome, Outcome::Dropped, "{t:#?}");
    // μ = 0.8: capacity 32 N > 10 N: held.
    let t = trial(
        NARROW,
        CENTRED_TCP,
        &TrialConfig {
            friction: 0.8,
            ..heavy
        },
        1,
    );
    assert_eq!(t.outcome, Outcome::Success, "{t:#?}");
}

#[test]
fn same_seed_same_trial_and_the_seed_drives_the_shake() {
    let cfg = TrialConfig {
        shake: Some(Shake {
            amplitude_m: 0.02,
            frequency_hz: 3.0,
            strokes: 3,
        }),
        ..TrialConfig::default()
    };
    let a = trial(NARROW, CENTRED_TCP, &cfg, 42);
    let b = trial(NARROW, CENTRED_TCP, &cfg, 42);
    assert_eq!(a, b);
    assert_eq!(a.shake_directions.len(), 3);
    let c = trial(NARROW, CENTRED_TCP, &cfg, 43);
    assert_ne!(a.shake_directions, c.shake_directions);
    assert!(a.outcome.is_success(), "{:?}", a.outcome);
}

#[test]
fn hand_from_urdf_matches_the_independent_gripper_description() {
    // robot-io's ParallelJawGripper::panda() writes the same hand in the grasp frame by hand.
    let hand = Hand::panda().unwrap();
    let g = robot_io::ParallelJawGripper::panda();
    let open = [hand.fingers[0].open_m, hand.fingers[1].open_m];
    let shapes = hand.world_shapes(&Isometry3::identity(), open);
    assert_eq!(shapes.len(), 3);
    let expected = g.collision_boxes(g.max_opening_m);
    for (pose, s) in &shapes {
        let grasp_grasp_centre = pose * Point3::origin();
        let hit = expected
            .iter()
            .any(|b| (b.grasp_from_box * Point3::origin() - grasp_grasp_centre).norm() < 1e-9);
        assert!(hit, "{} at {grasp_grasp_centre:?}", s.link);
    }
    assert_eq!(hand.fingers[0].effort_n, 20.0);
}

#[test]
fn decomposition_of_a_box_keeps_its_volume_and_is_cached() {
    let (mesh, _) = standing_box(NARROW);
    let s = shape(&mesh);
    let v = 0.04 * 0.04 * 0.08;
    assert!((s.volume_m3 - v).abs() < 0.01 * v, "{} vs {v}", s.volume_m3);
    let mut cache = DecompositionCache::new(DecompositionConfig::default());
    let a = cache.get(&mesh, "a").unwrap();
    let b = cache.get(&mesh, "b").unwrap();
    assert!(std::sync::Arc::ptr_eq(&a, &b));
    assert_eq!(cache.len(), 1);
}

#[test]
fn a_mug_decomposes_into_several_parts_within_its_volume() {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    let mug = sdf_data::generate(sdf_data::Category::Mug, &mut rng);
    let s = decompose(&mug.mesh, &DecompositionConfig::default(), "mug").unwrap();
    assert!(s.parts.len() > 1, "{} parts", s.parts.len());
    assert!(s.parts.len() <= 24);
    let (lo, hi) = mug.mesh.vertices.iter().fold(
        (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), v| (lo.inf(&v.coords), hi.sup(&v.coords)),
    );
    let bbox = (hi - lo).product();
    assert!(
        s.volume_m3 > 0.0 && s.volume_m3 < bbox,
        "{} vs box {bbox}",
        s.volume_m3
    );
}

#[test]
fn bad_input_is_a_typed_error() {
    let hand = Hand::panda().unwrap();
    let (mesh, pose) = standing_box(NARROW);
    let s = shape(&mesh);
    let mut g = top_down(CENTRED_TCP);
    g.translation.x = f64::NAN;
    let e = run_trial(&hand, &s, &pose, &g, &TrialConfig::default(), 0).unwrap_err();
    assert!(
        matches!(
            e,
            Error::NonFinite {
                what: "grasp pose",
                ..
            }
        ),
        "{e}"
    );
    let cfg = TrialConfig {
        dt_s: 1e-7,
        ..TrialConfig::default()
    };
    let e = run_trial(&hand, &s, &pose, &top_down(CENTRED_TCP), &cfg, 0).unwrap_err();
    assert!(matches!(e, Error::BadConfig { what: "dt_s", .. }), "{e}");

    // Meshes V-HACD cannot decompose.
    let flat = TriangleMesh {
        vertices: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.1, 0.0, 0.0),
            Point3::new(0.0, 0.1, 0.0),
        ],
        faces: vec![[0, 1, 2]],
    };
    let e = decompose(&flat, &DecompositionConfig::default(), "flat.obj").unwrap_err();
    assert!(
        matches!(e, Error::Decomposition { .. }) && e.to_string().contains("flat.obj"),
        "{e}"
    );
    let empty = TriangleMesh {
        vertices: vec![],
        faces: vec![],
    };
    assert!(matches!(
        decompose(&empty, &DecompositionConfig::default(), "empty").unwrap_err(),
        Error::Decomposition { .. }
    ));
    let mut nan = mesh.clone();
    nan.vertices[0].x = f64::NAN;
    assert!(matches!(
        decompose(&nan, &DecompositionConfig::default(), "nan").unwrap_err(),
        Error::Decomposition { .. }
    ));
    let mut past = mesh.clone();
    past.faces[0][1] = 999;
    assert!(matches!(
        decompose(&past, &DecompositionConfig::default(), "past").unwrap_err(),
        Error::Decomposition { .. }
    ));
    let huge = DecompositionConfig {
        resolution: 4096,
        ..DecompositionConfig::default()
    };
    assert!(matches!(
        decompose(&mesh, &huge, "box").unwrap_err(),
        Error::BadConfig { .. }
    ));
}

#[test]
fn urdf_without_fingers_or_with_mesh_fingers_is_refused() {
    let no_fingers = r#"<robot name="stub">
      <link name="hand"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
      <link name="grasp"/>
      <joint name="g" type="fixed"><parent link="hand"/><child link="grasp"/></joint>
    </robot>"#;
    let chain = robot_io::Chain::from_urdf_str(no_fingers, "stub.urdf").unwrap();
    let e = Hand::from_chain(&chain, "hand", "grasp").unwrap_err();
    assert!(matches!(e, Error::MissingFingers { found: 0, .. }), "{e}");
    assert!(e.to_string().contains("stub.urdf"), "{e}");

    let mesh_finger = robot_io::PANDA_URDF.replace(
        r#"<geometry><box size="0.02 0.018 0.054"/></geometry>"#,
        r#"<geometry><mesh filename="finger.stl"/></geometry>"#,
    );
    assert_ne!(mesh_finger, robot_io::PANDA_URDF);
    let chain = robot_io::Chain::from_urdf_str(&mesh_finger, "mesh.urdf").unwrap();
    let e = Hand::from_chain(
        &chain,
        robot_io::PANDA_HAND_LINK,
        robot_io::PANDA_GRASP_LINK,
    )
    .unwrap_err();
    assert!(
        matches!(e, Error::UnsupportedGeometry { kind: "mesh", .. }),
        "{e}"
    );

    // A grasp link that is not on the hand.
    let chain = robot_io::panda().unwrap();
    let e = Hand::from_chain(&chain, robot_io::PANDA_HAND_LINK, "panda_link3").unwrap_err();
    assert!(matches!(e, Error::GraspNotOnHand { .. }), "{e}");
}
