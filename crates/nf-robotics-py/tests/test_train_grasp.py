"""Training a part model from the user's own meshes (`train_grasp_model`), written here as OBJ
files of tori (a handle-like part whose surface is known in closed form), then transferring the
demonstrated grasp back onto a rendered view of the demonstration torus."""

import json
import math

import numpy as np
import pytest

import nf_robotics as nr


def torus_obj(path, major, minor, n_major=48, n_minor=16):
    """A watertight torus about z (outward faces) written as an OBJ file, in metres."""
    lines = [f"o {path.stem}"]
    for i in range(n_major):
        u = 2 * math.pi * i / n_major
        for j in range(n_minor):
            v = 2 * math.pi * j / n_minor
            r = major + minor * math.cos(v)
            lines.append(f"v {r * math.cos(u):.6f} {r * math.sin(u):.6f} {minor * math.sin(v):.6f}")
    idx = lambda i, j: (i % n_major) * n_minor + (j % n_minor) + 1
    for i in range(n_major):
        for j in range(n_minor):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            lines.append(f"f {a} {b} {c}")
            lines.append(f"f {a} {c} {d}")
    path.write_text("\n".join(lines) + "\n")


def torus_signed_distance(points, major, minor):
    """The torus's exact signed distance (independent of the package)."""
    q = np.hypot(points[:, 0], points[:, 1]) - major
    return np.hypot(q, points[:, 2]) - minor


@pytest.fixture()
def torus_folder(tmp_path):
    meshes = tmp_path / "tori"
    meshes.mkdir()
    sizes = [(0.040, 0.008), (0.045, 0.009), (0.036, 0.007)]
    for k, (major, minor) in enumerate(sizes):
        torus_obj(meshes / f"torus_{k}.obj", major, minor)
    # The demonstration: on the tube of torus_0 at +x, approach along −x (towards the axis).
    grasp = tmp_path / "demo.json"
    grasp.write_text(json.dumps({
        "frame": "object",
        "grasps": [{"mesh": "torus_0.obj", "position": [0.040, 0.0, 0.0],
                    "orientation_xyzw": [0.0, 0.0, 1.0, 0.0], "width": 0.02}],
    }))
    return meshes, grasp, sizes


def test_the_torus_files_are_the_tori_they_claim(torus_folder):
    meshes, _, sizes = torus_folder
    v, _ = nr.load_mesh(meshes / "torus_0.obj")
    d = torus_signed_distance(v, *sizes[0])
    # Vertices lie on the surface (6-digit coordinates).
    assert np.abs(d).max() < 1e-5


class Stop(Exception):
    pass


def test_training_reports_checkpoints_on_interrupt_and_resumes(torus_folder, tmp_path):
    meshes, grasp, _ = torus_folder
    out = tmp_path / "model"
    seen = []

    def stop_at_third(p):
        seen.append(dict(p))
        if p["epoch"] == 2:
            raise Stop("enough")

    with pytest.raises(Stop):
        nr.train_grasp_model(meshes, grasp, out, "smoke", epochs=8, progress=stop_at_third)
    assert [p["epoch"] for p in seen] == [0, 1, 2]
    assert all(p["stage"] == "part" and p["epochs"] == 8 for p in seen)
    assert all(math.isfinite(p["loss"]) and p["loss"] > 0 for p in seen)
    # The interrupted epoch was checkpointed: the folder holds a model of 3 epochs.
    assert nr.GraspTransferModel.load(out).epochs_done == 3

    rest = []
    r = nr.train_grasp_model(meshes, grasp, out, "smoke", epochs=8, progress=rest.append)
    assert r["start"] == "resume"
    assert [p["epoch"] for p in rest] == list(range(3, 8))
    assert r["epochs_done"] == 8 and r["epochs"] == 8
    assert r["meshes"][0] == "torus_0.obj" and sorted(r["meshes"]) == [
        "torus_0.obj", "torus_1.obj", "torus_2.obj"]
    assert r["moved_aside"] is None
    again = nr.train_grasp_model(meshes, grasp, out, "smoke", epochs=8)
    assert again["start"] == "finished" and again["epochs_done"] == 8


def test_a_trained_model_carries_the_grasp_back_onto_its_torus(torus_folder, tmp_path):
    meshes, grasp, sizes = torus_folder
    out = tmp_path / "model"
    # 600 epochs: at 150 the best grasp was 10.5 mm off on an AVX-512 machine (8.4 and 1.9 mm
    # with training seeds 2 and 1), at 600 it was 4.6, 7.9 and 6.2 mm for seeds 0, 1, 2.
    r = nr.train_grasp_model(meshes, grasp, out, "smoke", epochs=600, seed=0)
    assert r["epochs_done"] == 600
    model = nr.GraspTransferModel.load(out)
    v, f = nr.load_mesh(meshes / "torus_0.obj")
    clouds = [nr.render_partial_view((v, f), eye, [0.0, 0.0, 0.0], fov_deg=50, width=96,
                                     height=96, seed=k)
              for k, eye in enumerate([[0.25, 0.05, 0.2], [0.05, 0.25, 0.2], [0.2, -0.2, 0.15]])]
    cloud = np.concatenate(clouds)
    # The view is of the torus: every point on its surface (an independent check of the view).
    assert np.abs(torus_signed_distance(cloud, *sizes[0])).max() < 1e-3
    truth = np.eye(4)
    truth[:3, :3] = np.diag([-1.0, -1.0, 1.0])  # the quaternion (0, 0, 1, 0): a half turn about z
    truth[:3, 3] = [0.040, 0.0, 0.0]
    grasps = model.transfer(cloud, candidates=truth[None], preset="smoke", seed=0)
    assert grasps
    best = grasps[0]
    error_mm = 1000 * np.linalg.norm(best["position"] - truth[:3, 3])
    print(f"best grasp {error_mm:.1f} mm from the demonstrated frame")
    # The demonstration object itself, from the exact frame: the smoke model must stay on it.
    assert error_mm < 10.0


def test_bad_arguments_are_refused_with_their_names(torus_folder, tmp_path):
    meshes, grasp, _ = torus_folder
    with pytest.raises(ValueError, match="preset"):
        nr.train_grasp_model(meshes, grasp, tmp_path / "m", "huge")
    with pytest.raises(ValueError, match="part_radius"):
        nr.train_grasp_model(meshes, grasp, tmp_path / "m", "smoke", part_radius=-1.0)
    with pytest.raises(nr.NfRoboticsError, match="no_such_folder"):
        nr.train_grasp_model(tmp_path / "no_such_folder", grasp, tmp_path / "m", "smoke")
    far = tmp_path / "far.json"
    far.write_text(json.dumps({
        "frame": "object",
        "grasps": [{"mesh": "torus_0.obj", "position": [0.0, 0.0, 0.5],
                    "orientation_xyzw": [0.0, 0.0, 0.0, 1.0], "width": 0.02}],
    }))
    with pytest.raises(nr.NfRoboticsError, match="far.json"):
        nr.train_grasp_model(meshes, far, tmp_path / "m", "smoke")
    # Nothing was written for the refused calls.
    assert not (tmp_path / "m").exists()
