"""Calibration study (mubot_jax.campaign.calibration): its arithmetic, the R/e_max degeneracy it relies on
(Eq. 1), and an end-to-end run on tiny sweeps."""

import json

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.campaign import calibration
from mubot_jax.study.sweep import SweepSettings


def test_interpolate_crossing_piecewise_linear():
    x, y = [4.0, 1.0, 2.0], [7.0, 1.0, 3.0]  # unsorted on purpose; y = 2x - 1
    assert calibration.interpolate_crossing(x, y, 5.0) == pytest.approx(3.0)
    assert calibration.interpolate_crossing(x, y, 3.0) == pytest.approx(2.0)
    assert calibration.interpolate_crossing(x, y, 8.0) is None  # not bracketed
    assert calibration.interpolate_crossing([1, 2, 3], [1, np.nan, 5], 4.0) is None  # NaN segment skipped


def test_spearman_against_the_textbook_formula():
    # no ties: rho = 1 - 6 sum d^2 / (n (n^2 - 1)); d = (1, -1, 1, -1, 0) -> 1 - 24/120
    assert calibration.spearman([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(0.8)
    assert calibration.spearman([1, 2, 3], [10, 20, 30]) == pytest.approx(1.0)
    assert calibration.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert calibration.spearman([1, 2, 3, np.nan], [1, 2, 3, 0]) == pytest.approx(1.0)


def test_resistance_and_voltage_cap_are_degenerate_up_to_back_emf():
    """Eq. 1: T = k_T (E - k_EMF phidot) / R.  Scaling E and R together leaves the drive unchanged;
    only the back-EMF damping k_T k_EMF / R changes — which is why the calibration fits e_max alone."""
    opts = mj.SimOptions(dt=4e-3, duration=1.2, window=0.4)
    gait = mj.travelling_wave_gait(2, amplitude=2.0, frequency=2.0)
    gait2 = mj.Gait(amplitude=2 * gait.amplitude, phase=gait.phase, frequency=gait.frequency)
    no_emf = dict(back_emf_constant=0.0)
    u1 = float(mj.reward(mj.make_model(2, "H", "HM-4", resistance=10.0, **no_emf), gait, opts))
    u2 = float(mj.reward(mj.make_model(2, "H", "HM-4", resistance=20.0, **no_emf), gait2, opts))
    assert u1 > 1e-3 and u2 == pytest.approx(u1, rel=1e-10)
    v1 = float(mj.reward(mj.make_model(2, "H", "HM-4", resistance=10.0), gait, opts))
    v2 = float(mj.reward(mj.make_model(2, "H", "HM-4", resistance=20.0), gait2, opts))
    rel = abs(v2 - v1) / abs(v1)
    assert 0 < rel < 1e-2, rel  # the back-EMF term is there, and small


def test_end_to_end_tiny(tmp_path):
    base = SweepSettings(noa=(2,), stiffness=("H",), hm=("HM-2", "HM-4"), repeats=1, updates=2, rollouts=6,
                         elite=3, duration=0.6, window=0.3, refine=False)
    case = (2, "H", "HM-4")
    first = calibration.fit_amplitude_cap(base, tmp_path / "fit", grid=(1.0, 5.0), case=case, target_cm_s=-1.0,
                                          progress=False)
    lo, hi = (g["speed_cm_s"] for g in first["grid"])
    assert first["amplitude_max_V"] is None and lo < hi  # target not bracketed; more voltage, faster
    # Aim at the midpoint: the fit (its sweeps resume from the finished folders, nothing reruns)
    # must interpolate linearly to the midpoint voltage, and the study must run around that cap.
    res = calibration.run_calibration(base, tmp_path, grid=(1.0, 5.0), case=case, target_cm_s=(lo + hi) / 2,
                                      progress=False, only=("baseline", "R x2, e_max x2 (same torque cap)"))
    assert res["fit"]["amplitude_max_V"] == pytest.approx(3.0)
    rows = res["sensitivity"]
    assert list(rows) == ["baseline", "R x2, e_max x2 (same torque cap)"]
    assert rows["baseline"]["amplitude_max_V"] == pytest.approx(3.0)
    assert rows["R x2, e_max x2 (same torque cap)"]["resistance_ohm"] == 2 * base.resistance
    a, b = rows["baseline"]["speeds_cm_s"], rows["R x2, e_max x2 (same torque cap)"]["speeds_cm_s"]
    assert set(a) == {"noa2_H_HM-2", "noa2_H_HM-4"}
    for k in a:  # same torque cap: only the (small) back-EMF differs
        assert b[k] == pytest.approx(a[k], rel=0.1)
    md = (tmp_path / "calibration.md").read_text()
    assert "Interpolated cap: **e_max = 3.0 V**" in md and "| R x2, e_max x2 (same torque cap) | 20 |" in md
    saved = json.loads((tmp_path / "calibration.json").read_text())
    assert saved["fit"]["amplitude_max_V"] == pytest.approx(3.0)
    assert (tmp_path / "sensitivity" / "baseline" / "summary.md").is_file()


def _write_case(folder, noa, st, hm, speed, balancing):
    from mubot_jax.study.cases import case_name

    name = case_name(noa, st, hm)
    from mubot_jax.study.sweep import SUMMARY_KEYS

    # a complete record (the reader checks every key the report uses), with what this test varies
    summary = {**dict.fromkeys(SUMMARY_KEYS), "best_repeat": 0, "speed_cm_s": speed,
               "speed_BL_s": None if speed is None else speed / 20, "balancing_mechanism": balancing}
    rec = {"case": {"name": name, "noa": noa, "stiffness": st, "hm": hm}, "summary": summary,
           "repeats": [{"final_speed_cm_s": speed, "best_gait": {}}]}
    (folder / "cases").mkdir(parents=True, exist_ok=True)
    (folder / "cases" / f"{name}.json").write_text(json.dumps(rec))


def test_summarize_sweep_with_diverged_cases(tmp_path):
    """A case whose best repeat diverged has no speed and no balancing mechanism; the summary must
    still rank the others, and an all-diverged sweep must summarise to 'no case' rather than raise."""
    some = tmp_path / "some"
    _write_case(some, 2, "H", "HM-3", 5.0, "pressure")
    _write_case(some, 2, "H", "HM-4", None, None)  # diverged
    _write_case(some, 4, "H", "HM-3", 7.0, "drag")
    _write_case(some, 4, "H", "HM-4", 9.0, "pressure")
    r = calibration.summarize_sweep(some)
    assert r["n_valid"] == 3 and r["fastest"]["case"] == "noa4_H_HM-4" and r["slowest"]["case"] == "noa2_H_HM-3"
    assert r["balancing"]["HM-4"] in ("pressure (1/2)", "none (diverged) (1/2)")
    assert r["speed_rises_with_noa"] == "1/2"  # the HM-4 pair has a NaN: it cannot rise
    md = calibration.markdown(None, {"baseline": {**r, "resistance_ohm": 10.0, "amplitude_max_V": 2.68,
                                                  "frequency_band_Hz": [0.5, 2.5], "spearman_vs_baseline": 1.0}})
    assert "4/HM-4/H 9" in md
    none = tmp_path / "none"
    _write_case(none, 2, "H", "HM-3", None, None)
    _write_case(none, 2, "H", "HM-4", None, None)
    r = calibration.summarize_sweep(none)
    assert r["n_valid"] == 0 and r["fastest"]["case"] is None
    assert r["balancing"] == {"HM-3": "none (diverged) (1/1)", "HM-4": "none (diverged) (1/1)"}
    md = calibration.markdown(None, {"all diverged": {**r, "resistance_ohm": 10.0, "amplitude_max_V": 2.68,
                                                      "frequency_band_Hz": [0.5, 2.5],
                                                      "spearman_vs_baseline": float("nan")}})
    assert "| all diverged |" in md
