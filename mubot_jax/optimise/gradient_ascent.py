"""Gradient ascent on the reward through the differentiable simulator (optax), from several
restarts vmapped in one call per step.  The search space is EPHE's (:mod:`.gait_space`)."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..physics.adjoint import BatchedAdjoint, ReverseMode
from ..physics.gait import Gait
from ..physics.gradients import as_float, batch_reward_and_grad
from ..defaults import DEFAULT_LEARNING_RATE, DEFAULT_STEPS, GRAD_RESTARTS, OPTIMIZERS
from ..physics.model import Model
from ..physics.rollout import Objective, SimOptions
from ..xla import jit
from . import ephe
from .gait_space import check_search, initial_z, numpy_gait, z_gaits, z_pullback
from .policy_search import with_objective


def batch_value_and_grad_z(model: Model, z, options: SimOptions, config: ephe.EPHEConfig, *,
                           reverse: ReverseMode = BatchedAdjoint()):
    """Rewards (B,) m/s and ∂reward/∂z (B, 2·NoA) for a batch of unbounded vectors z (B, 2·NoA):
    :func:`~mubot_jax.physics.gradients.batch_reward_and_grad`, then the vjp of the mapping."""
    z = jnp.asarray(z, dtype=jnp.result_type(float))
    gaits = z_gaits(z, config)
    v, _, gg = batch_reward_and_grad(model, gaits, options, reverse=reverse)
    return v, z_pullback(z, gg, config)


# OPTIMIZERS, DEFAULT_STEPS, DEFAULT_LEARNING_RATE and the restarts (GRAD_RESTARTS) are defined in
# mubot_jax.defaults (importable without JAX, for the CLI)
DEFAULT_RESTARTS = GRAD_RESTARTS  #: restarts (vmapped together) of :func:`optimize_gait`


@functools.lru_cache(maxsize=32)
def make_optimizer(name: str = "adam", learning_rate: float = DEFAULT_LEARNING_RATE, clip: float | None = None):
    """An optax transformation (applied to −reward, i.e. descent): non-finite gradients zeroed,
    optional clip of the raw gradient's global norm to ``clip``, then the named optax optimiser.

    Cached: equal arguments give the same object, so the jitted update step compiles once."""
    name = str(name).lower()
    if name not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {name!r}")
    if not (isinstance(learning_rate, (int, float)) and math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be a finite number > 0, got {learning_rate!r}")
    if clip is not None and not (isinstance(clip, (int, float)) and math.isfinite(clip) and clip > 0):
        raise ValueError(f"clip must be a finite number > 0 or None, got {clip!r}")
    parts = [optax.zero_nans()]
    if clip is not None:
        parts.append(optax.clip_by_global_norm(float(clip)))
    parts.append(getattr(optax, name)(learning_rate))
    return optax.chain(*parts)


@jit(static_argnames=("tx",))
def _ascent_step(z, grad, opt_state, tx):
    upd, opt_state = tx.update(-grad, opt_state, z)
    return optax.apply_updates(z, upd), opt_state


@dataclasses.dataclass
class GradResult:
    """Result of :func:`optimize_gait`.

    curves: rewards (steps+1, restarts), m/s — row s is the reward at the parameters *before*
      update s (row ``steps`` is the final parameters; so row 0 is the initial gait).
    best_curve: (steps+1,) best reward seen so far over all restarts, m/s.
    best_reward: float, m/s.  best_gait: :class:`Gait` (numpy leaves).  best_z: (2·NoA,).
    best_restart: index.  z_final: (restarts, 2·NoA).  n_nan: number of non-finite gradients met.
    wall: (steps+1,) seconds since the start at each evaluation (compile included in row 0).
    """

    curves: np.ndarray
    best_curve: np.ndarray
    best_reward: float
    best_gait: Gait
    best_z: np.ndarray
    best_restart: int
    z_final: np.ndarray
    n_nan: int
    wall: np.ndarray


def optimize_gait(model: Model, options: SimOptions = SimOptions(), key=None, *, restarts: int = DEFAULT_RESTARTS,
                  steps: int = DEFAULT_STEPS, optimizer: str = "adam", learning_rate: float = DEFAULT_LEARNING_RATE,
                  clip: float | None = None, config: ephe.EPHEConfig | None = None, z0=None,
                  reverse: ReverseMode = BatchedAdjoint(), objective: Objective | None = None,
                  callback: Callable[[int, np.ndarray, float], Any] | None = None) -> GradResult:
    """Gradient ascent on the reward from ``restarts`` random starts, vmapped in one call per step.

    Starts: EPHE's initial means (``ephe.init`` with keys split from ``key``; default
    ``jax.random.PRNGKey(0)``) unless ``z0`` (restarts, 2·NoA) is given.  Each step evaluates reward and
    gradient of every restart (one batched call), then applies the optax ``optimizer``
    (:data:`OPTIMIZERS`; default Adam) to −reward.  Non-finite gradients are zeroed (the restart
    keeps its parameters for that step).  ``callback(step, rewards (R,), best_so_far)`` is called
    after each evaluation.  Returns a :class:`GradResult`.

    ``objective``: what is maximised (:class:`~mubot_jax.physics.swim.Objective`), replacing
    ``options.objective`` when given; every reverse mode differentiates the power objectives (the
    batched adjoint through the stored states, docs/model.md §8).
    """
    if not isinstance(model, Model):
        raise ValueError(f"model must be a mubot_jax Model (make_model), got {type(model).__name__}")
    config = check_search(model.noa, config, restarts, key, steps=(steps, 0))
    options = with_objective(options, objective)
    tx = make_optimizer(optimizer, learning_rate, clip)
    if z0 is None:
        key = jax.random.PRNGKey(0) if key is None else key
        z = initial_z(key, config, restarts)
    else:
        z = jnp.asarray(z0, dtype=jnp.result_type(float))
        if z.shape != (restarts, config.dim):
            raise ValueError(f"z0 must have shape ({restarts}, {config.dim}), got {z.shape}")
        if not bool(jnp.all(jnp.isfinite(z))):  # else every step's gradient is NaN, found only at the end
            raise ValueError("z0 must be finite: a starting point holds NaN or inf")
    model = as_float(model)
    opt_state = tx.init(z)
    curves, best_curve, wall = [], [], []
    best, best_z, best_restart, n_nan = -np.inf, np.asarray(z[0]), 0, 0
    t0 = time.perf_counter()
    for s in range(steps + 1):
        v, g = batch_value_and_grad_z(model, z, options, config, reverse=reverse)
        v_np = np.asarray(v)
        wall.append(time.perf_counter() - t0)
        n_nan += int(np.sum(~np.all(np.isfinite(np.asarray(g)), axis=-1)))
        ranked = np.where(np.isfinite(v_np), v_np, -np.inf)
        i = int(np.argmax(ranked))
        if ranked[i] > best:
            best, best_z, best_restart = float(ranked[i]), np.asarray(z[i]), i
        curves.append(v_np)
        best_curve.append(best)
        if callback is not None:
            callback(s, v_np, best)
        if s < steps:
            z, opt_state = _ascent_step(z, g, opt_state, tx)
    return GradResult(curves=np.stack(curves), best_curve=np.asarray(best_curve), best_reward=best,
                      best_gait=numpy_gait(z_gaits(best_z, config)), best_z=best_z, best_restart=best_restart,
                      z_final=np.asarray(z), n_nan=n_nan, wall=np.asarray(wall))
