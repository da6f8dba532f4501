"""End-to-end quick sweep via the CLI, resume after an interruption, refusal of a mismatched folder."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mubot_jax.cli import main
from mubot_jax.physics.diagnostics import MECHANISMS
from mubot_jax.study.report import SCORECARD_HEADING


@pytest.fixture(scope="module")
def quick_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "quick"
    assert main(["sweep", "--quick", "--out", str(out)]) == 0
    return out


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
    rows = list(csv.DictReader((quick_dir / "results.csv").open()))
    assert len(rows) == 4 and {r["hm"] for r in rows} == {"HM-3", "HM-4"}
    # summary.md names this sweep's fastest and slowest case with their speeds, beside the paper's
    cases = [json.loads(f.read_text()) for f in files]
    speeds = [c["summary"]["speed_cm_s"] for c in cases]
    md = (quick_dir / "summary.md").read_text()
    for tag, i in (("fastest", int(np.argmax(speeds))), ("slowest", int(np.argmin(speeds)))):
        c = cases[i]["case"]
        assert (f"| {tag} case | NoA {c['noa']} {c['hm']} {c['stiffness']}: {speeds[i]:.3g} cm/s" in md), tag
    assert "NoA 6 HM-4 H: 13.3 cm/s, 0.6 BL/s" in md and "NoA 2 HM-2 H: 4.32 cm/s, 0.37 BL/s" in md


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
    # a finished folder: rerunning recomputes nothing and still succeeds
    assert main(["sweep", "--quick", "--out", str(out), "--no-progress"]) == 0


def test_mismatched_folder_refused(quick_dir, capsys):
    before = (quick_dir / "settings.json").read_bytes()
    assert main(["sweep", "--quick", "--updates", "3", "--out", str(quick_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "different settings" in err and "updates" in err and len(err.strip().splitlines()) == 1
    assert (quick_dir / "settings.json").read_bytes() == before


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
                "--rollouts", "4", "--elite", "2", "--duration", "0.4", "--window", "0.2", "--no-progress"]


def test_folder_from_before_the_package_move_resumes_and_reports_bit_identically(tmp_path):
    """tests/data/sweep_format1 was written by the code before the layered-package move (float32,
    as the CLI runs): a folder interrupted after 1 of 2 updates, and the same sweep finished.  The
    current code must accept the old folder, resume it to byte-identical checkpoints, case records
    and CSV (the case order and PRNG keys are unchanged), and report the same summary.md up to the
    claims scorecard (a section added after the reference was written, the last of summary.md)."""
    out = tmp_path / "resumed"
    shutil.copytree(FORMAT1 / "unfinished", out)
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # float32, as users run it
    run = subprocess.run([sys.executable, "-m", "mubot_jax.cli", *FORMAT1_ARGS, "--out", str(out)],
                         capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr
    ref = FORMAT1 / "finished"
    for rel in ["settings.json", "results.csv", "cases/noa2_H_HM-3.json", "cases/noa2_H_HM-4.json"]:
        assert (out / rel).read_bytes() == (ref / rel).read_bytes(), rel
    above, heading, _ = (out / "summary.md").read_text().partition("\n" + SCORECARD_HEADING + "\n")
    assert heading and above == (ref / "summary.md").read_text(), "summary.md above the scorecard changed"
    a, b = np.load(out / "checkpoints" / "noa2.npz"), np.load(ref / "checkpoints" / "noa2.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
