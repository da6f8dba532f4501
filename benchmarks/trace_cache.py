"""A warm process with and without the trace cache: wall time of one CLI command in fresh processes.

    python benchmarks/trace_cache.py                            # a tiny sweep (NoA 1 and 2, 0.4-s swims)
    python benchmarks/trace_cache.py --repeats 5
    python benchmarks/trace_cache.py --command "simulate --noa 4"
    python benchmarks/trace_cache.py --command "sweep --no-progress" --repeats 1   # the default sweep

Each mode first runs the command once into a fresh compile cache (cold: traced, compiled, kept),
then ``--repeats`` times warm, the modes alternating so that a change of the machine's load hits
both: ``off`` — the compile cache only (``MUBOT_JAX_TRACE_CACHE=off``: every kernel traced, then
loaded from the compile cache), ``on`` — both caches (the kernels' programs deserialised, then
loaded).  A sweep writes into a new folder each run.  Prints the machine, the command and the
medians; the results of the runs are compared (a sweep's ``results.csv`` byte for byte).
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import banner

TINY_SWEEP = ("sweep --noa 1,2 --stiffness H --hm 4 --repeats 1 --updates 4 --rollouts 4 --elite 2 "
              "--duration 0.4 --window 0.2 --no-progress --no-refine")


def _run(command: list[str], cache: Path, trace_cache: bool, out: Path | None) -> tuple[float, Path | None]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env["MUBOT_JAX_CACHE_DIR"] = str(cache)
    env["MUBOT_JAX_TRACE_CACHE"] = "on" if trace_cache else "off"
    args = [sys.executable, "-m", "mubot_jax.cli", *command] + (["--out", str(out)] if out is not None else [])
    t0 = time.perf_counter()
    done = subprocess.run(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{shlex.join(args)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall, out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--command", default=TINY_SWEEP, help=f"the mubot-jax command line (default: {TINY_SWEEP!r})")
    p.add_argument("--repeats", type=int, default=3, help="warm runs per mode (default 3)")
    args = p.parse_args()
    command = shlex.split(args.command)
    sweep = command[0] in ("sweep", "explore")
    print(banner())
    print(f"command: mubot-jax {shlex.join(command)}" + (" --out <new folder>" if sweep else ""))
    with tempfile.TemporaryDirectory(prefix="mubot-trace-cache-") as work:
        work = Path(work)
        walls, outs = {"off": [], "on": []}, []
        for mode in ("off", "on"):  # cold, into each mode's own compile cache
            wall, out = _run(command, work / f"cache-{mode}", mode == "on", work / f"cold-{mode}" if sweep else None)
            print(f"cold, trace cache {mode}: {wall:.1f} s", flush=True)
            outs.append(out)
        for i in range(args.repeats):
            for mode in ("off", "on"):
                wall, out = _run(command, work / f"cache-{mode}", mode == "on", work / f"{mode}{i}" if sweep else None)
                walls[mode].append(wall)
                outs.append(out)
                print(f"warm, trace cache {mode}: {wall:.1f} s", flush=True)
        off, on = statistics.median(walls["off"]), statistics.median(walls["on"])
        print(f"median of {args.repeats} warm runs: trace cache off {off:.1f} s, on {on:.1f} s "
              f"({off - on:.1f} s less, {off / on:.2f}x)")
        if sweep:
            first = (outs[0] / "results.csv").read_bytes()
            same = all((o / "results.csv").read_bytes() == first for o in outs)
            print(f"results.csv of all {len(outs)} runs byte-identical: {same}")
            if not same:
                raise SystemExit(1)


if __name__ == "__main__":
    main()
