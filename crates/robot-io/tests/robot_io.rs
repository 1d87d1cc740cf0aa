//! Integration tests of `robot-io` against independent truth: hand-computed chains, an
//! independent modified-DH computation of the Panda, central finite differences, and
//! FK → IK → FK round trips.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot_io::{Chain, Error, load_urdf};

fn test_data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("test_data")
        .join(name)
}

fn two_link() -> Chain {
    load_urdf(&test_data("two_link.urdf"), None).unwrap()
}

fn random_q(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
    chain
        .limits()
        .iter()
        .map(|l| {
            let (lo, hi) = if l.lower.is_finite() && l.upper.is_finite() {
                (l.lower, l.upper)
            } else {
                (-PI, PI)
            };
            rng.random_range(lo..=hi)
        })
        .collect()
}

fn max_abs_diff(a: &Isometry3<f64>, b: &Matrix4<f64>) -> f64 {
    (a.to_homogeneous() - b).abs().max()
}

// ---------------------------------------------------------------- loading and FK

#[test]
fn two_link_fk_matches_hand_computation() {
    let chain = two_link();
    assert_eq!(chain.dof(), 2);
    assert_eq!(chain.joint_names(), ["shoulder", "elbow"]);
    assert_eq!(chain.link_names(), ["base", "upper", "fore", "tip"]);
    let tip = chain.link_index("tip").unwrap();
    let fore = chain.link_index("fore").unwrap();
    for &(q1, q2) in &[(0.0, 0.0), (0.3, -1.2), (-2.0, 2.5), (PI / 2.0, PI / 2.0)] {
        let q = [q1, q2];
        let poses = chain.fk(&q).unwrap();
        let expect_tip = Vector3::new(
            0.5 * q1.cos() + 0.3 * (q1 + q2).cos(),
            0.5 * q1.sin() + 0.3 * (q1 + q2).sin(),
            0.1,
        );
        assert!((poses[tip].translation.vector - expect_tip).norm() < 1e-12);
        let expect_fore = Vector3::new(0.5 * q1.cos(), 0.5 * q1.sin(), 0.1);
        assert!((poses[fore].translation.vector - expect_fore).norm() < 1e-12);
        // Orientation: a rotation by q1 + q2 about z.
        let x_axis = poses[tip].rotation * Vector3::x();
        assert!((x_axis - Vector3::new((q1 + q2).cos(), (q1 + q2).sin(), 0.0)).norm() < 1e-12);
        // Single-link and by-name queries agree with the full pass.
        let one = chain.link_pose_by_name(&q, "tip").unwrap();
        assert!(
            (one.to_homogeneous() - poses[tip].to_homogeneous())
                .abs()
                .max()
                < 1e-14
        );
    }
}

/// Franka's modified DH (Craig): `RotX(α) TransX(a) RotZ(θ) TransZ(d)`, written out entrywise.
fn craig(a: f64, d: f64, alpha: f64, theta: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix4::new(
        ct,
        -st,
        0.0,
        a,
        st * ca,
        ct * ca,
        -sa,
        -sa * d,
        st * sa,
        ct * sa,
        ca,
        ca * d,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn trans(x: f64, y: f64, z: f64) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m[(0, 3)] = x;
    m[(1, 3)] = y;
    m[(2, 3)] = z;
    m
}

fn rot_z(t: f64) -> Matrix4<f64> {
    craig(0.0, 0.0, 0.0, t)
}

#[test]
fn panda_fk_matches_independent_modified_dh() {
    let a = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
    let d = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
    let alpha = [
        0.0,
        -PI / 2.0,
        PI / 2.0,
        PI / 2.0,
        -PI / 2.0,
        PI / 2.0,
        PI / 2.0,
    ];
    let chain = robot_io::panda().unwrap();
    assert_eq!(chain.dof(), 8);
    let link = |n: &str| chain.link_index(n).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..50 {
        let q = random_q(&chain, &mut rng);
        let poses = chain.fk(&q).unwrap();
        let mut m = Matrix4::identity();
        for i in 0..7 {
            m *= craig(a[i], d[i], alpha[i], q[i]);
            let err = max_abs_diff(&poses[link(&format!("panda_link{}", i + 1))], &m);
            assert!(err < 1e-12, "link {} differs by {err}", i + 1);
        }
        let flange = m * trans(0.0, 0.0, 0.107);
        assert!(max_abs_diff(&poses[link("panda_link8")], &flange) < 1e-12);
        let hand = flange * rot_z(-PI / 4.0);
        assert!(max_abs_diff(&poses[link("panda_hand")], &hand) < 1e-12);
        let tcp = hand * trans(0.0, 0.0, 0.1034);
        assert!(max_abs_diff(&poses[link("panda_hand_tcp")], &tcp) < 1e-12);
        let left = hand * trans(0.0, q[7], 0.0584);
        let right = hand * trans(0.0, -q[7], 0.0584);
        assert!(max_abs_diff(&poses[link("panda_leftfinger")], &left) < 1e-12);
        assert!(max_abs_diff(&poses[link("panda_rightfinger")], &right) < 1e-12);
        // Grasp frame: at the TCP, x = tcp z (approach), y = tcp x, z = tcp y (closing).
        let grasp = poses[link("panda_grasp")].to_homogeneous();
        for (g, t) in [(0, 2), (1, 0), (2, 1)] {
            let diff = (grasp.fixed_view::<3, 1>(0, g) - tcp.fixed_view::<3, 1>(0, t)).norm();
            assert!(diff < 1e-12, "grasp axis {g} is not tcp axis {t}");
        }
        assert!((grasp.fixed_view::<3, 1>(0, 3) - tcp.fixed_view::<3, 1>(0, 3)).norm() < 1e-12);
    }
}

#[test]
fn panda_home_pose_matches_known_flange_position() {
    // All joints zero: the arm stands up; the flange is at x = a4 - a5 + a7 = 0.088 (a4 and a5
    // cancel), z = 0.333 + 0.316 + 0.384 - 0.107 = 0.926 (the flange points down at q = 0).
    let chain = robot_io::panda().unwrap();
    let q = [0.0; 8];
    let flange = chain.link_pose_by_name(&q, "panda_link8").unwrap();
    let p = flange.translation.vector;
    assert!((p - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12, "{p}");
}

#[test]
fn panda_limits_are_the_datasheet_values() {
    let chain = robot_io::panda().unwrap();
    let lim = chain.limits();
    let lower = [
        -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973, 0.0,
    ];
    let upper = [
        2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973, 0.04,
    ];
    for i in 0..8 {
        assert_eq!(lim[i].lower, lower[i]);
        assert_eq!(lim[i].upper, upper[i]);
    }
}

#[test]
fn batched_fk_equals_single_evaluations() {
    let chain = robot_io::panda().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let batch = 300;
    let mut qs = Vec::new();
    for _ in 0..batch {
        qs.extend(random_q(&chain, &mut rng));
    }
    let n = chain.num_links();
    let mut out = vec![Isometry3::identity(); batch * n];
    chain.forward_kinematics_batch(&qs, &mut out).unwrap();
    for b in 0..batch {
        let single = chain.fk(&qs[b * 8..(b + 1) * 8]).unwrap();
        for k in 0..n {
            assert_eq!(single[k], out[b * n + k]);
        }
    }
    assert!(matches!(
        chain.forward_kinematics_batch(&qs[..7], &mut out),
        Err(Error::Length { .. })
    ));
}

#[test]
fn fk_rejects_bad_joint_vectors() {
    let chain = two_link();
    assert!(matches!(chain.fk(&[0.0]), Err(Error::Length { .. })));
    assert!(matches!(
        chain.fk(&[0.0, f64::NAN]),
        Err(Error::NonFinite { index: 1, .. })
    ));
    assert!(matches!(
        chain.link_pose(&[0.0, 0.0], 99),
        Err(Error::LinkIndex { .. })
    ));
    assert!(matches!(
        chain.link_pose_by_name(&[0.0, 0.0], "nope"),
        Err(Error::UnknownLink { .. })
    ));
}

#[test]
fn freeze_equals_full_chain_with_the_frozen_value() {
    let full = robot_io::panda().unwrap();
    let arm = robot_io::panda_arm(0.03).unwrap();
    assert_eq!(arm.dof(), 7);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..10 {
        let mut q = random_q(&full, &mut rng);
        q[7] = 0.03;
        let a = full.fk(&q).unwrap();
        let b = arm.fk(&q[..7]).unwrap();
        for k in 0..a.len() {
            assert!((a[k].to_homogeneous() - b[k].to_homogeneous()).abs().max() < 1e-12);
        }
    }
}

const MIMIC_URDF: &str = r#"<robot name="m">
  <link name="base"/><link name="a"/><link name="b"/>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="a"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="follow" type="prismatic">
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
    <mimic joint="slide" multiplier="-2" offset="0.1"/>
  </joint>
</robot>"#;

#[test]
fn mimic_joints_follow_their_source() {
    let chain = Chain::from_urdf_str(MIMIC_URDF, "mimic").unwrap();
    assert_eq!(chain.dof(), 1);
    for s in [-0.5, 0.0, 0.7] {
        let p = chain
            .link_pose_by_name(&[s], "b")
            .unwrap()
            .translation
            .vector;
        assert!((p - Vector3::new(s, -2.0 * s + 0.1, 0.2)).norm() < 1e-14);
    }
}

// ---------------------------------------------------------------- malformed input

fn load_err(text: &str) -> Error {
    match Chain::from_urdf_str(text, "bad.urdf") {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e,
    }
}

fn joint(name: &str, kind: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{extra}</joint>"#
    )
}

fn robot(links: &[&str], joints: &[String]) -> String {
    let links: String = links
        .iter()
        .map(|l| format!(r#"<link name="{l}"/>"#))
        .collect();
    format!(
        "<robot name=\"r\">\n{links}\n{}\n</robot>",
        joints.join("\n")
    )
}

const LIM: &str = r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#;

#[test]
fn malformed_urdfs_fail_with_named_errors() {
    let cases: Vec<(String, &str)> = vec![
        (robot(&["a", "b"], &[]), "several root links"),
        (
            robot(
                &["r", "a", "b"],
                &[
                    joint("j1", "fixed", "a", "b", ""),
                    joint("j2", "fixed", "b", "a", ""),
                ],
            ),
            "cycle",
        ),
        (
            robot(
                &["a", "b"],
                &[
                    joint("j1", "fixed", "a", "b", ""),
                    joint("j2", "fixed", "b", "a", ""),
                ],
            ),
            "cycle",
        ),
        (
            robot(&["a", "b"], &[joint("j1", "fixed", "ghost", "b", "")]),
            "unknown parent link `ghost`",
        ),
        (
            robot(&["a", "b"], &[joint("j1", "fixed", "a", "ghost", "")]),
            "unknown child link `ghost`",
        ),
        (robot(&["a", "a"], &[]), "duplicate link name `a`"),
        (
            robot(
                &["a", "b", "c"],
                &[
                    joint("j", "fixed", "a", "b", ""),
                    joint("j", "fixed", "b", "c", ""),
                ],
            ),
            "duplicate joint name `j`",
        ),
        (
            robot(
                &["a", "b", "c"],
                &[
                    joint("j1", "fixed", "a", "c", ""),
                    joint("j2", "fixed", "b", "c", ""),
                ],
            ),
            "child of two joints",
        ),
        (
            robot(&["a", "b"], &[joint("free", "floating", "a", "b", "")]),
            "unsupported type `floating`",
        ),
        (
            robot(&["a", "b"], &[joint("flat", "planar", "a", "b", "")]),
            "unsupported type `planar`",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    r#"<origin xyz="0 NaN 0" rpy="0 0 0"/><axis xyz="0 0 1"/>"#,
                )],
            ),
            "bad number `0 NaN 0` in attribute `xyz` at line 3",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    r#"<origin xyz="0 1 0" rpy="0 0 x"/><axis xyz="0 0 1"/>"#,
                )],
            ),
            "attribute `rpy`",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    r#"<axis xyz="0 0 1"/><limit lower="nan" upper="1" effort="1" velocity="1"/>"#,
                )],
            ),
            "attribute `lower`",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    r#"<axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
                )],
            ),
            "joint `j` in `bad.urdf` has a zero axis",
        ),
        (
            robot(
                &["a", "b"],
                &[joint("j", "prismatic", "a", "b", r#"<axis xyz="1 0 0"/>"#)],
            ),
            "joint `j` in `bad.urdf` is revolute or prismatic but has no <limit> element",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    r#"<axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
                )],
            ),
            "lower limit 1 above upper limit -1",
        ),
        (
            robot(
                &["a", "b"],
                &[joint(
                    "j",
                    "revolute",
                    "a",
                    "b",
                    &format!(r#"{LIM}<mimic joint="ghost"/>"#),
                )],
            ),
            "mimic joint `j` in `bad.urdf` follows `ghost`: no such joint",
        ),
        (
            robot(
                &["a", "b", "c"],
                &[
                    joint("j1", "fixed", "a", "b", ""),
                    joint(
                        "j2",
                        "revolute",
                        "b",
                        "c",
                        &format!(r#"{LIM}<mimic joint="j1"/>"#),
                    ),
                ],
            ),
            "it is a fixed joint",
        ),
        (
            "<robot name=\"r\">".to_string(),
            "malformed urdf `bad.urdf`",
        ),
        ("not xml at all".to_string(), "malformed urdf `bad.urdf`"),
        ("<robot name=\"r\"></robot>".to_string(), "has no links"),
    ];
    for (text, want) in cases {
        let msg = load_err(&text).to_string();
        assert!(
            msg.contains(want),
            "message `{msg}` lacks `{want}` for\n{text}"
        );
        assert!(!msg.ends_with('.'), "message ends with a period: {msg}");
    }
}

#[test]
fn missing_file_is_an_io_error_naming_it() {
    let err = load_urdf(Path::new("/no/such/robot.urdf"), None).unwrap_err();
    assert!(err.to_string().contains("/no/such/robot.urdf"), "{err}");
}

#[test]
fn mesh_references_resolve_under_the_root_and_escapes_are_refused() {
    let root = test_data("");
    let chain = load_urdf(&test_data("two_link.urdf"), Some(&root)).unwrap();
    let fore = &chain.links()[chain.link_index("fore").unwrap()];
    match &fore.collisions[0].geometry {
        robot_io::Geometry::Mesh { path: Some(p), .. } => {
            assert_eq!(
                p,
                &std::fs::canonicalize(test_data("two_link/meshes/fore.stl")).unwrap()
            );
        }
        other => panic!("expected a resolved mesh, got {other:?}"),
    }
    let dir = tempfile::tempdir().unwrap();
    for reference in [
        "../../../../../../../../etc/passwd",
        "package://p/../../x.stl",
        "/etc/passwd",
    ] {
        let text = format!(
            r#"<robot name="r"><link name="a"><collision><geometry><mesh filename="{reference}"/></geometry></collision></link></robot>"#
        );
        let path = dir.path().join("r.urdf");
        std::fs::write(&path, text).unwrap();
        let err = load_urdf(&path, Some(dir.path())).unwrap_err();
        assert!(
            matches!(err, Error::MeshEscapesRoot { .. }),
            "`{reference}`: {err}"
        );
        assert!(err.to_string().contains(reference), "{err}");
    }
}

// ---------------------------------------------------------------- Jacobians

/// Central differences of FK: angular rows from `log(R(q + h) R(q − h)ᵀ) / 2h`,
/// linear rows from `(p(q + h) − p(q − h)) / 2h`.
fn fd_jacobian(chain: &Chain, q: &[f64], link: usize) -> nalgebra::Matrix6xX<f64> {
    let h = 1e-6;
    let mut jac = nalgebra::Matrix6xX::zeros(q.len());
    for i in 0..q.len() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[i] += h;
        qm[i] -= h;
        let tp = chain.link_pose(&qp, link).unwrap();
        let tm = chain.link_pose(&qm, link).unwrap();
        let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
        let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        for r in 0..3 {
            jac[(r, i)] = w[r];
            jac[(r + 3, i)] = v[r];
        }
    }
    jac
}

#[test]
fn jacobians_match_finite_differences() {
    let panda = robot_io::panda().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for name in [
        "panda_hand_tcp",
        "panda_link4",
        "panda_leftfinger",
        "panda_rightfinger",
        "panda_grasp",
    ] {
        let link = panda.link_index(name).unwrap();
        for _ in 0..10 {
            let q = random_q(&panda, &mut rng);
            let analytic = panda.jacobian(&q, link).unwrap();
            let fd = fd_jacobian(&panda, &q, link);
            let err = (&analytic - &fd).abs().max();
            assert!(
                err < 1e-6,
                "{name}: jacobian differs from finite differences by {err}"
            );
        }
    }
    // Mimic chain: the follower's column is the sum of both joints' contributions.
    let mimic = Chain::from_urdf_str(MIMIC_URDF, "mimic").unwrap();
    let b = mimic.link_index("b").unwrap();
    let analytic = mimic.jacobian(&[0.3], b).unwrap();
    assert!((&analytic - fd_jacobian(&mimic, &[0.3], b)).abs().max() < 1e-8);
    assert!((analytic[(3, 0)] - 1.0).abs() < 1e-14 && (analytic[(4, 0)] + 2.0).abs() < 1e-14);
    // Two-link planar arm, hand-computed: v = ∂tip/∂q.
    let chain = two_link();
    let tip = chain.link_index("tip").unwrap();
    let (q1, q2) = (0.4, 0.9);
    let j = chain.jacobian(&[q1, q2], tip).unwrap();
    let expect = [
        [
            -0.5 * q1.sin() - 0.3 * (q1 + q2).sin(),
            -0.3 * (q1 + q2).sin(),
        ],
        [
            0.5 * q1.cos() + 0.3 * (q1 + q2).cos(),
            0.3 * (q1 + q2).cos(),
        ],
    ];
    for c in 0..2 {
        assert!((j[(3, c)] - expect[0][c]).abs() < 1e-12);
        assert!((j[(4, c)] - expect[1][c]).abs() < 1e-12);
        assert!((j[(2, c)] - 1.0).abs() < 1e-12); // ω_z = 1 for both joints
    }
}

// ---------------------------------------------------------------- inverse kinematics

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        (a.rotation * b.rotation.inverse()).angle(),
    )
}

#[test]
fn fk_ik_fk_round_trips_on_the_panda() {
    let chain = robot_io::panda_arm(0.04).unwrap();
    let tcp = chain.link_index(robot_io::PANDA_TCP_LINK).unwrap();
    let config = robot_io::IkConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let seed = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let trials = 40;
    let mut successes = 0;
    for _ in 0..trials {
        let q_true = random_q(&chain, &mut rng);
        let target = chain.link_pose(&q_true, tcp).unwrap();
        let sol = robot_io::ik(&chain, tcp, &target, &seed, &config, &mut rng).unwrap();
        // Checked by FK, independently of the solver's own residual.
        let reached = chain.link_pose(sol.q.as_slice(), tcp).unwrap();
        let (dp, dr) = pose_error(&reached, &target);
        assert!((dp - sol.position_error_m).abs() < 1e-9);
        assert!((dr - sol.rotation_error_rad).abs() < 1e-6);
        if sol.success {
            successes += 1;
            assert!(
                dp <= 1e-5 && dr <= 1e-4,
                "success reported with errors {dp} m, {dr} rad"
            );
        }
        for (v, l) in sol.q.iter().zip(chain.limits()) {
            assert!(*v >= l.lower && *v <= l.upper, "solution outside limits");
        }
    }
    eprintln!("round trips: {successes}/{trials} solved");
    assert!(
        successes >= trials - 1,
        "only {successes}/{trials} reachable poses solved"
    );
}

#[test]
fn ik_reports_failure_for_unreachable_targets_and_handles_position_only() {
    let chain = robot_io::panda_arm(0.04).unwrap();
    let tcp = chain.link_index(robot_io::PANDA_TCP_LINK).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let seed = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let far = Isometry3::translation(2.0, 0.0, 0.5);
    let config = robot_io::IkConfig {
        restarts: 3,
        ..Default::default()
    };
    let sol = robot_io::ik(&chain, tcp, &far, &seed, &config, &mut rng).unwrap();
    assert!(!sol.success);
    // The Panda reaches about 0.855 m from the shoulder (at z = 0.333): at least 1 m short.
    assert!(sol.position_error_m > 1.0, "{}", sol.position_error_m);
    assert_eq!(sol.attempts, 4);
    // Position only: any orientation will do.
    let config = robot_io::IkConfig {
        position_only: true,
        ..Default::default()
    };
    let target = Isometry3::translation(0.4, 0.2, 0.3);
    let sol = robot_io::ik(&chain, tcp, &target, &seed, &config, &mut rng).unwrap();
    assert!(sol.success);
    let p = chain
        .link_pose(sol.q.as_slice(), tcp)
        .unwrap()
        .translation
        .vector;
    assert!((p - Vector3::new(0.4, 0.2, 0.3)).norm() < 1e-5);
    // Bad inputs.
    let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        robot_io::ik(&chain, tcp, &nan, &seed, &config, &mut rng),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        robot_io::ik(&chain, tcp, &target, &seed[..3], &config, &mut rng),
        Err(Error::Length { .. })
    ));
}

/// Minimum-jerk interpolation `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` between two poses.
fn min_jerk_path(a: &Isometry3<f64>, b: &Isometry3<f64>, steps: usize) -> Vec<Isometry3<f64>> {
    (0..steps)
        .map(|i| {
            let t = i as f64 / (steps - 1) as f64;
            let s = 10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5);
            a.lerp_slerp(b, s)
        })
        .collect()
}

#[test]
fn ik_path_follows_a_minimum_jerk_cartesian_path_continuously() {
    let chain = robot_io::panda_arm(0.04).unwrap();
    let grasp = chain.link_index(robot_io::PANDA_GRASP_LINK).unwrap();
    let q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let start = chain.link_pose(&q0, grasp).unwrap();
    let goal = Isometry3::from_parts(
        (start.translation.vector + Vector3::new(0.1, 0.2, -0.15)).into(),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.3, 0.5) * start.rotation,
    );
    let targets = min_jerk_path(&start, &goal, 100);
    let traj = robot_io::ik_path(&chain, grasp, &targets, &q0, &Default::default()).unwrap();
    assert_eq!(traj.len(), 100);
    for (q, target) in traj.iter().zip(&targets) {
        let (dp, dr) = pose_error(&chain.link_pose(q.as_slice(), grasp).unwrap(), target);
        assert!(dp < 1e-5 && dr < 1e-4);
    }
    let largest_jump = traj
        .windows(2)
        .map(|w| (&w[1] - &w[0]).amax())
        .fold(0.0, f64::max);
    assert!(largest_jump < 0.1, "largest joint jump {largest_jump} rad");
    // An unreachable step is reported with its index.
    let mut bad = targets.clone();
    bad[42] = Isometry3::translation(3.0, 0.0, 0.0);
    match robot_io::ik_path(&chain, grasp, &bad, &q0, &Default::default()) {
        Err(Error::IkPath { step, steps, .. }) => assert_eq!((step, steps), (42, 100)),
        other => panic!("expected IkPath error, got {other:?}"),
    }
}

// ---------------------------------------------------------------- collision meshes

#[test]
fn collision_meshes_load_through_sdf_data() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("meshes")).unwrap();
    let cube = sdf_data::TriangleMesh::cuboid(Vector3::new(0.5, 0.5, 0.5));
    sdf_data::write_mesh(&dir.path().join("meshes/cube.obj"), &cube).unwrap();
    let text = r#"<robot name="r"><link name="a"><collision><origin xyz="0 0 1" rpy="0 0 0"/>
        <geometry><mesh filename="package://r/meshes/cube.obj" scale="0.1 0.2 0.3"/></geometry>
        </collision></link></robot>"#;
    let path = dir.path().join("r.urdf");
    std::fs::write(&path, text).unwrap();
    // Unresolved meshes cannot be loaded.
    assert!(load_urdf(&path, None).unwrap().collision_meshes().is_err());
    let chain = load_urdf(&path, Some(dir.path())).unwrap();
    let meshes = chain.collision_meshes().unwrap();
    assert_eq!(meshes.len(), 1);
    let (lo, hi) = meshes[0].mesh.bounding_box().unwrap();
    assert!(
        (hi - lo - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-6,
        "{lo} {hi}"
    );
    assert!((meshes[0].link_from_shape.translation.vector.z - 1.0).abs() < 1e-15);
    // A file that is not a mesh is reported with its path.
    std::fs::write(dir.path().join("meshes/cube.obj"), b"garbage").unwrap();
    let err = chain.collision_meshes().unwrap_err();
    assert!(err.to_string().contains("cube.obj"), "{err}");
}

// ---------------------------------------------------------------- gripper

fn sorted_corners(corners: impl IntoIterator<Item = nalgebra::Point3<f64>>) -> Vec<[i64; 3]> {
    // Rounded to 1e-9 m so that the comparison is a set comparison.
    let mut v: Vec<[i64; 3]> = corners
        .into_iter()
        .map(|p| [p.x, p.y, p.z].map(|c| (c * 1e9).round() as i64))
        .collect();
    v.sort();
    v
}

#[test]
fn panda_gripper_model_matches_the_urdf_collision_boxes() {
    let chain = robot_io::panda().unwrap();
    let gripper = robot_io::ParallelJawGripper::panda();
    let grasp = chain.link_index(robot_io::PANDA_GRASP_LINK).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for travel in [0.0, 0.013, 0.04] {
        let mut q = random_q(&chain, &mut rng);
        q[7] = travel;
        let poses = chain.fk(&q).unwrap();
        let grasp_from_base = poses[grasp].inverse();
        let urdf_box_corners = |link: &str| {
            let k = chain.link_index(link).unwrap();
            let shape = &chain.links()[k].collisions[0];
            let robot_io::Geometry::Box { half_extents: h } = shape.geometry else {
                panic!("{link} should have a box");
            };
            let grasp_from_shape = grasp_from_base * poses[k] * shape.link_from_shape;
            let mut corners = Vec::new();
            for i in 0..8 {
                let s = |bit: usize| if i & (1 << bit) != 0 { 1.0 } else { -1.0 };
                corners.push(
                    grasp_from_shape * nalgebra::Point3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z),
                );
            }
            sorted_corners(corners)
        };
        let [left, right] = gripper.fingers(2.0 * travel);
        assert_eq!(
            urdf_box_corners("panda_leftfinger"),
            sorted_corners(left.corners())
        );
        assert_eq!(
            urdf_box_corners("panda_rightfinger"),
            sorted_corners(right.corners())
        );
        assert_eq!(
            urdf_box_corners("panda_hand"),
            sorted_corners(gripper.palm[0].corners())
        );
        // Inner finger faces at z = ±opening/2.
        let inner = left.grasp_from_box.translation.z - left.half_extents.z;
        assert!((inner - travel).abs() < 1e-12);
    }
}

#[test]
fn gripper_point_checks_classify_hand_placed_points() {
    let gripper = robot_io::ParallelJawGripper::panda();
    let world_from_grasp =
        Isometry3::new(Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.4, -1.1, 0.7));
    let opening = 0.06;
    let cx = gripper.finger_center_x;
    // (point in the grasp frame, collides, in closing region)
    let cases = [
        (nalgebra::Point3::new(cx, 0.0, 0.0), false, true), // between the fingers
        (nalgebra::Point3::new(0.0, 0.0, 0.029), false, true), // just inside the left face
        (nalgebra::Point3::new(cx, 0.0, 0.035), true, false), // in the left finger
        (nalgebra::Point3::new(cx, 0.005, -0.04), true, false), // in the right finger
        (nalgebra::Point3::new(-0.07, 0.0, 0.0), true, false), // in the palm
        (nalgebra::Point3::new(0.05, 0.0, 0.0), false, false), // ahead of the fingertips
        (nalgebra::Point3::new(cx, 0.02, 0.0), false, false), // beside the fingers (y)
        (nalgebra::Point3::new(-0.2, 0.0, 0.0), false, false), // behind the hand
    ];
    let points: Vec<_> = cases.iter().map(|(p, ..)| world_from_grasp * p).collect();
    let hits =
        robot_io::colliding_points(&gripper, &world_from_grasp, opening, &points, 0.0).unwrap();
    let inside =
        robot_io::closing_region_points(&gripper, &world_from_grasp, opening, &points).unwrap();
    for (i, (p, collides, closing)) in cases.iter().enumerate() {
        assert_eq!(hits.contains(&i), *collides, "collision of {p}");
        assert_eq!(inside.contains(&i), *closing, "closing region of {p}");
    }
    assert!(
        robot_io::collides_with_points(&gripper, &world_from_grasp, opening, &points, 0.0).unwrap()
    );
    // A margin of 2 mm makes the point 1 mm inside the left face (z = 0.029, face at 0.03) collide.
    let near = [world_from_grasp * nalgebra::Point3::new(cx, 0.0, 0.029)];
    assert!(
        !robot_io::collides_with_points(&gripper, &world_from_grasp, opening, &near, 0.0).unwrap()
    );
    assert!(
        robot_io::collides_with_points(&gripper, &world_from_grasp, opening, &near, 0.002).unwrap()
    );
    assert!(matches!(
        robot_io::colliding_points(&gripper, &world_from_grasp, 0.2, &points, 0.0),
        Err(Error::BadOpening { .. })
    ));
}

#[test]
fn gripper_point_collisions_agree_with_parry_containment() {
    use parry3d_f64::query::PointQuery;
    let gripper = robot_io::ParallelJawGripper::panda();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let world_from_grasp =
        Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.3, 0.8, 2.0));
    let points: Vec<_> = (0..4000)
        .map(|_| {
            world_from_grasp
                * nalgebra::Point3::new(
                    rng.random_range(-0.15..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.12..0.12),
                )
        })
        .collect();
    let opening = 0.05;
    let hits =
        robot_io::colliding_points(&gripper, &world_from_grasp, opening, &points, 0.0).unwrap();
    let boxes = gripper.collision_boxes(opening);
    let brute: Vec<usize> = (0..points.len())
        .filter(|&i| {
            boxes.iter().any(|b| {
                parry3d_f64::shape::Cuboid::new(b.half_extents)
                    .contains_point(&(world_from_grasp * b.grasp_from_box), &points[i])
            })
        })
        .collect();
    assert!(!brute.is_empty());
    assert_eq!(hits, brute);
}

#[test]
fn gripper_mesh_collisions() {
    let gripper = robot_io::ParallelJawGripper::panda();
    // A 4 cm cube at the world origin, the grasp frame centred on it.
    let cube = sdf_data::TriangleMesh::cuboid(Vector3::new(0.02, 0.02, 0.02));
    let collider = robot_io::MeshCollider::new(&cube).unwrap();
    assert!(collider.is_solid());
    let at_cube = Isometry3::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 0.3));
    let check = |pose: &Isometry3<f64>, opening: f64| {
        robot_io::collides_with_mesh(&gripper, pose, opening, &collider, 0.0).unwrap()
    };
    assert!(!check(&at_cube, 0.08), "an 8 cm opening clears a 4 cm cube");
    assert!(check(&at_cube, 0.03), "a 3 cm opening hits a 4 cm cube");
    assert!(
        !check(&Isometry3::translation(0.5, 0.0, 0.0), 0.03),
        "far away"
    );
    // Pushed in too far along the approach: the palm hits the cube.
    assert!(check(&Isometry3::translation(0.06, 0.0, 0.0), 0.08));
    // Wholly inside a large solid: no surface crossing, still a collision.
    let big =
        robot_io::MeshCollider::new(&sdf_data::TriangleMesh::cuboid(Vector3::new(1.0, 1.0, 1.0)))
            .unwrap();
    assert!(robot_io::collides_with_mesh(&gripper, &at_cube, 0.08, &big, 0.0).unwrap());
    // Margin: 8 cm opening around a 7.8 cm cube is clear without margin, not with 2 mm.
    let snug = robot_io::MeshCollider::new(&sdf_data::TriangleMesh::cuboid(Vector3::new(
        0.01, 0.01, 0.039,
    )))
    .unwrap();
    assert!(
        !robot_io::collides_with_mesh(&gripper, &Isometry3::identity(), 0.08, &snug, 0.0).unwrap()
    );
    assert!(
        robot_io::collides_with_mesh(&gripper, &Isometry3::identity(), 0.08, &snug, 0.002).unwrap()
    );
}

// ---------------------------------------------------------------- bounded inputs (issue 18)

/// A planar chain of `n` revolute joints about z, each `step_m` along the parent's x axis.
fn long_chain_urdf(n: usize, step_m: f64) -> String {
    let mut text = String::with_capacity(n * 260);
    text.push_str("<robot name=\"long\">\n<link name=\"l0\"/>\n");
    for k in 1..=n {
        text.push_str(&format!(
            "<link name=\"l{k}\"/>\n<joint name=\"j{k}\" type=\"revolute\">\n<origin xyz=\"{step_m} 0 0\" rpy=\"0 0 0\"/>\n<parent link=\"l{}\"/>\n<child link=\"l{k}\"/>\n<axis xyz=\"0 0 1\"/>\n<limit lower=\"-3\" upper=\"3\" effort=\"1\" velocity=\"1\"/>\n</joint>\n",
            k - 1
        ));
    }
    text.push_str("</robot>\n");
    text
}

/// `l Σ_{m<k} (cos m a, sin m a)`, the origin of link `k` of [`long_chain_urdf`] with every
/// joint at `a`, in closed form (a geometric series).
fn long_chain_origin(k: usize, l: f64, a: f64) -> Vector3<f64> {
    let k = k as f64;
    let r = l * (k * a / 2.0).sin() / (a / 2.0).sin();
    let phase = (k - 1.0) * a / 2.0;
    Vector3::new(r * phase.cos(), r * phase.sin(), 0.0)
}

#[test]
fn a_50k_link_chain_loads_in_linear_memory_with_closed_form_fk_and_jacobian() {
    let (n, l, a) = (50_000, 1e-3, 1e-4);
    let chain = Chain::from_urdf_str(&long_chain_urdf(n, l), "long.urdf").unwrap();
    assert_eq!((chain.num_links(), chain.dof()), (n + 1, n));
    // Ancestor lists would hold n (n + 1) / 2 ≈ 1.25e9 indices (10 GB); parent indices are a
    // few hundred bytes per link.
    let bytes = chain.heap_bytes();
    assert!(bytes < 1024 * (n + 1), "{bytes} bytes for {} links", n + 1);
    let q = vec![a; n];
    let tip = n;
    let truth = long_chain_origin(n, l, a);
    let frames = chain.fk(&q).unwrap();
    let one = chain.link_pose(&q, tip).unwrap();
    for pose in [&frames[tip], &one] {
        assert!(
            (pose.translation.vector - truth).norm() < 1e-9,
            "{} vs {truth}",
            pose.translation.vector
        );
        let angle = pose.rotation.angle();
        let want = (n as f64 * a).rem_euclid(2.0 * PI);
        assert!((angle - want.min(2.0 * PI - want)).abs() < 1e-9, "{angle}");
    }
    for mid in [1, n / 3, n - 1] {
        let want = long_chain_origin(mid, l, a);
        assert!((frames[mid].translation.vector - want).norm() < 1e-9);
    }
    // Column i of the tip's Jacobian: [z; z × (o_tip − p_i)] with p_i the origin of link i.
    let jac = chain.jacobian(&q, tip).unwrap();
    for i in [0, n / 2, n - 1] {
        let p = long_chain_origin(i + 1, l, a);
        let v = Vector3::z().cross(&(truth - p));
        let col = jac.column(i);
        assert!((col[2] - 1.0).abs() < 1e-12 && col[0].abs() < 1e-12 && col[1].abs() < 1e-12);
        assert!(
            (Vector3::new(col[3], col[4], col[5]) - v).norm() < 1e-9,
            "column {i}"
        );
    }
    assert_eq!(
        chain.joints_moving(tip).unwrap(),
        (0..n).collect::<Vec<_>>()
    );
    assert_eq!(chain.joints_moving(n / 2).unwrap().len(), n / 2);
}

/// Runs `f` on a thread and fails the test if it has not returned within a minute, so that a
/// solver that loops forever is a failure, not a hung test run.
fn within_a_minute<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(std::time::Duration::from_secs(60))
        .expect("did not return within 60 s (an unbounded loop)")
}

#[test]
fn ik_refuses_zero_negative_and_non_finite_damping_instead_of_looping() {
    for damping in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e7] {
        let result = within_a_minute(move || {
            let chain = robot_io::panda_arm(0.04).unwrap();
            let tcp = chain.link_index(robot_io::PANDA_TCP_LINK).unwrap();
            let seed = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
            let far = Isometry3::translation(2.0, 0.0, 0.5);
            let config = robot_io::IkConfig {
                initial_damping: damping,
                ..Default::default()
            };
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let single = robot_io::ik(&chain, tcp, &far, &seed, &config, &mut rng);
            let path = robot_io::ik_path(&chain, tcp, &[far], &seed, &config);
            (single.map(|s| s.success), path.map(|p| p.len()))
        });
        for r in [result.0.map(|_| ()), result.1.map(|_| ())] {
            let err = r.expect_err("a bad damping must be refused");
            assert!(
                matches!(
                    err,
                    Error::BadIkConfig {
                        field: "initial_damping",
                        ..
                    }
                ),
                "{err}"
            );
            assert!(err.to_string().contains("initial_damping"), "{err}");
        }
    }
}

#[test]
fn ik_config_bounds_every_loop() {
    let base = robot_io::IkConfig::default();
    base.validate().unwrap();
    let cases: Vec<(robot_io::IkConfig, &str)> = vec![
        (
            robot_io::IkConfig {
                max_iterations: robot_io::MAX_IK_ITERATIONS + 1,
                ..base.clone()
            },
            "max_iterations",
        ),
        (
            robot_io::IkConfig {
                restarts: robot_io::MAX_IK_RESTARTS + 1,
                ..base.clone()
            },
            "restarts",
        ),
        (
            robot_io::IkConfig {
                max_iterations: robot_io::MAX_IK_ITERATIONS,
                restarts: robot_io::MAX_IK_RESTARTS,
                ..base.clone()
            },
            "max_iterations",
        ),
        (
            robot_io::IkConfig {
                max_step: 0.0,
                ..base.clone()
            },
            "max_step",
        ),
        (
            robot_io::IkConfig {
                max_joint_jump: f64::NAN,
                ..base.clone()
            },
            "max_joint_jump",
        ),
        (
            robot_io::IkConfig {
                position_tolerance_m: -1e-5,
                ..base.clone()
            },
            "position_tolerance_m",
        ),
        (
            robot_io::IkConfig {
                orientation_weight: f64::INFINITY,
                ..base.clone()
            },
            "orientation_weight",
        ),
    ];
    for (config, field) in cases {
        match config.validate() {
            Err(Error::BadIkConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: expected BadIkConfig, got {other:?}"),
        }
    }
    // The smallest positive damping is valid; growing it tenfold per rejection would take 306
    // rejections to pass 1e6, more than the loop's cap: the solve still ends, unsuccessful.
    let sol = within_a_minute(|| {
        let chain = robot_io::panda_arm(0.04).unwrap();
        let tcp = chain.link_index(robot_io::PANDA_TCP_LINK).unwrap();
        let seed = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
        let config = robot_io::IkConfig {
            initial_damping: 1e-300,
            restarts: 2,
            ..Default::default()
        };
        let far = Isometry3::translation(2.0, 0.0, 0.5);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        robot_io::ik(&chain, tcp, &far, &seed, &config, &mut rng).unwrap()
    });
    assert!(!sol.success);
    assert!(sol.position_error_m.is_finite() && sol.position_error_m > 1.0);
    assert!(sol.iterations <= 3 * 150 && sol.attempts == 3);
}

/// Two prismatic joints along x with limits of ±1e308 m.
fn huge_prismatic_urdf() -> String {
    let lim = r#"<axis xyz="1 0 0"/><limit lower="-1e308" upper="1e308" effort="1" velocity="1"/>"#;
    robot(
        &["a", "b", "c"],
        &[
            joint("p1", "prismatic", "a", "b", lim),
            joint("p2", "prismatic", "b", "c", lim),
        ],
    )
}

#[test]
fn ik_never_returns_a_non_finite_residual_and_restarts_survive_huge_limits() {
    let chain = Chain::from_urdf_str(&huge_prismatic_urdf(), "huge.urdf").unwrap();
    let c = chain.link_index("c").unwrap();
    let target = Isometry3::translation(0.5, 0.0, 0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // From 1e308 + 1e308 = inf the residual is infinite: an error, not a number turned `null`.
    let no_restarts = robot_io::IkConfig {
        restarts: 0,
        ..Default::default()
    };
    let err = robot_io::ik(&chain, c, &target, &[1e308, 1e308], &no_restarts, &mut rng)
        .expect_err("an infinite residual must be an error");
    assert!(matches!(err, Error::IkResidual { .. }), "{err}");
    // Random restarts draw within limits whose width overflows; an orientation that prismatic
    // joints cannot reach makes every attempt fail.
    let turned = Isometry3::new(Vector3::zeros(), Vector3::new(0.0, 0.0, 1.0));
    let config = robot_io::IkConfig {
        restarts: 5,
        ..Default::default()
    };
    let sol = robot_io::ik(&chain, c, &turned, &[0.0, 0.0], &config, &mut rng).unwrap();
    assert!(!sol.success && sol.attempts == 6);
    assert!(sol.position_error_m.is_finite() && sol.rotation_error_rad.is_finite());
    assert!((sol.rotation_error_rad - 1.0).abs() < 1e-9);
}

#[test]
fn limit_violations_name_the_joint_the_value_and_the_urdf_limits() {
    let chain = two_link();
    // two_link.urdf: shoulder revolute [-3.1, 3.1], elbow continuous.
    assert!(chain.limit_violations(&[3.1, 100.0]).unwrap().is_empty());
    assert!(chain.limit_violations(&[-3.1, -100.0]).unwrap().is_empty());
    let v = chain.limit_violations(&[3.2, 0.0]).unwrap();
    assert_eq!(v.len(), 1);
    assert_eq!(
        (
            v[0].index,
            v[0].joint.as_str(),
            v[0].value,
            v[0].lower,
            v[0].upper
        ),
        (0, "shoulder", 3.2, -3.1, 3.1)
    );
    let msg = v[0].to_string();
    assert!(
        msg.contains("shoulder") && msg.contains("3.2") && msg.contains("[-3.1, 3.1]"),
        "{msg}"
    );
    let panda = robot_io::panda().unwrap();
    let mut q = vec![0.0; panda.dof()];
    q[3] = 0.5; // panda_joint4 is limited to [-3.0718, -0.0698].
    q[7] = 0.2; // the finger travel is limited to [0, 0.04].
    let names: Vec<String> = panda
        .limit_violations(&q)
        .unwrap()
        .into_iter()
        .map(|v| v.joint)
        .collect();
    assert_eq!(names, ["panda_joint4", "panda_finger_joint1"]);
    assert!(matches!(
        chain.limit_violations(&[0.0]),
        Err(Error::Length { .. })
    ));
}

#[test]
fn a_mesh_reference_to_a_folder_is_refused_naming_the_link_and_the_path() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("meshes/base.stl")).unwrap();
    for reference in ["meshes", "meshes/base.stl", "package://p/meshes", "."] {
        let text = format!(
            r#"<robot name="r"><link name="base_link"><collision><geometry><mesh filename="{reference}"/></geometry></collision></link></robot>"#
        );
        let path = dir.path().join("r.urdf");
        std::fs::write(&path, text).unwrap();
        let err = load_urdf(&path, Some(dir.path())).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, Error::MeshNotAFile { .. }),
            "`{reference}`: {msg}"
        );
        assert!(
            msg.contains("base_link")
                && msg.contains(reference)
                && msg.contains("not a regular file"),
            "{msg}"
        );
    }
}

#[test]
fn a_typo_in_the_first_csv_row_is_an_error_not_a_header() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("q.csv");
    for (text, expected, field) in [
        ("0.1x,0.2\n0.3,0.4\n", None, "field 1 `0.1x`"),
        ("O.1,0.2\n0.3,0.4\n", None, "field 1 `O.1`"),
        ("0.1,0.2y\n0.3,0.4\n", None, "field 2 `0.2y`"),
        (
            "0.1x,0.2\n0.3,0.4\n",
            Some(["shoulder", "elbow"]),
            "field 1 `0.1x`",
        ),
        ("time,0.2\n", None, "field 2 `0.2`"),
        (
            "shoulder,elbw\n0.3,0.4\n",
            Some(["shoulder", "elbow"]),
            "expected [\"shoulder\", \"elbow\"]",
        ),
    ] {
        std::fs::write(&path, text).unwrap();
        let expected = expected.as_ref().map(|e| e.as_slice());
        let err = robot_io::read_joint_csv(&path, expected).unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Csv { line: 1, .. }), "{text:?}: {msg}");
        assert!(
            msg.contains(field) && msg.contains("q.csv"),
            "{text:?}: {msg}"
        );
    }
    // Real headers: joint names, optionally after a time column.
    for (text, time) in [
        ("shoulder,elbow\n0.1,0.2\n", false),
        ("t,shoulder,elbow\n0,0.1,0.2\n", true),
        ("time, shoulder , elbow\n0,0.1,0.2\n", true),
        ("# recorded\n\n  \ntime_s,shoulder,elbow\n0,0.1,0.2\n", true),
    ] {
        std::fs::write(&path, text).unwrap();
        let csv = robot_io::read_joint_csv(&path, Some(&["shoulder", "elbow"])).unwrap();
        assert_eq!(csv.rows, vec![vec![0.1, 0.2]], "{text:?}");
        assert_eq!(csv.times_s.is_some(), time, "{text:?}");
        assert_eq!(csv.joint_names.unwrap(), ["shoulder", "elbow"]);
    }
    // Without a list of names, names that look like names are a header; a repeated one is not.
    std::fs::write(&path, "a,b\n1,2\n").unwrap();
    assert_eq!(
        robot_io::read_joint_csv(&path, None).unwrap().rows,
        vec![vec![1.0, 2.0]]
    );
    std::fs::write(&path, "a,a\n1,2\n").unwrap();
    let msg = robot_io::read_joint_csv(&path, None)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("field 2") && msg.contains("second time"),
        "{msg}"
    );
}

#[test]
fn joint_csv_round_trips_exactly_through_the_writer() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.csv");
    let names = ["j,1", "j\"2", "j3"];
    let times = [0.0, 0.1, 1.0 / 3.0];
    let rows = vec![
        vec![0.1, -2.5e-17, PI],
        vec![1e300, -0.0, 5e-324],
        vec![1.0 / 3.0, 2.0 / 3.0, -1.0],
    ];
    robot_io::write_joint_csv(&path, &names, Some(&times), &rows).unwrap();
    let back = robot_io::read_joint_csv(&path, Some(&names)).unwrap();
    assert_eq!(back.rows, rows);
    assert_eq!(back.times_s.unwrap(), times);
    assert!(matches!(
        robot_io::write_joint_csv(&path, &names, Some(&times[..2]), &rows),
        Err(Error::Length { .. })
    ));
}

#[test]
fn readers_refuse_files_over_their_documented_size_limits_with_the_size() {
    let dir = tempfile::tempdir().unwrap();
    // Sparse files: the size is what matters, no data is written.
    let sparse = |name: &str, len: u64| {
        let path = dir.path().join(name);
        std::fs::File::create(&path).unwrap().set_len(len).unwrap();
        path
    };
    let grasp = sparse("g.json", robot_io::MAX_GRASP_FILE_BYTES + 1);
    let csv = sparse("q.csv", robot_io::MAX_JOINT_CSV_BYTES + 1);
    let json = sparse("t.json", robot_io::MAX_JSON_BYTES + 1);
    let urdf = sparse("r.urdf", robot_io::MAX_URDF_BYTES + 1);
    let results = [
        (
            robot_io::read_grasp_file(&grasp).map(|_| ()),
            robot_io::MAX_GRASP_FILE_BYTES,
        ),
        (
            robot_io::read_joint_csv(&csv, None).map(|_| ()),
            robot_io::MAX_JOINT_CSV_BYTES,
        ),
        (
            robot_io::read_trajectory_json(&json).map(|_| ()),
            robot_io::MAX_JSON_BYTES,
        ),
        (load_urdf(&urdf, None).map(|_| ()), robot_io::MAX_URDF_BYTES),
    ];
    for (result, limit) in results {
        let err = result.unwrap_err();
        match &err {
            Error::TooLarge {
                bytes, limit: l, ..
            } => {
                assert_eq!((*bytes, *l), (limit + 1, limit));
            }
            other => panic!("expected TooLarge, got {other}"),
        }
        assert!(err.to_string().contains(&(limit + 1).to_string()), "{err}");
    }
}
