"""
figures/make_figures.py: rerun every experiment of tutorial.md and redraw its figures and tables.

    python figures/make_figures.py --data ../shared/data   # everything: hours on 2 cores (section 8)
    python figures/make_figures.py --only sine             # one experiment
    python figures/make_figures.py --quick --out /tmp/q    # all of it in miniature: a minute

Each experiment is a list of sp_sdf.py command lines, the very ones tutorial.md shows, and
a list of the report's findings, each checked against our runs by a stated rule. `$DATA` in a
command is the folder of the report's meshes (--data); an experiment whose mesh is not there
is skipped with a message, and its tables stay as they were. Every command writes its own
folder under out/tutorial/ (with --seeds, a seedS/ in it for each seed); a run whose
settings.json (every seed's) matches what its command asks for today, and whose input still
has the digest it was run on (input.sha256), is reused (delete out/tutorial/ to rerun all). The runs
go --jobs at a time (2), each in a process of its own; a run's numbers do not depend on what
runs beside it. Then, per experiment, one figure (each run's mesh and its total loss:
sp_sdf's plot_compare) and two Markdown tables, its runs and the report's findings beside
ours, written into tutorial.md between the markers <!-- table NAME --> and <!-- end --> from
figures/results.json, which holds every number. Every figure goes to figures/, those of our fits
on the report's meshes too (the meshes, and points or meshes made from them, stay out of the
repository: they are not ours to distribute).
playground2d.py's tour runs beside the runs, its pictures copied into figures/ and its
metrics split into the tutorial's 2D tables.

--quick runs every command with 2 steps of 256 points that barely move the field (a sphere
of radius 0.5), meshed on a 24^3 grid, into --out (its figures/, tutorial.md and
out/tutorial/): it checks that everything runs, not what comes out.
"""
import contextlib
import csv
import dataclasses
import hashlib
import json
import multiprocessing
import os
import re
import shlex
import shutil
import statistics
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np
import trimesh
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sp_sdf  # noqa: E402
import playground2d  # noqa: E402

# The report's experiments use SIREN's losses (6), --loss siren, and its SP: exp from alpha
# 0.02 over the first third; our default SP (0.2 over half) is shown beside it where it differs.
# Section 8 holds the learning rates constant, as the official code does (CONST), and runs its fits
# at three seeds (SEEDS), so that a finding is decided only where the seeds' ranges part.
SIREN = "--loss siren"
RSP = "--alpha 0.02 --sp-frac 0.3333"
CONST = "--lr-decay 0"
SEEDS = "--seeds 0,1,2"
OUT = "--out out/tutorial/"
ARM = f"python sp_sdf.py $DATA/armadillo.obj {SIREN} {CONST} {SEEDS}"
COW = f"python sp_sdf.py $DATA/cow.obj {SIREN} {CONST} {SEEDS}"
DOG = f"python sp_sdf.py $DATA/robotdog.obj {SIREN} {CONST} {SEEDS}"
BUNNY = f"python sp_sdf.py $DATA/stanford-bunny.obj {SIREN} {CONST} {SEEDS} --input-noise 0.01"
DRAGON = f"python sp_sdf.py $DATA/dragon.obj {SIREN} {CONST} {SEEDS}"
LUCY = f"python sp_sdf.py $DATA/lucy.obj {SIREN} {CONST} {SEEDS}"
STRETCHED_MESH = "out/tutorial/creature-stretched.ply"  # the catstretch's stand-in:
STRETCH = 2.0  # the creature's mesh, twice as long
STRETCHED = f"python sp_sdf.py {STRETCHED_MESH} {SIREN} {CONST} {SEEDS}"
CAGE = "python sp_sdf.py shapes/cage.xyz"  # the default loss
HOT = f"{CAGE} --loss hotspot {CONST} {SEEDS}"
CAGE8 = f"{CAGE} {SIREN} {CONST} {SEEDS}"  # the report's loss on the cage
TORUS = f"python sp_sdf.py shapes/torus.xyz {SIREN}"

EXPERIMENTS = {  # name: {"title": ..., "runs": {panel label: command}, "report": [finding, ...]}
    # A finding: (the report's words, its numbers, metric, run a, "<" or ">" or "~", run b), judged by verdict()
    "defaults": dict(title="6 the torus: our SP", runs={
        "the report's SP": f"{TORUS} {RSP} {OUT}torus-report-r01",
        "our SP": f"{TORUS} {OUT}torus-default",
    }, report=[]),
    "heat": dict(title="6 the cage: the default loss", runs={
        "SIREN + our SP": f"{CAGE} {SIREN} {OUT}cage-siren",
        "default (heat for off-surface) + our SP": f"{CAGE} {OUT}cage-default",
        "default, no SP": f"{CAGE} --noise none {OUT}cage-default-none",
        "default, the report's SP": f"{CAGE} {RSP} {OUT}cage-default-report",
        "default, eikonal held at 5": f"{CAGE} --eikonal-ramp 1 {OUT}cage-default-eik5",
    }, report=[]),
    "table1": dict(title="8.1 armadillo: Table 1, Figs. 2-3", runs={
        "baseline": f"{ARM} --noise none {OUT}armadillo-none",
        "SP": f"{ARM} {RSP} {OUT}armadillo-sp",
        "our SP": f"{ARM} {OUT}armadillo-our-sp",
        "normal x100": f"{ARM} --noise none --w-normal 1e4 {OUT}armadillo-normal1e4",
        "surface x10": f"{ARM} --noise none --w-surface 3e4 {OUT}armadillo-surface3e4",
        "eikonal x10": f"{ARM} --noise none --w-eikonal 50 {OUT}armadillo-eikonal50",
        "off-surface x10": f"{ARM} --noise none --w-offsurface 1e3 {OUT}armadillo-offsurface1e3",
        "baseline, (3) as written": f"{ARM} --noise none --normal-form dot --resolution 64 "
                                    f"{OUT}armadillo-none-dot",
    }, report=[
        ("SP lowers Chamfer", "0.000501 / 0.003977", "chamfer", "SP", "<", "baseline"),
        ("SP lowers Hausdorff", "0.0382 / 0.292", "hausdorff", "SP", "<", "baseline"),
        ("SP raises IoU", "0.283 / 0.0667", "iou", "SP", ">", "baseline"),
        ("normal x100 does about as well as SP (Chamfer)", "0.000485 / 0.000501", "chamfer",
         "normal x100", "~", "SP"),
        ("the other weights x10 do much worse than normal x100", "(pictures)", "chamfer",
         "surface x10", ">", "normal x100"),
        ("...", "(pictures)", "chamfer", "eikonal x10", ">", "normal x100"),
        ("...", "(pictures)", "chamfer", "off-surface x10", ">", "normal x100"),
        ("Fig. 3: the baseline's loss falls faster at first", "(curves)", "early", "baseline", "<", "SP"),
        ("Fig. 3: SP's loss ends below the baseline's", "(curves)", "total", "SP", "<", "baseline"),
    ]),
    "tail": dict(title="8.2 the dragon and lucy: Figs. 4-5", runs={
        "dragon, baseline": f"{DRAGON} --noise none {OUT}dragon-none",
        "dragon, SP": f"{DRAGON} {RSP} {OUT}dragon-sp",
        "lucy, baseline": f"{LUCY} --noise none {OUT}lucy-none",
        "lucy, SP": f"{LUCY} {RSP} {OUT}lucy-sp",
    }, report=[
        ("Fig. 4: SP removes the dragon's artifacts (Chamfer)", "(pictures)", "chamfer", "dragon, SP", "<",
         "dragon, baseline"),
        ("... and its false pieces", "(pictures)", "components", "dragon, SP", "<", "dragon, baseline"),
        ("Fig. 5: SP removes lucy's artifact (Chamfer)", "(pictures)", "chamfer", "lucy, SP", "<", "lucy, baseline"),
        ("... and her false pieces", "(pictures)", "components", "lucy, SP", "<", "lucy, baseline"),
    ]),
    "noisy": dict(title="8.3 the noisy bunny: Fig. 6", runs={
        "baseline": f"{BUNNY} --noise none {OUT}bunny-noisy-none",
        "SP": f"{BUNNY} {RSP} {OUT}bunny-noisy-sp",
    }, report=[
        ("Fig. 6: SP removes the baseline's artifact (Hausdorff)", "(pictures)", "hausdorff", "SP", "<",
         "baseline"),
        ("... and its Chamfer", "(pictures)", "chamfer", "SP", "<", "baseline"),
    ]),
    "activation": dict(title="8.4 the robot dog: Fig. 7", runs={
        "Softplus": f"{DOG} --noise none {OUT}robotdog-none",
        "Softplus + SP": f"{DOG} {RSP} {OUT}robotdog-sp",
        "ReLU": f"{DOG} --noise none --activation relu {OUT}robotdog-relu-none",
        "ReLU + SP": f"{DOG} {RSP} --activation relu {OUT}robotdog-relu-sp",
    }, report=[
        ("Fig. 7: ReLU does worse than Softplus (Chamfer)", "(pictures)", "chamfer", "ReLU", ">",
         "Softplus"),
        ("... also with SP", "(pictures)", "chamfer", "ReLU + SP", ">", "Softplus + SP"),
    ]),
    "genus": dict(title="8.5 the cage for the vbunny: Table 2, Fig. 8", runs={
        "SIREN": f"{CAGE8} --noise none {OUT}cage-none",
        "SIREN + SP": f"{CAGE8} {RSP} {OUT}cage-sp",
        "SIREN + our SP": f"{CAGE8} {OUT}cage-exp",
        "HotSpot": f"{HOT} {OUT}cage-hotspot",
        "HotSpot, 1000 steps": f"{HOT} --iters 1000 {OUT}cage-hotspot-1000",
        "HotSpot, 10k steps": f"{HOT} --iters 10000 {OUT}cage-hotspot-10k",
        "HotSpot + our SP": f"{HOT} --noise exp {OUT}cage-hotspot-exp",
    }, report=[
        ("SP raises IoU", "0.248 / 0.144", "iou", "SIREN + SP", ">", "SIREN"),
        ("... and Chamfer", "0.000572 / 0.000422", "chamfer", "SIREN + SP", ">", "SIREN"),
        ("... and lowers Hausdorff a little", "0.0797 / 0.0840", "hausdorff", "SIREN + SP", "<", "SIREN"),
        ("HotSpot at 1k steps: IoU above SP's", "0.280 / 0.248", "iou", "HotSpot, 1000 steps", ">",
         "SIREN + SP"),
        ("HotSpot at 10k steps: Chamfer below SP's", "0.000102 / 0.000572", "chamfer",
         "HotSpot, 10k steps", "<", "SIREN + SP"),
        ("more steps help HotSpot (Chamfer; 10k against 1k)", "0.000102 / 0.000854", "chamfer",
         "HotSpot, 10k steps", "<", "HotSpot, 1000 steps"),
    ]),
    "no-eikonal": dict(title="8.6 the cage: Fig. 9", runs={
        "HotSpot": f"{HOT} {OUT}cage-hotspot",
        "no eikonal": f"{HOT} --w-eikonal 0 {OUT}cage-noeik",
        "heat x10": f"{HOT} --w-eikonal 0 --w-heat 400 {OUT}cage-heat400",
        "normal for eikonal": f"{HOT} --w-eikonal 0 --w-normal 100 {OUT}cage-normal100-not-eik",
    }, report=[
        ("Fig. 9: without the eikonal term the fit is poor", "(pictures)", "chamfer", "no eikonal", ">",
         "HotSpot"),
        ("... also with the heat weight x10", "(pictures)", "chamfer", "heat x10", ">", "HotSpot"),
        ("the normal term in its place is on par with HotSpot", "(pictures)", "chamfer",
         "normal for eikonal", "~", "HotSpot"),
    ]),
    "schedules": dict(title="8.7 the cow: Fig. 10", runs={
        "baseline": f"{COW} --noise none {OUT}cow-none",
        "exp, 1/3": f"{COW} {RSP} {OUT}cow-sp",
        "constant, 1/3": f"{COW} --noise constant {OUT}cow-constant",
        "long decay, 0.8": f"{COW} --alpha 0.02 --sp-frac 0.8 {OUT}cow-sp-long",
        "short decay, 0.2": f"{COW} --alpha 0.02 --sp-frac 0.2 {OUT}cow-sp-short",
    }, report=[
        ("Fig. 10: constant removes the baseline's artifacts (Hausdorff)", "(pictures)", "hausdorff",
         "constant, 1/3", "<", "baseline"),
        ("... long decay too", "(pictures)", "hausdorff", "long decay, 0.8", "<", "baseline"),
        ("... short decay too", "(pictures)", "hausdorff", "short decay, 0.2", "<", "baseline"),
        ("short decay is a little worse (its tail): Chamfer against constant", "(pictures)", "chamfer",
         "short decay, 0.2", ">", "constant, 1/3"),
        ("... against long decay", "(pictures)", "chamfer", "short decay, 0.2", ">", "long decay, 0.8"),
    ]),
    "alpha": dict(title="8.8 the stretched creature: Fig. 11", runs={
        "baseline": f"{STRETCHED} --noise none {OUT}stretched-none",
        "alpha 0.02": f"{STRETCHED} {RSP} {OUT}stretched-sp",
        "alpha 0.04": f"{STRETCHED} --alpha 0.04 --sp-frac 0.3333 {OUT}stretched-alpha04",
    }, report=[
        ("Fig. 11: alpha 0.04 does a little worse than 0.02 (Chamfer)", "(pictures)", "chamfer",
         "alpha 0.04", ">", "alpha 0.02"),
        ("... with more artifacts (pieces)", "(pictures)", "components", "alpha 0.04", ">", "alpha 0.02"),
    ]),
    "sine": dict(title="8.9 the stretched creature: Table 3, Fig. 12", runs={
        "baseline": f"{STRETCHED} --noise none {OUT}stretched-none",
        "SP (exp)": f"{STRETCHED} {RSP} {OUT}stretched-sp",
        "SP (sine)": f"{STRETCHED} --noise sine {OUT}stretched-sine",
        "sine, alpha 0.21": f"{STRETCHED} --noise sine --alpha 0.21 {OUT}stretched-sine-021",
        "sine over 1/3": f"{STRETCHED} --noise sine --sp-frac 0.3333 {OUT}stretched-sine-third",
        "exp, batch 40k": f"{STRETCHED} {RSP} --batch 40000 {OUT}stretched-sp-40k",  # towards the report's batch
        "sine, batch 40k": f"{STRETCHED} --noise sine --batch 40000 {OUT}stretched-sine-40k",
    }, report=[
        ("Table 3: exp's total loss is below the baseline's", "3.53 / 4.63", "total", "SP (exp)", "<",
         "baseline"),
        ("sine's total loss is below exp's", "2.61 / 3.53", "total", "SP (sine)", "<", "SP (exp)"),
        ("exp's surface loss is below the baseline's", "1.53 / 2.41", "surface", "SP (exp)", "<",
         "baseline"),
        ("sine's surface loss is below exp's", "0.83 / 1.53", "surface", "SP (sine)", "<", "SP (exp)"),
        ("exp's normal loss is above the baseline's", "0.49 / 0.33", "normal", "SP (exp)", ">", "baseline"),
        ("sine's normal loss is above exp's", "0.67 / 0.49", "normal", "SP (sine)", ">", "SP (exp)"),
        ("Fig. 12: sine removes artifacts exp leaves (Chamfer)", "(pictures)", "chamfer", "SP (sine)", "<",
         "SP (exp)"),
    ]),
}
PLAYGROUND = "python playground2d.py --out out/tutorial/playground2d"
# --quick: tiny runs whose field stays the initial sphere, made large enough for a 24^3 grid
QUICK = ["--iters", "2", "--batch", "256", "--lr", "1e-9", "--lr-table", "1e-9", "--init-radius", "0.5",
         "--resolution", "24", "--samples", "2000", "--mesh-points", "4000", "--no-pictures"]
FINAL_STEPS = 50  # the tables' losses: the mean of the last 50 steps (one step's is noisy)
RESULTS = "figures/results.json"


@dataclasses.dataclass
class Place:
    """Where a run of make_figures reads and writes: `root` holds figures/, tutorial.md and
    out/tutorial/ (the repository, or --out); `data` is $DATA."""
    root: Path
    data: Path
    quick: bool = False

    def argv(self, command):
        """The command's arguments for sp_sdf.main(), its paths made absolute."""
        argv = [a.replace("$DATA", str(self.data)) for a in shlex.split(command)[2:]]
        argv[0] = str(self.root / argv[0]) if argv[0].startswith("out/") else str(ROOT / argv[0])
        at = argv.index("--out") + 1
        argv[at] = str(self.root / argv[at])
        if self.quick and "--seeds" in argv:
            argv[argv.index("--seeds") + 1] = "1"  # a count: seed 0 alone, still in RUN/seed0/
        return argv + (QUICK if self.quick else [])

    def folder(self, command):
        argv = self.argv(command)
        return Path(argv[argv.index("--out") + 1])

    def figure(self, name):
        return self.root / "figures" / f"{name}.png"


def meshes_of(name):
    """The report's meshes ($DATA/...) that the experiment's commands read."""
    return sorted({m for c in EXPERIMENTS[name]["runs"].values() for m in re.findall(r"\$DATA/(\S+)", c)})


def stretched_creature(place):
    """The catstretch's stand-in: the creature's mesh STRETCH times longer along x."""
    path = place.root / STRETCHED_MESH
    mesh = trimesh.load(ROOT / "shapes/creature_gt.ply", process=False)
    mesh.apply_scale([STRETCH, 1.0, 1.0])
    ply = trimesh.exchange.ply.export_ply(mesh)
    if not path.is_file() or path.read_bytes() != ply:  # else its runs stay current
        path.parent.mkdir(parents=True, exist_ok=True)
        sp_sdf.write_atomic(path, lambda tmp: Path(tmp).write_bytes(ply))


def settings_of(command, place):
    """The settings the command asks for today, as its settings.json holds them."""
    variants, _, inp, _, _ = sp_sdf.parse_args(place.argv(command))
    return dict(input=inp, **dataclasses.asdict(variants["run"]))


def seed_folders(command, place):
    """{seed: the folder of its run}: the command's own folder, or with --seeds each seedS/ in it."""
    seeds = sp_sdf.parse_args(place.argv(command))[1]
    if seeds is None:
        return {settings_of(command, place)["seed"]: place.folder(command)}
    return {seed: sp_sdf.run_folder(place.folder(command), "run", seed, seeds) for seed in seeds}


INPUT_STAMP = "input.sha256"  # in a run's folder: the digest of the input it read


def digest(path):
    """The input's content as one string: a copied or re-downloaded input keeps its runs, an edited one not."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def same_settings(saved, wanted):
    """A run's settings.json against today's settings: equal, but for knobs added since at their default."""
    default = {f.name: f.default for f in dataclasses.fields(sp_sdf.Settings)}
    return set(saved) <= set(wanted) and all(saved[k] == v if k in saved else default.get(k) == v
                                              for k, v in wanted.items())


def is_current(command, place):
    """Did this command run, to the end (at every seed), with today's settings, on today's input?"""
    wanted = settings_of(command, place)
    for seed, folder in seed_folders(command, place).items():
        if not all((folder / name).is_file() for name in ("settings.json", "metrics.json", "mesh.ply")):
            return False
        if not same_settings(json.loads((folder / "settings.json").read_text()), dict(wanted, seed=seed)):
            return False
    stamp = place.folder(command) / INPUT_STAMP  # written last, after the summary of --seeds
    return stamp.is_file() and stamp.read_text() == digest(wanted["input"])


@contextlib.contextmanager
def output_to(path):
    """What this process prints, to stdout and stderr, goes into the file `path` meanwhile."""
    with open(path, "w") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        yield


def execute(command, place):
    """sp_sdf.py's command line, run in the calling process; its output goes to log.txt in its
    folder. The previous run's outputs go first, so that a run cut short leaves nothing current."""
    folder = place.folder(command)
    folder.mkdir(parents=True, exist_ok=True)
    for run in {folder, *seed_folders(command, place).values()}:
        for name in (*sp_sdf.OUTPUT_FILES, "compare.md", "compare.png", INPUT_STAMP):  # those of --seeds too
            (run / name).unlink(missing_ok=True)
    with output_to(folder / "log.txt"):
        try:
            sp_sdf.main(place.argv(command))
            status = 0
        except SystemExit as e:
            status = e.code
    if status:
        last = (folder / "log.txt").read_text().strip().splitlines()[-1:] or [""]
        raise sp_sdf.UserError(f"{command} failed: {last[0]}")
    (folder / INPUT_STAMP).write_text(digest(settings_of(command, place)["input"]))


def final_losses(rows):
    last = rows[-FINAL_STEPS:]
    return {k: float(np.mean([float(r[k]) for r in last])) for k in ("total", "surface", "normal")
            if k in last[0]}


def early_loss(rows):
    """The median total loss over the second tenth of training (Fig. 3's early part)."""
    n = len(rows)
    return float(np.median([float(r["total"]) for r in rows[n // 10:max(n // 5, n // 10 + 1)]]))


def seed_result(folder):
    """What the tables need from one seed's run: its metrics, final losses and sum of alpha."""
    with open(folder / "losses.csv") as f:
        rows = list(csv.DictReader(f))
    metrics = json.loads((folder / "metrics.json").read_text())
    del metrics["train_seconds"]  # of a run beside another: not the time it takes alone
    return dict(**metrics, **final_losses(rows), early=early_loss(rows), sum_alpha=sum(float(r["alpha"]) for r in rows))


def result(command, place):
    """A command's results: those of its one run, or with --seeds {"seeds": {seed: those of its run}}."""
    folders = seed_folders(command, place)
    settings = json.loads(next(iter(folders.values())).joinpath("settings.json").read_text())
    del settings["input"]  # a path on this machine
    found = {str(seed): seed_result(folder) for seed, folder in folders.items()}
    if list(folders.values()) == [place.folder(command)]:  # no --seeds: the one run in the command's folder
        return dict(command=command, **found.popitem()[1], settings=settings)
    return dict(command=command, seeds=found, settings=settings)


def values(run, metric):
    """The run's metric at each of its seeds (a list), or None where the run has no such number."""
    runs = list(run["seeds"].values()) if "seeds" in run else [run]
    return [r[metric] for r in runs] if metric in runs[0] else None


def median_seed(run):
    """The seed (a results.json key) of the run's median Chamfer, as sp_sdf's median_seed(); None
    for a command without --seeds."""
    if "seeds" not in run:
        return None
    return sorted(run["seeds"], key=lambda seed: run["seeds"][seed]["chamfer"])[(len(run["seeds"]) - 1) // 2]


def cell(found, spec):
    """A run's values over seeds as sp_sdf's compare.md shows them, once where every seed gives the same."""
    return sp_sdf.median_range(found if len(set(found)) > 1 else found[:1], spec)


def options(command):
    """What a run sets beyond the defaults: its command without the script, input and --out."""
    argv = shlex.split(command)[3:]
    at = argv.index("--out")
    return " ".join(argv[:at] + argv[at + 2:])


TABLED = dict(chamfer=".4g", hausdorff=".3g", iou=".3f", components="g", sum_alpha=".3g", total=".3g",
              surface=".3g", normal=".3g")  # the runs table's numbers, in its order


def runs_table(runs):
    """The runs' settings, metrics, final losses and, for SP, the sum of alpha over the steps:
    how much noise the run saw in all (alpha 0.02 for 100 steps: 2). Over seeds, median (min-max)."""
    lines = ["| run | options | Chamfer | Hausdorff | IoU | pieces | sum of alpha | total loss | surface "
             "| normal |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for label, r in runs.items():
        changed = options(r["command"])
        cells = [f"`{changed}`" if changed else "the defaults"]
        cells += ["-" if (found := values(r, k)) is None else cell(found, spec) for k, spec in TABLED.items()]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


VERDICTS = ("agrees", "disagrees", "within seed variation")


def verdict(a, op, b):
    """A finding's verdict from its two runs' values over the seeds (lists): a below b ("<") or above
    it (">") agrees, or disagrees, only where the two ranges do not overlap; about as well ("~")
    agrees where they overlap or the medians are within a factor 1.5 of each other."""
    if op == "~":
        near = 1 / 1.5 <= statistics.median(a) / statistics.median(b) <= 1.5
        return VERDICTS[0] if near or (min(a) <= max(b) and min(b) <= max(a)) else VERDICTS[1]
    low, high = (a, b) if op == "<" else (b, a)
    return VERDICTS[0] if max(low) < min(high) else VERDICTS[1] if min(low) > max(high) else VERDICTS[2]


METRIC_NAMES = dict(chamfer="Chamfer", hausdorff="Hausdorff", iou="IoU", components="pieces",
                    total="total loss", surface="surface loss", normal="normal loss",
                    early="total loss, 2nd tenth of training")


def report_table(findings, runs):
    """The report's findings beside ours: each compares one metric of two runs, a / b."""
    lines = ["| the report | what is compared (a / b) | report | ours | verdict |",
             "|---|---|---:|---:|---|"]
    for words, theirs, metric, a, op, b in findings:
        va, vb = values(runs[a], metric), values(runs[b], metric)
        ours = " / ".join(cell(v, "g" if metric == "components" else ".3g") for v in (va, vb))
        lines.append(f"| {words} | {METRIC_NAMES[metric]}: {a} / {b} | {theirs} | {ours} | {verdict(va, op, vb)} |")
    return "\n".join(lines) + "\n"


def summary_table(results):
    """How many of each experiment's checks of the report's findings get each verdict, and in all."""
    lines = ["| experiment | checks | " + " | ".join(VERDICTS) + " |", "|---|---:|---:|---:|---:|"]
    total = [0] * (1 + len(VERDICTS))
    for name, experiment in EXPERIMENTS.items():
        if name in results and experiment["report"]:
            runs = results[name]
            found = [verdict(values(runs[a], m), op, values(runs[b], m)) for _, _, m, a, op, b in experiment["report"]]
            counts = [len(found)] + [found.count(v) for v in VERDICTS]
            total = [t + c for t, c in zip(total, counts)]
            lines.append(f"| {experiment['title']} | " + " | ".join(map(str, counts)) + " |")
    lines.append("| all | " + " | ".join(map(str, total)) + " |")
    return "\n".join(lines) + "\n"


def tables(results):
    """Every experiment's Markdown, and the summary, from results.json's numbers."""
    out = {}
    for name, runs in results.items():
        if name in EXPERIMENTS:
            findings = EXPERIMENTS[name]["report"]
            out[name] = runs_table(runs) + ("\n" + report_table(findings, runs) if findings else "")
    return dict(out, summary=summary_table(results))


def draw(name, runs, place):
    """The experiment's figure: each run's mesh and its total loss per step (over seeds, the median seed's)."""
    meshes, logs = {}, {}
    for label, command in EXPERIMENTS[name]["runs"].items():
        seed = median_seed(runs[label])
        folder = seed_folders(command, place)[int(seed)] if seed is not None else place.folder(command)
        label = label if seed is None else f"{label}, seed {seed}"
        with open(folder / "losses.csv") as f:
            logs[label] = list(csv.DictReader(f))
        meshes[label] = trimesh.load(folder / "mesh.ply", process=False)
    path = place.figure(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    argv = place.argv(next(iter(EXPERIMENTS[name]["runs"].values())))
    up = sp_sdf.preview_up(sp_sdf.parse_args(argv)[0]["run"], argv[0])  # as the runs' previews

    def write(tmp):
        sp_sdf.plot_compare(meshes, logs, tmp, up)
        sp_sdf.save_with_palette(tmp, tmp)
    sp_sdf.write_atomic(path, write)


@contextlib.contextmanager
def worker_pool(jobs):
    """`jobs` processes for the runs, started fresh (spawn). Several share the CPU's cores, so
    their OpenMP threads wait for work asleep, not spinning on the cores another run needs."""
    ours = jobs > 1 and "OMP_WAIT_POLICY" not in os.environ
    if ours:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"  # read by each new process
    pool = ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"))
    try:
        yield pool
    finally:
        pool.shutdown(cancel_futures=True)  # what has not begun, goes
        if ours:
            del os.environ["OMP_WAIT_POLICY"]


def playground_tables(folder):
    """playground2d's metrics.md, one table for each of its parts losses and sp, without the
    columns that part leaves empty (the nonunique rows are told in words)."""
    def cells(line):
        return [c.strip() for c in line.strip().strip("|").split("|")]
    header, _, *rows = [cells(line) for line in (folder / "metrics.md").read_text().splitlines()]
    found = {}
    for part in ("losses", "sp"):
        mine = [r for r in rows if r[0] == part]
        keep = [i for i in range(1, len(header)) if any(r[i] for r in mine)]
        lines = [header, ["---"] * len(header)] + mine
        found[f"playground-{part}"] = "".join("| " + " | ".join(r[i] for i in keep) + " |\n" for r in lines)
    return found


def run_playground(place):
    """playground2d's tour into its folder; its pictures into figures/, its tables returned."""
    argv = shlex.split(PLAYGROUND)[2:]
    at = argv.index("--out") + 1
    folder = place.root / argv[at]
    argv[at] = str(folder)
    for png in folder.glob("*.png"):  # only today's pictures go to figures/
        png.unlink()
    with output_to(place.root / "out/tutorial/playground2d.log"):
        playground2d.main(argv + (["--iters", "3"] if place.quick else []))
    for png in sorted(folder.glob("*.png")):
        sp_sdf.save_with_palette(png, place.root / "figures" / f"playground-{png.name}")
    live_screenshot(place.root / "figures" / "playground-live.png", place.quick)
    return playground_tables(folder)


def live_screenshot(path, quick):
    """The live view (playground2d.py --live) as it ends a fit of the rings without SP, drawn on Agg;
    no palette, which would lose the true curve's green."""
    sp_sdf.pyplot()
    view = playground2d.LiveView()
    view.radios["shape"].set_active(playground2d.LIVE_SHAPES.index("rings"))
    view.radios["noise"].set_active(playground2d.LIVE_NOISES.index("none"))
    view.put("iters", "3" if quick else str(playground2d.LIVE_START["iters"]))
    view.start()
    while view.running:
        view.tick()
    sp_sdf.write_atomic(path, lambda tmp: view.fig.savefig(tmp, format="png", dpi=72))  # under 300 KB
    sp_sdf.pyplot().close(view.fig)


def fill_tables(found, path):
    """Put each table into the tutorial between its markers `<!-- table NAME -->` and
    `<!-- end -->`, so the tutorial's numbers are always those of the last runs."""
    text = path.read_text()
    for name, markdown in found.items():
        pattern = re.compile(rf"(<!-- table {re.escape(name)} -->\n).*?(<!-- end -->)", re.S)
        text, n = pattern.subn(lambda m: m[1] + markdown + m[2], text)
        if n != 1:
            raise sp_sdf.UserError(f"{path.name} has {n} markers for the table {name}, not one")
    sp_sdf.write_atomic(path, lambda tmp: Path(tmp).write_text(text))


def parse_args(argv):
    p = sp_sdf.ArgumentParser(description=__doc__.split("\n\n")[0].strip())
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data"),
                   help="folder with the report's meshes, $DATA in the commands (default: ../shared/data)")
    p.add_argument("--only", choices=[*EXPERIMENTS, "playground"], action="append",
                   help="only this experiment (may be repeated)")
    p.add_argument("--quick", action="store_true", help="every run in miniature, to check that all runs")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time, each in a process of its own "
                                                       "(default: 2)")
    p.add_argument("--out", help="write figures/, tutorial.md and out/tutorial/ here, not into the "
                                 "repository (--quick needs it)")
    args = p.parse_args(argv)
    if args.quick and (not args.out or Path(args.out).resolve() == ROOT):
        p.error("--quick writes into --out only, to keep the tutorial's numbers: give --out DIR")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    return args


def main(argv=None):
    try:
        make(parse_args(sys.argv[1:] if argv is None else argv))
    except sp_sdf.UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted; the runs that finished are complete and will be reused", file=sys.stderr)
        sys.exit(130)


def run_commands(todo, place, pool, jobs):
    """Run the commands in the pool, the most steps first, with a progress bar. Only `jobs`
    are handed to it at a time, so that a failed run stops the ones not begun."""
    queue = sorted(todo, key=lambda c: -settings_of(c, place)["iters"])
    running = {}
    with tqdm(total=len(queue), desc="runs", unit="run") as bar:
        while queue or running:
            while queue and len(running) < jobs:
                command = queue.pop(0)
                running[pool.submit(execute, command, place)] = command
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                command = running.pop(future)
                future.result()  # a failed run's error
                bar.write(f"$ {command}")
                bar.update()


def collect_results(experiments, place):
    """results.json with the experiments' runs of today; the others kept if unchanged."""
    path = place.root / RESULTS
    results = json.loads(path.read_text()) if path.is_file() else {}
    for name, runs in list(results.items()):
        if name not in EXPERIMENTS or {k: r["command"] for k, r in runs.items()} != EXPERIMENTS[name]["runs"]:
            print(f"dropped {name} from {RESULTS}: its commands are not today's", flush=True)
            del results[name]
    for name in experiments:
        results[name] = {label: result(c, place) for label, c in EXPERIMENTS[name]["runs"].items()}
    results = {name: results[name] for name in EXPERIMENTS if name in results}  # in their order
    sp_sdf.write_atomic(path, lambda tmp: sp_sdf.write_json(tmp, results))
    return results


def make(args):
    place = Place(Path(args.out).resolve() if args.out else ROOT, Path(args.data).resolve(), args.quick)
    (place.root / "figures").mkdir(parents=True, exist_ok=True)
    (place.root / "out/tutorial").mkdir(parents=True, exist_ok=True)
    tutorial = place.root / "tutorial.md"
    if place.root != ROOT:  # today's text, into which today's tables go
        shutil.copy(ROOT / "tutorial.md", tutorial)
    names = args.only or [*EXPERIMENTS, "playground"]
    experiments = []
    for name in names:
        lost = [place.data / m for m in meshes_of(name) if not (place.data / m).is_file()] \
            if name in EXPERIMENTS else []
        if lost:
            print(f"skipped {name}: {', '.join(map(str, lost))} not found", flush=True)
        elif name in EXPERIMENTS:
            experiments.append(name)
    if not experiments and "playground" not in names:
        print("nothing to run")
        return
    commands = dict.fromkeys(c for n in experiments for c in EXPERIMENTS[n]["runs"].values())
    if any(STRETCHED_MESH in c for c in commands):
        stretched_creature(place)
    todo = [c for c in commands if not is_current(c, place)]
    print(f"{len(commands)} runs, {len(commands) - len(todo)} of them done before", flush=True)
    with worker_pool(args.jobs) as pool:
        playground = None
        if "playground" in names:
            print("$ " + PLAYGROUND, flush=True)
            playground = pool.submit(run_playground, place)
        run_commands(todo, place, pool, args.jobs)
        results = collect_results(experiments, place)
        for figure in [pool.submit(draw, name, results[name], place) for name in experiments]:
            figure.result()
        found = tables(results) if experiments else {}
        if playground:
            found.update(playground.result())
    fill_tables(found, tutorial)
    print("\n".join(f"{name}\n{markdown}" for name, markdown in found.items()))
    print(f"wrote {RESULTS}, the figures and the tables of {tutorial}")


if __name__ == "__main__":
    main()
