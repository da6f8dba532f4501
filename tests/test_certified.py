"""Certified optima in a study (mubot_jax.study.engine.refine_group): every repeat's EPHE gait refined
to a KKT point of the gait box, EPHE's own result kept bit for bit beside it, the certificate
recomputable from the record, the refinement kept across a re-analysis and recomputed when what it
was computed from changes, and --no-refine reproducing the EPHE-only study exactly.

One tiny sweep (NoA 2, one case, two repeats, 2 updates of 6 rollouts, 0.5 s swims, float64 under
the conftest) is run twice, with and without the refinement; they share the EPHE kernels, and the
refinement compiles one forward-mode gradient kernel (a few tens of seconds).
"""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.campaign.report import OPTIMA_HEADING, write_report
from mubot_jax.cli import main
from mubot_jax.optimise import refine
from mubot_jax.study import engine
from mubot_jax.study.sweep import SweepSettings, run_sweep, settings_case_model

TINY = SweepSettings(noa=(2,), stiffness=("H",), hm=("HM-4",), repeats=2, updates=2, rollouts=6, elite=3,
                     duration=0.5, window=0.2)
CASE = "noa2_H_HM-4"


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("certified")
    assert TINY.protocol.refine  # on by default
    run_sweep(TINY, root / "refined", progress=False, log=None)
    run_sweep(SweepSettings(**{**_fields(TINY), "refine": False}), root / "ephe", progress=False, log=None)
    return root / "refined", root / "ephe"


def _fields(s: SweepSettings) -> dict:
    return dict(noa=s.noa, stiffness=s.stiffness, hm=s.hm, protocol=s.protocol)


def _record(folder):
    return json.loads((folder / "cases" / f"{CASE}.json").read_text())


def test_ephe_only_study_is_reproduced_bit_for_bit(folders):
    """With --no-refine the optimum is EPHE's final mean gait (no certificate); with the refinement
    EPHE's result is kept under ``ephe``, identical to the EPHE-only study's in every bit."""
    refined, ephe_only = _record(folders[0]), _record(folders[1])
    for a, b in zip(refined["repeats"], ephe_only["repeats"]):
        assert b["refinement"] is None and b["ephe"]["speed_m_s"] == b["final_speed_m_s"]
        assert b["ephe"]["gait"] == b["best_gait"]
        assert a["ephe"] == b["ephe"]
        assert a["learning_curve"] == b["learning_curve"] and a["best_sampled"] == b["best_sampled"]
    assert ephe_only["summary"]["certified"] is None and ephe_only["summary"]["active_bounds"] is None
    assert ephe_only["summary"]["ephe_speed_cm_s"] == ephe_only["summary"]["speed_cm_s"]
    settings = json.loads((folders[0] / "settings.json").read_text())["settings"]
    assert settings["refine"] is True
    assert json.loads((folders[1] / "settings.json").read_text())["settings"]["refine"] is False


def test_every_repeat_is_certified_and_its_certificate_recomputes(folders):
    """Each repeat's refinement converged (residual ≤ tol), is never slower than EPHE's gait, and its
    record carries what a reader needs to check it: the KKT residual recomputed from the recorded
    gradient and gait equals the recorded one, each named active bound holds exactly, and the
    recorded speed is the speed of a fresh swim of the recorded gait."""
    rec = _record(folders[0])
    model = settings_case_model(TINY, 2, "H", "HM-4")
    opts = TINY.protocol.options()
    cap, (fmin, fmax) = TINY.protocol.amplitude_max, (TINY.protocol.frequency_min, TINY.protocol.frequency_max)
    for rp in rec["repeats"]:
        ref = rp["refinement"]
        assert ref["status"] == "converged" and ref["converged"] and ref["residual"] <= ref["tol"] == refine.DEFAULT_TOL
        assert ref["gradient"] == "forward" and ref["amplitude_max_V"] == cap and ref["frequency_band_Hz"] == [fmin, fmax]
        assert rp["final_speed_m_s"] >= rp["ephe"]["speed_m_s"] - 1e-12
        gait = mj.Gait(np.asarray(rp["best_gait"]["amplitude_V"]), np.asarray(rp["best_gait"]["phase_cycles"]),
                       np.asarray(rp["best_gait"]["frequency_Hz"]))
        assert float(mj.reward(model, gait, opts)) == pytest.approx(rp["final_speed_m_s"], rel=1e-9, abs=1e-12)
        x = np.asarray(mj.gait_to_vector(gait))[None]
        g = ref["grad"]
        grad = np.asarray(mj.gait_to_vector(mj.Gait(np.asarray(g["amplitude_m_s_per_V"]),
                                                    np.asarray(g["phase_m_s_per_cycle"]),
                                                    np.asarray(g["frequency_m_s_per_Hz"]))))[None]
        lo, hi, scale = refine.box_bounds(2, [cap], [fmin], [fmax])
        assert refine.kkt_residual(x, grad, lo, hi, scale)[0] == pytest.approx(ref["residual"], rel=1e-9)
        assert list(refine.active_bounds(x, lo, hi)[0]) == ref["active_bounds"]
        for name in ref["active_bounds"]:
            coordinate, where = name.split("=")
            if coordinate.startswith("amplitude"):
                v = rp["best_gait"]["amplitude_V"][int(coordinate.split("_")[1]) - 1]
                assert v == (cap if where == "cap" else 0.0)
            else:
                assert rp["best_gait"]["frequency_Hz"] == (fmax if where == "band_top" else fmin)
        # the envelope multiplier of the cap is the sum of the capped amplitudes' gradients
        capped = [j for j, v in enumerate(rp["best_gait"]["amplitude_V"]) if v == cap]
        assert ref["d_speed_d_cap_m_s_per_V"] == pytest.approx(sum(g["amplitude_m_s_per_V"][j] for j in capped),
                                                               abs=1e-15)


def test_summary_csv_and_report_carry_the_optimum(folders):
    rec = _record(folders[0])
    s, reps = rec["summary"], rec["repeats"]
    best = s["best_repeat"]
    assert s["speed_cm_s"] == reps[best]["final_speed_cm_s"] == max(r["final_speed_cm_s"] for r in reps)
    assert s["ephe_speed_cm_s"] == pytest.approx(max(r["ephe"]["speed_cm_s"] for r in reps), rel=1e-12)
    assert s["certified"] is True and s["residual"] == reps[best]["refinement"]["residual"]
    assert s["active_bounds"] == reps[best]["refinement"]["active_bounds"]
    speeds = np.array([r["final_speed_m_s"] for r in reps])
    assert s["spread_percent"] == pytest.approx(np.std(speeds) / np.mean(speeds) * 100, rel=1e-9, abs=1e-12)
    rows = list(csv.DictReader((folders[0] / "results.csv").open()))
    assert [r["refine_status"] for r in rows] == ["converged", "converged"]
    for r, rp in zip(rows, reps):
        assert float(r["ephe_speed_cm_s"]) == pytest.approx(rp["ephe"]["speed_cm_s"], rel=1e-5)
        assert r["active_bounds"] == " ".join(rp["refinement"]["active_bounds"])
    assert {r["refine_status"] for r in csv.DictReader((folders[1] / "results.csv").open())} == {""}
    write_report(folders[0])
    write_report(folders[1])
    md = (folders[0] / "summary.md").read_text()
    section = md.split(OPTIMA_HEADING, 1)[1]
    assert "certified in 1 of 1 cases" in section and "| 2 | H | HM-4 |" in section
    assert "Not refined" in (folders[1] / "summary.md").read_text().split(OPTIMA_HEADING, 1)[1]


def test_reanalysis_reuses_the_refinement_and_a_stale_one_is_recomputed(folders, tmp_path, monkeypatch):
    """Deleting finished.json re-analyses from the checkpoints without refining again (the
    refinement file matches what it was computed from); a refinement file made from another EPHE
    checkpoint, or edited, is recomputed, not served."""
    out = tmp_path / "again"
    shutil.copytree(folders[0], out)
    (out / engine.FINISHED_FILE).unlink()
    calls = []
    real = refine.refine_gaits

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(refine, "refine_gaits", counting)
    run_sweep(TINY, out, progress=False, log=None)
    assert calls == [] and _record(out) == _record(folders[0])
    path = engine.refinement_path(out, 2)
    original = path.read_text()
    for n, edit in enumerate((lambda k: k["made_with"].update(ephe_checkpoint_sha256="0" * 64),  # another EPHE result
                              lambda k: k["searches"][0]["gait"]["amplitude_V"].__setitem__(0, 0.1))):  # an edit
        kept = json.loads(original)
        edit(kept)
        path.write_text(json.dumps(kept))
        (out / engine.FINISHED_FILE).unlink()
        run_sweep(TINY, out, progress=False, log=None)
        assert calls == [1] * (n + 1) and _record(out) == _record(folders[0])


def test_a_folder_made_without_refinement_is_not_refined_silently(folders, tmp_path, capsys):
    """The refinement is a setting: the EPHE-only folder is refused for a refining run, naming it,
    before any work."""
    out = tmp_path / "ephe"
    shutil.copytree(folders[1], out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    args = ["sweep", "--noa", "2", "--stiffness", "H", "--hm", "4", "--repeats", "2", "--updates", "2",
            "--rollouts", "6", "--elite", "3", "--duration", "0.5", "--window", "0.2", "--no-progress", "--out", str(out)]
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "differs in: refine" in err and len(err.strip().splitlines()) == 1
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
