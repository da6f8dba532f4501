"""Fixed-step explicit integrators for tuple-of-scalars states (used inside ``lax.scan``).

The state is a pytree (tuples of scalars); stages are combined leaf by leaf so the step stays a
flat elementwise graph that XLA fuses.  The method and dt were chosen by the convergence study in
``docs/convergence.md`` (``benchmarks/convergence.py``).
"""

from __future__ import annotations

from typing import Callable

import jax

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


def rk2_step(f: Callable, t, y, dt):
    """Explicit midpoint (2nd order); for the convergence study."""
    k1 = materialize(f(t, y))
    return _axpy(dt, f(t + 0.5 * dt, _axpy(0.5 * dt, k1, y)), y)


def euler_step(f: Callable, t, y, dt):
    """Forward Euler (1st order); for the convergence study."""
    return _axpy(dt, f(t, y), y)


def get_step(method: str) -> Callable:
    try:
        return {"rk4": rk4_step, "rk2": rk2_step, "euler": euler_step}[method]
    except KeyError:
        raise ValueError(f"integrator must be one of {', '.join(METHODS)}, got {method!r}") from None
