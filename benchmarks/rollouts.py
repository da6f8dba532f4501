"""Six-second rollouts per second (float32) for NoA 2, 4, 6 at several batch sizes.

    python benchmarks/rollouts.py                       # NoA 2,4,6 × batch 1,50,1800,5400, all host cores
    python benchmarks/rollouts.py --noa 4 --batch 1800 --devices 1

Prints the machine and versions, compile time apart from run time, and the median of --repeats
timed runs (each one batch_rewards call on fresh random gaits inside the EPHE bounds).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--noa", default="2,4,6")
    p.add_argument("--batch", default="1,50,1800,5400")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--devices", type=int, default=os.cpu_count(), help="host CPU devices to shard over")
    p.add_argument("--dt", type=float, default=None, help="time step (default: SimOptions' default)")
    p.add_argument("--kernels", action="store_true",
                   help="also count the kernels per RK4 step of the compiled reward (xla.loop_kernels; one extra "
                        "compile per NoA at batch 4: the count does not depend on the batch)")
    p.add_argument("--stacked", action="store_true",
                   help="sweep-shaped batches: one model per rollout, cycling through the 12 Table I cases of the NoA")
    args = p.parse_args()
    if args.devices > 1:
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.devices}"
        ).strip()

    import jax
    import numpy as np

    sys.path.insert(0, os.path.dirname(__file__))
    from _machine import banner, random_gaits

    import mubot_jax as mj

    print(banner())
    opts = mj.SimOptions() if args.dt is None else mj.SimOptions(dt=args.dt)
    what = "one model per rollout (12 Table I cases)" if args.stacked else "one shared model (H, HM-4)"
    print(f"rollout: {opts.duration} s swim, RK4 dt={opts.dt * 1e3:g} ms ({opts.n_steps} steps), float32, {what}")
    print(f"{'NoA':>4} {'batch':>6} {'compile s':>10} {'median s':>9} {'rollouts/s':>11} {'steps/s':>12}")
    rng = np.random.default_rng(0)
    for noa in [int(x) for x in args.noa.split(",")]:
        cases = [mj.make_model(noa, k, hm) for k in "HML" for hm in mj.HYDRO_PRESETS]
        if args.kernels:
            from mubot_jax.physics.rollout import batched_reward_kernel
            from mubot_jax.xla import loop_kernels

            hlo = batched_reward_kernel.lower(cases[3], random_gaits(np.random.default_rng(1), 4, noa), opts).compile().as_text()
            print(f"NoA {noa}: kernels per RK4 step (the reward's two time loops) {loop_kernels(hlo)}", flush=True)
        for batch in [int(x) for x in args.batch.split(",")]:
            model = mj.stack_models([cases[i % 12] for i in range(batch)]) if args.stacked else cases[3]

            def gaits():
                return random_gaits(rng, batch, noa)

            t0 = time.perf_counter()
            jax.block_until_ready(mj.batch_rewards(model, gaits(), opts))
            first = time.perf_counter() - t0
            times = []
            for _ in range(args.repeats):
                g = gaits()
                t0 = time.perf_counter()
                jax.block_until_ready(mj.batch_rewards(model, g, opts))
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            print(
                f"{noa:>4} {batch:>6} {first - med:>10.1f} {med:>9.3f} {batch / med:>11.1f} {batch * opts.n_steps / med:>12.3g}",
                flush=True,
            )


if __name__ == "__main__":
    main()
