"""--compare poisson: screened Poisson reconstruction (pymeshlab) beside the neural fits, on the same
points and through the same metrics. Skipped where pymeshlab is not installed (it is optional)."""
import dataclasses
import math

import numpy as np
import pytest
import trimesh

import sp_sdf
from conftest import SPHERE_CENTRE as CENTRE, SPHERE_RADIUS as RADIUS, TINY

pytest.importorskip("pymeshlab")


@pytest.mark.parametrize("given", [True, False], ids=["normals", "estimated normals"])
def test_poisson_reconstructs_a_sphere(sphere_xyz, given):
    cloud = sp_sdf.load_input(sphere_xyz, sp_sdf.Settings())
    mesh = sp_sdf.poisson_mesh(cloud if given else dataclasses.replace(cloud, normals=None))
    distance = np.linalg.norm(mesh.vertices - CENTRE, axis=1) - RADIUS  # to the exact sphere
    assert np.abs(distance).max() < 0.01 * RADIUS
    assert mesh.volume == pytest.approx(4 / 3 * math.pi * RADIUS ** 3, rel=0.02)  # > 0: faces outward


@pytest.mark.slow
def test_compare_poisson_is_a_row_like_the_fits(sphere_xyz, tmp_path):
    trimesh.creation.icosphere(4, RADIUS).apply_translation(CENTRE).export(tmp_path / "sphere_gt.ply")
    out = tmp_path / "cmp"
    sp_sdf.main([str(sphere_xyz), "--out", str(out), "--compare", "poisson,none", *TINY])
    rows = {r.split("|")[1].strip(): r.split("|") for r in (out / "compare.md").read_text().splitlines()[2:]}
    assert list(rows) == ["poisson", "none"]
    assert float(rows["poisson"][2]) < 0.002 and int(rows["poisson"][5]) == 1  # Chamfer, pieces
    assert sorted(p.name for p in (out / "poisson").iterdir()) == ["mesh.ply", "metrics.json", "preview.png",
                                                                   "settings.json"]
    assert (out / "compare.png").is_file()
    sp_sdf.main([str(sphere_xyz), "--out", str(tmp_path / "bare"), "--compare", "poisson", "--no-pictures", *TINY])
    assert sorted(p.name for p in (tmp_path / "bare").rglob("*") if p.is_file()) == [
        "compare.md", "mesh.ply", "metrics.json", "settings.json"]


@pytest.mark.slow
def test_without_normals_the_row_says_they_were_estimated(tmp_path):
    rng = np.random.default_rng(0)
    n = rng.normal(size=(3000, 3))
    np.savetxt(tmp_path / "ball.xyz", n / np.linalg.norm(n, axis=1, keepdims=True), fmt="%.6f")
    out = tmp_path / "cmp"
    sp_sdf.main([str(tmp_path / "ball.xyz"), "--out", str(out), "--compare", "poisson,hotspot", *TINY])
    names = [r.split("|")[1].strip() for r in (out / "compare.md").read_text().splitlines()[2:]]
    assert names == ["poisson (normals estimated)", "hotspot"]
