"""playground2d.py: exact 2D distances, the 1D counter-example, a short fit, the figures."""
import math
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

import playground2d as pg

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("shape,point,want", [
    ("square", (0, 0), -0.55), ("square", (1, 0), 0.45), ("square", (1, 1), math.hypot(0.45, 0.45)),
    ("square", (0.5, 0.2), -0.05),
    ("L", (0.3, 0.3), 0.45),            # in the notch: as far from both inner edges
    ("L", (0.0, -0.4), -0.2),           # in the foot, nearest the bottom
    ("L", (-0.15 + 0.3, -0.15 + 0.4), 0.3),  # nearest the vertical inner edge
    ("annulus", (0, 0), 0.3), ("annulus", (0.5, 0), -0.15), ("annulus", (0, -1), 0.35),
    ("two_disks", (0.0, 0.0), 0.15),     # between the disks: 0.45 - 0.3 to the left one
    ("rings", (0.4, 0), 0.1), ("rings", (0, 0), 0.12),
])
def test_exact_sdf_against_hand_computed_values(shape, point, want):
    assert pg.exact_sdf(shape, np.array([point], dtype=float))[0] == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("shape", list(pg.SHAPES))
def test_boundary_samples_lie_on_the_curve_with_outward_normals(shape):
    points, normals = pg.boundary_points(shape, 2000)
    assert np.abs(pg.exact_sdf(shape, points)).max() < 1e-6
    assert np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-6)
    eps = 0.01  # below half of the narrowest gap (the comb's 0.06)
    # (at a sharp corner a step along one edge's normal can leave through the other edge)
    corners = [data for kind, data in pg.SHAPES[shape][1] if kind == "polygon"]
    if corners:
        corners = np.concatenate(corners)
        away = np.linalg.norm(points[:, None] - corners[None], axis=-1).min(1) > 0.05
        points, normals = points[away], normals[away]
    assert (pg.exact_sdf(shape, points + eps * normals) > 0).all()
    assert (pg.exact_sdf(shape, points - eps * normals) < 0).all()


def test_the_zigzag_solves_the_eikonal_equation_with_zeros_on_s():
    x = np.linspace(-2, 2, 40_001)
    f = pg.zigzag(x)
    slope = np.diff(f) / np.diff(x)
    kinks = np.isclose(np.abs(x[:-1]) % 0.5, 0, atol=1e-3) | np.isclose(np.abs(x[:-1]) % 0.5, 0.5, atol=1e-3)
    assert np.allclose(np.abs(slope[~kinks]), 1, atol=1e-6)
    assert pg.zigzag(np.array([-1.0, 1.0])) == pytest.approx([0, 0])
    # and it is not the signed distance: it returns to 0 between the two points
    assert pg.zigzag(np.array([0.0]))[0] == 0


def test_a_short_2d_fit_of_a_circle_recovers_the_disk():
    s = pg.sp_sdf.Settings(**{**pg.SMALL_2D, "iters": 150, "noise": "none"})
    field = pg.fit_2d("circle", s)
    metrics = pg.metrics_2d("circle", pg.field_on_grid(field))
    assert metrics["iou"] > 0.95 and metrics["chamfer"] < 0.01


@pytest.mark.slow
def test_every_experiment_writes_its_figures_and_table(tmp_path):
    out = tmp_path / "pg"
    pg.main(["--iters", "15", "--out", str(out)])
    pictures = sorted(p.name for p in out.glob("*.png"))
    assert pictures == ["encoding-levels.png", "losses-star.png", "nonunique.png", "sp-blur-comb.png",
                        "sp-comb.png", "sp-rings.png", "sp-schedules.png"]
    for name in pictures:
        image = matplotlib.image.imread(out / name)
        assert min(image.shape[:2]) > 250 and image[..., :3].std() > 0.05
    table = (out / "metrics.md").read_text().splitlines()
    assert len(table) == 2 + 5 + 5 + 8  # header, 5 line fits, 5 losses, 4 schedules x 2 shapes


@pytest.mark.parametrize("args,words", [
    (["--shape", "blob"], "--shape blob"), (["--iters", "0"], "--iters"),
    (["--experiment", "all-of-it"], "--experiment"), (["--seed", "-1"], "--seed"),
    (["--experiment", "nonunique", "--shape", "star"], "--shape"),
])
@pytest.mark.slow
def test_bad_options_end_in_one_error_line(args, words, tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "playground2d.py"), *args, "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_list_names_every_shape():
    r = subprocess.run([sys.executable, str(ROOT / "playground2d.py"), "--list"], capture_output=True, text=True)
    assert r.returncode == 0 and [line.split()[0] for line in r.stdout.splitlines()] == list(pg.SHAPES)
