"""Rollouts: integrate one swimmer with ``lax.scan``, vmapped outside; the paper's reward.

Public (plain functions with their real signatures, each calling one jitted kernel):
  * :func:`simulate` — one swim → :class:`Trajectory` (decimated states + centre of mass).
  * :func:`reward` — the paper's reward for one swimmer (no trajectory stored).
  * :func:`batch_rewards` — rewards of a batch of gaits (and optionally of models), one call.

"Forward speed" (docs/model.md §6): the displacement of the centre of mass over the reward
window [T − window, T], projected on the head's circular-mean swimming direction over that window,
divided by the window length.  It is signed: swimming backwards gives a negative reward.

JAX transforms (docs/gradients.md, "Transforms of the public functions"): all three compose with
``jax.jit``, ``jax.vmap``, ``jax.grad`` / ``jax.value_and_grad`` and their nesting; under a user's
trace the kernels of :func:`reward` and :func:`batch_rewards` run as the package's own compiled
executables (``nested="callback"`` in :func:`mubot_jax.xla.jit`), so a plain ``jax.jit`` around
them is not the XLA-defaults trap it would be for an inlined rollout.  The gradient of
:func:`reward` and :func:`batch_rewards` is a ``jax.custom_vjp`` whose forward pass runs the batched
discrete adjoint (:func:`~mubot_jax.physics.adjoint.batched_gradient_kernel`, the kernel of
:func:`~mubot_jax.physics.gradients.reward_and_grad`), because ordinary reverse mode through the
rollout's time loop takes minutes to compile and runs tens of forward passes; the value without a
gradient still comes from the cheaper forward kernel.  Forward mode (``jax.jvp``, ``jax.jacfwd``) is
therefore not defined for these two (a ``custom_vjp`` has none); :func:`simulate` is differentiated
by ordinary autodiff, in either mode.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from .. import distributed
from ..checks import check_resolution
from ..xla import jit
from . import dynamics
from .adjoint import BatchedAdjoint, as_float, batched_gradient_kernel, store_chunking
from .gait import Gait
from .integrate import get_step
from .model import Model
# The swim's definitions live in .swim (the adjoint needs them too); re-exported here, where the
# public API has always named them.
from .swim import (Objective, SimOptions, State, batch_axes, centre_of_mass, electrical_power,  # noqa: F401
                   forward_speed, initial_state, link_frames, rest_state, unstack, vector_field)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A stored swim (arrays; shapes for one swimmer, batch axes lead).

    t: (T,) s;  q, qd: (T, NoA+4) as in :class:`State`;  com: (T, 2) centre of mass, m.
    """

    t: Any
    q: Any
    qd: Any
    com: Any


def _advance(f, step, y, t0, dt, n_steps):
    def body(i, y):
        return step(f, t0 + i * dt, y, dt)

    return jax.lax.fori_loop(0, n_steps, body, y)


def _simulate(model: Model, gait: Gait, options: SimOptions, state: State | None = None) -> Trajectory:
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    step = get_step(options.method)
    y0 = initial_state(model, state)
    dt, k = options.dt, options.save_every
    n_save = options.n_steps // k
    # Samples are stored through an inner scan whose stacked leaves stay within XLA:CPU's
    # sequential-execution threshold, with a carried sample counter instead of scanned-over
    # indices (adjoint._SEQUENTIAL_BUFFER_BYTES): a loop body that touches a larger buffer sends
    # every one of the step's kernels through the thread pool, several times slower for one swimmer.
    m, c = store_chunking(n_save, y0[0][0].dtype, 1)

    def inner(carry, _):
        i, y = carry
        y = _advance(f, step, y, i * k * dt, dt, k)
        return (i + 1, y), y

    def outer(carry, _):
        return jax.lax.scan(inner, carry, None, length=c)

    _, ys = jax.lax.scan(outer, (jnp.zeros((), jnp.int32), y0), None, length=m)
    # samples 1..m·c; past n_save (when m·c > n_save) the swim went on beyond its duration: dropped
    ys = jax.tree_util.tree_map(lambda a: a.reshape((m * c,) + a.shape[2:])[:n_save], ys)
    q = jnp.stack([jnp.concatenate([y0[0][j][None], ys[0][j]]) for j in range(len(y0[0]))], axis=-1)
    qd = jnp.stack([jnp.concatenate([y0[1][j][None], ys[1][j]]) for j in range(len(y0[1]))], axis=-1)
    com = jnp.stack(centre_of_mass(params.links, unstack(q, q.shape[-1])), axis=-1)
    t = jnp.arange(n_save + 1) * (k * dt)
    return Trajectory(t=t.astype(q.dtype), q=q, qd=qd, com=com)


def _reward(model: Model, gait: Gait, options: SimOptions, state: State | None = None):
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    step = get_step(options.method)
    y0 = initial_state(model, state)
    dt = options.dt
    n1 = options.n_steps - options.n_window
    y = _advance(f, step, y0, 0.0, dt, n1) if n1 > 0 else y0
    com0 = centre_of_mass(params.links, y[0])

    zero = jnp.zeros_like(y0[0][0])
    objective = options.objective
    if not objective.needs_power:  # the paper's reward: exactly the kernel it always compiled
        def body(i, carry):
            y, hc, hs = carry
            y = step(f, (n1 + i) * dt, y, dt)
            return y, hc + jnp.cos(y[0][2]), hs + jnp.sin(y[0][2])

        y, hc, hs = jax.lax.fori_loop(0, options.n_window, body, (y, zero, zero))
        com1 = centre_of_mass(params.links, y[0])
        return forward_speed(com0, com1, hc, hs, options.window)

    def body_power(i, carry):
        # P_el at the state *before* the step: the window's left Riemann sum over [T − window, T),
        # the mean that study.analysis takes over the stored samples (Eq. E2)
        y, hc, hs, pw = carry
        t = (n1 + i) * dt
        pw = pw + electrical_power(model, gait, t, y[1][3:])
        y = step(f, t, y, dt)
        return y, hc + jnp.cos(y[0][2]), hs + jnp.sin(y[0][2]), pw

    y, hc, hs, pw = jax.lax.fori_loop(0, options.n_window, body_power, (y, zero, zero, zero))
    com1 = centre_of_mass(params.links, y[0])
    return objective.value(forward_speed(com0, com1, hc, hs, options.window), pw / options.n_window)


def check_swimmer(model, gait, options, drive: bool = True) -> None:
    """The single-swimmer API's edge check (shapes are static: free inside ``jit`` and ``vmap``,
    where they are the per-swimmer shapes): ``ValueError`` naming what does not fit; with
    ``drive``, also a concrete frequency that ``options.dt`` does not resolve (:func:`check_drive`)."""
    if not isinstance(model, Model):
        raise ValueError(f"model must be a mubot_jax Model (make_model), got {type(model).__name__}")
    if not isinstance(gait, Gait):
        raise ValueError(f"gait must be a mubot_jax Gait (make_gait), got {type(gait).__name__}")
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    shapes = (np.shape(gait.amplitude), np.shape(gait.phase), np.shape(gait.frequency))
    if shapes != ((model.noa,), (model.noa,), ()):
        raise ValueError(f"one swimmer needs a gait for its NoA={model.noa} actuators: amplitude and phase of shape "
                         f"({model.noa},) and a scalar frequency, got {shapes[0]}, {shapes[1]}, {shapes[2]} (a batch "
                         "of gaits goes to batch_rewards, or vmap this function)")
    if drive:
        check_drive(gait, options)


def check_state(model, state) -> None:
    """``ValueError`` unless ``state`` is None or a :class:`State` of this model's NoA+4 coordinates
    (a state of another robot would otherwise run with its coordinates read as this one's)."""
    if state is None:
        return
    if not isinstance(state, State):
        raise ValueError(f"state must be a mubot_jax State (rest_state(model)) or None, got {type(state).__name__}")
    n = model.noa + 4
    if np.shape(state.q) != (n,) or np.shape(state.qd) != (n,):
        raise ValueError(f"state must hold q and qd of shape ({n},) for the model's NoA={model.noa} "
                         f"(rest_state(model)), got {np.shape(state.q)} and {np.shape(state.qd)}")


def check_drive(gaits: Gait, options) -> None:
    """``ValueError`` when a concrete gait's frequency is not resolved by ``options.dt`` (fewer than
    :data:`~mubot_jax.checks.MIN_STEPS_PER_CYCLE` steps per cycle: the swim would return a number
    for a drive the integrator cannot follow).  Traced frequencies (inside jit) are not checked."""
    f = gaits.frequency
    if isinstance(f, jax.core.Tracer) or np.size(f) == 0:
        return
    check_resolution(float(np.max(np.asarray(f))), options.dt, "gait frequency")


simulate_kernel = jit(_simulate, static_argnames=("options",))
simulate_kernel.__doc__ = """The jitted kernel of :func:`simulate` (no conversion): ``(model, gait, options, state)``."""

reward_kernel = jit(_reward, static_argnames=("options",), nested="callback")
reward_kernel.__doc__ = """The jitted forward kernel of :func:`reward` (no gradient rule): ``(model, gait, options,
state)`` → m/s."""


def simulate(model: Model, gait: Gait, options: SimOptions = SimOptions(), state: State | None = None) -> Trajectory:
    """Simulate one swim and return its decimated trajectory.

    Args:
      model: the robot and fluid (:class:`~mubot_jax.physics.model.Model`, SI units).
      gait: one :class:`~mubot_jax.physics.gait.Gait`: amplitude (NoA,) V, phase (NoA,) cycles
        (Ψ_1 ignored), frequency () Hz.
      options: :class:`SimOptions` (static: time step dt s, duration s, window s, method,
        save_every steps); a different value recompiles.
      state: initial :class:`State` (q in m, m, rad, rad…; qd in m/s, rad/s); default
        :func:`rest_state`: at rest, straight, head at the origin swimming along +x.

    Returns:
      :class:`Trajectory`: t (T,) s, q and qd (T, NoA+4) as in :class:`State`, com (T, 2) m, one
      sample every ``options.save_every`` steps, the initial state first.

    Jitted (one compile per shape and ``options``); composes with ``jax.jit``, ``vmap``, ``grad``
    and ``jvp`` by ordinary autodiff through the time loop (fine for short swims, slow to compile
    for long ones — for gradients of the reward use :func:`reward`).  Take its gradients inside
    ``mubot_jax.jit`` (or a ``jax.jit`` with ``compiler_options=mubot_jax.xla.compiler_options()``):
    JAX cannot give a jit nested in autodiff the package's XLA options, and an eager ``jax.grad``
    compiles without them — on the CPU, 590 s instead of 21 s for a 0.2 s swim at NoA 1.
    """
    check_swimmer(model, gait, options)
    check_state(model, state)
    return simulate_kernel(model, gait, options, state)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _differentiable_reward(options, model, gait, state):
    return reward_kernel(model, gait, options, state)


def _differentiable_reward_fwd(options, model, gait, state):
    # One lane of the batched gradient kernel: the program reward_and_grad compiles and runs.
    lead = lambda t: jax.tree_util.tree_map(lambda x: x[None], t)  # noqa: E731
    value, grad_model, grad_gait, grad_state = batched_gradient_kernel(
        model, lead(gait), options, BatchedAdjoint(), lead(state))
    first = lambda t: jax.tree_util.tree_map(lambda x: x[0], t)  # noqa: E731
    return value[0], (first(grad_model), first(grad_gait), first(grad_state))


def _differentiable_reward_bwd(options, grads, cotangent):
    # The reward is a scalar: its VJP scales the gradients (None for a None state stays None).
    return jax.tree_util.tree_map(lambda g: cotangent * g, grads)


_differentiable_reward.defvjp(_differentiable_reward_fwd, _differentiable_reward_bwd)


def reward(model: Model, gait: Gait, options: SimOptions = SimOptions(), state: State | None = None):
    """The paper's reward of one swim: forward speed over the last ``options.window`` seconds, m/s.

    Args:
      model: the robot and fluid (:class:`~mubot_jax.physics.model.Model`, SI units).
      gait: one :class:`~mubot_jax.physics.gait.Gait`: amplitude (NoA,) V, phase (NoA,) cycles
        (Ψ_1 ignored), frequency () Hz.
      options: :class:`SimOptions` (static: dt s, duration s, window s, method); a different value
        recompiles.
      state: initial :class:`State` (default :func:`rest_state`).

    Returns:
      A scalar, m/s (signed: negative is swimming backwards; NaN if the rollout diverged).  Model,
      gait and state leaves are computed in the default float dtype.  With a power objective
      (``options.objective``, :class:`Objective`) it is that objective's J = U − cost, m/s.

    Differentiable w.r.t. ``model`` (every non-static field), ``gait`` and ``state`` with
    ``jax.grad`` / ``jax.value_and_grad``: the gradient runs the batched discrete adjoint (the
    kernel of :func:`~mubot_jax.physics.gradients.reward_and_grad`, module docstring), not reverse
    mode through the time loop.  Composes with ``jax.jit`` and ``jax.vmap``; forward mode
    (``jax.jvp``) is not defined.  Inside your own plain ``jax.jit`` (or ``mubot_jax.jit``) the
    kernels run as the package's own compiled executables, through a host callback
    (:mod:`mubot_jax.xla`): the same compile and speed as a top-level call.
    """
    check_swimmer(model, gait, options)
    check_state(model, state)
    return _differentiable_reward(options, as_float(model), as_float(gait), as_float(state))


def check_batch(model: Model, gaits: Gait) -> int:
    """The batched API's edge check: amplitude and phase (B, NoA), frequency (B,), and every model
    leaf a scalar or of length B.  Returns B; ``ValueError`` naming what does not fit."""
    if not isinstance(model, Model):
        raise ValueError(f"model must be a mubot_jax Model (make_model, stack_models), got {type(model).__name__}")
    if not isinstance(gaits, Gait):
        raise ValueError(f"gaits must be one mubot_jax Gait with a leading batch axis, got {type(gaits).__name__} "
                         "(a list of gaits: stack_gaits(gaits); or make_gait of (B, NoA) arrays)")
    try:
        chex.assert_rank(gaits.frequency, 1)
        batch = int(np.shape(gaits.frequency)[0])
        chex.assert_shape([gaits.amplitude, gaits.phase], (batch, model.noa))
    except AssertionError as exc:
        raise ValueError("gaits must be a batch with amplitude and phase of shape (B, NoA="
                         f"{model.noa}) and frequency of shape (B,): {exc}") from None
    for field in dataclasses.fields(model):
        value = getattr(model, field.name)
        if not field.metadata.get("static") and np.ndim(value) and np.shape(value)[0] != batch:
            raise ValueError(f"model.{field.name} has shape {np.shape(value)}; a batched model leaf needs "
                             f"length B={batch} (the gaits' batch)")
    return batch


@jit(static_argnames=("options",), nested="callback")
def batched_reward_kernel(model: Model, gait: Gait, options: SimOptions):
    """The jitted, unsharded forward kernel of :func:`batch_rewards` (no checks): rewards (B,), m/s."""
    return jax.vmap(lambda m, g: _reward(m, g, options), in_axes=(batch_axes(model), 0))(model, gait)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _differentiable_batch_rewards(options, shared, model, gaits):
    return batched_reward_kernel(model, gaits, options)


def _differentiable_batch_rewards_fwd(options, shared, model, gaits):
    # The kernel of batch_reward_and_grad (lanes = B): one compiled program for both APIs.
    value, grad_model, grad_gait, _ = batched_gradient_kernel(model, gaits, options, BatchedAdjoint(), None)
    return value, (grad_model, grad_gait)


def _differentiable_batch_rewards_bwd(options, shared, grads, cotangent):
    grad_model, grad_gait = grads

    def per_lane(g):  # cotangent (B,) · gradient (B, ...) lane by lane
        return cotangent.reshape(cotangent.shape + (1,) * (g.ndim - 1)) * g

    # A model leaf shared by the batch (a scalar, in_axes None) gets the sum over the lanes.
    leaves, tree = jax.tree_util.tree_flatten(grad_model)
    model_bar = tree.unflatten([jnp.tensordot(cotangent, g, axes=1) if s else per_lane(g)
                                for g, s in zip(leaves, shared)])
    return model_bar, jax.tree_util.tree_map(per_lane, grad_gait)


_differentiable_batch_rewards.defvjp(_differentiable_batch_rewards_fwd, _differentiable_batch_rewards_bwd)


def batch_rewards(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *, shard: bool = True):
    """Rewards (m/s) of a batch of gaits (leading axis B) in one jitted, vmapped call.

    Args:
      model: a :class:`~mubot_jax.physics.model.Model` (SI units) shared by the batch, or with
        length-B leaves (one model per rollout, e.g. a grid over C_a, C_p or different cases of one
        NoA, from :func:`~mubot_jax.physics.model.stack_models`).
      gaits: a :class:`~mubot_jax.physics.gait.Gait` with leading axis B: amplitude (B, NoA) V,
        phase (B, NoA) cycles, frequency (B,) Hz (:func:`~mubot_jax.physics.gait.make_gait` of
        (B, NoA) arrays).
      options: :class:`SimOptions` (static: dt s, duration s, window s, method).
      shard: split the batch over the local devices when there are several.

    Returns:
      Shape (B,), m/s; NaN marks a rollout that diverged.  ``options.objective``'s J when it is a
      power objective (:class:`Objective`; :func:`batch_speed_and_power` gives U and P̄_el apart).

    With ``shard`` and more than one local device (GPUs, or host CPU devices made with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``, which the CLI sets), the batch is
    split over all of them with ``jax.sharding`` — padded to a multiple of the device count
    with copies of the last rollout, and the padding dropped again.

    Differentiable w.r.t. ``model`` and ``gaits`` (``jax.grad`` of e.g. ``batch_rewards(...).sum()``)
    through the batched adjoint, the kernel of
    :func:`~mubot_jax.physics.gradients.batch_reward_and_grad`; composes with ``jax.jit`` and
    ``jax.vmap`` (see :func:`reward`).
    """
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    batch = check_batch(model, gaits)
    check_drive(gaits, options)
    model, gaits = split_over_devices(as_float(model), as_float(gaits), shard)
    if shard and distributed.spans_processes():  # every process's devices ran a part: all of it, on each
        return jnp.asarray(distributed.gather(_batch_call(options, model, gaits))[:batch])
    return _batch_call(options, model, gaits)[:batch]


def split_over_devices(model: Model, gaits: Gait, shard: bool = True) -> tuple[Model, Gait]:
    """A checked batch laid out over every local device (``jax.sharding``), as the batched APIs run
    it: with ``shard`` and more than one local device, padded to a multiple of the device count with
    copies of the last rollout (the caller drops the padding again: results ``[:B]``); otherwise
    unchanged.  Model leaves shared by the batch (scalars) stay as they are."""
    batch = int(np.shape(gaits.frequency)[0])
    # inside mubot_jax.distributed.across_processes(): the devices of every process, from host
    # values (each process passes the same batch, so each lays out the same global array)
    across = shard and distributed.spans_processes()
    devices = jax.devices() if across else jax.local_devices()
    if not across and (not shard or len(devices) == 1 or batch < len(devices)):
        return model, gaits
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    pad = -batch % len(devices)
    axes = batch_axes(model)
    xp = np if across else jnp

    def padded(x):
        x = xp.asarray(x)
        return xp.concatenate([x, xp.repeat(x[-1:], pad, axis=0)]) if pad else x

    mesh = Mesh(np.array(devices), ("batch",))
    sharding, replicated = NamedSharding(mesh, PartitionSpec("batch")), NamedSharding(mesh, PartitionSpec())
    gaits = jax.device_put(jax.tree_util.tree_map(padded, gaits), sharding)
    # the shared leaves replicated over the same devices: left as they came, they were on one device
    # when built on the host and replicated when a jitted map of sharded inputs built them, and
    # each placement compiled the kernel again (a co-design's second step recompiled its gradient)
    model = jax.tree_util.tree_map(
        lambda x, a: jax.device_put(xp.asarray(x), replicated) if a is None else jax.device_put(padded(x), sharding),
        model, axes
    )
    return model, gaits


def _batch_call(options, model, gaits):
    shared = tuple(np.ndim(x) == 0 for x in jax.tree_util.tree_leaves(model))
    return _differentiable_batch_rewards(options, shared, model, gaits)


def batch_speed_and_power(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *, shard: bool = True):
    """Speeds U (B,) m/s and window-mean electrical powers P̄_el (B,) W of a batch of gaits.

    Two :func:`batch_rewards` calls whatever ``options.objective`` is: the speed objective (the
    paper's kernel) and the power-weighted one with w = 1 (m/s)/W, J₁ = U − P̄_el (Eq. E8), so
    P̄_el = U − J₁.  Two compiled kernels serve every power weight: J = U − w·P̄_el for any w is
    then a host-side combination (what :func:`mubot_jax.study.pareto.pareto_front` needs, where a
    static weight per search would compile once per weight).  Arguments as :func:`batch_rewards`.
    """
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    speed = batch_rewards(model, gaits, dataclasses.replace(options, objective=Objective()), shard=shard)
    unit = dataclasses.replace(options, objective=Objective("power-weighted", weight=1.0))
    return speed, speed - batch_rewards(model, gaits, unit, shard=shard)
