"""A user's plain ``jax.jit`` around the public functions vs ``mubot_jax.jit``: compile and run time.

    python benchmarks/plain_jit.py                                  # NoA 4, HM-3, H, 2 s swim
    python benchmarks/plain_jit.py --noa 6 --duration 6 --window 2 --repeats 3

Variants (float32; one swimmer; each in a fresh Python process with the persistent compilation
cache off, so that every variant pays its own compile):

* ``jax.jit(reward)`` / ``mj.jit(reward)`` — ``jit(lambda m, g: mj.reward(m, g, opts))``;
* ``jax.jit(value_and_grad)`` / ``mj.jit(value_and_grad)`` — ``jit(jax.value_and_grad(lambda g:
  mj.reward(model, g, opts)))``, the gradient w.r.t. the gait.

"first call" is trace + compile + one run (what a user waits for); "run" the median of
``--repeats`` further calls.  The ratio column is plain ``jax.jit`` ÷ ``mj.jit`` of the same
function, which the package's kernels keep near 1 by running as their own compiled executables
under a user's trace (mubot_jax.xla, ``nested="callback"``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))

from _machine import add_swim_args, banner

VARIANTS = ("jax.jit(reward)", "mj.jit(reward)", "jax.jit(value_and_grad)", "mj.jit(value_and_grad)")


def _one(variant: str, args) -> dict:
    import statistics
    import time

    import jax

    import mubot_jax as mj
    from mubot_jax.physics import gradients

    opts = mj.SimOptions(dt=args.dt, duration=args.duration, window=args.window)
    model = gradients.as_float(mj.make_model(noa=args.noa, stiffness=args.stiffness, hm=args.hm))
    gait = gradients.as_float(mj.travelling_wave_gait(args.noa, amplitude=3.0, frequency=2.0))
    jit = jax.jit if variant.startswith("jax.jit") else mj.jit
    if variant.endswith("(reward)"):
        f = jit(lambda m, g: mj.reward(m, g, opts))
        call = lambda: f(model, gait)  # noqa: E731
    else:
        f = jit(jax.value_and_grad(lambda g: mj.reward(model, g, opts)))
        call = lambda: f(gait)  # noqa: E731
    t0 = time.perf_counter()
    jax.block_until_ready(call())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        runs.append(time.perf_counter() - t0)
    return {"first_s": first, "run_s": statistics.median(runs)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_swim_args(p, repeats=5)
    p.set_defaults(duration=2.0, window=1.0)
    p.add_argument("--variant", choices=VARIANTS, help=argparse.SUPPRESS)  # the child process's
    args = p.parse_args(argv)
    if args.variant:
        print(json.dumps(_one(args.variant, args)))
        return 0
    print(banner())
    print(f"case: NoA {args.noa}, {args.hm}, {args.stiffness}; {args.duration:g} s swim (dt {args.dt:g}), window "
          f"{args.window:g} s; float32; {args.repeats} timed calls; each variant a fresh process, compile cache off")
    env = {**os.environ, "MUBOT_JAX_CACHE_DIR": "off", "JAX_ENABLE_COMPILATION_CACHE": "false"}
    flags = [f"--noa={args.noa}", f"--hm={args.hm}", f"--stiffness={args.stiffness}", f"--duration={args.duration}",
             f"--window={args.window}", f"--dt={args.dt}", f"--repeats={args.repeats}"]
    res = {}
    for v in VARIANTS:
        out = subprocess.run([sys.executable, __file__, *flags, f"--variant={v}"], env=env, capture_output=True,
                             text=True, check=True)
        res[v] = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"{'variant':26s} {'first call s':>13s} {'run ms':>9s} {'first ÷ mj.jit':>15s} {'run ÷ mj.jit':>13s}")
    for v in VARIANTS:
        ref = res["mj.jit" + v[v.index("("):]]
        print(f"{v:26s} {res[v]['first_s']:13.1f} {res[v]['run_s'] * 1e3:9.1f} "
              f"{res[v]['first_s'] / ref['first_s']:15.2f} {res[v]['run_s'] / ref['run_s']:13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
