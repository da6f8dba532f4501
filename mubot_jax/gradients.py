"""Differentiable gaits: the paper's reward with memory-bounded reverse mode, sensitivities, and a
gradient-ascent gait optimiser (issue #4; see ``docs/gradients.md``).

The reward is the same as :func:`mubot_jax.rollout.reward` (forward speed: centre-of-mass
displacement over the last ``window`` seconds, projected on the circular-mean heading over the
window, divided by the window), but integrated by this module so that reverse mode is
memory-bounded and fast.  Three ways to get its gradient (``checkpoint=``):

* ``"adjoint"`` (default): a discrete adjoint with *batched* step Jacobians.  The forward pass
  stores every state (``N × 2(NoA+4)`` scalars: 96 kB for a 6 s swim at NoA 4).  The backward pass
  (a ``jax.custom_vjp``) works through the swim in blocks of ``chunk`` steps (default
  :data:`ADJOINT_BLOCK`), latest first: for each block it computes the ``chunk`` step Jacobians
  ``J_i = ∂y_{i+1}/∂y_i`` in one vmapped forward-mode call, runs the adjoint recursion
  ``λ_i = ȳ_i + J_iᵀ λ_{i+1}`` (a ``d × d`` matrix–vector product per step), then pulls the block's
  ``λ``'s back to the step parameters in one vmapped reverse-mode call.  It is the exact derivative
  of the discrete (RK4) map, like ordinary autodiff, only arranged so that the expensive work runs
  as a few large batched kernels instead of ``N`` sequential small ones; on XLA:CPU, where one
  swimmer's step is a long chain of tiny scalar kernels, that is what makes the gradient cost a
  few forward passes rather than tens (docs/gradients.md).  Memory: the states plus one block's
  Jacobians, ``O(N·d + chunk·d²)``.
* ``"chunks"``: √N checkpointing with ordinary reverse mode: the ``N`` RK4 steps are split into
  ``m ≈ √N`` chunks of ``c = ⌈N/m⌉`` steps; the outer scan over chunks stores only the ``m``
  chunk-boundary states and each chunk is wrapped in ``jax.checkpoint``, so its ``c`` steps are
  recomputed during the backward pass.  The step inside a chunk is itself checkpointed
  (``remat_step=True``), so a chunk being differentiated stores ``c`` states, not every RK4
  intermediate.  Stored states are ``O(m + c) = O(√N)``; the cost is about one extra forward pass
  per level, but each backward step is a long sequential chain of small kernels.
* ``"none"``: a plain scan; reverse mode stores every step's intermediates (``O(N)``).

Padding: when ``N`` is not a multiple of the chunk/block size, the steps past ``N`` are masked
out (the state is passed through unchanged, and their adjoints are zero), so any ``N`` works.

Everything is pure and traceable; the jitted entry points use :func:`mubot_jax._jit.jit` (plain
``jax.jit`` compiles this model far more slowly, see ``_jit.py``).  Compiling a gradient is
expensive (tens of seconds to minutes on a 2-core CPU): call the same function with the same
static options and batch size to reuse the compilation.
"""

from __future__ import annotations

import dataclasses
import functools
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
from .model import LinkConstants, Model
from .rollout import SimOptions, State, _batch_axes, _initial, _vector_field, centre_of_mass, forward_speed

CHECKPOINT_MODES = ("adjoint", "chunks", "none")

#: Steps per block of the ``"adjoint"`` backward pass (one vmapped Jacobian call per block).
#: Measured with benchmarks/grad_cost.py (NoA 4, 6 s swim, float32, 2-core CPU): gradient ÷
#: forward 2.2 at one rollout and about 6 at 12, with 64 → 512 steps per block within ±10 % of
#: that; 256 keeps one block's Jacobians and batched intermediates to about 3 MB per rollout.
ADJOINT_BLOCK = 256

#: XLA:CPU runs a loop body sequentially, without thread-pool hand-offs, only when every buffer the
#: body touches is at most this many bytes (``ThunkExecutor``'s ``execute_sequential_buffer_threshold``,
#: not configurable).  Above it, each of the step's hundreds of small kernels is scheduled through
#: the thread pool and a loop runs about 4x slower, so the forward pass of the adjoint stores the
#: states in inner chunks small enough to stay under it.
_SEQUENTIAL_BUFFER_BYTES = 512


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


# ---- discrete adjoint with batched step Jacobians (checkpoint="adjoint") -------------------------


def _ravel_state(y):
    """State pytree ((q_0..), (qd_0..)) → (..., d) array, q first."""
    return jnp.stack(tuple(y[0]) + tuple(y[1]), axis=-1)


def _unravel_state(v, nq: int):
    return (tuple(v[..., j] for j in range(nq)), tuple(v[..., nq + j] for j in range(nq)))


_LINK_FIELDS = tuple(f.name for f in dataclasses.fields(LinkConstants))


def _params_tree(params: dynamics.StepParams):
    """StepParams → a plain pytree of float arrays (LinkConstants is not a pytree node)."""
    links = tuple(getattr(params.links, name) for name in _LINK_FIELDS)
    tree = (links, params.stiffness, params.emf_damping, params.torque_sin, params.torque_cos,
            params.omega_drive)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(float)), tree)


def _params_from_tree(tree) -> dynamics.StepParams:
    links = LinkConstants(**dict(zip(_LINK_FIELDS, tree[0])))
    return dynamics.StepParams(links, *tree[1:])


def _store_chunking(n: int, dtype, lanes: int) -> tuple[int, int]:
    """(outer, inner) loop lengths for storing ``n`` states: each stored leaf of the inner loop is
    ``lanes × inner`` scalars, kept within :data:`_SEQUENTIAL_BUFFER_BYTES` when possible."""
    per_leaf = _SEQUENTIAL_BUFFER_BYTES // (jnp.dtype(dtype).itemsize * max(1, lanes))
    return chunking(n, per_leaf if per_leaf >= 1 else 64)


def _forward_states(model, gait, y0, n, dt, method, lanes):
    """States 0..n of the swim as an (n+1, d) array (RK4 steps exactly as the rollout takes them)."""
    f = _vector_field(dynamics.step_params(model, gait))
    step = get_step(method)
    m, c = _store_chunking(n, y0[0][0].dtype, lanes)
    pad = m * c != n

    def inner(carry, _):
        i, y = carry
        y_new = step(f, i * dt, y, dt)
        if pad:  # steps past n pass the state through
            live = i < n
            y_new = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), y_new, y)
        return (i + 1, y_new), y_new

    def outer(carry, _):
        return jax.lax.scan(inner, carry, None, length=c)

    # A carried step counter, not scanned-over indices: an index array of N entries would be a
    # buffer over the sequential-execution threshold in the loop body.
    _, ys = jax.lax.scan(outer, (jnp.zeros((), jnp.int32), y0), None, length=m)
    states = _ravel_state(jax.tree_util.tree_map(lambda a: a.reshape(m * c), ys))  # states 1..m·c
    return jnp.concatenate([_ravel_state(y0)[None], states[:n]], axis=0)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5, 6, 7))
def _trajectory(model, gait, y0, n, dt, method, block, lanes):
    """(n+1, d) states of the swim; differentiable in (model, gait, y0) by the batched adjoint."""
    return _forward_states(model, gait, y0, n, dt, method, lanes)


def _trajectory_fwd(model, gait, y0, n, dt, method, block, lanes):
    states = _forward_states(model, gait, y0, n, dt, method, lanes)
    return states, (model, gait, states)


def _trajectory_bwd(n, dt, method, block, lanes, res, states_bar):
    model, gait, states = res
    d = states.shape[-1]
    nq = d // 2
    step = get_step(method)
    k = min(block, n)
    nb = -(-n // k)
    total = nb * k
    # Step i maps state i to i+1 (i = 0..total-1); steps past n are padding: their states are
    # state n (finite) and their adjoints are zero, so they contribute exactly nothing.
    ys = states[:n]
    lam_in = states_bar[1:]  # ȳ of state i+1, by step i
    if total > n:
        ys = jnp.concatenate([ys, jnp.broadcast_to(states[n], (total - n, d))])
        lam_in = jnp.concatenate([lam_in, jnp.zeros((total - n, d), states_bar.dtype)])
    ts = jnp.arange(total) * dt  # the same i·dt as the forward pass
    ptree, pullback = jax.vjp(lambda m, g: _params_tree(dynamics.step_params(m, g)), model, gait)

    def flat_step(pt, v, t):
        return _ravel_state(step(_vector_field(_params_from_tree(pt)), t, _unravel_state(v, nq), dt))

    def one_block(carry, xs):
        g, acc = carry  # g = J_{i}ᵀ λ_{i+1} flowing into the block from the later steps
        yb, tb, lb = xs
        # (1) the block's step Jacobians, one vmapped forward-mode call: (k, d, d)
        jac = jax.vmap(jax.jacfwd(lambda v, t: flat_step(ptree, v, t)))(yb, tb)

        # (2) the adjoint recursion through the block, latest step first
        def back(g, x):
            jk, lk = x
            lam = lk + g  # λ_{i+1}
            return lam @ jk, lam

        g, lams = jax.lax.scan(back, g, (jac, lb), reverse=True)
        # (3) Σ_i λ_{i+1}ᵀ ∂step_i/∂params, one vmapped reverse-mode call.  The parameters are
        # broadcast per step so the transposed program has no reductions inside; summed after.
        pk = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (yb.shape[0],) + jnp.shape(x)), ptree)
        per = jax.vmap(jax.grad(lambda pt, v, t, lam: jnp.dot(flat_step(pt, v, t), lam)))(pk, yb, tb, lams)
        acc = jax.tree_util.tree_map(lambda a, p: a + jnp.sum(p, axis=0), acc, per)
        return (g, acc), None

    zero = jax.tree_util.tree_map(jnp.zeros_like, ptree)
    xs = (ys.reshape(nb, k, d), ts.reshape(nb, k), lam_in.reshape(nb, k, d))
    (g, acc), _ = jax.lax.scan(one_block, (jnp.zeros((d,), states.dtype), zero), xs, reverse=True)
    model_bar, gait_bar = pullback(acc)
    return model_bar, gait_bar, _unravel_state(states_bar[0] + g, nq)


_trajectory.defvjp(_trajectory_fwd, _trajectory_bwd)


def _reward_adjoint(model, gait, options, state, block, lanes):
    y0 = _initial(model, state)
    n = options.n_steps
    n1 = n - options.n_window
    states = _trajectory(model, gait, y0, n, options.dt, options.method, block, lanes)
    links = dynamics.step_params(model, gait).links
    nq = len(y0[0])
    com0 = centre_of_mass(links, tuple(states[n1, j] for j in range(nq)))
    com1 = centre_of_mass(links, tuple(states[n, j] for j in range(nq)))
    psi = states[n1 + 1:, 2]  # headings of the window's states n1+1..n
    return forward_speed(com0, com1, jnp.sum(jnp.cos(psi)), jnp.sum(jnp.sin(psi)), options.window)


def _reward_scan(model: Model, gait: Gait, options: SimOptions, state: State | None = None,
                 checkpoint: str = "adjoint", chunk: int | None = None, remat_step: bool = True,
                 lanes: int = 1):
    """The paper's reward (m/s), differentiable; ``checkpoint`` picks how reverse mode runs.

    ``chunk``: steps per block (``"adjoint"``, default :data:`ADJOINT_BLOCK`) or per checkpointed
    chunk (``"chunks"``, default ≈ √N).  ``lanes``: how many rollouts the caller vmaps together (a
    static hint for the adjoint's state storage, see :data:`_SEQUENTIAL_BUFFER_BYTES`)."""
    if checkpoint not in CHECKPOINT_MODES:
        raise ValueError(f"checkpoint must be one of {', '.join(CHECKPOINT_MODES)}, got {checkpoint!r}")
    if chunk is not None and not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    if checkpoint == "adjoint":
        return _reward_adjoint(model, gait, options, state, chunk or ADJOINT_BLOCK, lanes)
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
    return forward_speed((cx, cy), centre_of_mass(links, y[0]), hc, hs, options.window)


reward = jit(_reward_scan, static_argnames=("options", "checkpoint", "chunk", "remat_step", "lanes"))
reward.__doc__ = """Forward reward (m/s) through this module's scan (same value as ``mj.reward``)."""


def _value_and_grad(model, gait, options, checkpoint="adjoint", chunk=None, remat_step=True, lanes=1):
    fn = lambda m, g: _reward_scan(m, g, options, None, checkpoint, chunk, remat_step, lanes)  # noqa: E731
    value, (gm, gg) = jax.value_and_grad(fn, argnums=(0, 1))(model, gait)
    return value, gm, gg


@jit(static_argnames=("options", "checkpoint", "chunk", "remat_step"))
def _batch_value_and_grad(model, gaits, options, checkpoint="adjoint", chunk=None, remat_step=True):
    # Model leaves with a leading axis (stack_models) are vmapped with the gaits; scalar leaves are
    # shared (in_axes None), which is the original one-model kernel unchanged.
    lanes = int(np.shape(gaits.frequency)[0])
    return jax.vmap(lambda m, g: _value_and_grad(m, g, options, checkpoint, chunk, remat_step, lanes),
                    in_axes=(_batch_axes(model), 0))(model, gaits)


def _as_float(tree):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(float)), tree)


def batch_reward_and_grad(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *,
                          checkpoint: str = "adjoint", chunk: int | None = None, remat_step: bool = True):
    """Rewards (B,) and gradients of a batch of gaits (leading axis B), in one jitted, vmapped call:
    ``(rewards, grad_model, grad_gait)`` where every leaf of ``grad_model`` (a :class:`Model`) and
    ``grad_gait`` (a :class:`Gait`) has a leading axis B.

    ``model`` is shared by the batch, or, as in :func:`mubot_jax.batch_rewards`, has length-B
    leaves (one model per rollout, from :func:`mubot_jax.stack_models`, e.g. a C_a × C_p grid).

    This is the one compiled gradient kernel of the module (:func:`reward_and_grad` calls it with
    B = 1, :func:`optimize_gait` with B = restarts), so equal (options, checkpoint, B) share one
    compilation."""
    return _batch_value_and_grad(_as_float(model), _as_float(gaits), options, checkpoint, chunk, remat_step)


def reward_and_grad(model: Model, gait: Gait, options: SimOptions = SimOptions(), *,
                    checkpoint: str = "adjoint", chunk: int | None = None, remat_step: bool = True):
    """``(reward, grad_model, grad_gait)``: the reward (m/s) and its gradient w.r.t. every leaf of
    the model (a :class:`Model` of partial derivatives: ``.ca``, ``.cp``, ``.stiffness`` (per N·m/rad
    of K̃_b), ``.resistance`` …) and of the gait (a :class:`Gait`: ``.amplitude`` per V, ``.phase``
    per cycle — entry 0 is 0, Ψ_1 is ignored — and ``.frequency`` per Hz).

    ``checkpoint``: ``"adjoint"`` (batched discrete adjoint, default), ``"chunks"`` (√N
    checkpointing) or ``"none"`` (see the module docstring); ``chunk``: steps per adjoint block
    (default :data:`ADJOINT_BLOCK`) or per checkpointed chunk (default ≈ √N); ``remat_step``
    (``"chunks"`` only): also recompute each RK4 step inside a chunk."""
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


def batch_sensitivities(model: Model, gaits: Gait, options: SimOptions = SimOptions(), **kw) -> dict:
    """:func:`sensitivities` for a batch, in one jitted, vmapped reverse-mode call.

    Args:
      model: a :class:`Model` shared by the batch, or with length-B leaves (one model per rollout,
        from :func:`mubot_jax.stack_models`, e.g. every point of a C_a × C_p grid).
      gaits: a :class:`Gait` with leading axis B (amplitude (B, NoA) V, phase (B, NoA) cycles,
        frequency (B,) Hz).
      options: :class:`SimOptions` (static: equal options and B reuse one compilation).
      kw: go to :func:`batch_reward_and_grad` (``checkpoint``, ``chunk``, ``remat_step``).

    Returns:
      a dict of numpy arrays of shape (B,): ``reward`` (m/s), ``dU_dCa``, ``dU_dCp`` (m/s per unit
      coefficient), ``dU_dKb_hat`` (m/s per N·mm/rad of K̂_b), ``dU_dstiffness_nm`` (m/s per N·m/rad
      of K̃_b), ``dU_dR`` (m/s per Ω).  NaN marks a rollout that diverged.
    """
    value, gm, _ = batch_reward_and_grad(model, gaits, options, **kw)
    ar = np.asarray(model.aspect_ratio, dtype=float)
    dk = np.asarray(gm.stiffness, dtype=float)
    return {
        "reward": np.asarray(value, dtype=float),
        "dU_dCa": np.asarray(gm.ca, dtype=float),
        "dU_dCp": np.asarray(gm.cp, dtype=float),
        "dU_dKb_hat": dk * ar**4 / 1e3,
        "dU_dstiffness_nm": dk,
        "dU_dR": np.asarray(gm.resistance, dtype=float),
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


def batch_value_and_grad_z(model, z, options, config, checkpoint="adjoint", chunk=None, remat_step=True):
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
                  checkpoint: str = "adjoint", chunk: int | None = None, remat_step: bool = True,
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
