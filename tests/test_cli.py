"""The bad-input contract: one 'error:' line, exit status 2, no traceback, nothing written."""
import dataclasses
import errno
import importlib.util
import os
import stat
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import pytest
import torch

import sp_sdf
from conftest import ROOT

GOOD = "0 0 0 1 0 0\n1 0 0 0 1 0\n0 1 0 0 0 1\n0 0 1 1 1 1\n"
BAD_FILES = {  # file name, contents, words the message must contain
    "empty": ("e.xyz", "", ["empty"]),
    "blank": ("b.xyz", "\n\n  \n", ["empty"]),
    "columns": ("c.xyz", GOOD + "1 2 3 4 5\n", ["line 5", "expected 6", "got 5"]),
    "two columns": ("t.xyz", "1 2\n3 4\n", ["line 1", "3 or 6"]),
    "text": ("x.xyz", GOOD[:24] + "1 0 zero 0 1 0\n", ["line 3", "not a number", "zero"]),
    "nan": ("n.xyz", GOOD + "nan 0 0 1 0 0\n", ["line 5", "NaN"]),
    "inf": ("i.xyz", GOOD + "0 0 0 1 0 inf\n", ["line 5", "infinite"]),
    "zero normal": ("z.xyz", GOOD + "\n0 0 0 0 0 0\n", ["line 6", "zero-length normal"]),
    "one place": ("p.xyz", "1 1 1 0 0 1\n1 1 1 0 1 0\n", ["same place"]),
    "extension": ("a.txt", GOOD, ["unsupported extension", ".txt"]),
    "binary": ("bin.xyz", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", ["text"]),
    "no normals for siren": ("3.xyz", "0 0 0\n1 0 0\n0 1 0\n", ["no normals", "--loss hotspot"]),
    "broken mesh": ("m.obj", "this is not an obj\n", ["mesh"]),
    "broken ply": ("m.ply", "ply\nformat nonsense\n", ["mesh"]),
    "ply without faces": ("v.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                          "property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
                          ["no faces"]),
    "huge coordinates": ("h.xyz", "1e308 0 0 1 0 0\n-1e308 0 0 1 0 0\n", ["too large"]),
}
BAD_OPTIONS = {
    "negative iters": (["--iters", "-5"], ["--iters", ">= 1"]),
    "zero batch": (["--batch", "0"], ["--batch"]),
    "negative alpha": (["--alpha", "-0.1"], ["--alpha", ">= 0"]),
    "resolution 1": (["--resolution", "1"], ["--resolution", ">= 2"]),
    "unknown noise": (["--noise", "gauss"], ["--noise", "gauss"]),
    "unknown loss": (["--loss", "l2"], ["--loss"]),
    "unknown option": (["--learning-rate", "1"], ["--learning-rate"]),
    "not a number": (["--lr", "fast"], ["--lr", "fast"]),
    "nan lr": (["--lr", "nan"], ["--lr"]),
    "zero lr": (["--lr", "0"], ["--lr", "> 0"]),
    "sp fraction": (["--sp-frac", "1.5"], ["--sp-frac", "<= 1"]),
    "skip too deep": (["--skip", "5"], ["--skip"]),
    "table too big": (["--log2-table", "40"], ["--log2-table"]),
    "finest below base": (["--finest-res", "8"], ["--finest-res"]),
    "negative weight": (["--w-normal", "-1"], ["--w-normal"]),
    "unknown preset": (["--preset", "huge"], ["--preset"]),
    "unknown compare": (["--compare", "none,gauss"], ["--compare", "gauss"]),
    "unknown compare loss": (["--compare", "siren,l1"], ["--compare", "l1"]),
    "unknown compare pair": (["--compare", "hotspot+gauss"], ["--compare", "gauss"]),
    "empty compare": (["--compare", ","], ["--compare", "list"]),
    "repeated compare": (["--compare", "exp,exp"], ["--compare", "repeats"]),
    "repeated compare pair": (["--compare", "hotspot+exp,exp+hotspot"], ["exp+hotspot", "repeats"]),
    "two schedules in a run": (["--compare", "none,exp+sine"], ["exp+sine", "two values of --noise"]),
    "compare and noise": (["--compare", "none,exp", "--noise", "sine"], ["--compare", "--noise"]),
    "all weights zero": (["--w-surface", "0", "--w-normal", "0", "--w-eikonal", "0",
                          "--w-offsurface", "0", "--w-heat", "0"], ["weight"]),
    "negative seed": (["--seed", "-1"], ["--seed", ">= 0"]),
    "seed past 32 bits": (["--seed", "4294967296"], ["--seed", "<= 4294967295, got 4294967296"]),
    "skip 1": (["--skip", "1"], ["--skip"]),
    "resolution too large": (["--resolution", "5000"], ["--resolution", "<= 1024"]),
    "missing gt": (["--gt", "/nonexistent/gt.ply"], ["--gt", "no such file"]),
    "repeated seeds": (["--seeds", "0,1,0"], ["--seeds", "distinct", "'0,1,0'"]),
    "seeds not numbers": (["--seeds", "a,b"], ["--seeds", "'a,b'"]),
    "zero seeds": (["--seeds", "0"], ["--seeds", "count >= 1"]),
    "negative seeds": (["--seeds", "2,-1"], ["--seeds", "[0, 2^32)"]),
    "seeds and seed": (["--seeds", "3", "--seed", "4"], ["--seeds", "--seed"]),
}


def expect_error(capsys, argv, words, out):
    with pytest.raises(SystemExit) as e:
        sp_sdf.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists() or not any(out.iterdir())  # nothing written


@pytest.mark.parametrize("case", BAD_FILES)
def test_bad_files(tmp_path, capsys, case):
    name, text, words = BAD_FILES[case]
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    expect_error(capsys, [str(path), "--out", str(out)], [name] + words, out)
    assert path.read_bytes() == (text if isinstance(text, bytes) else text.encode())  # untouched


def test_folder_as_input(tmp_path, capsys):
    (tmp_path / "d.xyz").mkdir()
    expect_error(capsys, [str(tmp_path / "d.xyz"), "--out", str(tmp_path / "o")], ["is a folder"],
                 tmp_path / "o")


def test_missing_file(tmp_path, capsys):
    expect_error(capsys, [str(tmp_path / "nope.xyz"), "--out", str(tmp_path / "o")],
                 ["nope.xyz", "no such file"], tmp_path / "o")


@pytest.mark.parametrize("case", BAD_OPTIONS)
def test_bad_options(tmp_path, capsys, sphere_xyz, case):
    args, words = BAD_OPTIONS[case]
    out = tmp_path / "out"
    expect_error(capsys, [str(sphere_xyz), "--out", str(out), *args], words, out)


def test_unwritable_output_folder(tmp_path, capsys, sphere_xyz):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    expect_error(capsys, [str(sphere_xyz), "--out", str(blocker)], ["--out", "not a folder"], tmp_path / "none")
    expect_error(capsys, [str(sphere_xyz), "--out", str(blocker / "sub")], ["--out", "cannot write"],
                 tmp_path / "none")
    assert blocker.read_text() == "x"


def test_output_folder_holding_the_input_is_refused(tmp_path, capsys, sphere_xyz):
    mesh = tmp_path / "mesh.ply"
    import trimesh
    trimesh.creation.icosphere().export(mesh)
    before = mesh.read_bytes()
    with pytest.raises(SystemExit) as e:
        sp_sdf.main([str(mesh), "--out", str(tmp_path)])
    assert e.value.code == 2 and "would overwrite the input" in capsys.readouterr().err
    assert mesh.read_bytes() == before


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_unavailable_device(tmp_path, capsys, sphere_xyz):
    expect_error(capsys, [str(sphere_xyz), "--out", str(tmp_path / "o"), "--device", "cuda"],
                 ["--device cuda", "not available"], tmp_path / "o")


def test_the_command_line_itself(tmp_path):
    """Through a real process: the message is one line on stderr, exit status 2."""
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3 4\n")
    r = subprocess.run([sys.executable, str(ROOT / "sp_sdf.py"), str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [f"error: {bad}: line 1: expected 3 or 6 numbers, got 4"]
    assert not (tmp_path / "o").exists()


def test_every_settings_knob_is_an_option():
    p = sp_sdf.make_parser()
    options = {a.dest for a in p._actions}
    import dataclasses
    assert {f.name for f in dataclasses.fields(sp_sdf.Settings)} <= options
    variants, _, inp, out, gt = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--iters", "7",
                                                "--no-smoothstep"])
    s = variants["run"]
    assert ((s.hidden, s.layers, s.skip, s.batch, s.iters, s.lr, s.log2_table, s.lr_decay)
            == (256, 6, 4, 250_000, 7, 1e-4, 19, 0.0))  # the official code holds its rate
    assert out.endswith("x") and inp == "x.xyz" and gt is None


def test_compare_variants_share_everything_but_the_compared_knob():
    variants = sp_sdf.parse_args(["x.xyz", "--compare", "none,exp,sine", "--alpha", "0.03"])[0]
    assert list(variants) == ["none", "exp", "sine"]
    assert [v.noise for v in variants.values()] == ["none", "exp", "sine"]
    assert all(v.alpha == 0.03 and v.loss == "siren-heat" for v in variants.values())
    losses = sp_sdf.parse_args(["x.xyz", "--compare", "siren,hotspot,hotspot+exp"])[0]
    assert losses["hotspot+exp"].w_heat == 40 and losses["hotspot+exp"].noise == "exp"
    assert losses["hotspot"].w_heat == 40 and losses["siren"].w_heat == 0  # weights follow the loss
    assert (losses["hotspot"].noise, losses["siren"].noise) == ("none", "exp")  # and so does SP


# ----------------------------------------------------------------------------
# Running out of memory or disk


def test_settings_that_cannot_fit_in_memory_are_refused_before_anything_runs(tmp_path, capsys, sphere_xyz):
    out = tmp_path / "out"
    huge = ["--batch", str(10 ** 9), "--chunk", str(10 ** 9)]  # terabytes
    expect_error(capsys, [str(sphere_xyz), "--out", str(out), *huge],
                 ["training", "needs about", "GB of memory", "for the chunks", "available", "lower --chunk"], out)
    assert not out.exists()


def test_a_grid_that_cannot_fit_is_refused(tmp_path, capsys, sphere_xyz, monkeypatch):
    monkeypatch.setattr(sp_sdf, "memory_available", lambda device: 2 ** 30)
    # 512^3 float32 values, held about three times: 1.5 GB
    expect_error(capsys, [str(sphere_xyz), "--out", str(tmp_path / "out"), "--resolution", "512"],
                 ["meshing", "--resolution 512", "1.5 GB", "the grid", "1.0 GB available",
                  "lower --resolution"], tmp_path / "out")


def test_a_table_that_cannot_fit_names_the_table(tmp_path, capsys, sphere_xyz, monkeypatch):
    monkeypatch.setattr(sp_sdf, "memory_available", lambda device: 2 ** 30)
    # 16 levels x 2^22 rows x 2 features, five float32 copies: 2.5 GB
    expect_error(capsys, [str(sphere_xyz), "--out", str(tmp_path / "out"), "--log2-table", "22"],
                 ["training", "the parameters", "--log2-table"], tmp_path / "out")


def test_running_out_of_memory_during_training_is_one_error_line(tmp_path, capsys, sphere_xyz, monkeypatch):
    def train(*args, **kw):
        raise torch.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")
    monkeypatch.setattr(sp_sdf, "train", train)
    expect_error(capsys, [str(sphere_xyz), "--out", str(tmp_path / "out")],
                 ["out of memory", "estimated", "the chunks", "--chunk"], tmp_path / "out")


def test_a_real_allocation_that_fails_is_one_error_line(tmp_path, capsys, sphere_xyz, monkeypatch):
    """With the estimate out of the way, a batch of 10^11 points (800 GB of indices):
    PyTorch's CPU allocator raises a RuntimeError, which must not become a traceback."""
    monkeypatch.setattr(sp_sdf, "check_memory", lambda *args: None)
    expect_error(capsys, [str(sphere_xyz), "--out", str(tmp_path / "out"), "--batch", str(10 ** 11)],
                 ["out of memory", "--chunk"], tmp_path / "out")


MEASURE_STEP = ("import sys; sys.path[:0] = [{root!r}, {tests!r}]; import bench; "
                "print(bench.step_memory(True, {{}}, {n}))")  # in a fresh process


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads Linux's VmHWM")
def test_the_memory_estimate_bounds_what_a_step_takes():
    """The estimate's bytes per point against the peak memory of real steps of two
    chunk sizes, each in a fresh process: not below it, and not twice it."""
    grown = {}
    for n in (4096, 16384):
        script = MEASURE_STEP.format(root=str(ROOT), tests=str(ROOT / "tests"), n=n)
        r = subprocess.run([sys.executable, "-c", script],
                           capture_output=True, text=True, check=True)
        grown[n] = int(r.stdout)
    measured = (grown[16384] - grown[4096]) / (16384 - 4096)
    s = sp_sdf.Settings()
    estimated = (sp_sdf.memory_needed(dataclasses.replace(s, chunk=16384))["chunk"]
                 - sp_sdf.memory_needed(dataclasses.replace(s, chunk=4096))["chunk"]) / (16384 - 4096)
    assert measured < estimated < 2 * measured


def test_a_full_disk_is_one_error_line_that_says_what_is_complete(tmp_path, capsys, sphere_xyz, monkeypatch):
    def save_model(field, path):
        Path(path).write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(sp_sdf, "save_model", save_model)
    out = tmp_path / "out"
    small = ["--iters", "2", "--batch", "200", "--resolution", "32", "--samples", "1000"]
    with pytest.raises(SystemExit) as e:
        sp_sdf.main([str(sphere_xyz), "--out", str(out), *small])
    assert e.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    complete = ["settings.json", "losses.csv", "mesh.ply", "losses.png", "slice.png", "preview.png"]
    for words in ("disk is full", "model.pt could not be written", "complete: " + ", ".join(complete)):
        assert words in lines[0]
    assert sorted(p.name for p in out.iterdir()) == sorted(complete)  # and no temporary files


@pytest.mark.slow
def test_a_real_full_disk(tmp_path, sphere_xyz):
    """A 2 MB filesystem: the mesh, the log, the settings and the pictures fit, the 7 MB
    model does not."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        r = subprocess.run([sys.executable, str(ROOT / "sp_sdf.py"), str(sphere_xyz), "--out", str(disk / "o"),
                            "--iters", "2", "--batch", "200", "--resolution", "32", "--samples", "1000"],
                           capture_output=True, text=True)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "model.pt" in lines[0] and "disk is full" in lines[0], r.stderr
        assert sorted(p.name for p in (disk / "o").iterdir()) == ["losses.csv", "losses.png", "mesh.ply",
                                                                 "preview.png", "settings.json", "slice.png"]
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_the_help_texts_quote_the_values_the_presets_fill_in():
    """A knob that the presets fill in says their values in its --help, '[hotspot 350, else 3000]' or,
    where setups fill it first, '[paper 0.0001; hotspot 0.003, else 0.001]': parse those brackets from the
    help and compare them with the Settings each setup, loss or schedule gives, for every such knob."""
    helps = {action.dest: action.help for action in sp_sdf.make_parser()._actions}
    checked = set()
    for f in dataclasses.fields(sp_sdf.Settings):
        if f.default is not None:
            continue
        bracket = helps[f.name].split("[")[1].split("]")[0]
        for group in bracket.split(";"):
            named = dict(part.strip().split(" ", 1) for part in group.split(","))
            chooser = next(c for c, table in sp_sdf.PRESET_TABLES.items() if set(named) - {"else"} <= set(table))
            for choice in sp_sdf.PRESET_TABLES[chooser] if "else" in named else named:
                quoted = named[choice] if choice in named else named["else"]
                actual = getattr(sp_sdf.Settings(**{chooser: choice}), f.name)
                if isinstance(actual, (str, bool)):
                    assert quoted == str(actual), (f.name, choice)
                else:
                    assert actual == pytest.approx(float(Fraction(quoted)), rel=1e-3), (f.name, choice, quoted)
                checked.add((f.name, choice))
    assert {("w_surface", "hotspot"), ("w_heat", "siren"), ("alpha", "sine"), ("sp_frac", "none"),
            ("iters", "paper"), ("iters", "report"), ("lr_table", "paper"), ("lr_table", "hotspot"),
            ("alpha", "report"), ("weight_norm", "cpu")} <= checked


def test_a_new_schedule_is_one_function_and_one_table_entry(monkeypatch, sphere_xyz):
    """Tutorial exercise 3: `linear` added at run time, a function and an entry in SCHEDULES, is a
    --noise choice with its defaults in --help, and a short fit runs with alpha falling linearly
    over its SP phase (checked against the formula, not against sp_alpha)."""
    linear = lambda t, s: s.alpha * (1 - t)
    monkeypatch.setitem(sp_sdf.SCHEDULES, "linear", dict(alpha_at=linear, alpha=0.3, sp_frac=0.4))
    (name, s), = sp_sdf.parse_args(["x.xyz", "--noise", "linear", "--iters", "10", "--batch", "64",
                                    "--levels", "2", "--log2-table", "8", "--hidden", "8"])[0].items()
    assert (s.noise, s.alpha, s.sp_frac) == ("linear", 0.3, 0.4)
    helps = {action.dest: action.help for action in sp_sdf.make_parser()._actions}
    assert "linear 0.3" in helps["alpha"] and "linear 0.4" in helps["sp_frac"]
    _, log = sp_sdf.train(sp_sdf.load_input(sphere_xyz, s), dataclasses.replace(s, device="cpu"), progress=False)
    assert [row["alpha"] for row in log] == pytest.approx([0.3 * (1 - step / 4) if step < 4 else 0.0
                                                           for step in range(10)])
    with pytest.raises(sp_sdf.UserError, match="--noise.*linear"):  # and without it an unknown name
        monkeypatch.delitem(sp_sdf.SCHEDULES, "linear")
        sp_sdf.parse_args(["x.xyz", "--noise", "linear"])


def test_a_setups_sp_strength_holds_for_every_schedule():
    """--preset paper fills alpha (2.1 %) and its phase (the first quarter) before any schedule does, so
    every schedule, named or compared, runs at that strength; an explicit --alpha wins; HotSpot runs
    without SP, under a setup too, unless a schedule is named."""
    runs = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--compare", "constant,sine,exp"])[0]
    assert [(s.noise, s.alpha, s.sp_frac, s.hidden) for s in runs.values()] == [
        ("constant", 0.021, 0.25, 256), ("sine", 0.021, 0.25, 256), ("exp", 0.021, 0.25, 256)]
    (mine,) = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--alpha", "0.05"])[0].values()
    assert (mine.noise, mine.alpha, mine.sp_frac) == ("constant", 0.05, 0.25)
    losses = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--compare", "official,hotspot,hotspot+exp"])[0]
    assert [s.noise for s in losses.values()] == ["constant", "none", "exp"]
    cpu = sp_sdf.parse_args(["x.xyz", "--compare", "exp,sine"])[0]  # without a setup's: each schedule's own
    assert [(s.alpha, s.sp_frac) for s in cpu.values()] == [(0.2, 0.5), (0.4, 0.5)]


def test_compare_poisson_without_pymeshlab_names_the_install(tmp_path, capsys, sphere_xyz, monkeypatch):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pymeshlab" else
                        find_spec(name, *a))
    expect_error(capsys, [str(sphere_xyz), "--compare", "poisson,exp", "--out", str(tmp_path / "o")],
                 ["--compare poisson", "pip install pymeshlab"], tmp_path / "o")


def test_the_report_preset_is_the_reports_setup_as_written():
    """Its 'Experimental Setup': loss (6) with 3e3, 1e2, 5, 1e2 and gamma 100, alpha 0.02 of the
    diagonal decayed exponentially over the first third, 500 iterations."""
    runs = sp_sdf.parse_args(["x.xyz", "--preset", "report", "--compare", "none,exp"])[0]
    for name, s in runs.items():
        assert (s.loss, s.w_surface, s.w_normal, s.w_eikonal, s.w_offsurface, s.w_heat, s.gamma, s.iters) == (
            "siren", 3e3, 1e2, 5.0, 1e2, 0.0, 100.0, 500)
        assert (s.eikonal_ramp, s.eikonal_form, s.lr_decay) == (1.0, "abs", 0.0)
    assert (runs["exp"].noise, runs["exp"].alpha, runs["exp"].sp_frac) == ("exp", 0.02, pytest.approx(1 / 3))
    assert runs["none"].noise == "none" and sp_sdf.sp_alpha(0, runs["none"]) == 0.0


def test_the_paper_presets_loss_is_the_official_codes_and_belongs_to_it():
    """The official code: SIREN's weights, but the eikonal residual squared and weighted 5e1; a run
    with another loss keeps that loss's own eikonal term, an explicit weight wins."""
    (paper,) = sp_sdf.parse_args(["x.xyz", "--preset", "paper"])[0].values()
    assert (paper.loss, paper.w_surface, paper.w_normal, paper.w_offsurface, paper.w_eikonal,
            paper.eikonal_form) == ("official", 3e3, 1e2, 1e2, 50.0, "square")
    runs = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--compare", "siren,hotspot,siren-heat"])[0]
    assert [(s.w_eikonal, s.eikonal_form, s.hidden) for s in runs.values()] == [
        (5.0, "abs", 256), (3.0, "abs", 256), (5.0, "abs", 256)]
    (mine,) = sp_sdf.parse_args(["x.xyz", "--preset", "paper", "--w-eikonal", "7"])[0].values()
    assert (mine.w_eikonal, mine.eikonal_form) == (7.0, "square")


def test_outputs_get_the_permissions_of_new_files_and_importing_changes_nothing(tmp_path):
    """With umask 027 an output is rw-r----- (0666 less the umask), like any new file, and
    importing the module (in a fresh process) leaves the process's umask as it was."""
    script = "import os; os.umask(0o027); import sp_sdf; print(oct(os.umask(0)))"
    r = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "0o27"
    old = os.umask(0o027)
    try:
        sp_sdf.write_atomic(tmp_path / "a.txt", lambda tmp: Path(tmp).write_text("x"))
        (tmp_path / "b.txt").write_text("x")  # an ordinary new file, for comparison
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]  # no temporary left


def test_training_leaves_the_callers_process_as_it_was():
    """train() does not flush the caller's subnormal numbers to zero (speed_up_cpu() does, asked for
    by the command line): 1e-310 > 0 still holds after a fit, and not after speed_up_cpu()."""
    tiny = torch.tensor([1e-310], dtype=torch.float64)
    torch.set_flush_denormal(False)  # as a fresh process (earlier tests ran the command line)
    s = sp_sdf.Settings(loss="hotspot", iters=2, batch=64, levels=2, log2_table=8, hidden=8, device="cpu")
    sp_sdf.train(sp_sdf.PointCloud(torch.rand(50, 3).numpy() - 0.5, None, 0, 1), s, progress=False)
    assert bool(tiny * 1 > 0)
    sp_sdf.speed_up_cpu()
    assert not bool(tiny * 1 > 0)
