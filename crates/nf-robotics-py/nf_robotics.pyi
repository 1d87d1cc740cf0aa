"""Type stubs of nf_robotics: neural fields for grasp transfer and movement primitives.

Geometry and kinematics are float64 (metres, radians); poses are homogeneous (4, 4) matrices
named ``a_from_b``. The model's own values (grasp latents, NFMP weights) are float32.
"""

import os
from typing import Any, Callable, Literal, TypedDict, overload

import numpy as np
import numpy.typing as npt

__version__: str
PANDA_URDF: str
"""The Franka Panda's URDF text (robot-io's `assets/panda/panda.urdf`; collision boxes only).
Write it to a file to use it with the kinematics functions; links `panda_link0` … `panda_grasp`."""

class NfRoboticsError(ValueError):
    """An error of the library crates, carrying their message (the file, field or value)."""

_Path = str | os.PathLike[str]
_Mesh = _Path | tuple[npt.ArrayLike, npt.ArrayLike]
_F64 = npt.NDArray[np.float64]

def signed_distance(mesh: _Mesh, points: npt.ArrayLike, *, winding_number: bool = False) -> _F64:
    """Signed distance (m, negative inside) from each of ``points`` (n, 3) to ``mesh``.

    ``mesh``: a mesh file path or a ``(vertices (v, 3), faces (f, 3) int)`` pair. Watertight
    meshes get exact pseudo-normal signs, others (or ``winding_number=True``) the generalised
    winding number, with a warning. Returns (n,) float64.
    """

@overload
def render_partial_view(
    meshes: _Mesh | list[_Mesh],
    eye: npt.ArrayLike,
    target: npt.ArrayLike,
    *,
    up: npt.ArrayLike | None = None,
    fov_deg: float = 45.0,
    width: int = 640,
    height: int = 480,
    noise_sigma: float = 0.0,
    dropout: float = 0.0,
    seed: int = 0,
    return_mesh_index: Literal[False] = False,
) -> _F64: ...
@overload
def render_partial_view(
    meshes: _Mesh | list[_Mesh],
    eye: npt.ArrayLike,
    target: npt.ArrayLike,
    *,
    up: npt.ArrayLike | None = None,
    fov_deg: float = 45.0,
    width: int = 640,
    height: int = 480,
    noise_sigma: float = 0.0,
    dropout: float = 0.0,
    seed: int = 0,
    return_mesh_index: Literal[True],
) -> tuple[_F64, npt.NDArray[np.uint32]]:
    """The (n, 3) world-frame points a pinhole depth camera at ``eye`` looking at ``target`` sees.

    ``up`` defaults to +z; ``noise_sigma`` (m) and ``dropout`` are drawn from a generator seeded
    with ``seed``. With ``return_mesh_index=True`` also the (n,) index of the mesh each point is on.
    """

def load_point_cloud(path: _Path, *, drop_non_finite: bool = False) -> _F64:
    """Reads a point cloud file (PLY, PCD, XYZ, NPY …) as (n, 3) float64."""

def load_mesh(path: _Path) -> tuple[_F64, npt.NDArray[np.uint32]]:
    """Reads a mesh file (OBJ, PLY, STL, OFF …) as ``(vertices (v, 3), faces (f, 3))``."""

def forward_kinematics(
    urdf_path: _Path, joints: npt.ArrayLike, root: str | None = None
) -> dict[str, _F64]:
    """Link name → (m, 4, 4) ``root_from_link`` for joints (m, dof) or (dof,).

    ``root`` is a link name, by default the URDF's root link (so ``base_from_link``).
    """

def joint_names(urdf_path: _Path) -> list[str]:
    """Names of the independent joints: the order of every joint vector."""

def link_names(urdf_path: _Path) -> list[str]:
    """Names of the links, root first."""

def inverse_kinematics(
    urdf_path: _Path,
    link: str,
    target: npt.ArrayLike,
    *,
    seed: npt.ArrayLike | None = None,
    path: bool = False,
    rng_seed: int = 0,
    max_iterations: int | None = None,
    restarts: int | None = None,
    position_tolerance_m: float | None = None,
    rotation_tolerance_rad: float | None = None,
    orientation_weight: float | None = None,
    position_only: bool = False,
    max_step: float | None = None,
    max_joint_jump: float | None = None,
) -> dict[str, Any]:
    """Joint vectors that put ``link`` at ``target`` ((4, 4) or (k, 4, 4), URDF root frame).

    Returns ``q`` ((dof,) or (k, dof)), ``success``, ``position_error_m``,
    ``rotation_error_rad``, ``iterations``, ``attempts``. ``path=True`` follows the targets
    as a path from ``seed`` without restarts. Unset options take robot_io::IkConfig's defaults.
    """

class Grasp(TypedDict, total=False):
    """One grasp: the grasp-file fields (``position`` … ``matrix`` always present)."""

    position: _F64
    orientation_xyzw: _F64
    width: float
    matrix: _F64
    score: float
    fit_loss: float
    support: int
    collisions: int
    mesh: str
    rank: int
    flipped: bool
    candidate: int | None
    latent: npt.NDArray[np.float32]

def read_grasps(path: _Path) -> tuple[str, list[Grasp]]:
    """Reads a grasp file: ``(frame, grasps)``."""

class GraspTransferModel:
    """A trained grasp-transfer part model (a model folder)."""

    @staticmethod
    def load(path: _Path) -> GraspTransferModel: ...
    @property
    def name(self) -> str: ...
    @property
    def epochs_done(self) -> int: ...
    def transfer(
        self,
        points: npt.ArrayLike,
        candidates: npt.ArrayLike | _Path | None = None,
        preset: Literal["smoke", "quick", "full"] = "quick",
        *,
        seed: int = 0,
    ) -> list[Grasp]:
        """Grasps on the cloud ``points`` (n, 3), in its frame, best first.

        ``candidates``: None (automatic search), (k, 4, 4) candidate frames, or a grasp file.
        """

def train_grasp_model(
    meshes_dir: _Path,
    demo_grasp_file: _Path,
    out: _Path,
    preset: Literal["smoke", "quick", "full"] = "quick",
    *,
    config: _Path | None = None,
    epochs: int | None = None,
    part_radius: float | None = None,
    align: bool = False,
    seed: int = 0,
    restart: bool = False,
    progress: Callable[[dict[str, Any]], object] | None = None,
) -> dict[str, Any]:
    """Trains a part model from a folder of meshes and one demonstrated grasp into ``out``.

    ``progress(dict)`` (``stage``, ``epoch``, ``epochs``, ``loss``, ``sdf``, ``latent``,
    ``seconds``) is called after every epoch; Ctrl-C or an exception from ``progress`` stops
    at the end of that epoch with it checkpointed (a later call resumes). Returns
    ``epochs_done``, ``epochs``, ``loss``, ``start``, ``meshes``, ``warnings``,
    ``moved_aside`` and, with ``align``, ``moves``.
    """

class NfmpModel:
    """A trained NFMP model (a model folder)."""

    @staticmethod
    def load(path: _Path) -> NfmpModel: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def image_shape(self) -> tuple[int, int]: ...
    @property
    def steps(self) -> int: ...
    @overload
    def infer(
        self,
        image: npt.NDArray[np.uint8],
        *,
        steps: int = 0,
        preset: Literal["quick", "official"] = "quick",
        seed: int = 0,
        return_weights: Literal[False] = False,
    ) -> _F64: ...
    @overload
    def infer(
        self,
        image: npt.NDArray[np.uint8],
        *,
        steps: int = 0,
        preset: Literal["quick", "official"] = "quick",
        seed: int = 0,
        return_weights: Literal[True],
    ) -> tuple[_F64, npt.NDArray[np.float32]]:
        """The (steps, n_joints) trajectory for a (height, width, 3) uint8 RGB scene."""

def train_nfmp(
    data_dir: _Path,
    out: _Path,
    preset: Literal["quick", "official"] = "quick",
    *,
    config: _Path | None = None,
    epochs: int | None = None,
    seed: int = 0,
    restart: bool = False,
    progress: Callable[[dict[str, Any]], object] | None = None,
) -> dict[str, Any]:
    """Trains an NFMP model on a demonstration folder into the model folder ``out``.

    ``progress(dict)`` is called after every epoch; Ctrl-C stops at the end of that epoch
    (KeyboardInterrupt, nothing written). Returns ``best_epoch``, ``best_validation_deg``,
    ``seconds``, ``epochs``.
    """
