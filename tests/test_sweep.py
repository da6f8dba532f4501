"""End-to-end quick sweep via the CLI, resume after an interruption, refusal of a mismatched folder."""

import csv
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mubot_jax.cli import main
from mubot_jax.physics.diagnostics import MECHANISMS
from mubot_jax.study.cases import DEFAULT_PRESSURE_PLANES, DEFAULT_STIFFNESS_SCALE
from mubot_jax.campaign.report import SCORECARD_HEADING


@pytest.fixture(scope="module")
def quick_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "quick"
    assert main(["sweep", "--quick", "--out", str(out)]) == 0
    return out


def test_a_case_record_is_a_gait_file_that_swims_its_recorded_speed(quick_dir, capsys):
    """`simulate --gait cases/<case>.json` rebuilds the case's robot (HM-3 here: not the default) and
    the sweep's swim, and swims the best repeat's final gait at the speed the record gives."""
    record = quick_dir / "cases" / "noa2_H_HM-3.json"
    d = json.loads(record.read_text())
    capsys.readouterr()
    assert main(["simulate", "--gait", str(record)]) == 0
    out = capsys.readouterr().out
    assert "sweep case noa2_H_HM-3" in out and "HM-3 (Ca 1, Cp 0.5)" in out
    assert f"swim: {d['settings']['duration']:g} s at dt {d['settings']['dt']:g} s" in out
    speed = float([ln for ln in out.splitlines() if ln.startswith("speed:")][0].split()[1])
    assert speed == pytest.approx(d["summary"]["speed_cm_s"], abs=5e-4)  # printed to 1e-3 cm/s


def test_quick_sweep_files_and_fields(quick_dir):
    for name in ("settings.json", "results.csv", "summary.md", "checkpoints/noa2.npz",
                 "figures/fig4_speed.png", "figures/fig5_wavelength.png", "figures/fig6_thrust_torque.png",
                 "figures/fig7_drag_distribution.png"):
        assert (quick_dir / name).is_file(), name
    files = sorted((quick_dir / "cases").glob("*.json"))
    assert [f.name for f in files] == ["noa2_H_HM-3.json", "noa2_H_HM-4.json"]
    d = json.loads(files[1].read_text())
    assert d["case"]["noa"] == 2 and d["case"]["hm"] == "HM-4" and d["case"]["cp"] == 1.0
    assert len(d["repeats"]) == 2
    cfg = d["settings"]  # the bounds the optimiser was given
    assert cfg == json.loads((quick_dir / "settings.json").read_text())["settings"]
    for rp in d["repeats"]:
        g = rp["best_gait"]
        assert len(g["amplitude_V"]) == 2 and all(0 < a < cfg["amplitude_max"] for a in g["amplitude_V"])
        assert cfg["frequency_min"] < g["frequency_Hz"] < cfg["frequency_max"] and 0 <= g["phase_cycles"][1] < 1
        assert len(rp["learning_curve"]["max_reward"]) == 2
        assert np.isfinite(rp["final_speed_cm_s"])

        assert rp["final_speed_BL_s"] == pytest.approx(rp["final_speed_m_s"] / d["case"]["body_length_m"])
        a = rp["analysis"]
        assert set(a["thrust_total_N"]) == set(MECHANISMS)
        assert set(a["tail_torque_rms_Nm"]) == set(MECHANISMS) | {"spring"}
        assert len(a["drag_thrust_per_link_N"]) == 4  # head, peduncle... NoA + 2 links
        assert a["tail_torque_rms_Nm"]["spring"] > 0
    s = d["summary"]
    assert s["balancing_mechanism"] in ("added_mass", "pressure", "drag")
    # the model options and the regime parameter k_T·e_max/(R·K̃b) of the case
    case = d["case"]
    assert case["pressure_planes"] == DEFAULT_PRESSURE_PLANES and case["stiffness_scale"] == DEFAULT_STIFFNESS_SCALE
    assert case["stiffness_nm_per_rad"] == pytest.approx(1.0e-3) and case["k_hat_nmm"] == pytest.approx(1 / 16)
    assert case["static_joint_amplitude_rad"] == pytest.approx(1.26e-3 * cfg["amplitude_max"] / (10.0 * 1.0e-3))
    assert "wavelength_midline_m" in s and "wavelength_midline_m" in d["repeats"][0]["analysis"]

    rows = list(csv.DictReader((quick_dir / "results.csv").open()))
    assert len(rows) == 4 and {r["hm"] for r in rows} == {"HM-3", "HM-4"}
    for r in rows:
        assert float(r["static_joint_amplitude_rad"]) == pytest.approx(case["static_joint_amplitude_rad"], rel=1e-5)
        assert "wavelength_midline_cm" in r
    # summary.md names this sweep's fastest and slowest case with their speeds, beside the paper's
    cases = [json.loads(f.read_text()) for f in files]
    speeds = [c["summary"]["speed_cm_s"] for c in cases]
    md = (quick_dir / "summary.md").read_text()
    for tag, i in (("fastest", int(np.argmax(speeds))), ("slowest", int(np.argmin(speeds)))):
        c = cases[i]["case"]
        assert (f"| {tag} case | NoA {c['noa']} {c['hm']} {c['stiffness']}: {speeds[i]:.3g} cm/s" in md), tag
    assert "NoA 6 HM-4 H: 13.3 cm/s, 0.6 BL/s" in md and "NoA 2 HM-2 H: 4.32 cm/s, 0.37 BL/s" in md


def test_summary_gives_every_power_in_the_csvs_unit(quick_dir):
    """One unit per quantity: summary.md's efficiency table gives every power in mW, as results.csv's
    electrical_power_mW (it gave P̄_el and P̄_J in W beside P̄_act in mW and thrust power in µW)."""
    from mubot_jax.campaign.report import write_report
    from mubot_jax.presentation.style import format_number

    write_report(quick_dir)
    lines = (quick_dir / "summary.md").read_text().splitlines()
    head = next(ln for ln in lines if ln.startswith("| NoA | K̂b | HM | P̄_el"))
    cols = [c.strip() for c in head.strip("|").split("|")]
    assert [c for c in cols if "P̄" in c or "power" in c] == ["P̄_el mW", "P̄_J mW", "P̄_act mW", "thrust power mW"]
    rows = list(csv.DictReader((quick_dir / "results.csv").open()))
    rec = json.loads((quick_dir / "cases" / "noa2_H_HM-4.json").read_text())
    best = [r for r in rows if r["hm"] == "HM-4" and int(r["repeat"]) == rec["summary"]["best_repeat"]][0]
    row = next(ln for ln in lines[lines.index(head):] if ln.startswith("| 2 | H | HM-4 |"))
    cell = row.strip("|").split("|")[cols.index("P̄_el mW")].strip()
    assert cell == format_number(float(best["electrical_power_mW"]))


def test_a_finished_folder_is_verified_before_it_is_served(quick_dir, tmp_path, capsys):
    """finished.json keeps the digests of results.csv and the case records: a file truncated,
    edited or deleted after the sweep finished is re-derived from the checkpoints (saying so),
    byte for byte, instead of being served as "already finished"; a file the sweep did not write
    among its records is refused in one line."""
    import shutil

    finished = json.loads((quick_dir / "finished.json").read_text())
    assert set(finished["files"]) == {"results.csv", "cases/noa2_H_HM-3.json", "cases/noa2_H_HM-4.json"}
    out = tmp_path / "copy"
    shutil.copytree(quick_dir, out)
    good = {rel: (out / rel).read_bytes() for rel in finished["files"]}
    record = json.loads(good["cases/noa2_H_HM-4.json"])
    record["summary"]["speed_cm_s"] = 99.0  # a well-formed edit: it used to reach summary.md and Fig. 4
    (out / "cases" / "noa2_H_HM-4.json").write_text(json.dumps(record))
    (out / "results.csv").write_bytes(good["results.csv"][:40])  # truncated
    capsys.readouterr()
    assert main(["sweep", "--quick", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "changed after the sweep finished: re-analysing" in err and "already finished" not in err
    assert "cases/noa2_H_HM-4.json" in err and "results.csv" in err
    assert {rel: (out / rel).read_bytes() for rel in good} == good  # the checkpoints' results, exactly
    # served as finished once it matches again
    assert main(["sweep", "--quick", "--out", str(out)]) == 0
    assert "already finished" in capsys.readouterr().err
    (out / "cases" / "noa2_H_HM-9.json").write_text("{}")
    assert main(["sweep", "--quick", "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "noa2_H_HM-9.json is not a file this sweep wrote" in err


def test_the_bar_shows_the_best_speed_so_far(tmp_path, monkeypatch):
    """The bar's "best=" is the best rollout of the running group so far, so it never falls: the
    best of each update alone (what it showed before) falls between updates of this very run."""
    import io
    import re

    from mubot_jax.study.settings import SearchProtocol
    from mubot_jax.study.sweep import SweepSettings, run_sweep

    monkeypatch.setenv("TQDM_MININTERVAL", "0")  # draw every update
    stream = io.StringIO()
    settings = SweepSettings.quick(protocol=SearchProtocol.quick(updates=6))
    run_sweep(settings, tmp_path / "bar", progress=True, log=stream)
    shown = [float(x) for x in re.findall(r"best=([-0-9.]+)cm/s", stream.getvalue())]
    per_update = np.load(tmp_path / "bar" / "checkpoints" / "noa2.npz")["curve_max_reward"].max(axis=1) * 100
    assert np.any(np.diff(per_update) < 0)  # the run is one in which an update's best falls
    assert shown and np.all(np.diff(shown) >= 0), shown
    # every drawn value is the best so far after some update, to the bar's two decimals
    assert set(shown) <= {round(float(v), 2) for v in np.maximum.accumulate(per_update)}


def test_a_folder_records_the_software_that_made_it_and_reads_back(quick_dir):
    from mubot_jax import load_study, provenance
    rec = provenance.software()
    assert json.loads((quick_dir / "settings.json").read_text())["software"] == rec
    assert json.loads((quick_dir / "finished.json").read_text())["software"] == rec
    md = (quick_dir / "summary.md").read_text()
    assert md.rstrip().endswith("keep the records).") and provenance.software_line(rec) in md.split("## Software")[1]
    res = load_study(quick_dir, frame=False)
    assert res.kind == "sweep" and res.software == rec and len(res) == 4  # 2 cases × 2 repeats
    assert res.settings == json.loads((quick_dir / "settings.json").read_text())["settings"]
    assert sorted(set(res.table["hm"])) == ["HM-3", "HM-4"] and res.table["best_repeat"].sum() == 2


def test_results_csv_has_one_number_per_cell_and_no_always_zero_columns(quick_dir):
    """One column per actuator for the gait (not a space-separated list in a string cell), equal to
    the case records' gait; the tail torques of pressure and friction, zero by construction
    (axial forces, no moment about the fin joint), are not columns; every cell is one number."""
    rows = list(csv.DictReader((quick_dir / "results.csv").open()))
    assert rows and not [k for k in rows[0] if k in ("amplitude_V", "phase_cycles")]
    assert "tail_torque_pressure_uNm" not in rows[0] and "tail_torque_friction_uNm" not in rows[0]
    for r in rows:
        for k, v in r.items():
            assert " " not in v and (v == "" or k in ("stiffness", "hm") or math.isfinite(float(v))), (k, v)
        rec = json.loads((quick_dir / "cases" / f"noa{r['noa']}_{r['stiffness']}_{r['hm']}.json").read_text())
        gait = rec["repeats"][int(r["repeat"])]["best_gait"]
        assert [float(r[f"amplitude_V_{j + 1}"]) for j in range(2)] == pytest.approx(gait["amplitude_V"], rel=1e-5)
        assert [float(r[f"phase_cycles_{j + 1}"]) for j in range(2)] == pytest.approx(gait["phase_cycles"], rel=1e-5, abs=1e-6)


def test_resume_after_interruption_is_bit_identical(quick_dir, tmp_path):
    out = tmp_path / "resumed"
    assert main(["sweep", "--quick", "--out", str(out), "--no-progress", "--stop-after-updates", "1"]) == 3
    ck = np.load(out / "checkpoints" / "noa2.npz")
    assert int(ck["updates_done"]) == 1 and not (out / "results.csv").exists()
    assert main(["sweep", "--quick", "--out", str(out), "--no-progress"]) == 0
    for rel in ["results.csv"] + [f"cases/{p.name}" for p in (quick_dir / "cases").glob("*.json")]:
        assert (out / rel).read_bytes() == (quick_dir / rel).read_bytes(), rel
    a, b = np.load(out / "checkpoints" / "noa2.npz"), np.load(quick_dir / "checkpoints" / "noa2.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])
    # a finished folder: rerunning recomputes nothing (no case file rewritten) and still succeeds
    from mubot_jax.study.sweep import FINISHED_FILE

    assert (out / FINISHED_FILE).is_file()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    assert main(["sweep", "--quick", "--out", str(out), "--no-progress"]) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")} == stamps
    # a case file gone (or the marker from another analysis version): that rerun re-analyses, same bytes
    lost = sorted(stamps)[0]
    want = lost.read_bytes()
    lost.unlink()
    assert main(["sweep", "--quick", "--out", str(out), "--no-progress"]) == 0
    assert lost.read_bytes() == want


def test_mismatched_folder_refused(quick_dir, capsys):
    before = (quick_dir / "settings.json").read_bytes()
    assert main(["sweep", "--quick", "--updates", "3", "--out", str(quick_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "different settings" in err and "updates" in err and len(err.strip().splitlines()) == 1
    assert (quick_dir / "settings.json").read_bytes() == before


def test_model_options_are_settings(quick_dir, capsys):
    """--pressure-planes and --stiffness-scale default to the API's constants, reach every case's
    model, and a folder made with other values is refused, naming them."""
    from mubot_jax.cli import build_parser
    from mubot_jax.commands.sweep import settings_from_args
    from mubot_jax.study.sweep import SweepSettings, settings_case_model

    base = ["sweep", "--quick", "--out", str(quick_dir)]
    d = settings_from_args(build_parser().parse_args(base))
    o = d.model_options
    assert (o.pressure_planes, o.stiffness_scale) == (DEFAULT_PRESSURE_PLANES, DEFAULT_STIFFNESS_SCALE)
    assert SweepSettings().model_options == o
    s = settings_from_args(build_parser().parse_args(base + ["--pressure-planes", "no_nose", "--stiffness-scale", "ar2"]))
    m = settings_case_model(s, 2, "L", "HM-4")
    assert m.pressure_planes == "no_nose" and m.joint_stiffness == pytest.approx(0.5 / 16 * 2.0**2 * 1e-3)
    assert settings_case_model(dataclasses.replace(s, stiffness_scale="literal"), 2, "L", "HM-4").joint_stiffness == \
        pytest.approx(0.5 / 16 * 1e-3)
    # the resistive coefficients, AR and the fin spring ratio Γ(N+1) of Eq. 12 are sweep flags too
    s = settings_from_args(build_parser().parse_args(base + ["--cd", "0.5", "--cf", "0.03", "--ar", "3",
                                                             "--fin-stiffness-ratio", "1", "--dt", "0.002"]))
    assert s.protocol.dt == 0.002 and s.protocol.options().dt == 0.002
    m = settings_case_model(s, 2, "H", "HM-4")
    assert (float(m.cd), float(m.cf), float(m.fin_stiffness_ratio)) == (0.5, 0.03, 1.0)
    assert float(m.segment_length) == pytest.approx(3 * float(m.segment_depth))
    with pytest.raises(ValueError, match="fin_stiffness_ratio"):
        SweepSettings(fin_stiffness_ratio=float("nan"))
    for flag, value in (("--pressure-planes", "every_plane"), ("--stiffness-scale", "literal"),
                        ("--fin-stiffness-ratio", "2"), ("--cd", "1")):
        assert main(base + ["--no-progress", flag, value]) == 2
        err = capsys.readouterr().err
        assert "different settings" in err and flag[2:].replace("-", "_") in err
    with pytest.raises(SystemExit) as exc:  # argparse refuses an unknown value
        main(base + ["--pressure-planes", "nose"])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["sweep", "--quick", "--hm", "7", "--out", str(tmp_path / "x")]) == 2
    assert main(["sweep", "--quick", "--elite", "9", "--out", str(tmp_path / "y")]) == 2
    assert main(["report", str(tmp_path / "missing")]) == 2


def test_report_redraws_without_simulating(quick_dir, monkeypatch):
    """``report`` reads the case records only: any compiled call or any evaluation of the equations of
    motion fails this test."""
    from mubot_jax import xla
    from mubot_jax.physics import dynamics

    def forbidden(*args, **kwargs):
        raise AssertionError("the report simulated")

    monkeypatch.setattr(xla._BackendJit, "__call__", forbidden)
    monkeypatch.setattr(dynamics, "accelerations_with_details", forbidden)
    before = (quick_dir / "summary.md").read_text()
    (quick_dir / "summary.md").unlink()
    fig = quick_dir / "figures" / "fig4_speed.png"
    fig.unlink()
    assert main(["report", str(quick_dir)]) == 0
    assert (quick_dir / "summary.md").read_text() == before and fig.is_file()


FORMAT1 = Path(__file__).parent / "data" / "sweep_format1"
FORMAT1_ARGS = ["sweep", "--noa", "2", "--stiffness", "H", "--hm", "3,4", "--repeats", "2", "--updates", "2",
                "--rollouts", "4", "--elite", "2", "--duration", "0.4", "--window", "0.2", "--no-progress",
                "--amplitude-max", "2.68", "--no-refine"]  # the folder's cap (fitted for the model of its time); a
#                                           folder from before the refinement was made without it


def _superset(new, old, where="", host_side=None) -> None:
    """Every field of ``old`` is in ``new`` with the same value (new may have more): exactly for
    ints, strings and the JAX results (speeds, gaits, σ come straight from the float32 EPHE states,
    which are compared bit for bit below), to 1e-12 relative for the float64 host-side analysis
    (wavelengths, thrust splits): numpy's BLAS/LAPACK kernels differ by CPU (the reference was
    written on an Intel AVX-512 machine; an AMD EPYC gives 1-ulp differences in a wavelength fit).
    ``host_side(where)`` says which floats are host-side (default: a sweep record's analysis)."""
    host_side = host_side or _host_side
    if isinstance(old, dict):
        assert isinstance(new, dict), where
        for k, v in old.items():
            assert k in new, f"{where}/{k} missing"
            _superset(new[k], v, f"{where}/{k}", host_side)
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old)):
            _superset(a, b, f"{where}[{i}]", host_side)
    elif isinstance(old, float) and host_side(where):
        assert type(new) is type(old) and math.isclose(new, old, rel_tol=1e-12, abs_tol=1e-300), \
            f"{where}: {new!r} != {old!r}"
    else:
        assert new == old and type(new) is type(old), f"{where}: {new!r} != {old!r}"


#: the summary fields copied from a repeat's host-side analysis (the rest of the summary is EPHE's)
_HOST_ANALYSIS = ("wavelength_m", "waves_per_segment", "wavelength_midline_m", "A_bar_over_l", "U_over_lf",
                  "thrust_total_N", "tail_torque_rms_Nm", "drag_thrust_per_link_N")


def _host_side(where: str) -> bool:
    return "/analysis/" in where or any(f"/summary/{k}" in where for k in _HOST_ANALYSIS)


def test_folder_from_before_the_package_move_resumes_and_reports_bit_identically(tmp_path):
    """tests/data/sweep_format1 was written by the code before the layered-package move (float32,
    as the CLI runs): a folder interrupted after 1 of 2 updates, and the same sweep finished.  Its
    settings.json predates the model options, so it was made with pressure_planes=every_plane and
    stiffness_scale=ar4.  With the default pressure placement (trailing_edge, another model) the
    folder is refused, naming the option; with --pressure-planes every_plane (the old model) it is
    accepted and resumed to bit-identical checkpoints (PRNG stream, EPHE states: the case order,
    keys and physics are unchanged), case records whose every old field keeps its exact value (the
    new records are a superset), a CSV whose every old column keeps its exact text, and the same
    summary.md up to the claims scorecard (a section added after the reference was written, the
    last of summary.md); settings.json is left as it was."""
    out = tmp_path / "resumed"
    shutil.copytree(FORMAT1 / "unfinished", out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # float32, as users run it

    def sweep(*extra):
        return subprocess.run([sys.executable, "-m", "mubot_jax.cli", *FORMAT1_ARGS, *extra, "--out", str(out)],
                              capture_output=True, text=True, env=env, timeout=600)

    assert DEFAULT_PRESSURE_PLANES != "every_plane"  # otherwise the refusal below would be an acceptance
    refused = sweep()
    assert refused.returncode == 2, refused.stderr
    assert "pressure_planes" in refused.stderr and "pressure_planes=every_plane" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # untouched

    run = sweep("--pressure-planes", "every_plane", "--stiffness-scale", "ar4")
    assert run.returncode == 0, run.stderr
    ref = FORMAT1 / "finished"
    assert (out / "settings.json").read_bytes() == (ref / "settings.json").read_bytes()
    above, heading, _ = (out / "summary.md").read_text().partition("\n" + SCORECARD_HEADING + "\n")
    assert heading and above == (ref / "summary.md").read_text(), "summary.md above the scorecard changed"
    for rel in ["cases/noa2_H_HM-3.json", "cases/noa2_H_HM-4.json"]:
        new, old = json.loads((out / rel).read_text()), json.loads((ref / rel).read_text())
        _superset(new, old, rel)
        assert new["case"]["pressure_planes"] == "every_plane" and new["settings"]["pressure_planes"] == "every_plane"
    new_rows = list(csv.DictReader((out / "results.csv").open()))
    old_rows = list(csv.DictReader((ref / "results.csv").open()))
    assert len(new_rows) == len(old_rows)
    # since analysis version 3 the gait has one column per actuator and the two tail torques that
    # are zero by construction (axial forces) are gone; every other old column keeps its place
    # (relative order) and its exact text
    old_cols = list(old_rows[0])
    split, dead = ("amplitude_V", "phase_cycles"), ("tail_torque_pressure_uNm", "tail_torque_friction_uNm")
    kept = [k for k in old_cols if k not in split + dead]
    assert [k for k in new_rows[0] if k in kept] == kept and not set(split + dead) & set(new_rows[0])
    for a, b in zip(new_rows, old_rows):
        assert {k: a[k] for k in kept} == {k: b[k] for k in kept}
        for k in split:
            cells = [a[f"{k}_{j}"] for j in range(1, 3)]
            assert [float(f"{float(c):.4g}") for c in cells] == [float(v) for v in b[k].split()]
        assert all(float(b[k]) == 0.0 for k in dead)
    a, b = np.load(out / "checkpoints" / "noa2.npz"), np.load(ref / "checkpoints" / "noa2.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_every_setting_round_trips_through_settings_json(tmp_path):
    """Every SweepSettings field, changed from its default, is written to settings.json and read back
    equal; non-finite bounds (which JSON cannot hold) are refused up front."""
    from mubot_jax.study.sweep import SweepSettings, check_settings

    changed = dict(noa=(4, 2), stiffness=("L",), hm=("HM-2", "HM-1"), repeats=2, updates=3, rollouts=10, elite=4,
                   duration=1.2, window=0.4, dt=2.0e-3, seed=7, ar=2.5, cf=0.05, cd=1.5, resistance=8.0,
                   amplitude_max=3.1, frequency_min=0.6, frequency_max=2.2, sigma_floor=0.02,
                   negative_rewards="clip", pressure_planes="no_nose", stiffness_scale="ar2", fin_stiffness_ratio=2.0,
                   refine=False)
    from mubot_jax.study.settings import MODEL_OPTION_FIELDS, PROTOCOL_FIELDS

    own = {f.name for f in dataclasses.fields(SweepSettings)} - {"protocol", "model_options"}
    fields = own | set(PROTOCOL_FIELDS) | set(MODEL_OPTION_FIELDS)  # the flat settings.json layout
    assert set(changed) == fields, "a new setting needs a value here"
    s = SweepSettings(**changed)
    flat, default = s.to_dict(), SweepSettings().to_dict()
    assert all(flat[k] != default[k] for k in fields)
    assert (s.protocol.seed, s.model_options.stiffness_scale, s.resistance) == (7, "ar2", 8.0)
    check_settings(tmp_path, s)
    stored = json.loads((tmp_path / "settings.json").read_text())["settings"]
    back = SweepSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in fields})
    assert back == s
    check_settings(tmp_path, back)  # the same folder accepts what it stored
    for bad in ({"amplitude_max": float("inf")}, {"frequency_max": float("inf")}, {"sigma_floor": float("nan")}):
        with pytest.raises(ValueError, match="finite"):
            SweepSettings(**bad)


def test_a_crash_during_the_first_settings_write_does_not_lock_the_folder(tmp_path):
    """The temp file that a crash inside the first settings.json write leaves is the project's own:
    the folder is accepted, and the stale temp (older than a live write can be) is cleared, while a
    fresh one (a concurrent write) and a user's file are left alone."""
    from mubot_jax.io import STALE_TEMP_S, clear_stale_temp_files, is_temp_file
    from mubot_jax.study.sweep import SettingsMismatch, SweepSettings, check_settings

    out = tmp_path / "crashed"
    out.mkdir()
    stale = out / ".settings.json.ab12_x9Z.tmp"
    stale.write_text('{"hash": ')
    old = stale.stat().st_mtime - 10 * STALE_TEMP_S
    os.utime(stale, (old, old))
    fresh = out / ".results.csv.Zz99aa11.tmp"
    fresh.write_text("noa,")
    assert is_temp_file(stale) and is_temp_file(fresh) and not is_temp_file(out / "settings.json")
    s = SweepSettings.quick()
    check_settings(out, s)  # accepted: only our own leftover was there
    assert clear_stale_temp_files(out) == [stale]
    assert not stale.exists() and fresh.exists()
    other = tmp_path / "users"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(SettingsMismatch, match="not empty"):
        check_settings(other, s)
