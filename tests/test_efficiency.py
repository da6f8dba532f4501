"""Swimming efficiency (docs/model.md §8): the analysis' power and cost numbers against the energy
budget and Eq. 1, a closed-form limit, an independent integration of Σ E·i over the stored swim;
the power objectives of the reward kernels (values against the diagnostics, gradients against
central differences) and their wiring into EPHE, gradient ascent and the CLI; the Pareto filter and
front; the sweep report's efficiency section.  float64 (tests/conftest.py); NoA 2, short swims, and
shapes shared between tests so that each kernel compiles once."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import types

import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.defaults import STANDARD_GRAVITY
from mubot_jax.physics.adjoint import CheckpointedReverse, PlainReverse, reward_scan
from mubot_jax.physics.gradients import batch_reward_and_grad
from mubot_jax.physics.model import link_constants
from mubot_jax.physics.rollout import Objective, SimOptions, batch_rewards, batch_speed_and_power, reward
from mubot_jax.study import analysis
from mubot_jax.presentation.pareto_figure import pareto_figure
from mubot_jax.study.pareto import non_dominated, pareto_front
from mubot_jax.xla import jit

NOA = 2
#: the analysed swim: two drive periods of transient, the window one whole period of the 2 Hz drive,
#: every step stored (so the analysis' window mean and the rollout's are the same sum)
SWIM = SimOptions(duration=1.0, window=0.5, save_every=1)
#: the objective/gradient shapes: short (gradients compile per shape)
TINY = SimOptions(duration=0.2, window=0.1)
#: w = 1 (m/s)/W: J = U − P̄_el, the kernel batch_speed_and_power and the Pareto front use too
UNIT = Objective("power-weighted", weight=1.0)
#: the FD batch: 2 perturbations × 4 gait coordinates (2·NoA); EPHE and the Pareto run use the same B
B_FD = 8


def model(**kw):
    return mj.make_model(noa=NOA, stiffness="H", hm="HM-3", **kw)


def gait(amplitude=(2.0, 2.3), frequency=2.0):
    return mj.make_gait(np.asarray(amplitude, float), [0.0, 0.8], frequency)


@pytest.fixture(scope="module")
def swim():
    """(model, gait, trajectory, diagnostics, analysis) of the analysed swim."""
    m, g = model(), gait()
    traj = mj.simulate(m, g, SWIM)
    return m, g, traj, mj.diagnose(m, g, traj), analysis.analyze(m, g, SWIM)


def window(traj, options=SWIM):
    return analysis.window_mask(np.asarray(traj.t), options)


# ---- the analysis' numbers ------------------------------------------------------------------------


def test_electrical_power_splits_into_joule_and_actuator_power_by_eq1(swim):
    """P̄_el = P̄_J + P̄_act exactly (Eq. E3: Eq. 1 times i, k_T = k_EMF), and each is the window
    mean of its diagnostic."""
    m, _, traj, d, a = swim
    win = window(traj)
    for key, series in (("electrical_power_W", d.electrical_power), ("joule_power_W", d.joule_power),
                        ("actuator_power_W", d.actuator_power)):
        assert a[key] == pytest.approx(float(np.mean(np.asarray(series)[win])), rel=1e-12)
    assert a["actuator_power_W"] > 0 and a["joule_power_W"] > 0
    assert a["electrical_power_W"] == pytest.approx(a["joule_power_W"] + a["actuator_power_W"], rel=1e-12)


def test_actuator_power_is_dissipated_fluid_power_plus_the_change_of_mechanical_energy(swim):
    """P̄_act = −⟨P_pressure + P_friction + P_drag⟩ + ΔE_mech/window (the added-mass power is the
    fluid kinetic energy's, inside E_mech): the energy budget of §8 over the window.  With
    trapezoidal means it closes to their O(dt²) (≈ 2e-4 of the gross scale); the analysis' left Riemann mean
    differs from it by the sum's end correction, O(dt) of the power's change over the window (the
    swim is not yet periodic), here a few 1e-3 of the power's gross scale."""
    _, _, traj, d, a = swim
    t = np.asarray(traj.t)
    win = window(traj)
    closed = np.append(np.flatnonzero(win), np.flatnonzero(win)[-1] + 1)  # samples at T − w … T
    span = t[closed[-1]] - t[closed[0]]
    e = np.asarray(d.mechanical_energy)
    fluid = sum(np.asarray(d.fluid_power[k]) for k in ("pressure", "friction", "drag"))
    act = np.asarray(d.actuator_power)
    mean = lambda x: np.trapezoid(x[closed], t[closed]) / span  # noqa: E731
    budget = -mean(fluid) + (e[closed[-1]] - e[closed[0]]) / span
    gross = np.mean(np.abs(act[win]))  # the scale of the cancelling terms
    print(f"P_act {a['actuator_power_W']:.6e} W (trapezoid {mean(act):.6e}), dissipated + dE/dt {budget:.6e} W, "
          f"gross {gross:.3e} W")
    assert abs(mean(act) - budget) < 1e-3 * gross
    assert abs(a["actuator_power_W"] - budget) < 1e-2 * gross
    # every term is ten times the trapezoid tolerance or more: leaving one out would not close it
    for k in ("pressure", "friction", "drag"):
        assert abs(mean(np.asarray(d.fluid_power[k]))) > 1e-2 * gross, k
    assert -mean(fluid) > 0  # the fluid takes energy out of the swimmer


def test_energy_per_metre_and_cost_of_transport_match_an_independent_integration(swim):
    """Σ E·i integrated (trapezoid) over the closed window from the stored states with Eq. 14 and
    Eq. 1 written out here, divided by the COM distance along the mean heading, is the energy per
    metre; the cost of transport is it per weight of the rigid links."""
    m, g, traj, _, a = swim
    t, q, qd, com = (np.asarray(x) for x in (traj.t, traj.q, traj.qd, traj.com))
    win = window(traj)
    sel = np.flatnonzero(win)
    sel = np.append(sel, sel[-1] + 1)  # the closed window [T − w, T]
    amp, phase, f = np.asarray(g.amplitude), np.asarray(g.phase).copy(), float(g.frequency)
    phase[0] = 0.0
    volts = amp * np.sin(2 * np.pi * (f * t[sel, None] + phase))  # Eq. 14
    current = (volts - float(m.back_emf_constant) * qd[sel, 3:3 + NOA]) / float(m.resistance)  # Eq. 1
    energy = np.trapezoid(np.sum(volts * current, axis=1), t[sel])
    heading = np.array([np.mean(np.cos(q[win, 2])), np.mean(np.sin(q[win, 2]))])
    distance = float(np.dot(com[sel[-1]] - com[sel[0]], heading / np.linalg.norm(heading)))
    assert distance > 0 and a["speed_sim_m_s"] > 0
    print(f"energy per metre: analysis {a['energy_per_metre_J_m']:.6g}, integrated {energy / distance:.6g} J/m")
    assert a["energy_per_metre_J_m"] == pytest.approx(energy / distance, rel=2e-3)
    assert a["energy_per_metre_J_m"] == pytest.approx(a["electrical_power_W"] / a["speed_sim_m_s"], rel=1e-12)
    mass = sum(float(x) for x in link_constants(m).mass)
    assert a["cost_of_transport"] == pytest.approx(a["energy_per_metre_J_m"] / (mass * STANDARD_GRAVITY), rel=1e-12)


def test_thrust_power_and_efficiencies_are_physical(swim):
    """Useful power = skin-friction resistance × U (Eq. E6); 0 < η ≤ P̄_act/P̄_el < 1 and
    0 < η_prop < 1 for a swimmer that advances (Eq. E7)."""
    _, _, _, _, a = swim
    u = a["speed_sim_m_s"]
    assert a["thrust_power_W"] == pytest.approx(-a["thrust_total_N"]["friction"] * u, rel=1e-12)
    ratio = a["actuator_power_W"] / a["electrical_power_W"]
    assert 0 < a["mechanical_efficiency"] <= ratio < 1
    assert 0 < a["propulsive_efficiency"] < 1
    assert a["mechanical_efficiency"] == pytest.approx(ratio * a["propulsive_efficiency"], rel=1e-12)


def test_back_emf_off_gives_the_closed_form_e_squared_over_2r(swim):
    """With k_EMF = 0 the current is E/R whatever the motion: over the window's whole period
    P̄_el = P̄_J = Σ e_j²/(2R).  The same drive with the back-EMF on draws less (the motion's
    EMF opposes the drive), so the limit is not met by accident; and without the ideal coil E3's
    split no longer holds (P̄_act ≠ 0 = P̄_el − P̄_J)."""
    m0, g = model(back_emf_constant=0.0), gait(amplitude=(1.3, 2.2))
    a = analysis.analyze(m0, g, SWIM)
    closed = float(np.sum(np.asarray(g.amplitude) ** 2)) / (2 * float(m0.resistance))
    assert a["electrical_power_W"] == pytest.approx(closed, rel=1e-12)
    assert a["joule_power_W"] == pytest.approx(closed, rel=1e-12)
    assert abs(a["actuator_power_W"]) > 1e-9
    on = analysis.analyze(model(), g, SWIM)
    assert abs(on["electrical_power_W"] - closed) > 1e-7 * closed


@pytest.mark.parametrize("speed", [0.0, -0.02, float("nan"), float("inf")])
def test_per_metre_values_are_nan_when_the_swimmer_does_not_advance(speed):
    win = np.ones(4, bool)
    diag = types.SimpleNamespace(electrical_power=np.full(4, 0.3), joule_power=np.full(4, 0.29),
                                 actuator_power=np.full(4, 0.01))
    e = analysis.efficiency_metrics(diag, win, speed, -1e-4, 0.01)
    assert math.isnan(e["energy_per_metre_J_m"]) and math.isnan(e["cost_of_transport"])
    assert e["electrical_power_W"] == pytest.approx(0.3)
    ok = analysis.efficiency_metrics(diag, win, 0.05, -1e-4, 0.01)
    assert ok["energy_per_metre_J_m"] == pytest.approx(6.0) and ok["cost_of_transport"] == pytest.approx(
        0.3 / (0.01 * STANDARD_GRAVITY * 0.05))


# ---- the objectives -----------------------------------------------------------------------------------


def test_objective_is_checked():
    assert SimOptions().objective == Objective() and not Objective().needs_power
    for bad in (dict(kind="energy"), dict(kind="power-weighted", weight=-1.0),
                dict(kind="power-weighted", weight=float("nan")), dict(kind="speed", weight=0.1),
                dict(kind="power-weighted", weight=0.1, budget=1.0), dict(kind="power-budget", budget=float("inf"))):
        with pytest.raises(ValueError):
            Objective(**bad)
    with pytest.raises(ValueError, match="objective"):
        SimOptions(objective="speed")
    assert hash(Objective("power-weighted", weight=0.1)) == hash(Objective("power-weighted", weight=0.1))


def test_power_objectives_of_the_rollout_match_the_diagnostics(swim):
    """J = U − w·P̄_el with P̄_el accumulated inside the rollout equal (to rounding) to the
    analysis' window mean of the diagnostics (the same left sum, computed independently); the
    budget form is U above the budget and pays w per watt above it."""
    m, g, _, _, a = swim
    u = float(reward(m, g, SWIM))
    p = a["electrical_power_W"]
    j1 = float(reward(m, g, dataclasses.replace(SWIM, objective=UNIT)))
    assert u - j1 == pytest.approx(p, rel=1e-10)
    low = Objective("power-budget", weight=2.0, budget=0.5 * p)
    high = Objective("power-budget", weight=2.0, budget=2.0 * p)
    assert float(reward(m, g, dataclasses.replace(SWIM, objective=low))) == pytest.approx(u - 2.0 * 0.5 * p, rel=1e-10)
    assert float(reward(m, g, dataclasses.replace(SWIM, objective=high))) == u


def test_every_reverse_mode_computes_the_same_power_objective():
    """The three reward integrations (batched adjoint, √N chunks, plain scan) and the forward kernel
    give the same J for a power objective (each accumulates P_el its own way)."""
    m, g = model(), gait()
    opts = dataclasses.replace(TINY, objective=UNIT)
    ref = float(reward(m, g, opts))
    scan = jit(reward_scan, static_argnames=("options", "reverse"))
    for rev in (CheckpointedReverse(), PlainReverse()):
        assert float(scan(m, g, opts, None, rev)) == pytest.approx(ref, rel=1e-12, abs=1e-15), rev
    speed = float(reward(m, g, TINY))
    assert abs(speed - ref) > 1e-3  # the power term is there


def _gait_vector(g):
    return np.concatenate([np.asarray(g.amplitude), np.asarray(g.phase)[1:], [float(g.frequency)]])


def _vector_gait(v):
    return mj.make_gait(v[:NOA], np.concatenate([[0.0], v[NOA:2 * NOA - 1]]), v[-1])


def test_power_objective_gradient_matches_central_differences():
    """∂J/∂(e_1, e_2, Ψ_2, f) of J = U − P̄_el from the batched adjoint against central differences
    of the forward kernel (float64).  P̄_el's gradient reaches the adjoint through the stored
    states' cotangents and the gait directly; a missing part would be off by the part."""
    m, g = model(), gait()
    opts = dataclasses.replace(TINY, objective=UNIT)
    lead = lambda x: np.asarray(x)[None]  # noqa: E731
    value, _, gg = batch_reward_and_grad(m, mj.Gait(lead(g.amplitude), lead(g.phase), lead(g.frequency)), opts)
    grad = np.concatenate([np.asarray(gg.amplitude)[0], np.asarray(gg.phase)[0, 1:], [float(gg.frequency[0])]])
    v0, h = _gait_vector(g), 1e-6
    rows = []
    for k in range(v0.size):
        for s in (1, -1):
            v = v0.copy()
            v[k] += s * h
            rows.append(v)
    rows = np.stack(rows)
    gaits = mj.make_gait(rows[:, :NOA], np.concatenate([np.zeros((B_FD, 1)), rows[:, NOA:2 * NOA - 1]], 1), rows[:, -1])
    j = np.asarray(batch_rewards(m, gaits, opts)).reshape(-1, 2)
    fd = (j[:, 0] - j[:, 1]) / (2 * h)
    print("adjoint", grad, "\nFD     ", fd)
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-9)
    # the speed's gradient alone is different: the power term contributes.  The speed's gradient by
    # the same central differences (a forward kernel, not a second gradient compilation)
    u = np.asarray(batch_rewards(m, gaits, TINY)).reshape(-1, 2)
    fd_speed = (u[:, 0] - u[:, 1]) / (2 * h)
    assert np.max(np.abs(fd_speed[:NOA] - grad[:NOA])) > 1e-3 * np.max(np.abs(grad[:NOA]))
    assert float(value[0]) == pytest.approx(float(reward(m, g, opts)), rel=1e-12)


def test_the_optimisers_maximise_the_objective_they_are_given():
    """EPHE's and gradient ascent's best values are the power objective of their best gaits (not
    the speed), and the options' objective is replaced, not mutated."""
    from mubot_jax.optimise import ephe
    from mubot_jax.optimise.gradient_ascent import optimize_gait
    from mubot_jax.optimise.policy_search import optimize_gait_ephe

    m = model()
    cfg = ephe.EPHEConfig(noa=NOA, rollouts=B_FD, elite=5)
    res = optimize_gait_ephe(m, TINY, restarts=1, updates=1, config=cfg, objective=UNIT)
    opts = dataclasses.replace(TINY, objective=UNIT)
    assert res.best_reward == pytest.approx(float(reward(m, res.best_gait, opts)), rel=1e-9)
    assert res.best_reward < float(reward(m, res.best_gait, TINY))  # J = U − P̄_el < U
    gres = optimize_gait(m, TINY, restarts=1, steps=1, objective=UNIT)
    assert gres.curves.shape == (2, 1) and np.all(np.isfinite(gres.curves))
    assert gres.best_reward == pytest.approx(float(reward(m, gres.best_gait, opts)), rel=1e-9)
    assert TINY.objective == Objective()
    with pytest.raises(ValueError, match="Objective"):
        optimize_gait_ephe(m, TINY, restarts=1, updates=1, config=cfg, objective="power")


def test_speed_and_power_of_a_batch():
    m = model()
    rows = np.tile(_gait_vector(gait()), (B_FD, 1))
    rows[:, 0] = np.linspace(0.5, 2.4, B_FD)
    gaits = mj.make_gait(rows[:, :NOA], np.concatenate([np.zeros((B_FD, 1)), rows[:, NOA:2 * NOA - 1]], 1), rows[:, -1])
    u, p = (np.asarray(x) for x in batch_speed_and_power(m, gaits, TINY))
    np.testing.assert_allclose(u, np.asarray(batch_rewards(m, gaits, TINY)), rtol=0, atol=0)
    # a larger first amplitude draws more power; without the back-EMF (~0.1 % of the drive) P_el is
    # Σ E_j²/R, here averaged over the window's steps with Eq. 14 written out
    assert np.all(np.diff(p) > 0)
    n1 = TINY.n_steps - TINY.n_window
    t = (n1 + np.arange(TINY.n_window)) * TINY.dt
    volts = rows[:, None, :NOA] * np.sin(2 * np.pi * (rows[:, None, -1:] * t[None, :, None]
                                                      + np.concatenate([[0.0], rows[0, NOA:2 * NOA - 1]])))
    closed = np.mean(np.sum(volts**2, axis=-1), axis=1) / float(m.resistance)
    np.testing.assert_allclose(p, closed, rtol=1e-2)


# ---- the Pareto front ---------------------------------------------------------------------------------


def test_non_dominated_filter_on_constructed_points():
    """Maximise benefit, minimise cost: (3, 1) dominates (2, 2) and (3, 1.5); (1, 0.5) and (4, 3)
    trade off; an exact duplicate of a front point stays; NaN points are neither kept nor dominate."""
    benefit = np.array([3.0, 2.0, 1.0, 4.0, 3.0, 3.0, np.nan, 10.0])
    cost = np.array([1.0, 2.0, 0.5, 3.0, 1.5, 1.0, 0.1, np.nan])
    front = non_dominated(benefit, cost)
    assert front.tolist() == [True, False, True, True, False, True, False, False]
    # brute force on random points: every kept point is undominated, every dropped one is dominated
    rng = np.random.default_rng(0)
    b, c = rng.normal(size=60), rng.normal(size=60)
    keep = non_dominated(b, c)
    for i in range(60):
        dominated = any(b[j] >= b[i] and c[j] <= c[i] and (b[j] > b[i] or c[j] < c[i]) for j in range(60))
        assert keep[i] == (not dominated)
    with pytest.raises(ValueError):
        non_dominated([1.0, 2.0], [1.0])


def test_pareto_labels_do_not_collide():
    """Weights whose points lie close together get labels that do not overlap (they were all put
    right-above their point); a point with no free place joins its neighbour's label."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Annotation

    from mubot_jax.study.pareto import ParetoResult

    w = np.array([0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0])
    speed = np.array([0.10, 0.0999, 0.0998, 0.0997, 0.0996, 0.08, 0.0799, 0.0798])
    cot = np.array([30.0, 29.95, 29.9, 29.85, 29.8, 20.0, 19.98, 19.96])
    n = len(w)
    gaits = mj.stack_gaits([mj.make_gait([1.0, 1.0], [0.0, 0.5], 2.0)] * n)
    res = ParetoResult(weights=w, speed_m_s=speed, electrical_power_W=cot / 10, energy_per_metre_J_m=cot,
                       cost_of_transport=cot, objective_m_s=speed, best_sampled_m_s=speed, gaits=gaits,
                       front=np.ones(n, bool), cost="cost_of_transport", mass_kg=0.01)
    fig = pareto_figure(res)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    labels = [a for a in fig.axes[0].texts if isinstance(a, Annotation)]
    boxes = [a.get_window_extent(renderer) for a in labels]
    assert not [(i, j) for i in range(len(boxes)) for j in range(i) if boxes[i].overlaps(boxes[j])]
    named = sorted(float(v) for a in labels for v in a.get_text().removeprefix("w=").split(", "))
    assert named == sorted(w.tolist())  # every weight is named once


def test_pareto_front_end_to_end(tmp_path, capsys):
    """Two weights × 5 rollouts × 1 update: each weight's numbers are its mean gait's speed and
    power (re-evaluated here), J = U − w·P̄_el, and the front is the filter of the numbers; the
    figure and the CLI run."""
    from mubot_jax.cli import main
    from mubot_jax.optimise import ephe

    m = model()
    cfg = ephe.EPHEConfig(noa=NOA, rollouts=B_FD // 2, elite=2)
    res = pareto_front(m, [0.0, 0.5], TINY, updates=1, config=cfg)
    assert res.speed_m_s.shape == (2,) and np.all(np.isfinite(res.electrical_power_W))
    for i, w in enumerate(res.weights):
        g = mj.Gait(*(np.asarray(x)[i] for x in (res.gaits.amplitude, res.gaits.phase, res.gaits.frequency)))
        assert res.speed_m_s[i] == pytest.approx(float(reward(m, g, TINY)), rel=1e-9, abs=1e-12)
        assert res.objective_m_s[i] == pytest.approx(res.speed_m_s[i] - w * res.electrical_power_W[i], rel=1e-12)
    assert res.front.tolist() == non_dominated(res.speed_m_s, res.cost_of_transport).tolist()
    doc = json.loads(json.dumps(res.to_dict()))
    assert doc["front"] == res.front.tolist() and len(doc["gaits"]) == 2
    fig = pareto_figure(res)
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["dominated", "Pareto front (non-dominated)"]
    with pytest.raises(ValueError, match="default speed objective"):
        pareto_front(m, [0.1], dataclasses.replace(TINY, objective=UNIT), updates=1, config=cfg)
    with pytest.raises(ValueError, match="weights"):
        pareto_front(m, [-0.1], TINY, updates=1, config=cfg)
    seen = []
    pareto_front(m, [0.0, 0.5], TINY, updates=2, config=cfg, callback=lambda *a: seen.append(a))
    assert [(d, n) for d, n, _ in seen] == [(1, 2), (2, 2)] and all(b.shape == (2,) for _, _, b in seen)
    assert np.all(seen[1][2] >= seen[0][2])  # the best so far of each search
    out = tmp_path / "front"
    capsys.readouterr()
    assert main(["pareto", "--noa", "2", "--stiffness", "H", "--hm", "3", "--duration", "0.2", "--window", "0.1",
                 "--weights", "0,0.5", "--updates", "1", "--rollouts", "5", "--elite", "2", "--out", str(out),
                 "--quiet-compile"]) == 0
    assert "EPHE updates (all weights)" in capsys.readouterr().err  # a progress bar while it searches
    stored = json.loads((out / "pareto.json").read_text())
    assert stored["weights"] == [0.0, 0.5] and (out / "pareto.png").stat().st_size > 0
    assert stored["software"]["mubot_jax"] == mj.__version__


# ---- the command line ------------------------------------------------------------------------------------


def test_objective_flags_are_checked_before_jax_loads():
    code = (
        "import sys\n"
        "from mubot_jax.cli import build_parser\n"
        "p = build_parser()\n"
        "bad = (['optimize', '--objective', 'energy'], ['optimize', '--power-weight', '-1'],\n"
        "       ['optimize', '--power-weight', 'nan'], ['optimize', '--power-budget', 'inf'],\n"
        "       ['pareto', '--weights', '0,99', '--out', 'x'], ['optimize', '--help'])\n"
        "codes = []\n"
        "for argv in bad:\n"
        "    try:\n"
        "        p.parse_args(argv)\n"
        "        codes.append(0)\n"
        "    except SystemExit as exc:\n"
        "        codes.append(exc.code)\n"
        "print(codes, 'jax' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[2, 2, 2, 2, 2, 0] False", proc.stdout
    flat = " ".join(proc.stdout.split()).replace("- ", "-")  # argparse wraps the help at hyphens too
    assert "default 0.05 for power-weighted, 1 for power-budget" in flat and "default 0.5; power-budget only" in flat
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 5  # one line each


def test_objective_flags_that_do_not_fit_are_one_line(capsys):
    from mubot_jax.cli import main

    for argv in (["optimize", "--power-weight", "0.1"], ["optimize", "--objective", "power-weighted",
                                                         "--power-budget", "1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--power-" in err[0] and "needs --objective" in err[0]


def test_optimize_with_a_power_objective_writes_it_and_the_gaits_cost(tmp_path, capsys):
    from mubot_jax.cli import main

    out = tmp_path / "best.json"
    assert main(["optimize", "--method", "ephe", "--noa", "2", "--stiffness", "H", "--hm", "3", "--duration", "0.2",
                 "--window", "0.1", "--updates", "1", "--rollouts", str(B_FD), "--elite", "4",
                 "--objective", "power-weighted", "--power-weight", "1", "--out", str(out), "--quiet-compile"]) == 0
    printed = capsys.readouterr().out
    assert "objective: power-weighted" in printed and "P̄_el" in printed
    doc = json.loads(out.read_text())
    assert doc["objective"] == {"kind": "power-weighted", "weight": 1.0, "budget": 0.0}
    g = mj.gait_from_dict(doc["gait"])
    j = float(reward(model(), g, dataclasses.replace(TINY, objective=UNIT)))
    assert doc["best_reward_m_s"] == pytest.approx(j, rel=1e-9)
    a = analysis.analyze(model(), g, TINY)
    assert doc["efficiency"]["electrical_power_W"] == pytest.approx(a["electrical_power_W"], rel=1e-12)


# ---- the sweep report -----------------------------------------------------------------------------------


def test_report_efficiency_section_and_figure(tmp_path):
    """summary.md gains an efficiency section after the scorecard, read from the best repeat's
    analysis; the sections above the scorecard are unchanged by it; old records (no keys) still
    render, saying so."""
    import copy

    from test_scorecard import paper_like

    from mubot_jax.campaign import report
    from mubot_jax.presentation import sweep_figures

    old = paper_like()
    new = copy.deepcopy(old)
    for k, c in enumerate(new):
        best = c["summary"].get("best_repeat", 0)
        c["repeats"][best]["analysis"].update(
            electrical_power_W=0.5 + 0.01 * k, joule_power_W=0.49, actuator_power_W=0.01 + 1e-4 * k,
            energy_per_metre_J_m=5.0 + k, cost_of_transport=100.0 + k, thrust_power_W=1e-5,
            mechanical_efficiency=2e-5, propulsive_efficiency=1e-3)
    md_old = report.summary_markdown(tmp_path, old)
    md_new = report.summary_markdown(tmp_path, new)
    head = "\n" + report.SCORECARD_HEADING + "\n"
    assert md_old.partition(head)[0] == md_new.partition(head)[0]
    assert "Not recorded" in md_old.partition(report.EFFICIENCY_HEADING)[2]
    section = md_new.partition(report.EFFICIENCY_HEADING)[2]
    assert section and md_new.index(report.SCORECARD_HEADING) < md_new.index(report.EFFICIENCY_HEADING)
    c = new[3]
    # every power in mW (P̄_el 0.53 W, P̄_J 0.49 W, P̄_act 10.3 mW, thrust power 10 µW)
    assert f"| {c['case']['noa']} | {c['case']['stiffness']} | {c['case']['hm']} | 530 | 490 | 10.3 | 8 | 103 | 0.01 |" in section
    for cases in (old, new):
        fig = sweep_figures.fig_efficiency(cases)
        assert len(fig.axes) == 2 and all(ax.get_legend() for ax in fig.axes)
    heights = [p.get_height() for p in fig.axes[1].patches]
    assert sorted(h for h in heights if np.isfinite(h)) == sorted(100.0 + k for k in range(len(new)))
