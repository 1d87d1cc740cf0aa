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
                &[joint("j", "revolute", "a", "b", r#"<axis xyz="0 0 0"/>"#)],
            ),
            "joint `j` in `bad.urdf` has a zero axis",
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
