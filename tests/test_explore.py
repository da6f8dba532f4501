"""`mubot-jax explore`: the grid syntax, the sweep as a preset of it, resume, per-point caps, the CLI."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mubot_jax.study import grid as G

#: the smoke protocol (no refinement: these tests are of the grid and the engine's EPHE, and each
#: refinement would compile a gradient; tests/test_certified.py tests the refinement in a study)
QUICK = dict(repeats=2, updates=2, rollouts=8, elite=4, duration=1.0, window=0.5, refine=False)


# ---- the grid syntax (no JAX needed) -------------------------------------------------------------


def test_ranges_lists_and_labels():
    name, v = G.parse_axis("stiffness=0.015625:0.125:15")
    assert name == "stiffness" and len(v) == 15 and v[0] == 0.015625 and v[-1] == 0.125
    assert np.allclose(np.diff(v), 0.125 / 16)  # steps of H/8
    assert G.parse_axis("cd=0.5:4:4:log")[1] == pytest.approx((0.5, 1.0, 2.0, 4.0))
    assert G.parse_axis("noa=2,4,6") == ("noa", (2, 4, 6))
    assert G.parse_axis("hm=3,HM-4") == ("hm", ("HM-3", "HM-4"))
    assert G.parse_axis("stiffness=h,M,0.1") == ("stiffness", ("H", "M", 0.1))
    assert G.parse_axis("fin-ratio=1") == ("fin_ratio", (1.0,))
    assert G.parse_axis("cap=2:2:1") == ("cap", (2.0,))
    # the flags' words name the same axes (one vocabulary with --amplitude-max, --fin-stiffness-ratio)
    assert G.parse_axis("amplitude-max=2,2.5") == G.parse_axis("cap=2,2.5")
    assert G.parse_axis("fin_stiffness_ratio=1") == ("fin_ratio", (1.0,))
    assert G.parse_axis("aspect_ratio=3") == ("ar", (3.0,))
    with pytest.raises(ValueError, match="amplitude_max for cap"):
        G.parse_axis("amplitude=2")


def test_the_accepted_ranges_hold_every_value_the_docs_and_presets_use():
    """The ranges refuse only the absurd: every preset, the docs' examples and Table I's values are in."""
    for specs in G.PRESETS.values():
        G.parse_grid(specs)
    for spec in ("stiffness=0.02:0.12:6", "fin_ratio=1:8:4:log", "cd=0.5:4:6:log", "stiffness=0.015625:0.125:6:log",
                 "cap=1.5,2.49", "ca=0,1", "cp=0,0.5,1", "cf=0.06", "resistance=8,10,20", "ar=2,3"):
        G.parse_axis(spec)
    from mubot_jax.commands.arguments import VOLTAGE_CAP_RANGE

    assert G.RANGES["cap"] == VOLTAGE_CAP_RANGE  # calibrate --grid takes the caps explore's cap axis takes


def test_default_grid_is_the_stiffness_study_the_paper_asked_for():
    grid = dict(G.parse_grid(G.DEFAULT_GRID_SPECS))
    k = np.array(grid["stiffness"])
    H = G.STIFFNESS_LABELS_NMM["H"]
    assert len(k) >= 12 and k.min() == pytest.approx(0.25 * H) and k.max() == pytest.approx(2 * H)
    for label, value in G.STIFFNESS_LABELS_NMM.items():  # the paper's three samples are among them
        assert np.any(k == value), label
    assert grid["noa"] == (2, 4, 6) and grid["hm"] == ("HM-3", "HM-4")
    assert G.grid_size(tuple(grid.items())) == 15 * 3 * 2


@pytest.mark.parametrize("spec, words", [
    ("foo=1", "unknown grid parameter"),
    ("stiffness", "NAME=VALUES"),
    ("stiffness=", "no values"),
    ("stiffness=0.1:0.01:3", "empty or inverted"),
    ("stiffness=0.1:0.1:3", "empty or inverted"),
    ("stiffness=0.1:0.2:0", "count must be"),
    ("stiffness=0.1:0.2:x", "not an integer"),
    ("stiffness=0.1:0.2:3:lin", "start:stop:count"),
    ("cd=0:1:3:log", "log range needs start > 0"),
    ("noa=2:6:3", "noa and hm take lists"),
    ("noa=0", "integer in 1..32"),
    ("noa=2.5", "integer in 1..32"),
    ("hm=5", "not one of"),
    ("cd=-1", "must be in 0..2250"),
    ("resistance=0", "must be in 0.01..10000 ohm"),
    # physically absurd values, refused with the accepted range (a factor 1000 either side of the
    # paper's values) instead of compiling and swimming every rollout to NaN
    ("stiffness=1e30", "must be in 3.125e-05..62.5 N·mm/rad"),
    ("stiffness=0.01:1e30:3", "must be in 3.125e-05..62.5 N·mm/rad"),
    ("cd=1e308", "must be in 0..2250"),
    ("cap=1e6", f"must be in {G.format_range('cap')}"),
    ("resistance=1e-9", "must be in 0.01..10000 ohm"),
    ("fin_ratio=1e9", "must be in 0.005..5000"),
    ("ar=1e-9", "must be in 0.002..2000"),
    ("stiffness=nan", "finite"),
    ("stiffness=H,0.0625", "K̂b twice"),
    ("cd=1,1", "repeated"),
    ("cd=1,,2", "empty value"),
])
def test_bad_axes_are_refused_with_one_line(spec, words):
    with pytest.raises(ValueError, match=words) as exc:
        G.parse_axis(spec)
    assert "\n" not in str(exc.value)


def test_an_axis_twice_is_refused():
    with pytest.raises(ValueError, match="more than once"):
        G.parse_grid(["noa=2", "noa=4"])


# ---- the engine: the sweep is a preset of explore --------------------------------------------------


def test_table_one_grid_gives_the_sweeps_numbers(tmp_path):
    """Explore over (NoA 2) × (H, L) × (HM-2, HM-4) is the sweep of those cases: same models, same
    PRNG streams, same batched updates — the checkpoints and speeds agree bit for bit."""
    from mubot_jax.study.explore import ExploreSettings, load_points, run_explore
    from mubot_jax.study.sweep import SweepSettings, read_case, run_sweep

    sweep = SweepSettings(noa=(2,), stiffness=("H", "L"), hm=("HM-2", "HM-4"), **QUICK)
    run_sweep(sweep, tmp_path / "sweep", progress=False, log=None)
    ex = ExploreSettings(grid=("noa=2", "stiffness=H,L", "hm=2,4"), **QUICK)
    run_explore(ex, tmp_path / "explore", progress=False, log=None)
    a = np.load(tmp_path / "sweep" / "checkpoints" / "noa2.npz")
    b = np.load(tmp_path / "explore" / "checkpoints" / "noa2.npz")
    for k in a.files:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    points = {r["point"]["name"]: r for r in load_points(tmp_path / "explore")}
    for s in ("H", "L"):
        for h in ("HM-2", "HM-4"):
            case = read_case(tmp_path / "sweep" / "cases" / f"noa2_{s}_{h}.json")
            p = points[f"noa2_stiffness-{s}_hm-{h}"]
            assert [r["final_speed_m_s"] for r in p["repeats"]] == [r["final_speed_m_s"] for r in case["repeats"]]
            assert p["repeats"][0]["analysis"]["thrust_total_N"] == case["repeats"][0]["analysis"]["thrust_total_N"]


def test_resume_is_bit_identical_and_rows_are_tidy(tmp_path):
    """Interrupted after one update and rerun, a two-axis study gives the bytes of an uninterrupted
    run; results.csv has one row per point and repeat with every parameter in its own column."""
    from mubot_jax.study.explore import ExploreSettings, run_explore

    s = ExploreSettings(grid=("noa=2", "stiffness=0.03,0.06", "cap=1.5,2.49"), **QUICK)
    whole = run_explore(s, tmp_path / "whole", progress=False, log=None)
    part = run_explore(s, tmp_path / "part", progress=False, log=None, stop_after_updates=1)
    assert whole["complete"] and not part["complete"]
    again = run_explore(s, tmp_path / "part", progress=False, log=None)
    assert again["complete"] and again["rollouts"] == 1 * 4 * 2 * 8  # only the missing update ran
    for f in ("results.csv", "results.json", "checkpoints/noa2.npz"):
        assert (tmp_path / "whole" / f).read_bytes() == (tmp_path / "part" / f).read_bytes(), f
    rows = list(csv.DictReader((tmp_path / "whole" / "results.csv").open()))
    assert len(rows) == 4 * 2
    assert {(r["stiffness_k_hat_Nmm_per_rad"], r["amplitude_max_V"]) for r in rows} == \
        {(k, c) for k in ("0.03", "0.06") for c in ("1.5", "2.49")}
    for r in rows:  # the per-point voltage cap is the bound of that point's gaits
        cap = float(r["amplitude_max_V"])
        amps = [float(r[f"amplitude_V_{j}"]) for j in (1, 2)]
        assert all(0 < a < cap for a in amps)
        assert float(r["fin_stiffness_ratio"]) == 5.0 and r["hm"] == "HM-4" and r["noa"] == "2"
    assert sum(int(r["best_repeat"]) for r in rows) == 4  # one best repeat per point
    # a finished folder is not recomputed
    assert run_explore(s, tmp_path / "whole", progress=False, log=None)["rollouts"] == 0


def test_amplitude_scale_is_ephe_with_that_cap():
    """A per-search voltage cap is the one-cap map with the cap scaled (Eq. 15 is linear in it)."""
    import jax
    from mubot_jax.optimise import ephe

    z = jax.random.normal(jax.random.PRNGKey(3), (3, 5, 6))
    base = ephe.EPHEConfig(noa=3, amplitude_max=2.49)
    scales = np.array([0.5, 1.0, 1.3])
    got = np.asarray(ephe.scale_amplitudes(ephe.to_gait_vector(z, base), scales, 3))
    for i, s in enumerate(scales):
        want = np.asarray(ephe.to_gait_vector(z[i], ephe.EPHEConfig(noa=3, amplitude_max=2.49 * s)))
        np.testing.assert_allclose(got[i], want, rtol=1e-12)
    with pytest.raises(ValueError, match="one per search"):
        ephe.scale_amplitudes(ephe.to_gait_vector(z, base), scales[:2], 3)


def test_streams_common_along_continuous_axes_and_table_one_codes_kept():
    from mubot_jax.study.explore import ExploreSettings

    s = ExploreSettings(grid=("noa=2", "stiffness=H,L,0.03,0.05", "hm=3,4", "cd=1,2"), **QUICK)
    pts = {p.name: p.stream for p in s.points(2)}
    assert len(pts) == 16
    assert pts["noa2_stiffness-H_hm-HM-3_cd-1"] == 0 * 4 + 2 and pts["noa2_stiffness-L_hm-HM-4_cd-2"] == 2 * 4 + 3
    # numeric stiffness: one stream per HM whatever K̂b and C_d
    assert {pts[f"noa2_stiffness-{k}_hm-HM-3_cd-{c}"] for k in ("0.03", "0.05") for c in ("1", "2")} == {18}
    assert {pts[f"noa2_stiffness-{k}_hm-HM-4_cd-{c}"] for k in ("0.03", "0.05") for c in ("1", "2")} == {19}
    model = {p.name: p.model for p in s.points(2)}["noa2_stiffness-0.05_hm-HM-3_cd-2"]
    assert float(model.cd) == 2.0 and float(model.cp) == 0.5 and float(model.joint_stiffness) == pytest.approx(0.05e-3 * 16)


# ---- the command line --------------------------------------------------------------------------


@pytest.mark.parametrize("args, words, before_jax", [
    (["--grid", "foo=1"], "unknown grid parameter", True),
    (["--grid", "stiffness=0.2:0.1:4"], "inverted", True),
    (["--grid", "noa=2", "--preset", "sweep"], "give one", False),
    (["--grid", "noa=2", "--grid", "noa=4"], "more than once", False),
    (["--grid", "stiffness=0.01:0.2:1000", "--grid", "cd=0.1:5:1000"], "refused", False),
    (["--grid", "stiffness=1e30"], "must be in 3.125e-05..62.5 N·mm/rad", True),
    (["--grid", "noa=2", "--grid", "cd=1e308"], "must be in 0..2250", True),
    (["--grid", "cap=1e6"], f"must be in {G.format_range('cap')}", True),
])
def test_cli_refuses_bad_grids_with_one_line(args, words, before_jax, tmp_path):
    """Exit 2, one line, nothing written; a bad axis is refused while parsing, before JAX loads."""
    check = "assert 'jax' not in sys.modules, 'JAX loaded before the grid was checked'\n" if before_jax else ""
    code = ("import sys\nfrom mubot_jax.cli import main\ntry:\n    rc = main(sys.argv[1:])\n"
            "except SystemExit as e:\n    rc = e.code\n" + check + "sys.exit(rc)")
    p = subprocess.run([sys.executable, "-c", code, "explore", *args, "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert not (tmp_path / "x").exists()


def test_cli_quick_writes_results_figures_and_summary(tmp_path, capsys):
    from mubot_jax.cli import main

    out = tmp_path / "q"
    assert main(["explore", "--quick", "--no-progress", "--out", str(out)]) == 0
    assert "warning" not in capsys.readouterr().err  # no point diverged, none lacks a result
    for f in ("results.csv", "results.json", "summary.md", "figures/explore_lines.png", "settings.json"):
        assert (out / f).is_file(), f
    index = json.loads((out / "results.json").read_text())
    assert len(index["points"]) == 3 and all(math.isfinite(p["speed_cm_s"]) for p in index["points"])
    text = (out / "summary.md").read_text()
    assert "Fastest point" in text and text.count("| noa2_") == 3
    # a point record is a gait file: `simulate --gait` swims the point's robot at its recorded speed
    record = sorted((out / "points").glob("*.json"))[-1]
    doc = json.loads(record.read_text())
    capsys.readouterr()
    assert main(["simulate", "--gait", str(record)]) == 0
    said = capsys.readouterr().out
    assert f"explore point {doc['point']['name']}" in said
    speed = float([ln for ln in said.splitlines() if ln.startswith("speed:")][0].split()[1])
    assert speed == pytest.approx(doc["summary"]["speed_cm_s"], abs=5e-4)  # printed to 1e-3 cm/s
    # a finished folder is verified before it is served: results.json cut to one of its three points
    # (it was served as "already finished", and the summary showed one point) is re-derived
    good = (out / "results.json").read_bytes()
    (out / "results.json").write_text(json.dumps({**index, "points": index["points"][:1]}))
    capsys.readouterr()
    assert main(["explore", "--quick", "--no-progress", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "results.json" in err and "re-analysing" in err and (out / "results.json").read_bytes() == good


def test_the_result_counts_diverged_rollouts_per_point_over_its_repeats():
    """run_explore's and run_sweep's ``diverged``: name -> non-finite rewards summed over its
    repeats, records with none left out (the CLI's divergence warning reads it); ``no_result``: the
    records whose best speed is missing or not finite."""
    from mubot_jax.study.engine import failures

    def record(name, invalid, speed):
        return {"point": {"name": name}, "summary": {"speed_cm_s": speed},
                "repeats": [{"n_invalid": n} for n in invalid]}

    res = failures([record("a", (0, 0), 5.0), record("b", (3, 4), 4.0), record("c", (9,), None),
                    record("d", (0,), float("nan"))], "point")
    assert res["diverged"] == {"b": 7, "c": 9} and res["no_result"] == ["c", "d"]


def test_line_figure_marks_the_papers_samples():
    """The figure of a dense stiffness axis draws the paper's L, M, H as dotted lines."""
    from mubot_jax.presentation.explore_figures import lines_figure

    def record(k, v):
        rep = {"final_speed_cm_s": v, "final_speed_BL_s": v / 20, "analysis": {"waves_per_segment": 0.2}}
        return {"point": {"name": f"k{k}", "noa": 4, "hm": "HM-4", "k_hat_nmm": k, "stiffness": k},
                "summary": {"speed_cm_s": v, "speed_BL_s": v / 20, "waves_per_segment": 0.2,
                            "thrust_total_N": {"added_mass": 0.0, "pressure": 1e-3, "friction": -1e-3, "drag": 0.0}},
                "repeats": [rep, rep]}

    ks = [0.02, 0.04, 0.06, 0.08]
    fig = lines_figure([record(k, 5 + k) for k in ks], (("noa", (4,)), ("stiffness", tuple(ks))))
    ax = fig.axes[0]
    vlines = sorted(line.get_xdata()[0] for line in ax.get_lines() if line.get_linestyle() == ":")
    assert vlines == pytest.approx(sorted(v for v in G.STIFFNESS_LABELS_NMM.values() if 0.02 <= v <= 0.08))
    assert sorted(t.get_text() for t in ax.texts) == ["H", "L", "M"]


def test_every_line_of_the_line_figure_is_its_own(tmp_path):
    """A second grid axis (fin_ratio beside stiffness, two HMs) gives every line its own colour or
    style, and every line of a panel is in the figure's legend (its values were all one colour)."""
    from matplotlib.colors import to_hex

    from mubot_jax.presentation.explore_figures import lines_figure

    def record(k, g, hm, v):
        rep = {"final_speed_cm_s": v, "final_speed_BL_s": v / 20, "analysis": {"waves_per_segment": 0.2}}
        return {"point": {"name": f"k{k}g{g}{hm}", "noa": 4, "hm": hm, "k_hat_nmm": k, "stiffness": k, "fin_ratio": g},
                "summary": {"speed_cm_s": v, "speed_BL_s": v / 20, "waves_per_segment": 0.2,
                            "thrust_total_N": {"added_mass": 0.0, "pressure": 1e-3, "friction": -1e-3, "drag": 0.0}},
                "repeats": [rep, rep]}

    ks, gs, hms = (0.02, 0.04, 0.06), (1.0, 3.0, 5.0), ("HM-3", "HM-4")
    grid = (("noa", (4,)), ("stiffness", ks), ("fin_ratio", gs), ("hm", hms))
    fig = lines_figure([record(k, g, h, 5 + k + g) for k in ks for g in gs for h in hms], grid)
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        # the data lines: a line style and markers (not the error bars' caps, not the paper's marks)
        looks = [(to_hex(ln.get_color()), ln.get_linestyle(), ln.get_marker()) for ln in ax.get_lines()
                 if ln.get_linestyle() != "None" and ln.get_marker() not in ("", "None", None, "_")]
        assert len(looks) == len(gs) * len(hms) and len(set(looks)) == len(looks), looks
        assert len({(c, s) for c, s, _ in looks}) == len(looks)  # colour or style alone already differs
    assert len(fig.legends[0].get_texts()) == len(gs) * len(hms)


QUICK_FLAT = Path(__file__).parent / "data" / "explore_quick_flat_settings"


def test_a_folder_written_with_flat_settings_is_reanalysed_once_then_served_as_finished(tmp_path):
    """tests/data/explore_quick_flat_settings is ``explore --quick``'s folder (float32, as the CLI
    runs) as the code wrote it before the settings held a SearchProtocol and a ModelOptions, and
    before the analysis had the Strouhal and Reynolds numbers (analysis version 2): the same command
    now records the same flat settings.json (same hash), so the folder is accepted and, its analysis
    being older, re-analysed once without a rollout: every record keeps every old field's value and
    gains the new ones, results.csv keeps every old column's text.  A second run serves it as finished."""
    import os
    import shutil

    from test_sweep import _superset

    out = tmp_path / "old"
    shutil.copytree(QUICK_FLAT, out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # float32, as users run it

    def explore():
        # the folder's cap (the package's default when it was written)
        run = subprocess.run([sys.executable, "-m", "mubot_jax.cli", "explore", "--quick", "--no-progress",
                              "--amplitude-max", "2.49", "--out", str(out)], capture_output=True, text=True,
                             env=env, timeout=600)
        assert run.returncode == 0, run.stderr
        return run.stderr

    log = explore()
    assert "no updates left to run (finished earlier; re-analysed)" in log and "rollouts in" not in log
    assert (out / "settings.json").read_bytes() == before[Path("settings.json")]
    for rel in (k for k in before if k.parts[0] == "points"):
        new, old = json.loads((out / rel).read_text()), json.loads(before[rel])
        # every float to 1e-12 relative (the host-side analysis may differ by an ulp from CPU to CPU; a
        # float32 result that changed at all would differ by ~1e-7), everything else exactly
        _superset(new, old, str(rel), host_side=lambda where: True)
        assert all(math.isfinite(r["analysis"]["strouhal"]) for r in new["repeats"] if r["final_speed_cm_s"] > 0)
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    old_rows = list(csv.DictReader(before[Path("results.csv")].decode().splitlines()))
    assert len(rows) == len(old_rows) and {"strouhal", "reynolds", "fin_tip_excursion_cm"} <= set(rows[0])
    assert all(r[k] == o[k] for r, o in zip(rows, old_rows) for k in o)
    assert "| St | Re |" in (out / "summary.md").read_text()

    analysed = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    log = explore()
    assert "explore study already finished" in log and "rollouts in" not in log
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert {k: v for k, v in after.items() if k.suffix in (".json", ".csv", ".npz")} == \
        {k: v for k, v in analysed.items() if k.suffix in (".json", ".csv", ".npz")}
