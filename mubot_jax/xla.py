"""Compilation: the one ``jit`` used at the API edge, with the XLA options this model needs, and
:func:`materialize`, the hint that keeps XLA:CPU from recomputing the step.

The foundation of the package: every layer (physics, optimise, study) may import it; it imports
nothing from them.

Why (measured with ``benchmarks/rollouts.py`` and the compiled HLO, docs/performance.md):

* XLA's fusion pass may *duplicate* a producer into every consumer fusion.  The step of this model
  is one long elementwise graph (scalar code per link, vmapped over the batch) with 2(NoA+4) state
  outputs, and XLA:CPU fused nearly the whole RK4 step into *each* output's kernel: the compiled
  NoA 4 step held 1302 cosines where the model evaluates 56, and 30x the multiplies.
* ``jax.lax.optimization_barrier`` marks values to compute once and store; but XLA:CPU's
  ``cse_barrier_expander`` pass deletes barriers before fusion.  We disable that one pass
  (``xla_disable_hlo_passes``), so barriers placed at the natural materialisation points of the
  articulated-body algorithm (:mod:`mubot_jax.physics.dynamics`) and of each Runge–Kutta stage bound the
  fusions: 4–7x more rollouts per second and a third of the compile time at NoA 2–4.
* The newer XLA:CPU fusion emitters are switched off as well (``xla_cpu_use_fusion_emitters``):
  with them a NoA 4 step ran 2000x slower.

The options go per compilation (``compiler_options``), never through ``XLA_FLAGS``, so importing
this library does not change how the rest of a user's JAX program compiles.  They are applied only
when the default backend is the CPU; elsewhere the jitted function is plain ``jax.jit``.

JAX accepts ``compiler_options`` only on a top-level ``jax.jit``: once a package function is called
inside a user's ``jax.jit`` (or is staged by ``jax.grad``), the options of the outermost jit are the
ones that count.  So a :func:`jit` function called while being staged runs as a plain nested
``jax.jit``, and a user who jits code that calls this package passes the options to their own jit::

    f = jax.jit(jax.grad(loss), compiler_options=mubot_jax.xla.compiler_options())
    f = mubot_jax.jit(jax.grad(loss))          # the same
"""

from __future__ import annotations

import functools

import jax

CPU_COMPILER_OPTIONS = {
    "xla_cpu_use_fusion_emitters": False,
    "xla_disable_hlo_passes": "cse_barrier_expander",
}


def compiler_options(backend: str | None = None) -> dict:
    """The XLA options this package compiles with on ``backend`` (default: the default backend):
    :data:`CPU_COMPILER_OPTIONS` on the CPU, ``{}`` elsewhere.  A new dict each call.

    Pass them to your own top-level ``jax.jit`` around code that calls the package on the CPU
    (nested jits cannot carry options; module docstring): without them a NoA 4 rollout compiles
    into a program several times slower (docs/performance.md).
    """
    return dict(CPU_COMPILER_OPTIONS) if (backend or jax.default_backend()) == "cpu" else {}


def materialize(tree):
    """Identity that asks XLA to compute ``tree`` (a pytree of arrays) once and store it.

    Place it where many later values read the same intermediate (a link's articulated inertia,
    a Runge–Kutta stage derivative); see the module docstring for why this matters on the CPU.
    Differentiable and vmappable (``jax.lax.optimization_barrier``).
    """
    return jax.lax.optimization_barrier(tree)


class _BackendJit:
    """``jax.jit`` compiled with :data:`CPU_COMPILER_OPTIONS` on the CPU, plain elsewhere.

    ``traces`` counts how often the function was traced (each trace is followed by a compile), so
    tests can check that a hot function compiles once per shape, as ``chex.assert_max_traces``
    does for functions that are jitted by the caller.

    Called while being staged (inside a user's ``jax.jit``, or under ``jax.grad`` of a function
    without a custom gradient), where JAX refuses ``compiler_options``, it runs as a plain nested
    ``jax.jit``: the options of the caller's top-level jit apply (module docstring).
    """

    def __init__(self, fun, kwargs):
        self._kwargs, self._jitted, self._nested, self.traces = kwargs, {}, None, 0

        @functools.wraps(fun)
        def counted(*args, **kw):
            self.traces += 1
            return fun(*args, **kw)

        self._fun = counted
        functools.update_wrapper(self, fun)

    def _get(self):
        backend = jax.default_backend()
        if backend not in self._jitted:
            kwargs = dict(self._kwargs)
            options = compiler_options(backend)
            options.update(kwargs.pop("compiler_options", None) or {})
            self._jitted[backend] = jax.jit(self._fun, compiler_options=options or None, **kwargs)
        return self._jitted[backend]

    def _get_nested(self):
        if self._nested is None:
            kwargs = dict(self._kwargs)
            kwargs.pop("compiler_options", None)
            self._nested = jax.jit(self._fun, **kwargs)
        return self._nested

    def __call__(self, *args, **kwargs):
        # Whether a call will be staged into an outer program is JAX's internal trace state, with
        # no public query (a tracer among the arguments is not it: under a top-level vmap the
        # options still apply, and inside a user's jit the arguments may all be constants).  So
        # ask JAX: it refuses the options at once, before anything is staged, if this is nested.
        try:
            return self._get()(*args, **kwargs)
        except ValueError as exc:
            if "compiler_options" not in str(exc):
                raise
        return self._get_nested()(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._get().lower(*args, **kwargs)


def jit(fun=None, **kwargs):
    """``jax.jit`` with the options above (usable as a decorator, with or without arguments);
    ``mubot_jax.jit`` for users.  Nested inside another jit it is a plain ``jax.jit`` (module
    docstring).  The result has ``traces``, ``lower`` and ``__wrapped__``."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    return _BackendJit(fun, kwargs)
