"""
sp_sdf.py: fit a neural signed distance field (SDF) to a point cloud, in one file.

The field is a multiresolution hash encoding [2] followed by a small MLP. It is trained with
the SIREN losses [3] (surface, normal, eikonal, off-surface), the HotSpot heat loss [4], or by
default SIREN's with the heat loss for the off-surface one, and with stochastic preconditioning
(SP) [1]: during the first part of training the hash grid is queried at x + noise, which turns
the optimisation of a sharp field into that of a blurred one. Marching cubes extracts the surface.

Equation numbers (2)-(15) refer to the report this project reimplements ("Stochastic
Preconditioning for Neural Field Optimization: An Experimental Study").

Part one is the method, the plain way, in the order it runs: settings, encoding, field, losses, SP,
training, meshing. Part two is the workbench around it: the same field computed faster, input
files, memory, metrics, pictures, outputs and the command line.

    python sp_sdf.py                            # fit a shipped shape (shapes/)
    python sp_sdf.py bunny.xyz --noise sine     # SIREN-format x y z nx ny nz
    python sp_sdf.py mesh.obj --loss hotspot    # a mesh is sampled into points

References
[1] Ling et al. Stochastic preconditioning for neural field optimization. ACM TOG 44(4), 2025.
[2] Mueller et al. Instant neural graphics primitives with a multiresolution hash encoding. TOG 2022.
[3] Sitzmann et al. Implicit neural representations with periodic activation functions. NeurIPS 2020.
[4] Wang et al. HotSpot: SDF optimization with an asymptotically sufficient condition. CVPR 2025.
[5] Jacobson et al. Robust inside-outside segmentation using generalized winding numbers. TOG 2013;
    Barill et al. Fast winding numbers for soups and clouds. TOG 2018.
"""
import argparse
import csv
import ctypes
import dataclasses
import errno
import functools
import importlib.util
import io
import itertools
import json
import math
import operator
import os
import statistics
import sys
import tempfile
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

DEFAULT_INPUT = Path(__file__).resolve().parent / "shapes" / "creature.xyz"
DIAGONAL = 1.9  # inputs are scaled so that their bounding-box diagonal is this long

# ============================================================================
# Part one, the method: settings, the hash encoding, the field, the losses, SP, training, meshing.
# ============================================================================
# Settings: every knob of the method, with its reason. The CLI is made from it.
def knob(default, help, choices=None, ge=None, gt=None, le=None):
    """A settings field: its default, a help text, and the values that make sense."""
    return dataclasses.field(default=default, metadata=dict(help=help, choices=choices, ge=ge, gt=gt, le=le))

@dataclasses.dataclass
class Settings:
    # A knob at None is open: __post_init__ fills it from three tables (below), each only where it is still None,
    # in this order: SETUPS[preset], LOSS_PRESETS[loss], SCHEDULES[noise]. A setup names the loss, a loss the
    # schedule; an option given wins. (So change preset, loss or noise with a new Settings, not dataclasses.replace.)
    preset: str = knob("cpu", "a whole setup: cpu, ours; report, the report's as written; paper, the official code's")
    # training
    iters: int | None = knob(None, "training steps", ge=1)
    batch: int | None = knob(None, "surface points per step, as many off-surface ones (the report's text: 250k)", ge=1)
    chunk: int = knob(2 ** 15, "points evaluated at once: memory grows with this, not with --batch", ge=1)
    # the official code's 1e-4 suits its 8000 steps of 250k points
    lr: float | None = knob(None, "Adam learning rate of the MLP", gt=0)
    lr_table: float | None = knob(None, "the hash table's Adam learning rate", gt=0)
    # a constant rate leaves Adam's last steps, noise and all, in the surface as grain: let it settle
    lr_decay: float | None = knob(None, "share of training, at the end, over which both learning rates fall along a "
                                "half cosine to --lr-floor times their start (0: constant)", ge=0, le=1)
    lr_floor: float = knob(0.01, "the learning rates at the last step, a fraction of their start", gt=0, le=1)
    seed: int = knob(0, "random seed: the same seed repeats a run on the same machine, to rounding",
                     ge=0, le=2 ** 32 - 1)
    device: str = knob("auto", "auto picks cuda, then mps, then cpu", choices=("auto", "cpu", "cuda", "mps"))
    # losses (6) and (10)
    loss: str | None = knob(None, "siren-heat: (6) with the heat loss (9) as the off-surface loss (5); siren: (6); "
                            "official: the official SP code's (6), with SP constant; hotspot: (10), without normals")
    w_surface: float | None = knob(None, "weight of the surface loss (2)", ge=0)
    w_normal: float | None = knob(None, "weight of the normal loss (3)", ge=0)
    w_eikonal: float | None = knob(None, "weight of the eikonal loss (4) at first", ge=0)
    w_offsurface: float | None = knob(None, "weight of the off-surface loss (5)", ge=0)
    w_heat: float | None = knob(None, "weight of the heat loss (9) at first", ge=0)
    normal_form: str = knob("cos", "the normal loss (3) as 1 - cos(grad f, n), the official code's, or as "
                                   "1 - grad f . n, the report's formula", choices=("cos", "dot"))
    eikonal_form: str | None = knob(None, "the eikonal loss (4) as | |grad f| - 1 |, the report's, or its square, "
                                    "the official code's", choices=("abs", "square"))
    gamma: float = knob(100.0, "decay of the off-surface loss (5): exp(-gamma |f|)", gt=0)
    heat_lambda: float | None = knob(None, "lambda of the heat loss (9) at first", gt=0)
    # HotSpot's schedules (ramp): a small lambda clears far false surfaces; growing, it tends to the SDF (15)
    eikonal_ramp: float | None = knob(None, "eikonal weight at the end / at first", gt=0)
    eikonal_hold: float | None = knob(None, "... held for this share", ge=0, le=1)
    heat_ramp: float | None = knob(None, "heat weight at the end / at first", gt=0)
    heat_hold: float | None = knob(None, "... held for this share", ge=0, le=1)
    lambda_ramp: float | None = knob(None, "lambda at the end / at first", gt=0)
    lambda_hold: float | None = knob(None, "... held for this share", ge=0, le=1)
    # HotSpot's off-surface samples: half where the shape is, weighted so that the heat term estimates (9)
    off_gaussian: float | None = knob(None, "fraction of the off-surface points from N(0, off_sigma^2 I) "
                                            "(the rest uniform)", ge=0, le=1)
    off_sigma: float = knob(0.354, "standard deviation of that Gaussian, per axis", gt=0, le=2)
    importance: bool = knob(True, "weight the heat term's samples by uniform / sampling density")
    # stochastic preconditioning: noise names an entry of SCHEDULES (below, with SP); left open, the loss names it
    noise: str | None = knob(None, "SP schedule of alpha")
    alpha: float | None = knob(None, "SP noise standard deviation at the start, a fraction of the diagonal", ge=0)
    sp_frac: float | None = knob(None, "fraction of training with SP noise, after which alpha is 0", ge=0, le=1)
    exp_floor: float = knob(0.01, "exp: alpha decays to this fraction of its start", gt=0, le=1)
    sine_cycles: float = knob(5.0, "sine: number of oscillations N_osc during the SP phase", ge=0)
    alpha_final: float = knob(0.0, "sine: alpha_final of the report's formula (diagonal fraction)", ge=0)
    # the field; 2^16 table rows, not the official 2^19: a step 1.4 times faster, for a few more specks (README)
    levels: int = knob(16, "hash-grid levels", ge=1)
    features: int = knob(2, "features per level", ge=1)
    log2_table: int | None = knob(None, "log2 of the hash-table rows per level (the official code: 19)", ge=4, le=24)
    base_res: int = knob(16, "grid resolution of the coarsest level", ge=1)
    finest_res: int = knob(2048, "grid resolution of the finest level", ge=1, le=2 ** 16)
    smoothstep: bool = knob(False, "interpolate with smoothstep t^2(3-2t), which makes grad f continuous")
    fast: bool = knob(True, "FastSDFField; --no-fast: the plain SDFField, the same computation, slower")
    hidden: int | None = knob(None, "MLP width", ge=1)
    layers: int | None = knob(None, "MLP hidden layers", ge=1)
    skip: int | None = knob(None, "hidden layer that gets the input again (0: none)", ge=0)
    activation: str = knob("softplus", "softplus (beta 100) or relu, (7)-(8)", choices=("softplus", "relu"))
    weight_norm: bool | None = knob(None, "weight normalisation, W = g V / |V|, of every layer (the official code)")
    # 0.1 as the official code: the untrained field then has no inside (geometric_init), hence no false one
    init_radius: float = knob(0.1, "the untrained field is about the SDF of a sphere of this radius", gt=0)
    # data and output
    input_noise: float = knob(0.0, "Gaussian noise added to the input, a fraction of the diagonal", ge=0)
    mesh_points: int = knob(250_000, "points sampled from a mesh input", ge=1)
    # where a mesh's parts overlap (the cow's head), faces inside the solid would leave hollow specks
    drop_inner: bool = knob(True, "drop the points of a mesh that have its solid on both sides")
    resolution: int = knob(256, "marching-cubes grid points per axis", ge=2, le=1024)
    lipschitz: float = knob(2.0, "meshing computes f only where the surface can be if |grad f| <= this "
                                 "(0: everywhere)", ge=0)
    up: str = knob("auto", "the previews' up axis; auto: y for an .obj (the OBJ convention), else z",
                   choices=("auto", "x", "y", "z"))
    samples: int = knob(100_000, "points sampled for each metric", ge=1, le=10_000_000)
    pictures: bool = knob(True, "draw the PNGs; --no-pictures: the mesh, the numbers and the model only")

    def __post_init__(self):
        for chooser, table in PRESET_TABLES.items():  # in order: a setup names its loss, a loss its schedule
            if (choice := getattr(self, chooser)) not in table:
                raise ValueError(f"--{chooser} must be one of {', '.join(table)}, got {choice!r}")
            for name, value in table[choice].items():
                if name != "alpha_at" and getattr(self, name) is None:  # a knob the user left open
                    setattr(self, name, value)
        for f in dataclasses.fields(self):
            check_knob(f, getattr(self, f.name))  # its range or choices (part two, the command line)
        if self.skip == 1 or self.skip > self.layers:
            raise ValueError(f"--skip must be 0 or between 2 and --layers ({self.layers}), got {self.skip}")
        if not any(getattr(self, "w_" + name) > 0 for name in LOSS_TERMS):
            raise ValueError("at least one loss weight (--w-surface ... --w-heat) must be > 0")
        if self.finest_res < self.base_res:
            raise ValueError(f"--finest-res must be >= --base-res ({self.base_res}), got {self.finest_res}")

# --preset: cpu, ours, a field and batch sized for a CPU, rates that settle at the end; report, the report's
# setup as written on our field (loss (6), SP exp from 2 % over the first third, rates constant as in the official
# code it ran); paper, the official code's GPU setup, its loss and SP (alpha 0.02 of its [0, 1] cube, 2.1 % of
# the diagonal, over the first quarter). A setup's alpha and SP phase hold for whichever schedule runs under it.
CPU = dict(iters=500, batch=10_000, lr=1e-3, lr_decay=0.4, log2_table=16, hidden=64, layers=2, skip=0,
           weight_norm=False, loss="siren-heat")
SETUPS = {
    "cpu": CPU,
    "report": dict(CPU, loss="siren", alpha=0.02, sp_frac=1 / 3, lr_decay=0.0),
    "paper": dict(iters=8000, batch=250_000, lr=1e-4, lr_table=1e-4, lr_decay=0.0, log2_table=19, hidden=256,
                  layers=6, skip=4, weight_norm=True, loss="official", alpha=0.021, sp_frac=0.25),
}

# The report's weights for (6); the official code squares its eikonal residual and weighs it 50. For (10)
# HotSpot's, with heat 40 (its 20 weighs two estimates of (9)), eikonal 3 and no SP (tutorial, 6). The default
# is (6) with (9) for (5): (5) cannot move a false surface (it pushes f from 0 on both sides), (9) can; beside
# (9) the eikonal weight grows tenfold once SP is over, or f stays flat (|grad f| 0.5 to 0.6) by the surface.
# The table's rate: 1e-3 for (6), 3e-3 for (10) (tutorial, 7). The ramps and holds are loss_weights' schedules.
LOSS_PRESETS = {
    "siren-heat": dict(w_surface=3e3, w_normal=1e2, w_eikonal=5.0, eikonal_form="abs", w_offsurface=0.0, w_heat=40.0,
                       heat_lambda=3.0, eikonal_ramp=10.0, eikonal_hold=0.5, heat_ramp=0.1, heat_hold=0.8,
                       lambda_ramp=10.0, lambda_hold=0.2, off_gaussian=0.5, noise="exp", lr_table=1e-3),
    "siren": dict(w_surface=3e3, w_normal=1e2, w_eikonal=5.0, eikonal_form="abs", w_offsurface=1e2, w_heat=0.0,
                  heat_lambda=15.0, eikonal_ramp=1.0, eikonal_hold=1.0, heat_ramp=1.0, heat_hold=1.0,
                  lambda_ramp=1.0, lambda_hold=1.0, off_gaussian=0.0, noise="exp", lr_table=1e-3),
    "official": dict(w_surface=3e3, w_normal=1e2, w_eikonal=50.0, eikonal_form="square", w_offsurface=1e2,
                     w_heat=0.0, heat_lambda=15.0, eikonal_ramp=1.0, eikonal_hold=1.0, heat_ramp=1.0, heat_hold=1.0,
                     lambda_ramp=1.0, lambda_hold=1.0, off_gaussian=0.0, noise="constant", lr_table=1e-3),
    "hotspot": dict(w_surface=350.0, w_normal=0.0, w_eikonal=3.0, eikonal_form="abs", w_offsurface=0.0, w_heat=40.0,
                    heat_lambda=3.0, eikonal_ramp=10.0, eikonal_hold=0.2, heat_ramp=0.1, heat_hold=0.8,
                    lambda_ramp=10.0, lambda_hold=0.2, off_gaussian=0.5, noise="none", lr_table=3e-3),
}

# ----------------------------------------------------------------------------
# Data: an oriented point cloud, normalised to the box of diagonal 1.9 at the origin (load_input, part two).
@dataclasses.dataclass
class PointCloud:
    points: np.ndarray          # (N, 3) float32, normalised coordinates
    normals: np.ndarray | None  # (N, 3) unit outward normals, or None for an x y z file
    center: np.ndarray          # original = normalised / scale + center
    scale: float
    gt_mesh: object = None      # a trimesh.Trimesh in original coordinates, when known

# ----------------------------------------------------------------------------
# Hash encoding [2]: features of x, interpolated from grids of 16 resolutions.
class HashEncoding(nn.Module):
    """Multiresolution hash encoding of points in [-1, 1]^dim (dim = 1, 2 or 3), the plain way.

    Level l is a grid of resolution floor(base * b^l), b such that the last is the finest. Each grid
    vertex owns F features, a column of the table (F, rows). A coarse level whose (res+1)^dim vertices
    fit in T rows stores one row per vertex; a finer one shares T rows through [2]'s spatial hash
    xor_k(i_k * prime_k) mod T, whose collisions the MLP sorts out. x's features at a level
    interpolate those of its cell's 2^dim corners."""
    PRIMES = (1, 2654435761, 805459861)

    def __init__(self, dim=3, levels=16, features=2, log2_table=16, base_res=16, finest_res=2048, smoothstep=False):
        super().__init__()
        growth = math.exp((math.log(finest_res) - math.log(base_res)) / max(levels - 1, 1))
        # the 1e-6 guards floating point: 16 * growth**15 evaluates to 2047.9999...
        self.resolutions = [math.floor(base_res * growth ** l + 1e-6) for l in range(levels)]
        self.table_size = 2 ** log2_table
        sizes = [min((r + 1) ** dim, self.table_size) for r in self.resolutions]
        self.offsets = [sum(sizes[:l]) for l in range(levels)]  # each level's first row
        self.n_dense = sum((r + 1) ** dim <= self.table_size for r in self.resolutions)  # dense: a prefix
        self.dim, self.levels, self.smoothstep, self.out_dim = dim, levels, smoothstep, levels * features
        # [2] initialises the table uniformly in +-1e-4, so the encoding starts near zero
        self.table = nn.Parameter(torch.empty(features, sum(sizes)).uniform_(-1e-4, 1e-4))

    def forward(self, x):
        """x (N, dim), clamped to the box -> features (N, F * levels); feature f of level l is column
        f * levels + l."""
        x = x.clamp(-1, 1)
        per_level = []
        for level, res in enumerate(self.resolutions):
            p = (x + 1) / 2 * res                               # x in grid units
            lower = p.detach().floor().clamp(max=res - 1)       # the cell (x = 1: the last one)
            t = p - lower                                       # where x lies in it, [0, 1]^dim
            if self.smoothstep:  # t^2 (3 - 2t) instead of t: grad f continuous across cells
                t = t * t * (3 - 2 * t)
            value = 0
            for corner in itertools.product((0, 1), repeat=self.dim):   # c_k = 0 or 1 per axis
                weight = math.prod(t[:, k] if c else 1 - t[:, k] for k, c in enumerate(corner))
                vertex = [lower[:, k].long() + c for k, c in enumerate(corner)]
                rows = self.offsets[level] + self.vertex_row(vertex, res)
                value = value + weight[:, None] * self.table[:, rows].T
            per_level.append(value)                             # (N, F)
        return torch.stack(per_level, 2).flatten(1)

    def vertex_row(self, i, res):
        """The row, within its level, of the vertices i = [i_0, ...] (a tensor per axis): sum_k i_k
        (res+1)^k on a dense level, else the hash (in int64, whose low 32 bits are tiny-cuda-nn's uint32
        products; mod T keeps the low bits)."""
        if (res + 1) ** self.dim <= self.table_size:
            return sum(i_k * (res + 1) ** k for k, i_k in enumerate(i))
        h = functools.reduce(operator.xor, [i_k * prime for i_k, prime in zip(i, self.PRIMES)])
        return h & (self.table_size - 1)

# ----------------------------------------------------------------------------
# Field: f(x) = MLP(concat(x, encoding(x))), initialised as a sphere's SDF.
class SDFField(nn.Module):
    """The field, the plain way: nn.Linear layers, and grad f by autograd. With SP the grid is queried
    at q = x + noise (reflected into the box), the MLP sees the clean x, as in the official code. To
    try another encoding: a module with HashEncoding's arguments and an `out_dim`, mapping (N, dim)
    points to (N, out_dim); set `Encoding` to it, use --no-fast."""
    Encoding = HashEncoding

    def __init__(self, s: Settings, dim=3):
        super().__init__()
        self.encoding = self.Encoding(dim, s.levels, s.features, s.log2_table, s.base_res, s.finest_res, s.smoothstep)
        self.dim, self.skip = dim, s.skip
        in_dim = dim + self.encoding.out_dim
        self.hidden = nn.ModuleList()
        for l in range(s.layers):  # the skip layer sees concat(h, input) / sqrt(2)
            extra = in_dim if l + 1 == s.skip else 0
            self.hidden.append(nn.Linear((s.hidden if l else in_dim) + extra, s.hidden))
        self.out = nn.Linear(s.hidden, 1)
        self.act = nn.Softplus(beta=100) if s.activation == "softplus" else nn.ReLU()
        self.geometric_init(s.init_radius)
        if s.weight_norm:  # g and V start from the initial W, so f is unchanged
            for layer in [*self.hidden, self.out]:
                nn.utils.parametrizations.weight_norm(layer)

    @torch.no_grad()
    def geometric_init(self, radius):
        """SAL/IDR initialisation: hidden weights N(0, 2/width) and a last layer of mean sqrt(pi/width)
        make a ReLU-like MLP compute |x| in expectation, the bias -radius a sphere's SDF (Softplus
        rounds the tip: at width 64 f(0) is about 0.11 - radius). The encoding's input weights start at 0:
        the grid adds detail later."""
        for layer in self.hidden:
            nn.init.normal_(layer.weight, 0.0, math.sqrt(2 / layer.out_features))
            nn.init.zeros_(layer.bias)
        for layer in [self.hidden[0]] + ([self.hidden[self.skip - 1]] if self.skip else []):
            layer.weight[:, -self.encoding.out_dim:] = 0  # encoding part of the input
        nn.init.normal_(self.out.weight, math.sqrt(math.pi / self.out.in_features), 1e-4)
        nn.init.constant_(self.out.bias, -radius)

    def forward(self, x, noise=None):
        """f at the points x (N, dim), as (N,); SP's `noise` (N, dim) moves the grid's query."""
        q = x if noise is None else reflect_into_box(x + noise)[0]
        inp = torch.cat([x, self.encoding(q)], 1)
        h = inp
        for l, layer in enumerate(self.hidden):
            if l + 1 == self.skip:
                h = torch.cat([h, inp], 1) / math.sqrt(2)
            h = self.act(layer(h))
        return self.out(h)[:, 0]

    def sdf_and_grad(self, x, noise=None):
        """f (N,) and grad_x f (N, dim). create_graph=True keeps the graph of grad f, so that the losses
        of grad f, (3) and (4), can be differentiated in turn."""
        with torch.enable_grad():
            x = x if x.requires_grad else x.detach().requires_grad_()
            f = self(x, noise)
            (grad,) = torch.autograd.grad(f.sum(), x, create_graph=True)
        return f, grad

def make_field(s: Settings, dim=3):
    """The field that Settings.fast chooses, untrained: SDFField, or FastSDFField (part two), the
    same computation, faster."""
    return (FastSDFField if s.fast else SDFField)(s, dim)

# ----------------------------------------------------------------------------
# Losses: each term is a Monte-Carlo estimate of the report's integral.
def surface_loss(f_surface):
    """(2): the field vanishes on the surface samples."""
    return f_surface.abs().mean()

def normal_loss(grad_surface, normals, form="cos"):
    """(3): the gradient points along the normal. By default the cosine, as SIREN does, so that this
    term sets the direction and leaves the length to (4); "dot" is (3) as written."""
    if form == "dot":
        return (1 - (grad_surface * normals).sum(-1)).mean()
    return (1 - F.cosine_similarity(grad_surface, normals, dim=-1)).mean()

def eikonal_loss(grad, form="abs"):
    """(4): |grad f| = 1 everywhere, the residual's absolute value as in the report, or with "square"
    its square, as the official SP code."""
    residual = grad.norm(dim=-1) - 1
    return (residual.abs() if form == "abs" else residual.pow(2)).mean()

def offsurface_loss(f_off, gamma):
    """(5): penalise small |f| away from the surface: no spurious zero level sets."""
    return torch.exp(-gamma * f_off.abs()).mean()

def heat_loss(f_off, grad_off, lam, weight=None):
    """(9): HotSpot's heat energy, an integral over the box [-1, 1]^dim: the mean over the samples
    (weighted by their importance weights, offsurface_points) times the box's volume. Its minimiser
    h = exp(-lambda |f|) solves the screened Poisson equation (11), which tends to the eikonal
    equation (15) as lambda grows; unlike (4) alone it rules out fields that fold back to zero."""
    heat = 0.5 * torch.exp(-2 * lam * f_off.abs()) * (grad_off.pow(2).sum(-1) + 1)
    return (heat if weight is None else heat * weight).mean() * 2 ** grad_off.shape[-1]

LOSS_TERMS = ("surface", "normal", "eikonal", "offsurface", "heat")

def ramp(t, start, factor, hold):
    """HotSpot's schedule at the fraction t of training: `start` until t = hold, then linear to
    factor * start at t = 1."""
    return start if t <= hold else start * (1 + (factor - 1) * (t - hold) / (1 - hold))

def loss_weights(t, s: Settings):
    """Each term's weight, and the heat loss's lambda, at the fraction t of training (ramp)."""
    weights = {name: getattr(s, "w_" + name) for name in LOSS_TERMS}
    weights["eikonal"] = ramp(t, s.w_eikonal, s.eikonal_ramp, s.eikonal_hold)
    weights["heat"] = ramp(t, s.w_heat, s.heat_ramp, s.heat_hold)
    weights["lambda"] = ramp(t, s.heat_lambda, s.lambda_ramp, s.lambda_hold)
    return weights

def loss_terms(s: Settings, f, grad, normals, n_surface, batch=None, weights=None, importance=None):
    """The terms of the loss w_surface (2) + w_normal (3) + w_eikonal (4) + w_offsurface (5) + w_heat (9):
    (6) with w_heat = 0, the default with w_offsurface = 0, (10) with w_normal = w_offsurface = 0; a term
    of weight 0 is left out. `weights`: loss_weights at this step (default the start). The first n_surface
    rows of f and grad are surface samples, the rest off-surface ones (with the heat term's `importance`
    weights). In a chunk of a batch of `batch` + `batch` points a term counts by the chunk's share of its
    points, so that the chunks add up."""
    w = weights or loss_weights(0.0, s)
    share = lambda n, of=1: 1.0 if batch is None else n / (of * batch)  # the chunk's part of the term's points
    on, off = slice(None, n_surface), slice(n_surface, None)
    n_off, terms = len(f) - n_surface, {}
    if w["surface"] > 0 and n_surface:
        terms["surface"] = w["surface"] * share(n_surface) * surface_loss(f[on])
    if w["normal"] > 0 and n_surface:
        terms["normal"] = w["normal"] * share(n_surface) * normal_loss(grad[on], normals, s.normal_form)
    if w["eikonal"] > 0:  # on every sample
        terms["eikonal"] = w["eikonal"] * share(len(f), 2) * eikonal_loss(grad, s.eikonal_form)
    if w["offsurface"] > 0 and n_off:
        terms["offsurface"] = w["offsurface"] * share(n_off) * offsurface_loss(f[off], s.gamma)
    if w["heat"] > 0 and n_off:
        terms["heat"] = w["heat"] * share(n_off) * heat_loss(f[off], grad[off], w["lambda"], importance)
    return terms

def offsurface_points(n, dim, s: Settings, device):
    """n off-surface points in the box [-1, 1]^dim, a fraction s.off_gaussian from N(0, off_sigma^2 I)
    cut to the box, the rest uniform; and their importance weights, the uniform density over the
    mixture's, so that a weighted mean estimates the mean over the box."""
    n_gauss = round(n * s.off_gaussian)
    x = torch.cat([torch.rand(n - n_gauss, dim, device=device) * 2 - 1,
                   torch.randn(n_gauss, dim, device=device) * s.off_sigma])
    while (out := x.abs().amax(1) > 1).any():  # only the Gaussian's can fall out
        x[out] = torch.randn(int(out.sum()), dim, device=device) * s.off_sigma
    if not s.importance or n_gauss == 0:
        return x, None
    uniform, share = 2.0 ** -dim, n_gauss / n
    inside = math.erf(1 / (s.off_sigma * math.sqrt(2))) ** dim  # the Gaussian's mass in the box
    gauss = torch.exp(-x.pow(2).sum(1) / (2 * s.off_sigma ** 2)) / (
        (2 * math.pi) ** (dim / 2) * s.off_sigma ** dim * inside)
    return x, uniform / ((1 - share) * uniform + share * gauss)

# ----------------------------------------------------------------------------
# Stochastic preconditioning [1]: query the hash grid at x + alpha * N(0, I).
# The schedules: alpha at the fraction t in [0, 1) of the SP phase, as a fraction of the diagonal.
def no_noise(t, s: Settings):
    return 0.0

def constant(t, s: Settings):
    return s.alpha

def exponential(t, s: Settings):  # alpha exp_floor^t: from alpha down to exp_floor alpha
    return s.alpha * s.exp_floor ** t

def sine(t, s: Settings):  # the report's formula, with T = the SP phase and alpha_init = alpha
    wave = (1 + math.cos(2 * math.pi * s.sine_cycles * t)) / 2
    return s.alpha_final + (s.alpha - s.alpha_final) * (1 - t) * wave

# --noise NAME: the schedule `alpha_at` and, for the knobs left open, alpha at the start and the SP phase's
# share of training. exp: 20 % of the diagonal over the first half, not the report's 2 % over a third, so
# that in 500 steps the MLP fits the coarse shape before the grid fits the details (tutorial, 7).
SCHEDULES = {
    "none": dict(alpha_at=no_noise, alpha=0.0, sp_frac=0.0),
    "exp": dict(alpha_at=exponential, alpha=0.2, sp_frac=0.5),
    "constant": dict(alpha_at=constant, alpha=0.02, sp_frac=1 / 3),
    "sine": dict(alpha_at=sine, alpha=0.4, sp_frac=0.5),
}
PRESET_TABLES = dict(preset=SETUPS, loss=LOSS_PRESETS, noise=SCHEDULES)  # the knobs that name presets, in order

def sp_alpha(step, s: Settings):
    """alpha at a training step. Every schedule stops at the end of the SP phase: alpha is exactly 0
    afterwards, so the rest of training fits the sharp field (in the report's Fig. 3 the SP run's
    losses catch up with the baseline's there)."""
    end = s.sp_frac * s.iters
    return 0.0 if step >= end else SCHEDULES[s.noise]["alpha_at"](step / end, s)

def reflect_into_box(x):
    """Fold coordinates back into [-1, 1] like a mirror at the walls (a triangle wave of period 4), so
    noisy queries stay on the grid; return them and their slope, -1 where the mirror turned them."""
    y = torch.remainder(x + 1, 4)
    mirrored = y > 2
    return torch.where(mirrored, 4 - y, y) - 1, 1 - 2 * mirrored.to(x.dtype)

def sp_noise(x, alpha):
    """SP's offsets of the grid's queries, alpha * diagonal * N(0, I), one per point of x."""
    return alpha * DIAGONAL * torch.randn_like(x)

# ----------------------------------------------------------------------------
# Training: Adam on the loss, a fresh batch each step, SP's alpha and the learning rates on schedules.
def make_optimizer(field, s: Settings):
    """Adam with [2]'s beta2 = 0.99 and tiny eps, so rarely-touched table entries still move; the table
    and the MLP have their own learning rates. fused: one pass over the table instead of a dozen."""
    device = next(field.parameters()).device
    mlp = [p for name, p in field.named_parameters() if not name.startswith("encoding.")]
    return torch.optim.Adam([dict(params=list(field.encoding.parameters()), lr=s.lr_table),
                             dict(params=mlp, lr=s.lr)], betas=(0.9, 0.99), eps=1e-15,
                            fused=device.type in ("cpu", "cuda"))

def lr_factor(step, s: Settings):
    """Both learning rates at a step, as a fraction of their start: 1, then over the last s.lr_decay of
    training a half cosine down to s.lr_floor at the last step."""
    begin = (1 - s.lr_decay) * s.iters
    t = min(max(step + 1 - begin, 0) / max(s.iters - begin, 1), 1)  # 0 until begin, 1 at the last step
    return s.lr_floor + (1 - s.lr_floor) * (1 + math.cos(math.pi * t)) / 2

def training_step(field, opt, points, normals, s: Settings, alpha, weights=None):
    """One Adam step on the loss (6) or (10) with the terms' `weights`, on a fresh batch of s.batch
    surface points and as many off-surface ones, back-propagated a chunk of s.chunk points at a time
    (memory is set by the chunk; the gradients add up to the batch's). Returns the terms as numbers."""
    pick = torch.randint(len(points), (s.batch,), device=points.device)
    off, importance = offsurface_points(s.batch, points.shape[1], s, points.device)
    x = torch.cat([points[pick], off])
    normals = None if normals is None else normals[pick]
    noise = sp_noise(x, alpha) if alpha > 0 else None  # drawn per point, for the whole batch
    opt.zero_grad(set_to_none=True)
    totals = {}
    n_chunks = -(-len(x) // s.chunk)  # chunks of equal size: freed memory fits the next one
    for start, end in itertools.pairwise(len(x) * c // n_chunks for c in range(n_chunks + 1)):
        rows = slice(start, end)
        f, grad = field.sdf_and_grad(x[rows], None if noise is None else noise[rows])
        n_surface = min(max(s.batch - start, 0), len(f))  # surface points come first
        off_rows = slice(start + n_surface - s.batch, end - s.batch)
        terms = loss_terms(s, f, grad, None if normals is None else normals[start:start + n_surface],
                           n_surface, s.batch, weights, None if importance is None else importance[off_rows])
        if terms:  # a chunk of off-surface points only has no terms of the surface's
            sum(terms.values()).backward()
        for name, term in terms.items():
            totals[name] = totals.get(name, 0.0) + term.detach()
    nn.utils.clip_grad_norm_(field.parameters(), 1.0)  # as the official SP code
    opt.step()
    return {name: total.item() for name, total in totals.items()}

def training(cloud: PointCloud, s: Settings, field=None):
    """The training loop, a step at a time: after each step, yield the field and the step's log row
    (playground2d.py's live view draws between them)."""
    device = pick_device(s.device)  # cuda, mps or cpu (part two)
    torch.manual_seed(s.seed)
    dim = cloud.points.shape[1]  # 3, or 1 and 2 in playground2d.py
    field = (make_field(s, dim) if field is None else field).to(device)
    points = torch.from_numpy(cloud.points).to(device)
    normals = None if cloud.normals is None else torch.from_numpy(cloud.normals).to(device)
    opt = make_optimizer(field, s)
    schedule = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: lr_factor(step, s))
    start = time.perf_counter()
    for step in range(s.iters):
        alpha, (lr_table, lr) = sp_alpha(step, s), schedule.get_last_lr()
        terms = training_step(field, opt, points, normals, s, alpha, loss_weights(step / s.iters, s))
        schedule.step()
        yield field, dict(step=step, seconds=time.perf_counter() - start, alpha=alpha, lr=lr,
                          lr_table=lr_table, total=sum(terms.values()), **terms)

def train(cloud: PointCloud, s: Settings, progress=True, field=None):
    """Fit a field (by default a new one, make_field) to the cloud; return it and the per-step log."""
    from tqdm import tqdm
    log = []
    # disable=None: a bar on a terminal, none in a log file
    with tqdm(total=s.iters, disable=None if progress else True, desc="training", unit="step") as bar:
        for field, row in training(cloud, s, field):
            log.append(row)
            bar.update()
            bar.set_postfix(loss=f"{row['total']:.3g}", alpha=f"{row['alpha']:.3g}", refresh=False)
    return field, log

# ----------------------------------------------------------------------------
# Meshing: the field on a grid, in chunks, then marching cubes.
@torch.no_grad()
def evaluate_grid(field, resolution, lipschitz=2.0, block=4, chunk=2 ** 14):
    """f on resolution^3 points spanning [-1, 1]^3, as a float32 array [x, y, z], for marching cubes,
    which needs f itself only in the cubes where its sign changes.

    f is first computed on a coarse grid, every `block` points: each point is within r = sqrt(3)
    block / 2 spacings of a coarse point c. If |grad f| <= L = lipschitz (the eikonal loss (4) keeps
    it near 1) and |f(c)| > L (r + sqrt(3)) spacings, f has c's sign there and in every cube around
    the point: it takes f(c). So do the points whose c has only neighbours of its own sign, however
    steep f is. The others are computed exactly (all of them for lipschitz = 0)."""
    device = next(field.parameters()).device
    res, spacing = resolution, 2 / (resolution - 1)

    def f_at(index):  # f at the grid points of integer coordinates `index` (P, 3)
        return torch.cat([field(index[i:i + chunk].float() * spacing - 1)
                          for i in range(0, len(index), chunk)])

    if lipschitz > 0:
        coarse_axis = (torch.arange(-(-(res - 1) // block) + 1, device=device) * block).clamp(max=res - 1)
        coarse = f_at(torch.cartesian_prod(*[coarse_axis] * 3)).view((len(coarse_axis),) * 3)
        positive = (coarse > 0).float()[None, None]
        mixed = (F.max_pool3d(positive, 3, 1, 1) + F.max_pool3d(-positive, 3, 1, 1))[0, 0] > 0  # max > min
        near = mixed | (coarse.abs() <= lipschitz * (block / 2 + 1) * math.sqrt(3) * spacing)
        nearest = (torch.arange(res, device=device) + block // 2) // block  # per axis
        at = nearest[:, None, None], nearest[None, :, None], nearest[None, None, :]
        values, exact = coarse[at], near[at]
    else:
        values = torch.empty(res, res, res, device=device)
        exact = torch.ones(res, res, res, dtype=torch.bool, device=device)
    for start in range(0, res, 16):  # a slab of x at a time: the index list stays small
        index = exact[start:start + 16].nonzero()
        index[:, 0] += start
        if len(index):
            values[index.unbind(1)] = f_at(index)
    return values.cpu().numpy()

def extract_mesh(values, cloud: PointCloud):
    """Marching cubes at f = 0, mapped back to the input's original coordinates."""
    import trimesh
    from skimage.measure import marching_cubes
    if not np.isfinite(values).all():
        raise UserError("training diverged: the field is NaN or infinite; try a lower --lr-table / --lr")
    if not values.min() < 0 < values.max():
        raise UserError("the learned field has no zero crossing on the grid, so no surface: "
                        "try more --iters, or a --init-radius that fits the shape")
    spacing = 2 / (values.shape[0] - 1)
    # skimage's default winding makes the face normals point to increasing f: outward
    verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(spacing,) * 3)
    verts = (verts - 1) / cloud.scale + cloud.center
    return trimesh.Trimesh(verts, faces, process=False)

# ============================================================================
# Part two, the workbench: the fast path, input files, memory, metrics, pictures, outputs and the
# command line.
# ============================================================================
# The same computation, faster (Settings.fast): all levels in one gather, points along every array's last axis
# (long rows per operation), table gradient and grad f by hand; tests/test_encoding.py checks that both agree.
class FastHashEncoding(HashEncoding):
    """HashEncoding for all levels at once, and on request the features' derivatives d features / dx.
    Arrays are laid out (..., level, ..., point); a cell's 2^dim corners c are numbered c_0 slowest."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        buffer = lambda name, value: self.register_buffer(name, torch.as_tensor(value), persistent=False)
        buffer("res", self.resolutions)
        buffer("offset", self.offsets)
        buffer("primes", self.PRIMES[:self.dim])
        buffer("stride", [[(r + 1) ** k for k in range(self.dim)] for r in self.resolutions])  # dense rows
        corners = torch.tensor(list(itertools.product((0, 1), repeat=self.dim)))
        buffer("corner_step", self.stride[:self.n_dense] @ corners.T)  # dense: lower corner to corner c

    def forward(self, x):
        return self.columns(x).T

    def columns(self, x, jacobian=False):
        """x: (N, dim) -> features (F * levels, N), a column per point, and with jacobian=True also
        their derivatives (dim, F * levels, N)."""
        x = x.T.contiguous()  # (dim, N)
        p = (x.clamp(-1, 1) + 1) / 2 * self.res[:, None, None]                 # (L, dim, N)
        lower = torch.minimum(p.detach().floor(), self.res[:, None, None] - 1.0)
        t = p - lower
        dt = self.res[:, None, None] / 2 * (x.abs() <= 1)  # dt/dx: 0 where the clamp holds x
        if self.smoothstep:
            t, dt = t * t * (3 - 2 * t), dt * 6 * t * (1 - t)
        index = self.corner_index(lower.long())                                # (L, 2^dim, N)
        if jacobian and not t.requires_grad:  # training: only the table needs gradients
            return Interpolate.apply(self.table, index, t, dt)
        return interpolate(self.table, index, t, dt, jacobian)

    def corner_index(self, lower):
        """Table row of every corner of the cells with lower corners `lower` (L, dim, N), as (L, 2^dim, N):
        on dense levels a fixed step from the lower corner; on hashed levels the xor of per-axis parts
        i_k prime_k or (i_k + 1) prime_k, each taken mod T first (xor and mod T act bit by bit)."""
        d = self.n_dense
        index = lower.new_empty(self.levels, 2 ** self.dim, lower.shape[-1])
        base = (lower[:d] * self.stride[:d, :, None]).sum(1) + self.offset[:d, None]  # (d, N)
        torch.add(base[:, None, :], self.corner_step[:, :, None], out=index[:d])
        h = lower[d:] * self.primes[:, None]
        parts = torch.stack([h, h + self.primes[:, None]], 2).bitwise_and_(self.table_size - 1)
        for c, corner in enumerate(itertools.product((0, 1), repeat=self.dim)):
            index[d:, c] = parts[:, 0, corner[0]]
            for k in range(1, self.dim):
                index[d:, c] ^= parts[:, k, corner[k]]
        index[d:] += self.offset[d:, None, None]
        return index

def interpolate(table, index, t, dt, jacobian):
    """The features from the table's rows `index` (L, 2^dim, N) of the cells' corners, as (F * L, N), and
    with jacobian=True their derivatives (dim, F * L, N). The lerp along axis k pairs the corners that
    differ in c_k; the derivative along k is their difference b - a, lerped on, times dt_k/dx_k."""
    values = table.gather(1, index.flatten().expand(len(table), -1)).view(-1, *index.shape)  # one gather
    halves = lambda v: v.unflatten(2, (2, -1)).unbind(2)  # the corners with c_k = 0, c_k = 1 (c_k slowest)
    diffs = []
    for k in range(t.shape[1]):
        tk = t[:, k, None]                                           # (L, 1, N)
        diffs = [torch.lerp(*halves(d), tk) for d in diffs]
        a, b = halves(values)                                        # c_k = 0 and 1
        if jacobian:
            diffs.append(b - a)
        values = torch.lerp(a, b, tk)
    features = values[:, :, 0].flatten(0, 1)                         # (F * L, N)
    if not jacobian:
        return features
    slopes = torch.stack(diffs)[:, :, :, 0] * dt.transpose(0, 1)[:, None]    # (dim, F, L, N)
    return features, slopes.flatten(1, 2)

class Interpolate(torch.autograd.Function):
    """interpolate() at the table's rows `index`, with the table's gradient written out: a lerp
    v = (1 - t) a + t b hands v's gradient g to its ends as (1 - t) g and t g, a difference b - a as
    -g and +g. Undoing one axis at a time doubles the corners until all 2^dim have theirs, which
    scatter_add (the gather's mirror image) adds into rows."""

    @staticmethod
    def forward(ctx, table, index, t, dt):
        ctx.save_for_backward(table, index, t, dt)
        return interpolate(table, index, t, dt, jacobian=True)

    @staticmethod
    def backward(ctx, g_features, g_slopes):
        table, index, t, dt = ctx.saved_tensors
        L, dim = t.shape[:2]
        g_values = g_features.unflatten(0, (-1, L))[:, :, None]              # (F, L, 1, N)
        g_diffs = list(g_slopes.unflatten(1, (-1, L))[:, :, :, None]
                       * dt.transpose(0, 1)[:, None, :, None])     # slope_k = diff_k * dt_k
        for k in range(dim):
            tk = t[:, k, None]
            g_values = undo_lerp(g_values, tk, g_diffs[k])
            g_diffs[k + 1:] = [undo_lerp(g, tk) for g in g_diffs[k + 1:]]
        g_table = torch.zeros_like(table)
        g_table.scatter_add_(1, index.flatten().expand(len(g_table), -1), g_values.flatten(1))
        return g_table, None, None, None

def undo_lerp(g, t, g_diff=None):
    """The gradients of a lerp's ends from the gradient g (..., C, N) of its result v = a + t (b - a)
    and, if given, g_diff of b - a: b gets t g + g_diff, a the rest; as (..., 2C, N), pairs side by side."""
    out = g.new_empty(*g.shape[:-1], 2, g.shape[-1])
    b = out.select(-2, 1)
    if g_diff is None:
        torch.mul(g, t, out=b)
    else:
        torch.addcmul(g_diff, g, t, out=b)
    torch.sub(g, b, out=out.select(-2, 0))
    return out.flatten(-3, -2)

class FastSDFField(SDFField):
    """SDFField with FastHashEncoding, the points as columns, and grad f by the chain rule written out:
    grad f = df/dx + (d enc/dq)^T df/d enc (times dq/dx = -1 where q was mirrored). The losses of
    grad f then need first derivatives only, not autograd differentiating its own backward pass."""
    Encoding = FastHashEncoding

    def forward(self, x, noise=None):
        q = x if noise is None else reflect_into_box(x + noise)[0]
        return self.mlp(torch.cat([x.T, self.encoding.columns(q)]))

    def sdf_and_grad(self, x, noise=None):
        q, dq = (x, None) if noise is None else reflect_into_box(x + noise)
        enc, d_enc = self.encoding.columns(q, jacobian=True)         # (E, N), (dim, E, N)
        f, df = self.mlp(torch.cat([x.T, enc]), backward=True)      # df: (dim + E, N)
        df_x, df_enc = df.split([self.dim, len(enc)])
        grad_q = (d_enc * df_enc).sum(1)                             # (dim, N)
        if dq is not None:
            grad_q = grad_q * dq.T
        return f, torch.stack(tuple(df_x + grad_q), 1)               # (N, dim), a copy

    def mlp(self, inp, backward=False):
        """The MLP on its input (width, N): h <- act(W h + b); with backward=True also df/d input, by
        backpropagation: delta <- W^T (delta * act'(W h + b))."""
        weights = [layer.weight for layer in self.hidden]  # read once: weight norm computes them
        out_weight = self.out.weight
        h, pre = inp, []
        for l, (layer, weight) in enumerate(zip(self.hidden, weights)):
            if l + 1 == self.skip:
                h = torch.cat([h, inp]) / math.sqrt(2)
            pre.append(torch.addmm(layer.bias[:, None], weight, h))
            h = self.act(pre[-1])
        f = torch.addmm(self.out.bias[:, None], out_weight, h)[0]
        if not backward:
            return f
        delta, d_skip = out_weight.T, 0
        for l in reversed(range(len(self.hidden))):
            delta = weights[l].T @ (delta * self.act_slope(pre[l]))
            if l + 1 == self.skip:  # the layer's input was concat(h, inp) / sqrt(2)
                delta = delta / math.sqrt(2)
                delta, d_skip = delta[:-len(inp)], delta[-len(inp):]
        return f, delta + d_skip

    def act_slope(self, z):
        """act'(z): a step for ReLU, the logistic function for Softplus(beta) (whose PyTorch version
        turns linear past beta z = 20, where the two agree to 2e-9)."""
        if isinstance(self.act, nn.ReLU):
            return (z > 0).to(z.dtype)
        return torch.sigmoid(self.act.beta * z)

# ----------------------------------------------------------------------------
# Input: an .xyz file or a mesh, read, checked and normalised into a PointCloud.
class UserError(Exception):
    """A mistake in the user's input: reported as one 'error:' line, exit status 2."""

MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl")

def load_input(path, s: Settings) -> PointCloud:
    """Read an .xyz point cloud or sample a mesh; check it; normalise it."""
    path, suffix, gt = Path(path), Path(path).suffix.lower(), None
    if not path.is_file():
        raise UserError(f"{path}: {'is a folder, not a file' if path.is_dir() else 'no such file'}")
    if suffix == ".xyz":
        points, normals = read_xyz(path)
    elif suffix in MESH_SUFFIXES:
        gt = read_mesh(path)
        points, normals = sample_mesh(gt, s.mesh_points, s.seed, s.drop_inner)
        if len(points) == 0:
            raise UserError(f"{path}: every sampled point has the mesh's solid on both sides "
                            f"(--no-drop-inner keeps them)")
    else:
        raise UserError(f"{path}: unsupported extension {path.suffix!r} "
                        f"(expected .xyz or a mesh: {' '.join(MESH_SUFFIXES)})")
    lo, hi = points.min(0), points.max(0)
    with np.errstate(over="ignore"):  # an overflow is reported as an error just below
        extent = np.linalg.norm(hi - lo)
    if not np.isfinite(extent):
        raise UserError(f"{path}: coordinates too large to scale (up to {np.abs(points).max():g})")
    if extent < 1e-9 * max(1.0, np.abs(points).max()):
        raise UserError(f"{path}: all {len(points)} points are at the same place")
    center, scale = (lo + hi) / 2, DIAGONAL / extent
    points = (points - center) * scale
    if s.input_noise > 0:  # the report's noisy-input experiment
        points = points + np.random.default_rng(s.seed).normal(0.0, s.input_noise * DIAGONAL, points.shape)
    return PointCloud(points.astype(np.float32), normals, center, float(scale), gt)

def read_xyz(path):
    """Parse 'x y z [nx ny nz]' lines; return points (N, 3) and unit normals or None."""
    try:
        with warnings.catch_warnings():  # numpy warns on an empty file; we say it below
            warnings.simplefilter("ignore")
            data = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file")
    except OSError as e:
        raise UserError(f"{path}: cannot be read ({e.strerror})")
    except ValueError:  # numpy's message is vague: find the line ourselves
        raise UserError(first_bad_line(path))
    if data.size == 0:
        raise UserError(f"{path}: empty file (expected lines 'x y z' or 'x y z nx ny nz')")
    width, length = data.shape[1], np.linalg.norm(data[:, 3:], axis=1, keepdims=True)  # of the normals
    if width not in (3, 6) or not np.isfinite(data).all() or (width == 6 and length.min() < 1e-12):
        raise UserError(first_bad_line(path))  # which names the line
    return data[:, :3], (data[:, 3:] / length).astype(np.float32) if width == 6 else None  # re-normalised

def first_bad_line(path):
    """The error naming the first line that is not 3 or 6 finite numbers or has a zero normal
    (blank lines and # comments skipped, as np.loadtxt does)."""
    width = None
    with open(path, errors="replace") as lines:
        for number, line in enumerate(lines, 1):
            if not (fields := line.split("#")[0].split()):
                continue
            width, where, text = width or len(fields), f"{path}: line {number}:", " ".join(fields)[:60]
            if len(fields) != width or width not in (3, 6):
                return f"{where} expected {width if width in (3, 6) else '3 or 6'} numbers, got {len(fields)}"
            try:
                values = [float(v) for v in fields]
            except ValueError:
                return f"{where} not a number: {text!r}"
            if not all(math.isfinite(v) for v in values):
                return f"{where} NaN or infinite value: {text!r}"
            if width == 6 and math.hypot(*values[3:]) < 1e-12:
                return f"{where} zero-length normal"
    return f"{path}: cannot be read as 'x y z [nx ny nz]' lines"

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

def sample_mesh(mesh, n, seed, drop_inner=True):
    """n points uniformly on the surface with their faces' outward normals; with drop_inner, less
    those with the solid on both sides (winding number [5] > 0.5 a hair along the normal)."""
    import trimesh
    points, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[face]
    if drop_inner:
        keep = ~inside(mesh, points + 1e-5 * np.linalg.norm(mesh.extents) * normals)
        points, normals = points[keep], normals[keep]
    return np.asarray(points), normals.astype(np.float32)

# ----------------------------------------------------------------------------
# Devices, speed and memory: the CPU's C runtime set up for fast steps; settings too big for memory refused.
def pick_device(name):
    available = dict(cuda=torch.cuda.is_available(), mps=torch.backends.mps.is_available(), cpu=True)
    if name == "auto":
        return torch.device(next(kind for kind, ok in available.items() if ok))
    if not available[name]:
        raise UserError(f"--device {name}: not available on this machine (try --device cpu)")
    return torch.device(name)

def speed_up_cpu():
    """The command line's process set up for speed (train() leaves its caller's as it is): flush
    subnormal numbers to zero (far from the surface Softplus(beta=100) underflows into them, which
    CPUs compute many times slower), and let glibc keep the memory a step frees for the next, which
    allocates the same big arrays (fresh pages fault one by one)."""
    torch.set_flush_denormal(True)
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
    mallopt(M_MMAP_THRESHOLD, 2 ** 30)  # blocks up to 1 GB from the heap
    mallopt(M_TRIM_THRESHOLD, 2 ** 31 - 1)  # and freed memory kept for reuse

def memory_needed(s: Settings, dim=3):
    """Roughly the bytes a run needs beyond Python and PyTorch, by part: `chunk`, what a chunk keeps for the
    backward pass (per point, as tests/bench.py memory measures it); `batch`; `parameters`, five times over
    (values, gradient, Adam's two averages, the summed table gradient); `meshing`, the grid three times."""
    per_point = s.levels * 2 ** dim * (16 * s.features + 32) + 36 * s.hidden * s.layers
    table = s.features * s.levels * min(2 ** s.log2_table, (s.finest_res + 1) ** dim)
    mlp = (dim + s.levels * s.features + s.hidden * (s.layers + 1)) * s.hidden
    return dict(chunk=min(s.chunk, 2 * s.batch) * per_point * (1 if s.fast else 1.6), batch=200 * s.batch,
                parameters=5 * 4 * (table + mlp), meshing=3 * 4 * s.resolution ** 3)

MEMORY_PARTS = dict(  # what each part of memory_needed() is, and the options that shrink it
    chunk=("the chunks", "--chunk"), batch=("the batch", "--batch"),
    parameters=("the parameters and Adam's state", "--log2-table, --levels or --features"),
    meshing=("the grid", "--resolution"))

def gigabytes(n):
    return f"{n / 2 ** 30:.1f} GB"

def memory_available(device):
    """Free bytes: the GPU's own for CUDA, else Linux's MemAvailable (None if unknown)."""
    if device.type == "cuda":
        torch.cuda.empty_cache()  # what PyTorch keeps cached is free for it
        return torch.cuda.mem_get_info(device)[0]
    try:
        with open("/proc/meminfo") as f:
            return next(int(line.split()[1]) * 1024 for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError):
        return None

def check_memory(s: Settings, device, dim=3):
    """Refuse settings that would not fit: training on the device, meshing on the CPU."""
    need = memory_needed(s, dim)
    meshing = f"meshing at --resolution {s.resolution}"
    for what, parts, where in (("training", ("chunk", "batch", "parameters"), device),
                               (meshing, ("meshing",), torch.device("cpu"))):
        total, available = sum(need[p] for p in parts), memory_available(where)
        if available is not None and total > available:
            name, options = MEMORY_PARTS[biggest := max(parts, key=need.get)]
            raise UserError(f"{what} needs about {gigabytes(total)} of memory, {gigabytes(need[biggest])} "
                            f"of it for {name}, but {where.type} has {gigabytes(available)} available: "
                            f"lower {options}")

def out_of_memory(s: Settings, device, dim=3):
    """The error line for running out of memory all the same."""
    parts = ", ".join(f"{MEMORY_PARTS[p][0]} {gigabytes(v)}" for p, v in memory_needed(s, dim).items())
    available = memory_available(device)
    have = "" if available is None else f"; {gigabytes(available)} available now"
    return (f"out of memory on {device.type} (estimated: {parts}{have}): "
            f"lower --chunk, --resolution or --log2-table")

# ----------------------------------------------------------------------------
# Metrics: the predicted mesh against the ground truth, in ground-truth diagonals; the geometry is libigl's.
def mesh_metrics(pred, gt, samples=100_000, seed=0):
    """How close pred is to gt (meshes in the same coordinates), in gt's bounding-box diagonals:
    `chamfer`, the mean of the two mean distances from samples of one surface to the other,
    `hausdorff`, the largest, `iou`, the volume IoU of their insides, `components`, pred's pieces.
    Distances are exact (to triangles: a mesh against itself gives 0); [1]'s eval.py measures to
    the nearest of 5M samples, which reads about 0.5 sqrt(area / 5M) higher."""
    import trimesh
    center, scale = gt.bounds.mean(0), 1 / np.linalg.norm(gt.extents)
    pred, gt = [trimesh.Trimesh((m.vertices - center) * scale, m.faces, process=False) for m in (pred, gt)]
    to_gt = surface_distances(pred, gt, samples, seed)
    to_pred = surface_distances(gt, pred, samples, seed + 1)
    return dict(chamfer=float((to_gt.mean() + to_pred.mean()) / 2),
                hausdorff=float(max(to_gt.max(), to_pred.max())),
                iou=volume_iou(pred, gt, samples, seed),
                components=components(pred), samples=samples)

def surface_distances(a, b, samples, seed):
    """Distances from `samples` uniform random points on a's surface to b's nearest triangle (libigl)."""
    import igl
    import trimesh
    points, _ = trimesh.sample.sample_surface(a, samples, seed=seed)
    squared, _, _ = igl.point_mesh_squared_distance(points, b.vertices, b.faces.astype(np.int64))
    return np.sqrt(squared)

def volume_iou(a, b, samples, seed):
    """|inside a and b| / |inside a or b| on uniform random points of the union of the two bounding
    boxes, so volume of a outside b's box counts too."""
    lo, hi = np.minimum(a.bounds[0], b.bounds[0]), np.maximum(a.bounds[1], b.bounds[1])
    points = np.random.default_rng(seed).uniform(lo, hi, (samples, 3))
    in_a, in_b = inside(a, points), inside(b, points)
    return float((in_a & in_b).sum() / (in_a | in_b).sum())

def inside(mesh, points):
    """Where the mesh's generalised winding number [5] (its triangles' signed solid angles seen from the
    point, over 4 pi; libigl's fast version) is above 0.5: unlike ray casting it needs no watertight mesh."""
    import igl
    center = mesh.bounds.mean(0)  # the fast winding number loses digits far from the origin
    faces = mesh.faces.astype(np.int64)
    return igl.fast_winding_number(mesh.vertices - center, faces, points - center) > 0.5

def components(mesh):
    """Connected pieces, where faces that share a vertex are connected: floating blobs show up here."""
    import trimesh
    return len(trimesh.graph.connected_components(mesh.edges, min_len=1))  # lone vertices: none

# ----------------------------------------------------------------------------
# Pictures: loss curves, slices of the field, shaded previews of meshes; each saves one PNG to a path.
def pyplot():
    import matplotlib
    matplotlib.use("Agg")  # headless: no display needed
    import matplotlib.pyplot as plt
    return plt

def plot_losses(rows, path):
    """Every weighted loss term and the total on a log axis, and SP's alpha on a second axis, like
    the report's Fig. 3; below, the two learning rates. `rows`: the rows of losses.csv, as dicts
    (of numbers or strings)."""
    plt = pyplot()
    column = lambda key: np.array([float(row[key]) for row in rows])
    step = column("step")
    fig, (ax, lr_ax) = plt.subplots(2, 1, figsize=(7, 5), dpi=100, layout="tight", sharex=True,
                                    height_ratios=(3, 1))
    lr_ax.plot(step, column("lr"), color="tab:olive", lw=1.2, label="MLP (--lr)")
    lr_ax.plot(step, column("lr_table"), color="tab:purple", lw=1.2, ls=":", label="table (--lr-table)")
    lr_ax.set(yscale="log", xlabel="step", ylabel="learning rate")
    lr_ax.grid(True, alpha=0.3)
    lr_ax.legend(fontsize=8, loc="lower left")
    for term in [k for k in LOSS_TERMS if k in rows[0]]:
        ax.plot(step, column(term), lw=0.8, label=term)
    ax.plot(step, column("total"), color="black", lw=1.4, label="total")
    ax.set(yscale="log", ylabel="weighted loss", title="training losses")
    ax.grid(True, alpha=0.3)
    alpha_ax = ax.twinx()
    alpha_ax.plot(step, column("alpha"), color="tab:gray", ls="--", lw=1.2, label="SP alpha")
    alpha_ax.set(ylabel="SP alpha (fraction of the diagonal)", ylim=(0, None))
    alpha_ax.legend(handles=ax.lines + alpha_ax.lines, fontsize=8, loc="upper right")  # both axes' lines
    fig.savefig(path)
    plt.close(fig)

@torch.no_grad()
def sdf_slice(field, cloud: PointCloud, n=256):
    """f on an n x n grid of the plane through the origin across the shape's thinnest extent (an
    animal's side view), and the names of the two axes it spans and of its normal."""
    device = next(field.parameters()).device
    normal = int(np.argmin(np.ptp(cloud.points, axis=0)))
    u, v = [k for k in range(3) if k != normal]
    axis = torch.linspace(-1, 1, n, device=device)
    x = torch.zeros(n, n, 3, device=device)
    x[..., u], x[..., v] = torch.meshgrid(axis, axis, indexing="ij")
    return field(x.view(-1, 3)).view(n, n).cpu().numpy(), ("xyz"[u], "xyz"[v], "xyz"[normal])

def plot_slice(values, path, title="SDF slice", labels=("x", "y")):
    """The field on a plane (as sdf_image), its zero set in black, iso-lines every 0.05 in grey (dashed
    inside). For a distance they are evenly spaced; a black line off the surface is a spurious zero set."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4.4), dpi=100, layout="tight")
    image, ticks = sdf_image(ax, values)
    ax.contour(values.T, levels=iso_levels(values), extent=(-1, 1, -1, 1), colors="0.35", linewidths=0.4)
    if values.min() < 0 < values.max():
        ax.contour(values.T, levels=[0], extent=(-1, 1, -1, 1), colors="black", linewidths=1.6)
    fig.colorbar(image, ax=ax, label="f (iso-lines every 0.05)", ticks=ticks)
    ax.set(xlabel=labels[0], ylabel=labels[1], title=title)
    fig.savefig(path)
    plt.close(fig)

def iso_levels(values, step=0.05, reach=3.5):
    """The non-zero multiples of `step` between the values' extremes, none beyond |f| = reach (a
    distance in the box is below 2 sqrt(3); a diverged field would get lines by the hundred thousand)."""
    lo, hi = max(values.min(), -reach), min(values.max(), reach)
    steps = np.arange(np.ceil(lo / step), np.floor(hi / step) + 1)
    return step * steps[steps != 0]

def sdf_image(ax, values):
    """Draw values[i, j] = f(u_i, v_j) on [-1, 1]^2: white at 0, blue inside, red outside, each sign
    with its own half of the colour map (the inside is usually much thinner); return the image
    and colour-bar ticks for both halves."""
    from matplotlib import colormaps
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.ticker import MaxNLocator
    norm = TwoSlopeNorm(0, min(values.min(), -1e-6), max(values.max(), 1e-6))
    image = ax.imshow(values.T, origin="lower", extent=(-1, 1, -1, 1), norm=norm,
                      cmap=colormaps["RdBu_r"].resampled(64))  # 64 colours: smooth, and a small PNG
    ticks = np.union1d(MaxNLocator(3).tick_values(norm.vmin, 0), MaxNLocator(5).tick_values(0, norm.vmax))
    return image, ticks[(ticks >= norm.vmin) & (ticks <= norm.vmax)]

PREVIEW_VIEWS = ((25, -60), (-15, 15), (-70, -100))  # (elevation, azimuth), as shapes/previews
PREVIEW_LIGHT = np.array([-0.4, 0.5, 1.0]) / np.linalg.norm([-0.4, 0.5, 1.0])  # upper left
PREVIEW_COLOR = np.array([0.85, 0.65, 0.45])

def render_preview(mesh, path, title="", up="z"):
    """The mesh, shaded, from three viewpoints side by side, the axis `up` upwards."""
    plt, images = pyplot(), render_views(mesh, PREVIEW_VIEWS, up=up)
    fig, axes = plt.subplots(1, len(images), figsize=(3.2 * len(images), 3.5), dpi=100)
    for ax, image in zip(axes, images):
        ax.imshow(image)
        ax.set_axis_off()
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92, wspace=0)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    save_with_palette(buffer, path)

def save_with_palette(png, path):
    """The PNG `png` (a path or file) saved at `path` in 256 colours: the same to the eye, half the bytes
    (an octree palette keeps a thin line's rare colour, which median cut merges away)."""
    from PIL import Image  # matplotlib's own dependency
    image = Image.open(png).convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE)
    image.save(path, "PNG", optimize=True)

def preview_up(s: Settings, input_path):
    """s.up, or for auto y for an .obj (the OBJ convention of most scans), else z (as shapes/)."""
    return s.up if s.up != "auto" else "y" if Path(input_path).suffix.lower() == ".obj" else "z"

def render_views(mesh, views, size=320, supersample=2, up="z"):
    """RGB images (size, size, 3) of the mesh seen from each (elevation, azimuth), the axis `up`
    upwards, orthographic, at one scale that fits the shape. A ray per pixel (libigl's Embree)
    finds the face in front, Lambert-shaded with one light, both sides lit so that the inside
    shows through holes; rendering at `supersample` times the size and averaging smooths edges."""
    import igl.embree
    side = size * supersample  # pixels per side while rendering
    turn = lambda x: np.roll(x, 2 - "xyz".index(up), axis=1)  # axis `up` to z: a rotation, no mirror
    vertices = turn(mesh.vertices - mesh.bounds.mean(0))  # centred, for float32's digits
    cameras = [camera(*view) for view in views]
    projected = [vertices @ rotation[:2].T for rotation in cameras]  # (right, up)
    pixel = max(np.ptp(p, axis=0).max() for p in projected) / (0.92 * side)
    offsets = (np.arange(side) - (side - 1) / 2) * pixel
    screen = np.stack(np.meshgrid(offsets, -offsets), -1).reshape(-1, 2)  # pixel centres; rows go down
    reach = 2 * np.abs(vertices).max()  # the rays start in front of the whole shape
    sources = np.concatenate([((p.min(0) + p.max(0)) / 2 + screen) @ rotation[:2] + reach * rotation[2]
                              for p, rotation in zip(projected, cameras)])  # each picture centred
    directions = np.repeat([-rotation[2] for rotation in cameras], len(screen), axis=0)
    hits = igl.embree.line_mesh_intersection(sources, directions, vertices, mesh.faces.astype(np.int64))
    face = hits[:, 0].astype(np.int64).reshape(len(views), -1)  # -1: no face, the background
    rgb = np.ones((*face.shape, 3))
    for v, rotation in enumerate(cameras):
        seen = face[v] >= 0
        normal = turn(mesh.face_normals[face[v, seen]]) @ rotation.T
        facing = normal * np.where(normal[:, 2:] < 0, -1, 1)  # seen from the front or from behind
        rgb[v, seen] = (0.3 + 0.7 * np.clip(facing @ PREVIEW_LIGHT, 0, 1))[:, None] * PREVIEW_COLOR
    return list(rgb.reshape(len(views), size, supersample, size, supersample, 3).mean((2, 4)))

def camera(elevation, azimuth):
    """Rows: screen right, screen up, to the viewer, as matplotlib's view_init(elevation, azimuth), z up."""
    el, az = np.radians(elevation), np.radians(azimuth)
    to_viewer = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    return np.array([right, np.cross(to_viewer, right), to_viewer])

def plot_compare(meshes, logs, path, up="z"):
    """Side-by-side runs: a preview of each one's mesh and, below, their total losses (none for
    screened Poisson, which has no loss: alone, it gets no loss panel)."""
    plt, names = pyplot(), list(meshes)
    panels = 2 if any(logs.values()) else 1  # the previews' row, and the losses' if any run has one
    fig = plt.figure(figsize=(max(2.6 * len(names), 6), 2.8 * panels), dpi=100, layout="tight")
    grid = fig.add_gridspec(panels, len(names), height_ratios=(1, 0.9)[:panels])
    for i, name in enumerate(names):
        ax = fig.add_subplot(grid[0, i])
        ax.imshow(render_views(meshes[name], PREVIEW_VIEWS[:1], size=256, up=up)[0])
        # the colour of its loss curve; a long name on two lines, to stay over its panel
        ax.set_title(textwrap.fill(name, 30), color=f"C{i}", fontsize=10)
        ax.set_axis_off()
    if panels == 2:
        loss_ax = fig.add_subplot(grid[1, :])
        for i, name in enumerate(names):
            if rows := logs[name]:  # screened Poisson has none
                loss_ax.plot([float(r["step"]) for r in rows], [float(r["total"]) for r in rows],
                             color=f"C{i}", lw=1, label=name)
        loss_ax.set(yscale="log", xlabel="step", ylabel="total loss")
        loss_ax.grid(True, alpha=0.3)
        loss_ax.legend(fontsize=8)
    fig.savefig(path)
    plt.close(fig)

COMPARED = dict(chamfer=".4g", hausdorff=".4g", iou=".4f", components="g", train_seconds=".1f")

def median_range(values, spec):
    """One value as it is; several (a metric over seeds) as their median (min-max), each formatted by spec."""
    values = sorted(values)
    if len(values) == 1:
        return format(values[0], spec)
    return f"{statistics.median(values):{spec}} ({values[0]:{spec}}-{values[-1]:{spec}})"

def compare_table(results):
    """A Markdown table of the runs' metrics, like the report's Table 1 ('-' without a ground truth);
    a metric measured at several seeds (a list) as its median (min-max)."""
    lines = ["| method | Chamfer | Hausdorff | IoU | components | train s |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, r in results.items():
        cells = ["-" if (v := r.get(metric)) is None else median_range(v if isinstance(v, list) else [v], spec)
                 for metric, spec in COMPARED.items()]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

# ----------------------------------------------------------------------------
# Outputs, written whole or not at all.
def write_atomic(path, write):
    """Call write(tmp) on a new file beside `path`, then rename it over `path`: no half-written output."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.urandom(4).hex()}.tmp{path.suffix}")  # suffix: the format
    tmp.touch(exist_ok=False)  # a new file of ours
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

def write_outputs(out, writers):
    """Write each output {name: write(tmp)} into the folder `out` with write_atomic. On a full disk
    the others are still tried, then a UserError says which are complete."""
    out.mkdir(parents=True, exist_ok=True)  # RUN/seedS/ of --seeds: two levels
    done, failed = [], []
    for name, write in writers.items():
        try:
            write_atomic(out / name, write)
            done.append(name)
        except OSError as e:
            if e.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            failed.append(name)
    if failed:
        raise UserError(f"{out}: the disk is full, so {', '.join(failed)} could not be written; "
                        f"complete: {', '.join(done) or 'nothing'}")

def write_csv(path, rows):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

def write_json(path, obj):
    Path(path).write_text(json.dumps(obj, indent=2) + "\n")

def save_model(field, path):
    """The state dict, serialised in memory first: torch.save reports a full disk as a
    RuntimeError, a plain write as the OSError it is."""
    buffer = io.BytesIO()
    torch.save(field.state_dict(), buffer)
    Path(path).write_bytes(buffer.getbuffer())

def prepare_out_dir(out, names, inputs):
    """Create the output folder; refuse one we cannot write, or whose outputs (`names`) would
    overwrite an input."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder")
    outputs = {(out / name).resolve() for name in names}
    for path in inputs:
        if path and Path(path).resolve() in outputs:
            raise UserError(f"--out {out}: would overwrite the input {path}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=out).close()
    except OSError as e:
        raise UserError(f"--out {out}: cannot write there ({e.strerror})")
    return out

OUTPUT_FILES = ("mesh.ply", "losses.csv", "settings.json", "model.pt", "losses.png", "slice.png",
                "preview.png", "metrics.json")

# ----------------------------------------------------------------------------
# Command line: one option per Settings field, plus the input, the output folder and whole setups.
def check_knob(f, value):
    """Raise ValueError naming the option if `value` is not one the knob allows."""
    m, opt = f.metadata, "--" + f.name.replace("_", "-")
    if m["choices"] and value not in m["choices"]:
        raise ValueError(f"{opt} must be one of {', '.join(m['choices'])}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{opt} must be a finite number, got {value}")
    for key, sign, holds in (("ge", ">=", operator.ge), ("gt", ">", operator.gt), ("le", "<=", operator.le)):
        if m[key] is not None and not holds(value, m[key]):
            raise ValueError(f"{opt} must be {sign} {m[key]:.12g}, got {value:.12g}")

def preset_values(name):
    """The values the presets give a knob they fill in, for its help: '[hotspot 350, else 3000]', where
    "else" is the value that two or more of them share; '[paper 0.0001; hotspot 0.003, else 0.001]' where
    setups fill it in before the losses."""
    show = lambda v: format(v, ".4g") if isinstance(v, float) else str(v)
    brackets = []
    for table in PRESET_TABLES.values():
        values = {choice: preset[name] for choice, preset in table.items() if name in preset}
        if not values:
            continue
        if len(values) < len(table):  # some setups only: those that do
            brackets.append(", ".join(f"{c} {show(v)}" for c, v in values.items()))
            continue
        common = statistics.mode(values.values())  # the most frequent (the first, on a tie)
        shared = list(values.values()).count(common) > 1
        named = [f"{c} {show(v)}" for c, v in values.items() if not (shared and v == common)]
        brackets.append(", ".join(named + ([f"else {show(common)}"] if shared else [])))
        break  # every choice of this table fills it: later tables never do
    return "[" + "; ".join(brackets) + "]"

class ArgumentParser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block: the bad-input contract
        raise UserError(message)

def make_parser():
    parser = ArgumentParser(description="Fit a neural SDF to a point cloud (see the docstring).")
    parser.add_argument("input", nargs="?", default=str(DEFAULT_INPUT),
                        help=f".xyz point cloud (x y z [nx ny nz]) or mesh ({' '.join(MESH_SUFFIXES)}) "
                             "(default: shapes/creature.xyz)")
    parser.add_argument("--out", help="output folder (default: out/<input name>/)")
    parser.add_argument("--gt", help="ground-truth mesh for the metrics of an .xyz input (default: "
                                     "NAME_gt.ply beside NAME.xyz, if there; a mesh input is its own)")
    parser.add_argument("--compare", type=lambda text: [v.strip() for v in text.split(",") if v.strip()],
                        metavar="RUN,RUN", help="runs with the same seed and data, each an SP schedule "
                             f"({', '.join(SCHEDULES)}), a loss ({', '.join(LOSS_PRESETS)}) or both "
                             "(siren+none), or poisson: screened Poisson on the same points (pip install "
                             "pymeshlab); writes compare.md and compare.png")
    parser.add_argument("--seeds", type=seed_list, metavar="S,S",
                        help="each run once per seed (0,1,2; one number n: seeds 0 to n-1), into "
                             "RUN/seedS/; metrics.json and compare.md give each metric's median and range")
    for setting in dataclasses.fields(Settings):
        name, meta, default = setting.name, setting.metadata, setting.default
        choices = meta["choices"] or (list(PRESET_TABLES[name]) if name in PRESET_TABLES else None)
        shown = f"{default:.4g}" if type(default) is float else default
        # a knob that a preset fills in (default None) names each preset's value in its help
        help_text = meta["help"].replace("%", "%%") + " " + (
            preset_values(name) if default is None else f"(default: {shown})")
        kind = str if choices else setting.type.__args__[0] if default is None else setting.type  # T | None: T
        how = dict(action=argparse.BooleanOptionalAction) if kind is bool else dict(  # bool: --x and --no-x
            type=kind, choices=choices, metavar=None if choices else kind.__name__.upper())
        parser.add_argument("--" + name.replace("_", "-"), default=argparse.SUPPRESS, help=help_text, **how)
    return parser

def seed_list(text):
    """--seeds: "0,1,2", or a count "3" for 0, 1, 2."""
    try:
        seeds = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds like 0,1,2 or a count like 3, got {text!r}")
    seeds = list(range(seeds[0])) if "," not in text else seeds
    if not seeds or len(set(seeds)) < len(seeds) or not all(0 <= v < 2 ** 32 for v in seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds in [0, 2^32) or a count >= 1, got {text!r}")
    return seeds

def parse_args(argv):
    """The runs of a command line ({name: Settings}: "run", or those of --compare), the seeds of
    --seeds (None without), the input, the output folder and the ground-truth mesh."""
    args = vars(make_parser().parse_args(argv))
    input_path, out, gt, runs, seeds = (args.pop(k) for k in ("input", "out", "gt", "compare", "seeds"))
    if runs is not None and not runs:
        raise UserError("--compare: expected a comma-separated list of runs, got none")
    if seeds is not None and "seed" in args:
        raise UserError("--seeds and --seed: give one of them")
    knob_of = {**dict.fromkeys(SCHEDULES, "noise"), **dict.fromkeys(LOSS_PRESETS, "loss")}
    variants, seen = {}, []
    if "poisson" in (runs or []) and importlib.util.find_spec("pymeshlab") is None:
        raise UserError("--compare poisson: screened Poisson comes from pymeshlab, which is not installed "
                        "(pip install pymeshlab)")
    for run_name in runs or ["run"]:
        change = {}
        for name in [part.strip() for part in run_name.split("+")] if runs and run_name != "poisson" else []:
            if (knob_name := knob_of.get(name)) is None:
                raise UserError(f"--compare: {name!r} is neither an SP schedule ({', '.join(SCHEDULES)}), "
                                f"a loss ({', '.join(LOSS_PRESETS)}) nor poisson")
            if knob_name in change:
                raise UserError(f"--compare: {run_name!r} names two values of --{knob_name}")
            if knob_name in args:
                raise UserError(f"--compare: {run_name!r} sets --{knob_name}: give it there or as "
                                f"--{knob_name}, not both")
            change[knob_name] = name
        if change in seen:
            raise UserError(f"--compare: {run_name!r} repeats a run; expected a list without repeats")
        seen.append(change)
        try:
            variants[run_name] = Settings(**args, **change)
        except ValueError as e:
            raise UserError(f"--compare: {e}" if change else str(e))
    return variants, seeds, input_path, out or str(Path("out") / Path(input_path).stem), gt

def run(cloud: PointCloud, s: Settings, out, input_path):
    """Train, mesh, measure and draw; write every output into the folder `out`."""
    t0 = time.perf_counter()
    field, log = train(cloud, s)
    seconds = time.perf_counter() - t0
    print(f"trained {s.iters} steps in {seconds:.1f} s ({1000 * seconds / s.iters:.0f} ms/step), "
          f"final loss {log[-1]['total']:.4g}")
    t0 = time.perf_counter()
    mesh = extract_mesh(evaluate_grid(field, s.resolution, s.lipschitz), cloud)
    print(f"meshed at {s.resolution}^3 in {time.perf_counter() - t0:.1f} s: "
          f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    writers = {  # the small files first, the model (the largest) last
        "settings.json": lambda tmp: write_json(tmp, dict(input=str(input_path), **dataclasses.asdict(s))),
        "losses.csv": lambda tmp: write_csv(tmp, log),
        "mesh.ply": lambda tmp: mesh.export(tmp)}
    if s.pictures:
        values, (u, v, normal) = sdf_slice(field, cloud)
        name = Path(input_path).name
        writers.update({
            "losses.png": lambda tmp: plot_losses(log, tmp),
            "slice.png": lambda tmp: plot_slice(values, tmp, f"{name}: f on the plane {normal} = 0", (u, v)),
            "preview.png": lambda tmp: render_preview(mesh, tmp, name, preview_up(s, input_path))})
    writers["model.pt"] = lambda tmp: save_model(field, tmp)
    return finish(cloud, s, out, writers, dict(field=field, mesh=mesh, log=log, train_seconds=seconds))

def finish(cloud: PointCloud, s: Settings, out, writers, result):
    """Write a run's outputs into the folder `out`; then, with a ground truth, measure its mesh and
    write metrics.json. Returns `result` with its metrics (None without a ground truth)."""
    write_outputs(Path(out), writers)
    metrics = None
    if cloud.gt_mesh is not None:
        t0 = time.perf_counter()
        metrics = dict(mesh_metrics(result["mesh"], cloud.gt_mesh, s.samples),
                       train_seconds=round(result["train_seconds"], 1))
        print(f"metrics ({metrics['samples']} samples, {time.perf_counter() - t0:.0f} s): "
              + ", ".join(f"{k} {metrics[k]:.4g}" for k in ("chamfer", "hausdorff", "iou", "components")))
        write_outputs(Path(out), {"metrics.json": lambda tmp: write_json(tmp, metrics)})
    print(f"wrote {out}/")
    return dict(result, metrics=metrics)

POISSON_DEPTH = 8  # pymeshlab's default: a 256^3 grid, as our meshing's

def poisson_mesh(cloud: PointCloud, depth=POISSON_DEPTH):
    """Screened Poisson reconstruction (Kazhdan and Hoppe 2013) of the same points, by pymeshlab at
    its default depth: the classical yardstick beside the neural field. Without normals MeshLab
    estimates and orients them from 10 neighbours, with no way to tell out from in: a surface that
    comes back inside out (negative volume) is turned. Returns the mesh in the input's coordinates."""
    import pymeshlab
    import trimesh
    given = {} if cloud.normals is None else dict(v_normals_matrix=cloud.normals.astype(np.float64))
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=cloud.points.astype(np.float64), **given))
    if cloud.normals is None:
        meshes.compute_normal_for_point_clouds()
    meshes.generate_surface_reconstruction_screened_poisson(depth=depth)
    mesh = meshes.current_mesh()
    mesh = trimesh.Trimesh(mesh.vertex_matrix() / cloud.scale + cloud.center, mesh.face_matrix(), process=False)
    if cloud.normals is None and mesh.volume < 0:
        mesh.invert()
    return mesh

def run_poisson(cloud: PointCloud, s: Settings, out, input_path):
    """--compare poisson: poisson_mesh of the run's points, measured and drawn as a fit is."""
    t0 = time.perf_counter()
    mesh = poisson_mesh(cloud)
    seconds = time.perf_counter() - t0
    normals = "given" if cloud.normals is not None else "estimated by MeshLab"
    print(f"screened Poisson (depth {POISSON_DEPTH}, normals {normals}) in {seconds:.1f} s: {len(mesh.faces)} faces")
    writers = {"settings.json": lambda tmp: write_json(tmp, dict(input=str(input_path), method="screened Poisson",
                                                                 depth=POISSON_DEPTH, normals=normals, seed=s.seed)),
               "mesh.ply": lambda tmp: mesh.export(tmp)}
    if s.pictures:
        writers["preview.png"] = lambda tmp: render_preview(mesh, tmp, f"{Path(input_path).name}, screened Poisson",
                                                            preview_up(s, input_path))
    return finish(cloud, s, out, writers, dict(field=None, mesh=mesh, log=None, train_seconds=seconds))

def run_folder(out, name, seed, seeds):
    """Where a run writes: out/NAME/ (out/ itself for the single run), and in it seedS/ with --seeds."""
    folder = Path(out) if name == "run" else Path(out) / name
    return folder / f"seed{seed}" if seeds else folder

def numbers(result):
    """A run's metrics (COMPARED), or without a ground truth its training time alone."""
    found = result["metrics"] or dict(train_seconds=result["train_seconds"])
    return {metric: found[metric] for metric in COMPARED if metric in found}

def median_seed(runs):
    """The seed whose run has the median Chamfer (without a ground truth, the median final loss)."""
    measure = lambda seed: numbers(runs[seed]).get("chamfer", (runs[seed]["log"] or [dict(total=0)])[-1]["total"])
    return sorted(runs, key=measure)[(len(runs) - 1) // 2]

def compare(cloud: PointCloud, variants, out, input_path, seeds=None):
    """Run each variant (at each of `seeds`) into its run_folder, then tabulate and draw them side
    by side; over seeds each metric's median and range (also in metrics.json), and the median seed."""
    first = next(iter(variants.values()))  # the variants share the data
    # each seed's points, as its single run's: a mesh is sampled, and --input-noise drawn, with its seed
    clouds = {seed: cloud if seed == first.seed else dataclasses.replace(
        load_input(input_path, dataclasses.replace(first, seed=seed)), gt_mesh=cloud.gt_mesh)
        for seed in seeds or [first.seed]}
    results = {}
    for name, s in variants.items():
        results[name] = {}
        for seed, points in clouds.items():
            print(f"--- {name}" + (f", seed {seed}" if seeds else ""))
            fit = run_poisson if name == "poisson" else run
            results[name][seed] = fit(points, dataclasses.replace(s, seed=seed), run_folder(out, name, seed, seeds),
                                      input_path)
    if cloud.normals is None:  # Poisson's row says how it got its normals
        results = {("poisson (normals estimated)" if k == "poisson" else k): v for k, v in results.items()}
    measured = {name: {metric: [numbers(r)[metric] for r in runs.values()]
                       for metric in numbers(next(iter(runs.values())))}
                for name, runs in results.items()}  # {name: {metric: a value per seed}}
    table = compare_table(measured)
    middle = {(f"{name}, seed {median_seed(runs)}" if seeds else name): runs[median_seed(runs)]
              for name, runs in results.items()}
    up = preview_up(first, input_path)
    writers = {"compare.md": lambda tmp: Path(tmp).write_text(table)}
    if first.pictures:
        writers["compare.png"] = lambda tmp: plot_compare({k: r["mesh"] for k, r in middle.items()},
                                                          {k: r["log"] for k, r in middle.items()}, tmp, up)
    if seeds:
        summary = {name: {metric: dict(median=statistics.median(v), min=min(v), max=max(v),
                                       seeds=dict(zip(map(str, seeds), v))) for metric, v in m.items()}
                   for name, m in measured.items()}
        writers["metrics.json"] = lambda tmp: write_json(tmp, summary)
    write_outputs(Path(out), writers)
    print(table)
    return results

def main(argv=None):
    try:
        variants, seeds, input_path, out, gt = parse_args(sys.argv[1:] if argv is None else argv)
        s = next(iter(variants.values()))  # the variants differ in noise or loss, not in data
        device = pick_device(s.device)
        t0 = time.perf_counter()
        cloud = load_input(input_path, s)
        fits = [v for name, v in variants.items() if name != "poisson"]
        if cloud.normals is None and (w_normal := max([v.w_normal for v in fits], default=0)) > 0:
            raise UserError(f"{input_path}: has no normals (3 columns), but the normal loss needs them "
                            f"(--w-normal {w_normal:g}): use --loss hotspot, or --w-normal 0")
        print(f"read {len(cloud.points)} points{' with normals' if cloud.normals is not None else ''}"
              f" from {input_path} in {time.perf_counter() - t0:.1f} s")
        beside = Path(input_path).with_name(Path(input_path).stem + "_gt.ply")  # as in shapes/
        if gt is None and Path(input_path).suffix.lower() == ".xyz" and beside.is_file():
            gt = str(beside)
        if gt:
            if not Path(gt).is_file():
                raise UserError(f"--gt {gt}: no such file")
            cloud.gt_mesh = read_mesh(Path(gt))
            print(f"ground truth: {gt}")
        for variant in variants.values():
            check_memory(variant, device, cloud.points.shape[1])
        single = list(variants) == ["run"] and not seeds
        names = OUTPUT_FILES if single else ["compare.md", "compare.png", "metrics.json"] + [
            str(run_folder(Path(), v, seed, seeds) / file) for v in variants for seed in seeds or [None]
            for file in OUTPUT_FILES]
        out = prepare_out_dir(out, names, [input_path, gt])
        speed_up_cpu()
        if single:
            run(cloud, s, out, input_path)
        else:
            compare(cloud, variants, out, input_path, seeds)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except (MemoryError, RuntimeError) as e:  # torch's failed allocations: RuntimeErrors "...out of memory"
        if not (isinstance(e, MemoryError) or "can't allocate memory" in str(e) or "out of memory" in str(e)):
            raise
        print(f"error: {out_of_memory(s, device)}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted; the outputs written so far are complete", file=sys.stderr)
        sys.exit(130)

if __name__ == "__main__":
    main()
