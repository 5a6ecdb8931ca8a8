"""The shipped test shapes (shapes/), checked against independent computations:
the analytic SDFs from make_shapes.py, the ground-truth meshes, and our own
edge counting instead of trimesh's."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

SHAPES_DIR = Path(__file__).resolve().parents[1] / "shapes"
sys.path.insert(0, str(SHAPES_DIR))
import make_shapes  # noqa: E402

NAMES = list(make_shapes.SHAPES)


def load_xyz(name):
    return np.loadtxt(SHAPES_DIR / f"{name}.xyz")


def load_mesh(name):
    # process=False: exactly what is in the file, no vertex merging
    return trimesh.load(SHAPES_DIR / f"{name}_gt.ply", process=False)


def some_rows(n_rows, count=200, seed=0):
    return np.random.default_rng(seed).choice(n_rows, size=count, replace=False)


def test_every_shape_is_shipped_and_nothing_else():
    xyz = sorted(p.stem for p in SHAPES_DIR.glob("*.xyz"))
    ply = sorted(p.name[: -len("_gt.ply")] for p in SHAPES_DIR.glob("*_gt.ply"))
    assert xyz == ply == sorted(NAMES)
    assert {"sphere", "creature"} <= set(NAMES)


def test_shipped_sizes_stay_small():
    for name in NAMES:
        assert (SHAPES_DIR / f"{name}.xyz").stat().st_size < 2_000_000
        assert (SHAPES_DIR / f"{name}_gt.ply").stat().st_size < 1_600_000
    total = sum(p.stat().st_size for p in SHAPES_DIR.rglob("*") if p.is_file()
                and "__pycache__" not in p.parts)
    assert total < 17_000_000


@pytest.mark.parametrize("name", NAMES)
def test_xyz_parses_as_points_with_unit_normals(name):
    data = load_xyz(name)
    assert data.ndim == 2 and data.shape == (make_shapes.SHAPES[name].n_points, 6)
    assert np.isfinite(data).all()
    # normals are written with 5 decimals, so their length is 1 up to ~1e-5
    assert np.allclose(np.linalg.norm(data[:, 3:], axis=1), 1.0, atol=1e-4)
    assert np.abs(data[:, :3]).max() <= 0.9
    assert len(np.unique(data[:, :3], axis=0)) == len(data)     # no duplicates


@pytest.mark.parametrize("name", NAMES)
def test_points_lie_on_the_analytic_surface_with_outward_normals(name):
    shape = make_shapes.SHAPES[name]
    data = load_xyz(name)[some_rows(shape.n_points)]
    p, n = data[:, :3], data[:, 3:]
    # on the zero level set, up to the marching-cubes error (well below a voxel;
    # the worst case is the bevel marching cubes cuts at the bracket's sharp edges)
    assert np.abs(shape.sdf(p)).max() < 0.75 * shape.voxel
    # our own central differences, with a different step than make_shapes uses
    eps = 1e-4
    grad = np.stack([shape.sdf(p + eps * e) - shape.sdf(p - eps * e)
                     for e in np.eye(3)], axis=1)
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    cos = np.sum(grad * n, axis=1)
    assert cos.min() > 0                       # never pointing inward
    # all but the rare point within eps of a sharp edge, where the gradient jumps
    assert np.mean(cos > 0.9) >= 0.98


@pytest.mark.parametrize("name", NAMES)
def test_points_lie_on_the_gt_mesh_and_normals_agree_with_its_faces(name):
    mesh = load_mesh(name)
    data = load_xyz(name)[some_rows(len(load_xyz(name)), seed=1)]
    _, dist, face = trimesh.proximity.closest_point(mesh, data[:, :3])
    assert dist.max() < 1e-5                   # 6 decimals in the file
    cos = np.sum(mesh.face_normals[face] * data[:, 3:], axis=1)
    assert np.mean(cos > 0) >= 0.99            # outward, like the mesh faces
    assert np.mean(cos > 0.9) >= 0.9           # (edges are bevelled in the mesh)


@pytest.mark.parametrize("name", NAMES)
def test_gt_mesh_is_closed_with_the_documented_genus(name):
    shape = make_shapes.SHAPES[name]
    mesh = load_mesh(name)
    faces = mesh.faces
    # count edges ourselves: closed 2-manifold <=> every edge is used by 2 faces
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique_edges, uses = np.unique(edges, axis=0, return_counts=True)
    assert (uses == 2).all()
    assert len(np.unique(faces)) == len(mesh.vertices)       # no stray vertices
    # connected components of the vertex graph
    v = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(unique_edges)), unique_edges.T), shape=(v, v))
    n_components, _ = connected_components(graph, directed=False)
    assert n_components == 1
    # Euler characteristic V - E + F = 2 - 2 * genus for one closed surface
    euler = v - len(unique_edges) + len(faces)
    assert (2 - euler) / 2 == shape.genus
    # and trimesh agrees
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == euler
    assert mesh.volume > 0                                  # faces point outward


@pytest.mark.parametrize("name", NAMES)
def test_gt_mesh_encloses_the_volume_of_the_analytic_sdf(name):
    shape = make_shapes.SHAPES[name]
    mesh = load_mesh(name)
    lo, hi = mesh.bounds[0] - 0.01, mesh.bounds[1] + 0.01
    n = 200_000
    p = np.random.default_rng(2).uniform(lo, hi, size=(n, 3))
    inside = np.mean(shape.sdf(p) < 0)
    monte_carlo = inside * np.prod(hi - lo)
    sigma = np.prod(hi - lo) * np.sqrt(inside * (1 - inside) / n)
    assert abs(monte_carlo - mesh.volume) < 4 * sigma + 0.01 * mesh.volume


def test_sdf_signs():
    """Inside negative, outside positive, at a few hand-picked points."""
    s = make_shapes.SHAPES
    far = np.array([[0.95, 0.95, 0.95], [-0.95, 0.0, 0.0]])
    for name in NAMES:
        assert (s[name].sdf(far) > 0).all(), name
    assert np.allclose(s["sphere"].sdf(np.array([[0, 0, 0.0], [0, 0.9, 0]])), [-0.6, 0.3])
    assert s["creature"].sdf(np.array([[0.0, 0.0, 0.06]]))[0] < -0.1   # in the body
    assert s["creature"].sdf(np.array([[0.2, 0.0, -0.4]]))[0] > 0      # between legs
    assert s["cage"].sdf(np.array([[0.0, 0.0, 0.0]]))[0] > 0.5         # hollow
    assert s["knot"].sdf(np.array([[0.0, 0.0, 0.0]]))[0] > 0.1         # knot's hole
    assert s["bracket"].sdf(np.array([[0.45, -0.15, -0.44]]))[0] > 0   # in a hole


def run_make_shapes(out_dir, *names):
    subprocess.run([sys.executable, str(SHAPES_DIR / "make_shapes.py"),
                    "--out", str(out_dir), "--only", *names],
                   check=True, capture_output=True)


@pytest.mark.slow
def test_make_shapes_is_deterministic_and_matches_the_shipped_files(tmp_path):
    names = ["sphere", "bracket"]
    run_make_shapes(tmp_path / "a", *names)
    run_make_shapes(tmp_path / "b", *names)
    for name in names:
        for f in (f"{name}.xyz", f"{name}_gt.ply"):
            assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
        # the shipped files are up to date (compared as numbers, in case another
        # library version formats or orders something differently)
        new = np.loadtxt(tmp_path / "a" / f"{name}.xyz")
        assert np.allclose(new, load_xyz(name), atol=2e-6)
        new_mesh = trimesh.load(tmp_path / "a" / f"{name}_gt.ply", process=False)
        assert np.array_equal(new_mesh.faces, load_mesh(name).faces)
        assert np.allclose(new_mesh.vertices, load_mesh(name).vertices, atol=1e-6)
