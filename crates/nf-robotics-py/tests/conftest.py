"""Shared fixtures: trained models and generated objects come from the repository's own
commands (`cargo xtask ...`), run once per session into a temporary folder."""

import os
import pathlib
import shutil
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[3]


def xtask(*args: str) -> None:
    """Runs `cargo xtask ARGS` in the repository (skips the test when cargo is not installed)."""
    if shutil.which("cargo") is None or not (REPO / "xtask").is_dir():
        pytest.skip("needs cargo and the repository checkout to train the test model")
    env = dict(os.environ)
    env.setdefault("CANDLE_NUM_THREADS", "1")
    subprocess.run(["cargo", "xtask", *args], cwd=REPO, env=env, check=True)


@pytest.fixture(scope="session")
def grasp_data(tmp_path_factory):
    """`gen-data grasp-transfer --quick` (procedural training and held-out objects with their
    ground-truth part frames) and a handle model trained on it with the quick preset.

    Minutes of training: run only with NF_ROBOTICS_GRASP_TESTS=1 (not yet in `.ci/run`)."""
    if os.environ.get("NF_ROBOTICS_GRASP_TESTS") != "1":
        pytest.skip("trains a grasp model with cargo xtask (minutes): set NF_ROBOTICS_GRASP_TESTS=1")
    root = tmp_path_factory.mktemp("grasp")
    xtask("gen-data", "grasp-transfer", "--quick", "--out", str(root / "data"))
    xtask("train", "grasp-transfer", "--part", "handle", "--preset", "quick",
          "--out", str(root / "handle"))
    return root
