"""The reproduction study's machinery (mubot_jax.campaign.reproduction): the bracketing fit of the
voltage cap on tiny sweeps, and the report table."""

from __future__ import annotations

import pytest

from mubot_jax.campaign import calibration, reproduction
from mubot_jax.campaign.scorecard import CLAIMS
from mubot_jax.study.sweep import SweepSettings

TINY = SweepSettings(noa=(2,), stiffness=("H",), hm=("HM-4",), repeats=1, updates=2, rollouts=6, elite=3,
                     duration=0.6, window=0.3, refine=False)
CASE = (2, "H", "HM-4")


def test_bracketing_fit_steps_until_it_brackets_then_interpolates(tmp_path):
    # an unreachable target: the search steps down from the start and gives up after max_steps
    miss = calibration.fit_cap_bracketing(TINY, tmp_path, start=2.0, target_cm_s=-1.0, case=CASE, step=1.25,
                                           max_steps=1, progress=False)
    assert miss["amplitude_max_V"] is None
    assert [t["amplitude_max_V"] for t in miss["trials"]] == [2.0, 1.6]
    s_hi, s_lo = (t["speed_cm_s"] for t in miss["trials"])
    assert s_lo < s_hi  # less voltage, slower
    # aim between the two trials: the same folders resume (nothing reruns) and the fit interpolates
    # linearly between them — a quarter of the way from the slower one gives a quarter of the step
    target = s_lo + 0.25 * (s_hi - s_lo)
    hit = calibration.fit_cap_bracketing(TINY, tmp_path, start=2.0, target_cm_s=target, case=CASE, step=1.25,
                                          progress=False)
    assert [t["speed_cm_s"] for t in hit["trials"]] == [s_hi, s_lo]
    assert hit["amplitude_max_V"] == pytest.approx(1.6 + 0.25 * 0.4, abs=0.005)


def test_markdown_lists_every_claim_and_variant():
    card = {"claims": {c: {"verdict": "partly", "this_sweep": f"{c} measured"} for c in CLAIMS},
            "line": "0 of 8 reproduced, 8 partly"}
    rows = {
        "default": {"label": "default model", "fit": {"amplitude_max_V": 2.1,
                                                      "trials": [{"amplitude_max_V": 2.68, "speed_cm_s": 15.0}]},
                    "scorecard": card, "fastest": "noa6_L_HM-4", "fastest_cm_s": 14.0, "slowest": "noa2_H_HM-2",
                    "slowest_cm_s": 4.1, "slowest_prediction": {"speed_cm_s": 4.1, "error": -0.05}},
        "ar2": {"label": "stiffness AR²", "fit": {"amplitude_max_V": None, "trials": []}, "scorecard": None},
    }
    md = reproduction.markdown(rows, "mubot-jax reproduce")
    for c in CLAIMS:
        assert f"| {c} | **partly**: {c} measured | – |" in md
    assert "| default model | 2.1 (2.68 → 15) | 6/HM-4/L 14 | 2/HM-2/H 4.1 | 4.1 (-5.0%) |" in md
    assert "| stiffness AR² | – () | – | – | – (–) |" in md
    assert "`mubot-jax reproduce`" in md


def test_bracketing_stops_when_a_step_moves_the_speed_away(tmp_path, monkeypatch):
    """Speed that falls as the cap rises past its best (joints folding over): the search stops after
    the first step away from the target, tries the other side of the start once, and fits no cap
    when that moves away too, saying why, instead of stepping on."""
    def speed_of(cap):  # a peak of 11.9 cm/s at 2.68 V, below the 13.3 target
        return 11.9 - 4.0 * abs(cap - 2.68)

    monkeypatch.setattr(calibration, "run_sweep", lambda s, folder, **kw: folder.mkdir(parents=True))
    monkeypatch.setattr(calibration, "case_speed_cm_s",
                        lambda folder, *case: speed_of(float(folder.name[len("e_max_"):-1])))
    res = calibration.fit_cap_bracketing(TINY, tmp_path, start=2.68, target_cm_s=13.3, case=CASE, progress=False)
    assert [t["amplitude_max_V"] for t in res["trials"]] == [2.68, 3.35, 2.144]
    assert res["amplitude_max_V"] is None and res["note"].count("moved away") == 2
    # a peak above the target below the start: the way back down finds the bracket
    monkeypatch.setattr(calibration, "case_speed_cm_s",
                        lambda folder, *case: 14.0 - 4.0 * abs(float(folder.name[len("e_max_"):-1]) - 2.2))
    back = calibration.fit_cap_bracketing(TINY, tmp_path / "back", start=2.68, target_cm_s=13.3, case=CASE,
                                          progress=False)
    assert [t["amplitude_max_V"] for t in back["trials"]] == [2.68, 3.35, 2.144]
    assert back["note"] is None and 2.144 < back["amplitude_max_V"] < 2.68
    ok = calibration.fit_cap_bracketing(TINY, tmp_path / "ok", start=2.68, target_cm_s=11.0, case=CASE,
                                        progress=False)  # above the peak's other side: down from 2.68 brackets
    assert ok["note"] is None and ok["amplitude_max_V"] is not None


def test_a_subset_run_keeps_the_other_columns(tmp_path, monkeypatch):
    """`reproduce --only X` into a folder that holds earlier results keeps their columns in the
    report (and the order of VARIANTS), replacing only what it ran."""
    def fake_variant(base, out, progress=True):
        return {"settings": {"stiffness_scale": base.model_options.stiffness_scale}, "folder": str(out),
                "fit": {"amplitude_max_V": None, "trials": [], "note": f"fake {base.model_options.stiffness_scale}"},
                "scorecard": None}

    monkeypatch.setattr(reproduction, "run_variant", fake_variant)
    first = reproduction.run_reproduction(out=tmp_path, only=("ar2",), progress=False)
    assert list(first) == ["ar2"]
    second = reproduction.run_reproduction(out=tmp_path, only=("literal",), progress=False,
                                           command="mubot-jax reproduce --only literal")
    assert list(second) == ["ar2", "literal"]
    md = (tmp_path / "reproduction.md").read_text()
    assert "fake ar2" in md and "fake literal" in md and "earlier runs" in md
