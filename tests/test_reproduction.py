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


def test_the_fit_brackets_the_best_speed_found_at_or_below_each_cap(tmp_path, monkeypatch):
    """The optimum over the gait box cannot slow down as the cap rises (a larger cap's box holds
    every gait of a smaller one), so a trial slower than one at a smaller cap is a search that
    missed its optimum: the fit brackets the best speed found at or below each cap.  (Before, such
    a trial was read as the joints folding over, and a bracket on the falling side fitted a cap.)"""
    def fake(speed_of):
        monkeypatch.setattr(calibration, "case_speed_cm_s",
                            lambda folder, *case: speed_of(float(folder.name[len("e_max_"):-1])))

    monkeypatch.setattr(calibration, "run_sweep", lambda s, folder, **kw: folder.mkdir(parents=True, exist_ok=True))
    # searches that fail above 2.68 V (what the literal stiffness reading met): 16.3 cm/s at 2.68 V and
    # 9.7 at 3.35 V.  The falling side is no bracket: the fit steps down until the best speed found
    # at or below a cap falls under the target
    speed = lambda cap: 9.7 if cap > 3 else 10.0 + 2.0 * cap if cap < 2 else 15.4 + (cap - 2.0)  # noqa: E731
    fake(speed)
    res = calibration.fit_cap_bracketing(TINY, tmp_path / "a", start=2.68, target_cm_s=13.3, case=CASE, progress=False)
    assert [t["amplitude_max_V"] for t in res["trials"]] == [2.68, 2.144, 1.715, 1.372]
    lo, hi = speed(1.372), speed(1.715)
    assert res["amplitude_max_V"] == pytest.approx(1.372 + (13.3 - lo) / (hi - lo) * (1.715 - 1.372), abs=0.006)
    assert res["envelope_note"] is None  # no trial slower than a smaller cap's here
    # a failed search above the start: the envelope keeps the better speed, the stop is said
    fake(lambda cap: 11.9 - 4.0 * abs(cap - 2.68))  # a peak of 11.9 cm/s at 2.68 V, below the target
    miss = calibration.fit_cap_bracketing(TINY, tmp_path / "b", start=2.68, target_cm_s=13.3, case=CASE,
                                          progress=False)
    assert [t["amplitude_max_V"] for t in miss["trials"]] == [2.68, 3.35, 2.144, 1.715]
    assert miss["amplitude_max_V"] is None and "stopped rising" in miss["note"] and "no cap fits" in miss["note"]
    assert [t["best_up_to_cm_s"] for t in miss["trials"]][:2] == [11.9, 11.9]
    assert "the search at 3.35 V swam" in miss["envelope_note"]
    # a smaller box holds a faster gait than the start's search found: found below the start
    fake(lambda cap: 14.0 - 4.0 * abs(cap - 2.2))
    back = calibration.fit_cap_bracketing(TINY, tmp_path / "c", start=2.68, target_cm_s=13.3, case=CASE,
                                          progress=False)
    assert [t["amplitude_max_V"] for t in back["trials"]] == [2.68, 3.35, 2.144, 1.715]
    assert back["note"] is None and 1.715 < back["amplitude_max_V"] < 2.144  # on the rising side, not above 2.2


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
