"""Forward and inverse kinematics of a two-link arm whose URDF the test writes, against the
hand-computed planar formulas."""

import math

import numpy as np
import pytest

import nf_robotics as nr

L1, L2, H = 0.5, 0.3, 0.1

URDF = f"""<?xml version="1.0"?>
<robot name="two_link_py">
  <link name="base"/>
  <link name="upper"/>
  <link name="fore"/>
  <link name="tip"/>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 {H}" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10" velocity="2"/>
  </joint>
  <joint name="elbow" type="revolute">
    <origin xyz="{L1} 0 0" rpy="0 0 0"/>
    <parent link="upper"/>
    <child link="fore"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="10" velocity="2"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <origin xyz="{L2} 0 0" rpy="0 0 0"/>
    <parent link="fore"/>
    <child link="tip"/>
  </joint>
</robot>
"""


@pytest.fixture()
def urdf(tmp_path):
    path = tmp_path / "two_link.urdf"
    path.write_text(URDF)
    return path


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def tip_by_hand(q1, q2):
    """base_from_tip of the planar arm."""
    m = np.eye(4)
    m[:3, :3] = rot_z(q1 + q2)
    m[:3, 3] = [L1 * math.cos(q1) + L2 * math.cos(q1 + q2),
                L1 * math.sin(q1) + L2 * math.sin(q1 + q2), H]
    return m


QS = np.array([[0.0, 0.0], [0.3, -0.7], [1.2, 0.9], [-2.0, 2.5], [math.pi / 2, -math.pi / 2]])


def test_names(urdf):
    assert nr.joint_names(urdf) == ["shoulder", "elbow"]
    assert nr.link_names(str(urdf)) == ["base", "upper", "fore", "tip"]


def test_forward_kinematics_matches_the_hand_computed_arm(urdf):
    poses = nr.forward_kinematics(urdf, QS)
    assert set(poses) == {"base", "upper", "fore", "tip"}
    assert poses["tip"].shape == (len(QS), 4, 4) and poses["tip"].dtype == np.float64
    for i, (q1, q2) in enumerate(QS):
        np.testing.assert_allclose(poses["tip"][i], tip_by_hand(q1, q2), atol=1e-12)
        np.testing.assert_allclose(poses["base"][i], np.eye(4), atol=0)
        fore = np.eye(4)
        fore[:3, :3] = rot_z(q1 + q2)
        fore[:3, 3] = [L1 * math.cos(q1), L1 * math.sin(q1), H]
        np.testing.assert_allclose(poses["fore"][i], fore, atol=1e-12)


def test_root_expresses_poses_in_another_link(urdf):
    q1, q2 = 0.4, 1.1
    poses = nr.forward_kinematics(urdf, [q1, q2], root="upper")
    # upper_from_tip: the elbow at (L1, 0, 0) rotated by q2, then L2 along the forearm.
    expected = np.eye(4)
    expected[:3, :3] = rot_z(q2)
    expected[:3, 3] = [L1 + L2 * math.cos(q2), L2 * math.sin(q2), 0.0]
    assert poses["tip"].shape == (1, 4, 4)
    np.testing.assert_allclose(poses["tip"][0], expected, atol=1e-12)
    np.testing.assert_allclose(poses["upper"][0], np.eye(4), atol=1e-12)


def test_inverse_kinematics_reaches_hand_computed_targets(urdf):
    for q1, q2 in [(0.3, -0.7), (1.2, 0.9)]:
        target = tip_by_hand(q1, q2)
        sol = nr.inverse_kinematics(urdf, "tip", target, rng_seed=1)
        assert sol["success"], sol
        reached = tip_by_hand(*sol["q"])
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-4
        assert sol["position_error_m"] < 1e-4
    many = nr.inverse_kinematics(urdf, "tip", np.stack([tip_by_hand(*q) for q in QS[1:3]]))
    assert many["q"].shape == (2, 2) and many["success"].all()


def test_inverse_kinematics_along_a_path(urdf):
    qs = np.stack([np.linspace(0.2, 0.6, 6), np.linspace(-0.5, -0.9, 6)], axis=1)
    targets = np.stack([tip_by_hand(*q) for q in qs])
    sol = nr.inverse_kinematics(urdf, "tip", targets, seed=qs[0], path=True)
    for q, t in zip(sol["q"], targets):
        np.testing.assert_allclose(tip_by_hand(*q)[:3, 3], t[:3, 3], atol=1e-4)


def test_bad_kinematics_inputs(urdf, tmp_path):
    with pytest.raises(ValueError, match=r"\(m, 2\)"):
        nr.forward_kinematics(urdf, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        nr.forward_kinematics(urdf, [0.0, np.inf])
    with pytest.raises(nr.NfRoboticsError, match="nowhere"):
        nr.forward_kinematics(urdf, [0.0, 0.0], root="nowhere")
    with pytest.raises(nr.NfRoboticsError, match="wrist"):
        nr.inverse_kinematics(urdf, "wrist", np.eye(4))
    with pytest.raises(ValueError, match="rigid"):
        nr.inverse_kinematics(urdf, "tip", np.full((4, 4), 2.0))
    with pytest.raises(FileNotFoundError, match="missing.urdf"):
        nr.joint_names(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text(URDF.replace('xyz="0 0 0.1"', 'xyz="0 0 nan"'))
    with pytest.raises(nr.NfRoboticsError, match="broken.urdf"):
        nr.joint_names(broken)
