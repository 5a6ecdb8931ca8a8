"""Screened Poisson against our fits, input by input and condition by condition (not a test).

    python tests/versus_poisson.py --jobs 2 --log poisson.jsonl     # ../shared/data, seeds 0, 1, 2
    python tests/versus_poisson.py --only cow --conditions clean "1 % noise"

The inputs are the shipped shapes' ground-truth meshes (shapes/NAME_gt.ply), sampled as the
report's meshes are so that every condition applies to them, and the report's meshes found in
--data. For each mesh and each way of sampling it (CONDITIONS: clean oriented points, Gaussian
noise of 0.5 % and 1 % of the diagonal, 20k and 5k points instead of 250k, and the points without their
normals), fits the same points with screened Poisson (pymeshlab at its default depth, 8; without
normals, on the normals MeshLab estimates and orients) and with each row of --settings (default:
ours at the defaults; without normals, whose normal loss needs them, --loss hotspot), at each seed,
as tests/quality.py does; a row that runs as an earlier one under a condition (the same sp_sdf
settings) is fitted once. Prints one row per input, condition and method: Chamfer and Hausdorff,
each the median (min-max) over the seeds, the most pieces of any seed, and Poisson's Chamfer over
ours; then one row per condition and setting: that ratio's median (min-max) over the inputs, and
on how many inputs ours, neither or Poisson is closer beyond the seeds' range.
"""
import argparse
import shlex
import statistics
import sys

import quality
from quality import sp_sdf

CONDITIONS = {  # name: (sp_sdf.py options, whether the points keep their normals)
    "clean": ("", True),
    "0.5 % noise": ("--input-noise 0.005", True),
    "1 % noise": ("--input-noise 0.01", True),
    "20k points": ("--mesh-points 20000", True),
    "5k points": ("--mesh-points 5000", True),
    "no normals": ("", False),
}
POISSON = "--compare poisson"


def method_options(row, condition):
    """A row's own options under a condition: without normals ours use --loss hotspot."""
    if row != POISSON and not CONDITIONS[condition][1] and "--loss" not in row:
        return f"{row} --loss hotspot".strip()
    return row


def options_of(row, condition):
    """The sp_sdf.py options of a row under a condition: its own and the condition's."""
    return f"{method_options(row, condition)} {CONDITIONS[condition][0]}".strip()


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=quality.parse_args([]).data, help="folder with the report's meshes")
    p.add_argument("--only", nargs="+", metavar="NAME", help="only these meshes (armadillo, cow, ...)")
    p.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS))
    p.add_argument("--settings", nargs="+", metavar="OPTIONS", default=[""],
                   help="our rows, each a string of sp_sdf.py options ('': the defaults)")
    p.add_argument("--seeds", type=lambda text: [int(v) for v in text.split(",")], default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=1, help="fits at a time, one thread each if more than 1")
    p.add_argument("--log", help="append each run's numbers here as JSON lines; skip runs already there")
    return p.parse_args(argv)


def same_run(row, condition, rows):
    """The first of rows that runs as `row` does under the condition (the same sp_sdf settings: with
    normals, --w-surface 3000 is the default loss's own weight), so that each run is fitted once."""
    settings = lambda r: sp_sdf.parse_args(["input.obj", *shlex.split(options_of(r, condition))])[0]
    return next(r for r in rows if settings(r) == settings(row))


def method(row, condition, same):
    """A row's name in the tables: its options less the condition's, and the row it runs as, if another."""
    if row == POISSON:
        return "screened Poisson"
    mine, runs_as = (quality.label(method_options(r, condition)) for r in (row, same[row, condition]))
    return mine if mine == runs_as else f"{mine} (= {runs_as})"


def verdict(ours, poisson):
    """Whose Chamfer is lower beyond the seeds' range (the ranges do not overlap), else "within"."""
    ours, poisson = [[r["chamfer"] for r in runs] for runs in (ours, poisson)]
    return "ours" if max(ours) < min(poisson) else "Poisson" if min(ours) > max(poisson) else "within"


def main():
    args = parse_args(sys.argv[1:])
    meshes = [(name, gt if name in quality.SHIPPED else path, gt) for name, path, gt in quality.inputs(args.data)
              if name not in quality.EXTRA and (not args.only or name in args.only)]
    rows = [POISSON, *args.settings]
    same = {(row, c): same_run(row, c, rows) for row in rows for c in args.conditions}
    key = lambda name, row, c, seed: (name, options_of(same[row, c], c), seed, CONDITIONS[c][1])
    wanted = {key(name, row, c, seed): (name, path, gt, options_of(same[row, c], c), seed, CONDITIONS[c][1], False)
              for name, path, gt in meshes for c in args.conditions for row in rows for seed in args.seeds}
    known = quality.fit_all(wanted, args.jobs, args.log,
                            key=lambda r: (r["input"], r["settings"], r["seed"], r.get("normals", True)))
    runs = {(name, row, c): [known[key(name, row, c, seed)] for seed in args.seeds]
            for name, _, _ in meshes for c in args.conditions for row in rows}
    median = lambda runs: statistics.median(r["chamfer"] for r in runs)
    print("\n| input (pieces) | condition | method | Chamfer | Hausdorff | pieces | Poisson / ours |")
    print("|---|---|---|---:|---:|---:|---:|")
    for name, _, _ in meshes:
        for c in args.conditions:
            for row in rows:
                mine, poisson = runs[name, row, c], runs[name, POISSON, c]
                ratio = "" if row == POISSON else f"{median(poisson) / median(mine):.2f}"
                chamfer, hausdorff = (quality.median_cell(r[m] for r in mine) for m in ("chamfer", "hausdorff"))
                print(f"| {name} ({mine[0]['truth']}) | {c} | {method(row, c, same)} | {chamfer} | {hausdorff} | "
                      f"{max(r['components'] for r in mine)} | {ratio} |")
    print("\nPoisson's median Chamfer over ours: the median (min-max) over the inputs, and on how many inputs")
    print("each is closer beyond the seeds' range:\n")
    print("| condition | ours | Poisson / ours | ours closer | within | Poisson closer |")
    print("|---|---|---:|---:|---:|---:|")
    for c in args.conditions:
        for row in args.settings:
            ratios = sorted(median(runs[name, POISSON, c]) / median(runs[name, row, c]) for name, _, _ in meshes)
            verdicts = [verdict(runs[name, row, c], runs[name, POISSON, c]) for name, _, _ in meshes]
            print(f"| {c} | {method(row, c, same)} | "
                  f"{statistics.median(ratios):.2f} ({ratios[0]:.2f}-{ratios[-1]:.2f}) | "
                  + " | ".join(str(verdicts.count(v)) for v in ("ours", "within", "Poisson")) + " |")


if __name__ == "__main__":
    main()
