"""From a folder of meshes and one demonstrated grasp to grasps on a rendered partial view of
an unseen object, and a Panda joint vector for the best one: only nf_robotics and numpy.

    python crates/nf-robotics-py/examples/grasps_on_a_partial_view.py MODEL_DIR MESH \
        [--meshes DIR --grasp FILE] [--out grasps.json]

MODEL_DIR: a grasp-transfer part model folder. With `--meshes DIR --grasp FILE` it is trained
first with `train_grasp_model` (DIR: the category's meshes in metres, in one shared pose; FILE:
a grasp file whose grasp names its mesh of DIR; a finished model there is reused, an unfinished
one resumed); without them it must exist (for instance the handle model of
`cargo xtask train grasp-transfer --part handle --preset quick --out MODEL_DIR`);
MESH: an object of that category in metres, z up (for instance `test/mug_000/mesh.obj` of
`cargo xtask gen-data grasp-transfer --quick --out DATA`). The object is placed 0.5 m in front of
a Panda, seen by three depth cameras; the grasps are written as a grasp file in the Panda's base
frame (`panda_link0`), the format `cargo xtask ik --target` reads.
"""

import argparse
import json
import math
import os
import pathlib
import tempfile
import time

import numpy as np

import nf_robotics as nr


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=pathlib.Path)
    ap.add_argument("mesh", type=pathlib.Path)
    ap.add_argument("--meshes", type=pathlib.Path, help="train MODEL_DIR on this mesh folder first")
    ap.add_argument("--grasp", type=pathlib.Path, help="the demonstrated grasp (with --meshes)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("grasps.json"))
    ap.add_argument("--preset", default="quick", choices=["smoke", "quick", "full"])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if (args.meshes is None) != (args.grasp is None):
        ap.error("--meshes and --grasp go together")

    # 0. The part model: trained from the mesh folder and the one demonstration if asked.
    if args.meshes is not None:
        t0 = time.time()

        def progress(p):
            if p["epoch"] == 0 or (p["epoch"] + 1) % max(1, p["epochs"] // 10) == 0:
                print(f"  {p['stage']} epoch {p['epoch'] + 1}/{p['epochs']}: loss {p['loss']:.3f}")

        r = nr.train_grasp_model(args.meshes, args.grasp, args.model, args.preset,
                                 seed=args.seed, progress=progress)
        for w in r["warnings"]:
            print(f"warning: {w}")
        print(f"part model `{args.model}` ({r['start']}): {r['epochs_done']} epochs on "
              f"{len(r['meshes'])} meshes, demonstration on `{r['meshes'][0]}`, "
              f"final loss {r['loss']:.3f}, {time.time() - t0:.1f} s")

    # 1. The object in the robot's base frame: 0.5 m in front of it, turned 30° about z.
    vertices, faces = nr.load_mesh(args.mesh)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    base_from_object = np.array([[c, -s, 0, 0.5], [s, c, 0, 0.0], [0, 0, 1, 0.0], [0, 0, 0, 1]])
    placed = vertices @ base_from_object[:3, :3].T + base_from_object[:3, 3]
    print(f"mesh `{args.mesh}`: {len(vertices)} vertices, {len(faces)} faces, "
          f"extent {np.ptp(vertices, axis=0).round(3)} m")

    # 2. What three depth cameras see of it (1 mm depth noise), the table plane removed.
    centre = base_from_object[:3, 3] + [0.0, 0.0, 0.05]
    views = []
    for k in range(3):
        a = math.radians(120 * k - 90)
        eye = centre + [0.45 * math.cos(a), 0.45 * math.sin(a), 0.35]
        views.append(nr.render_partial_view((placed, faces), eye, centre, fov_deg=50,
                                            width=96, height=96, noise_sigma=0.001, seed=k))
    cloud = np.concatenate(views)
    cloud = cloud[cloud[:, 2] > 0.002]
    print(f"partial view: {len(cloud)} points from 3 cameras")

    # 3. Grasps: the part model fitted to the cloud (automatic candidate search).
    model = nr.GraspTransferModel.load(args.model)
    t0 = time.time()
    grasps = model.transfer(cloud, preset=args.preset, seed=args.seed)
    print(f"{model.name} model ({model.epochs_done} epochs): {len(grasps)} grasps in "
          f"{time.time() - t0:.1f} s")
    for g in grasps[:5]:
        print(f"  rank {g['rank']}: position {g['position'].round(4)} m, "
              f"fit loss {g['fit_loss']:.3f}, support {g['support']} points")
    if not grasps:
        return

    # 4. A Panda joint vector that puts its grasp frame on the best grasp.
    with tempfile.TemporaryDirectory() as tmp:
        urdf = pathlib.Path(tmp) / "panda.urdf"
        urdf.write_text(nr.PANDA_URDF)
        best = grasps[0]
        sol = nr.inverse_kinematics(urdf, "panda_grasp", best["matrix"], rng_seed=args.seed)
        names = nr.joint_names(urdf)
        tcp = nr.forward_kinematics(urdf, sol["q"])["panda_grasp"][0]
    print(f"ik {'reached' if sol['success'] else 'did not reach'} the best grasp "
          f"({1000 * sol['position_error_m']:.2f} mm, {math.degrees(sol['rotation_error_rad']):.2f}°): "
          + ", ".join(f"{n} {v:.3f}" for n, v in zip(names, sol["q"])))
    print(f"  forward kinematics puts the grasp frame {1000 * np.linalg.norm(tcp[:3, 3] - best['position']):.2f} mm from it")

    # 5. The grasp file (best first), for `cargo xtask ik --target` or any other reader.
    fields = ["position", "orientation_xyzw", "width", "fit_loss", "support", "collisions"]
    out = {"frame": "panda_link0", "gripper": "franka_hand", "grasps": [
        {k: (g[k].tolist() if isinstance(g[k], np.ndarray) else g[k]) for k in fields if k in g}
        | {"matrix": g["matrix"].tolist()} for g in grasps]}
    tmp = args.out.with_name(args.out.name + ".partial")
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, args.out)  # atomic: the old file or the new one, never half of one
    frame, back = nr.read_grasps(args.out)
    print(f"wrote {len(back)} grasps in `{frame}` to `{args.out}` (read back through the package)")


if __name__ == "__main__":
    main()
