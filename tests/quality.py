"""Reconstruction quality of sp_sdf.py's defaults (not a test: pytest does not collect it).

    python tests/quality.py                             # shipped shapes and ../shared/data, seeds 0, 1, 2
    python tests/quality.py --data ~/meshes --seeds 0   # the report's meshes from a folder, one seed
    python tests/quality.py --only torus armadillo      # some of the inputs
    python tests/quality.py --settings "" "--alpha 0.05"  # rows of settings: any sp_sdf.py options

Fits each input with each row of settings (by default: the defaults, `--noise none`, the report's
loss (6) `--loss siren`, and `--loss hotspot`, which does not use the normals) at each seed, as
`python sp_sdf.py INPUT OPTIONS --seed S` would, and prints one Markdown row per run: Chamfer,
Hausdorff and IoU against the ground truth, the volume against the ground truth's, the pieces
and the ground truth's, as a mesh and on the grid (its exact SDF meshed as the fit's field is: a
perfect field's pieces, where parts thinner than a cell break), how many of the extra pieces lie
where the truth is narrower than a marching-cubes cell (a crevice or a thin part, which that grid
cannot show as they are), the training time. Then a short table, a row per input (with the share
of its surface that is that narrow): each cell the median Chamfer over the seeds, (min-max), the
most pieces of any seed and, in brackets, the most not at a narrow place. `--jobs 2` runs two
fits at a time, each on one thread: the same runs to rounding, in about 0.8 of the time. `--log FILE` appends each run's numbers to FILE as a JSON
line and skips runs already there, so an interrupted hour resumes.

The shipped shapes come with their ground truth (shapes/NAME_gt.ply); a mesh input is its own,
and `cow, 1 % noise` is the cow's points with the report's noisy-input Gaussian (Fig. 6). The
report's meshes are not shipped: inputs missing from the data folder are skipped with a message
(the tutorial says where to download them).
"""
import argparse
import json
import multiprocessing
import os
import shlex
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sp_sdf  # noqa: E402

SHIPPED = ["torus", "creature", "cage", "knot", "comb", "bracket"]
REPORT = {"armadillo": "armadillo.obj", "cow": "cow.obj", "dragon": "dragon.obj", "lucy": "lucy.obj",
          "robot dog": "robotdog.obj", "bunny": "stanford-bunny.obj", "cow, 1 % noise": "cow.obj"}
EXTRA = {"cow, 1 % noise": "--input-noise 0.01"}  # options of the input itself
SETTINGS = ["", "--noise none", "--loss siren", "--loss hotspot"]  # "": the defaults


def inputs(data):
    """(name, input path, ground-truth path) of every input that is there."""
    found = [(name, ROOT / "shapes" / f"{name}.xyz", ROOT / "shapes" / f"{name}_gt.ply")
             for name in SHIPPED]
    for name, file in REPORT.items():
        path = Path(data) / file
        if path.is_file():
            found.append((name, path, path))
        else:
            print(f"skipped {name}: {path} not found", flush=True)
    return found


def fit(name, path, gt, options, seed, normals=True, on_grid=True, threads=None):
    """sp_sdf's whole run on one input (train, mesh, measure; no pictures, which nobody would see) in a
    scratch folder; its metrics, the volume against the ground truth's and the ground truth's pieces,
    with on_grid also on the grid (pieces_on_grid). Options may be `--compare poisson` (screened
    Poisson); normals=False drops the input's normals."""
    if threads:
        sp_sdf.torch.set_num_threads(threads)
    sp_sdf.speed_up_cpu()  # as the command line does
    argv = [str(path), *shlex.split(options), *shlex.split(EXTRA.get(name, "")), "--seed", str(seed),
            "--no-pictures"]
    (method, s), = sp_sdf.parse_args(argv)[0].items()
    cloud = sp_sdf.load_input(str(path), s)
    cloud.gt_mesh = sp_sdf.read_mesh(Path(gt))
    if not normals:
        cloud.normals = None
    with tempfile.TemporaryDirectory() as out:
        result = (sp_sdf.run_poisson if method == "poisson" else sp_sdf.run)(cloud, s, out, path)
    truth = cloud.gt_mesh.copy()
    truth.merge_vertices()  # OBJ files may repeat a vertex per face; components() needs them shared
    cell = 2 / (s.resolution - 1) / cloud.scale  # the marching-cubes grid's spacing, in the input's units
    return dict(result["metrics"], input=name, settings=options, seed=seed, normals=normals,
                volume=float(result["mesh"].volume / truth.volume), truth=sp_sdf.components(truth),
                narrow=narrow_pieces(result["mesh"], truth, cell), narrow_share=narrow_share(truth, cell, seed),
                **(dict(truth_on_grid=pieces_on_grid(truth, cloud, s.resolution)) if on_grid else {}))


def narrow_here(truth, points, normals, cell, steps=10):
    """Where the truth is narrower than a marching-cubes cell at its surface points: stepping along
    the outward normal up to one cell meets its solid again (a crevice), or stepping inward meets
    the outside (a thin part). A grid of that spacing cannot show either as it is."""
    offsets = cell * np.linspace(1 / steps, 1, steps)[:, None, None] * normals
    out, within = sp_sdf.inside(truth, np.concatenate([points + offsets, points - offsets]).reshape(-1, 3)
                                ).reshape(2, steps, -1)
    return out.any(0) | ~within.all(0)  # a crevice | a thin part


def narrow_pieces(mesh, truth, cell):
    """How many of the mesh's pieces (as sp_sdf.components() finds them), all but the largest by area,
    lie where the truth is narrower than a cell: narrow_here at the truth's nearest point to most of the
    piece's vertices."""
    import igl
    import trimesh
    pieces = trimesh.graph.connected_components(mesh.edges, min_len=1)  # vertex indices, a list per piece
    piece_of = np.empty(len(mesh.vertices), np.int64)
    for i, vertices in enumerate(pieces):
        piece_of[vertices] = i
    area = np.bincount(piece_of[mesh.faces[:, 0]], mesh.area_faces, len(pieces))
    count = 0
    for i in np.argsort(area)[:-1]:
        _, face, nearest = igl.point_mesh_squared_distance(mesh.vertices[pieces[i]], truth.vertices,
                                                           truth.faces.astype(np.int64))
        count += narrow_here(truth, nearest, truth.face_normals[face], cell).mean() > 0.5
    return int(count)


def narrow_share(truth, cell, seed, samples=20_000):
    """The share of the truth's outer surface (sample_mesh's points) where it is narrower than a cell."""
    points, normals = sp_sdf.sample_mesh(truth, samples, seed)
    return float(narrow_here(truth, points, normals, cell).mean())


class ExactSDF(sp_sdf.torch.nn.Module):
    """A mesh's exact signed distance in a cloud's normalised box (libigl: the distance to the nearest
    triangle, negative where the winding number is above 0.5), as a field that evaluate_grid() meshes."""

    def __init__(self, mesh, cloud):
        super().__init__()
        self.on_cpu = sp_sdf.torch.nn.Parameter(sp_sdf.torch.zeros(0))  # evaluate_grid's device
        self.vertices = (np.asarray(mesh.vertices, np.float64) - cloud.center) * cloud.scale
        self.faces = np.asarray(mesh.faces, np.int64)

    def forward(self, x):
        import igl
        p = x.double().numpy()
        distance = np.sqrt(igl.point_mesh_squared_distance(p, self.vertices, self.faces)[0])
        inside = igl.fast_winding_number(self.vertices, self.faces, p) > 0.5
        return sp_sdf.torch.from_numpy(np.where(inside, -distance, distance)).float()


def pieces_on_grid(mesh, cloud, resolution):
    """The pieces of the mesh's exact SDF meshed as a fit's field is (the same box, grid and marching
    cubes): what a perfect field gives at this resolution, where parts thinner than a cell break."""
    with sp_sdf.torch.no_grad():
        values = sp_sdf.evaluate_grid(ExactSDF(mesh, cloud), resolution, lipschitz=1.0, chunk=2 ** 18)
    return sp_sdf.components(sp_sdf.extract_mesh(values, cloud))


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data"),
                   help="folder with the report's meshes (default: ../shared/data)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="only these inputs")
    p.add_argument("--settings", nargs="+", metavar="OPTIONS", default=SETTINGS,
                   help="rows of settings, each a string of sp_sdf.py options ('' the defaults; default: "
                        + ", ".join(repr(v) for v in SETTINGS) + ")")
    p.add_argument("--seeds", type=lambda text: [int(v) for v in text.split(",")], default=[0, 1, 2],
                   help="comma-separated seeds (default: 0,1,2)")
    p.add_argument("--jobs", type=int, default=1, help="fits at a time, one thread each if more than 1")
    p.add_argument("--log", help="append each run's numbers here as JSON lines; skip runs already there")
    return p.parse_args(argv)


def number(x):
    """Three significant digits, without an exponent: 0.0000623."""
    return np.format_float_positional(x, precision=3, fractional=False, trim="-")


def median_cell(values):
    """The values' median (min-max), three significant digits each: one cell of the short tables."""
    values = sorted(values)
    return f"{number(statistics.median(values))} ({number(values[0])}-{number(values[-1])})"


def label(options):
    return options or "default"


def main():
    args = parse_args(sys.argv[1:])
    wanted = {(name, options, seed): (name, path, gt, options, seed) for name, path, gt in inputs(args.data)
              if not args.only or name in args.only for options in args.settings for seed in args.seeds}
    known = fit_all(wanted, args.jobs, args.log)
    print_tables([known[k] for k in wanted], args.settings)  # in the order asked for


def fit_all(wanted, jobs, log=None, key=lambda r: (r["input"], r["settings"], r["seed"])):
    """{key: fit(*task)} for each {key: task} of `wanted`, `jobs` at a time, each run's
    numbers appended to the file `log` as a JSON line; runs found in `log` are not run again."""
    runs = [json.loads(line) for line in open(log)] if log and Path(log).is_file() else []
    known = {key(r): r for r in runs}
    if jobs > 1:  # one OpenMP thread per fit, asleep when idle: MeshLab's spin on the other fit's core
        os.environ.update(OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {k: pool.submit(fit, *task, threads=1 if jobs > 1 else None)
                   for k, task in wanted.items() if k not in known}
        for k, future in futures.items():  # in order, so that the log reads as the table
            r = known[k] = future.result()
            print(f"--- {r['input']}, {label(r['settings'])}, seed {r['seed']}: Chamfer {r['chamfer']:.4g}, "
                  f"{r['components']} pieces", flush=True)
            if log:
                with open(log, "a") as f:
                    f.write(json.dumps(r) + "\n")
    return known


def print_tables(runs, settings):
    rows = ["| input | settings | seed | Chamfer | Hausdorff | IoU | volume | pieces (narrow; truth, on the grid) "
            "| train s |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in runs:
        rows.append(f"| {r['input']} | {label(r['settings'])} | {r['seed']} | {r['chamfer']:.4g} | "
                    f"{r['hausdorff']:.4g} | {r['iou']:.4f} | {r['volume']:.3f} | {r['components']} "
                    f"({r.get('narrow', '?')}; {r['truth']}, {r.get('truth_on_grid', '?')}) | {r['train_seconds']:.0f} |")
    print("\n".join(rows))
    print("\nChamfer: median (min-max) over the seeds, and the most pieces (the most not where the truth is "
          "narrower than a cell):\n")
    names = list(dict.fromkeys(r["input"] for r in runs))
    print("| input (pieces) | " + " | ".join(label(o) for o in settings) + " |")
    print("|---|" + "---:|" * len(settings))
    for name in names:
        cells = []
        for options in settings:
            mine = [r for r in runs if r["input"] == name and r["settings"] == options]
            if not mine:
                cells.append("-")
                continue
            elsewhere = [r["components"] - r["narrow"] for r in mine if "narrow" in r]
            cells.append(f"{median_cell(r['chamfer'] for r in mine)}, {max(r['components'] for r in mine)}"
                         + (f" ({max(elsewhere)})" if elsewhere else ""))
        truth = next(r["truth"] for r in runs if r["input"] == name)
        on_grid = sorted({r["truth_on_grid"] for r in runs if r["input"] == name and "truth_on_grid" in r})
        lo, hi = (on_grid[0], on_grid[-1]) if on_grid else (None, None)
        grid = "" if lo is None else f"; {lo} on the grid" if lo == hi else f"; {lo}-{hi} on the grid"
        shares = [r["narrow_share"] for r in runs if r["input"] == name and "narrow_share" in r]
        narrow = f"; {100 * statistics.median(shares):.2g} % narrow" if shares else ""
        print(f"| {name} ({truth}{grid}{narrow}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
