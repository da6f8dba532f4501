"""Compile and run time of a user's ``jax.jit(jax.grad(reward))`` vs ``gradients.reward_and_grad``.

    python benchmarks/transform_compile.py                  # NoA 4, HM-3, H, 6 s swim
    python benchmarks/transform_compile.py --duration 1 --window 0.5 --repeats 5

Variants (all float32 unless ``--x64``; one swimmer; gradient w.r.t. every model and gait leaf):

* ``reward_and_grad`` — the project's gradient API: ``gradients.batched_gradient_kernel`` at B = 1,
  the kernel ``reward_and_grad`` calls (compiled ahead of time with its own XLA options);
* ``user jit(grad)``  — ``jax.jit(jax.grad(lambda m, g: mj.reward(m, g, opts), argnums=(0, 1)),
  compiler_options=mubot_jax.xla.compiler_options())``: what a researcher writes.  ``mj.reward``'s
  gradient is a ``custom_vjp`` that runs the same batched adjoint, so this should compile and run
  about as fast;
* ``user grad``       — eager ``jax.grad`` of the same (no user jit): the custom_vjp's forward pass
  calls the package kernel at top level, so after the first call it reuses ``reward_and_grad``'s
  compilation (its "compile" column is the first call, which also runs it).

Compile times are ``lower(...).compile()`` (or the first call), run times the median of
``--repeats`` calls after a warm call, timed in interleaved rounds so a shared machine's load
biases all variants alike.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

import jax

import mubot_jax as mj
from mubot_jax import xla
from mubot_jax.physics import gradients
from mubot_jax.physics.adjoint import BatchedAdjoint
from _machine import add_swim_args, swim_case


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_swim_args(p)
    args = p.parse_args(argv)
    opts, model, gait = swim_case(args)
    print(f"case: NoA {args.noa}, {args.hm}, {args.stiffness}; {opts.duration:g} s swim = {opts.n_steps} RK4 steps "
          f"(dt {opts.dt:g}); window {opts.window:g} s; one swimmer; dtype {jax.numpy.result_type(float)}")

    lead = jax.tree_util.tree_map(lambda x: x[None], gait)
    kernel = gradients.batched_gradient_kernel
    user = jax.jit(jax.grad(lambda m, g: mj.reward(m, g, opts), argnums=(0, 1)),
                   compiler_options=xla.compiler_options())
    eager = jax.grad(lambda m, g: mj.reward(m, g, opts), argnums=(0, 1))

    compiled, compile_s = {}, {}
    t0 = time.perf_counter()
    c = kernel.lower(model, lead, opts, BatchedAdjoint(), None).compile()
    compile_s["reward_and_grad"] = time.perf_counter() - t0
    compiled["reward_and_grad"] = lambda: c(model, lead, None)
    t0 = time.perf_counter()
    cu = user.lower(model, gait).compile()
    compile_s["user jit(grad)"] = time.perf_counter() - t0
    compiled["user jit(grad)"] = lambda: cu(model, gait)
    t0 = time.perf_counter()
    jax.block_until_ready(eager(model, gait))
    compile_s["user grad"] = time.perf_counter() - t0
    compiled["user grad"] = lambda: eager(model, gait)
    for name, s in compile_s.items():
        print(f"{name:16s} compiled in {s:7.1f} s", flush=True)

    # the same numbers from every variant (float rounding aside)
    ref = compiled["reward_and_grad"]()[2].amplitude[0]
    for name in ("user jit(grad)", "user grad"):
        got = compiled[name]()[1].amplitude
        print(f"{name:16s} max |d amplitude - reward_and_grad's| = {float(abs(got - ref).max()):.3g}")

    times = {name: [] for name in compiled}
    for f in compiled.values():
        jax.block_until_ready(f())
    for _ in range(args.repeats):
        for name, f in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            times[name].append(time.perf_counter() - t0)
    print()
    print("| variant | compile (s) | run, median (ms) |")
    print("|---|---:|---:|")
    for name in compiled:
        print(f"| {name} | {compile_s[name]:.1f} | {1e3 * statistics.median(times[name]):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
