"""Reverse mode through a whole swim: the paper's reward integrated so that its gradient is
memory-bounded and fast, and the small hashable configs that choose how (as diffrax's adjoints do).

The reward is the same as :func:`mubot_jax.physics.rollout.reward` (forward speed: centre-of-mass
displacement over the last ``window`` seconds, projected on the circular-mean heading over the
window, divided by the window), integrated by :func:`reward_scan` in one of three ways:

* :class:`BatchedAdjoint` (default): a discrete adjoint with *batched* step Jacobians.  The forward
  pass stores every state (``N × 2(NoA+4)`` scalars: 96 kB for a 6 s swim at NoA 4).  The backward
  pass (a ``jax.custom_vjp``) works through the swim in blocks of ``block`` steps (default
  :data:`ADJOINT_BLOCK`), latest first: for each block it computes the step Jacobians
  ``J_i = ∂y_{i+1}/∂y_i`` in one vmapped forward-mode call (all but the two columns of the head's
  position, which are unit vectors: no step reads the position, and the heading's, which follows
  from the others by rotation equivariance), runs the adjoint recursion
  ``λ_i = ȳ_i + J_iᵀ λ_{i+1}`` (a ``d × d`` matrix–vector product per step), then pulls the block's
  ``λ``'s back to the step parameters in one vmapped reverse-mode call.  It is the exact derivative
  of the discrete (RK4) map, like ordinary autodiff, only arranged so that the expensive work runs
  as a few large batched kernels instead of ``N`` sequential small ones; on XLA:CPU, where one
  swimmer's step is a long chain of tiny scalar kernels, that is what makes the gradient cost a
  few forward passes rather than tens (docs/gradients.md).  Memory: the states plus one block's
  Jacobians, ``O(N·d + block·d²)``.
* :class:`CheckpointedReverse`: √N checkpointing with ordinary reverse mode: the ``N`` RK4 steps
  are split into ``m ≈ √N`` chunks of ``c = ⌈N/m⌉`` steps; the outer scan over chunks stores only
  the ``m`` chunk-boundary states and each chunk is wrapped in ``jax.checkpoint``, so its ``c``
  steps are recomputed during the backward pass.  With ``remat_step`` the step inside a chunk is
  itself checkpointed, so a chunk being differentiated stores ``c`` states, not every RK4
  intermediate.  Stored states are ``O(m + c) = O(√N)``; the cost is about one extra forward pass
  per level, but each backward step is a long sequential chain of small kernels.
* :class:`PlainReverse`: a plain scan; reverse mode stores every step's intermediates (``O(N)``).

The compiled value-and-gradient kernel, :func:`batched_gradient_kernel`, lives here too: both
:mod:`mubot_jax.physics.gradients` (``reward_and_grad``) and the gradient rule of the public
:func:`mubot_jax.physics.rollout.reward` call it, so a user's ``jax.grad`` of the reward runs (and,
at the same shapes, reuses) the same compiled program.

Padding: when ``N`` is not a multiple of the chunk/block size, the steps past ``N`` are masked
out (the state is passed through unchanged, and their adjoints are zero), so any ``N`` works.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp

import numpy as np

from ..xla import jit
from . import dynamics
from .gait import Gait
from .integrate import get_step
from .model import Model
from .swim import (SimOptions, State, batch_axes, centre_of_mass, electrical_power, forward_speed, initial_state,
                   vector_field)

#: Steps per block of the ``"adjoint"`` backward pass (one vmapped Jacobian call per block).
#: The batched Jacobian and parameter passes are bound by memory traffic, not by kernel count: at
#: batch 12 (NoA 4, 6 s swim, float32, 2-core CPU) blocks of 64 ran the Jacobian pass in 342 ms
#: instead of 414 ms and the parameter pass in 130 ms instead of 205 ms compared with blocks of 256
#: (one block's batched intermediates stay in cache), and need a quarter of the memory
#: (docs/gradients.md).
ADJOINT_BLOCK = 64

#: XLA:CPU runs a loop body sequentially, without thread-pool hand-offs, only when every buffer the
#: body touches is at most this many bytes (``ThunkExecutor``'s ``execute_sequential_buffer_threshold``,
#: not configurable).  Above it, each of the step's hundreds of small kernels is scheduled through
#: the thread pool and a loop runs about 4x slower, so the forward pass of the adjoint stores the
#: states in inner chunks small enough to stay under it.
_SEQUENTIAL_BUFFER_BYTES = 512

#: Leading state entries (the head's x, y) that no step reads: their columns of a step Jacobian are
#: unit vectors, known without differentiating (``_trajectory_bwd``).
_FIXED_COLUMNS = 2
#: State index of the heading ψ, whose Jacobian column follows from rotation equivariance
#: (``_heading_column``) instead of a tangent of its own.
_HEADING = 2


@dataclasses.dataclass(frozen=True)
class BatchedAdjoint:
    """Discrete adjoint with batched step Jacobians (the default; module docstring).

    block: steps per block of the backward pass (one vmapped Jacobian call per block)."""

    block: int = ADJOINT_BLOCK

    def __post_init__(self):
        if not (isinstance(self.block, int) and not isinstance(self.block, bool) and self.block >= 1):
            raise ValueError(f"block must be an integer >= 1, got {self.block!r}")


@dataclasses.dataclass(frozen=True)
class CheckpointedReverse:
    """√N checkpointing with ordinary reverse mode (module docstring).

    chunk: steps per checkpointed chunk (None: ≈ √N).  remat_step: also recompute each RK4 step
    inside a chunk being differentiated."""

    chunk: int | None = None
    remat_step: bool = True

    def __post_init__(self):
        if self.chunk is not None and not (isinstance(self.chunk, int) and self.chunk >= 1):
            raise ValueError(f"chunk must be an integer >= 1, got {self.chunk!r}")


@dataclasses.dataclass(frozen=True)
class PlainReverse:
    """Ordinary reverse mode through a plain scan: stores every step's intermediates (O(N))."""


ReverseMode = BatchedAdjoint | CheckpointedReverse | PlainReverse
#: CLI names of the reverse modes.
REVERSE_MODES = {"adjoint": BatchedAdjoint, "chunks": CheckpointedReverse, "none": PlainReverse}


def reverse_mode(name: str) -> ReverseMode:
    """The default config of a reverse mode by its CLI name (``adjoint``, ``chunks``, ``none``)."""
    try:
        return REVERSE_MODES[name]()
    except KeyError:
        raise ValueError(f"reverse mode must be one of {', '.join(REVERSE_MODES)}, got {name!r}") from None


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


def _as_arrays(params: dynamics.StepParams) -> dynamics.StepParams:
    """Every leaf a float array (a few leaves are Python constants), as ``jax.vjp`` outputs must be."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(float)), params)


def store_chunking(n: int, dtype, lanes: int) -> tuple[int, int]:
    """(outer, inner) loop lengths for storing ``n`` states: each stored leaf of the inner loop is
    ``lanes × inner`` scalars, kept within :data:`_SEQUENTIAL_BUFFER_BYTES` when possible (also
    :func:`mubot_jax.physics.rollout.simulate`'s storage)."""
    per_leaf = _SEQUENTIAL_BUFFER_BYTES // (jnp.dtype(dtype).itemsize * max(1, lanes))
    return chunking(n, per_leaf if per_leaf >= 1 else 64)


def _forward_states(model, gait, y0, n, dt, method, lanes):
    """States 0..n of the swim as an (n+1, d) array: the rollout's RK4 steps, in the stage-loop
    layout every gradient program uses (the vector field traced once, not per stage: a third less
    compile time; to rounding the rollout's states, mubot_jax.physics.integrate)."""
    f = vector_field(dynamics.step_params(model, gait))
    step = get_step(method, stage_loop=True)
    m, c = store_chunking(n, y0[0][0].dtype, lanes)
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


def _rotation_generator(v, nq: int):
    """G(y) = ∂/∂δ of the state rotated by δ about the world origin, at δ = 0: the head's position
    and velocity turn, (x, y) → (−y, x) and (ẋ, ẏ) → (−ẏ, ẋ), and the heading advances, ψ → 1;
    the joint angles and every rate in a body frame are unchanged."""
    g = jnp.zeros_like(v).at[0].set(-v[1]).at[1].set(v[0]).at[_HEADING].set(1.0)
    return g.at[nq].set(-v[nq + 1]).at[nq + 1].set(v[nq])


def _heading_column(v, out, cols, nq: int):
    """J e_ψ of a step y ↦ out = step(y) from its other columns (``cols[j] = J e_{j+3}``), for a
    state ``v`` with the head at the origin.

    Nothing in the swimmer or its fluid picks a direction in the plane (no walls, no current, no
    gravity in the plane; the drive depends on time only), so the vector field is rotation
    equivariant and so is every RK4 step of it: step(R_δ y) = R_δ step(y).  Differentiating in δ at
    0 gives J G(y) = G(step(y)) (:func:`_rotation_generator`).  With the head at the origin,
    G(y) = e_ψ − ẏ e_ẋ + ẋ e_ẏ, so J e_ψ = G(out) + ẏ J e_ẋ − ẋ J e_ẏ: exact up to rounding
    (tests/test_gradients.py compares it with the pushed-forward column)."""
    j_xd, j_yd = cols[nq - _HEADING - 1], cols[nq - _HEADING]  # J e_ẋ, J e_ẏ
    return _rotation_generator(out, nq) + v[nq + 1] * j_xd - v[nq] * j_yd


def _trajectory_bwd(n, dt, method, block, lanes, res, states_bar):
    model, gait, states = res
    d = states.shape[-1]
    nq = d // 2
    step = get_step(method, stage_loop=True)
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
    ptree, pullback = jax.vjp(lambda m, g: _as_arrays(dynamics.step_params(m, g)), model, gait)

    def flat_step(pt, v, t):
        return _ravel_state(step(vector_field(pt), t, _unravel_state(v, nq), dt))

    # The step does not read the position (x, y) of the head (state entries 0, 1; translation
    # invariance, dynamics.accelerations), so those two columns of every J_i are exactly the unit
    # vectors e_0, e_1, and the recursion passes λ's first two entries straight through.  The
    # heading's column follows from rotation equivariance (_heading_column).  So only d − 3
    # columns are pushed forward (d − 3 tangents per step instead of d: the Jacobian pass is most
    # of the gradient's cost).
    tangents = jnp.eye(d, dtype=states.dtype)[_HEADING + 1:]

    def block_columns(yb, tb):  # (k, d − 2, d): row j of entry i is J_i e_{j+2}
        # The head moved to the origin (no step reads its position), so that the step's position
        # output is its increment, without cancellation against a large x, y (_heading_column).
        yb = yb.at[:, :_FIXED_COLUMNS].set(0.0)

        # The tangents are the outer vmap, the block's steps the inner one, so that each tangent
        # kernel runs over a contiguous (steps,) axis rather than a (d − 3,) one: XLA:CPU
        # vectorises the minor axis, and d − 3 = 13 at NoA 4 fills one 8-wide AVX2 vector and
        # part of a second (docs/gradients.md).  The primal step is batched over the steps only.
        def column(e):
            return jax.vmap(lambda v, t: jax.jvp(lambda v: flat_step(ptree, v, t), (v,), (e,)))(yb, tb)

        out, cols = jax.vmap(column, out_axes=(None, 0))(tangents)
        cols = jnp.swapaxes(cols, 0, 1)  # (k, d − 3, d)
        heading = jax.vmap(lambda v, o, c: _heading_column(v, o, c, nq))(yb, out, cols)
        return jnp.concatenate([heading[:, None], cols], axis=1)

    def one_block(carry, xs):
        g, acc = carry  # g = J_{i}ᵀ λ_{i+1} flowing into the block from the later steps
        yb, tb, lb = xs
        # (1) the block's step Jacobians (all but the fixed columns): one vmapped forward-mode call
        jac = block_columns(yb, tb)

        # (2) the adjoint recursion through the block, latest step first
        def back(g, x):
            jk, lk = x
            lam = lk + g  # λ_{i+1}
            return jnp.concatenate([lam[:_FIXED_COLUMNS], jk @ lam]), lam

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
    y0 = initial_state(model, state)
    n = options.n_steps
    n1 = n - options.n_window
    states = _trajectory(model, gait, y0, n, options.dt, options.method, block, lanes)
    links = dynamics.step_params(model, gait).links
    nq = len(y0[0])
    com0 = centre_of_mass(links, tuple(states[n1, j] for j in range(nq)))
    com1 = centre_of_mass(links, tuple(states[n, j] for j in range(nq)))
    psi = states[n1 + 1:, 2]  # headings of the window's states n1+1..n
    speed = forward_speed(com0, com1, jnp.sum(jnp.cos(psi)), jnp.sum(jnp.sin(psi)), options.window)
    if not options.objective.needs_power:
        return speed
    # P̄_el over the window's states n1..n−1 (left Riemann sum, as the forward rollout): a function
    # of the stored states, so the adjoint's state cotangents carry its gradient, and of the gait
    # and model directly (ordinary reverse mode outside the custom_vjp)
    t = (n1 + jnp.arange(options.n_window)) * options.dt
    power = electrical_power(model, gait, t, tuple(states[n1:n, nq + 3 + j] for j in range(model.noa)))
    return options.objective.value(speed, jnp.mean(power))


def reward_scan(model: Model, gait: Gait, options: SimOptions, state: State | None = None,
                reverse: ReverseMode = BatchedAdjoint(), lanes: int = 1):
    """The paper's reward (m/s) of one swimmer, differentiable; ``reverse`` picks how reverse mode
    runs (:class:`BatchedAdjoint`, :class:`CheckpointedReverse` or :class:`PlainReverse`).

    Pure and traceable (not jitted: :func:`batched_gradient_kernel` jits it at the API edge).
    ``lanes``: how many rollouts the caller vmaps together (a static hint for the adjoint's state
    storage, see :data:`_SEQUENTIAL_BUFFER_BYTES`)."""
    if isinstance(reverse, BatchedAdjoint):
        return _reward_adjoint(model, gait, options, state, reverse.block, lanes)
    if not isinstance(reverse, (CheckpointedReverse, PlainReverse)):
        raise ValueError(f"reverse must be BatchedAdjoint(), CheckpointedReverse() or PlainReverse(), got {reverse!r}")
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    step = get_step(options.method, stage_loop=True)
    y0 = initial_state(model, state)
    dt = options.dt
    n = options.n_steps
    n1 = n - options.n_window  # steps before the reward window
    links = params.links
    zero = jnp.zeros_like(y0[0][0])
    com_start = centre_of_mass(links, y0[0])

    needs_power = options.objective.needs_power

    def one(carry, i):
        """Step i (0-based) → state i+1; accumulate heading in the window; latch COM at n1; with a
        power objective, accumulate P_el of the pre-step state over the window (as the rollout)."""
        if needs_power:
            y, hc, hs, cx, cy, pw = carry
            live_pre = jnp.logical_and(i < n, i >= n1)
            pw = pw + jnp.where(live_pre, electrical_power(model, gait, i * dt, y[1][3:]), 0.0)
        else:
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
        if needs_power:
            return (y_new, hc, hs, cx, cy, pw)
        return (y_new, hc, hs, cx, cy)

    carry0 = (y0, zero, zero, com_start[0], com_start[1]) + ((zero,) if needs_power else ())
    if isinstance(reverse, PlainReverse):
        def body(carry, i):
            return one(carry, i), None

        carry, _ = jax.lax.scan(body, carry0, jnp.arange(n))
    else:
        m, c = chunking(n, reverse.chunk)
        step_fn = jax.checkpoint(one) if reverse.remat_step else one

        def inner(carry, i):
            return step_fn(carry, i), None

        @jax.checkpoint
        def run_chunk(carry, k):
            carry, _ = jax.lax.scan(inner, carry, k * c + jnp.arange(c))
            return carry

        def outer(carry, k):
            return run_chunk(carry, k), None

        carry, _ = jax.lax.scan(outer, carry0, jnp.arange(m))
    y, hc, hs, cx, cy = carry[:5]
    speed = forward_speed((cx, cy), centre_of_mass(links, y[0]), hc, hs, options.window)
    return options.objective.value(speed, carry[5] / options.n_window) if needs_power else speed


# ---- the compiled value-and-gradient kernel ------------------------------------------------------


def as_float(tree):
    """Every leaf of a pytree as an array of the default float dtype (what the kernels trace)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.result_type(float)), tree)


def _value_and_grad(model, gait, state, options, reverse, lanes):
    fn = lambda m, g, s: reward_scan(m, g, options, s, reverse, lanes)  # noqa: E731
    value, (gm, gg, gs) = jax.value_and_grad(fn, argnums=(0, 1, 2))(model, gait, state)
    return value, gm, gg, gs


@jit(static_argnames=("options", "reverse"), nested="callback")
def batched_gradient_kernel(model: Model, gaits: Gait, options: SimOptions, reverse: ReverseMode,
                            state: State | None = None):
    """Rewards (B,) m/s and their gradients ``(rewards, grad_model, grad_gait, grad_state)`` of a
    batch: the one compiled gradient kernel of the package (float leaves expected; no checks).

    ``gaits`` (and ``state``, when given: q, qd of shape (B, NoA+4)) have a leading axis B; model
    leaves with a leading axis (``stack_models``) are vmapped with the gaits, scalar leaves are
    shared (in_axes None), which is the one-model kernel unchanged.  Every gradient leaf has a
    leading axis B; ``grad_state`` is None when ``state`` is (the rest state is a constant).
    """
    lanes = int(np.shape(gaits.frequency)[0])
    return jax.vmap(lambda m, g, s: _value_and_grad(m, g, s, options, reverse, lanes),
                    in_axes=(batch_axes(model), 0, None if state is None else 0))(model, gaits, state)
