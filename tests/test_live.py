"""playground2d.py --live, driven without a screen: matplotlib's Agg backend, its buttons pressed with
mouse events, the training advanced by calling tick() where a window's timer would."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backend_bases import MouseEvent
from matplotlib.backends.backend_agg import FigureCanvasAgg

import playground2d as pg

ROOT = Path(__file__).resolve().parents[1]
Settings = pg.sp_sdf.Settings


@pytest.fixture(scope="module")
def window():
    pg.sp_sdf.pyplot()  # Agg
    with pytest.MonkeyPatch.context() as patch:
        # a window draws when idle, after the callbacks; Agg would draw at once at every change: skip
        # those (the tests that look at the picture draw it)
        patch.setattr(FigureCanvasAgg, "draw_idle", lambda self, *args, **kw: None)
        v = pg.LiveView()
        yield v
    pg.sp_sdf.pyplot().close(v.fig)


@pytest.fixture
def view(window):
    """The one window, as Reset leaves it."""
    click(window, "Reset")
    window.REFRESH = pg.LiveView.REFRESH
    return window


def click(view, name):
    """Press and release the mouse on the middle of a button, as a user does."""
    x, y = view.buttons[name].ax.transAxes.transform((0.5, 0.5))
    for kind in ("button_press_event", "button_release_event"):
        view.fig.canvas.callbacks.process(kind, MouseEvent(kind, view.fig.canvas, x, y, button=1))


def choose(view, radio, value):
    labels = [label.get_text() for label in view.radios[radio].labels]
    view.radios[radio].set_active(labels.index(value))


def set_controls(view, radios, boxes):
    """Pick the radio buttons' values, then type the boxes' texts."""
    for radio, value in radios.items():
        choose(view, radio, value)
    for name, text in boxes.items():
        view.boxes[name].set_val(text)


def run_to_end(view):
    for _ in range(10_000):
        if not view.running:
            return
        view.tick()
    raise AssertionError("the fit did not end")


def test_start_fits_with_exactly_the_controls_settings(view):
    set_controls(view, dict(shape="comb", loss="siren-heat", noise="constant"),
                 dict(w_eikonal="3", alpha="0.05", sp_frac="0.4", iters="30", seed="3"))
    click(view, "Start")
    assert view.running
    run_to_end(view)
    assert len(view.log) == 30 and view.status.get_text().startswith("done: 30 steps")
    # the playground's own non-interactive fit with those settings: the same field, bit for bit
    s = Settings(**{**pg.SMALL_2D, "loss": "siren-heat", "noise": "constant", "w_eikonal": 3.0,
                    "alpha": 0.05, "sp_frac": 0.4, "iters": 30, "seed": 3})
    want = pg.field_on_grid(pg.fit_2d("comb", s))
    assert np.array_equal(pg.field_on_grid(view.field), want)
    assert [r["alpha"] for r in view.log] == [pg.sp_sdf.sp_alpha(i, s) for i in range(30)]
    view.fig.canvas.draw()
    image = np.asarray(view.fig.canvas.buffer_rgba())[..., :3]
    assert image.shape[:2] == (750, 1300) and image.std() > 30  # drawn, not blank


def test_the_line_mode_fits_fig_1_and_marks_the_wrong_signs(view):
    set_controls(view, dict(shape="line", noise="none"), dict(iters="40", seed="2"))
    click(view, "Start")
    run_to_end(view)
    s = Settings(**{**pg.LINE, "loss": "siren", "noise": "none", "iters": 40, "seed": 2})
    want = pg.fit_line(s, [2])[0]
    assert np.array_equal(pg.line_values(view.field), want)
    marked = [line for line in view.ax_field.lines if line.get_label() == "wrong sign"][0]
    sdf = np.abs(pg.LINE_X) - 1
    away = np.abs(sdf) > 0.05
    truth = pg.LINE_X[away & (np.sign(want) != np.sign(sdf))]  # computed here, not by wrong_sign()
    assert np.array_equal(marked.get_xdata(), truth)
    view.fig.canvas.draw()


def test_stop_halts_the_fit_and_leaves_the_picture(view):
    view.boxes["iters"].set_val("200")
    view.REFRESH = 0.0  # one step a tick
    click(view, "Start")
    view.tick()
    view.tick()
    click(view, "Stop")
    steps, title = len(view.log), view.ax_loss.get_title()
    assert not view.running and steps == 2 and view.status.get_text() == "stopped at step 2"
    view.tick()
    assert len(view.log) == steps and view.ax_loss.get_title() == title == "loss terms, step 2"


def test_reset_restores_the_defaults(view):
    set_controls(view, dict(shape="rings", loss="hotspot"), dict(w_heat="7", iters="20"))
    click(view, "Start")
    view.tick()
    click(view, "Reset")
    assert not view.running
    assert {name: view.radios[name].value_selected for name in ("shape", "loss", "noise")} == dict(
        shape="star", loss="siren", noise="exp")
    siren, exp = pg.sp_sdf.LOSS_PRESETS["siren"], pg.sp_sdf.SCHEDULES["exp"]
    want = {**{k: siren[k] for k in ("w_surface", "w_normal", "w_eikonal", "w_offsurface", "w_heat")},
            "alpha": exp["alpha"], "sp_frac": exp["sp_frac"], "iters": 500, "seed": 0}
    assert {name: float(box.text) for name, box in view.boxes.items()} == want


def test_choosing_a_loss_or_schedule_shows_its_weights(view):
    choose(view, "loss", "hotspot")
    assert float(view.boxes["w_surface"].text) == 350 and float(view.boxes["w_normal"].text) == 0
    choose(view, "noise", "sine")
    assert float(view.boxes["alpha"].text) == 0.4


@pytest.mark.parametrize("box,text,words", [
    ("w_eikonal", "abc", "w-eikonal: 'abc' is not a number"),
    ("iters", "2.5", "iters: '2.5' is not an integer"),
    ("w_eikonal", "-1", "--w-eikonal must be >= 0, got -1"), ("sp_frac", "2", "--sp-frac must be <= 1"),
    ("seed", "-3", "--seed must be >= 0"), ("alpha", "nan", "--alpha must be a finite number"),
])
def test_a_bad_value_is_refused_in_the_view(view, box, text, words):
    view.boxes[box].set_val(text)
    click(view, "Start")
    assert not view.running and view.field is None
    assert view.status.get_text().startswith("error: ") and words in view.status.get_text()


@pytest.mark.slow
@pytest.mark.skipif(sys.platform == "darwin", reason="macOS opens windows without a display variable")
def test_live_without_a_display_ends_in_one_error_line():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    r = subprocess.run([sys.executable, str(ROOT / "playground2d.py"), "--live"], capture_output=True,
                       text=True, env=env)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --live: no window can open here")


def test_a_click_draws_the_figure_once_at_most(view, monkeypatch):
    """matplotlib's TextBox draws the figure at every click outside it: nine boxes, nine draws."""
    draws = []
    monkeypatch.setattr(FigureCanvasAgg, "draw", lambda self, *args, **kw: draws.append(1))
    monkeypatch.setattr(FigureCanvasAgg, "draw_idle", lambda self, *args, **kw: draws.append(1))
    click(view, "Stop")
    assert len(draws) <= 1
