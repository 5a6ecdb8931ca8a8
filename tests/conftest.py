import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# settings for a whole run in about a second: 12 steps of a small field, a coarse mesh
TINY = ["--iters", "12", "--batch", "300", "--levels", "3", "--log2-table", "10", "--finest-res", "32",
        "--hidden", "16", "--resolution", "24", "--samples", "3000"]
sys.path.insert(0, str(ROOT))
SPHERE_CENTRE, SPHERE_RADIUS = np.array([0.3, -0.2, 0.1]), 0.7  # sphere_xyz's


@pytest.fixture
def sphere_xyz(tmp_path):
    """An oriented point cloud of a sphere (centre (0.3, -0.2, 0.1), radius 0.7)
    in SIREN format, off-centre so the normalisation has something to undo."""
    rng = np.random.default_rng(1)
    n = rng.normal(size=(4000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    path = tmp_path / "sphere.xyz"
    np.savetxt(path, np.hstack([n * SPHERE_RADIUS + SPHERE_CENTRE, n]), fmt="%.7f")
    return path
