"""End-to-end quick sweep via the CLI, resume after an interruption, refusal of a mismatched folder."""

import csv
import json

import numpy as np
import pytest

from mubot_jax.cli import main
from mubot_jax.diagnostics import MECHANISMS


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
    for rp in d["repeats"]:
        g = rp["best_gait"]
        assert len(g["amplitude_V"]) == 2 and all(0 <= a <= 5 for a in g["amplitude_V"])
        assert 0.5 <= g["frequency_Hz"] <= 2.5 and 0 <= g["phase_cycles"][1] < 1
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
    assert "paper" in (quick_dir / "summary.md").read_text()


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


def test_report_redraws_without_simulating(quick_dir):
    (quick_dir / "summary.md").unlink()
    fig = quick_dir / "figures" / "fig4_speed.png"
    fig.unlink()
    assert main(["report", str(quick_dir)]) == 0
    assert (quick_dir / "summary.md").is_file() and fig.is_file()
