"""The controlled experiments of the reproduction study (mubot_jax.campaign.experiments): the physics
their argument rests on, and that each runs what it says on tiny budgets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mubot_jax.physics.diagnostics import diagnose
from mubot_jax.physics.gait import make_gait
from mubot_jax.physics.rollout import SimOptions, simulate
from mubot_jax.campaign import experiments
from mubot_jax.study.cases import make_model
from mubot_jax.campaign.scorecard import CLAIMS
from mubot_jax.study.sweep import SweepSettings, run_sweep

TINY = SweepSettings(noa=(2,), stiffness=("H",), hm=("HM-2",), repeats=1, updates=2, rollouts=6, elite=3,
                     duration=0.6, window=0.3, refine=False)


def _am_and_impulse(model, gait, dt):
    opts = SimOptions(dt=dt, duration=2.0, window=1.0, save_every=1)
    traj = simulate(model, gait, options=opts)
    d = diagnose(model, gait, traj)
    t = np.asarray(traj.t)
    sel = t >= 1.0 - 1e-12
    am = np.asarray(d.force_world["added_mass"]).sum(axis=1)[sel]
    imp = np.asarray(d.impulse_fluid)[sel]
    ts = t[sel]
    mean = np.array([experiments._time_mean(am[:, k], ts) for k in (0, 1)])
    return mean, -(imp[-1] - imp[0]) / (ts[-1] - ts[0]), np.abs(am).max()


@pytest.mark.parametrize("hm", ["HM-2", "HM-4"])
def test_mean_added_mass_force_is_minus_the_fluid_impulse_change(hm):
    """The premise of the C4 experiment: the added-mass (reactive) force on the chain is −dI/dt of the
    fluid's Kirchhoff impulse, so its window mean is −ΔI/T.  The trapezoid mean of the sampled force
    and the exact −ΔI/T differ only by the quadrature error, which falls 4× when dt halves."""
    model = make_model(2, "H", hm)
    gait = make_gait([2.0, 1.5], [0.0, 0.3], 1.3)
    errs = []
    for dt in (4e-3, 2e-3):
        mean, minus_di, scale = _am_and_impulse(model, gait, dt)
        errs.append(np.abs(mean - minus_di).max())
        assert errs[-1] < 1e-3 * scale  # the identity, far inside the force's own size
    assert 3.0 < errs[0] / errs[1] < 5.0  # second order: a quadrature error, not a missing term


def test_added_mass_window_reads_the_best_gaits_of_a_sweep(tmp_path):
    run_sweep(TINY, tmp_path / "sweep", progress=False, log=None)
    res = experiments.added_mass_window(TINY, tmp_path / "sweep", windows=(0.2, 0.4), transient=0.2)
    assert res["hm"] == "HM-2" and [r["case"] for r in res["cases"]] == ["noa2_H_HM-2"]
    ws = res["cases"][0]["windows"]
    assert [w["window_s"] for w in ws] == [0.2, 0.4]
    for w in ws:
        assert w["added_mass_thrust_N"] == pytest.approx(w["minus_dI_over_T_N"], rel=0.05, abs=1e-7)
        assert w["friction_N"] < 0  # friction resists forward swimming
    md = "\n".join(experiments.markdown({"added_mass_window": res}, None))
    assert "| 2/HM-2/H |" in md


def test_a_sweep_experiment_changes_only_its_field(tmp_path):
    base = TINY
    res = experiments.run_sweep_experiment(base, {"fin_stiffness_ratio": 1.0}, tmp_path / "fin", progress=False)
    settings = json.loads((tmp_path / "fin" / "settings.json").read_text())["settings"]
    ref = base.to_dict()
    assert {k for k in ref if settings[k] != ref[k]} == {"fin_stiffness_ratio"}
    assert settings["fin_stiffness_ratio"] == 1.0
    case = json.loads((tmp_path / "fin" / "cases" / "noa2_H_HM-2.json").read_text())
    assert case["case"]["fin_stiffness_ratio"] == 1.0
    assert set(res["scorecard"]["claims"]) == set(CLAIMS)
    assert res["speeds_cm_s"]["noa2_H_HM-2"] is not None


def test_markdown_compares_each_experiment_with_the_default():
    card = {"claims": {c: {"verdict": "not", "this_sweep": f"{c} before"} for c in CLAIMS}, "line": "0 of 8"}
    after = {"claims": {c: {"verdict": "partly", "this_sweep": f"{c} after"} for c in CLAIMS}, "line": "0 of 8, 8 partly"}
    res = {"fin_spring_1": {"scorecard": after},
           "slowest_cap": {"case": "noa2_H_HM-2", "paper_cm_s": 4.32, "fitted_cap_V": 2.49, "amplitude_max_V": 2.9,
                           "trials": [{"amplitude_max_V": 2.49, "speed_cm_s": 3.7}]}}
    md = "\n".join(experiments.markdown(res, card))
    label = experiments.SWEEP_EXPERIMENTS["fin_spring_1"][0]
    assert f"### {label}" in md
    for cid in experiments.SWEEP_EXPERIMENTS["fin_spring_1"][2]:
        assert f"| {cid} | **not**: {cid} before | **partly**: {cid} after |" in md
    assert "**2.9 V**" in md and "2.49 V → 3.7" in md
    assert "drag_quarter" not in md  # an experiment not run is not reported
