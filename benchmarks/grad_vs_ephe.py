"""Gradient ascent vs EPHE: best reward vs simulations spent and vs wall time.

    python benchmarks/grad_vs_ephe.py            # full protocol (defaults below)
    python benchmarks/grad_vs_ephe.py --cases 4/HM-3/H            # one case ...
    python benchmarks/grad_vs_ephe.py --cases 6/HM-4/H --merge    # ... then add another to the same files
    python benchmarks/grad_vs_ephe.py --budget 500 --cases 4/HM-3/H   # reduced

Protocol (defaults): cases NoA 4/HM-3/H and NoA 6/HM-4/H; 6 s swims, reward on the last 2 s;
3 seeds.  EPHE with the paper's settings (M = 50 rollouts per update, best K = 25) for
``budget / 50`` updates (default budget 2000 simulations = the sweep's 40 updates).  Gradient ascent
(Adam, lr 0.05, 4 restarts vmapped, EPHE's mapping and initial distribution) with the same budget:
one gradient of one restart counts as ``ratio`` simulations, where ``ratio`` = (batched gradient
time) ÷ (batched forward time) measured here at the same batch before the runs (``--ratio`` to
force one), so a step of R restarts costs ``R · ratio`` simulations.  The ratio is timed like
``benchmarks/grad_cost.py``: interleaved calls, fastest of ``--ratio-repeats`` each.

The 3 seeds of each method run together (EPHE: 3 searches in one batch of 150 rollouts per update;
gradient: 3 × 4 restarts in one batch of 12), so the wall times are for the 3 seeds together.
Writes ``<out>.png`` (best reward vs simulations, and vs wall time), ``<out>.md`` (table + the
commands used) and ``<out>.json`` (curves).  ``--merge`` keeps the cases already in ``<out>.json``
(a case run again with the same budget replaces its old entry), so the cases can be run one at a
time, and a case can be added at a second budget.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

import jax
import jax.numpy as jnp
import numpy as np

import mubot_jax as mj
from mubot_jax.optimise import ephe
from mubot_jax.optimise.gait_space import initial_z, z_gaits
from mubot_jax.optimise.gradient_ascent import batch_value_and_grad_z, optimize_gait
from mubot_jax.optimise.policy_search import optimize_gait_ephe
from mubot_jax.physics import rollout
from mubot_jax.physics.adjoint import REVERSE_MODES, BatchedAdjoint, reverse_mode
from _machine import banner


def _case(text):
    noa, hm, st = text.split("/")
    return int(noa), hm.upper(), st.upper()


def measure_ratio(model, opts, config, batch, repeats=5, reverse=BatchedAdjoint()):
    """(batched gradient time) / (batched forward time), same batch of ``batch`` gaits.

    Each is called once (compilation, timed), then ``repeats`` interleaved rounds; each keeps its
    fastest call, so load from other processes biases both alike."""
    z = initial_z(jax.random.PRNGKey(123), config, batch)
    gaits = z_gaits(z, config)
    fns = {
        "forward": lambda: rollout.batch_rewards(model, gaits, opts),
        "grad": lambda: batch_value_and_grad_z(model, z, opts, config, reverse=reverse),
    }
    first, best = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        first[name] = time.perf_counter() - t0
        best[name] = float("inf")
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[name] = min(best[name], time.perf_counter() - t0)
    out = {name: (first[name], best[name]) for name in fns}
    return out["grad"][1] / out["forward"][1], out


def run_case(noa, hm, st, args, log, command):
    opts = mj.SimOptions(dt=args.dt, duration=args.duration, window=args.window)
    model = mj.make_model(noa=noa, stiffness=st, hm=hm)
    cfg = ephe.EPHEConfig(noa=noa, rollouts=args.rollouts, elite=args.elite)
    seeds = args.seeds
    key = jax.random.PRNGKey(args.seed)
    updates = max(1, args.budget // (args.rollouts))
    reverse = reverse_mode(args.checkpoint)
    res = {"case": f"NoA {noa}/{hm}/{st}", "budget": args.budget, "command": command,
           "checkpoint": args.checkpoint, "restarts": args.restarts, "rollouts": args.rollouts}

    # --- EPHE: seeds as independent searches in one batch.  Compile its batched rollout first so
    # that, like the gradient's (compiled while measuring the ratio), compilation is reported
    # separately and the wall-time curves start at the first update / step.
    t0 = time.perf_counter()
    warm = z_gaits(jnp.zeros((seeds * args.rollouts, cfg.dim)), cfg)
    jax.block_until_ready(rollout.batch_rewards(model, warm, opts))
    res["ephe_compile"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    er = optimize_gait_ephe(model, opts, key, restarts=seeds, updates=updates, config=cfg)
    e_wall = time.perf_counter() - t0
    per_seed = np.maximum.accumulate(np.where(np.isfinite(er.curves), er.curves, -np.inf), axis=0)  # (U, S)
    res["ephe"] = {
        "sims": [(u + 1) * args.rollouts for u in range(updates)],
        "best": per_seed.T.tolist(), "wall": er.wall.tolist(), "wall_total": e_wall,
    }
    log(f"{res['case']}: EPHE {updates} updates x {args.rollouts}: best per seed "
        f"{', '.join(f'{100 * b:.3f}' for b in per_seed[-1])} cm/s, {e_wall:.1f} s (all seeds)")

    # --- gradient: ratio, then seeds x restarts in one batch
    batch = seeds * args.restarts
    if args.ratio is None:
        t0 = time.perf_counter()
        ratio, timing = measure_ratio(model, opts, cfg, batch, args.ratio_repeats, reverse)
        log(f"{res['case']}: measured ratio {ratio:.2f} at batch {batch} (forward {timing['forward'][1]:.3f} s, "
            f"grad {timing['grad'][1]:.3f} s; first calls incl. compile {timing['forward'][0]:.1f} s / "
            f"{timing['grad'][0]:.1f} s)")
        res["ratio_timing"] = timing
    else:
        ratio = args.ratio
    # compilation of the gradient kernel (already done by measure_ratio: then this is one call)
    t0 = time.perf_counter()
    z_warm = initial_z(jax.random.PRNGKey(7), cfg, batch)
    jax.block_until_ready(batch_value_and_grad_z(model, z_warm, opts, cfg, reverse=reverse))
    res["grad_compile"] = (res["ratio_timing"]["grad"][0] if args.ratio is None else time.perf_counter() - t0)
    res["ratio"] = ratio
    cost = args.restarts * ratio  # simulations per step, per seed
    steps = max(0, int(args.budget // cost) - 1)  # steps+1 evaluations
    z0 = np.concatenate([np.asarray(initial_z(jax.random.fold_in(key, s), cfg, args.restarts))
                         for s in range(seeds)])
    t0 = time.perf_counter()
    gr = optimize_gait(model, opts, restarts=batch, steps=steps, optimizer=args.optimizer,
                       learning_rate=args.lr, config=cfg, z0=z0, reverse=reverse)
    g_wall = time.perf_counter() - t0
    c = np.where(np.isfinite(gr.curves), gr.curves, -np.inf).reshape(steps + 1, seeds, args.restarts).max(axis=2)
    per_seed_g = np.maximum.accumulate(c, axis=0)
    res["grad"] = {
        "sims": [(s + 1) * cost for s in range(steps + 1)],
        "best": per_seed_g.T.tolist(), "wall": gr.wall.tolist(), "wall_total": g_wall,
        "steps": steps, "n_nan": gr.n_nan,
    }
    log(f"{res['case']}: grad {steps} steps x {args.restarts} restarts ({cost:.1f} sims/step): best per seed "
        f"{', '.join(f'{100 * b:.3f}' for b in per_seed_g[-1])} cm/s, {g_wall:.1f} s (all seeds, compile excl.)")
    return res


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 2, figsize=(10, 3.6 * len(results)), squeeze=False)
    for row, res in zip(axes, results):
        for method, colour in (("ephe", "tab:blue"), ("grad", "tab:red")):
            d = res[method]
            best = 100 * np.asarray(d["best"])  # (S, T) cm/s
            for s, b in enumerate(best):
                lab = f"{'EPHE' if method == 'ephe' else 'gradient'}" if s == 0 else None
                row[0].plot(d["sims"], b, color=colour, alpha=0.8, label=lab)
                row[1].plot(d["wall"], b, color=colour, alpha=0.8, label=lab)
        row[0].set_xlabel("simulations spent (per seed; a gradient = measured ratio)")
        row[1].set_xlabel("wall time excl. compilation, s (3 seeds batched together)")
        for ax in row:
            ax.set_ylabel("best reward, cm/s")
            ax.set_title(f"{res['case']}, budget {res['budget']} simulations per seed")
            ax.grid(alpha=0.3)
            ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def write_md(results, path, png, machine):
    lines = [
        "# Gradient ascent vs EPHE",
        "",
        "Generated by `benchmarks/grad_vs_ephe.py`; see `docs/gradients.md` for the reading.",
        "",
        "Commands (one per case; `--merge` adds a case to the same files):",
        "",
    ]
    lines += [f"* {res['case']}, budget {res['budget']}: `{res.get('command', '?')}`" for res in results]
    lines += [
        "",
        "```",
        machine,
        "```",
        "",
        f"![best reward vs simulations and wall time]({os.path.basename(png)})",
        "",
        "| case | method | budget (sims/seed) | evaluations | best reward per seed (cm/s) | mean (cm/s) "
        "| wall, 3 seeds, excl. compile (s) | compile (s) |",
        "|---|---|---:|---|---|---:|---:|---:|",
    ]
    for res in results:
        for method in ("ephe", "grad"):
            d = res[method]
            final = [100 * b[-1] for b in d["best"]]
            if method == "ephe":
                ev = f"{len(d['sims'])} updates × {res.get('rollouts', 50)} rollouts"
            else:
                ev = (f"{d['steps'] + 1} gradients × {res.get('restarts', 4)} restarts "
                      f"(ratio {res['ratio']:.2f}; {d['n_nan']} non-finite)")
            lines.append(f"| {res['case']} | {method} | {res['budget']} | {ev} | "
                         f"{', '.join(f'{x:.3f}' for x in final)} | {np.mean(final):.3f} | {d['wall_total']:.1f} "
                         f"| {res.get(method + '_compile', float('nan')):.1f} |")
    lines.append("")
    with open(path, "w") as f:
        f.write("\n".join(lines))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default="4/HM-3/H,6/HM-4/H", help="comma list of NoA/HM/stiffness")
    p.add_argument("--budget", type=int, default=2000, help="simulations per seed (default 2000 = 40 x 50)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rollouts", type=int, default=50)
    p.add_argument("--elite", type=int, default=25)
    p.add_argument("--restarts", type=int, default=4)
    p.add_argument("--optimizer", default="adam")
    p.add_argument("--lr", type=float, default=0.05)
    p.add_argument("--ratio", type=float, default=None, help="forward-equivalent cost of a gradient (default: measure)")
    p.add_argument("--ratio-repeats", type=int, default=5, help="interleaved timing rounds for the ratio")
    p.add_argument("--checkpoint", default="adjoint", choices=tuple(REVERSE_MODES),
                   help="how the gradient's reverse mode runs: adjoint (BatchedAdjoint, default), "
                        "chunks (CheckpointedReverse) or none (PlainReverse), each with its default settings")
    p.add_argument("--merge", action="store_true",
                   help="keep the other entries already in <out>.json (same case and budget: replaced)")
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--window", type=float, default=2.0)
    p.add_argument("--dt", type=float, default=4e-3)
    p.add_argument("--out", default="docs/grad_vs_ephe", help="output stem (.png, .md, .json)")
    args = p.parse_args(argv)
    machine = banner()
    print(machine, flush=True)
    command = ("python benchmarks/grad_vs_ephe.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))).strip()
    results = []
    if args.merge and os.path.exists(args.out + ".json"):
        with open(args.out + ".json") as f:
            results = json.load(f)["results"]
    for text in args.cases.split(","):
        noa, hm, st = _case(text.strip())
        res = run_case(noa, hm, st, args, lambda s: print(s, flush=True), command)
        key = (res["case"], res["budget"])
        results = [r for r in results if (r["case"], r["budget"]) != key] + [res]
        with open(args.out + ".json", "w") as f:
            json.dump({"args": vars(args), "machine": machine, "results": results}, f)
    png = args.out + ".png"
    plot(results, png)
    write_md(results, args.out + ".md", png, machine)
    print(f"wrote {png}, {args.out}.md, {args.out}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
