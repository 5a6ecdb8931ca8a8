"""Speed benchmark of sp_sdf.py (not a test: pytest does not collect it).

    python tests/bench.py                  # everything: about 6 minutes on a 2-core CPU
    python tests/bench.py metrics memory   # some of the parts: training grid metrics memory processes live

1. The training step of the default model (10k surface + 10k off-surface points,
   SP on, the default loss) with sp_sdf's two fields: the fast one (FastSDFField, the
   default) and the plain one (SDFField, --no-fast: a Python loop over the levels,
   nn.Linear layers, grad f by autograd with create_graph=True). Each runs in a
   process of its own, alternately, with the same batches; the script prints the
   median ms/step of each and their ratio. (tests/test_encoding.py checks that the
   two compute the same.) Then what the official code's larger hash table would cost
   (2^19 instead of 2^16 rows per level), what chunks cost (the default batch in
   chunks of 8192 points against one chunk), and what sp_sdf's two settings of the
   C runtime (speed_up_cpu) save.
2. Evaluating the field on a 128^3 and a 256^3 grid, and the metrics of a
   200k-face mesh against a 100k-face one.
3. Memory: per point of a training step, for both fields, with the default and the
   paper model; the peak resident memory of the default run and of
   `--preset paper --iters 3` (from a sphere of radius 0.5: 3 steps
   leave the deep MLP's initial field without a zero to mesh otherwise).
4. Peak resident memory of meshing at 512^3, and the time from launching
   `python sp_sdf.py cloud.xyz` with a 100k-point cloud to its first training step,
   each in a fresh process.
5. live: `playground2d.py --live` (drawn on Agg, as in a window): the time to open it, to
   fit the star's 500 steps, and between redraws.
"""
import contextlib
import dataclasses
import multiprocessing
import multiprocessing.connection
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sp_sdf  # noqa: E402


def time_steps(field, opt, points, normals, s, alpha, n):
    t0 = time.perf_counter()
    for _ in range(n):
        sp_sdf.training_step(field, opt, points, normals, s, alpha)
    return (time.perf_counter() - t0) / n * 1000


def creature_data(s):
    """The creature's points and normals as tensors, and alpha at the first step of s."""
    cloud = sp_sdf.load_input(ROOT / "shapes" / "creature.xyz", s)
    return torch.from_numpy(cloud.points), torch.from_numpy(cloud.normals), sp_sdf.sp_alpha(0, s)


def alternate(runs, reps, steps):
    """Time each run (a function of the number of steps, giving ms/step) once to warm
    up, then all of them in turn, reps times, so that all see the same machine load.
    Returns each run's reps times."""
    for run in runs.values():
        run(1)
    ms = {name: [] for name in runs}
    for _ in range(reps):
        for name, run in runs.items():
            ms[name].append(run(steps))
    return ms


# name: (what bench_training prints, the field, sp_sdf's process settings on?)
TRAINERS = {"fast": ("fast (default)", True, True),
            "plain": ("plain, --no-fast", False, True),
            "untuned": ("fast, no speed_up_cpu", True, False)}


def trainer(conn, name):
    """Build the field `name` of TRAINERS in this process, with or without sp_sdf's
    settings of the C runtime, and time its training step whenever the pipe asks for
    a number of steps (0 ends it). All start from the same weights and draw the same
    batches."""
    _, fast, tuned = TRAINERS[name]
    if tuned:
        sp_sdf.speed_up_cpu()
    torch.set_flush_denormal(tuned)
    s = sp_sdf.Settings(noise="exp", fast=fast)
    points, normals, alpha = creature_data(s)
    torch.manual_seed(0)
    field = sp_sdf.make_field(s)
    opt = sp_sdf.make_optimizer(field, s)
    torch.manual_seed(1)
    while n := conn.recv():
        conn.send(time_steps(field, opt, points, normals, s, alpha, n))


def ask(conn, worker):
    """A run for alternate(): n steps in the trainer process at the other end of conn."""
    def run(n):
        conn.send(n)
        multiprocessing.connection.wait([conn, worker.sentinel])  # its reply, or its end
        if not conn.poll():
            raise RuntimeError(f"a trainer process stopped (exit code {worker.exitcode})")
        return conn.recv()
    return run


def bench_training(reps=5, steps=3):
    """The fast field's training step against the plain one's, and against itself
    without speed_up_cpu(), each in a process of its own (fresh, spawned), alternated."""
    s = sp_sdf.Settings(noise="exp")
    spawn = multiprocessing.get_context("spawn")
    trainers = []  # (our end of its pipe, its process)
    try:
        for name in TRAINERS:
            conn, child = spawn.Pipe()
            worker = spawn.Process(target=trainer, args=(child, name), daemon=True)
            worker.start()
            child.close()  # the trainer's end, closed here: its death then ends the pipe
            trainers.append((conn, worker))
        ms = alternate({name: ask(*t) for name, t in zip(TRAINERS, trainers)}, reps, steps)
    finally:
        for conn, worker in trainers:
            with contextlib.suppress(OSError):  # it may have stopped already
                conn.send(0)
            worker.join(10)
            worker.terminate()
    med = {name: statistics.median(v) for name, v in ms.items()}
    print(f"training step, batch {s.batch} + {s.batch}, {reps} x {steps} steps each, median:")
    for name, v in ms.items():
        print(f"  {TRAINERS[name][0]:24s}{med[name]:7.0f} ms/step   (runs: {', '.join(f'{t:.0f}' for t in v)})")
    print(f"  plain / fast             {med['plain'] / med['fast']:7.1f}x; speed_up_cpu() saves "
          f"{1 - med['fast'] / med['untuned']:.0%} of a step")


def compare_settings(changes, reps=5, steps=3):
    """sp_sdf's training step with the default settings and with `changes` to them,
    alternated in this process; returns the median ms/step of each."""
    sp_sdf.speed_up_cpu()  # as sp_sdf.py's command line does
    default = sp_sdf.Settings(noise="exp")
    points, normals, alpha = creature_data(default)

    def run(s):  # a field and optimizer for the settings s, and its timer
        torch.manual_seed(0)
        field = sp_sdf.make_field(s)
        opt = sp_sdf.make_optimizer(field, s)
        return lambda n: time_steps(field, opt, points, normals, s, alpha, n)

    ms = alternate({"default": run(default), "changed": run(dataclasses.replace(default, **changes))},
                   reps, steps)
    return statistics.median(ms["default"]), statistics.median(ms["changed"])


def bench_table_size(big=19):
    """How much the official code's table would cost: the same step with 2^big table
    entries per level instead of the default (2^16). What the big table adds is the
    work that scales with the table: zeroing its gradient, clipping, Adam over every
    entry, and the lookups and their gradients missing the CPU's caches more often
    (the small table and its Adam state fit in them)."""
    a, b = compare_settings(dict(log2_table=big))
    print(f"sp_sdf's step with 2^{sp_sdf.Settings().log2_table} (default) / 2^{big} table entries per "
          f"level: {a:.0f} / {b:.0f} ms (median of 5): the larger table costs {b - a:.0f} ms, {b / a - 1:.0%} more")


def bench_chunks(chunk=8192):
    """What evaluating the default batch in chunks costs: the default step (the whole
    batch is one chunk) against the same step in chunks of `chunk` points."""
    s = sp_sdf.Settings()
    a, b = compare_settings(dict(chunk=chunk))
    print(f"sp_sdf's step in one chunk (default) / in chunks of {chunk} points ({-(-2 * s.batch // chunk)} "
          f"chunks): {a:.0f} / {b:.0f} ms (median of 5), {b / a - 1:+.0%}")


def bench_grid():
    """Grid evaluation of a field fitted to the creature for a while (its surface, not
    the initial sphere's, decides how much of the grid lies near the zero set)."""
    s = sp_sdf.Settings(iters=150, noise="exp")
    field, _ = sp_sdf.train(sp_sdf.load_input(ROOT / "shapes" / "creature.xyz", s), s, progress=False)
    for n in (128, 256):
        seconds = []
        for _ in range(3):
            t0 = time.perf_counter()
            values = sp_sdf.evaluate_grid(field, n)
            seconds.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        full = sp_sdf.evaluate_grid(field, n, lipschitz=0)
        every = time.perf_counter() - t0
        differ = int(((values > 0) != (full > 0)).sum())
        print(f"grid evaluation at {n}^3 (creature, {s.iters} steps): {statistics.median(seconds):.1f} s "
              f"(median of 3); every point: {every:.1f} s; signs that differ: {differ}")


def wavy_torus_mesh(n, offset=0.0, blob=False):
    """Marching cubes of a wavy torus on an n^3 grid of [-1, 1]^3; `offset` moves the
    surface, `blob` adds a small false piece above it, as a fit can have."""
    from skimage.measure import marching_cubes
    u = np.linspace(-1, 1, n)
    x, y, z = np.meshgrid(u, u, u, indexing="ij")
    f = np.hypot(np.hypot(x, y) - 0.55, z) - 0.2 - 0.04 * np.sin(6 * np.arctan2(y, x)) + offset
    if blob:
        f = np.minimum(f, np.sqrt(x ** 2 + y ** 2 + (z - 0.6) ** 2) - 0.12)
    vertices, faces, _, _ = marching_cubes(f, 0.0, spacing=(u[1] - u[0],) * 3)
    return trimesh.Trimesh(vertices - 1, faces, process=False)


def bench_metrics(reps=3):
    """mesh_metrics at the default samples for a prediction of about 200k faces (the
    shape moved by 0.5 % of its size, plus a false blob) against a ground truth of
    about 100k faces."""
    gt, pred = wavy_torus_mesh(173), wavy_torus_mesh(246, offset=0.01, blob=True)
    samples = sp_sdf.Settings().samples
    seconds = []
    for _ in range(reps):
        t0 = time.perf_counter()
        m = sp_sdf.mesh_metrics(pred, gt, samples)
        seconds.append(time.perf_counter() - t0)
    print(f"mesh_metrics, {len(pred.faces)}-face prediction against a {len(gt.faces)}-face ground truth, "
          f"{samples} samples: {statistics.median(seconds):.1f} s (median of {reps}); "
          f"Chamfer {m['chamfer']:.4g}, Hausdorff {m['hausdorff']:.4g}, IoU {m['iou']:.4f}, "
          f"{m['components']} pieces")


def step_memory(fast, model, rows):
    """Run in a fresh process: how much a training step of `rows` points (surface and
    off-surface) adds to the process's peak resident memory, in bytes, for the fast
    or the plain field of the model `model`."""
    s = sp_sdf.Settings(batch=rows // 2, chunk=rows, fast=fast, **model)
    sp_sdf.speed_up_cpu()
    torch.manual_seed(0)
    field = sp_sdf.make_field(s)
    opt = sp_sdf.make_optimizer(field, s)
    points, normals, _ = creature_data(s)
    # a tiny step first: Adam's averages and the parameters' gradients now exist
    sp_sdf.training_step(field, opt, points, normals, dataclasses.replace(s, batch=8, chunk=16), 0.01)
    before = peak_memory()
    sp_sdf.training_step(field, opt, points, normals, s, 0.01)
    return peak_memory() - before


def peak_memory():
    """This process's peak resident memory in bytes (Linux's VmHWM: unlike ru_maxrss,
    it starts afresh in a new process instead of carrying its parent's)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmHWM"))


MEMORY_RUN = """
import runpy, sys
sys.argv = {argv!r}
runpy.run_path(sys.argv[0], run_name="__main__")
sys.path.insert(0, {tests!r})
import bench
print("peak", bench.peak_memory())
"""


def bench_memory():
    """Memory per point of a training step, for both implementations and two models
    (the growth of peak memory from a step of 4096 to one of 16384 points, each in a
    fresh process), against sp_sdf.memory_needed()'s estimate; then the peak resident
    memory of the default run and of `--preset paper --iters 3`."""
    spawn = multiprocessing.get_context("spawn")
    models = {"default 2 x 64": {}, "paper 6 x 256": dict(hidden=256, layers=6, skip=4)}
    small, large = 4096, 16384
    print(f"memory per point of a training step (growth of peak memory from {small} to {large} points):")
    for label, model in models.items():
        s = sp_sdf.Settings(**model)
        estimate = (sp_sdf.memory_needed(dataclasses.replace(s, chunk=large))["chunk"]
                    - sp_sdf.memory_needed(dataclasses.replace(s, chunk=small))["chunk"]) / (large - small)
        cells = []
        for fast in (True, False):
            grown = []
            for rows in (small, large):
                with spawn.Pool(1) as pool:
                    grown.append(pool.apply(step_memory, (fast, model, rows)))
            cells.append(f"{'fast' if fast else 'plain'} {(grown[1] - grown[0]) / (large - small) / 1e3:.1f} kB")
        print(f"  {label:15s} {', '.join(cells)}; sp_sdf's estimate {estimate / 1e3:.1f} kB")
    with tempfile.TemporaryDirectory() as tmp:
        for label, args in (("default run (python sp_sdf.py)", []),
                            ("--preset paper --iters 3", [str(ROOT / "shapes" / "sphere.xyz"), "--preset",
                                                          "paper", "--iters", "3", "--init-radius", "0.5"])):
            argv = [str(ROOT / "sp_sdf.py"), *args, "--out", str(Path(tmp) / "out")]
            t0 = time.perf_counter()
            script = MEMORY_RUN.format(argv=argv, tests=str(ROOT / "tests"))
            r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
            peak = int(r.stdout.split("peak ")[-1])
            print(f"peak resident memory, {label}: {peak / 2 ** 30:.2f} GB ({time.perf_counter() - t0:.0f} s)")


MESH_512 = """
import sys, time, torch
sys.path.insert(0, {root!r})
sys.path.insert(0, {root!r} + "/tests")
import sp_sdf, bench
s = sp_sdf.Settings(iters=150, noise="exp")
cloud = sp_sdf.load_input({root!r} + "/shapes/creature.xyz", s)
field, _ = sp_sdf.train(cloud, s, progress=False)
t0 = time.perf_counter()
mesh = sp_sdf.extract_mesh(sp_sdf.evaluate_grid(field, 512), cloud)
print(f"meshing at 512^3 (creature, {{s.iters}} steps, {{len(mesh.faces)}} faces): "
      f"{{time.perf_counter() - t0:.0f}} s, peak resident memory of the process "
      f"{{bench.peak_memory() / 2 ** 30:.2f}} GB", flush=True)
"""

FIRST_STEP = """
import os, sys
sys.path.insert(0, {root!r})
import sp_sdf
def first_step(*args):
    print("first step", flush=True)
    os._exit(0)
sp_sdf.training_step = first_step
sp_sdf.main([{cloud!r}, "--out", {out!r}])
"""


def bench_processes():
    subprocess.run([sys.executable, "-c", MESH_512.format(root=str(ROOT))], check=True)
    with tempfile.TemporaryDirectory() as tmp:
        rng = np.random.default_rng(0)  # 100k points on a sphere, with normals
        normals = rng.normal(size=(100_000, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        cloud = Path(tmp) / "sphere.xyz"
        np.savetxt(cloud, np.hstack([0.5 * normals, normals]), fmt="%.6f")
        seconds = []
        for _ in range(3):
            t0 = time.perf_counter()
            script = FIRST_STEP.format(root=str(ROOT), cloud=str(cloud), out=str(Path(tmp) / "out"))
            subprocess.run([sys.executable, "-c", script], check=True, capture_output=True)
            seconds.append(time.perf_counter() - t0)
        print(f"launch to first training step, 100k-point .xyz: {statistics.median(seconds):.1f} s "
              f"(median of 3: {', '.join(f'{v:.1f}' for v in seconds)})")


LIVE = """
import sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
import sp_sdf, playground2d
sp_sdf.pyplot()  # Agg: a window's timer calls tick() as this loop does, and draws when idle
view = playground2d.LiveView()
view.fig.canvas.draw()
print(f"{{time.perf_counter() - t0:.1f}}", flush=True)
for _ in range(3):
    view.reset()
    start = last = time.perf_counter()
    gaps = []
    view.start()
    while view.running:
        view.tick()  # on Agg its draw_idle() draws at once
        gaps.append(time.perf_counter() - last)
        last = time.perf_counter()
    print(f"{{last - start:.1f}} {{' '.join(f'{{g:.2f}}' for g in gaps)}}", flush=True)
"""


def bench_live():
    """playground2d.py --live without a screen: the time to its window, then three 500-step fits of
    the star (the first fit of a process warms up): the fit's time and the time between redraws."""
    r = subprocess.run([sys.executable, "-c", LIVE.format(root=str(ROOT))], check=True, capture_output=True,
                       text=True)
    window, *fits = r.stdout.split("\n")[:4]
    print(f"live view: imports and window {window} s")
    for k, line in enumerate(fits):
        seconds, *gaps = map(float, line.split())
        print(f"  fit {k + 1}: 500 steps in {seconds:.1f} s; redraw every {statistics.median(gaps):.2f} s "
              f"(median), first {gaps[0]:.2f} s, the others at most {max(gaps[1:]):.2f} s")


PARTS = dict(training=lambda: (bench_training(), bench_table_size(), bench_chunks()), grid=bench_grid,
             metrics=bench_metrics, memory=bench_memory, processes=bench_processes, live=bench_live)

if __name__ == "__main__":
    sys.stdout.reconfigure(line_buffering=True)  # in order with the child processes' lines
    chosen = sys.argv[1:] or list(PARTS)
    if not set(chosen) <= set(PARTS):
        sys.exit(f"usage: python tests/bench.py [{' '.join(PARTS)}]  (default: all)")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for name in chosen:
        PARTS[name]()
