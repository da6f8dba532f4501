"""What one swim is, shared by the forward rollout and the reverse-mode adjoint: its settings
(:class:`SimOptions`), its state (:class:`State`), the ODE it integrates (:func:`vector_field`) and
the ingredients of the paper's reward (:func:`centre_of_mass`, :func:`forward_speed`).

Its own module because both :mod:`mubot_jax.physics.rollout` (forward integration, the public
``reward``) and :mod:`mubot_jax.physics.adjoint` (reverse mode) build on it, and the public
``reward`` routes its gradient through the adjoint: with these definitions in the rollout, the two
would import each other.  :mod:`mubot_jax.physics.rollout` re-exports every public name here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import defaults
from ..checks import MAX_STEPS, check_swim_times  # noqa: F401 (MAX_STEPS: the int32 loop counter's limit, re-exported)
from . import dynamics
from .gait import Gait, voltage_coefficients
from .integrate import get_step
from .model import LinkConstants, Model



@dataclasses.dataclass(frozen=True)
class Objective:
    """What the reward kernels return and the optimisers maximise (static, hashable; docs/model.md
    §8, Eq. E8–E9).  A change recompiles; the default is the paper's reward and compiles exactly the
    kernel it always did (no power is accumulated).

    Attributes:
      kind: ``"speed"`` (default): J = U, the forward speed of §6 (m/s).
        ``"power-weighted"``: J = U − weight·P̄_el (Eq. E8).
        ``"power-budget"``: J = U − weight·max(0, P̄_el − budget) (Eq. E9).
        P̄_el is the mean electrical power Σ_j E_j i_j (Eq. 1, Eq. E1) over the reward window, W.
      weight: w, (m/s)/W, finite and ≥ 0 (0 for ``"speed"``).
      budget: P_budget, W, finite and ≥ 0 (``"power-budget"`` only; 0 otherwise).

    J is in m/s whatever the kind, so the optimisers' curves and best values keep their unit.
    """

    kind: str = defaults.DEFAULT_OBJECTIVE
    weight: float = 0.0
    budget: float = 0.0

    def __post_init__(self):
        if self.kind not in defaults.OBJECTIVES:
            raise ValueError(f"objective kind must be one of {', '.join(defaults.OBJECTIVES)}, got {self.kind!r}")
        for name, unit in (("weight", "(m/s)/W"), ("budget", "W")):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"objective {name} must be a finite number >= 0 {unit}, got {v!r}")
        # one value per objective, so equal objectives hash equal (and share a compile)
        if self.kind == "speed" and (self.weight or self.budget):
            raise ValueError("the speed objective takes no weight or budget (use kind='power-weighted' or "
                             f"'power-budget'), got weight={self.weight!r}, budget={self.budget!r}")
        if self.kind == "power-weighted" and self.budget:
            raise ValueError(f"the power-weighted objective takes no budget, got budget={self.budget!r}")

    @property
    def needs_power(self) -> bool:
        """Whether the rollout must accumulate P̄_el (not for the paper's speed)."""
        return self.kind != "speed"

    def value(self, speed, mean_power):
        """J (m/s) from the speed U (m/s) and the window-mean electrical power P̄_el (W); traceable."""
        if self.kind == "speed":
            return speed
        if self.kind == "power-weighted":
            return speed - self.weight * mean_power  # Eq. E8
        return speed - self.weight * jnp.maximum(mean_power - self.budget, 0.0)  # Eq. E9


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Static integration settings (hashable; a change recompiles).

    Attributes:
      dt: fixed time step, s (chosen by docs/convergence.md).
      duration: swim length T, s (paper: 6 s).
      window: reward window at the end of the swim, s (paper: last 2 s).
      method: ``"rk4"`` (default), ``"rk2"`` or ``"euler"``.
      save_every: steps between stored samples in :func:`simulate`.
      objective: what the reward kernels return (:class:`Objective`; default the paper's speed).
        Only ``reward``, ``batch_rewards`` and their gradients read it; ``simulate`` ignores it.
    """

    dt: float = defaults.DT
    duration: float = defaults.DURATION
    window: float = defaults.WINDOW
    method: str = "rk4"
    save_every: int = defaults.SAVE_EVERY
    objective: Objective = Objective()

    def __post_init__(self):
        check_swim_times(self.dt, self.duration, self.window)
        if not (isinstance(self.save_every, int) and self.save_every >= 1):
            raise ValueError(f"save_every must be an integer >= 1, got {self.save_every!r}")
        get_step(self.method)  # validates the name
        if not isinstance(self.objective, Objective):
            raise ValueError(f"objective must be an Objective, got {type(self.objective).__name__}")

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


def unstack(x, n):
    """The last axis of ``x`` as a tuple of ``n`` arrays (the integrators' tuples of scalars)."""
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


def electrical_power(model: Model, gait: Gait, t, phid):
    """Electrical power drawn by the actuators, P_el = Σ_j E_j i_j with i_j = (E_j − k_EMF φ̇_j)/R
    (Eq. 1, Eq. E1) and E_j(t) of Eq. 14, W.

    ``t``: time(s), s; ``phid``: a sequence of at least NoA joint rates φ̇_1… (rad/s), each of t's
    shape (actuated joints first; the fin joint, if given, is ignored).  Traceable; the shape of t.
    """
    a, b = voltage_coefficients(gait)  # E_j = a_j sin 2πft + b_j cos 2πft (Eq. 14 expanded)
    w = 2.0 * jnp.pi * jnp.asarray(gait.frequency)
    st, ct = jnp.sin(w * t), jnp.cos(w * t)
    total = 0.0
    for j in range(model.noa):
        e = a[j] * st + b[j] * ct
        total = total + e * (e - model.back_emf_constant * phid[j])
    return total / model.resistance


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
    return (unstack(q, n), unstack(jnp.asarray(state.qd, dtype=q.dtype), n))




def batch_axes(tree):
    """``vmap`` in_axes of a model or gait pytree: 0 for leaves with a batch axis, None for scalars
    (shared by the whole batch, as :func:`~mubot_jax.physics.model.stack_models` leaves them)."""
    return jax.tree_util.tree_map(lambda x: 0 if np.ndim(x) > 0 else None, tree)
