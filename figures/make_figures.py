"""
figures/make_figures.py: rerun every experiment of tutorial.md and redraw its figures.

    python figures/make_figures.py            # everything: about 90 minutes on a 2-core CPU
    python figures/make_figures.py --only sine

Each experiment is a list of sp_sdf.py command lines, the very ones tutorial.md shows.
Every command writes its own folder under out/tutorial/; a folder whose settings.json
matches what its command asks for today is reused (delete out/tutorial/ to rerun all).
Then, per experiment, one figure in figures/ (each run's mesh and its total loss: sp_sdf's
plot_compare) and one Markdown table, written into tutorial.md between the markers
<!-- table NAME --> and <!-- end -->. playground2d.py's tour is run the same way, its
pictures copied into figures/ and its metrics split into the tutorial's 2D tables.
"""
import csv
import dataclasses
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sp_sdf  # noqa: E402

# the report's experiments use SIREN's losses (6), --loss siren; the default is siren-heat
C = "python sp_sdf.py shapes/creature.xyz --loss siren"
D = "python sp_sdf.py shapes/cage.xyz"  # the default loss
G = f"{D} --loss siren"
H = f"{D} --loss hotspot"
K = "python sp_sdf.py shapes/knot.xyz --loss siren"
M = "python sp_sdf.py shapes/creature_gt.ply --loss siren"  # a mesh: 250,000 points sampled from it
O = "--out out/tutorial/"

T = "python sp_sdf.py shapes/torus.xyz --loss siren"
REPORT_SP = "--alpha 0.02 --sp-frac 0.3333"  # the report's exp schedule

EXPERIMENTS = {  # name: {panel label: command}
    "defaults": {
        "report's SP, sphere 0.5": f"{T} {REPORT_SP} --init-radius 0.5 {O}torus-report",
        "report's SP, sphere 0.1": f"{T} {REPORT_SP} {O}torus-report-r01",
        "alpha 0.2 over half, sphere 0.5": f"{T} --init-radius 0.5 {O}torus-default-r05",
        "alpha 0.2 over half, sphere 0.1 (our SP)": f"{T} {O}torus-default",
    },
    "heat": {
        "SIREN + SP": f"{G} {O}cage-exp",
        "default (heat for off-surface) + SP": f"{D} {O}cage-default",
        "default, no SP": f"{D} --noise none {O}cage-default-none",
        "default, the report's SP": f"{D} {REPORT_SP} {O}cage-default-report",
    },
    "table1": {
        "baseline": f"{C} --noise none {O}creature-none",
        "SP (exp)": f"{C} {O}creature-exp",
        "normal x100": f"{C} --noise none --w-normal 1e4 {O}creature-normal1e4",
        "SP, sphere r 0.3": f"{C} --init-radius 0.3 {O}creature-exp-r03",
    },
    "activation": {
        "Softplus": f"{C} --noise none {O}creature-none",
        "Softplus + SP": f"{C} {O}creature-exp",
        "ReLU": f"{C} --noise none --activation relu {O}creature-relu-none",
        "ReLU + SP": f"{C} --activation relu {O}creature-relu-exp",
        "Softplus + SP, seed 1": f"{C} --seed 1 {O}creature-exp-seed1",
        "ReLU + SP, seed 1": f"{C} --activation relu --seed 1 {O}creature-relu-exp-seed1",
    },
    "genus": {
        "SIREN": f"{G} --noise none {O}cage-none",
        "SIREN + SP": f"{G} {O}cage-exp",
        "HotSpot": f"{H} {O}cage-hotspot",
        "HotSpot, heat / 16": f"{H} --w-heat 2.5 {O}cage-hotspot-heat2.5",
        "HotSpot + SP (exp)": f"{H} --noise exp {O}cage-hotspot-exp",
        "HotSpot + SP (sine)": f"{H} --noise sine {O}cage-hotspot-sine",
    },
    "no-eikonal": {
        "HotSpot": f"{H} {O}cage-hotspot",
        "no eikonal": f"{H} --w-eikonal 0 {O}cage-noeik",
        "heat x10": f"{H} --w-eikonal 0 --w-heat 400 {O}cage-heat400",
        "normal for eikonal": f"{H} --w-eikonal 0 --w-normal 1 {O}cage-normal-not-eik",
        "normal x100 for eikonal": f"{H} --w-eikonal 0 --w-normal 100 "
                                   f"{O}cage-normal100-not-eik",
    },
    "schedules": {
        "baseline": f"{C} --noise none {O}creature-none",
        "exp, 1/3": f"{C} {O}creature-exp",
        "constant, 1/3": f"{C} --noise constant {O}creature-constant",
        "long decay, 0.8": f"{C} --sp-frac 0.8 {O}creature-exp-long",
        "short decay, 0.2": f"{C} --sp-frac 0.2 {O}creature-exp-short",
    },
    "alpha": {
        "baseline": f"{K} --noise none {O}knot-none",
        "alpha 0.02": f"{K} {O}knot-exp",
        "alpha 0.04": f"{K} --alpha 0.04 {O}knot-alpha04",
    },
    "sine": {
        "baseline": f"{C} --noise none {O}creature-none",
        "SP (exp)": f"{C} {O}creature-exp",
        "SP (sine)": f"{C} --noise sine {O}creature-sine",
    },
    "noisy": {
        "baseline": f"{C} --noise none --input-noise 0.01 {O}creature-noisy-none",
        "SP (exp)": f"{C} --input-noise 0.01 {O}creature-noisy-exp",
        "SP, finest 256": f"{C} --input-noise 0.01 --finest-res 256 {O}creature-noisy-exp-256",
        "knot, SP": f"{K} --input-noise 0.01 {O}knot-noisy-exp",
        "baseline, 250k points": f"{M} --noise none --input-noise 0.01 {O}creature-mesh-noisy-none",
        "SP, 250k points": f"{M} --input-noise 0.01 {O}creature-mesh-noisy-exp",
    },
}
PLAYGROUND = "python playground2d.py --out out/tutorial/playground2d"
FINAL_STEPS = 50  # the tables' losses: the mean of the last 50 steps (one step's is noisy)


def out_dir(command):
    argv = shlex.split(command)
    return ROOT / argv[argv.index("--out") + 1]


def is_current(command):
    """Did this command already run with the settings it asks for today?"""
    folder, argv = out_dir(command), shlex.split(command)[2:]
    variants, inp, _, _ = sp_sdf.parse_args(argv)
    wanted = dict(input=inp, **dataclasses.asdict(variants["run"]))
    done = folder / "settings.json", folder / "metrics.json", folder / "mesh.ply"
    return all(p.is_file() for p in done) and json.loads(done[0].read_text()) == wanted


def execute(command):
    print(f"$ {command}", flush=True)
    subprocess.run([sys.executable, *shlex.split(command)[1:]], cwd=ROOT, check=True)


def final_losses(rows):
    last = rows[-FINAL_STEPS:]
    return {k: float(np.mean([float(r[k]) for r in last])) for k in ("total", "surface", "normal")
            if k in last[0]}


def table(runs):
    """Metrics, the final losses and, for SP, the sum of alpha over the steps: how much
    noise the run saw in all (alpha 0.02 for 100 steps: 2)."""
    lines = ["| run | Chamfer | Hausdorff | IoU | components | sum of alpha | loss (6)/(10) | surface "
             "| normal | train s |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for label, (metrics, rows) in runs.items():
        loss = final_losses(rows)
        cells = [f"{metrics['chamfer']:.4g}", f"{metrics['hausdorff']:.3g}", f"{metrics['iou']:.3f}",
                 str(metrics["components"]), f"{sum(float(r['alpha']) for r in rows):.3g}"]
        cells += [f"{loss[k]:.3g}" if k in loss else "-" for k in ("total", "surface", "normal")]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {metrics['train_seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def shrink(path, to=None):
    """Store a figure (at `to`, or in its place) with a palette of 256 colours (the
    tutorial keeps each PNG under 300 KB)."""
    sp_sdf.save_with_palette(path, to or path)


def draw(name, commands):
    """The experiment's figure, and its table."""
    meshes, logs, runs = {}, {}, {}
    for label, command in commands.items():
        folder = out_dir(command)
        with open(folder / "losses.csv") as f:
            logs[label] = list(csv.DictReader(f))
        meshes[label] = trimesh.load(folder / "mesh.ply", process=False)
        runs[label] = json.loads((folder / "metrics.json").read_text()), logs[label]
    sp_sdf.plot_compare(meshes, logs, ROOT / "figures" / f"{name}.png")
    shrink(ROOT / "figures" / f"{name}.png")
    return table(runs)


def playground_tables():
    """playground2d's metrics.md, one table for each of its parts losses and sp, without the
    columns that part leaves empty (the nonunique rows are told in words)."""
    def cells(line):
        return [c.strip() for c in line.strip().strip("|").split("|")]
    header, _, *rows = [cells(line) for line in (out_dir(PLAYGROUND) / "metrics.md").read_text().splitlines()]
    tables = {}
    for part in ("losses", "sp"):
        mine = [r for r in rows if r[0] == part]
        keep = [i for i in range(1, len(header)) if any(r[i] for r in mine)]
        lines = [header, ["---"] * len(header)] + mine
        tables[f"playground-{part}"] = "".join("| " + " | ".join(r[i] for i in keep) + " |\n" for r in lines)
    return tables


def fill_tables(tables, path=ROOT / "tutorial.md"):
    """Put each table into tutorial.md between its markers `<!-- table NAME -->` and
    `<!-- end -->`, so the tutorial's numbers are always those of the last runs."""
    text = path.read_text()
    for name, markdown in tables.items():
        pattern = re.compile(rf"(<!-- table {re.escape(name)} -->\n).*?(<!-- end -->)", re.S)
        text, n = pattern.subn(lambda m: m[1] + markdown + m[2], text)
        if n != 1:
            raise sp_sdf.UserError(f"{path.name} has {n} markers for the table {name}, not one")
    sp_sdf.write_atomic(path, lambda tmp: Path(tmp).write_text(text))


def parse_args(argv):
    p = sp_sdf.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    p.add_argument("--only", choices=[*EXPERIMENTS, "playground"], action="append",
                   help="only this experiment (may be repeated)")
    return p.parse_args(argv)


def main():
    try:
        make(parse_args(sys.argv[1:]))
    except sp_sdf.UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except subprocess.CalledProcessError as e:  # the command has said why
        print(f"error: {shlex.join(e.cmd[1:])} failed (exit status {e.returncode})", file=sys.stderr)
        sys.exit(2)


def make(args):
    names = args.only or [*EXPERIMENTS, "playground"]
    tables = {}
    if "playground" in names:
        execute(PLAYGROUND)
        for png in sorted(out_dir(PLAYGROUND).glob("*.png")):
            shrink(png, ROOT / "figures" / f"playground-{png.name}")
        tables.update(playground_tables())
    experiments = {n: EXPERIMENTS[n] for n in names if n in EXPERIMENTS}
    for command in dict.fromkeys(c for cs in experiments.values() for c in cs.values()):
        if not is_current(command):
            execute(command)
    tables.update({name: draw(name, commands) for name, commands in experiments.items()})
    fill_tables(tables)
    print("\n".join(f"{name}\n{markdown}" for name, markdown in tables.items()))
    print("wrote figures/ and the tables of tutorial.md")


if __name__ == "__main__":
    main()
