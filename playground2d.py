"""
playground2d.py: the ideas of sp_sdf.py on a line and in the plane, in seconds on a CPU.

    python playground2d.py                             # the whole tour: out/playground2d/
    python playground2d.py --experiment sp --shape comb
    python playground2d.py --list                      # the shapes
    python playground2d.py --live                      # a window: one fit, drawn while it trains

It imports the hash encoding, the field, the losses, the SP schedules and the training
step from sp_sdf.py and adds only what 2D needs: shapes with exact signed distances, pictures
of a whole field, and metrics of every 2D fit against the exact field (metrics.md). The tour:

1. nonunique: on a line, S = {-1, +1}. The eikonal equation |f'| = 1 with f = 0 on S (the
   report's (1)) has many solutions besides the signed distance |x| - 1 (Fig. 1); which
   one does gradient descent find, from several seeds, with and without the off-surface
   term (5) or the heat loss (9)?
2. losses: one shape (the star, or --shape) fitted with each combination of terms: surface
   + eikonal, then + off-surface, + normal, + heat, and heat without eikonal (Fig. 9).
3. sp: the SP schedules none / exp / constant / sine on the comb and the nested rings
   (or --shape), same seed; and what SP's noisy queries do to a fitted field: their
   mean is a blurred field.
4. encoding: what the levels of the hash grid store after fitting the star (or --shape),
   and one lookup: a point and the corners of its cell.

--live instead opens a window (LiveView) with the field, |grad f| and the loss terms of one
fit, redrawn while it trains, and the knobs as controls: a shape (or the line of part 1), the
loss, its weights, the SP schedule, alpha, its share of training, the steps and the seed.
"""
import argparse
import dataclasses
import functools
import sys
import time
from pathlib import Path

import numpy as np
import torch
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.widgets import Button, RadioButtons, TextBox

import sp_sdf

# ----------------------------------------------------------------------------
# Shapes with exact signed distances. A shape is a union of disjoint parts (polygons,
# disks, rings); for disjoint parts the SDF of the union is the minimum of theirs.

def polygon(*xy):
    """A simple polygon, its vertices stored counter-clockwise (positive signed area)."""
    xy = np.array(xy, dtype=np.float64)
    area = np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]) / 2
    return ("polygon", xy if area > 0 else xy[::-1])

def disk(cx, cy, r):
    return ("disk", (cx, cy, r))

def ring(cx, cy, r_in, r_out):
    return ("ring", (cx, cy, r_in, r_out))

def star(points=5, r_out=0.75, r_in=0.32):
    angle = np.pi / 2 + np.arange(2 * points) * np.pi / points
    radius = np.where(np.arange(2 * points) % 2 == 0, r_out, r_in)
    return polygon(*np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1))

def comb(teeth=4, gap=0.06):
    """A bar with teeth pointing down, narrow gaps between them: thin walls."""
    width = (1.3 - (teeth - 1) * gap) / teeth
    xy = [(-0.65, 0.55)]
    for t in range(teeth):  # down one tooth, up the other side, across the gap
        left = -0.65 + t * (width + gap)
        xy += [(left, -0.6), (left + width, -0.6), (left + width, 0.3)]
        if t < teeth - 1:
            xy += [(left + width + gap, 0.3)]
    xy += [(0.65, 0.55)]
    return polygon(*xy)

SHAPES = {
    "circle": ("a disk: the simplest case", [disk(0, 0, 0.6)]),
    "square": ("sharp corners", [polygon((-0.55, -0.55), (0.55, -0.55), (0.55, 0.55), (-0.55, 0.55))]),
    "L": ("a concave corner", [polygon((-0.6, -0.6), (0.6, -0.6), (0.6, -0.15), (-0.15, -0.15),
                                       (-0.15, 0.6), (-0.6, 0.6))]),
    "star": ("thin spikes", [star()]),
    "two_disks": ("two pieces", [disk(-0.45, 0.0, 0.3), disk(0.45, 0.1, 0.25)]),
    "annulus": ("a hole", [ring(0, 0, 0.3, 0.65)]),
    "comb": ("thin teeth, narrow gaps", [comb()]),
    "rings": ("nested rings: a hole inside a hole", [ring(0, 0, 0.5, 0.72), ring(0, 0, 0.12, 0.3)]),
}

def part_sdf(part, p):
    kind, data = part
    if kind == "disk":
        cx, cy, r = data
        return np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r
    if kind == "ring":
        cx, cy, r_in, r_out = data
        return np.abs(np.hypot(p[:, 0] - cx, p[:, 1] - cy) - (r_in + r_out) / 2) - (r_out - r_in) / 2
    from matplotlib.path import Path as MplPath
    a, b = data, np.roll(data, -1, axis=0)  # the edges a -> b
    ab = b - a
    t = np.clip(((p[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)  # nearest point's place
    dist = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1).min(1)
    return np.where(MplPath(data).contains_points(p), -dist, dist)

def exact_sdf(shape, p):
    """The signed distance of the points p (N, 2) to a shape: negative inside."""
    return np.min([part_sdf(part, p) for part in SHAPES[shape][1]], axis=0)

def boundary_points(shape, n, seed=0):
    """n points spread uniformly along the shape's boundary, with outward normals."""
    pieces = []  # (length, sampler) per boundary curve
    for kind, data in SHAPES[shape][1]:
        if kind == "polygon":
            for a, b in zip(data, np.roll(data, -1, axis=0)):
                d = b - a  # counter-clockwise: the outward normal is d turned clockwise
                pieces.append((np.linalg.norm(d), lambda u, a=a, d=d: (
                    a + u[:, None] * d, np.tile([d[1], -d[0]] / np.linalg.norm(d), (len(u), 1)))))
        else:
            cx, cy, *radii = data
            for r, side in ([(radii[0], 1)] if kind == "disk" else [(radii[0], -1), (radii[1], 1)]):
                pieces.append((2 * np.pi * r, lambda u, r=r, side=side, c=(cx, cy): (
                    np.array(c) + r * np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)], 1),
                    side * np.stack([np.cos(2 * np.pi * u), np.sin(2 * np.pi * u)], 1))))
    rng = np.random.default_rng(seed)
    lengths = np.array([length for length, _ in pieces])
    which = rng.choice(len(pieces), n, p=lengths / lengths.sum())
    points, normals = np.zeros((n, 2)), np.zeros((n, 2))
    for k, (_, sample) in enumerate(pieces):
        mask = which == k
        points[mask], normals[mask] = sample(rng.random(mask.sum()))
    return points.astype(np.float32), normals.astype(np.float32)

# ----------------------------------------------------------------------------
# Fitting: sp_sdf's training loop on a 2D point cloud (already in the box [-1, 1]^2).

# sp_sdf.py's defaults scaled to the plane, on the CPU (no gain from a GPU at this size):
# fewer, coarser levels and a smaller table (a curve has less detail than a scan), 1000 + 1000
# points a step, and a circle of radius 0.5 to start from, as the shapes fill the box (from
# sp_sdf's 0.1 their inside stays too shallow).
# SIREN's losses (6), as in the report's experiments, and constant learning rates, as the official code
SMALL_2D = dict(levels=8, log2_table=14, base_res=8, finest_res=256, batch=1000, iters=300, device="cpu",
                init_radius=0.5, loss="siren", lr_decay=0.0)
GRID = 256  # the exact and the learned field are compared on GRID x GRID points

def cloud_2d(shape, seed):
    """5000 points of the shape's boundary with their normals, already in the box."""
    return sp_sdf.PointCloud(*boundary_points(shape, 5000, seed), np.zeros(2), 1.0)

def fit_2d(shape, s):
    return sp_sdf.train(cloud_2d(shape, s.seed), s, progress=False)[0]

def grid_points(n=GRID):
    axis = np.linspace(-1, 1, n)
    u, v = np.meshgrid(axis, axis, indexing="ij")
    return np.stack([u.ravel(), v.ravel()], 1)

@functools.lru_cache
def exact_grid(shape, n=GRID):
    """The exact SDF on the n x n grid, computed once per shape for its panels and metrics."""
    exact = exact_sdf(shape, grid_points(n)).reshape(n, n)
    exact.setflags(write=False)  # shared by its callers
    return exact

@torch.no_grad()
def field_on_grid(field, n=GRID, alpha=0.0, samples=1):
    """f on the grid; with alpha > 0 the mean of `samples` SP queries of the hash grid
    at x + alpha * N(0, I), the stochastic estimate of a blurred field."""
    x = torch.from_numpy(grid_points(n)).float()
    if alpha == 0:
        return field(x).numpy().reshape(n, n)
    f = sum(field(x, sp_sdf.sp_noise(x, alpha)) for _ in range(samples)) / samples
    return f.numpy().reshape(n, n)

def zero_contour(values):
    """The zero level set of a grid [-1, 1]^2 as points, by scikit-image."""
    from skimage.measure import find_contours
    lines = find_contours(values, 0.0)
    return np.concatenate(lines) / (values.shape[0] - 1) * 2 - 1 if lines else np.zeros((0, 2))

def metrics_2d(shape, values):
    """The learned field on the grid against the exact one: IoU of the insides in the box
    [-1, 1]^2; Chamfer and Hausdorff of the zero contour against the true curve in the shape's
    diagonals, as sp_sdf.py does (from the contour |sdf| itself; back, from 20,000 points on the
    curve); mean |f - sdf| near the curve (|sdf| < 0.05) and in the whole box."""
    from scipy.spatial import cKDTree
    exact = exact_grid(shape, values.shape[0])
    inside, truth = values < 0, exact < 0
    iou = (inside & truth).sum() / max((inside | truth).sum(), 1)
    curve = boundary_points(shape, 20_000, seed=1)[0]
    diagonal = np.linalg.norm(curve.max(0) - curve.min(0))
    chamfer = hausdorff = float("inf")  # unless there is a zero contour
    if len(found := zero_contour(values)):
        a = np.abs(exact_sdf(shape, found))
        b = cKDTree(found).query(curve)[0]
        chamfer, hausdorff = (a.mean() + b.mean()) / 2 / diagonal, max(a.max(), b.max()) / diagonal
    error = np.abs(values - exact)
    return dict(iou=iou, chamfer=chamfer, hausdorff=hausdorff,
                error_near=error[np.abs(exact) < 0.05].mean(), error_box=error.mean())

# ----------------------------------------------------------------------------
# Pictures.

def field_panel(ax, values, shape, title):
    """One fitted field: colours by sp_sdf's convention (blue inside, red outside),
    its zero contour in black and the true curve dashed in green."""
    image, ticks = sp_sdf.sdf_image(ax, values)
    true_curve(ax, shape)
    zero_set(ax, values)
    ax.set_title(title, fontsize=9)
    ax.set(xticks=[-1, 0, 1], yticks=[-1, 0, 1])
    return image, ticks

def true_curve(ax, shape):
    axis = np.linspace(-1, 1, GRID)
    return ax.contour(axis, axis, exact_grid(shape).T, levels=[0], colors="limegreen", linewidths=1.2,
                      linestyles="--")

def zero_set(ax, values):
    """The zero contour of values on the grid in black; None if f has one sign."""
    if values.min() < 0 < values.max():
        axis = np.linspace(-1, 1, values.shape[0])
        return ax.contour(axis, axis, values.T, levels=[0], colors="black", linewidths=1.2)

def panels(fields, shape, path, suptitle):
    """A row of field panels with one colour bar each and a legend for the lines."""
    from matplotlib.lines import Line2D
    plt = sp_sdf.pyplot()
    fig, axes = plt.subplots(1, len(fields), figsize=(3.1 * len(fields), 3.4), dpi=100, squeeze=False)
    for ax, (title, values) in zip(axes[0], fields.items()):
        image, ticks = field_panel(ax, values, shape, title)
        fig.colorbar(image, ax=ax, fraction=0.046, pad=0.03, label="f", ticks=ticks)
        ax.set_xlabel("x")
    axes[0][0].set_ylabel("y")
    fig.legend([Line2D([], [], color="black"), Line2D([], [], color="limegreen", ls="--")],
               ["learned zero set", "true curve"], loc="lower center", ncol=2, fontsize=9)
    fig.suptitle(suptitle, fontsize=10)
    save(fig, path, rect=(0, 0.07, 1, 1))

def save(fig, path, rect=(0, 0, 1, 1)):
    """Lay the figure out within `rect` (of the figure, for a legend below) and write it."""
    fig.tight_layout(rect=rect)
    sp_sdf.write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    sp_sdf.pyplot().close(fig)

# ----------------------------------------------------------------------------
# The experiments. Each returns its metrics rows.

SIREN, HOTSPOT = sp_sdf.LOSS_PRESETS["siren"], sp_sdf.LOSS_PRESETS["hotspot"]
LOSS_VARIANTS = {  # sp_sdf's loss presets, with terms switched off
    "surface + eikonal": {**SIREN, "w_normal": 0, "w_offsurface": 0},
    "+ off-surface (5)": {**SIREN, "w_normal": 0},
    "+ normal (3)": SIREN,
    "+ heat (9), HotSpot": HOTSPOT,
    "heat, no eikonal": {**HOTSPOT, "w_eikonal": 0},
}

# The line [-2, 2], and a field four levels deep on it (sp_sdf's box [-1, 1] holds x / 2).
LINE_X = np.linspace(-2, 2, 401)
LINE = dict(levels=4, log2_table=10, base_res=4, finest_res=32, hidden=32, batch=256, iters=300,
            device="cpu", lr_decay=0.0)

def wrong_sign(curve):
    """Where f on LINE_X has the wrong sign, away from S (a false zero crossing)."""
    away = np.abs(np.abs(LINE_X) - 1) > 0.05
    return away & (np.sign(curve) != np.sign(np.abs(LINE_X) - 1))

def zigzag(x):
    """Another solution of |f'| = 1 with f(-1) = f(1) = 0: equal to |x| - 1 for |x| >= 1/2,
    it folds back to 0 at x = 0 instead of reaching -1 there."""
    return np.abs(np.abs(x) - 0.5) - 0.5

# S = {-1, +1}: the points -1/2 and 1/2 of the box, normals outward, scale 2 back to x's units
LINE_CLOUD = sp_sdf.PointCloud(np.array([[-0.5], [0.5]], np.float32), np.array([[-1.0], [1.0]], np.float32),
                               np.zeros(1), 2.0)

def line_start(s, sphere_start=False):
    """A field on the line to start from: PyTorch's random layers, or with sphere_start sp_sdf's,
    the SDF of a small sphere (|x| - 2 init_radius)."""
    torch.manual_seed(s.seed)
    field = sp_sdf.make_field(s, dim=1)
    for layer in [] if sphere_start else [*field.hidden, field.out]:
        layer.reset_parameters()  # PyTorch's random initialisation
    return field

@torch.no_grad()
def line_values(field):
    """f on LINE_X, in x's units."""
    return 2 * field(torch.from_numpy(LINE_X / 2).float()[:, None]).numpy()

def fit_line(s, seeds, sphere_start=False):
    """f on LINE_X for S = {-1, +1} from each seed's start (line_start)."""
    curves = []
    for seed in seeds:
        seeded = dataclasses.replace(s, seed=seed)
        field = sp_sdf.train(LINE_CLOUD, seeded, progress=False, field=line_start(seeded, sphere_start))[0]
        curves.append(line_values(field))
    return curves

def experiment_nonunique(args, out):
    plt = sp_sdf.pyplot()
    # (loss weights and SP, start from the sphere?) of each panel
    off = LOSS_VARIANTS["+ off-surface (5)"]
    variants = {"surface + eikonal": ({**LOSS_VARIANTS["surface + eikonal"], "noise": "none"}, False),
                "+ off-surface (5)": ({**off, "noise": "none"}, False),
                "+ off-surface, SP (exp)": ({**off, "noise": "exp"}, False),
                "+ SP, from sp_sdf's sphere": ({**off, "noise": "exp"}, True),
                "+ heat (9), HotSpot": (LOSS_VARIANTS["+ heat (9), HotSpot"], False)}
    fig, axes = plt.subplots(1, 1 + len(variants), figsize=(20, 3.9), dpi=100, sharey=True)
    x, sdf = LINE_X, np.abs(LINE_X) - 1
    axes[0].plot(x, sdf, color="black", lw=2, label="signed distance |x| - 1")
    axes[0].plot(x, zigzag(x), color="tab:orange", lw=1.5, ls="--", label="also |f'| = 1, f(+-1) = 0")
    axes[0].set_title("two solutions of the eikonal equation", fontsize=9)
    axes[0].legend(fontsize=8, loc="upper center")
    rows = []
    for ax, (name, (weights, sphere_start)) in zip(axes[1:], variants.items()):
        s = sp_sdf.Settings(**{**LINE, **weights, "iters": args.iters or LINE["iters"]})
        curves = fit_line(s, range(args.seed, args.seed + 5), sphere_start)
        ax.plot(x, sdf, color="black", lw=2, alpha=0.3)
        for k, curve in enumerate(curves):
            ax.plot(x, curve, lw=1, label=f"seed {args.seed + k}")
        inside = np.abs(x) < 1
        errors = [np.abs(c - sdf)[inside].max() for c in curves]
        right_sign = sum(not wrong_sign(c).any() for c in curves)
        ax.set_title(f"{name}\n5 seeds, {right_sign} with the right sign everywhere\n"
                     f"worst |f - sdf| inside S: {max(errors):.2f}", fontsize=9)
        rows.append(dict(experiment="nonunique", shape="S = {-1, 1}", variant=name,
                         error_box=float(np.mean([np.abs(c - sdf).mean() for c in curves])),
                         fits_within_0_1=sum(e < 0.1 for e in errors), right_sign=int(right_sign)))
    axes[1].legend(fontsize=7, loc="upper center")
    for ax in axes:
        ax.axhline(0, color="0.6", lw=0.6)
        ax.plot([-1, 1], [0, 0], "o", color="black", ms=4)
        ax.set(xlabel="x", ylim=(-1.2, 1.2))
    axes[0].set_ylabel("f(x)")
    save(fig, out / "nonunique.png")
    print("nonunique.png: S = {-1, 1} on a line. Left, the signed distance and another function with "
          "|f'| = 1 almost everywhere and f = 0 on S. Right, 5 random starts of each loss.")
    return rows

def settings_2d(args, **kw):
    return sp_sdf.Settings(**{**SMALL_2D, "seed": args.seed, **({"iters": args.iters} if args.iters else {}),
                              **kw})

def experiment_losses(args, out):
    shape = args.shape or "star"
    fields, rows = {}, []
    for name, weights in LOSS_VARIANTS.items():
        field = fit_2d(shape, settings_2d(args, **{**weights, "noise": "none"}))
        fields[name] = field_on_grid(field)
        rows.append(dict(experiment="losses", shape=shape, variant=name, **metrics_2d(shape, fields[name])))
    panels(fields, shape, out / f"losses-{shape}.png", f"{shape}: each combination of loss terms, no SP")
    print(f"losses-{shape}.png: the learned SDF of {shape!r} for each loss (the report's Fig. 9)")
    return rows

def experiment_sp(args, out):
    plt = sp_sdf.pyplot()
    rows = []
    shapes = [args.shape] if args.shape else ["comb", "rings"]
    for shape in shapes:
        fields = {}
        for noise in ("none", "exp", "constant", "sine"):
            field = fit_2d(shape, settings_2d(args, noise=noise))
            fields[noise] = field_on_grid(field)
            rows.append(dict(experiment="sp", shape=shape, variant=noise, **metrics_2d(shape, fields[noise])))
            if noise == "none":
                plain = field  # fitted without SP: the blur figure queries it with noise
        panels(fields, shape, out / f"sp-{shape}.png", f"{shape}: the SP schedules, siren loss, same seed")
        print(f"sp-{shape}.png: the learned SDF of {shape!r} with each SP schedule")
        if shape == shapes[0]:  # what SP does to the field: blur it
            panels({"f, no noise": fields["none"],
                    "one query, alpha 0.02": field_on_grid(plain, alpha=0.02),
                    "mean of 32, alpha 0.02": field_on_grid(plain, alpha=0.02, samples=32),
                    "mean of 32, alpha 0.05": field_on_grid(plain, alpha=0.05, samples=32)},
                   shape, out / f"sp-blur-{shape}.png",
                   f"{shape}, fitted without SP, then queried at x + 1.9 alpha N(0, I)")
            print(f"sp-blur-{shape}.png: SP's noisy queries average to a blurred field")
    fig, ax = plt.subplots(figsize=(5.5, 3.4), dpi=100)
    for noise in ("exp", "constant", "sine"):
        s = settings_2d(args, noise=noise)
        ax.plot(range(s.iters), [sp_sdf.sp_alpha(i, s) for i in range(s.iters)], label=noise)
    ax.set(yscale="log", xlabel="step", ylabel="alpha (noise std / 1.9)")
    ax.set_title("the SP schedules of alpha (0 after the SP phase)", fontsize=10)
    ax.legend()
    save(fig, out / "sp-schedules.png")
    print("sp-schedules.png: alpha against the step for each schedule")
    return rows

def experiment_encoding(args, out):
    """What the hash grid stores: the first feature of four levels of a fitted shape,
    the cells of the coarse levels drawn, and one lookup: a point and its cell's corners."""
    plt = sp_sdf.pyplot()
    shape = args.shape or "star"
    field = fit_2d(shape, settings_2d(args))
    enc = field.encoding
    with torch.no_grad():
        features = enc(torch.from_numpy(grid_points()).float()).numpy().T  # (F * L, GRID^2)
    fig, axes = plt.subplots(1, 5, figsize=(15.5, 3.4), dpi=100)
    for ax, l in zip(axes, [0, 2, enc.n_dense - 1, enc.levels - 1]):
        res = enc.resolutions[l]
        image = features[l].reshape(GRID, GRID)  # feature 0 of level l
        v = np.percentile(np.abs(image), 99)  # a few extreme entries would wash out the rest
        ax.imshow(image.T, origin="lower", extent=(-1, 1, -1, 1), cmap="PuOr", vmin=-v, vmax=v)
        if res <= 24:
            for c in np.linspace(-1, 1, res + 1):
                ax.axhline(c, color="gray", lw=0.4)
                ax.axvline(c, color="gray", lw=0.4)
        if l == 2:  # one lookup: the query x and the 2^dim corners it interpolates
            x = np.array([0.28, 0.46])
            lower = np.floor((x + 1) / 2 * res) / res * 2 - 1
            corners = lower + np.array([[0, 0], [0, 1], [1, 0], [1, 1]]) * 2 / res
            ax.plot(*corners.T, "s", color="black", ms=3.5)
            ax.plot(*x, "o", color="red", ms=3.5)
        kind = "dense" if l < enc.n_dense else f"hashed into {enc.table_size} rows"
        ax.set_title(f"level {l}: {res} x {res} cells, {kind}", fontsize=9)
    field_panel(axes[-1], field_on_grid(field), shape, "the fitted f")
    fig.suptitle(f"{shape}: feature 0 of four of the {enc.levels} levels, after fitting", fontsize=10)
    save(fig, out / "encoding-levels.png")
    print("encoding-levels.png: what the levels of the hash grid store")
    return []

EXPERIMENTS = {"nonunique": experiment_nonunique, "losses": experiment_losses, "sp": experiment_sp,
               "encoding": experiment_encoding}

def metrics_table(rows):
    columns = ["experiment", "shape", "variant", "iou", "chamfer", "hausdorff", "error_near",
               "error_box", "fits_within_0_1", "right_sign"]
    used = [c for c in columns if any(c in r for r in rows)]
    cell = lambda v: "" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(used) + " |", "|" + "---|" * len(used)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in used) + " |" for r in rows]
    return "\n".join(lines) + "\n"

# ----------------------------------------------------------------------------
# The live view (--live): one fit, drawn while it trains, its knobs as widgets.

LIVE_SHAPES = (*SHAPES, "line")  # line: Fig. 1's S = {-1, +1}, from PyTorch's random layers
LIVE_LOSSES, LIVE_NOISES = ("siren", "siren-heat", "hotspot"), tuple(sp_sdf.SCHEDULES)
LIVE_BOXES = ("w_surface", "w_normal", "w_eikonal", "w_offsurface", "w_heat", "alpha", "sp_frac", "iters",
              "seed")
LIVE_START = dict(shape="star", loss="siren", noise="exp", iters=500, seed=0)

class QuietTextBox(TextBox):
    """matplotlib's TextBox, less a redraw: at every click anywhere each box stops typing, and
    drew the whole figure even if it was not typing (nine boxes: nine redraws a click)."""
    def stop_typing(self):
        if self.capturekeystrokes:
            super().stop_typing()

class LiveView:
    """A matplotlib window: the field with its zero set and the true curve, |grad f|, the loss terms
    and alpha; below, the controls. Start reads them and trains, a few steps between redraws; Stop
    halts and leaves the picture; Reset restores LIVE_START. Without a screen (tests) it works the
    same on Agg, with tick() called by hand instead of by the timer."""
    REFRESH = 0.15  # seconds of training between redraws (a redraw takes about 0.25 s)
    PIXELS = 128  # the panels' grid, coarser than GRID: a redraw in less time

    def __init__(self):
        import matplotlib.pyplot as plt  # the backend already chosen: a window's, or Agg in tests
        self.fig = fig = plt.figure("playground2d --live", figsize=(13, 7.5), dpi=100)
        self.ax_field, self.ax_grad, self.ax_loss = (fig.add_axes([x, 0.45, width, 0.48]) for x, width in
                                                    ((0.04, 0.27), (0.36, 0.27), (0.70, 0.23)))
        self.ax_alpha = self.ax_loss.twinx()
        self.radios = {}
        for k, (name, options) in enumerate((("shape", LIVE_SHAPES), ("loss", LIVE_LOSSES),
                                             ("noise", LIVE_NOISES))):
            ax = fig.add_axes([0.03 + 0.13 * k, 0.03, 0.11, 0.32])
            ax.set_title({"noise": "SP schedule"}.get(name, name), fontsize=9)
            self.radios[name] = RadioButtons(ax, options)
        self.boxes = {}  # two columns of five
        for k, name in enumerate(LIVE_BOXES):
            ax = fig.add_axes([0.52 + 0.17 * (k // 5), 0.29 - 0.065 * (k % 5), 0.08, 0.045])
            self.boxes[name] = QuietTextBox(ax, name.replace("_", "-") + " ", textalignment="left")
        self.buttons = {name: Button(fig.add_axes([0.72 + 0.09 * k, 0.03, 0.08, 0.05]), name)
                        for k, name in enumerate(("Start", "Stop", "Reset"))}
        self.status = fig.text(0.55, 0.36, "", fontsize=10)
        self.radios["loss"].on_clicked(lambda _: self.show_defaults())
        self.radios["noise"].on_clicked(lambda _: self.show_defaults())
        for name, act in (("Start", self.start), ("Stop", self.stop), ("Reset", self.reset)):
            self.buttons[name].on_clicked(lambda _, act=act: act())
        self.timer = fig.canvas.new_timer(interval=10)
        self.timer.add_callback(self.tick)
        self.steps, self.field, self.log, self.running, self.shape = None, None, [], False, None
        self.grad_bar = fig.colorbar(ScalarMappable(Normalize(0, 2), "viridis"), ax=self.ax_grad,
                                     fraction=0.046, pad=0.03)
        self.reset()

    def choice(self, name):
        return self.radios[name].value_selected

    def base(self):
        """The playground's settings for the chosen shape: SMALL_2D, or LINE on the line."""
        return {**(LINE if self.choice("shape") == "line" else SMALL_2D), "loss": self.choice("loss"),
                "noise": self.choice("noise")}

    def show_defaults(self):
        """Fill the weights, alpha and fraction boxes with what the chosen loss and schedule give."""
        s = sp_sdf.Settings(**self.base())
        for name in LIVE_BOXES[:7]:
            self.put(name, f"{getattr(s, name):g}")
        self.fig.canvas.draw_idle()

    def put(self, name, text):
        """Write a box's text without TextBox.set_val, which redraws the whole figure each time."""
        self.boxes[name].text_disp.set_text(text)

    def settings(self):
        """The Settings the controls describe; ValueError with a message if a box is not valid."""
        given = {}
        for name, box in self.boxes.items():
            kind, what = (int, "an integer") if name in ("iters", "seed") else (float, "a number")
            try:
                given[name] = kind(box.text)
            except ValueError:
                raise ValueError(f"{name.replace('_', '-')}: {box.text!r} is not {what}") from None
        return sp_sdf.Settings(**{**self.base(), **given})

    def start(self):
        self.stop()
        try:
            s = self.settings()
        except ValueError as e:
            return self.say(f"error: {e}", "firebrick")
        self.shape = self.choice("shape")
        if self.shape == "line":
            self.steps = sp_sdf.training(LINE_CLOUD, s, line_start(s))
        else:
            self.steps = sp_sdf.training(cloud_2d(self.shape, s.seed), s)
        self.log, self.running, self.began = [], True, time.perf_counter()
        self.clear()
        self.say(f"training {s.iters} steps ...")
        self.timer.start()

    def tick(self):
        """Train for REFRESH seconds (or to the end), then redraw."""
        if not self.running:
            return
        until = time.perf_counter() + self.REFRESH
        for self.field, row in self.steps:
            self.log.append(row)
            if time.perf_counter() > until:
                break
        else:
            self.running = False
            self.timer.stop()
            self.say(f"done: {len(self.log)} steps in {time.perf_counter() - self.began:.1f} s")
        self.draw()

    def stop(self):
        if self.running:
            self.say(f"stopped at step {len(self.log)}")
        self.running = False
        self.timer.stop()

    def reset(self):
        self.stop()
        for name, radio in self.radios.items():
            radio.set_active([label.get_text() for label in radio.labels].index(LIVE_START[name]))
        self.show_defaults()
        for name in ("iters", "seed"):
            self.put(name, str(LIVE_START[name]))
        self.field, self.log = None, []
        self.clear()
        self.grad_bar.ax.set_visible(False)
        self.say("press Start")

    def clear(self):
        for ax in (self.ax_field, self.ax_grad, self.ax_loss, self.ax_alpha):
            ax.clear()
        self.drawn, self.changing = False, []

    def say(self, text, color="black"):
        self.status.set_text(text)
        self.status.set_color(color)
        self.fig.canvas.draw_idle()

    def draw(self):
        """Redraw what the fit changes: the axes, the true curve and the legends are made once a fit."""
        first, self.drawn = not self.drawn, True
        for artist in self.changing:
            artist.remove()
        self.changing = [a for a in (self.draw_line if self.shape == "line" else self.draw_plane)(first) if a]
        if first:
            terms = [name for name in sp_sdf.LOSS_TERMS if name in self.log[-1]]
            self.curves = {name: self.ax_loss.plot([], [], lw=1, label=name)[0] for name in terms}
            self.curves["alpha"] = self.ax_alpha.plot([], [], color="black", ls=":", lw=1.2)[0]
            self.ax_loss.set(yscale="log", xlabel="step")
            self.ax_loss.minorticks_off()  # a faster redraw
            self.ax_loss.legend(fontsize=8, loc="lower left")
            self.ax_alpha.set_ylabel("alpha (dotted)")
            self.ax_alpha.yaxis.set_label_position("right")  # clear() put it back on the left
        for name, curve in self.curves.items():
            curve.set_data(range(len(self.log)), [r.get(name, np.nan) for r in self.log])
        self.ax_loss.relim()
        self.ax_loss.autoscale_view()
        self.ax_alpha.set_ylim(0, 1.05 * max(max(r["alpha"] for r in self.log), 0.01))  # x: shared
        self.ax_loss.set_title(f"loss terms, step {len(self.log)}", fontsize=9)
        self.fig.canvas.draw_idle()

    def draw_plane(self, first):
        if first:
            true_curve(self.ax_field, self.shape)
            self.ax_field.set(xticks=[-1, 0, 1], yticks=[-1, 0, 1])
            self.ax_field.set_title("f: learned zero set black, true curve green dashes", fontsize=9)
            self.ax_grad.set_title("|grad f|: the eikonal term (4) wants 1", fontsize=9)
            self.grad_bar.ax.set_visible(True)
        values = field_on_grid(self.field, self.PIXELS)
        x = torch.from_numpy(grid_points(self.PIXELS)).float().requires_grad_(True)
        slope = torch.autograd.grad(self.field(x).sum(), x)[0].norm(dim=1).reshape(self.PIXELS, self.PIXELS)
        return [sp_sdf.sdf_image(self.ax_field, values)[0], zero_set(self.ax_field, values),
                self.ax_grad.imshow(slope.numpy().T, origin="lower", extent=(-1, 1, -1, 1), interpolation="nearest",
                                    norm=self.grad_bar.norm, cmap=self.grad_bar.cmap)]

    def draw_line(self, first):
        from matplotlib.lines import Line2D
        if first:
            self.ax_field.plot(LINE_X, np.abs(LINE_X) - 1, color="limegreen", lw=2, ls="--")
            self.ax_field.plot([-1, 1], [0, 0], "o", color="black", ms=4)
            handles = [Line2D([], [], color="limegreen", lw=2, ls="--"), Line2D([], [], color="black"),
                       Line2D([], [], color="red", marker="x", ls="")]
            self.ax_field.legend(handles, ["|x| - 1", "f", "wrong sign"], fontsize=8, loc="upper center")
            self.ax_field.set(ylim=(-1.3, 1.3), xlabel="x", aspect="auto")
            self.ax_grad.axhline(1, color="0.5", lw=0.8)
            self.ax_grad.set(xlim=(-2, 2), ylim=(0, 2), xlabel="x", aspect="auto")
            self.ax_grad.set_title("|f'|: the eikonal term (4) wants 1", fontsize=9)
            self.grad_bar.ax.set_visible(False)
        curve = line_values(self.field)
        wrong = wrong_sign(curve)
        self.ax_field.set_title(f"S = {{-1, +1}}: {wrong.sum()} points of {len(LINE_X)} with the wrong sign",
                                fontsize=9)
        return [*self.ax_field.plot(LINE_X, curve, color="black", lw=1.2),
                *self.ax_field.plot(LINE_X[wrong], curve[wrong], "x", color="red", ms=4, label="wrong sign"),
                *self.ax_grad.plot(LINE_X[1:], np.abs(np.diff(curve)) / np.diff(LINE_X), color="tab:blue")]

    def run(self):
        import matplotlib.pyplot as plt
        self.start()
        plt.show()

# ----------------------------------------------------------------------------
# Command line.

def parse_args(argv):
    parser = sp_sdf.ArgumentParser(description=__doc__.split("\n\n")[0].strip(),
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--experiment", choices=["all", *EXPERIMENTS], default="all")
    parser.add_argument("--shape", help="the shape of the losses, sp and encoding experiments (--list names them)")
    parser.add_argument("--list", action="store_true", help="list the shapes and stop")
    parser.add_argument("--iters", type=int, help="training steps of every fit (default: 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/playground2d")
    parser.add_argument("--show", action="store_true", help="open the figures in a window at the end")
    parser.add_argument("--live", action="store_true",
                        help="a window instead: one fit drawn while it trains, its knobs as controls")
    args = parser.parse_args(argv)
    if args.shape is not None and args.shape not in SHAPES:
        parser.error(f"--shape {args.shape}: unknown; one of {', '.join(SHAPES)}")
    if args.shape is not None and args.experiment == "nonunique":
        parser.error("--shape: the nonunique experiment is on a line; the shapes are for the others")
    if args.iters is not None and args.iters < 1:
        parser.error(f"--iters must be at least 1, got {args.iters}")
    if not 0 <= args.seed < 2 ** 32:
        parser.error(f"--seed must be in [0, 2^32), got {args.seed}")
    return args

def main(argv=None):
    try:
        args = parse_args(sys.argv[1:] if argv is None else argv)
        if args.list:
            print("\n".join(f"{name:10s} {what}" for name, (what, _) in SHAPES.items()))
            return
        sp_sdf.speed_up_cpu()
        if args.live:
            if not open_window():
                raise sp_sdf.UserError("--live: no window can open here (no display, or no Tk, Qt or "
                                       "macOS toolkit for matplotlib)")
            return LiveView().run()
        out = sp_sdf.prepare_out_dir(args.out, [], [])
        rows, start = [], time.perf_counter()
        for name, run in EXPERIMENTS.items():
            if args.experiment in ("all", name):
                rows += run(args, out)
    except sp_sdf.UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted; the figures written so far are complete", file=sys.stderr)
        sys.exit(130)
    table = metrics_table(rows)
    sp_sdf.write_atomic(out / "metrics.md", lambda tmp: Path(tmp).write_text(table))
    print(table)
    print(f"wrote {out}/ in {time.perf_counter() - start:.0f} s")
    if args.show:
        show(out)

def open_window():
    """Switch matplotlib to a backend that opens windows, if this machine has one; True if so."""
    plt = sp_sdf.pyplot()
    for backend in ("macosx", "QtAgg", "TkAgg"):  # whichever this machine can open
        try:
            plt.switch_backend(backend)
            return True
        except Exception:  # no such toolkit, or no display
            continue
    return False

def show(out):
    plt = sp_sdf.pyplot()
    if not open_window():
        print("(--show: no window can open here; the figures are in the folder)")
        return
    for path in sorted(out.glob("*.png")):
        plt.figure(path.name)
        plt.imshow(plt.imread(path))
        plt.axis("off")
    plt.show()

if __name__ == "__main__":
    main()
