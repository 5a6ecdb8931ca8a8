"""tutorial.md and README.md against the code: every picture they show exists and is
small, every function the tutorial cites exists, every command they give parses with
today's command line, the tutorial shows every command figures/make_figures.py runs, and
its tables hold the numbers make_figures.py saved."""
import dataclasses
import hashlib
import importlib.util
import json
import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest
import torch

import playground2d
import quality
import sp_sdf
import versus_poisson
from conftest import ROOT

spec = importlib.util.spec_from_file_location("make_figures", ROOT / "figures" / "make_figures.py")
make_figures = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_figures)

DOCS = ("tutorial.md", "README.md")


def read(doc):
    return (ROOT / doc).read_text()


def code_blocks(doc, language):
    """The text of the doc's ``` blocks marked as `language` ("" for none)."""
    return [text for lang, text in re.findall(r"^```(\w*)\n(.*?)^```", read(doc), flags=re.S | re.M)
            if lang == language]


def commands(doc):
    """The `python ...` command lines inside the doc's code blocks, comments dropped."""
    blocks = code_blocks(doc, "")
    lines = [part.strip() for block in blocks for line in block.splitlines() for part in line.split("&&")]
    return [shlex.split(line, comments=True) for line in lines if line.startswith("python ")]


def experiment_commands():
    return [c for e in make_figures.EXPERIMENTS.values() for c in e["runs"].values()]


def place():
    return make_figures.Place(ROOT, ROOT / "no-data")


@pytest.mark.parametrize("doc", DOCS)
def test_every_picture_exists_and_is_small(doc):
    """Every picture is shipped in figures/, those of the report's meshes too; the tutorial shows
    every experiment's figure."""
    paths = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", read(doc))
    assert paths
    for path in paths:
        assert (ROOT / path).is_file(), f"{doc} shows {path}, which does not exist"
        assert path.startswith("figures/") and path.endswith(".png"), path
        assert (ROOT / path).stat().st_size < 300_000, f"{path} is over 300 KB"
    if doc == "tutorial.md":
        figures = {str(place().figure(name).relative_to(ROOT)) for name in make_figures.EXPERIMENTS}
        assert figures <= set(paths), "the tutorial leaves out an experiment's figure"


def test_every_shipped_figure_is_shown():
    shown = {p for doc in DOCS for p in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", read(doc))}
    for png in sorted((ROOT / "figures").glob("*.png")):
        assert f"figures/{png.name}" in shown, f"figures/{png.name} is shown nowhere"


def test_every_function_the_tutorial_cites_exists():
    names = set(re.findall(r"`([A-Za-z_][\w.]*)\(\)`", read("tutorial.md")))
    assert len(names) >= 20
    for name in names:
        found = []
        for module in (sp_sdf, playground2d):
            obj = module
            for part in name.split("."):
                obj = getattr(obj, part, None)
            found.append(callable(obj))
        assert any(found), f"tutorial.md cites {name}(), in neither sp_sdf.py nor playground2d.py"


@pytest.mark.parametrize("doc", DOCS)
def test_every_command_parses(doc):
    found = commands(doc)
    assert found
    parsers = {"sp_sdf.py": sp_sdf.parse_args, "playground2d.py": playground2d.parse_args,
               "figures/make_figures.py": make_figures.parse_args, "tests/quality.py": quality.parse_args,
               "tests/versus_poisson.py": versus_poisson.parse_args}
    for argv in found:
        if argv[1] == "-m" or argv[1] == "tests/bench.py":  # pytest; the benchmark has no options
            continue
        assert argv[1] in parsers, f"{doc}: unknown script in {shlex.join(argv)}"
        try:
            parsed = parsers[argv[1]](argv[2:])
        except sp_sdf.UserError as e:
            pytest.fail(f"{doc}: {shlex.join(argv)}: {e}")
        if argv[1] == "sp_sdf.py" and parsed[2].startswith("shapes/"):
            assert (ROOT / parsed[2]).is_file(), f"{doc}: {shlex.join(argv)}: no {parsed[2]}"


def test_the_tutorial_shows_every_command_that_made_its_numbers():
    shown = {shlex.join(argv) for argv in commands("tutorial.md")}
    for command in experiment_commands() + [make_figures.PLAYGROUND]:
        assert shlex.join(shlex.split(command)) in shown, f"tutorial.md does not show {command}"


def test_a_wrong_command_is_caught():
    """The check above is not vacuous: an option the CLI lacks fails to parse."""
    with pytest.raises(sp_sdf.UserError):
        sp_sdf.parse_args(["shapes/creature.xyz", "--noise", "gaussian"])
    with pytest.raises(sp_sdf.UserError):
        make_figures.parse_args(["--only", "table9"])


def test_make_figures_puts_each_table_between_its_markers(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("a\n<!-- table x -->\nold\nrows\n<!-- end -->\nb\n<!-- table y -->\n<!-- end -->\n")
    make_figures.fill_tables({"x": "| new |\n", "y": "| other |\n"}, doc)
    assert doc.read_text() == ("a\n<!-- table x -->\n| new |\n<!-- end -->\nb\n"
                               "<!-- table y -->\n| other |\n<!-- end -->\n")
    with pytest.raises(sp_sdf.UserError, match="0 markers for the table z"):
        make_figures.fill_tables({"z": "| lost |\n"}, doc)


def test_every_table_make_figures_writes_has_its_place_in_the_tutorial():
    text = read("tutorial.md")
    for name in [*make_figures.EXPERIMENTS, "summary", "playground-losses", "playground-sp"]:
        assert text.count(f"<!-- table {name} -->") == 1, name


def blocks(text):
    """The tutorial's tables by name: what stands between <!-- table NAME --> and <!-- end -->."""
    return dict(re.findall(r"<!-- table (\S+) -->\n(.*?)<!-- end -->", text, flags=re.S))


def test_the_tutorial_tables_hold_the_numbers_make_figures_saved():
    """Each experiment's tables are the ones make_figures.py renders from figures/results.json,
    and that file's runs are today's commands, every one."""
    results = json.loads((ROOT / make_figures.RESULTS).read_text())
    assert set(results) == set(make_figures.EXPERIMENTS)
    for name, experiment in make_figures.EXPERIMENTS.items():
        assert {label: r["command"] for label, r in results[name].items()} == experiment["runs"], name
        for label, r in results[name].items():  # made with today's defaults, too
            wanted = make_figures.settings_of(r["command"], place())
            del wanted["input"]
            assert make_figures.same_settings(r["settings"], wanted), f"{name}, {label}: run with other settings than today's"
    found, shown = make_figures.tables(results), blocks(read("tutorial.md"))
    assert set(found) == {*make_figures.EXPERIMENTS, "summary"}
    for name in found:
        assert shown[name] == found[name], f"tutorial.md's table {name} is not results.json's"


def test_every_finding_compares_two_runs_of_its_experiment():
    """Each finding names two different runs, a metric the tables know and a rule; where it
    quotes the report's two numbers, they obey its rule (which guards the a / b order)."""
    outs = [argv[argv.index("--out") + 1] for argv in map(shlex.split, set(experiment_commands()))]
    assert len(set(outs)) == len(outs), "two commands share an --out folder"
    for name, experiment in make_figures.EXPERIMENTS.items():
        for words, theirs, metric, a, op, b in experiment["report"]:
            assert a in experiment["runs"] and b in experiment["runs"] and a != b, (name, words)
            assert metric in make_figures.METRIC_NAMES and op in "<>~", (name, words)
            numbers = re.fullmatch(r"([\d.]+) / ([\d.]+)", theirs)
            assert numbers or theirs.startswith("("), (name, words)
            if numbers:
                assert make_figures.verdict([float(numbers[1])], op, [float(numbers[2])]) == "agrees", (name, words)


def test_a_finding_is_decided_only_where_the_seeds_ranges_part(monkeypatch):
    """The verdict column and the summary's counts: a below (above) b agrees, or disagrees, only
    where the two runs' ranges over the seeds do not overlap; "about as well" agrees where they
    overlap or the medians are within a factor 1.5."""
    def run(*chamfers):
        return dict(command="", seeds={str(i): dict(chamfer=c, components=1) for i, c in enumerate(chamfers)})
    runs = {"a": run(1.0, 1.1, 1.2), "b": run(1.3, 2.0, 2.5), "c": run(1.15, 3.0, 4.0), "d": run(1.5, 1.6, 1.7)}
    findings = [("x", "", "chamfer", "a", "<", "b"), ("y", "", "chamfer", "a", ">", "b"),
                ("z", "", "chamfer", "a", "<", "c"), ("w", "", "chamfer", "a", "~", "b"),
                ("v", "", "chamfer", "a", "~", "c"), ("u", "", "chamfer", "d", "~", "a"),
                ("t", "", "components", "a", "<", "b")]
    rows = make_figures.report_table(findings, runs).splitlines()[2:]
    assert [row.rstrip(" |").rsplit("| ", 1)[1] for row in rows] == [
        "agrees", "disagrees", "within seed variation", "disagrees", "agrees", "agrees", "within seed variation"]
    assert "| 1.1 (1-1.2) / 2 (1.3-2.5) |" in rows[0] and "| 1 / 1 |" in rows[6]
    monkeypatch.setattr(make_figures, "EXPERIMENTS", {"e": dict(title="t", runs=runs, report=findings)})
    assert make_figures.summary_table({"e": runs}).splitlines()[2:] == ["| t | 7 | 3 | 2 | 2 |", "| all | 7 | 3 | 2 | 2 |"]


def test_a_run_at_several_seeds_is_current_only_once_every_seed_and_its_input_stamp_are(tmp_path):
    """make_figures reuses a --seeds run only when each seed's run is complete with today's
    settings (its seed among them) and the stamp of its input, written last, matches the input."""
    q = make_figures.Place(tmp_path, tmp_path / "data")
    q.data.mkdir()
    shutil.copy(ROOT / "shapes/torus.xyz", q.data / "t.xyz")
    command = "python sp_sdf.py $DATA/t.xyz --seeds 0,1 --out out/tutorial/t"
    folders = make_figures.seed_folders(command, q)
    assert folders == {seed: tmp_path / f"out/tutorial/t/seed{seed}" for seed in (0, 1)}
    wanted = make_figures.settings_of(command, q)

    def complete(folder, **change):  # seed `folder`'s run, with its settings changed by `change`
        folders[folder].mkdir(parents=True, exist_ok=True)
        (folders[folder] / "settings.json").write_text(json.dumps({**wanted, "seed": folder, **change}))
        for name in ("metrics.json", "mesh.ply"):
            (folders[folder] / name).write_text("{}")
    complete(0)
    assert not make_figures.is_current(command, q)  # seed 1 has not run
    complete(1, seed=0)
    assert not make_figures.is_current(command, q)  # seed 1's folder holds another seed's run
    complete(1)
    assert not make_figures.is_current(command, q)  # no stamp yet
    stamp = tmp_path / "out/tutorial/t" / make_figures.INPUT_STAMP
    stamp.write_text(hashlib.sha256((ROOT / "shapes/torus.xyz").read_bytes()).hexdigest())
    assert make_figures.is_current(command, q)
    os.utime(q.data / "t.xyz")  # the same input, copied again later: still current
    assert make_figures.is_current(command, q)
    with open(q.data / "t.xyz", "a") as f:
        f.write("0 0 0 0 0 1\n")
    assert not make_figures.is_current(command, q)  # an input that changed
    shutil.copy(ROOT / "shapes/torus.xyz", q.data / "t.xyz")
    complete(1, iters=7)
    assert not make_figures.is_current(command, q)
    default = dataclasses.asdict(sp_sdf.Settings())
    older = {k: v for k, v in default.items() if k != "samples"}  # before the knob --samples was added
    assert make_figures.same_settings(older, default)  # it changes nothing at its default
    assert not make_figures.same_settings(older, dict(default, samples=7))
    assert not make_figures.same_settings(dict(default, gone=1), default)  # a knob since removed


def test_make_figures_skips_what_the_data_folder_lacks(tmp_path, capsys):
    make_figures.main(["--only", "noisy", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert f"skipped noisy: {tmp_path / 'none' / 'stanford-bunny.obj'} not found" in out
    assert out.endswith("nothing to run\n")
    assert (tmp_path / "o" / "tutorial.md").read_text() == read("tutorial.md")  # nothing filled in


def test_quick_needs_an_output_folder():
    with pytest.raises(sp_sdf.UserError, match="--quick writes into --out only"):
        make_figures.parse_args(["--quick"])
    with pytest.raises(sp_sdf.UserError, match="--jobs must be >= 1, got 0"):
        make_figures.parse_args(["--jobs", "0"])


@pytest.mark.slow
def test_make_figures_quick_runs_every_experiment(tmp_path):
    """--quick, on stand-ins for the report's meshes: every run, figure and table is made in
    --out, from the numbers of its results.json, and the repository's tutorial is untouched."""
    import trimesh
    data = tmp_path / "data"
    data.mkdir()
    for name in {m for experiment in make_figures.EXPERIMENTS for m in make_figures.meshes_of(experiment)}:
        trimesh.creation.icosphere(2).export(data / name)
    shipped = [ROOT / "tutorial.md", ROOT / make_figures.RESULTS, *sorted((ROOT / "figures").glob("*.png"))]
    before = [p.read_bytes() for p in shipped]
    # a process of its own, as a user runs it: the runs' processes import it by its path
    done = subprocess.run([sys.executable, "figures/make_figures.py", "--quick", "--data", str(data),
                           "--out", str(tmp_path / "q")], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert [p.read_bytes() for p in shipped] == before
    results = json.loads((tmp_path / "q" / make_figures.RESULTS).read_text())
    assert set(results) == set(make_figures.EXPERIMENTS)
    shown = blocks((tmp_path / "q" / "tutorial.md").read_text())
    q = make_figures.Place(tmp_path / "q", data)
    for name, markdown in make_figures.tables(results).items():
        assert shown[name] == markdown
    for name, experiment in make_figures.EXPERIMENTS.items():
        findings = len(experiment["report"])  # a blank line and a header of 2 before them
        assert len(shown[name].splitlines()) == 2 + len(experiment["runs"]) + (findings and 3 + findings)
        assert q.figure(name).stat().st_size > 10_000, name
    assert {"playground-losses", "playground-sp"} <= set(shown)


def test_the_untrained_fields_value_at_the_centre_is_the_tutorials():
    """Section 7 quotes f(0) of the untrained default field at seeds 0-2, and seed 0's for the cage."""
    values = []
    for seed in range(3):
        torch.manual_seed(seed)  # as training() does before it makes the field
        values.append(sp_sdf.make_field(sp_sdf.Settings())(torch.zeros(1, 3)).item())
    text = " ".join(read("tutorial.md").split())
    assert f"f(0) is {min(values):+.3f} to {max(values):+.3f} at seeds 0-2" in text
    assert f"f(0) = {values[0]:+.3f} at seed 0" in text


@pytest.mark.parametrize("needs, experiment", [("torus-default", "defaults"), ("cage-default-eik5", "heat")])
def test_the_tutorial_quotes_what_its_snippets_print(needs, experiment, capsys, monkeypatch):
    """Each number a snippet prints is in the tutorial's text (a trained fields' snippet needs
    today's runs of its experiment in out/tutorial/, made by make_figures.py)."""
    snippet = next(s for s in code_blocks("tutorial.md", "python") if needs in s)
    runs = make_figures.EXPERIMENTS[experiment]["runs"].values()
    if not all(make_figures.is_current(c, place()) for c in runs):
        pytest.skip(f"today's runs of {experiment} are not in out/tutorial/")
    monkeypatch.chdir(ROOT)
    exec(snippet, {})
    printed = capsys.readouterr().out.split()[1::2]
    assert len(printed) >= 3
    prose = read("tutorial.md").replace(snippet, "")
    for number in printed:
        assert re.search(rf"(?<![\d.]){re.escape(number)}(?!\d)", prose), number
