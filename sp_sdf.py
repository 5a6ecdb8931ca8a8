"""
sp_sdf.py: fit a neural signed distance field (SDF) to a point cloud, in one file.

The field is a multiresolution hash encoding [2] followed by a small MLP. It is
trained with the four SIREN losses [3] (surface, normal, eikonal, off-surface) or
with the HotSpot heat loss [4], and optionally with stochastic preconditioning
(SP) [1]: during the first part of training the hash grid is queried at x + noise,
which turns the optimisation of a sharp field into that of a blurred one. The
surface is then extracted with marching cubes.

Equation numbers (2)-(15) refer to the report this project reimplements
("Stochastic Preconditioning for Neural Field Optimization: An Experimental Study").

    python sp_sdf.py                            # fit a shipped shape (shapes/)
    python sp_sdf.py bunny.xyz --noise sine     # SIREN-format x y z nx ny nz
    python sp_sdf.py mesh.obj --loss hotspot    # a mesh is sampled into points

References
[1] S. Ling, M. Nimier-David, A. Jacobson, N. Sharp. Stochastic preconditioning
    for neural field optimization. ACM TOG 44(4), 2025.
[2] T. Mueller, A. Evans, C. Schied, A. Keller. Instant neural graphics primitives
    with a multiresolution hash encoding. ACM TOG 41(4), 2022.
[3] V. Sitzmann, J. Martel, A. Bergman, D. Lindell, G. Wetzstein. Implicit neural
    representations with periodic activation functions. NeurIPS 2020.
[4] Z. Wang, C. Wang, T. Yoshino, S. Tao, Z. Fu, T.-M. Li. HotSpot: signed
    distance function optimization with an asymptotically sufficient condition.
    CVPR 2025.
"""
import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = Path(__file__).resolve().parent
DEFAULT_INPUT = HERE / "shapes" / "creature.xyz"
DIAGONAL = 1.9  # inputs are scaled so that their bounding-box diagonal is this long

# ----------------------------------------------------------------------------
# Settings: every knob of the method, with its reason. The CLI is made from it.


def knob(default, help, choices=None, ge=None, gt=None, le=None):
    """A settings field: its default, a help text, and the values that make sense."""
    return field(default=default, metadata=dict(help=help, choices=choices, ge=ge, gt=gt, le=le))


@dataclass
class Settings:
    # training
    iters: int = knob(500, "training steps (the report: 500)", ge=1)
    batch: int = knob(10_000, "surface points per step; as many off-surface points are drawn "
                              "uniformly in [-1,1]^3 (the report: 250,000 on a GPU)", ge=1)
    lr: float = knob(1e-3, "Adam learning rate of the MLP", gt=0)
    lr_table: float = knob(1e-2, "Adam learning rate of the hash table: its entries each see few "
                                 "points per step, so they need larger steps than the MLP", gt=0)
    seed: int = knob(0, "random seed: the same seed repeats a run on the same machine")
    device: str = knob("auto", "where to train: auto picks cuda, then mps, then cpu",
                       choices=("auto", "cpu", "cuda", "mps"))
    # losses (6) and (10)
    loss: str = knob("siren", "siren: surface + normal + eikonal + off-surface, eq. (6); "
                              "hotspot: surface + eikonal + heat, eq. (10), needs no normals",
                     choices=("siren", "hotspot"))
    w_surface: float = knob(None, "weight of the surface loss (2) [siren 3e3, hotspot 500]", ge=0)
    w_normal: float = knob(None, "weight of the normal loss (3) [siren 1e2, hotspot 0]", ge=0)
    w_eikonal: float = knob(None, "weight of the eikonal loss (4) [siren 5, hotspot 3]", ge=0)
    w_offsurface: float = knob(None, "weight of the off-surface loss (5) [siren 1e2, hotspot 0]", ge=0)
    w_heat: float = knob(None, "weight of the heat loss (9) [siren 0, hotspot 3]", ge=0)
    gamma: float = knob(100.0, "decay of the off-surface loss (5): exp(-gamma |f|)", gt=0)
    heat_lambda: float = knob(15.0, "lambda of the heat loss (9): exp(-2 lambda |f|)", gt=0)
    # stochastic preconditioning
    noise: str = knob("exp", "SP schedule of alpha: none, exp (decay), constant, sine",
                      choices=("none", "exp", "constant", "sine"))
    alpha: float = knob(0.02, "SP noise standard deviation at the start, as a fraction of the "
                              "bounding-box diagonal (0.02 = 2 %%, the report's value)", ge=0)
    sp_frac: float = knob(1 / 3, "fraction of training with SP noise; alpha is exactly 0 after it",
                          ge=0, le=1)
    exp_floor: float = knob(0.01, "exp: alpha decays to this fraction of its start over the SP phase",
                            gt=0, le=1)
    sine_cycles: float = knob(5.0, "sine: number of oscillations N_osc during the SP phase", ge=0)
    alpha_final: float = knob(0.0, "sine: alpha_final of the report's formula (diagonal fraction)", ge=0)
    # the field
    levels: int = knob(16, "hash-grid levels", ge=1)
    features: int = knob(2, "features per level", ge=1)
    log2_table: int = knob(19, "log2 of the hash-table entries per level", ge=4, le=30)
    base_res: int = knob(16, "grid resolution of the coarsest level", ge=1)
    finest_res: int = knob(2048, "grid resolution of the finest level", ge=1)
    smoothstep: bool = knob(False, "interpolate with smoothstep t^2(3-2t), which makes grad f continuous")
    hidden: int = knob(64, "MLP width", ge=1)
    layers: int = knob(2, "MLP hidden layers", ge=1)
    skip: int = knob(0, "hidden layer that gets the input again (0: none; the paper preset: 4)", ge=0)
    activation: str = knob("softplus", "softplus (beta=100) or relu, eqs. (7)-(8)",
                           choices=("softplus", "relu"))
    init_radius: float = knob(0.5, "geometric initialisation: the untrained field is the SDF of "
                                   "a sphere of this radius", gt=0)
    # data and output
    input_noise: float = knob(0.0, "Gaussian noise added to the input points, as a fraction of "
                                   "the diagonal (the report's noisy bunny: 0.01)", ge=0)
    mesh_points: int = knob(250_000, "points sampled from a mesh input", ge=1)
    resolution: int = knob(256, "marching-cubes grid points per axis", ge=2)

    def __post_init__(self):
        for name, value in LOSS_PRESETS[self.loss].items():  # fill the weights the user left open
            if getattr(self, name) is None:
                setattr(self, name, value)
        for f in dataclasses.fields(self):
            check_knob(f, getattr(self, f.name))
        if self.skip > self.layers:
            raise ValueError(f"--skip must be at most --layers ({self.layers}), got {self.skip}")
        if self.finest_res < self.base_res:
            raise ValueError(f"--finest-res must be >= --base-res ({self.base_res}), got {self.finest_res}")


LOSS_PRESETS = {  # the report's weights for (6); HotSpot's recommended ones for (10)
    "siren": dict(w_surface=3e3, w_normal=1e2, w_eikonal=5.0, w_offsurface=1e2, w_heat=0.0),
    "hotspot": dict(w_surface=500.0, w_normal=0.0, w_eikonal=3.0, w_offsurface=0.0, w_heat=3.0),
}
PAPER_PRESET = dict(hidden=256, layers=6, skip=4, batch=250_000, iters=8000, lr=1e-4, lr_table=1e-4)


def check_knob(f, value):
    """Raise ValueError naming the option if `value` is not one the knob allows."""
    m, opt = f.metadata, "--" + f.name.replace("_", "-")
    if m["choices"] and value not in m["choices"]:
        raise ValueError(f"{opt} must be one of {', '.join(m['choices'])}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{opt} must be a finite number, got {value}")
    for bound, ok, word in (("ge", lambda v, b: v >= b, ">="), ("gt", lambda v, b: v > b, ">"),
                            ("le", lambda v, b: v <= b, "<=")):
        if m[bound] is not None and not ok(value, m[bound]):
            raise ValueError(f"{opt} must be {word} {m[bound]:g}, got {value:g}")


# ----------------------------------------------------------------------------
# Data: an oriented point cloud, normalised to the box of diagonal 1.9 at the origin.


class UserError(Exception):
    """A mistake in the user's input: reported as one 'error:' line, exit status 2."""


@dataclass
class PointCloud:
    points: np.ndarray          # (N, 3) float32, normalised coordinates
    normals: np.ndarray | None  # (N, 3) unit outward normals, or None for an x y z file
    center: np.ndarray          # original = normalised / scale + center
    scale: float
    gt_mesh: object = None      # a trimesh.Trimesh in original coordinates, when known


MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl")


def load_input(path, s: Settings) -> PointCloud:
    """Read an .xyz point cloud or sample a mesh; check it; normalise it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".xyz":
        points, normals, gt = *read_xyz(path), None
    elif suffix in MESH_SUFFIXES:
        gt = read_mesh(path)
        points, normals = sample_mesh(gt, s.mesh_points, s.seed)
    else:
        raise UserError(f"{path}: unsupported extension {path.suffix!r} "
                        f"(expected .xyz or a mesh: {' '.join(MESH_SUFFIXES)})")
    lo, hi = points.min(0), points.max(0)
    if np.linalg.norm(hi - lo) < 1e-9 * max(1.0, np.abs(points).max()):
        raise UserError(f"{path}: all {len(points)} points are at the same place")
    center, scale = (lo + hi) / 2, DIAGONAL / np.linalg.norm(hi - lo)
    points = (points - center) * scale
    if s.input_noise > 0:  # the report's noisy-input experiment
        rng = np.random.default_rng(s.seed)
        points = points + rng.normal(0.0, s.input_noise * DIAGONAL, points.shape)
    return PointCloud(points.astype(np.float32), normals, center, float(scale), gt)


def read_xyz(path):
    """Parse 'x y z [nx ny nz]' lines; return points (N, 3) and unit normals or None."""
    try:
        with warnings.catch_warnings():  # numpy warns on an empty file; we say it below
            warnings.simplefilter("ignore")
            data = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file")
    except ValueError:  # numpy's message is vague: find the line ourselves
        raise UserError(first_bad_line(path))
    if data.size == 0:
        raise UserError(f"{path}: empty file (expected lines 'x y z' or 'x y z nx ny nz')")
    if data.shape[1] not in (3, 6) or not np.isfinite(data).all():
        raise UserError(first_bad_line(path))
    points, normals = data[:, :3], None
    if data.shape[1] == 6:
        length = np.linalg.norm(data[:, 3:], axis=1, keepdims=True)
        if (length < 1e-12).any():
            raise UserError(f"{path}: line {line_number(path, int(np.argmin(length)))}: "
                            "zero-length normal")
        normals = (data[:, 3:] / length).astype(np.float32)  # re-normalise
    return points, normals


def data_lines(path):
    """(line number, fields) of each line that holds data, as np.loadtxt reads them."""
    with open(path, errors="replace") as f:
        for number, line in enumerate(f, 1):
            fields = line.split("#")[0].split()
            if fields:
                yield number, fields


def line_number(path, row):
    """The file's line number of data row `row` (blank and comment lines are skipped)."""
    for i, (number, _) in enumerate(data_lines(path)):
        if i == row:
            return number


def first_bad_line(path):
    """An error message naming the first line that is not 3 or 6 finite numbers."""
    width = None
    for number, fields in data_lines(path):
        width = width or len(fields)
        if len(fields) != width or width not in (3, 6):
            return f"{path}: line {number}: expected {width if width in (3, 6) else '3 or 6'} " \
                   f"numbers, got {len(fields)}"
        try:
            values = [float(v) for v in fields]
        except ValueError:
            return f"{path}: line {number}: not a number: {line_text(fields)!r}"
        if not all(math.isfinite(v) for v in values):
            return f"{path}: line {number}: NaN or infinite value: {line_text(fields)!r}"
    return f"{path}: cannot be read as 'x y z [nx ny nz]' lines"


def line_text(fields):
    return " ".join(fields)[:60]


def read_mesh(path):
    import trimesh
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds for a broken file
        raise UserError(f"{path}: cannot be read as a mesh ({type(e).__name__}: {e})")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or mesh.area <= 0:
        raise UserError(f"{path}: the mesh has no faces with area")
    if not np.isfinite(mesh.vertices).all():
        raise UserError(f"{path}: the mesh has NaN or infinite vertices")
    return mesh


def sample_mesh(mesh, n, seed):
    """n points uniformly on the surface, each with its face's outward normal."""
    import trimesh
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points), mesh.face_normals[face].astype(np.float32)


# ----------------------------------------------------------------------------
# Hash encoding [2]: features of x, interpolated from grids of 16 resolutions.


class HashEncoding(nn.Module):
    """Multiresolution hash encoding of points in [-1, 1]^dim (dim = 2 or 3).

    Level l is a grid of resolution res_l = floor(base * b^l), b chosen so that the
    last level has the finest resolution. Each grid vertex owns F features in a
    table: coarse levels whose (res+1)^dim vertices fit in T entries are stored
    densely (one entry per vertex, no collisions); finer levels share T entries
    through the spatial hash of [2], xor_k(i_k * prime_k) mod T, computed with
    uint32 wrap-around like tiny-cuda-nn. The features of x are the (bi/tri)linear
    interpolation of its cell's 2^dim corners, for all levels in one gather.
    """
    PRIMES = (1, 2654435761, 805459861)

    def __init__(self, dim=3, levels=16, features=2, log2_table=19, base_res=16,
                 finest_res=2048, smoothstep=False):
        super().__init__()
        growth = math.exp((math.log(finest_res) - math.log(base_res)) / max(levels - 1, 1))
        # The 1e-6 guards floating point: 16 * growth**15 evaluates to 2047.9999...
        res = [math.floor(base_res * growth ** l + 1e-6) for l in range(levels)]
        table_size = 2 ** log2_table
        sizes = [min((r + 1) ** dim, table_size) for r in res]
        self.dim, self.levels, self.features = dim, levels, features
        self.table_size, self.smoothstep = table_size, smoothstep
        self.register_buffer("res", torch.tensor(res), persistent=False)
        self.n_dense = sum((r + 1) ** dim <= table_size for r in res)
        self.register_buffer("offset", torch.tensor([0] + sizes[:-1]).cumsum(0), persistent=False)
        # dense index of vertex i: sum_k i_k * (res+1)^k
        self.register_buffer("stride", torch.tensor([[(r + 1) ** k for k in range(dim)] for r in res]),
                             persistent=False)
        self.register_buffer("primes", torch.tensor(self.PRIMES[:dim]), persistent=False)
        # [2] initialises the table uniformly in +-1e-4: the encoding starts near zero
        self.table = nn.Parameter(torch.empty(sum(sizes), features).uniform_(-1e-4, 1e-4))

    @property
    def out_dim(self):
        return self.levels * self.features

    def forward(self, x):
        """x: (N, dim) in [-1, 1] (clamped) -> features (N, levels * features)."""
        # position in grid units, per level: (N, L, dim)
        p = (x.clamp(-1, 1)[:, None, :] + 1) / 2 * self.res[None, :, None]
        # the cell's lower corner: floor(p), but x = 1 exactly stays in the last cell
        lower = torch.minimum(p.detach().floor(), self.res[None, :, None] - 1.0)
        t = p - lower  # position inside the cell, in [0, 1]
        if self.smoothstep:
            t = t * t * (3 - 2 * t)
        lower = lower.long()
        # Corner c of the cell has coordinate lower_k + c_k on axis k (c_k = 0 or 1).
        # Its interpolation weight and its table row are built axis by axis:
        #   weight = prod_k (1 - t_k  or  t_k)
        #   dense  = sum_k (lower_k + c_k) * stride_k
        #   hash   = xor_k (lower_k + c_k) * prime_k
        coord = torch.stack([lower, lower + 1], -1)                        # (N, L, dim, 2)
        weight = outer_product(torch.stack([1 - t, t], -1), torch.mul)     # (N, L, 2^dim)
        index = self.corner_index(coord)
        corners = self.table.index_select(0, index.flatten()).view(*index.shape, -1)
        return (weight[..., None] * corners).sum(2).flatten(1)           # (N, L * F)

    def corner_index(self, coord):
        """Table row of every cell corner, (N, L, 2^dim): dense levels (a prefix,
        since resolution grows with the level) index vertices by their position,
        the others by the hash. Products stay below 2^43 in int64, so their low
        32 bits are the uint32 products of tiny-cuda-nn; T is a power of two, so
        'mod T' only reads those low bits."""
        d = self.n_dense
        dense = outer_product(coord[:, :d] * self.stride[:d, :, None], torch.add)
        hashed = outer_product(coord[:, d:] * self.primes[:, None], torch.bitwise_xor)
        return torch.cat([dense, hashed % self.table_size], 1) + self.offset[:, None]


def outer_product(parts, op):
    """Combine per-axis choices into per-corner values: parts (N, L, dim, 2) holds,
    for each axis k, the value of choosing c_k = 0 or 1; the result (N, L, 2^dim)
    is op(part_0[c_0], part_1[c_1], ...) for every corner c (c_0 the slowest)."""
    out = parts[:, :, 0]
    for k in range(1, parts.shape[2]):  # dim - 1 <= 2 steps, each doubles the corners
        out = op(out[..., :, None], parts[:, :, k, None, :]).flatten(2)
    return out


# ----------------------------------------------------------------------------
# Field: f(x) = MLP(concat(x, encoding(x))), initialised as a sphere's SDF.


class SDFField(nn.Module):
    def __init__(self, s: Settings, dim=3):
        super().__init__()
        self.encoding = HashEncoding(dim, s.levels, s.features, s.log2_table, s.base_res,
                                     s.finest_res, s.smoothstep)
        self.dim, self.skip = dim, s.skip
        in_dim = dim + self.encoding.out_dim
        widths = [in_dim] + [s.hidden] * s.layers
        self.hidden = nn.ModuleList()
        for l in range(s.layers):  # the skip layer sees concat(h, input) / sqrt(2)
            extra = in_dim if l + 1 == s.skip else 0
            self.hidden.append(nn.Linear(widths[l] + extra, widths[l + 1]))
        self.out = nn.Linear(s.hidden, 1)
        self.act = nn.Softplus(beta=100) if s.activation == "softplus" else nn.ReLU()
        self.geometric_init(s.init_radius)

    @torch.no_grad()
    def geometric_init(self, radius):
        """SAL/IDR initialisation: with random hidden weights N(0, 2/width) and a last
        layer of mean sqrt(pi/width), a ReLU-like MLP of x computes |x| in
        expectation; the bias -radius makes it the SDF of a sphere. The encoding's
        inputs start with zero weights, so the hash grid adds detail later."""
        for layer in self.hidden:
            nn.init.normal_(layer.weight, 0.0, math.sqrt(2 / layer.out_features))
            nn.init.zeros_(layer.bias)
        for layer in [self.hidden[0]] + ([self.hidden[self.skip - 1]] if self.skip else []):
            layer.weight[:, -self.encoding.out_dim:] = 0  # encoding part of the input
        nn.init.normal_(self.out.weight, math.sqrt(math.pi / self.out.in_features), 1e-4)
        nn.init.constant_(self.out.bias, -radius)

    def forward(self, x, x_encoding=None):
        """f at x, shape (N,). The hash grid is queried at x_encoding (default x):
        stochastic preconditioning passes a noisy copy of x there."""
        inp = torch.cat([x, self.encoding(x if x_encoding is None else x_encoding)], -1)
        h = inp
        for l, layer in enumerate(self.hidden):
            if l + 1 == self.skip:
                h = torch.cat([h, inp], -1) / math.sqrt(2)
            h = self.act(layer(h))
        return self.out(h).squeeze(-1)


def field_and_gradient(field, x, x_encoding=None):
    """f(x) and grad_x f. create_graph=True lets the losses back-propagate through
    the gradient, which needs the second derivatives of the encoding and the MLP."""
    x = x.requires_grad_(True)
    f = field(x, x_encoding)
    (grad,) = torch.autograd.grad(f.sum(), x, create_graph=True)
    return f, grad


# ----------------------------------------------------------------------------
# Losses: each term is a Monte-Carlo estimate of the report's integral.


def surface_loss(f_surface):
    """(2): the field vanishes on the surface samples."""
    return f_surface.abs().mean()


def normal_loss(grad_surface, normals):
    """(3): the gradient points along the normal. We use the cosine, as SIREN does,
    so that this term constrains the direction and leaves the length to (4)."""
    return (1 - F.cosine_similarity(grad_surface, normals, dim=-1)).mean()


def eikonal_loss(grad):
    """(4): |grad f| = 1 everywhere (absolute value as in the report; the official
    SP code squares it)."""
    return (grad.norm(dim=-1) - 1).abs().mean()


def offsurface_loss(f_off, gamma):
    """(5): penalise small |f| away from the surface: no spurious zero level sets."""
    return torch.exp(-gamma * f_off.abs()).mean()


def heat_loss(f_off, grad_off, lam):
    """(9): HotSpot's heat energy. Its minimiser h = exp(-lambda |f|) solves the
    screened Poisson equation (11), which tends to the eikonal equation (15) as
    lambda grows; unlike (4) alone it rules out fields that fold back to zero."""
    return (0.5 * torch.exp(-2 * lam * f_off.abs()) * (grad_off.pow(2).sum(-1) + 1)).mean()


LOSS_TERMS = ("surface", "normal", "eikonal", "offsurface", "heat")


def loss_terms(s: Settings, f, grad, normals, n_surface):
    """The weighted terms of (6) or (10) that have a non-zero weight. The first
    n_surface rows of f and grad are surface samples, the rest off-surface ones."""
    fs, fo, go = f[:n_surface], f[n_surface:], grad[n_surface:]
    compute = dict(surface=lambda: surface_loss(fs),
                   normal=lambda: normal_loss(grad[:n_surface], normals),
                   eikonal=lambda: eikonal_loss(grad),
                   offsurface=lambda: offsurface_loss(fo, s.gamma),
                   heat=lambda: heat_loss(fo, go, s.heat_lambda))
    weights = {name: getattr(s, "w_" + name) for name in LOSS_TERMS}
    return {name: weights[name] * compute[name]() for name in LOSS_TERMS if weights[name] > 0}


# ----------------------------------------------------------------------------
# Stochastic preconditioning [1]: query the hash grid at x + alpha * N(0, I).


def sp_alpha(step, s: Settings):
    """alpha at a training step, as a fraction of the bounding-box diagonal."""
    end = s.sp_frac * s.iters  # the SP phase; alpha is exactly 0 afterwards
    if s.noise == "none" or step >= end:
        return 0.0
    t = step / end
    if s.noise == "constant":
        return s.alpha
    if s.noise == "exp":  # alpha * exp_floor^t: from alpha down to exp_floor * alpha
        return s.alpha * s.exp_floor ** t
    # sine, the report's formula with T = the SP phase and alpha_init = alpha
    wave = (1 + math.cos(2 * math.pi * s.sine_cycles * t)) / 2
    return s.alpha_final + (s.alpha - s.alpha_final) * (1 - t) * wave


def reflect_into_box(x):
    """Fold coordinates back into [-1, 1] like a mirror at the walls (a triangle
    wave of period 4), so noisy queries stay where the grid is defined."""
    y = torch.remainder(x + 1, 4)
    return torch.where(y > 2, 4 - y, y) - 1


def noisy_query(x, alpha):
    """x + alpha * diagonal * N(0, I), reflected into the box. Autograd sees it as
    a shift of x, so grad f is still taken with respect to the clean point."""
    return reflect_into_box(x + alpha * DIAGONAL * torch.randn_like(x))


# ----------------------------------------------------------------------------
# Training loop.


def pick_device(name):
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        return torch.device("mps" if torch.backends.mps.is_available() else "cpu")
    available = dict(cpu=True, cuda=torch.cuda.is_available(), mps=torch.backends.mps.is_available())
    if not available[name]:
        raise UserError(f"--device {name}: not available on this machine (try --device cpu)")
    return torch.device(name)


def train(cloud: PointCloud, s: Settings, progress=True):
    """Fit a field to the cloud; return it and the per-step log rows."""
    from tqdm import tqdm
    device = pick_device(s.device)
    torch.manual_seed(s.seed)
    field = SDFField(s).to(device)
    points = torch.from_numpy(cloud.points).to(device)
    normals = None if cloud.normals is None else torch.from_numpy(cloud.normals).to(device)
    mlp = [p for name, p in field.named_parameters() if not name.startswith("encoding.")]
    # [2]: beta2 = 0.99 and a tiny eps, so rarely-touched table entries still move.
    opt = torch.optim.Adam([dict(params=[field.encoding.table], lr=s.lr_table),
                            dict(params=mlp, lr=s.lr)], betas=(0.9, 0.99), eps=1e-15, fused=device.type != "mps")
    log, start = [], time.perf_counter()
    # disable=None: a bar on a terminal, none in a log file
    bar = tqdm(range(s.iters), disable=None if progress else True, desc="training", unit="step")
    for step in bar:
        pick = torch.randint(len(points), (s.batch,), device=device)
        off = torch.rand(s.batch, 3, device=device) * 2 - 1  # uniform in [-1, 1]^3
        x = torch.cat([points[pick], off])
        alpha = sp_alpha(step, s)
        f, grad = field_and_gradient(field, x, noisy_query(x, alpha) if alpha > 0 else None)
        terms = loss_terms(s, f, grad, None if normals is None else normals[pick], s.batch)
        total = sum(terms.values())
        opt.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(field.parameters(), 1.0)  # as the official SP code
        opt.step()
        log.append(dict(step=step, seconds=time.perf_counter() - start, alpha=alpha,
                        total=total.item(), **{k: v.item() for k, v in terms.items()}))
        if step % 10 == 0 or step == s.iters - 1:
            bar.set_postfix(loss=f"{log[-1]['total']:.3g}", alpha=f"{alpha:.3g}")
    return field, log


# ----------------------------------------------------------------------------
# Meshing: the field on a grid, in chunks, then marching cubes.


@torch.no_grad()
def evaluate_grid(field, resolution, chunk=2 ** 16):
    """f on resolution^3 points spanning [-1, 1]^3, as a float32 array [x, y, z].
    Points are made and evaluated a chunk at a time, so memory stays bounded."""
    device = next(field.parameters()).device
    axis = torch.linspace(-1, 1, resolution, device=device)
    values = np.empty(resolution ** 3, dtype=np.float32)
    for start in range(0, resolution ** 3, chunk):
        i = torch.arange(start, min(start + chunk, resolution ** 3), device=device)
        x = torch.stack([axis[i // resolution ** 2], axis[i // resolution % resolution],
                         axis[i % resolution]], -1)
        values[start:start + len(i)] = field(x).float().cpu().numpy()
    return values.reshape(resolution, resolution, resolution)


def extract_mesh(values, cloud: PointCloud):
    """Marching cubes at f = 0, mapped back to the input's original coordinates."""
    import trimesh
    from skimage.measure import marching_cubes
    if not values.min() < 0 < values.max():
        raise RuntimeError("the learned field has no zero crossing on the grid: no surface")
    h = 2 / (values.shape[0] - 1)
    # skimage's default winding makes the face normals point to increasing f: outward
    verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(h, h, h))
    verts = (verts - 1) / cloud.scale + cloud.center
    return trimesh.Trimesh(verts, faces, process=False)


# ----------------------------------------------------------------------------
# Outputs, written whole or not at all.


def write_atomic(path, write):
    """Call write(tmp_path) for a temporary file beside `path`, then rename it over
    `path`: a crash leaves no half-written output."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.stem, suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~UMASK)  # mkstemp makes it private; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


UMASK = os.umask(0)
os.umask(UMASK)


def write_csv(path, rows):
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    write_atomic(path, write)


def write_json(path, obj):
    write_atomic(path, lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=2) + "\n"))


def prepare_out_dir(out, inputs):
    """Create the output folder; refuse one we cannot write or one holding an input."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    outputs = {(out / name).resolve() for name in OUTPUT_FILES}
    for path in inputs:
        if path and Path(path).resolve() in outputs:
            raise UserError(f"--out {out}: would overwrite the input {path}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as e:
        raise UserError(f"--out {out}: cannot write there ({e.strerror})")
    return out


OUTPUT_FILES = ("mesh.ply", "losses.csv", "settings.json", "model.pt")


# ----------------------------------------------------------------------------
# Command line: one option per Settings field, plus the input and the output folder.


class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block: the bad-input contract
        raise UserError(message)


def make_parser():
    p = ArgumentParser(description="Fit a neural SDF to a point cloud (see the docstring).")
    p.add_argument("input", nargs="?", default=str(DEFAULT_INPUT),
                   help=".xyz point cloud (x y z [nx ny nz]) or mesh (.obj .ply .off .stl) "
                        "(default: shapes/creature.xyz)")
    p.add_argument("--out", help="output folder (default: out/<input name>/)")
    p.add_argument("--preset", choices=("cpu", "paper"), default="cpu",
                   help="cpu: the defaults below; paper: the official code's GPU size, "
                        + json.dumps(PAPER_PRESET) + " (default: cpu)")
    for f in dataclasses.fields(Settings):
        m, opt = f.metadata, "--" + f.name.replace("_", "-")
        if f.type is bool:
            p.add_argument(opt, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS,
                           help=m["help"])
            continue
        default = "" if f.default is None else f" (default: {f.default:.4g})" if isinstance(
            f.default, float) else f" (default: {f.default})"
        p.add_argument(opt, type=f.type, choices=m["choices"], default=argparse.SUPPRESS,
                       metavar=None if m["choices"] else f.type.__name__.upper(),
                       help=m["help"] + default)
    return p


def parse_args(argv):
    """The Settings, input and output folder of a command line."""
    args = vars(make_parser().parse_args(argv))
    inp, out, preset = args.pop("input"), args.pop("out"), args.pop("preset")
    try:
        s = Settings(**{**(PAPER_PRESET if preset == "paper" else {}), **args})
    except ValueError as e:
        raise UserError(str(e))
    return s, inp, out or str(Path("out") / Path(inp).stem)


def run(cloud: PointCloud, s: Settings, out, input_path, progress=True):
    """Train, mesh and write every output into the folder `out`."""
    say = print if progress else (lambda *a, **k: None)
    t0 = time.perf_counter()
    field, log = train(cloud, s, progress)
    t_train = time.perf_counter() - t0
    say(f"trained {s.iters} steps in {t_train:.1f} s ({1000 * t_train / s.iters:.0f} ms/step), "
        f"final loss {log[-1]['total']:.4g}")
    t0 = time.perf_counter()
    mesh = extract_mesh(evaluate_grid(field, s.resolution), cloud)
    say(f"meshed at {s.resolution}^3 in {time.perf_counter() - t0:.1f} s: "
        f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    out = Path(out)
    write_atomic(out / "mesh.ply", lambda tmp: mesh.export(tmp))
    write_csv(out / "losses.csv", log)
    write_json(out / "settings.json", dict(input=str(input_path), **dataclasses.asdict(s)))
    write_atomic(out / "model.pt", lambda tmp: torch.save(field.state_dict(), tmp))
    say(f"wrote {', '.join(OUTPUT_FILES)} to {out}/")
    return field, mesh, log


def main(argv=None):
    try:
        s, inp, out = parse_args(sys.argv[1:] if argv is None else argv)
        pick_device(s.device)
        t0 = time.perf_counter()
        cloud = load_input(inp, s)
        if s.w_normal > 0 and cloud.normals is None:
            raise UserError(f"{inp}: has no normals (3 columns), but the normal loss needs them "
                            f"(--w-normal {s.w_normal:g}): use --loss hotspot, or --w-normal 0")
        print(f"read {len(cloud.points)} points{' with normals' if cloud.normals is not None else ''}"
              f" from {inp} in {time.perf_counter() - t0:.1f} s")
        out = prepare_out_dir(out, [inp])
        run(cloud, s, out, inp)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted; nothing was written", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
