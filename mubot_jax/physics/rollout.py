"""Rollouts: integrate one swimmer with ``lax.scan``, vmapped outside; the paper's reward.

Public, jitted at this edge:
  * :func:`simulate` — one swim → :class:`Trajectory` (decimated states + centre of mass).
  * :func:`reward` — the paper's reward for one swimmer (no trajectory stored).
  * :func:`batch_rewards` — rewards of a batch of gaits (and optionally of models), one call.

"Forward speed" (docs/model.md §6): the displacement of the centre of mass over the reward
window [T − window, T], projected on the head's circular-mean swimming direction over that window,
divided by the window length.  It is signed: swimming backwards gives a negative reward.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ..xla import jit
from . import dynamics
from .gait import Gait
from .integrate import get_step
from .model import LinkConstants, Model


#: the most steps one swim may take: the integration loops count in int32
MAX_STEPS = 2**31 - 1


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Static integration settings (hashable; a change recompiles).

    Attributes:
      dt: fixed time step, s (chosen by docs/convergence.md).
      duration: swim length T, s (paper: 6 s).
      window: reward window at the end of the swim, s (paper: last 2 s).
      method: ``"rk4"`` (default), ``"rk2"`` or ``"euler"``.
      save_every: steps between stored samples in :func:`simulate`.
    """

    dt: float = 4.0e-3
    duration: float = 6.0
    window: float = 2.0
    method: str = "rk4"
    save_every: int = 10

    def __post_init__(self):
        for name in ("dt", "duration", "window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if abs(self.duration / self.dt - round(self.duration / self.dt)) > 1e-6:
            raise ValueError(f"duration {self.duration} s is not a whole number of dt={self.dt} s steps")
        if abs(self.window / self.dt - round(self.window / self.dt)) > 1e-6:
            raise ValueError(f"window {self.window} s is not a whole number of dt={self.dt} s steps")
        if self.window > self.duration:
            raise ValueError(f"window ({self.window} s) must not exceed duration ({self.duration} s)")
        if not (isinstance(self.save_every, int) and self.save_every >= 1):
            raise ValueError(f"save_every must be an integer >= 1, got {self.save_every!r}")
        if self.duration / self.dt > MAX_STEPS:
            raise ValueError(f"duration/dt = {self.duration:g}/{self.dt:g} = {self.duration / self.dt:.3g} steps; a swim "
                             f"takes at most {MAX_STEPS} (the loop counter is a 32-bit integer)")
        get_step(self.method)  # validates the name

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def n_window(self) -> int:
        return int(round(self.window / self.dt))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Reduced-coordinate state of one swimmer (leading axes are batch/time axes).

    q:  (..., NoA+4) = (x [m], y [m], ψ [rad], φ_1 … φ_{NoA+1} [rad]).
    qd: (..., NoA+4) = (ẋ, ẏ [m/s], ψ̇, φ̇_1 … [rad/s]).
    """

    q: Any
    qd: Any


def rest_state(model: Model, heading: float = 0.0, position=(0.0, 0.0), joint_angles=None) -> State:
    """A swimmer at rest, head at ``position``, swimming direction ``heading`` (rad)."""
    n = model.n_joints
    phi = np.zeros(n) if joint_angles is None else np.asarray(joint_angles, dtype=float)
    if phi.shape != (n,):
        raise ValueError(f"joint_angles must have NoA+1={n} entries, got shape {phi.shape}")
    q = np.concatenate([[position[0], position[1], heading], phi])
    return State(q=q, qd=np.zeros_like(q))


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


def _unstack(x, n):
    return tuple(x[..., i] for i in range(n))


def link_frames(links: LinkConstants, q):
    """World anterior points p_i and tail-ward axes e_i of every link (tuples of scalars).

    Returns (px, py, ex, ey), each a tuple of NoA+2 scalars, plus the tip of the fin (x, y).
    """
    x, y, psi = q[:3]
    theta = psi + jnp.pi  # absolute angle of e_0
    px, py, ex, ey = [], [], [], []
    for i in range(len(links.length)):
        if i > 0:
            theta = theta + q[2 + i]
        c, s = jnp.cos(theta), jnp.sin(theta)
        px.append(x), py.append(y), ex.append(c), ey.append(s)
        x, y = x + links.length[i] * c, y + links.length[i] * s
    return (tuple(px), tuple(py), tuple(ex), tuple(ey)), (x, y)


def centre_of_mass(links: LinkConstants, q):
    """Centre of mass of the rigid links (no added mass), world, m."""
    (px, py, ex, ey), _ = link_frames(links, q)
    mx = my = 0.0
    for i in range(len(px)):
        mx = mx + links.mass[i] * (px[i] + links.com[i] * ex[i])
        my = my + links.mass[i] * (py[i] + links.com[i] * ey[i])
    total = sum(links.mass)
    return mx / total, my / total


def forward_speed(com0, com1, heading_cos_sum, heading_sin_sum, window):
    """The paper's reward from its ingredients (module docstring): the COM displacement
    ``com1 − com0`` (m) over the window, projected on the circular-mean heading whose unnormalised
    cosine and sine sums are given, divided by ``window`` (s).  Returns m/s."""
    hc, hs = heading_cos_sum, heading_sin_sum
    norm = jnp.sqrt(hc * hc + hs * hs) + 1e-30
    return ((com1[0] - com0[0]) * hc + (com1[1] - com0[1]) * hs) / (norm * window)


def vector_field(params):
    """The first-order ODE y' = f(t, y) of one swimmer, y = (q, q̇) as tuples of scalars."""

    def f(t, y):
        q, qd = y
        return qd, dynamics.accelerations(params, t, q, qd)

    return f


def initial_state(model: Model, state: State | None):
    """``state`` (default: :func:`rest_state`) as the integrators' (q, q̇) tuples of scalars."""
    if state is None:
        state = rest_state(model)
    n = model.n_joints + 3
    q = jnp.asarray(state.q)
    return (_unstack(q, n), _unstack(jnp.asarray(state.qd, dtype=q.dtype), n))


def _advance(f, step, y, t0, dt, n_steps):
    def body(i, y):
        return step(f, t0 + i * dt, y, dt)

    return jax.lax.fori_loop(0, n_steps, body, y)


def check_swimmer(model, gait, options) -> None:
    """The single-swimmer API's edge check (shapes are static: free inside ``jit`` and ``vmap``,
    where they are the per-swimmer shapes): ``ValueError`` naming what does not fit."""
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


def _simulate(model: Model, gait: Gait, options: SimOptions, state: State | None = None) -> Trajectory:
    check_swimmer(model, gait, options)
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    step = get_step(options.method)
    y0 = initial_state(model, state)
    dt, k = options.dt, options.save_every
    n_save = options.n_steps // k

    def outer(carry, i):
        y = _advance(f, step, carry, i * k * dt, dt, k)
        return y, y

    _, ys = jax.lax.scan(outer, y0, jnp.arange(n_save))
    q = jnp.stack([jnp.concatenate([y0[0][j][None], ys[0][j]]) for j in range(len(y0[0]))], axis=-1)
    qd = jnp.stack([jnp.concatenate([y0[1][j][None], ys[1][j]]) for j in range(len(y0[1]))], axis=-1)
    com = jnp.stack(centre_of_mass(params.links, _unstack(q, q.shape[-1])), axis=-1)
    t = jnp.arange(n_save + 1) * (k * dt)
    return Trajectory(t=t.astype(q.dtype), q=q, qd=qd, com=com)


def _reward(model: Model, gait: Gait, options: SimOptions, state: State | None = None):
    check_swimmer(model, gait, options)
    params = dynamics.step_params(model, gait)
    f = vector_field(params)
    step = get_step(options.method)
    y0 = initial_state(model, state)
    dt = options.dt
    n1 = options.n_steps - options.n_window
    y = _advance(f, step, y0, 0.0, dt, n1) if n1 > 0 else y0
    com0 = centre_of_mass(params.links, y[0])

    def body(i, carry):
        y, hc, hs = carry
        y = step(f, (n1 + i) * dt, y, dt)
        return y, hc + jnp.cos(y[0][2]), hs + jnp.sin(y[0][2])

    zero = jnp.zeros_like(y0[0][0])
    y, hc, hs = jax.lax.fori_loop(0, options.n_window, body, (y, zero, zero))
    com1 = centre_of_mass(params.links, y[0])
    return forward_speed(com0, com1, hc, hs, options.window)


simulate = jit(_simulate, static_argnames=("options",))
simulate.__doc__ = """Simulate one swim.  ``(model, gait, options=SimOptions(), state=None) -> Trajectory``.

Starts from ``state`` (default: at rest, straight, head at the origin swimming along +x).
"""

reward = jit(_reward, static_argnames=("options",))
reward.__doc__ = """The paper's reward (forward speed, m/s) of one swim; see the module docstring."""


def batch_axes(tree):
    """``vmap`` in_axes of a model or gait pytree: 0 for leaves with a batch axis, None for scalars
    (shared by the whole batch, as :func:`~mubot_jax.physics.model.stack_models` leaves them)."""
    return jax.tree_util.tree_map(lambda x: 0 if np.ndim(x) > 0 else None, tree)


def check_batch(model: Model, gaits: Gait) -> int:
    """The batched API's edge check: amplitude and phase (B, NoA), frequency (B,), and every model
    leaf a scalar or of length B.  Returns B; ``ValueError`` naming what does not fit."""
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


@jit(static_argnames=("options",))
def batched_reward_kernel(model: Model, gait: Gait, options: SimOptions):
    """The jitted, unsharded kernel of :func:`batch_rewards` (no checks): rewards (B,), m/s."""
    return jax.vmap(lambda m, g: _reward(m, g, options), in_axes=(batch_axes(model), 0))(model, gait)


def batch_rewards(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *, shard: bool = True):
    """Rewards (m/s) of a batch of gaits (leading axis B) in one jitted, vmapped call.

    ``model`` leaves may be scalars (shared) or length-B arrays (one model per rollout, e.g. a
    grid over C_a, C_p or different cases of one NoA).  Returns shape (B,); NaN marks a rollout
    that diverged.

    With ``shard`` and more than one local device (GPUs, or host CPU devices made with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``, which the CLI sets), the batch is
    split over all of them with ``jax.sharding`` — padded to a multiple of the device count
    with copies of the last rollout, and the padding dropped again.
    """
    batch = check_batch(model, gaits)
    devices = jax.local_devices()
    if not shard or len(devices) == 1 or batch < len(devices):
        return batched_reward_kernel(model, gaits, options)
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    pad = -batch % len(devices)
    axes = batch_axes(model)

    def padded(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x

    sharding = NamedSharding(Mesh(np.array(devices), ("batch",)), PartitionSpec("batch"))
    gaits = jax.device_put(jax.tree_util.tree_map(padded, gaits), sharding)
    model = jax.tree_util.tree_map(
        lambda x, a: x if a is None else jax.device_put(padded(x), sharding), model, axes
    )
    return batched_reward_kernel(model, gaits, options)[:batch]
