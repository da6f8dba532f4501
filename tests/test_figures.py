"""Figures a reader takes in at a glance, checked on the artists, not on images:
one colour and one readable label per mechanism in every figure, error bars and the tick-code note
on Fig. 4, readable learning curves, GIF frame delays that match the requested rate, movie titles
that name HM and stiffness, and MP4 through imageio-ffmpeg without touching matplotlib's settings.
Synthetic case records (tests/test_scorecard.py's paper-like sweep, with three repeats) — no
simulation."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.container import ErrorbarContainer

from mubot_jax.physics.diagnostics import MECHANISMS
from mubot_jax.campaign import report
from mubot_jax.presentation import sweep_figures
from mubot_jax.presentation.animation import GIF_MAX_FPS, frame_plan, gif_durations, render, swim_title
from mubot_jax.presentation.style import (HM_COLOURS, MECHANISM_COLOURS, MECHANISM_LABELS, TICK_CODE_NOTE,
                                          mechanism_label)
from mubot_jax.study.sweep import read_case
from test_scorecard import diverged, paper_like

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def three_repeats(cases):
    """Each record with three repeats (final speeds best, −3 %, −6 %; learning curves) and the
    summary's mean and sd over them; one case diverged everywhere."""
    out = copy.deepcopy(cases)
    for c in out:
        best = c["summary"]["speed_cm_s"]
        speeds = [best, 0.97 * best, 0.94 * best]
        c["repeats"] = [{**copy.deepcopy(c["repeats"][0]), "repeat": i, "final_speed_cm_s": v, "best_gait": {},
                         "learning_curve": {"max_reward": list(np.linspace(0.2, 1.0, 8) * v / 100)}}
                        for i, v in enumerate(speeds)]
        c["summary"]["speed_cm_s_mean"] = float(np.mean(speeds))
        c["summary"]["speed_cm_s_std"] = float(np.std(speeds))
    bad = out[5]
    diverged(bad)
    for r in bad["repeats"]:
        r["final_speed_cm_s"] = None
        r["learning_curve"] = {"max_reward": [None] * 8}
    return out


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """The records, written and read back through read_case as the report reads them."""
    folder = tmp_path_factory.mktemp("sweep") / "cases"
    folder.mkdir()
    for c in three_repeats(paper_like()):
        (folder / f"{c['case']['name']}.json").write_text(json.dumps(c))
    return report.load_cases(folder.parent)


def legend_texts(fig):
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()] + list(fig.legends)
    return [t.get_text() for leg in legends for t in leg.get_texts()]


def bar_colours(ax):
    """{legend label: face colour} of the labelled bar groups of ``ax``."""
    return {c.get_label(): to_hex(c.patches[0].get_facecolor()) for c in ax.containers
            if not isinstance(c, ErrorbarContainer) and not c.get_label().startswith("_")}


def test_the_records_are_read_back(cases):
    assert len(cases) == 36 and all(len(c["repeats"]) == 3 for c in cases)


def test_one_colour_and_one_label_per_mechanism_in_every_figure(cases):
    fig6 = sweep_figures.fig6_thrust_torque(cases)
    seen = {}
    for ax in fig6.axes:
        for label, colour in bar_colours(ax).items():
            seen.setdefault(label, set()).add(colour)
    labels = {mechanism_label(m) for m in MECHANISMS} | {mechanism_label("spring")}
    assert labels <= set(seen)  # both rows labelled, in words
    for mech in (*MECHANISMS, "spring"):
        assert seen[mechanism_label(mech)] == {to_hex(MECHANISM_COLOURS[mech])}, mech  # drag: one colour in both rows
    assert len(set(MECHANISM_COLOURS.values())) == len(MECHANISM_COLOURS)


def test_fig7_tells_every_hm_apart_and_runs_noa_upwards(cases):
    """Each panel's lines differ in colour *and* line style, one per HM (the HM colours of Figs.
    4–5), and the panels run NoA 2, 4, 6 left to right as in Figs. 4–6 (all were drag-green, HM
    only as marker fill, and the panels ran 6, 4, 2)."""
    fig7 = sweep_figures.fig7_drag_distribution(cases)
    for ax in fig7.axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("HM-")]
        assert len(lines) == 4
        assert {ln.get_label(): to_hex(ln.get_color()) for ln in lines} == {h: to_hex(c) for h, c in HM_COLOURS.items()}
        assert len({ln.get_linestyle() for ln in lines}) == 4 and len({ln.get_marker() for ln in lines}) == 4
    rows = {}
    for ax in fig7.axes:
        rows.setdefault(round(ax.get_position().y0, 3), []).append(ax)
    for row in rows.values():
        titles = [ax.get_title() for ax in sorted(row, key=lambda a: a.get_position().x0)]
        assert [int(t.split(",")[0].split()[1]) for t in titles] == [2, 4, 6], titles


def test_fig5_legends_sit_above_the_bars(cases):
    """No legend covers a bar (the NoA 6 bars, on the right, were under the legend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = sweep_figures.fig5_wavelength(cases)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    for ax in fig.axes:
        box = ax.get_legend().get_window_extent(renderer)
        bars = [p.get_window_extent(renderer) for p in ax.patches if np.isfinite(p.get_height()) and p.get_height()]
        assert bars and not [b for b in bars if b.overlaps(box)]


@pytest.mark.parametrize("name", list(sweep_figures.FIGURES))
def test_legend_texts_are_words(cases, name):
    fig = sweep_figures.FIGURES[name](cases)
    texts = legend_texts(fig)
    assert texts and not [t for t in texts if "_" in t], texts
    assert all(ax.get_legend() for ax in fig.axes) or fig.legends  # a legend on every panel or the figure


def test_fig4_has_error_bars_over_repeats_and_explains_its_ticks(cases):
    fig = sweep_figures.fig4_speed(cases)
    texts = [t.get_text() for t in fig.texts]
    assert TICK_CODE_NOTE in texts and "HM number" in TICK_CODE_NOTE and "3M" in TICK_CODE_NOTE
    for ax in fig.axes:
        bars = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
        assert bars, "no error bars"
        assert len(ax.get_xticklabels()) == 36 and ax.get_xticklabels()[0].get_text() == "1H"
    # the cm/s panel: bar heights are the summary's mean, whiskers its sd, the diverged case NaN
    ax = fig.axes[0]
    heights = np.array([p.get_height() for c in ax.containers if not isinstance(c, ErrorbarContainer)
                        for p in c.patches])
    means = np.array([np.nan if c["summary"]["speed_cm_s_mean"] is None else c["summary"]["speed_cm_s_mean"]
                      for c in cases])
    np.testing.assert_allclose(np.sort(heights[np.isfinite(heights)]), np.sort(means[np.isfinite(means)]))
    assert np.isnan(heights).sum() == 1
    segs = [s for c in ax.containers if isinstance(c, ErrorbarContainer) for s in c.lines[2][0].get_segments()]
    spans = sorted(float(s[1, 1] - s[0, 1]) for s in map(np.asarray, segs)
                   if s.shape == (2, 2) and np.all(np.isfinite(s)))
    sds = sorted(2 * c["summary"]["speed_cm_s_std"] for c in cases if c["summary"]["speed_cm_s_std"] is not None)
    assert len(spans) == 35
    np.testing.assert_allclose(spans, sds, rtol=1e-9, atol=1e-12)
    assert any(t.get_text() == "each repeat" for t in ax.get_legend().get_texts())
    for f in (sweep_figures.fig5_wavelength(cases), sweep_figures.fig6_thrust_torque(cases)):
        assert TICK_CODE_NOTE in [t.get_text() for t in f.texts]


def test_learning_curves_can_be_read(cases):
    fig = sweep_figures.learning_curves_figure(cases)
    assert fig.legends and {"HM-1", "HM-4", "stiffness H (high)"} <= set(legend_texts(fig))
    assert len(fig.axes) == 3
    for ax in fig.axes:
        assert ax.get_xlabel() == "EPHE update" and "cm/s" in ax.get_ylabel() and ax.get_title().startswith("NoA")
        assert 1 <= len(ax.get_lines()) <= 12
        assert ax.collections  # the spread over repeats, shaded


def test_write_report_draws_every_figure(cases, tmp_path):
    (tmp_path / "cases").mkdir()
    for c in cases:
        (tmp_path / "cases" / f"{c['case']['name']}.json").write_text(json.dumps(c))
    res = report.write_report(tmp_path)
    assert res["figures"] == [*sweep_figures.FIGURES, "scorecard.png"]
    assert all((tmp_path / "figures" / f).stat().st_size > 0 for f in res["figures"])
    read_case(tmp_path / "cases" / f"{cases[0]['case']['name']}.json")


def tiny_swim(n=6, spacing=0.04):
    """n samples of a 2-joint chain drifting along x (t, points (T, NoA+3, 2), com (T, 2))."""
    t = np.arange(n) * spacing
    points = np.zeros((n, 5, 2))
    points[:, :, 0] = np.linspace(0.0, 0.1, 5) + 0.02 * t[:, None]
    points[:, :, 1] = 0.005 * np.sin(np.arange(n))[:, None] * np.linspace(0, 1, 5)
    return t, points, points.mean(axis=1)


def gif_delays(path):
    from PIL import Image

    with Image.open(path) as im:
        out = []
        for i in range(im.n_frames):
            im.seek(i)
            out.append(im.info["duration"])
    return out


@pytest.mark.parametrize("spacing", [0.04 * (1 - 1e-12), 0.04, 0.02, 1 / 30])
def test_gif_frames_last_as_long_as_the_rate_says(tmp_path, spacing):
    """Default (real-time) rate: each delay within GIF's 10 ms of 1000/fps, and the running time
    within 5 ms of n/fps (before: 1/0.039999… s = 25.0000…1 fps gave 30-ms frames, 1.33× fast)."""
    t, points, com = tiny_swim(spacing=spacing)
    path = render(t, points, com, str(tmp_path / "s.gif"), progress=False, dpi=20)
    delays = gif_delays(path)
    fps = 1 / spacing
    assert len(delays) == len(t)
    assert all(d % 10 == 0 and abs(d - 1000 / fps) < 10 for d in delays), delays
    assert abs(sum(delays) - 1000 * len(t) / fps) <= 5 + 1e-9
    if abs(1000 / fps / 10 - round(1000 / fps / 10)) < 1e-6:
        assert set(delays) == {round(1000 / fps)}


def test_a_gif_faster_than_browsers_show_keeps_its_speed(tmp_path):
    t, points, com = tiny_swim(n=20, spacing=0.004)  # 250 samples/s of real time
    assert frame_plan(t, "a.gif") == (5, 50.0) and frame_plan(t, "a.mp4") == (3, 250 / 3)
    delays = gif_delays(render(t, points, com, str(tmp_path / "s.gif"), progress=False, dpi=20))
    assert delays == [20] * 4 and 1000 / GIF_MAX_FPS == 20
    assert gif_durations(4, 40) == [20, 30, 30, 20] and gif_durations(3, 25.0000001) == [40] * 3


def test_a_movie_is_written_through_the_atomic_write_of_io(tmp_path, monkeypatch):
    """A movie is written under io's temp naming (keeping the suffix the writer takes the format
    from) and renamed: an interrupted render's leftover is a temp file clear_stale_temp_files
    clears, and a failed render leaves nothing."""
    import os
    import time

    from mubot_jax import io
    from mubot_jax.presentation import animation

    seen = []

    def spy(path, write):
        io.atomic_write_with(path, lambda tmp: (seen.append(tmp), write(tmp)))

    monkeypatch.setattr(animation, "atomic_write_with", spy)
    t, points, com = tiny_swim()
    render(t, points, com, str(tmp_path / "s.gif"), progress=False, dpi=20)
    (tmp,) = seen
    assert Path(tmp).parent == tmp_path and tmp.endswith(".tmp.gif") and io.is_temp_file(tmp)
    assert [p.name for p in tmp_path.iterdir()] == ["s.gif"] and gif_delays(tmp_path / "s.gif")
    # what a render killed mid-write leaves: cleared once older than a live write can be
    left = Path(tmp)
    left.write_bytes(b"GIF89a")
    old = time.time() - 10 * io.STALE_TEMP_S
    os.utime(left, (old, old))
    assert io.clear_stale_temp_files(tmp_path) == [left] and not left.exists()
    # a render that fails (here: interrupted while the writer finishes) leaves neither file
    real_writer = animation.movie_writer

    def interrupted_writer(path, fps):
        w = real_writer(path, fps)

        def finish():
            Path(w.outfile).write_bytes(b"GIF8")
            raise KeyboardInterrupt

        w.finish = finish
        return w

    monkeypatch.setattr(animation, "movie_writer", interrupted_writer)
    with pytest.raises(KeyboardInterrupt):
        render(t, points, com, str(tmp_path / "t.gif"), progress=False, dpi=20)
    assert [p.name for p in tmp_path.iterdir()] == ["s.gif"]


def test_one_number_format_for_every_table():
    from mubot_jax.presentation.style import format_number

    assert format_number(1.23456) == "1.23" and format_number(0.0123456, 2) == "0.012" and format_number(7) == "7"
    assert format_number(None) == format_number(float("nan")) == format_number(np.float64("inf")) == "–"
    # what counts as no number: a Python float's NaN/inf (default), numpy's too, or none
    assert format_number(np.float32("nan")) == "nan" and format_number(np.float32("nan"), nonfinite="any") == "–"
    assert format_number(float("inf"), nonfinite="show") == "inf" and format_number(None, nonfinite="show") == "–"
    assert format_number(None, missing="—") == "—"
    with pytest.raises(ValueError, match="nonfinite"):
        format_number(1.0, nonfinite="drop")


def test_the_movie_title_names_hm_and_stiffness(tmp_path, capsys, monkeypatch):
    import mubot_jax as mj
    from mubot_jax.commands import animate as animate_cmd
    from mubot_jax.presentation.animation import model_labels

    assert swim_title(4, "HM-3", "M", 2.0) == "μBot NoA 4, HM-3, stiffness M, f = 2 Hz"
    assert "custom" in swim_title(4, "", "", 2.0)
    assert model_labels(mj.make_model(4, "M", "HM-2")) == ("HM-2", "M")
    # the command, from an npz written by `simulate --out` (its title caught at render)
    t, points, com = tiny_swim()
    np.savez(tmp_path / "s.npz", t=t, points=points, com=com, noa=np.int64(2), frequency=np.float64(2.0),
             amplitude=np.ones(2), phase=np.zeros(1), speed_m_s=np.float64(0.01), body_length_m=np.float64(0.1),
             hm=np.str_("HM-3"), stiffness_label=np.str_("L"))
    titles = []
    monkeypatch.setattr("mubot_jax.presentation.animation.render", lambda *a, **k: titles.append(k["title"]))
    from mubot_jax.cli import main

    assert main(["animate", "--from-npz", str(tmp_path / "s.npz"), "--out", str(tmp_path / "s.gif"),
                 "--no-progress"]) == 0
    assert titles and "HM-3" in titles[0] and "stiffness L" in titles[0] and "NoA 2" in titles[0]
    assert animate_cmd  # imported: the command module builds the title


def test_mp4_through_imageio_ffmpeg_leaves_matplotlib_settings_alone(tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    from mubot_jax.presentation import animation

    monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg on PATH
    before = matplotlib.rcParams["animation.ffmpeg_path"]
    assert animation.ffmpeg_path() is not None
    t, points, com = tiny_swim()
    path = render(t, points, com, str(tmp_path / "s.mp4"), fps=10, progress=False, dpi=40)
    assert Path(path).stat().st_size > 0 and matplotlib.rcParams["animation.ffmpeg_path"] == before


def test_mp4_without_any_ffmpeg_is_one_line(tmp_path, monkeypatch):
    import builtins

    from mubot_jax.presentation import animation

    monkeypatch.setenv("PATH", str(tmp_path))
    real_import = builtins.__import__

    def no_imageio(name, *a, **k):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_imageio)
    with pytest.raises(ValueError, match="ffmpeg") as err:
        animation.movie_writer(str(tmp_path / "a.mp4"), 25)
    assert "\n" not in str(err.value) and "mubot-jax[movie]" in str(err.value)


def test_notebooks_take_colours_and_labels_from_the_style_and_store_no_xla_banners():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        src = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        out = json.dumps([c.get("outputs", []) for c in cells])
        assert "Very slow compile" not in out and "E external/xla" not in out, path.name
        assert "MECH_COLOURS = {" not in src, path.name  # no private palette
        if "MECHANISMS" in src:
            assert "MECHANISM_COLOURS" in src and "mechanism_label" in src, path.name
    assert set(MECHANISM_LABELS) >= set(MECHANISMS)
