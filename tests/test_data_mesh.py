"""Reading inputs, marching cubes and a short end-to-end fit."""
import json
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import torch
import trimesh

import sp_sdf
from conftest import SPHERE_CENTRE, SPHERE_RADIUS, TINY


def test_xyz_is_normalised_to_diagonal_1_9_at_the_origin(sphere_xyz):
    cloud = sp_sdf.load_input(sphere_xyz, sp_sdf.Settings())
    raw = np.loadtxt(sphere_xyz)
    lo, hi = cloud.points.min(0), cloud.points.max(0)
    assert np.allclose((lo + hi) / 2, 0, atol=1e-6)
    assert np.linalg.norm(hi - lo) == pytest.approx(1.9, rel=1e-6)
    # the inverse map recovers the file's coordinates, and normals are unchanged unit vectors
    assert np.allclose(cloud.points / cloud.scale + cloud.center, raw[:, :3], atol=1e-6)
    assert np.allclose(cloud.normals, raw[:, 3:], atol=1e-6)


def test_normals_are_renormalised_and_xyz_without_normals_reads(tmp_path):
    p = tmp_path / "a.xyz"
    p.write_text("0 0 0 2 0 0\n1 0 0 0 0 -3\n\n# a comment\n0 1 1 1 1 0\n")
    cloud = sp_sdf.load_input(p, sp_sdf.Settings())
    assert np.allclose(np.linalg.norm(cloud.normals, axis=1), 1)
    assert np.allclose(cloud.normals[1], [0, 0, -1])
    q = tmp_path / "b.xyz"
    q.write_text("0 0 0\n1 2 3\n")
    assert sp_sdf.load_input(q, sp_sdf.Settings()).normals is None


def test_input_noise_has_the_requested_size(sphere_xyz):
    clean = sp_sdf.load_input(sphere_xyz, sp_sdf.Settings())
    noisy = sp_sdf.load_input(sphere_xyz, sp_sdf.Settings(input_noise=0.01))
    assert (noisy.points - clean.points).std() == pytest.approx(0.01 * 1.9, rel=0.05)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off", ".stl"])
def test_mesh_inputs_are_sampled_with_outward_normals(tmp_path, suffix):
    box = trimesh.creation.box(extents=(2.0, 1.0, 0.5))
    box.apply_translation((5, 0, 0))
    path = tmp_path / ("box" + suffix)
    box.export(path)
    cloud = sp_sdf.load_input(path, sp_sdf.Settings(mesh_points=3000))
    assert cloud.points.shape == (3000, 3) and cloud.gt_mesh is not None
    pts = cloud.points / cloud.scale + cloud.center
    # every sample lies on a face of the box, and its normal is that face's outward axis
    local = (pts - (5, 0, 0)) / (1.0, 0.5, 0.25)
    on_face = np.isclose(np.abs(local).max(1), 1, atol=1e-5)
    assert on_face.all()
    axis = np.abs(local).argmax(1)
    assert np.allclose(cloud.normals[np.arange(3000), axis], np.sign(local[np.arange(3000), axis]))


def overlapping_cubes(shift=(0, 0, 0)):
    """Two unit cubes, one pushed into the other by half its size along each axis: a quarter
    of three faces of each lies inside the other cube, 1.5 of the 12 units of area."""
    a, b = trimesh.creation.box(extents=(1, 1, 1)), trimesh.creation.box(extents=(1, 1, 1))
    b.apply_translation((0.5, 0.5, 0.5))
    both = trimesh.util.concatenate([a, b])
    both.apply_translation(shift)
    return both


@pytest.mark.parametrize("shift", [(0, 0, 0), (1e6, -2e6, 3e5)])
def test_points_inside_an_overlapping_part_are_dropped(shift):
    points, _ = sp_sdf.sample_mesh(overlapping_cubes(shift), 40_000, seed=0)
    points = points - shift
    assert len(points) / 40_000 == pytest.approx(1 - 1.5 / 12, abs=0.01)
    strictly_in = lambda p, lo: ((p > lo + 1e-6) & (p < lo + 1 - 1e-6)).all(1)
    assert not (strictly_in(points, -0.5) | strictly_in(points, 0.0)).any()  # none inside a cube
    on_surface = np.isclose(np.abs(points).max(1), 0.5) | np.isclose(np.abs(points - 0.5).max(1), 0.5)
    assert on_surface.all()


def test_load_input_drops_inner_points_unless_told_not_to(tmp_path):
    path = tmp_path / "cubes.ply"
    overlapping_cubes().export(path)
    kept = len(sp_sdf.load_input(path, sp_sdf.Settings(mesh_points=8000)).points)
    assert kept / 8000 == pytest.approx(1 - 1.5 / 12, abs=0.02)
    assert len(sp_sdf.load_input(path, sp_sdf.Settings(mesh_points=8000, drop_inner=False)).points) == 8000


def test_a_mesh_whose_samples_are_all_inner_is_one_error_line(tmp_path, capsys):
    # a cube holding 500 copies of a smaller one: nearly all of the area is inside the solid
    inner = [trimesh.creation.box(extents=(0.9, 0.9, 0.9)) for _ in range(500)]
    path = tmp_path / "nested.ply"
    trimesh.util.concatenate([trimesh.creation.box(extents=(1, 1, 1)), *inner]).export(path)
    with pytest.raises(SystemExit) as e:
        sp_sdf.main([str(path), "--mesh-points", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("error: ") and "--no-drop-inner" in err, err
    assert len(err.strip().splitlines()) == 1


def test_marching_cubes_of_an_analytic_sphere(tmp_path):
    res, r = 64, 0.6
    axis = np.linspace(-1, 1, res)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    values = (np.sqrt(x ** 2 + y ** 2 + z ** 2) - r).astype(np.float32)
    center, scale = np.array([10.0, -2.0, 3.0]), 0.25  # original = normalised / scale + center
    cloud = sp_sdf.PointCloud(np.zeros((1, 3), np.float32), None, center, scale)
    mesh = sp_sdf.extract_mesh(values, cloud)
    radius = np.linalg.norm(mesh.vertices - center, axis=1) * scale
    voxel = 2 / (res - 1)
    assert np.abs(radius - r).max() < voxel
    assert mesh.is_watertight and mesh.volume > 0  # faces wind outward
    assert mesh.volume * scale ** 3 == pytest.approx(4 / 3 * np.pi * r ** 3, rel=0.02)


def test_grid_evaluation_matches_pointwise_evaluation():
    s = sp_sdf.Settings(levels=4, log2_table=10, base_res=4, finest_res=32, hidden=16)
    torch.manual_seed(0)
    field = sp_sdf.SDFField(s)
    with torch.no_grad():
        field.encoding.table.normal_()
    grid = sp_sdf.evaluate_grid(field, 9, lipschitz=0, chunk=100)  # chunks that do not divide 9^3
    axis = torch.linspace(-1, 1, 9)
    i, j, k = 2, 7, 4
    with torch.no_grad():
        want = field(torch.tensor([[axis[i], axis[j], axis[k]]])).item()
    assert grid[i, j, k] == pytest.approx(want, abs=1e-6)


class AnalyticField(torch.nn.Module):
    """An exact SDF as a module (evaluate_grid finds the device from its parameters)."""

    def __init__(self, sdf):
        super().__init__()
        self.sdf, self.unused = sdf, torch.nn.Parameter(torch.zeros(()))

    def forward(self, x):
        return self.sdf(x)


def sphere_and_speck(x):
    """A sphere of radius 0.5 and, far from it, a speck of radius 0.03: smaller than
    the blocks of evaluate_grid, which must still find it."""
    a = (x - torch.tensor([-0.2, 0.1, 0.0])).norm(dim=-1) - 0.5
    b = (x - torch.tensor([0.7, -0.6, 0.55])).norm(dim=-1) - 0.03
    return torch.minimum(a, b)


def steep_sphere(x):
    """10 times the sphere's SDF: |grad f| = 10, beyond the Lipschitz bound 2 that
    evaluate_grid assumes, which must still find the sphere where the signs change."""
    return 10 * ((x - torch.tensor([-0.2, 0.1, 0.0])).norm(dim=-1) - 0.5)


@pytest.mark.parametrize("sdf,n,pieces", [(sphere_and_speck, 64, 2), (sphere_and_speck, 101, 2),
                                          (steep_sphere, 64, 1)])
def test_grid_evaluated_near_the_surface_only_gives_the_same_mesh(sdf, n, pieces):
    field = AnalyticField(sdf)
    band, full = sp_sdf.evaluate_grid(field, n), sp_sdf.evaluate_grid(field, n, lipschitz=0)
    axis = np.linspace(-1, 1, n)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1)
    exact = sdf(torch.from_numpy(grid)).numpy()
    assert np.allclose(full, exact, atol=1e-5)  # the whole grid, point by point (float32)
    clear = np.abs(exact) > 1e-6  # (some grid points lie on the sphere: f = 0 up to rounding)
    assert ((band > 0) == (exact > 0))[clear].all()  # the right sign everywhere
    near = np.abs(exact) < np.sqrt(3) / 2 * 4 * 2 / (n - 1)  # half a block's diagonal
    assert np.array_equal(band[near], full[near])  # and exact values near the surface
    assert (band != full).mean() > 0.5  # most of the grid was not computed point by point
    cloud = sp_sdf.PointCloud(np.zeros((1, 3), np.float32), None, np.zeros(3), 1.0)
    a, b = sp_sdf.extract_mesh(band, cloud), sp_sdf.extract_mesh(full, cloud)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert sp_sdf.components(a) == pieces  # the speck is there


FAST = ["--iters", "100", "--batch", "1500", "--levels", "6", "--log2-table", "14",
        "--finest-res", "128", "--hidden", "32", "--resolution", "48", "--samples", "10000"]


def test_short_fit_of_a_sphere_overlays_the_input(sphere_xyz, tmp_path):
    out, gt = tmp_path / "out", tmp_path / "gt.ply"
    trimesh.creation.icosphere(5, 0.7).apply_translation([0.3, -0.2, 0.1]).export(gt)
    sp_sdf.main([str(sphere_xyz), "--out", str(out), "--gt", str(gt), *FAST])
    mesh = trimesh.load(out / "mesh.ply")
    # the sphere of the fixture: centre (0.3, -0.2, 0.1), radius 0.7, diagonal 2 * 0.7 * sqrt(3)
    dist = np.abs(np.linalg.norm(mesh.vertices - [0.3, -0.2, 0.1], axis=1) - 0.7)
    diagonal = 2 * 0.7 * np.sqrt(3)
    # (at this tiny budget a small false sheet may float near the surface for some
    # seeds, so the bound is on the mean and the median, not the maximum)
    assert dist.mean() < 0.01 * diagonal and np.median(dist) < 0.005 * diagonal
    # the other outputs
    rows = (out / "losses.csv").read_text().splitlines()
    assert rows[0] == "step,seconds,alpha,lr,lr_table,total,surface,normal,eikonal,heat"  # the default loss's
    assert len(rows) == 101
    last = [float(v) for v in rows[-1].split(",")]
    assert last[5] == pytest.approx(sum(last[6:]), rel=1e-5)
    seconds = [float(r.split(",")[1]) for r in rows[1:]]
    assert all(a < b for a, b in zip(seconds, seconds[1:]))
    state = torch.load(out / "model.pt", weights_only=True)
    s = sp_sdf.parse_args([str(sphere_xyz), *FAST])[0]["run"]
    field = sp_sdf.SDFField(s)
    field.load_state_dict(state)
    normalised = (torch.tensor(mesh.vertices[:50], dtype=torch.float32) - torch.tensor([0.3, -0.2, 0.1])) \
        * sp_sdf.load_input(sphere_xyz, s).scale
    with torch.no_grad():
        assert field(normalised).abs().max() < 0.01  # the loaded model's zero set is the mesh
    assert set(p.name for p in out.iterdir()) == set(sp_sdf.OUTPUT_FILES)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["chamfer"] < 0.01 and metrics["iou"] > 0.95
    for name in ("losses.png", "slice.png", "preview.png"):
        image = matplotlib.image.imread(out / name)
        assert min(image.shape[:2]) > 200 and image[..., :3].std() > 0.05


def test_compare_writes_one_row_per_variant_and_seeds_repeat_single_runs(sphere_xyz, tmp_path, monkeypatch):
    for picture in ("plot_losses", "plot_slice", "render_preview"):  # each run's own (tested above): empty files
        monkeypatch.setattr(sp_sdf, picture, lambda data, path, *rest: Path(path).write_bytes(b""))
    # NAME_gt.ply beside NAME.xyz is the ground truth, as in shapes/
    truth = trimesh.creation.icosphere(4, SPHERE_RADIUS).apply_translation(SPHERE_CENTRE)
    truth.export(tmp_path / "sphere_gt.ply")
    out = tmp_path / "seeds"
    sp_sdf.main([str(sphere_xyz), "--out", str(out), "--compare", "none,sine", "--seeds", "0,2,5", *TINY])
    sp_sdf.main([str(sphere_xyz), "--out", str(tmp_path / "one"), "--noise", "sine", "--seed", "2", "--no-pictures",
                 *TINY])
    # each seed's run is the single run with that --seed (--no-pictures leaves out its PNGs, and nothing else)
    assert (out / "sine" / "seed2" / "mesh.ply").read_bytes() == (tmp_path / "one" / "mesh.ply").read_bytes()
    assert {p.name for p in (out / "sine" / "seed2").iterdir()} == set(sp_sdf.OUTPUT_FILES)
    assert {p.name for p in (tmp_path / "one").iterdir()} == {n for n in sp_sdf.OUTPUT_FILES if not n.endswith(".png")}
    summary = json.loads((out / "metrics.json").read_text())
    rows = (out / "compare.md").read_text().strip().splitlines()
    assert len(rows) == 2 + 2 and [r.split("|")[1].strip() for r in rows[2:]] == ["none", "sine"]
    rows = {r.split("|")[1].strip(): r for r in rows[2:]}
    for variant in ("none", "sine"):
        chamfer = sorted(json.loads((out / variant / f"seed{k}" / "metrics.json").read_text())["chamfer"]
                         for k in (0, 2, 5))
        assert all(0 < c < 0.5 for c in chamfer)  # (12 steps fit nothing yet)
        assert summary[variant]["chamfer"] == dict(median=chamfer[1], min=chamfer[0], max=chamfer[2],
                                                   seeds=summary[variant]["chamfer"]["seeds"])
        assert sorted(summary[variant]["chamfer"]["seeds"].values()) == chamfer
        assert rows[variant].split("|")[2].strip() == f"{chamfer[1]:.4g} ({chamfer[0]:.4g}-{chamfer[2]:.4g})"
        assert (out / variant / "seed0" / "losses.csv").is_file()
    assert matplotlib.image.imread(out / "compare.png")[..., :3].std() > 0.05
    sp_sdf.main([str(sphere_xyz), "--out", str(tmp_path / "bare"), "--compare", "none", "--no-pictures", *TINY])
    assert sorted(p.name for p in (tmp_path / "bare").rglob("*") if p.is_file()) == [
        "compare.md", "losses.csv", "mesh.ply", "metrics.json", "model.pt", "settings.json"]
    alphas = [float(r.split(",")[2]) for r in (out / "none" / "seed0" / "losses.csv").read_text().splitlines()[1:]]
    assert alphas == [0.0] * 12
