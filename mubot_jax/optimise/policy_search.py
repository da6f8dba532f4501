"""EPHE on the simulator: the one EPHE update step, and a single-case gait optimiser.

:func:`ephe_update` is the only place where EPHE meets the simulator (ask → gaits →
:func:`~mubot_jax.physics.rollout.batch_rewards` → tell); the sweep, :func:`optimize_gait_ephe`,
the notebooks and the tests all run it.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..physics.gait import Gait, vector_to_gait
from ..physics.model import Model
from ..physics.rollout import Objective, SimOptions, batch_rewards, batch_speed_and_power
from ..defaults import DEFAULT_UPDATES, EPHE_RESTARTS
from . import ephe
from .gait_space import check_search, numpy_gait, z_gaits


DEFAULT_RESTARTS = EPHE_RESTARTS  #: independent searches of :func:`optimize_gait_ephe` (mubot_jax.defaults)


def ephe_update(states: ephe.EPHEState, keys, models: Model, options: SimOptions, config: ephe.EPHEConfig, *,
                amplitude_scale=None, power_weights=None):
    """One EPHE update (Eq. 16–17) of S independent searches, all S·M rollouts in one batched call.

    Args:
      states: S search states (leading axis S).
      keys: (S, 2) PRNG keys, one per search, for this update's samples.
      models: the model(s) of the rollouts: shared, or with length-S·M leaves (search-major,
        rollout-minor; :func:`~mubot_jax.physics.model.stack_models`).
      options: integration settings.  config: EPHE settings (M = ``config.rollouts``).
      amplitude_scale: optional (S,) factor on each search's sampled amplitudes — a per-search voltage
        cap ``amplitude_scale · config.amplitude_max`` (the cap is linear in Eq. 15's map, so this is
        EPHE with that cap); None: every search uses ``config.amplitude_max``.
      power_weights: None (the rewards are ``options.objective``'s), or (S,) weights w_s in
        (m/s)/W, one per search: search s then maximises U − w_s·P̄_el (Eq. E8), all searches in
        the same two compiled kernels (:func:`~mubot_jax.physics.rollout.batch_speed_and_power`).

    Returns:
      ``(states, info, z, rewards)``: the updated states, :func:`~mubot_jax.optimise.ephe.tell`'s
      info (arrays of length S), the samples z (S, M, 2·NoA) and their rewards (S, M), m/s.
    """
    z, gamma = ephe.batch_ask(states, keys, config)
    s_count, m_count, dim = z.shape
    gamma = ephe.scale_amplitudes(gamma, amplitude_scale, config.noa)
    gaits = vector_to_gait(gamma.reshape(s_count * m_count, dim))
    if power_weights is None:
        rewards = batch_rewards(models, gaits, options).reshape(s_count, m_count)
    else:
        w = np.asarray(power_weights, dtype=float)
        if w.shape != (s_count,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"power_weights must be {s_count} finite numbers >= 0 (m/s)/W, one per search, got {w!r}")
        speed, power = batch_speed_and_power(models, gaits, options)
        rewards = speed.reshape(s_count, m_count) - jnp.asarray(w, speed.dtype)[:, None] * power.reshape(s_count, m_count)
    states, info = ephe.batch_tell(states, z, rewards, config)
    return states, info, z, rewards


def with_objective(options: SimOptions, objective: Objective | None) -> SimOptions:
    """``options`` with ``objective`` (unchanged for None); ``ValueError`` for a non-Objective."""
    if objective is None:
        return options
    if not isinstance(objective, Objective):
        raise ValueError(f"objective must be an Objective (mubot_jax.physics.swim), got {type(objective).__name__}")
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    return dataclasses.replace(options, objective=objective)


@dataclasses.dataclass
class EPHEResult:
    """Result of :func:`optimize_gait_ephe` (S independent searches).

    curves: best reward of each update's M rollouts, (updates, S), m/s.
    best_curve: (updates,) best reward seen so far over all searches, m/s.
    best_reward (m/s), best_gait (:class:`Gait`), best_z (2·NoA,), best_search: the best single
      rollout seen and the search that drew it.
    mean_gaits: :class:`Gait` with leading axis S: each search's final policy mean η.
    wall: (updates,) seconds since the start after each update (compile included in the first).
    """

    curves: np.ndarray
    best_curve: np.ndarray
    best_reward: float
    best_gait: Gait
    best_z: np.ndarray
    best_search: int
    mean_gaits: Gait
    wall: np.ndarray


def optimize_gait_ephe(model: Model, options: SimOptions = SimOptions(), key=None, *, restarts: int = DEFAULT_RESTARTS,
                       updates: int = DEFAULT_UPDATES, config: ephe.EPHEConfig | None = None,
                       objective: Objective | None = None,
                       callback: Callable[[int, np.ndarray, float], Any] | None = None) -> EPHEResult:
    """EPHE (paper settings by default: M = 50 rollouts, best K = 25) from ``restarts`` independent
    searches, all rollouts of one update in one batched call (:func:`ephe_update`).

    The initial means come from ``ephe.init`` with keys split from ``key`` (default
    ``jax.random.PRNGKey(0)``) exactly as :func:`~mubot_jax.optimise.gradient_ascent.optimize_gait`'s
    starts do, so both optimisers start from the same gaits for the same key.
    ``callback(update, max_rewards (S,), best_so_far)`` runs after each update.

    ``objective``: what is maximised (:class:`~mubot_jax.physics.swim.Objective`; docs/model.md §8):
    replaces ``options.objective`` when given (default: the options', the paper's speed).  Every
    "reward" of the result is then that objective's J, m/s.
    """
    if not isinstance(model, Model):
        raise ValueError(f"model must be a mubot_jax Model (make_model), got {type(model).__name__}")
    config = check_search(model.noa, config, restarts, key, updates=(updates, 1))
    options = with_objective(options, objective)
    key = jax.random.PRNGKey(0) if key is None else key
    k_run = jax.random.fold_in(key, 1)
    states = ephe.batch_init(jax.random.split(key, restarts), config)
    curves, best_curve, wall = [], [], []
    best, best_z, best_search = -np.inf, np.asarray(states.mean[0]), 0
    t0 = time.perf_counter()
    for u in range(updates):
        keys = jax.random.split(jax.random.fold_in(k_run, u), restarts)
        states, _, z, rewards = ephe_update(states, keys, model, options, config)
        r = np.asarray(rewards)
        ranked = np.where(np.isfinite(r), r, -np.inf)
        mx = ranked.max(axis=1)
        si = int(np.argmax(mx))
        if mx[si] > best:
            best, best_search = float(mx[si]), si
            best_z = np.asarray(z[si, int(np.argmax(ranked[si]))])
        wall.append(time.perf_counter() - t0)
        curves.append(mx)
        best_curve.append(best)
        if callback is not None:
            callback(u, mx, best)
    return EPHEResult(curves=np.stack(curves), best_curve=np.asarray(best_curve), best_reward=best,
                      best_gait=numpy_gait(z_gaits(best_z, config)), best_z=best_z, best_search=best_search,
                      mean_gaits=numpy_gait(z_gaits(states.mean, config)), wall=np.asarray(wall))
