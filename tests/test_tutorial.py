"""tutorial.md and README.md against the code: every picture they show exists and is
small, every function the tutorial cites exists, every command they give parses with
today's command line, and the tutorial shows every command figures/make_figures.py runs."""
import importlib.util
import re
import shlex

import pytest

import playground2d
import quality
import sp_sdf
from conftest import ROOT

spec = importlib.util.spec_from_file_location("make_figures", ROOT / "figures" / "make_figures.py")
make_figures = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_figures)

DOCS = ("tutorial.md", "README.md")


def read(doc):
    return (ROOT / doc).read_text()


def commands(doc):
    """The `python ...` command lines inside the doc's code blocks, comments dropped."""
    blocks = re.findall(r"```\n(.*?)```", read(doc), flags=re.S)
    lines = [part.strip() for block in blocks for line in block.splitlines() for part in line.split("&&")]
    return [shlex.split(line, comments=True) for line in lines if line.startswith("python ")]


@pytest.mark.parametrize("doc", DOCS)
def test_every_picture_exists_and_is_small(doc):
    paths = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", read(doc))
    assert paths
    for path in paths:
        assert (ROOT / path).is_file(), f"{doc} shows {path}, which does not exist"
        assert path.startswith("figures/") and path.endswith(".png"), path
        assert (ROOT / path).stat().st_size < 300_000, f"{path} is over 300 KB"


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
               "figures/make_figures.py": make_figures.parse_args, "tests/quality.py": quality.parse_args}
    for argv in found:
        if argv[1] == "-m" or argv[1] == "tests/bench.py":  # pytest; the benchmark has no options
            continue
        assert argv[1] in parsers, f"{doc}: unknown script in {shlex.join(argv)}"
        try:
            parsed = parsers[argv[1]](argv[2:])
        except sp_sdf.UserError as e:
            pytest.fail(f"{doc}: {shlex.join(argv)}: {e}")
        if argv[1] == "sp_sdf.py" and parsed[1].startswith("shapes/"):
            assert (ROOT / parsed[1]).is_file(), f"{doc}: {shlex.join(argv)}: no {parsed[1]}"


def test_the_tutorial_shows_every_command_that_made_its_numbers():
    shown = {shlex.join(argv) for argv in commands("tutorial.md")}
    ran = [c for runs in make_figures.EXPERIMENTS.values() for c in runs.values()]
    for command in ran + [make_figures.PLAYGROUND]:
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
    for name in [*make_figures.EXPERIMENTS, "playground-losses", "playground-sp"]:
        assert text.count(f"<!-- table {name} -->") == 1, name
