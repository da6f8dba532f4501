"""The per-case analyses behind Figs. 5–7 (mubot_jax.study.analysis), on signals whose answers are
known in closed form, and the momentum balance of a steady swim."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.physics.diagnostics import MECHANISMS
from mubot_jax.study import analysis


def test_fundamental_phase_recovers_amplitude_and_lag():
    t = np.arange(0, 2.0, 0.04)  # whole periods at 2 Hz, the sweep's sample spacing
    for amp, theta in ((0.3, 0.0), (0.05, 0.37), (1.2, 0.93)):
        x = 0.1 + amp * np.cos(2 * np.pi * (2.0 * t - theta))
        a, th = analysis.fundamental_phase(t, x, 2.0)
        assert a == pytest.approx(amp, rel=1e-10)
        assert (th - theta + 0.5) % 1.0 - 0.5 == pytest.approx(0.0, abs=1e-10)


def test_travelling_wave_of_known_lag_gives_its_wavelength():
    """φ_j(t) = A cos(2π(f t − j Δ)): a wave travelling tail-ward at Δ cycles per segment, so its
    wavelength is l/Δ; the lags are wrapped, so Δ close to ½ and phases across the 0/1 seam work."""
    f, seg = 1.7, 0.0274
    t = np.arange(0, 1 / f * 3, 1e-3)
    for delta in (0.07, 0.25, 0.45, -0.2):
        thetas = [analysis.fundamental_phase(t, 0.2 * np.cos(2 * np.pi * (f * t - j * delta + 0.9)), f)[1]
                  for j in range(6)]
        lag = analysis.wave_lag(thetas)
        assert lag == pytest.approx(delta, abs=1e-9)
        assert seg / lag == pytest.approx(seg / delta, rel=1e-8)
    assert math.isnan(analysis.wave_lag([0.3]))


def test_midline_fit_of_a_known_travelling_wave_gives_its_wavelength():
    """y(s, t) = A(s) cos(2π(f t − s/λ)) on points along a body that swims along u at speed U,
    seen in the world (rotated, translated, a constant lateral offset of the COM): the midline fit
    returns λ exactly — with a growing amplitude envelope, phases that cross the 0/1 seam (λ shorter
    than the body, down to twice the largest point spacing, the sampling limit), a head-ward wave
    (λ < 0) and a wave longer than the body."""
    f, U, heading = 1.7, 0.05, 0.8
    t = np.arange(0, 3 / f, 1e-3)
    arc = np.array([0.0, 0.0274, 0.0548, 0.0822, 0.1096, 0.1396])  # NoA 3: head tip, joints, fin tip
    u = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-u[1], u[0]])
    origin = np.array([0.3, -0.1])
    for lam in (0.12, 0.062, -0.2, 0.8):
        env = 0.004 + 0.05 * (arc / arc[-1]) ** 2  # fish-like: small at the head, large at the tail
        lateral = env * np.cos(2 * np.pi * (f * t[:, None] - arc / lam))  # (T, K)
        along = U * t[:, None] - arc  # the head tip leads
        points = origin + along[..., None] * u + (lateral + 0.01)[..., None] * n
        com = origin + (U * t[:, None] - 0.06) * u + 0.01 * n  # lateral offset: the fit removes it
        wl, amps, phases = analysis.midline_wave(t, points, com, u, arc, f)
        assert wl == pytest.approx(lam, rel=1e-9)
        np.testing.assert_allclose(amps, env, rtol=1e-9)
        np.testing.assert_allclose(np.diff(phases), np.diff(arc) / lam, atol=1e-9)  # unwrapped
    # a standing wave: no phase slope, an unbounded wavelength
    still = 0.02 * np.cos(2 * np.pi * f * t[:, None]) * np.ones_like(arc)
    points = origin + (U * t[:, None] - arc)[..., None] * u + still[..., None] * n
    com = origin + U * t[:, None] * u
    assert abs(1 / analysis.midline_wave(t, points, com, u, arc, f)[0]) < 1e-9


def test_window_is_half_open():
    """[T − window, T): for samples over whole periods each phase is counted once."""
    opts = mj.SimOptions(dt=4e-3, duration=6.0, window=2.0, save_every=10)
    t = np.arange(0, opts.n_steps // opts.save_every + 1) * opts.dt * opts.save_every
    win = analysis.window_mask(t, opts)
    assert win.sum() == 50  # 2 s at 25 samples/s, T itself excluded
    assert t[win][0] == pytest.approx(4.0) and t[win][-1] == pytest.approx(6.0 - 0.04)
    # the mean of a sinusoid over whole periods is exactly 0 on the half-open window, not on the closed one
    x = np.sin(2 * np.pi * 2.0 * t)
    assert abs(x[win].mean()) < 1e-12
    closed = (t >= 4.0 - 1e-9) & (t <= 6.0 + 1e-9)
    assert abs(np.cos(2 * np.pi * 2.0 * t)[closed].mean() - 1 / 51) < 1e-9  # one phase counted twice


@pytest.mark.slow
def test_window_mean_thrusts_of_a_steady_swim_sum_to_zero():
    """Body momentum is periodic in a steady swim, so the window-mean fluid forces along the swimming
    direction (all mechanisms, all links) sum to ≈ 0 — the balance Figs. 6–7 decompose.  Sign
    errors in any mechanism's projection would leave a residual of that mechanism's size.  The same
    swim's Strouhal and Reynolds numbers are checked against their definitions."""
    model = mj.make_model(2, "H", "HM-4")
    gait = mj.make_gait([2.5, 2.5], [0.0, 0.75], 2.0)
    opts = mj.SimOptions(dt=4e-3, duration=5.0, window=2.0)
    a = analysis.analyze(model, gait, opts)
    thrust = a["thrust_total_N"]
    assert set(thrust) == set(MECHANISMS)
    scale = max(abs(v) for v in thrust.values())
    assert scale > 1e-4  # a real swim: the mechanisms' means are of order 0.1–1 mN
    assert abs(sum(thrust.values())) < 0.03 * scale, thrust
    assert thrust["friction"] < 0 < a["speed_sim_m_s"]  # friction resists a forward swim
    # per-link thrusts add up to the totals
    for m in MECHANISMS:
        assert sum(a["thrust_per_link_N"][m]) == pytest.approx(thrust[m], rel=1e-9, abs=1e-15)
    # U/(lf) uses the reward when given
    b = analysis.analyze(model, gait, opts, reward=0.05)
    assert b["U_over_lf"] == pytest.approx(0.05 / (float(model.segment_length) * 2.0))
    # the fin tip's peak-to-peak excursion about the path is about twice its fundamental's amplitude
    # about the centre of mass (they differ by the body's lateral recoil and the harmonics); St and
    # Re follow from it, the frequency, the speed and the body length, with the reward when given
    tip = a["fin_tip_excursion_m"]
    assert 0.75 < tip / (2 * a["midline_amplitude_m"][-1]) < 1.25, (tip, a["midline_amplitude_m"][-1])
    body = float(model.body_length)
    assert a["strouhal"] == pytest.approx(2.0 * tip / a["speed_sim_m_s"], rel=1e-12)
    assert a["reynolds"] == pytest.approx(a["speed_sim_m_s"] * body / 1e-6, rel=1e-12)
    assert b["strouhal"] == pytest.approx(2.0 * tip / 0.05, rel=1e-12) and b["fin_tip_excursion_m"] == tip


def test_strouhal_and_reynolds_numbers_in_closed_form():
    n = analysis.swimming_numbers(0.05, 2.0, 0.02, 0.25)
    assert n["strouhal"] == pytest.approx(0.8) and n["reynolds"] == pytest.approx(12500.0)
    assert analysis.swimming_numbers(0.05, 2.0, 0.02, 0.25, viscosity=2e-6)["reynolds"] == pytest.approx(6250.0)
    for still in (0.0, -0.01, float("nan")):  # a swimmer that does not advance has neither
        assert all(np.isnan(v) for v in analysis.swimming_numbers(still, 2.0, 0.02, 0.25).values())
