"""The one ``jit`` used at the API edge, with the XLA options this model needs.

XLA:CPU's newer "fusion emitters" duplicate producers into every consumer fusion; on the
articulated-body chain that grows the step's HLO ~25x (1302 cosines instead of ~56 at NoA 4) and
made a NoA 4 rollout step 2000x slower (100 ms vs 50 µs at batch 8, measured with
``benchmarks/rollouts.py``'s kernel).  The legacy emitters do not.  We pass the option per
compilation (``compiler_options``) instead of through ``XLA_FLAGS`` so that importing this
library never changes how the rest of a user's JAX program compiles.
"""

from __future__ import annotations

import functools

import jax

COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def jit(fun=None, **kwargs):
    """``jax.jit`` with :data:`COMPILER_OPTIONS` (usable as a decorator, with or without args)."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    options = dict(COMPILER_OPTIONS)
    options.update(kwargs.pop("compiler_options", None) or {})
    return jax.jit(fun, compiler_options=options, **kwargs)
