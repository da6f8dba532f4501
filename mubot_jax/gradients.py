"""Differentiable gaits: the paper's reward with memory-bounded reverse mode, sensitivities, and a
gradient-ascent gait optimiser (issue #4; see ``docs/gradients.md``).

The reward is the same as :func:`mubot_jax.rollout.reward` (forward speed: centre-of-mass
displacement over the last ``window`` seconds, projected on the circular-mean heading over the
window, divided by the window), but integrated with our own ``lax.scan`` so reverse mode can be
made memory-bounded:

* ``checkpoint="chunks"`` (default): the ``N`` RK4 steps are split into ``m ≈ √N`` chunks of
  ``c = ⌈N/m⌉`` steps; the outer scan over chunks stores only the ``m`` chunk-boundary states and
  each chunk is wrapped in ``jax.checkpoint``, so its ``c`` steps are recomputed during the
  backward pass.  The step inside a chunk is itself checkpointed (``remat_step=True``), so a chunk
  being differentiated stores ``c`` states, not every RK4 intermediate.  Stored states are
  ``O(m + c) = O(√N)``; the cost is about one extra forward pass per level.
* ``checkpoint="none"``: a plain scan; reverse mode stores every step's intermediates (``O(N)``).

Padding: when ``N`` is not ``m·c`` the last ``m·c − N`` steps are masked out (the state is passed
through unchanged), so any ``N`` works.

Everything is pure and traceable; the jitted entry points use :func:`mubot_jax._jit.jit` (plain
``jax.jit`` compiles this model far more slowly, see ``_jit.py``).  Compiling a gradient is
expensive (about a minute at NoA 1 on a 2-core CPU): call the same function with the same static
options to reuse the compilation.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, ephe
from ._jit import jit
from .gait import Gait, vector_to_gait
from .integrate import get_step
from .model import Model
from .rollout import SimOptions, State, _initial, _vector_field, centre_of_mass

CHECKPOINT_MODES = ("chunks", "none")


def chunking(n_steps: int, chunk: int | None = None) -> tuple[int, int]:
    """``(n_chunks, chunk_size)`` with ``n_chunks·chunk_size ≥ n_steps`` and waste < ``n_chunks``.

    Default ``chunk`` ≈ √N (the √N checkpointing schedule).
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if chunk is None:
        m = max(1, int(math.ceil(math.sqrt(n_steps))))
    else:
        if not (isinstance(chunk, int) and chunk >= 1):
            raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
        m = int(math.ceil(n_steps / chunk))
    c = int(math.ceil(n_steps / m))
    m = int(math.ceil(n_steps / c))
    return m, c


def _reward_scan(model: Model, gait: Gait, options: SimOptions, state: State | None = None,
                 checkpoint: str = "chunks", chunk: int | None = None, remat_step: bool = True):
    """The paper's reward (m/s), integrated with a (checkpointed) scan; differentiable."""
    if checkpoint not in CHECKPOINT_MODES:
        raise ValueError(f"checkpoint must be one of {', '.join(CHECKPOINT_MODES)}, got {checkpoint!r}")
    params = dynamics.step_params(model, gait)
    f = _vector_field(params)
    step = get_step(options.method)
    y0 = _initial(model, state)
    dt = options.dt
    n = options.n_steps
    n1 = n - options.n_window  # steps before the reward window
    links = params.links
    zero = jnp.zeros_like(y0[0][0])
    com_start = centre_of_mass(links, y0[0])

    def one(carry, i):
        """Step i (0-based) → state i+1; accumulate heading in the window; latch COM at n1."""
        y, hc, hs, cx, cy = carry
        y_new = step(f, i * dt, y, dt)
        live = i < n  # padding steps pass the state through
        y_new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), y_new, y)
        in_window = jnp.logical_and(live, i >= n1)
        psi = y_new[0][2]
        hc = hc + jnp.where(in_window, jnp.cos(psi), 0.0)
        hs = hs + jnp.where(in_window, jnp.sin(psi), 0.0)
        if n1 > 0:
            latch = i + 1 == n1
            mx, my = centre_of_mass(links, y_new[0])
            cx = jnp.where(latch, mx, cx)
            cy = jnp.where(latch, my, cy)
        return (y_new, hc, hs, cx, cy)

    carry0 = (y0, zero, zero, com_start[0], com_start[1])
    if checkpoint == "none":
        def body(carry, i):
            return one(carry, i), None

        carry, _ = jax.lax.scan(body, carry0, jnp.arange(n))
    else:
        m, c = chunking(n, chunk)
        step_fn = jax.checkpoint(one) if remat_step else one

        def inner(carry, i):
            return step_fn(carry, i), None

        @jax.checkpoint
        def run_chunk(carry, k):
            carry, _ = jax.lax.scan(inner, carry, k * c + jnp.arange(c))
            return carry

        def outer(carry, k):
            return run_chunk(carry, k), None

        carry, _ = jax.lax.scan(outer, carry0, jnp.arange(m))
    y, hc, hs, cx, cy = carry
    com1 = centre_of_mass(links, y[0])
    norm = jnp.sqrt(hc * hc + hs * hs) + 1e-30
    return ((com1[0] - cx) * hc + (com1[1] - cy) * hs) / (norm * options.window)


reward = jit(_reward_scan, static_argnames=("options", "checkpoint", "chunk", "remat_step"))
reward.__doc__ = """Forward reward (m/s) through this module's scan (same value as ``mj.reward``)."""


def _value_and_grad(model, gait, options, checkpoint="chunks", chunk=None, remat_step=True):
    fn = lambda m, g: _reward_scan(m, g, options, None, checkpoint, chunk, remat_step)  # noqa: E731
    value, (gm, gg) = jax.value_and_grad(fn, argnums=(0, 1))(model, gait)
    return value, gm, gg


@jit(static_argnames=("options", "checkpoint", "chunk", "remat_step"))
def _batch_value_and_grad(model, gaits, options, checkpoint="chunks", chunk=None, remat_step=True):
    return jax.vmap(lambda g: _value_and_grad(model, g, options, checkpoint, chunk, remat_step))(gaits)


def _as_float(tree):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(float)), tree)


def batch_reward_and_grad(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *,
                          checkpoint: str = "chunks", chunk: int | None = None, remat_step: bool = True):
    """Rewards (B,) and gradients of a batch of gaits (leading axis B) sharing one model, in one
    jitted, vmapped call: ``(rewards, grad_model, grad_gait)`` where every leaf of ``grad_model``
    (a :class:`Model`) and ``grad_gait`` (a :class:`Gait`) has a leading axis B.

    This is the one compiled gradient kernel of the module (:func:`reward_and_grad` calls it with
    B = 1, :func:`optimize_gait` with B = restarts), so equal (options, checkpoint, B) share one
    compilation."""
    return _batch_value_and_grad(_as_float(model), _as_float(gaits), options, checkpoint, chunk, remat_step)


def reward_and_grad(model: Model, gait: Gait, options: SimOptions = SimOptions(), *,
                    checkpoint: str = "chunks", chunk: int | None = None, remat_step: bool = True):
    """``(reward, grad_model, grad_gait)``: the reward (m/s) and its gradient w.r.t. every leaf of
    the model (a :class:`Model` of partial derivatives: ``.ca``, ``.cp``, ``.stiffness`` (per N·m/rad
    of K̃_b), ``.resistance`` …) and of the gait (a :class:`Gait`: ``.amplitude`` per V, ``.phase``
    per cycle — entry 0 is 0, Ψ_1 is ignored — and ``.frequency`` per Hz).

    ``checkpoint``: ``"chunks"`` (√N checkpointing, default) or ``"none"``; ``chunk``: steps per
    chunk (default ≈ √N); ``remat_step``: also recompute each RK4 step inside a chunk."""
    gaits = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], gait)
    v, gm, gg = batch_reward_and_grad(model, gaits, options, checkpoint=checkpoint, chunk=chunk,
                                      remat_step=remat_step)
    first = lambda t: jax.tree_util.tree_map(lambda x: x[0], t)  # noqa: E731
    return v[0], first(gm), first(gg)


def sensitivities(model: Model, gait: Gait, options: SimOptions = SimOptions(), **kw) -> dict:
    """∂U/∂C_a, ∂U/∂C_p, ∂U/∂K̂_b, ∂U/∂R at (model, gait) (U in m/s), plus the reward.

    K̂_b is the *normalised* stiffness in N·mm/rad (Table I): K̃_b = K̂_b·AR⁴/10³ (model.stiffness is
    K̃_b in N·m/rad), so ∂U/∂K̂_b = ∂U/∂K̃_b · AR⁴/10³.  Also returns ``dU_dstiffness_nm``
    (per N·m/rad of K̃_b).  Keyword arguments go to :func:`reward_and_grad`.
    """
    value, gm, _ = reward_and_grad(model, gait, options, **kw)
    ar = float(model.aspect_ratio)
    dk = float(gm.stiffness)
    return {
        "reward": float(value),
        "dU_dCa": float(gm.ca),
        "dU_dCp": float(gm.cp),
        "dU_dKb_hat": dk * ar**4 / 1e3,
        "dU_dstiffness_nm": dk,
        "dU_dR": float(gm.resistance),
    }


# ---- gradient-ascent gait optimiser -------------------------------------------------------------
#
# Parameters live in EPHE's unbounded space z (Eq. 15 layout) and are mapped to the bounded gait
# by ephe.to_gait_vector (amplitude e_max·sigmoid, phase z mod 1, frequency f_min + Δ·sigmoid): the
# same smooth reparametrisation as EPHE, so both optimisers search the same gaits and start from
# the same initial distribution (ephe.init's mean).  mod is differentiable almost everywhere
# (derivative 1), so phases move freely across the 0/1 seam.


def z_to_gait(z, config: ephe.EPHEConfig) -> Gait:
    """Unbounded z (…, 2·NoA) → :class:`Gait` through EPHE's bounded mapping."""
    return vector_to_gait(ephe.to_gait_vector(z, config))


@jit(static_argnames=("config",))
def _z_gaits(z, config):
    return z_to_gait(z, config)


@jit(static_argnames=("config",))
def _z_pullback(z, grad_gait, config):
    """∂reward/∂z from ∂reward/∂gait through EPHE's mapping (vjp of :func:`z_to_gait`)."""
    _, vjp = jax.vjp(lambda zz: z_to_gait(zz, config), z)
    return vjp(grad_gait)[0]


def batch_value_and_grad_z(model, z, options, config, checkpoint="chunks", chunk=None, remat_step=True):
    """Rewards (B,) and ∂reward/∂z (B, 2·NoA) for a batch of unbounded parameter vectors z (B, 2·NoA)
    (through :func:`batch_reward_and_grad`, then the vjp of the mapping)."""
    z = jnp.asarray(z, dtype=jnp.result_type(float))
    gaits = _z_gaits(z, config)
    v, _, gg = batch_reward_and_grad(model, gaits, options, checkpoint=checkpoint, chunk=chunk,
                                     remat_step=remat_step)
    return v, _z_pullback(z, gg, config)


OPTIMIZERS = ("adam", "sgd", "lion", "adamw", "rmsprop", "adabelief")


def make_optimizer(name: str = "adam", learning_rate: float = 0.05, clip: float | None = None):
    """An optax transformation (applied to −reward, i.e. descent): non-finite gradients zeroed,
    optional clip of the raw gradient's global norm to ``clip``, then the named optax optimiser."""
    import optax

    name = str(name).lower()
    if name not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {name!r}")
    if not (isinstance(learning_rate, (int, float)) and math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"learning_rate must be a finite number > 0, got {learning_rate!r}")
    parts = [optax.zero_nans()]
    if clip is not None:
        parts.append(optax.clip_by_global_norm(float(clip)))
    parts.append(getattr(optax, name)(learning_rate))
    return optax.chain(*parts)


@dataclasses.dataclass
class GradResult:
    """Result of :func:`optimize_gait`.

    curves: rewards (steps+1, restarts), m/s — row s is the reward at the parameters *before*
      update s (row ``steps`` is the final parameters; so row 0 is the initial gait).
    best_curve: (steps+1,) best reward seen so far over all restarts.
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


def initial_z(key, config: ephe.EPHEConfig, restarts: int):
    """EPHE's initial means (:func:`mubot_jax.ephe.init`) for ``restarts`` keys split from ``key``."""
    keys = jax.random.split(key, restarts)
    return jax.vmap(lambda k: ephe.init(k, config).mean)(keys)


def _check_search(model: Model, config, restarts, **counts):
    """Validate the shared arguments of the two optimisers; returns the EPHE config to use.

    ``counts`` maps a name to (value, minimum), e.g. ``steps=(steps, 0)``.
    """
    for name, (value, minimum) in {"restarts": (restarts, 1), **counts}.items():
        if not (isinstance(value, int) and value >= minimum):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    config = config or ephe.EPHEConfig(noa=model.noa)
    if config.noa != model.noa:
        raise ValueError(f"config.noa={config.noa} but the model has NoA={model.noa}")
    return config


def optimize_gait(model: Model, options: SimOptions = SimOptions(), key=None, *, restarts: int = 4,
                  steps: int = 100, optimizer: str = "adam", learning_rate: float = 0.05,
                  clip: float | None = None, config: ephe.EPHEConfig | None = None, z0=None,
                  checkpoint: str = "chunks", chunk: int | None = None, remat_step: bool = True,
                  callback: Callable[[int, np.ndarray, np.ndarray], Any] | None = None) -> GradResult:
    """Gradient ascent on the reward from ``restarts`` random starts, vmapped in one call per step.

    Starts: EPHE's initial means (``ephe.init`` with keys split from ``key``; default
    ``jax.random.PRNGKey(0)``) unless ``z0`` (restarts, 2·NoA) is given.  Each step evaluates reward and
    gradient of every restart (one batched call), then applies the optax ``optimizer``
    (:data:`OPTIMIZERS`; default Adam) to −reward.  Non-finite gradients are zeroed (the restart
    keeps its parameters for that step).  ``callback(step, rewards (R,), best_so_far)`` is called
    after each evaluation.  Returns a :class:`GradResult`.
    """
    import optax

    config = _check_search(model, config, restarts, steps=(steps, 0))
    tx = make_optimizer(optimizer, learning_rate, clip)
    if z0 is None:
        key = jax.random.PRNGKey(0) if key is None else key
        z = initial_z(key, config, restarts)
    else:
        z = jnp.asarray(z0, dtype=jnp.result_type(float))
        if z.shape != (restarts, config.dim):
            raise ValueError(f"z0 must have shape ({restarts}, {config.dim}), got {z.shape}")
    model = _as_float(model)
    opt_state = tx.init(z)

    @jit
    def update(z, g, opt_state):
        upd, opt_state = tx.update(-g, opt_state, z)
        return optax.apply_updates(z, upd), opt_state

    curves, best_curve, wall = [], [], []
    best, best_z, best_restart, n_nan = -np.inf, np.asarray(z[0]), 0, 0
    t0 = time.perf_counter()
    for s in range(steps + 1):
        v, g = batch_value_and_grad_z(model, z, options, config, checkpoint, chunk, remat_step)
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
            z, opt_state = update(z, g, opt_state)
    gamma = np.asarray(ephe.to_gait_vector(best_z, config))
    g = vector_to_gait(gamma)
    best_gait = Gait(amplitude=np.asarray(g.amplitude), phase=np.asarray(g.phase), frequency=np.asarray(g.frequency))
    return GradResult(curves=np.stack(curves), best_curve=np.asarray(best_curve), best_reward=best,
                      best_gait=best_gait, best_z=best_z, best_restart=best_restart,
                      z_final=np.asarray(z), n_nan=n_nan, wall=np.asarray(wall))


def gait_dict(gait: Gait) -> dict:
    """JSON-ready dict of a gait (amplitude V, phase cycles, frequency Hz)."""
    return {
        "amplitude": [float(a) for a in np.asarray(gait.amplitude)],
        "phase": [float(p) for p in np.asarray(gait.phase)],
        "frequency": float(np.asarray(gait.frequency)),
    }


@dataclasses.dataclass
class EPHEResult:
    """Result of :func:`optimize_gait_ephe` (S independent searches).

    curves: best reward of each update's M rollouts, (updates, S), m/s.
    best_curve: (updates,) best reward seen so far over all searches.
    best_reward, best_gait, best_z, best_search: the best single rollout seen.
    mean_gait: :class:`Gait` of the best search's final policy mean η (batch of S gaits in
      ``mean_gaits``).  wall: (updates,) seconds since the start after each update.
    """

    curves: np.ndarray
    best_curve: np.ndarray
    best_reward: float
    best_gait: Gait
    best_z: np.ndarray
    best_search: int
    mean_gaits: Gait
    wall: np.ndarray


def optimize_gait_ephe(model: Model, options: SimOptions = SimOptions(), key=None, *, restarts: int = 1,
                       updates: int = 40, config: ephe.EPHEConfig | None = None,
                       callback: Callable[[int, np.ndarray, float], Any] | None = None) -> EPHEResult:
    """EPHE (paper settings by default: M = 50 rollouts, best K = 25) from ``restarts`` independent
    searches, all rollouts of one update in one batched call (``mj.batch_rewards``).  The initial
    means come from ``ephe.init`` with keys split from ``key`` exactly as :func:`optimize_gait`'s
    starts do, so both optimisers start from the same gaits for the same key.
    ``callback(update, max_rewards (S,), best_so_far)`` after each update."""
    from .rollout import batch_rewards

    config = _check_search(model, config, restarts, updates=(updates, 1))
    key = jax.random.PRNGKey(0) if key is None else key
    k_run = jax.random.fold_in(key, 1)
    states = ephe.batch_init(jax.random.split(key, restarts), config)
    s_count, m_count = restarts, config.rollouts
    curves, best_curve, wall = [], [], []
    best, best_z, best_search = -np.inf, np.asarray(states.mean[0]), 0
    t0 = time.perf_counter()
    for u in range(updates):
        keys = jax.random.split(jax.random.fold_in(k_run, u), s_count)
        z, gamma = ephe.batch_ask(states, keys, config)
        gaits = vector_to_gait(gamma.reshape(s_count * m_count, -1))
        rewards = batch_rewards(model, gaits, options).reshape(s_count, m_count)
        states, info = ephe.batch_tell(states, z, rewards, config)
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
    g = vector_to_gait(ephe.to_gait_vector(best_z, config))
    best_gait = Gait(amplitude=np.asarray(g.amplitude), phase=np.asarray(g.phase), frequency=np.asarray(g.frequency))
    mg = vector_to_gait(ephe.to_gait_vector(states.mean, config))
    mean_gaits = Gait(amplitude=np.asarray(mg.amplitude), phase=np.asarray(mg.phase), frequency=np.asarray(mg.frequency))
    return EPHEResult(curves=np.stack(curves), best_curve=np.asarray(best_curve), best_reward=best,
                      best_gait=best_gait, best_z=best_z, best_search=best_search, mean_gaits=mean_gaits,
                      wall=np.asarray(wall))
