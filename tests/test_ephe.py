"""EPHE (Eq. 16–17): hand-checked update, convergence on an analytic reward, NaN handling."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mubot_jax.optimise import ephe

CFG = ephe.EPHEConfig(noa=2, rollouts=8, elite=4)


def _state(mean, std):
    mean = jnp.asarray(mean, float)
    return ephe.EPHEState(mean=mean, std=jnp.asarray(std, float), update=jnp.asarray(0, jnp.int32),
                          best_z=mean, best_reward=jnp.asarray(-np.inf), n_invalid=jnp.asarray(0, jnp.int32))


def test_update_matches_eq16_17_by_hand():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(8, 4))
    z[:, 1] = rng.uniform(0.1, 0.4, size=8)  # phases away from the wrap
    r = np.array([0.3, 0.1, 0.5, 0.05, 0.2, 0.7, 0.15, 0.4])
    new, info = ephe.tell(_state(np.zeros(4), np.ones(4)), jnp.asarray(z), jnp.asarray(r), CFG)
    top = np.argsort(-r)[:4]
    R, g = r[top], z[top]
    eta = (R[:, None] * g).sum(0) / R.sum()  # Eq. 16
    sigma = np.sqrt((R[:, None] * (g - eta) ** 2).sum(0) / R.sum())  # Eq. 17
    np.testing.assert_allclose(np.asarray(new.mean), eta, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(new.std), np.maximum(sigma, CFG.sigma_floor), rtol=1e-12)
    assert int(new.update) == 1 and int(info["n_invalid"]) == 0
    assert float(info["max_reward"]) == pytest.approx(0.7)
    assert float(new.best_reward) == pytest.approx(0.7)
    np.testing.assert_array_equal(np.asarray(new.best_z), z[5])


def test_negative_rewards_shifted_weights():
    z = np.arange(32, dtype=float).reshape(8, 4) * 0.01
    r = np.array([-1.0, -0.5, 0.2, -2.0, 0.1, -0.1, -3.0, -0.2])
    new, _ = ephe.tell(_state(np.zeros(4), np.ones(4)), jnp.asarray(z), jnp.asarray(r), CFG)
    top = np.argsort(-r)[:4]
    R = r[top]
    w = R - R.min() + ephe.SHIFT_EPS_REL * (R.max() - R.min()) + 1e-30 + 1e-12 * abs(R.max())
    eta = (w[:, None] * z[top]).sum(0) / w.sum()
    eta[1] %= 1.0
    np.testing.assert_allclose(np.asarray(new.mean), eta, rtol=1e-10)
    assert np.all(np.asarray(new.std) >= CFG.sigma_floor)


def test_nan_rewards_excluded_and_counted():
    rng = np.random.default_rng(1)
    z = rng.normal(size=(8, 4)) * 0.1 + 0.2
    r = np.array([0.3, np.nan, 0.5, np.inf, 0.2, 0.7, -np.inf, np.nan])
    new, info = ephe.tell(_state(np.zeros(4), np.ones(4)), jnp.asarray(z), jnp.asarray(r), CFG)
    assert int(info["n_invalid"]) == 4 and int(new.n_invalid) == 4
    assert np.all(np.isfinite(np.asarray(new.mean))) and np.all(np.isfinite(np.asarray(new.std)))
    top = [5, 2, 0, 4]  # the 4 finite rewards
    R = r[top]
    eta = (R[:, None] * z[top]).sum(0) / R.sum()
    np.testing.assert_allclose(np.asarray(new.mean), eta, rtol=1e-12)
    # all invalid: state kept, count grows
    new2, info2 = ephe.tell(new, jnp.asarray(z), jnp.full(8, np.nan), CFG)
    np.testing.assert_array_equal(np.asarray(new2.mean), np.asarray(new.mean))
    assert int(new2.n_invalid) == 12 and np.isnan(float(info2["max_reward"]))


def test_mapping_bounds_and_inverse():
    z = jnp.asarray(np.random.default_rng(2).normal(size=(100, 4)) * 5)
    g = np.asarray(ephe.to_gait_vector(z, CFG))
    amp, ph, f = g[:, [0, 2]], g[:, 1], g[:, 3]
    assert amp.min() >= 0 and amp.max() <= CFG.amplitude_max
    assert ph.min() >= 0 and ph.max() < 1
    assert f.min() >= CFG.frequency_min and f.max() <= CFG.frequency_max
    gamma = np.array([0.4 * CFG.amplitude_max, 0.3, 0.8 * CFG.amplitude_max, 2.0])
    back = ephe.to_gait_vector(ephe.from_gait_vector(gamma, CFG), CFG)
    np.testing.assert_allclose(np.asarray(back), gamma, rtol=1e-12)


def test_converges_on_concave_quadratic_and_is_deterministic():
    # paper defaults M = 50, K = 25; a 5 V cap so the analytic optimum below lies inside the bounds
    # (the algorithm does not depend on the calibrated cap)
    cfg = ephe.EPHEConfig(noa=2, amplitude_max=5.0)
    target = jnp.asarray([3.0, 0.7, 1.5, 1.8])  # e1, Ψ2, e2, f
    scale = jnp.asarray([1 / 5.0, 1.0, 1 / 5.0, 1 / 2.0])

    def reward(gamma):  # concave in the bounded space; phase distance is periodic; can be < 0
        d = (gamma - target) * scale
        d = d.at[..., 1].set(jnp.sin(jnp.pi * (gamma[..., 1] - target[1])))
        return 0.5 - jnp.sum(d**2, axis=-1)

    def run(seed, n_searches=3, updates=40):
        keys = jax.random.split(jax.random.PRNGKey(seed), n_searches)
        states = ephe.batch_init(keys, cfg)
        for u in range(updates):
            ks = jax.vmap(lambda k: jax.random.fold_in(k, u))(keys)
            z, gamma = ephe.batch_ask(states, ks, cfg)
            states, info = ephe.batch_tell(states, z, reward(gamma), cfg)
        return states, info

    states, info = run(0)
    gam = np.asarray(ephe.to_gait_vector(states.mean, cfg))
    err = np.abs(gam - np.asarray(target))
    err[:, 1] = np.minimum(err[:, 1], 1 - err[:, 1])
    assert np.all(err[:, [0, 2]] < 0.15) and np.all(err[:, 1] < 0.03) and np.all(err[:, 3] < 0.1), gam
    assert np.all(np.asarray(info["max_reward"]) > 0.49)
    states2, _ = run(0)
    np.testing.assert_array_equal(np.asarray(states.mean), np.asarray(states2.mean))
