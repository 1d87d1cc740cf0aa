"""NFMP through the package: a tiny model trained by `train_nfmp` on a demonstration folder the
test writes (two scenes of different colours, two different trajectories) must give each
scene's own trajectory back; progress, interruption and keeping a model are checked on it."""

import os
import signal
import struct
import threading
import zlib

import numpy as np
import pytest

import nf_robotics as nr

W = H = 16
STEPS, DOF = 30, 3


def write_png(path, rgb):
    """8-bit RGB PNG, no filter (written out here: the package only reads PNGs)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[r].tobytes() for r in range(h))

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    path.write_bytes(png)


def scene(k):
    """Scene k: a square of one colour on grey, at a place of its own."""
    img = np.full((H, W, 3), 128, np.uint8)
    colour = [(220, 30, 30), (30, 30, 220)][k]
    r0, c0 = [(2, 2), (8, 9)][k]
    img[r0:r0 + 6, c0:c0 + 6] = colour
    return img


def trajectory(k):
    t = np.linspace(0.0, 1.0, STEPS)
    sign = [1.0, -1.0][k]
    q = np.stack([sign * 0.8 * t, 0.5 * np.sin(np.pi * t) * sign, 0.3 + 0.0 * t], axis=1)
    return t, q


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("nfmp")
    data = root / "demos"
    for k in range(2):
        d = data / f"demo_{k}"
        d.mkdir(parents=True)
        write_png(d / "scene.png", scene(k))
        t, q = trajectory(k)
        rows = "\n".join(",".join(repr(float(v)) for v in [ti, *qi]) for ti, qi in zip(t, q))
        (d / "trajectory.csv").write_text("t,q1,q2,q3\n" + rows + "\n")
    config = root / "tiny.toml"
    config.write_text(
        "[train]\nhidden = 32\nlatent_dim = 16\nhyper_hidden = 16\nbatch_size = 2\n"
        "pixels_per_scene = 256\nsteps_per_demo = 20\nc2f_scale = 5.0\n"
        "validate_every = 0\nvalidate_after = 300\n"
        "[train.validation]\nsteps = 100\npixels_per_scene = 256\n"
    )
    return root, data, config


@pytest.fixture(scope="module")
def trained(demos):
    root, data, config = demos
    out = root / "model"
    events = []
    report = nr.train_nfmp(data, out, "quick", config=config, epochs=300, seed=1,
                           progress=events.append)
    return out, report, events


def test_training_reports_every_epoch(trained):
    _, report, events = trained
    epochs = [e for e in events if "loss" in e]
    assert [e["epoch"] for e in epochs] == list(range(300))
    assert all(e["epochs"] == 300 for e in events)
    assert [e for e in events if "validation_deg" in e][-1]["epoch"] == 299
    assert report["epochs"] == 300 and report["best_epoch"] == 299
    assert epochs[-1]["loss"] < epochs[0]["loss"]


def test_each_scene_gives_its_own_trajectory(trained):
    out, _, _ = trained
    model = nr.NfmpModel.load(out)
    assert (model.n_joints, model.image_shape, model.steps) == (DOF, (H, W), STEPS)
    for k in range(2):
        q, weights = model.infer(scene(k), seed=2, return_weights=True)
        assert q.shape == (STEPS, DOF) and q.dtype == np.float64
        assert weights.dtype == np.float32 and abs(weights.sum() - 1) < 1e-5
        own = np.degrees(np.abs(q - trajectory(k)[1]).mean())
        other = np.degrees(np.abs(q - trajectory(1 - k)[1]).mean())
        print(f"scene {k}: {own:.2f}° from its own trajectory, {other:.2f}° from the other")
        # The two trajectories are ≈ 27° apart on average (measured 4.1–4.5° own, 26.8–28.3° other).
        assert own < 8.0 < other
        assert np.argmax(weights) == k
    assert model.infer(scene(0), steps=7).shape == (7, DOF)


def test_a_trained_model_is_kept_not_retrained(trained, demos):
    out, _, _ = trained
    _, data, config = demos
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = nr.train_nfmp(data, out, "quick", config=config, epochs=300, seed=1)
    assert again["epochs"] == 0
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    with pytest.raises(nr.NfRoboticsError, match="restart"):
        nr.train_nfmp(data, out, "quick", config=config, epochs=301, seed=1)


def test_an_exception_in_progress_stops_training_and_writes_nothing(demos):
    root, data, config = demos
    out = root / "stopped"
    seen = []

    def progress(e):
        seen.append(e["epoch"])
        if e["epoch"] == 2:
            raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        nr.train_nfmp(data, out, config=config, epochs=300, progress=progress)
    assert seen == [0, 1, 2]
    assert not (out / "manifest.json").exists()


def test_ctrl_c_stops_training_at_the_next_epoch(demos):
    root, data, config = demos
    out = root / "interrupted"
    seen = []
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            nr.train_nfmp(data, out, config=config, epochs=100000, progress=seen.append)
    finally:
        timer.cancel()
    assert 0 < len(seen) < 100000
    assert not (out / "manifest.json").exists()


def test_bad_images_and_folders(trained, tmp_path):
    out, _, _ = trained
    model = nr.NfmpModel.load(out)
    with pytest.raises(TypeError, match="uint8"):
        model.infer(scene(0).astype(np.float32))
    with pytest.raises(nr.NfRoboticsError, match="16x16"):
        model.infer(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(nr.NfRoboticsError):
        nr.NfmpModel.load(tmp_path)
    with pytest.raises(ValueError, match="preset"):
        nr.train_nfmp(tmp_path, tmp_path / "m", "huge")
