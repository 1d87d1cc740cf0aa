"""Grasp transfer through the package: a handle model (trained by `cargo xtask train
grasp-transfer --preset quick`) transferred onto a partial view, rendered here, of a held-out
procedural mug whose handle frame is known from the generator (`gen-data grasp-transfer`)."""

import json
import math

import numpy as np
import pytest

import nf_robotics as nr


def quat_to_matrix(x, y, z, w):
    """Rotation matrix of a unit quaternion, written out (independent of the package)."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def first_test_mug(data):
    manifest = json.loads((data / "manifest.json").read_text())
    entry = next(p for p in manifest["test"]["handle"] if "/mug" in p or p.startswith("test/mug"))
    meta_path = data / entry
    return meta_path, json.loads(meta_path.read_text())


def partial_view(meta, meta_path, seed=0):
    """The protocol's three views of the placed mug, rendered by the package."""
    proto = meta["view_protocol"]
    world_from_object = np.array(meta["world_from_object"]["matrix"])
    v, f = nr.load_mesh(meta_path.parent / meta["mesh"])
    v_world = v @ world_from_object[:3, :3].T + world_from_object[:3, 3]
    centre = world_from_object[:3, 3] + [0.0, 0.0, proto["look_at_height_m"]]
    clouds = []
    for k in range(proto["views"]):
        a = 2 * math.pi * k / proto["views"]
        eye = centre + [proto["eye_radius_m"] * math.cos(a), proto["eye_radius_m"] * math.sin(a),
                        proto["eye_height_m"]]
        clouds.append(nr.render_partial_view(
            (v_world, f), eye, centre, fov_deg=proto["fov_y_deg"], width=proto["resolution"],
            height=proto["resolution"], noise_sigma=proto["noise_sigma_m"], seed=seed + k))
    cloud = np.concatenate(clouds)
    return cloud[cloud[:, 2] > proto["remove_below_m"]]


def test_transfer_from_a_perturbed_candidate_lands_on_the_handle(grasp_data):
    meta_path, meta = first_test_mug(grasp_data / "data")
    truth = np.array(meta["parts_world"]["handle"]["matrix"])
    cloud = partial_view(meta, meta_path)
    assert len(cloud) > 1000
    # The candidate: the true handle frame moved 6 mm and turned 6°.
    cand = truth.copy()
    cand[:3, :3] = truth[:3, :3] @ rotation([0.3, 1.0, 0.2], math.radians(6.0))
    cand[:3, 3] += [0.004, -0.003, 0.003]
    model = nr.GraspTransferModel.load(grasp_data / "handle")
    assert model.name == "handle" and model.epochs_done > 0
    grasps = model.transfer(cloud, candidates=cand[None], preset="quick", seed=0)
    assert len(grasps) >= 1
    best = grasps[0]
    error_mm = 1000 * np.linalg.norm(best["position"] - truth[:3, 3])
    # The approach axis (+x); the hand is symmetric under a half turn about it.
    approach = best["matrix"][:3, 0]
    angle = math.degrees(math.acos(np.clip(approach @ truth[:3, 0], -1, 1)))
    print(f"best grasp {error_mm:.1f} mm and {angle:.1f}° (approach) from the true handle frame")
    # docs/experiments.md: quick models land at ≈ 3–11 mm from one perturbed candidate.
    assert error_mm < 15.0
    assert angle < 20.0


def test_grasps_carry_the_grasp_file_fields(grasp_data):
    meta_path, meta = first_test_mug(grasp_data / "data")
    cloud = partial_view(meta, meta_path, seed=10)
    model = nr.GraspTransferModel.load(grasp_data / "handle")
    grasps = model.transfer(cloud, preset="smoke")
    assert grasps, "the automatic search found no grasp"
    for rank, g in enumerate(grasps):
        assert g["rank"] == rank and g["candidate"] is None
        q = g["orientation_xyzw"]
        assert abs(np.linalg.norm(q) - 1) < 1e-9
        m = g["matrix"]
        np.testing.assert_allclose(m[:3, :3], quat_to_matrix(*q), atol=1e-9)
        np.testing.assert_allclose(m[:3, 3], g["position"], atol=0)
        np.testing.assert_allclose(m[3], [0, 0, 0, 1], atol=0)
        assert g["width"] == pytest.approx(0.08)
        assert math.isfinite(g["fit_loss"]) and g["support"] > 0
        assert g["latent"].dtype == np.float32
    losses = [g["fit_loss"] for g in grasps]
    assert losses == sorted(losses)


def test_model_and_cloud_errors(grasp_data, tmp_path):
    with pytest.raises(nr.NfRoboticsError, match="empty_model"):
        (tmp_path / "empty_model").mkdir()
        nr.GraspTransferModel.load(tmp_path / "empty_model")
    model = nr.GraspTransferModel.load(grasp_data / "handle")
    with pytest.raises(nr.NfRoboticsError, match="points"):
        model.transfer(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="preset"):
        model.transfer(np.zeros((5, 3)), preset="huge")
    with pytest.raises(ValueError, match=r"\(k, 4, 4\)"):
        model.transfer(np.zeros((500, 3)), candidates=np.eye(4))


def test_read_grasps_of_the_robot_io_example():
    from conftest import REPO

    frame, grasps = nr.read_grasps(REPO / "crates/robot-io/test_data/grasps.json")
    assert frame == "panda_link0" and len(grasps) == 3
    g = grasps[0]
    np.testing.assert_allclose(g["position"], [0.5, 0.0, 0.3])
    # A quarter turn about y takes the approach +x to −z.
    np.testing.assert_allclose(g["matrix"][:3, 0], [0.0, 0.0, -1.0], atol=1e-12)
    assert g["width"] == 0.04 and g["score"] == 0.9
