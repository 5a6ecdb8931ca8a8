"""Reconstruction quality of sp_sdf.py's defaults (not a test: pytest does not collect it).

    python tests/quality.py                           # shipped shapes and ../shared/data
    python tests/quality.py --data ~/meshes           # the report's meshes from a folder
    python tests/quality.py --only torus armadillo    # some of the inputs
    python tests/quality.py --settings "--loss hotspot" # some of the rows

Fits each input with the default settings (--loss siren-heat, SP exp), with `--noise none`,
with the report's loss (6) `--loss siren` (SP exp) and with `--loss hotspot` (whose default is
no SP; it does not use the normals), seed 0 as `python sp_sdf.py INPUT ...` would, and prints
one Markdown table:
Chamfer, Hausdorff and IoU against the ground truth, the number of pieces (and the ground
truth's), and the training time; then a short one of Chamfer (pieces), a row per input.
The shipped shapes come with their ground truth (shapes/NAME_gt.ply); a mesh input is its
own. The report's meshes are not shipped: inputs missing from the data folder are skipped
with a message (README.md says where to download them).
"""
import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sp_sdf  # noqa: E402

SHIPPED = ["torus", "creature", "cage", "knot", "comb", "bracket"]
REPORT = {"armadillo": "armadillo.obj", "cow": "cow.obj", "robot dog": "robotdog.obj",
          "bunny": "stanford-bunny.obj"}
VARIANTS = {"default": {}, "--noise none": dict(noise="none"), "--loss siren": dict(loss="siren"),
            "--loss hotspot": dict(loss="hotspot")}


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


def fit(path, gt, changes, out):
    """sp_sdf's whole run on one input (train, mesh, measure) into the folder `out`."""
    s = sp_sdf.Settings(**changes)
    cloud = sp_sdf.load_input(str(path), s)
    cloud.gt_mesh = sp_sdf.read_mesh(Path(gt))
    result = sp_sdf.run(cloud, s, out, path)
    truth = cloud.gt_mesh.copy()
    truth.merge_vertices()  # OBJ files may repeat a vertex per face; components() needs them shared
    return result["metrics"], sp_sdf.components(truth)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data"),
                   help="folder with the report's meshes (default: ../shared/data)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="only these inputs")
    p.add_argument("--settings", nargs="+", choices=list(VARIANTS), metavar="LABEL",
                   help="only these rows of settings: " + ", ".join(f"'{v}'" for v in VARIANTS))
    return p.parse_args(argv)


def main():
    args = parse_args(sys.argv[1:])
    todo = [i for i in inputs(args.data) if not args.only or i[0] in args.only]
    labels = [label for label in VARIANTS if not args.settings or label in args.settings]
    rows = ["| input | settings | Chamfer | Hausdorff | IoU | pieces (truth) | train s |",
            "|---|---|---:|---:|---:|---:|---:|"]
    short = ["| input (pieces) | " + " | ".join(labels) + " |", "|---|" + "---:|" * len(labels)]
    with tempfile.TemporaryDirectory() as tmp:
        for name, path, gt in todo:
            cells = []
            for label in labels:
                print(f"--- {name}, {label}", flush=True)
                m, truth = fit(path, gt, VARIANTS[label], Path(tmp) / f"{name}-{len(rows)}")
                rows.append(f"| {name} | {label} | {m['chamfer']:.4g} | {m['hausdorff']:.4g} | "
                            f"{m['iou']:.4f} | {m['components']} ({truth}) | {m['train_seconds']:.0f} |")
                cells.append(f"{m['chamfer']:.2g} ({m['components']})")
            short.append(f"| {name} ({truth}) | " + " | ".join(cells) + " |")
    print("\n".join(rows))
    print("\nChamfer (pieces):\n")
    print("\n".join(short))


if __name__ == "__main__":
    main()
