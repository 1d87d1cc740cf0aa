"""Signed distance, partial views, mesh and cloud files, against analytic truths.

The sphere is an icosphere built here with numpy (its vertices exactly on the sphere), so the
mesh's distance differs from the sphere's by at most the sagitta of its faces, which is computed
here from the faces themselves: an independent bound, not a number taken from the code.
"""

import math
import warnings

import numpy as np
import pytest

import nf_robotics as nr


def icosphere(radius: float, subdivisions: int):
    """Vertices on the sphere of `radius` about the origin and outward counter-clockwise faces."""
    t = (1.0 + 5.0**0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = list(f)
    for _ in range(subdivisions):
        cache = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    return np.array(verts) * radius, np.array(faces, dtype=np.int64)


def sagitta(vertices, faces):
    """Largest distance between the sphere and the mesh: radius minus the nearest face plane."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    plane = np.abs(np.einsum("ij,ij->i", n, a))
    return np.linalg.norm(vertices, axis=1).max() - plane.min()


R = 0.1
V, F = icosphere(R, 4)
TOL = sagitta(V, F) + 1e-12


def random_points(n, seed, scale):
    return np.random.default_rng(seed).uniform(-scale, scale, size=(n, 3))


def test_icosphere_faces_point_outward():
    # The construction's own check: the enclosed volume is positive.
    a, b, c = (V[F[:, k]] for k in range(3))
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0 > 0.0
    assert 0.0 < TOL < 1e-3 * R * 10


def test_sphere_signed_distance_matches_the_analytic_one():
    p = random_points(2000, 0, 3 * R)
    d = nr.signed_distance((V, F), p)
    assert d.shape == (2000,) and d.dtype == np.float64
    truth = np.linalg.norm(p, axis=1) - R
    # The mesh lies between the sphere and the sphere shrunk by the sagitta.
    assert np.all(d <= truth + TOL + 1e-12)
    assert np.all(d >= truth - 1e-12)
    inside = truth < -TOL
    assert inside.sum() > 20 and np.all(d[inside] < 0)
    assert np.all(d[truth > 0] > 0)


def test_a_mesh_file_gives_the_distances_of_its_arrays(tmp_path):
    path = tmp_path / "sphere.obj"
    with open(path, "w") as f:
        for v in V:
            f.write("v " + " ".join(repr(float(x)) for x in v) + "\n")
        for a, b, c in F:
            f.write(f"f {a + 1} {b + 1} {c + 1}\n")
    p = random_points(300, 1, 2 * R)
    from_file = nr.signed_distance(str(path), p)
    truth = np.linalg.norm(p, axis=1) - R
    assert np.all(np.abs(from_file - truth) <= TOL + 1e-12)
    vertices, faces = nr.load_mesh(path)
    assert vertices.shape == V.shape and faces.shape == F.shape
    np.testing.assert_array_equal(vertices, V)
    np.testing.assert_array_equal(faces, F)


def test_inward_faces_are_flipped_with_a_warning():
    with pytest.warns(UserWarning, match="inward"):
        d = nr.signed_distance((V, F[:, ::-1].copy()), np.zeros((1, 3)))
    assert abs(d[0] + R) <= TOL


def test_an_open_mesh_uses_the_winding_number_and_says_so():
    # Remove one face: not watertight; the winding number still signs points far from the hole.
    open_faces = F[1:]
    with pytest.warns(UserWarning, match="not watertight"):
        d = nr.signed_distance((V, open_faces), np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3 * R]]))
    assert d[0] < 0 < d[1]
    assert abs(d[1] - 2 * R) <= TOL


def test_bad_inputs_are_errors_naming_the_problem(tmp_path):
    with pytest.raises(ValueError, match=r"`points` must have shape \(n, 3\), got \(4, 2\)"):
        nr.signed_distance((V, F), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        nr.signed_distance((V, F), np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(TypeError, match="integer"):
        nr.signed_distance((V, F.astype(float)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="outside"):
        nr.signed_distance((V, F - 1), np.zeros((1, 3)))
    missing = tmp_path / "nope.obj"
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        nr.signed_distance(missing, np.zeros((1, 3)))
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(nr.NfRoboticsError, match="bad.obj"):
        nr.signed_distance(bad, np.zeros((1, 3)))


def test_partial_view_of_a_sphere_lies_on_its_visible_side():
    centre = np.array([0.3, -0.2, 0.15])
    eye = np.array([0.8, 0.2, 0.5])
    pts, index = nr.render_partial_view(
        (V + centre, F), eye, centre, width=96, height=72, fov_deg=40, return_mesh_index=True
    )
    assert pts.ndim == 2 and pts.shape[1] == 3 and len(pts) > 500
    assert index.dtype == np.uint32 and np.all(index == 0)
    r = np.linalg.norm(pts - centre, axis=1)
    assert np.all(r <= R + 1e-9) and np.all(r >= R - TOL - 1e-9)
    # Each seen point faces the camera: the ray from the eye meets the outward normal head-on.
    normal = (pts - centre) / r[:, None]
    assert np.all(np.einsum("ij,ij->i", normal, eye - pts) > 0)


def test_partial_view_of_a_square_counts_its_pixels():
    # A 0.2 m square at z = 0 seen straight down from 1 m with a 90° field of view and 100×100
    # pixels: the image plane spans 2 m, so the square covers 10×10 pixel centres exactly.
    # Four triangles about an off-lattice centre, so that no inner edge passes through a pixel
    # centre's ray.
    s = 0.1
    sq = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0], [0.0047, 0.0021, 0.0]])
    tri = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    pts = nr.render_partial_view(
        [(sq, tri)], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0], fov_deg=90.0,
        width=100, height=100,
    )
    assert len(pts) == 100
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-12)
    # Pixel centres at ±0.01, ±0.03, … ±0.09 m.
    np.testing.assert_allclose(np.unique(np.round(pts[:, 0], 9)), np.arange(-0.09, 0.1, 0.02), atol=1e-9)


def test_noise_is_seeded_and_bad_cameras_are_refused():
    kw = dict(width=48, height=48, noise_sigma=0.002, dropout=0.1)
    a = nr.render_partial_view((V, F), [0.5, 0, 0], [0, 0, 0], seed=3, **kw)
    b = nr.render_partial_view((V, F), [0.5, 0, 0], [0, 0, 0], seed=3, **kw)
    c = nr.render_partial_view((V, F), [0.5, 0, 0], [0, 0, 0], seed=4, **kw)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    with pytest.raises(nr.NfRoboticsError, match="eye"):
        nr.render_partial_view((V, F), [0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="fov_deg"):
        nr.render_partial_view((V, F), [1, 0, 0], [0, 0, 0], fov_deg=0.0)


def test_point_cloud_files_round_trip(tmp_path):
    p = random_points(50, 2, 1.0)
    npy = tmp_path / "cloud.npy"
    np.save(npy, p)
    np.testing.assert_array_equal(nr.load_point_cloud(npy), p)
    xyz = tmp_path / "cloud.xyz"
    np.savetxt(xyz, p, fmt="%.17g")
    np.testing.assert_array_equal(nr.load_point_cloud(str(xyz)), p)
    p[3, 1] = np.nan
    np.save(npy, p)
    with pytest.raises(nr.NfRoboticsError, match="cloud.npy"):
        nr.load_point_cloud(npy)
    with pytest.warns(UserWarning, match="dropped 1"):
        kept = nr.load_point_cloud(npy, drop_non_finite=True)
    assert kept.shape == (49, 3)
