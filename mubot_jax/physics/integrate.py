"""Fixed-step explicit integrators for tuple-of-scalars states (used inside ``lax.scan``).

The state is a pytree (tuples of scalars); stages are combined leaf by leaf so the step stays a
flat elementwise graph that XLA fuses.  The method and dt were chosen by the convergence study in
``docs/convergence.md`` (``benchmarks/convergence.py``).

RK4 comes in two layouts of the same arithmetic (:func:`get_step`).  In the *unrolled* layout each
stage is its own copy of the vector field; the forward kernels run it (the EPHE rollouts, whose
float32 bits the published study is made of).  In the *stage-loop* layout the stages are the
iterations of a ``lax.scan`` over one copy; the gradient programs run it, because their step is
traced, differentiated and compiled once instead of once per stage, which cuts their compile
time by about a third at no cost per call (docs/performance.md, Finding 6).  The two layouts
evaluate the same operations on the same values.  They agree bit for bit when each lane has its
own time, and to rounding when the batch shares one: XLA folds a shared time into the unrolled
program differently (tests/test_physics.py).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

# the drive-resolution rule is shared with the JAX-free study settings (mubot_jax.checks)
from ..checks import MIN_STEPS_PER_CYCLE, check_resolution  # noqa: F401 (re-exported)
from ..xla import materialize

METHODS = ("rk4", "rk2", "euler")


def _axpy(a, x, y):
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def _stage(f, t, y):
    """f(t, y), each leaf stored once (see mubot_jax.xla.materialize) rather than re-derived inside
    every kernel of the next stage, except the leaves f passes through from y (the velocities of a
    second-order system, dq/dt = q̇).  Those are y's own leaves, one multiply-add of the previous
    stage away: storing them cost a kernel each per stage (~1 µs on XLA:CPU) and saved nothing."""
    k = f(t, y)
    given = {id(x) for x in jax.tree_util.tree_leaves(y)}
    leaves, tree = jax.tree_util.tree_flatten(k)
    new = [i for i, x in enumerate(leaves) if id(x) not in given]
    for i, x in zip(new, materialize([leaves[i] for i in new])):
        leaves[i] = x
    return tree.unflatten(leaves)


def rk4_step(f: Callable, t, y, dt):
    """Classical 4th-order Runge–Kutta: y(t+dt) from dy/dt = f(t, y)."""
    k1 = _stage(f, t, y)
    k2 = _stage(f, t + 0.5 * dt, _axpy(0.5 * dt, k1, y))
    k3 = _stage(f, t + 0.5 * dt, _axpy(0.5 * dt, k2, y))
    k4 = _stage(f, t + dt, _axpy(dt, k3, y))
    return jax.tree_util.tree_map(
        lambda yi, a, b, c, d: yi + (dt / 6.0) * (a + 2.0 * (b + c) + d), y, k1, k2, k3, k4
    )


def rk4_stage_loop_step(f: Callable, t, y, dt):
    """:func:`rk4_step` with its four stages as the iterations of one ``lax.scan``: the vector
    field traced once (module docstring).  Stage i evaluates f at t + c_i·dt on y + c_i·dt·k_{i−1},
    c = (0, ½, ½, 1), from k_0 = 0 (so stage 1 is f(t, y) exactly).

    The stages' k are not stacked (a (4, lanes) buffer per leaf): the loop carries the previous k,
    stage 2's k and a running sum S that selects build in the unrolled step's order, S = k1, then
    k1 + 2·(k2 + k3), then S + k4, so the result is the unrolled step's, term for term.  Stacking
    them made the forward-mode gradient 35 % slower per call; the carried sum is as fast as the
    unrolled step (docs/performance.md, Finding 6)."""
    tm = jax.tree_util.tree_map
    dtype = jax.tree_util.tree_leaves(y)[0].dtype
    h = jnp.asarray([0.0, 0.5 * dt, 0.5 * dt, dt], dtype)
    # the stage times as the unrolled step computes them (t + 0.5·dt, not t + h[i])
    ts = jnp.stack([t + 0.0 * dt, t + 0.5 * dt, t + 0.5 * dt, t + dt]).astype(jnp.result_type(t, dtype))

    def stage(carry, x):
        k_prev, s, k2 = carry
        i, h_i, t_i = x
        k = _stage(f, t_i, _axpy(h_i, k_prev, y))
        s = tm(lambda s, b, k: jnp.where(i == 0, k, jnp.where(i == 2, s + 2.0 * (b + k), jnp.where(i == 3, s + k, s))),
               s, k2, k)
        k2 = tm(lambda b, k: jnp.where(i == 1, k, b), k2, k)
        return (k, s, k2), None

    zero = tm(jnp.zeros_like, y)
    (_, s, _), _ = jax.lax.scan(stage, (zero, zero, zero), (jnp.arange(4), h, ts))
    return tm(lambda yi, s: yi + (dt / 6.0) * s, y, s)


def rk2_step(f: Callable, t, y, dt):
    """Explicit midpoint (2nd order); for the convergence study."""
    k1 = materialize(f(t, y))
    return _axpy(dt, f(t + 0.5 * dt, _axpy(0.5 * dt, k1, y)), y)


def euler_step(f: Callable, t, y, dt):
    """Forward Euler (1st order); for the convergence study."""
    return _axpy(dt, f(t, y), y)


def get_step(method: str, stage_loop: bool = False) -> Callable:
    """The step ``step(f, t, y, dt)`` of ``method``; ``stage_loop`` selects the layout that traces
    the vector field once (module docstring; the second-order and Euler steps, for the convergence
    study only, have one layout)."""
    try:
        step = {"rk4": rk4_step, "rk2": rk2_step, "euler": euler_step}[method]
    except KeyError:
        raise ValueError(f"integrator must be one of {', '.join(METHODS)}, got {method!r}") from None
    return rk4_stage_loop_step if (stage_loop and step is rk4_step) else step
