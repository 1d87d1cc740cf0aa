//! Grasp file → inverse kinematics → joint CSV → forward kinematics on the Panda: the TCP ends
//! where the grasp says. The expected TCP and flange poses come from the documented frame
//! convention (grasp x = tcp z, grasp y = tcp x, grasp z = tcp y; the flange 0.1034 m behind
//! the TCP along the approach), not from the URDF's grasp link.

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use robot_io::{
    Approach, Error, GraspFile, IkConfig, PANDA_FLANGE_LINK, PANDA_TCP_LINK, panda, panda_grasp_ik,
    panda_grasp_trajectory, read_grasp_file, read_joint_csv, write_joint_csv,
};

/// A rotation from its columns (the grasp axes in the base frame).
fn from_axes(x: [f64; 3], y: [f64; 3]) -> UnitQuaternion<f64> {
    let (x, y) = (Vector3::from(x), Vector3::from(y));
    let m = Matrix3::from_columns(&[x, y, x.cross(&y)]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Three reachable grasps (two from above, one from the front) and one 2 m away, written as
/// JSON text in the README's format.
fn grasp_file_text() -> String {
    let down = from_axes([0.0, 0.0, -1.0], [0.0, 1.0, 0.0]);
    let down_turned = from_axes([0.0, 0.0, -1.0], [1.0, 0.0, 0.0]);
    let front = from_axes([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let grasps = [
        ([0.5, 0.0, 0.3], down, 0.04),
        ([0.4, 0.2, 0.25], down_turned, 0.06),
        ([0.55, -0.1, 0.45], front, 0.02),
        ([2.0, 0.0, 0.3], down, 0.04),
    ];
    let items: Vec<String> = grasps
        .iter()
        .map(|(p, q, w)| {
            format!(
                r#"{{"position": [{}, {}, {}], "orientation_xyzw": [{}, {}, {}, {}], "width": {w}}}"#,
                p[0], p[1], p[2], q.i, q.j, q.k, q.w
            )
        })
        .collect();
    format!(
        r#"{{"frame": "panda_link0", "grasps": [{}]}}"#,
        items.join(", ")
    )
}

fn angle_deg(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    (a.inverse() * b).angle().to_degrees()
}

#[test]
fn grasp_file_to_ik_to_fk_puts_the_tcp_on_the_grasp_and_names_an_unreachable_grasp() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grasps.json");
    std::fs::write(&path, grasp_file_text()).unwrap();
    let file: GraspFile = read_grasp_file(&path).unwrap();
    let chain = panda().unwrap();
    let names = chain.joint_names();
    let tcp = chain.link_index(PANDA_TCP_LINK).unwrap();
    let flange = chain.link_index(PANDA_FLANGE_LINK).unwrap();
    // tcp axes in the grasp frame: tcp x = grasp y, tcp y = grasp z, tcp z = grasp x.
    let grasp_from_tcp = from_axes([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let approach = Approach::default();
    let config = IkConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (i, grasp) in file.grasps.iter().enumerate().take(3) {
        let traj = panda_grasp_trajectory(
            &file,
            i,
            &Isometry3::identity(),
            &approach,
            &config,
            &mut rng,
        )
        .unwrap();
        let csv = dir.path().join(format!("traj{i}.csv"));
        let rows: Vec<Vec<f64>> = traj.positions.clone();
        write_joint_csv(&csv, &names, Some(&traj.times_s), &rows).unwrap();
        let back = read_joint_csv(&csv, Some(&names)).unwrap();
        assert_eq!(back.rows.len(), approach.steps);
        let times = back.times_s.unwrap();
        assert_eq!(
            (times[0], *times.last().unwrap()),
            (0.0, approach.duration_s)
        );

        let p = Vector3::from(grasp.position);
        let [x, y, z, w] = grasp.orientation_xyzw;
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let approach_axis = r * Vector3::x();
        let expected_tcp_rotation = r * grasp_from_tcp;
        for (k, q) in back.rows.iter().enumerate() {
            // The finger travel is half the width.
            assert!(
                (q[7] - 0.5 * grasp.width).abs() < 1e-12,
                "grasp {i} row {k}"
            );
            let base_from_tcp = chain.link_pose(q, tcp).unwrap();
            let on_line = base_from_tcp.translation.vector - p;
            let off_line = (on_line - approach_axis * on_line.dot(&approach_axis)).norm();
            assert!(
                off_line < 1e-3,
                "grasp {i} row {k}: {off_line} m off the approach line"
            );
        }
        let first = chain.link_pose(&back.rows[0], tcp).unwrap();
        let last_q = back.rows.last().unwrap();
        let last = chain.link_pose(last_q, tcp).unwrap();
        let pre_error =
            (first.translation.vector - (p - approach.distance_m * approach_axis)).norm();
        let position_error = (last.translation.vector - p).norm();
        let rotation_error = angle_deg(&last.rotation, &expected_tcp_rotation);
        assert!(pre_error < 1e-3, "grasp {i}: pre-grasp {pre_error} m off");
        assert!(
            position_error < 1e-3,
            "grasp {i}: tcp {position_error} m off"
        );
        assert!(rotation_error < 0.1, "grasp {i}: tcp {rotation_error}° off");
        let flange_at = chain.link_pose(last_q, flange).unwrap().translation.vector;
        let flange_error = (flange_at - (p - 0.1034 * approach_axis)).norm();
        assert!(
            flange_error < 1e-3,
            "grasp {i}: flange {flange_error} m off"
        );

        let s = panda_grasp_ik(&file, i, &Isometry3::identity(), &config, &mut rng).unwrap();
        let at = chain.link_pose(s.q.as_slice(), tcp).unwrap();
        assert!((at.translation.vector - p).norm() < 1e-3);
        assert!(angle_deg(&at.rotation, &expected_tcp_rotation) < 0.1);
    }
    for result in [
        panda_grasp_trajectory(
            &file,
            3,
            &Isometry3::identity(),
            &approach,
            &config,
            &mut rng,
        )
        .map(|_| ()),
        panda_grasp_ik(&file, 3, &Isometry3::identity(), &config, &mut rng).map(|_| ()),
    ] {
        let e = result.unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(&e, Error::Grasp { index: 3, reason } if matches!(**reason, Error::Unreachable { .. })),
            "{msg}"
        );
        assert!(
            msg.starts_with("grasp 3: ") && msg.contains("not reachable"),
            "{msg}"
        );
    }
    let msg = panda_grasp_ik(&file, 9, &Isometry3::identity(), &config, &mut rng)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("no grasp 9: the file has 4"), "{msg}");
}
