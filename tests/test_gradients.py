"""Differentiable gaits (mubot_jax.physics.gradients): gradients and the sensitivities ∂U/∂Ca, ∂U/∂Cp,
∂U/∂K̂b, ∂U/∂R vs central finite differences through a full (short) rollout in float64, the three
reverse-mode strategies agree, no NaN at the bounds, the optimiser improves.

Gradient compilations are expensive (tens of seconds each on a 2-core CPU), so every gradient test
at NoA 2 shares one compiled kernel (the default ``reverse=BatchedAdjoint()``): NoA 2, a 0.5 s swim
(reward on the last 0.2 s), batches of B = 2.  Only the comparison of the three strategies
compiles three more, at NoA 1.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.optimise import ephe, gradient_ascent
from mubot_jax.physics import adjoint, gradients
from mubot_jax.physics.adjoint import BatchedAdjoint, CheckpointedReverse, PlainReverse

OPTS = mj.SimOptions(dt=4e-3, duration=0.5, window=0.2)
NOA = 2


def _f64(tree):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.float64), tree)


@pytest.fixture(scope="module")
def model():
    return _f64(mj.make_model(noa=NOA, stiffness="H", hm="HM-3"))


@pytest.fixture(scope="module")
def gaits():
    return _f64(mj.Gait(amplitude=np.array([[3.0, 2.5], [2.0, 4.0]]),
                        phase=np.array([[0.0, 0.7], [0.0, 0.3]]),
                        frequency=np.array([1.7, 2.2])))


@pytest.fixture(scope="module")
def grads(model, gaits):
    """The shared compiled kernel: rewards and gradients of the two gaits (checkpointed)."""
    return gradients.batch_reward_and_grad(model, gaits, OPTS)


def _gait(gaits, b):
    return jax.tree_util.tree_map(lambda x: x[b], gaits)


def _fwd(model, gait):
    return float(mj.reward(_f64(model), _f64(gait), options=OPTS))


def test_chunking_covers_every_step():
    for n in (1, 2, 7, 125, 1500, 1501):
        m, c = adjoint.chunking(n)
        assert m * c >= n and m * c - n < m and c <= int(np.ceil(np.sqrt(n))) + 1
    assert adjoint.chunking(125, chunk=10) == (13, 10)


def test_heading_column_follows_from_rotation_equivariance(model, gaits):
    """The adjoint pushes forward all but three columns of each step Jacobian: the head's x, y
    columns are unit vectors (no step reads the position) and the heading's column follows from
    rotation equivariance, J G(y) = G(step(y)) (adjoint._heading_column).  Checked against the
    pushed-forward columns of one RK4 step, at states with the head far from the origin and every
    velocity nonzero (float64)."""
    from mubot_jax.physics import dynamics
    from mubot_jax.physics.integrate import get_step
    from mubot_jax.physics.swim import vector_field

    params = dynamics.step_params(model, _gait(gaits, 0))
    nq = model.noa + 4
    step = get_step(OPTS.method)

    def flat_step(v, t):
        q, qd = adjoint._unravel_state(v, nq)
        return adjoint._ravel_state(step(vector_field(params), t, (q, qd), OPTS.dt))

    jac = mj.jit(jax.jacfwd(flat_step))  # the package's compiler options (mubot_jax.xla)
    rng = np.random.default_rng(3)
    for trial in range(3):
        v = jnp.asarray(rng.uniform(-1.0, 1.0, 2 * nq)).at[:2].set([0.8, -0.5])
        t = 0.1 + 0.3 * trial
        full = np.asarray(jac(v, t))
        np.testing.assert_array_equal(full[:, :2], np.eye(2 * nq)[:, :2])  # translation invariance
        v0 = v.at[:2].set(0.0)
        column = np.asarray(adjoint._heading_column(v0, flat_step(v0, t), jnp.asarray(full[:, 3:].T), nq))
        np.testing.assert_allclose(column, full[:, 2], rtol=0, atol=1e-11 * np.max(np.abs(full[:, 2])))
        # not a trivial column: the position and velocity entries carry the rotation
        assert np.max(np.abs(column[[0, 1, nq, nq + 1]])) > 1e-3 * np.max(np.abs(column))


def test_scan_reward_equals_rollout_reward(model, gaits, grads):
    v = np.asarray(grads[0])
    for b in range(2):
        np.testing.assert_allclose(v[b], _fwd(model, _gait(gaits, b)), rtol=1e-10, atol=1e-13)
    assert np.all(np.isfinite(v)) and np.any(np.abs(v) > 1e-5)


def test_forward_mode_gait_gradient_equals_the_adjoint(model, gaits, grads):
    """Forward mode (2·NoA tangents through one scan, the refinement's kernel) and the batched
    adjoint are two exact derivatives of the same discrete swim: in float64 they agree to rounding,
    entry by entry, and the rewards are the same swim's.  The adjoint is itself checked against
    finite differences below, so this pins forward mode to the reward's true gradient."""
    v_adj, _, g_adj = grads
    v_fwd, g_fwd = gradients.batch_reward_and_gait_grad(model, gaits, OPTS)
    np.testing.assert_allclose(np.asarray(v_fwd), np.asarray(v_adj), rtol=1e-12, atol=1e-15)
    for leaf in ("amplitude", "phase", "frequency"):
        a, f = np.asarray(getattr(g_adj, leaf)), np.asarray(getattr(g_fwd, leaf))
        np.testing.assert_allclose(f, a, rtol=1e-9, atol=1e-12 * float(np.max(np.abs(a))), err_msg=leaf)
    assert np.all(np.asarray(g_fwd.phase)[:, 0] == 0.0)  # Ψ_1 is not a coordinate
    # mode="adjoint" is the adjoint kernel itself (the same compiled program: no new compile)
    v2, g2 = gradients.batch_reward_and_gait_grad(model, gaits, OPTS, mode="adjoint")
    np.testing.assert_array_equal(np.asarray(g2.amplitude), np.asarray(g_adj.amplitude))
    with pytest.raises(ValueError, match="mode must be one of forward, adjoint"):
        gradients.batch_reward_and_gait_grad(model, gaits, OPTS, mode="reverse")


def _central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


@pytest.mark.parametrize("b", [0, 1])
def test_gait_gradient_matches_finite_differences(model, gaits, grads, b):
    _, _, gg = grads
    g0 = _gait(gaits, b)
    amp, ph, f = np.asarray(g0.amplitude), np.asarray(g0.phase), float(g0.frequency)
    checks = []
    for j in range(NOA):
        def fa(x, j=j):
            a = amp.copy()
            a[j] = x
            return _fwd(model, mj.Gait(a, ph, f))
        checks.append(("amplitude", j, _central(fa, amp[j], 1e-5), float(gg.amplitude[b, j])))

    def fp(x):
        p = ph.copy()
        p[1] = x
        return _fwd(model, mj.Gait(amp, p, f))
    checks.append(("phase", 1, _central(fp, ph[1], 1e-6), float(gg.phase[b, 1])))
    checks.append(("frequency", 0, _central(lambda x: _fwd(model, mj.Gait(amp, ph, x)), f, 1e-6),
                   float(gg.frequency[b])))
    scale = max(abs(c[2]) for c in checks)
    for name, j, fd, ad in checks:
        assert abs(fd - ad) <= 1e-5 * scale + 1e-4 * abs(fd), (name, j, fd, ad)
    assert float(gg.phase[b, 0]) == 0.0  # Ψ_1 is ignored by Eq. 14


def test_model_gradient_matches_finite_differences(model, gaits, grads):
    _, gm, _ = grads
    g0 = _gait(gaits, 0)
    for name in ("ca", "cp", "joint_stiffness", "resistance"):
        x0 = float(getattr(model, name))
        h = 1e-5 * max(abs(x0), 1e-3)
        fd = _central(lambda x: _fwd(dataclasses.replace(model, **{name: x}), g0), x0, h)
        ad = float(getattr(gm, name)[0])
        assert np.isfinite(ad)
        u = abs(_fwd(model, g0))
        assert abs(fd - ad) <= 1e-4 * abs(fd) + 1e-6 * u / abs(x0), (name, fd, ad)


def test_batch_sensitivities_match_finite_differences(model, gaits, grads):
    """The sensitivity API (∂U/∂Ca, ∂U/∂Cp, ∂U/∂K̂b per N·mm/rad, ∂U/∂R) vs central differences of
    the forward reward, for both gaits of the batch (same compiled kernel as ``grads``)."""
    sens = gradients.batch_sensitivities(model, gaits, OPTS)
    np.testing.assert_allclose(sens["reward"], np.asarray(grads[0]), rtol=0, atol=0)
    ar = float(model.aspect_ratio)
    k_hat = float(model.normalized_stiffness_nmm)
    perturb = {
        "dU_dCa": (float(model.ca), lambda x: dataclasses.replace(model, ca=x)),
        "dU_dCp": (float(model.cp), lambda x: dataclasses.replace(model, cp=x)),
        "dU_dKb_hat": (k_hat, lambda x: dataclasses.replace(model, joint_stiffness=x * ar**4 / 1e3)),
        "dU_dR": (float(model.resistance), lambda x: dataclasses.replace(model, resistance=x)),
    }
    for b in range(2):
        g0 = _gait(gaits, b)
        u = abs(_fwd(model, g0))
        for key, (x0, make) in perturb.items():
            fd = _central(lambda x, make=make, g0=g0: _fwd(make(x), g0), x0, 1e-5 * abs(x0))
            ad = float(sens[key][b])
            assert np.isfinite(ad) and abs(fd) > 1e-9 * u / abs(x0), (key, b, fd)
            assert abs(fd - ad) <= 1e-4 * abs(fd) + 1e-6 * u / abs(x0), (key, b, fd, ad)
    # unit bookkeeping: per N·mm/rad of K̂b = per N·m/rad of K̃b × AR⁴/10³
    np.testing.assert_allclose(sens["dU_dKb_hat"], sens["dU_djoint_stiffness"] * ar**4 / 1e3, rtol=1e-14)
    np.testing.assert_allclose(sens["dU_djoint_stiffness"], np.asarray(grads[1].joint_stiffness), rtol=1e-14)


def test_reverse_mode_strategies_agree():
    """The batched adjoint (blocks of 8 steps: 16 blocks, the last one padded), √N-chunk
    checkpointing (chunks of 8, last padded) and the plain un-checkpointed scan give the same
    reward and gradients: they change cost and memory, not values.  At NoA 1 (one swimmer), where
    the kernels compile fastest; ``sensitivities`` (B = 1) reuses the adjoint kernel."""
    model1 = _f64(mj.make_model(noa=1, stiffness="H", hm="HM-3"))
    gaits1 = _f64(mj.Gait(amplitude=np.array([[3.5]]), phase=np.array([[0.0]]), frequency=np.array([1.9])))
    v0, gm0, gg0 = gradients.batch_reward_and_grad(model1, gaits1, OPTS, reverse=PlainReverse())
    for mode in (BatchedAdjoint(block=8), CheckpointedReverse(chunk=8)):
        v1, gm1, gg1 = gradients.batch_reward_and_grad(model1, gaits1, OPTS, reverse=mode)
        np.testing.assert_allclose(np.asarray(v1), np.asarray(v0), rtol=1e-12, atol=1e-15)
        for a, b in zip(jax.tree_util.tree_leaves((gm1, gg1)), jax.tree_util.tree_leaves((gm0, gg0))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-14, err_msg=str(mode))
    sens = gradients.sensitivities(model1, _gait(gaits1, 0), OPTS, reverse=BatchedAdjoint(block=8))
    np.testing.assert_allclose(sens["dU_dCa"], float(gm0.ca[0]), rtol=1e-9)
    np.testing.assert_allclose(sens["dU_dR"], float(gm0.resistance[0]), rtol=1e-9)
    np.testing.assert_allclose(sens["reward"], float(v0[0]), rtol=1e-12)


def test_no_nan_gradients_at_the_bounds(model):
    cfg = ephe.EPHEConfig(noa=NOA)
    # z layout [z_e1, z_Ψ2, z_e2, z_f]: amplitudes/frequency logits far beyond the bounds.
    z = jnp.array([[60.0, 0.999999, -60.0, 60.0], [-1e3, -3.5, 1e3, -1e3]], dtype=jnp.float64)
    v, g = gradient_ascent.batch_value_and_grad_z(model, z, OPTS, cfg)
    assert np.all(np.isfinite(np.asarray(v)))
    assert np.all(np.isfinite(np.asarray(g)))


def test_optimizer_improves_short_horizon(model):
    cfg = ephe.EPHEConfig(noa=NOA)
    z0 = np.array([[0.0, 0.5, 0.0, 0.0], [-0.5, 0.2, 0.5, 0.5]])
    lines = []
    res = gradient_ascent.optimize_gait(model, OPTS, restarts=2, steps=6, optimizer="adam", learning_rate=0.2,
                                  config=cfg, z0=z0, callback=lambda s, v, b: lines.append((s, b)))
    assert res.curves.shape == (7, 2) and len(lines) == 7
    assert res.best_curve[-1] > res.best_curve[0]
    assert res.curves[-1].mean() > res.curves[0].mean()
    assert res.n_nan == 0
    # the best gait is inside the bounds and reproduces the best reward
    assert np.all((res.best_gait.amplitude > 0) & (res.best_gait.amplitude < cfg.amplitude_max))
    assert cfg.frequency_min < float(res.best_gait.frequency) < cfg.frequency_max
    np.testing.assert_allclose(_fwd(model, res.best_gait), res.best_reward, rtol=1e-9)
    json.dumps(mj.gait_to_dict(res.best_gait))


def test_make_optimizer_rejects_unknown():
    with pytest.raises(ValueError):
        gradient_ascent.make_optimizer("nope")
    with pytest.raises(ValueError):
        gradient_ascent.make_optimizer("adam", learning_rate=-1.0)
    for name in gradient_ascent.OPTIMIZERS:
        gradient_ascent.make_optimizer(name, 0.1, clip=1.0)
