"""Certified refinement of gaits in the bounded box (mubot_jax.optimise.refine): never worse than the
start and better when the start is not optimal, a finite-difference check of the optimality
certificate in every feasible direction, projection of infeasible starts, the active bounds and the
cap's KKT multiplier vs a finite difference of the refined reward, and the swim count vs the
evaluations actually made (float64, conftest).

Gradient compilations are expensive on a 2-core CPU, so everything here runs one compiled kernel:
the refinement's forward-mode gait gradient at NoA 2, a 0.5 s swim (reward on the last 0.2 s),
B = 2 searches, float64 (tests/test_gradients.py compiles the same program and pins it to the
adjoint); the finite-difference probes reuse it too (its rewards, two gaits per call).  Within a
whole test session the kernel is compiled once.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.optimise import ephe, refine
from mubot_jax.physics import gradients

OPTS = mj.SimOptions(dt=4e-3, duration=0.5, window=0.2)
NOA = 2
TOL = 1e-4  # m/s per scaled unit; the refined rewards here are ≈ 4 cm/s
H = 0.01  # finite-difference probe, scaled units (1 % of the cap / band, 0.01 cycle)


@pytest.fixture(scope="module")
def model():
    return mj.make_model(noa=NOA, stiffness="H", hm="HM-3")


@pytest.fixture(scope="module")
def config():
    return ephe.EPHEConfig(noa=NOA)


@pytest.fixture(scope="module")
def starts():
    """Two random gaits strictly inside the default box."""
    rng = np.random.default_rng(0)
    return mj.Gait(amplitude=rng.uniform(0.5, 2.0, (2, NOA)),
                   phase=np.c_[np.zeros(2), rng.uniform(0.0, 1.0, 2)],
                   frequency=rng.uniform(0.8, 2.2, 2))


@pytest.fixture(scope="module")
def refined(model, starts, config):
    return refine.refine_gaits(model, starts, OPTS, config, max_steps=60, tol=TOL)


def _vector(gaits):
    """γ (B, 2·NoA) of Eq. 15 as numpy."""
    return np.asarray(mj.gait_to_vector(gaits), dtype=float)


def _rewards(model, x):
    """Rewards of gait vectors x (n, 2·NoA) (Eq. 15 layout), two per call of the shared kernel."""
    x = np.asarray(x, dtype=float)
    pad = -len(x) % 2
    xp = np.concatenate([x, np.repeat(x[-1:], pad, axis=0)])
    out = [np.asarray(gradients.batch_reward_and_gait_grad(model, mj.vector_to_gait(xp[i:i + 2]), OPTS)[0])
           for i in range(0, len(xp), 2)]
    return np.concatenate(out)[:len(x)]


def _probes(x, lo, hi, scale):
    """Feasible probes of one gait vector x (D,): ±H (scaled) along every free coordinate, and only
    into the box along a coordinate at a bound.  Returns (n, D) points."""
    out = []
    for i in range(len(x)):
        for sign in (1.0, -1.0):
            if (sign > 0 and x[i] >= hi[i]) or (sign < 0 and x[i] <= lo[i]):
                continue  # not a feasible direction
            p = x.copy()
            p[i] = np.clip(p[i] + sign * H * scale[i], lo[i], hi[i])
            out.append(p)
    return np.array(out)


def test_refined_is_never_worse_and_better_from_a_non_optimal_start(model, starts, config, refined):
    # the starts are not optimal: their residual is far above tol
    at_start = refine.refine_gaits(model, starts, OPTS, config, max_steps=0, tol=TOL)
    assert list(at_start.status) == ["max_steps"] * 2 and np.all(at_start.residual > 10 * TOL), at_start.residual
    np.testing.assert_allclose(refined.start_reward, at_start.reward, rtol=1e-12)
    assert np.all(refined.reward >= refined.start_reward)
    assert np.all(refined.reward > refined.start_reward + 1e-3), (refined.start_reward, refined.reward)
    assert np.all(refined.steps > 0) and list(refined.status) == ["converged"] * 2
    # the refined reward is the reward of the returned gaits (phases wrapped into [0, 1))
    assert np.all((refined.gaits.phase >= 0) & (refined.gaits.phase < 1))
    np.testing.assert_allclose(_rewards(model, _vector(refined.gaits)), refined.reward, rtol=1e-9)
    # the spectral projected gradient finds the same optimum from the same starts
    spg = refine.refine_gaits(model, starts, OPTS, config, max_steps=60, tol=TOL, method="spg")
    assert list(spg.status) == ["converged"] * 2 and np.all(spg.reward >= spg.start_reward)
    np.testing.assert_allclose(spg.reward, refined.reward, rtol=1e-5)
    # started at the optimum: certified at once, nothing moves
    again = refine.refine_gaits(model, refined.gaits, OPTS, config, max_steps=60, tol=TOL)
    assert list(again.steps) == [0, 0] and list(again.swims) == [1, 1] and np.all(again.converged)
    np.testing.assert_allclose(again.reward, refined.reward, rtol=1e-9)


def test_certificate_no_feasible_direction_improves(model, config, starts, refined):
    """At a converged point no probe of length H (scaled) in a feasible direction gains more than
    the first-order bound H·tol: ⟨g, δ⟩ ≤ residual·‖δ‖ (the second-order term is ≤ 0 at a local
    maximum).  The same probes at the (non-optimal) start do find a gain far above that bound."""
    assert np.all(refined.converged) and np.all(refined.residual <= TOL)
    lo, hi, scale = refine.box_bounds(NOA, refined.amplitude_max, refined.frequency_min, refined.frequency_max)
    x = _vector(refined.gaits)
    x_start = _vector(starts)
    for b in range(2):
        probes = _probes(x[b], lo[b], hi[b], scale[b])
        gain = _rewards(model, probes) - refined.reward[b]
        assert np.max(gain) <= H * TOL, (b, gain)
        # a probe per free coordinate and per active bound: 4 coordinates here, phase free
        assert len(probes) == 2 * 2 * NOA - len(refined.active[b]), refined.active[b]
        start_probes = _probes(x_start[b], lo[b], hi[b], scale[b])
        assert np.max(_rewards(model, start_probes) - refined.start_reward[b]) > 10 * H * TOL


def test_infeasible_starts_are_projected_and_bounds_named(model, config):
    cap, fmin, fmax = config.amplitude_max, config.frequency_min, config.frequency_max
    bad = mj.Gait(amplitude=np.array([[5.0, -0.3], [1.0, 1.0]]), phase=np.array([[0.0, 0.3], [0.0, 0.6]]),
                  frequency=np.array([3.0, 0.2]))
    res = refine.refine_gaits(model, bad, OPTS, config, max_steps=0, tol=TOL)
    assert list(res.projected) == [True, True]
    np.testing.assert_array_equal(res.start_gaits.amplitude, [[cap, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(res.start_gaits.frequency, [fmax, fmin])
    assert res.active[0] == ("amplitude_1=cap", "amplitude_2=0", "frequency=band_top")
    assert res.active[1] == ("frequency=band_bottom",)
    # the start reward is that of the projected gait; the multipliers read the gradient there
    clipped = _vector(res.start_gaits)
    np.testing.assert_allclose(res.start_reward, _rewards(model, clipped), rtol=1e-12)
    np.testing.assert_allclose(res.d_speed_d_cap, [res.grad.amplitude[0, 0], 0.0], rtol=1e-12)
    np.testing.assert_allclose(res.d_speed_d_band_top, [res.grad.frequency[0], 0.0], rtol=1e-12)
    np.testing.assert_allclose(res.d_speed_d_band_bottom, [0.0, res.grad.frequency[1]], rtol=1e-12)
    # the KKT residual, coordinate by coordinate: at the cap / band top only a negative gradient
    # counts, at 0 / the band bottom only a positive one, the phase always (scaled: cap, band, cycle)
    ga, gp, gf = res.grad.amplitude, res.grad.phase, res.grad.frequency
    band = fmax - fmin
    expected = [np.hypot.reduce([min(ga[0, 0], 0) * cap, max(ga[0, 1], 0) * cap, gp[0, 1], min(gf[0], 0) * band]),
                np.hypot.reduce([ga[1, 0] * cap, ga[1, 1] * cap, gp[1, 1], max(gf[1], 0) * band])]
    np.testing.assert_allclose(res.residual, expected, rtol=1e-12)
    assert gf[1] > 0 and res.residual[1] >= gf[1] * band  # f at the band bottom with ∂U/∂f > 0 counts
    with pytest.raises(ValueError, match="outside the box"):
        refine.refine_gaits(model, bad, OPTS, config, project=False)


def test_cap_multiplier_matches_finite_difference_of_the_refined_reward(model, config):
    """A low cap (0.5 V, 1/5 of the default) holds every amplitude: both searches end with
    amplitude_1 and amplitude_2 at their caps c(1 ∓ δ).  The envelope theorem's ∂U*/∂e_max
    (Σ ∂U/∂e_j over the capped amplitudes, m/s per V) agrees with the central difference of U* over
    the two caps (compared with the mean of the two multipliers, the midpoint's to O(δ²))."""
    c, delta = 0.5, 0.1
    caps = np.array([c * (1 - delta), c * (1 + delta)])
    start = mj.Gait(amplitude=np.full((2, NOA), 0.3), phase=np.array([[0.0, 0.2], [0.0, 0.2]]),
                    frequency=np.array([1.5, 1.5]))
    res = refine.refine_gaits(model, start, OPTS, config, max_steps=80, tol=1e-6, amplitude_max=caps)
    assert np.all(res.converged), (res.status, res.residual)
    for b in range(2):
        assert {"amplitude_1=cap", "amplitude_2=cap"} <= set(res.active[b]), res.active[b]
    np.testing.assert_array_equal(res.gaits.amplitude, np.repeat(caps[:, None], NOA, axis=1))
    assert np.all(res.d_speed_d_cap > 0)
    np.testing.assert_allclose(res.d_speed_d_cap, res.grad.amplitude.sum(axis=1), rtol=1e-12)
    fd = (res.reward[1] - res.reward[0]) / (caps[1] - caps[0])
    assert fd > 0 and abs(np.mean(res.d_speed_d_cap) / fd - 1) < 0.15, (res.d_speed_d_cap, fd)
    if "frequency=band_top" in res.active[0]:  # the band's multiplier is the gradient there, ≥ 0
        assert res.d_speed_d_band_top[0] == res.grad.frequency[0] >= 0


def test_swim_count_equals_evaluations_and_bad_trials_are_rejected(model, starts, config, monkeypatch):
    """Count the swims by wrapping the batched gradient.  First a plain run, whose two searches
    stop at different calls; then the wrapper makes the first trial look worse than its start
    (reward − 1 m/s) and the second diverge (NaN): both must be rejected (the line search shrinks),
    and the result is still never worse than the start."""
    calls, lanes = [], []
    corrupt = {"on": False}
    real = refine.batch_reward_and_gait_grad

    def counting(model_, gaits, options, **kw):
        v, gg = real(model_, gaits, options, **kw)
        calls.append(1)
        lanes.append(int(np.shape(gaits.frequency)[0]))
        if corrupt["on"] and len(calls) == 2:
            v = v - 1.0
        elif corrupt["on"] and len(calls) == 3:
            v = v * np.nan
        return v, gg

    monkeypatch.setattr(refine, "batch_reward_and_gait_grad", counting)
    for on, max_steps in ((False, 60), (True, 3)):
        calls.clear()
        lanes.clear()
        corrupt["on"] = on
        res = refine.refine_gaits(model, starts, OPTS, config, max_steps=max_steps, tol=TOL)
        assert res.calls == len(calls) and res.swims_total == sum(lanes) == 2 * len(calls)
        np.testing.assert_array_equal(res.swims, 1 + res.steps + res.rejected)
        assert int(np.max(res.swims)) == len(calls)  # the last search to stop was in every call
        assert np.all(res.reward >= res.start_reward)
        if not on:
            assert res.swims[0] != res.swims[1] and np.all(res.converged), res.swims
    assert np.all(res.rejected >= 2) and list(res.steps) == [3, 3] and list(res.status) == ["max_steps"] * 2
    assert np.all(res.reward > res.start_reward)
    monkeypatch.undo()
    np.testing.assert_allclose(_rewards(model, _vector(res.gaits)), res.reward, rtol=1e-9)


def test_record_is_json_ready(refined):
    rec = refine.refine_record(refined, 1)
    back = json.loads(json.dumps(rec, allow_nan=False))
    assert back["converged"] is True and back["status"] == "converged"
    assert back["reward_m_s"] == pytest.approx(float(refined.reward[1]))
    assert back["active_bounds"] == list(refined.active[1])
    assert back["swims"] == int(refined.swims[1]) and back["tol"] == TOL
    assert back["d_speed_d_cap_m_s_per_V"] == pytest.approx(float(refined.d_speed_d_cap[1]))
    gait = mj.gait_from_dict(back["gait"])
    np.testing.assert_allclose(gait.amplitude, refined.gaits.amplitude[1])
    with pytest.raises(ValueError, match="index"):
        refine.refine_record(refined, 2)


@pytest.mark.parametrize("kwargs, match", [
    ({"tol": 0.0}, "tol must be"), ({"tol": -1e-3}, "tol must be"), ({"tol": float("nan")}, "tol must be"),
    ({"max_steps": -1}, "max_steps"), ({"max_backtracks": 0}, "max_backtracks"),
    ({"config": ephe.EPHEConfig(noa=3)}, "config.noa=3"),
    ({"amplitude_max": [1.0, 2.0, 3.0]}, "amplitude_max"), ({"amplitude_max": -1.0}, "amplitude_max"),
    ({"frequency_min": 2.0, "frequency_max": 1.0}, "frequency_min < frequency_max"),
    ({"armijo": 1.0}, "armijo"), ({"method": "newton"}, "method must be one of"),
])
def test_bad_arguments_are_one_line_value_errors(model, starts, kwargs, match):
    with pytest.raises(ValueError, match=match) as info:
        refine.refine_gaits(model, starts, OPTS, **kwargs)
    assert "\n" not in str(info.value)


def test_mismatched_noa_and_non_finite_starts_are_rejected(model, starts):
    three = mj.Gait(amplitude=np.ones((2, 3)), phase=np.zeros((2, 3)), frequency=np.ones(2))
    with pytest.raises(ValueError, match="NoA=2"):
        refine.refine_gaits(model, three, OPTS)
    nan = mj.Gait(amplitude=np.array([[1.0, np.nan], [1.0, 1.0]]), phase=np.zeros((2, 2)), frequency=np.ones(2))
    with pytest.raises(ValueError, match="finite"):
        refine.refine_gaits(model, nan, OPTS)
