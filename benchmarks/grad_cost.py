"""Cost of a reward gradient vs the forward reward: time ratio (goal <= 5) and memory.

    python benchmarks/grad_cost.py                       # NoA 4, HM-3, H, 6 s swim
    python benchmarks/grad_cost.py --batch 12            # the optimiser's batch (3 seeds x 4 restarts)
    python benchmarks/grad_cost.py --batch 12 --devices 1   # everything on one host device
    python benchmarks/grad_cost.py --noa 2 --duration 1 --variants forward,adjoint,chunks,none

For each variant it compiles (ahead of time, timed), reads ``Compiled.memory_analysis()`` (temp
buffer = XLA's peak scratch for that call, which is where reverse-mode residuals live), then times
``--repeats`` calls (median, after one warm call).  Variants:

* ``forward``     — ``rollout.batched_reward_kernel``, the jitted kernel of ``mj.batch_rewards`` (the
  library's fori_loop rollout), the baseline of every ratio;
* ``adjoint``     — ``gradients.batched_gradient_kernel``, the kernel of
  ``gradients.batch_reward_and_grad``, with ``reverse=BatchedAdjoint(block)`` (the default mode):
  stored states, batched step Jacobians per block of ``--chunk`` steps (default
  ``adjoint.ADJOINT_BLOCK``), adjoint recursion;
* ``chunks``      — √N chunks, each chunk and each step checkpointed
  (``reverse=CheckpointedReverse(chunk, remat_step=True)``);
* ``chunks-noremat`` — √N chunks checkpointed, steps inside a chunk not (``remat_step=False``);
* ``none``        — plain scan, no checkpointing, stores every step's intermediates
  (``reverse=PlainReverse()``);
* ``gait-forward`` — ``gradients.forward_gait_gradient_kernel``, the kernel of
  ``gradients.batch_reward_and_gait_grad`` (the gait refinement's): the gait's gradient only, by
  forward mode (2·NoA tangents through one scan, no stored states).

The refinement's batch (a sweep group's 12 cases × 3 repeats)::

    python benchmarks/grad_cost.py --batch 36 --variants forward,adjoint,gait-forward --noa 2

The batch is laid out over ``--devices`` host CPU devices (default: one per core, as the CLI makes
them) the way ``batch_rewards`` and ``batch_reward_and_grad`` lay it out
(``rollout.split_over_devices``); with more than one, ``forward, 1 device`` and ``adjoint, 1 device``
are timed as well.

``--layouts stage-loop,unrolled`` also builds every gradient variant with the RK4 step unrolled
into four copies of the vector field (the gradient programs' layout before the stage loop;
``mubot_jax.physics.integrate``), named ``<variant> [unrolled]``: the two layouts' compile and run
times in one run.  The forward variants always run the unrolled step (the EPHE rollouts' layout).

Ratios are gradient time ÷ the faster forward time at the same batch (``--batch``).  Timing: every variant is
compiled first, then the variants are timed in interleaved rounds and each keeps its fastest
call (``--repeats`` rounds), so load from other processes on a shared machine biases all of them
alike.  Also prints the process's peak RSS (``resource.getrusage``), which includes compilation.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

from _machine import add_swim_args, swim_case


def _rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _mem(compiled):
    try:
        m = compiled.memory_analysis()
        return {"temp": m.temp_size_in_bytes, "arg": m.argument_size_in_bytes, "out": m.output_size_in_bytes}
    except Exception:  # noqa: BLE001 - backends without memory analysis
        return None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_swim_args(p)
    p.add_argument("--batch", type=int, default=1, help="gaits per call (vmapped)")
    p.add_argument("--variants", default="forward,adjoint,chunks",
                   help="comma list of forward, adjoint, chunks, chunks-noremat, none, gait-forward")
    p.add_argument("--chunk", type=int, default=None,
                   help="steps per adjoint block / checkpointed chunk (default: each mode's own)")
    p.add_argument("--devices", type=int, default=os.cpu_count(),
                   help="host CPU devices the batch is split over, as the public batched APIs split it "
                        "(the CLI makes one per core); with more than one, the forward and the adjoint "
                        "are also timed on one device")
    p.add_argument("--layouts", default="stage-loop",
                   help="comma list of the gradient programs' RK4 layouts: stage-loop (the library's), unrolled")
    args = p.parse_args(argv)
    layouts = [v.strip() for v in args.layouts.split(",") if v.strip()]
    if not layouts or set(layouts) - {"stage-loop", "unrolled"}:
        p.error(f"--layouts must be a comma list of stage-loop, unrolled; got {args.layouts!r}")
    if args.devices > 1:  # before JAX initialises its backend
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.devices}").strip()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mubot_jax.physics import adjoint, gradients, integrate, rollout
    from mubot_jax.physics.adjoint import BatchedAdjoint, CheckpointedReverse, PlainReverse

    opts, model, base = swim_case(args)
    gaits = gradients.as_float(jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * args.batch), base))
    # the layout the public API gives the kernels (padded to a multiple of the devices; the padding
    # lanes are timed too, as they run)
    split_model, split_gaits = rollout.split_over_devices(model, gaits)
    n_dev = len(split_gaits.frequency.sharding.device_set) if hasattr(split_gaits.frequency, "sharding") else 1
    m, c = adjoint.chunking(opts.n_steps, args.chunk)
    block = args.chunk or adjoint.ADJOINT_BLOCK
    print(f"case: NoA {args.noa}, {args.hm}, {args.stiffness}; {opts.duration:g} s swim = {opts.n_steps} RK4 steps "
          f"(dt {opts.dt:g}); batch {args.batch} over {n_dev} device(s); adjoint blocks of {block} steps; "
          f"chunks {m} x {c} steps; dtype {jnp.result_type(float)}")

    def forward_fn(split=True):
        f = rollout.batched_reward_kernel
        return f, (split_model, split_gaits) if split else (model, gaits), {"options": opts}

    def grad_fn(reverse, split=True):
        f = gradients.batched_gradient_kernel
        return f, (split_model, split_gaits) if split else (model, gaits), {"options": opts, "reverse": reverse}

    table = {
        "forward": forward_fn,
        "adjoint": lambda: grad_fn(BatchedAdjoint(block=block)),
        "chunks": lambda: grad_fn(CheckpointedReverse(chunk=args.chunk, remat_step=True)),
        "chunks-noremat": lambda: grad_fn(CheckpointedReverse(chunk=args.chunk, remat_step=False)),
        "none": lambda: grad_fn(PlainReverse()),
        "gait-forward": lambda: (gradients.forward_gait_gradient_kernel, (split_model, split_gaits), {"options": opts}),
        "forward, 1 device": lambda: forward_fn(split=False),
        "adjoint, 1 device": lambda: grad_fn(BatchedAdjoint(block=block), split=False),
    }
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    if "forward" not in names:
        names.insert(0, "forward")
    if n_dev > 1:
        names[1:1] = ["forward, 1 device"] + (["adjoint, 1 device"] if "adjoint" in names else [])
    if "unrolled" in layouts:  # each gradient variant again, traced with the unrolled step
        names = [n for n in names if "stage-loop" in layouts or n.startswith("forward")] + \
                [f"{n} [unrolled]" for n in names if not n.startswith("forward")]
    library_get_step = adjoint.get_step
    compiled, info = {}, {}
    for name in names:
        base_name, unrolled = name.removesuffix(" [unrolled]"), name.endswith(" [unrolled]")
        f, a, kw = table[base_name]()
        if len(layouts) > 1:
            jax.clear_caches()  # a layout's trace is not reused for the other
        adjoint.get_step = (lambda method, stage_loop=False: integrate.get_step(method)) if unrolled else library_get_step
        t0 = time.perf_counter()
        c = f.lower(*a, **kw).compile()
        adjoint.get_step = library_get_step
        info[name] = (time.perf_counter() - t0, _mem(c), _rss_mib())
        compiled[name] = (c, a)
        jax.block_until_ready(c(*a))
        print(f"{name:28s} compiled in {info[name][0]:7.1f} s; peak RSS so far {info[name][2]:.0f} MiB", flush=True)
    best = {name: float("inf") for name in names}
    for _ in range(args.repeats):
        for name in names:
            c, a = compiled[name]
            t0 = time.perf_counter()
            jax.block_until_ready(c(*a))
            best[name] = min(best[name], time.perf_counter() - t0)
    # the baseline: the faster forward layout (split or not, the forward is the same program per lane)
    t_forward = min(t for name, t in best.items() if name.startswith("forward"))
    print(f"ratios against the faster forward: {1e3 * t_forward:.2f} ms")
    rows = []
    for name in names:
        t_compile, mem, rss = info[name]
        t = best[name]
        ratio = t / t_forward
        temp = f"{mem['temp'] / 2**20:.2f}" if mem else "n/a"
        rows.append((name, t_compile, t, ratio, temp, rss))
        print(f"{name:28s} compile {t_compile:7.1f} s  run {1e3 * t:9.2f} ms  ratio {ratio:6.2f}  "
              f"temp {temp} MiB  peak RSS after its compile {rss:.0f} MiB", flush=True)
    print()
    print("| variant | compile (s) | run (ms) | grad/forward | XLA temp (MiB) | peak RSS after compile (MiB) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, tc, t, r, temp, rss in rows:
        print(f"| {name} | {tc:.1f} | {1e3 * t:.2f} | {r:.2f} | {temp} | {rss:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
