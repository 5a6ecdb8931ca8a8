"""Screened Poisson against our fits, input by input and condition by condition (not a test).

    python tests/versus_poisson.py --jobs 2 --log poisson.jsonl     # ../shared/data, seeds 0, 1, 2
    python tests/versus_poisson.py --only cow --conditions clean "1 % noise"

For each mesh and each way of sampling it (CONDITIONS: clean oriented points, Gaussian noise of
0.5 % and 1 % of the diagonal, 20k and 5k points instead of 250k, and the points without their
normals), fits the same points with screened Poisson (pymeshlab at its default depth, 8; without
normals, on the normals MeshLab estimates and orients) and with each row of --settings (default:
ours at the defaults; without normals, whose normal loss needs them, --loss hotspot), at each seed,
as tests/quality.py does. Prints one row per input and condition: Chamfer and Hausdorff, each the
median (min-max) over the seeds, the most pieces of any seed, and Poisson's Chamfer over ours.
"""
import argparse
import statistics
import sys

import quality

CONDITIONS = {  # name: (sp_sdf.py options, whether the points keep their normals)
    "clean": ("", True),
    "0.5 % noise": ("--input-noise 0.005", True),
    "1 % noise": ("--input-noise 0.01", True),
    "20k points": ("--mesh-points 20000", True),
    "5k points": ("--mesh-points 5000", True),
    "no normals": ("", False),
}
POISSON = "--compare poisson"


def options_of(row, condition):
    """The sp_sdf.py options of a row under a condition: without normals ours use --loss hotspot."""
    extra, normals = CONDITIONS[condition]
    if row != POISSON and not normals and "--loss" not in row:
        row = f"{row} --loss hotspot"
    return f"{row} {extra}".strip()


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


def cell(runs, metric):
    values = sorted(r[metric] for r in runs)
    return f"{quality.number(statistics.median(values))} ({quality.number(values[0])}-{quality.number(values[-1])})"


def main():
    args = parse_args(sys.argv[1:])
    meshes = [(name, path, gt) for name, path, gt in quality.inputs(args.data)
              if name in quality.REPORT and name not in quality.EXTRA and (not args.only or name in args.only)]
    rows = [POISSON, *args.settings]
    wanted = {}
    for name, path, gt in meshes:
        for condition in args.conditions:
            normals = CONDITIONS[condition][1]
            for row in rows:
                for seed in args.seeds:
                    options = options_of(row, condition)
                    wanted[name, options, seed, normals] = (name, path, gt, options, seed, normals)
    known = quality.fit_all(wanted, args.jobs, args.log,
                            key=lambda r: (r["input"], r["settings"], r["seed"], r.get("normals", True)))
    print("\n| input (pieces) | condition | method | Chamfer | Hausdorff | pieces | Poisson / ours |")
    print("|---|---|---|---:|---:|---:|---:|")
    for name, _, _ in meshes:
        for condition in args.conditions:
            normals = CONDITIONS[condition][1]
            mine = {row: [known[name, options_of(row, condition), seed, normals] for seed in args.seeds]
                    for row in rows}
            poisson = statistics.median(r["chamfer"] for r in mine[POISSON])
            for row, runs in mine.items():
                method = "screened Poisson" if row == POISSON else quality.label(row if normals else
                                                                                   options_of(row, condition))
                ratio = "" if row == POISSON else f"{poisson / statistics.median(r['chamfer'] for r in runs):.2f}"
                print(f"| {name} ({runs[0]['truth']}) | {condition} | {method} | {cell(runs, 'chamfer')} | "
                      f"{cell(runs, 'hausdorff')} | {max(r['components'] for r in runs)} | {ratio} |")


if __name__ == "__main__":
    main()
