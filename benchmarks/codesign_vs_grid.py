"""Gradient co-design of (K̃b, Γ) with the gait vs the best point of an EPHE-optimised grid over the
same two fields, on one case (default NoA 4, HM-4, the paper's 6 s swims, reward on the last 2 s).

    # the grid, by the explore engine (K̂b N·mm/rad × Γ, geometric; 3 repeats × 40 updates × 50
    # rollouts a point, the paper's EPHE protocol)
    mubot-jax explore --grid noa=4 --grid hm=HM-4 --grid stiffness=0.015625:0.125:6:log \\
        --grid fin_ratio=1:8:4:log --out /tmp/grid
    # co-design over the same box, compared with that grid's results.csv; figure to a path
    python benchmarks/codesign_vs_grid.py --grid-csv /tmp/grid/results.csv --grid-wall 600 \\
        --steps 100 --figure docs/codesign.png
    # or let the script run the grid through the explore API first
    python benchmarks/codesign_vs_grid.py --run-grid /tmp/grid --figure /tmp/codesign.png

Co-design: :func:`mubot_jax.optimise.codesign.optimize_codesign` on ``joint_stiffness`` (K̃b, bounds =
the grid's K̂b range × AR⁴/10³, Eq. 13 at the case's AR) and ``fin_stiffness_ratio`` (Γ, the grid's
range), ``--restarts`` restarts batched, ``--steps`` Adam steps.  Its best (design, gait) is swum
again forward to check the reward.

Simulation counts, both honest:

* co-design: ``n_swims`` = restarts × (steps + 1) swims simulated (each forward, then its adjoint),
  and the forward-equivalent count ``ratio`` × n_swims, with ``ratio`` = (one co-design evaluation
  of the restart batch) ÷ (the same batch's forward swims), timed here before the run like
  ``benchmarks/grad_cost.py`` (interleaved, fastest of ``--ratio-repeats``);
* grid: points × repeats × (updates × rollouts + 1) swims: every EPHE rollout, plus the exact swim
  of each repeat's final mean gait, whose reward is the row's ``speed_cm_s`` (updates and rollouts
  from the ``settings.json`` explore writes beside ``results.csv``, else ``--updates``/``--rollouts``).

The requirement checked: co-design's best speed ≥ the grid's best speed, with ≤ 1/10 of the grid's
simulations (forward-equivalent).  The grid's best is reported two ways: its fastest single row
(point × repeat; what the requirement compares with) and its best point by the mean over repeats.
Prints machine, versions, sizes, both optima, counts and wall times; ``--json`` writes them.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))

import jax
import numpy as np

import mubot_jax as mj
from mubot_jax.optimise import codesign as cd, ephe
from _machine import banner

#: how the explore engine's results.csv may name its columns (first match wins); the script reads
#: only these, so an extra column never breaks it
COLUMNS = {
    "stiffness": ("stiffness_k_hat_Nmm_per_rad", "stiffness"),
    "fin_ratio": ("fin_stiffness_ratio", "fin_ratio"),
    "speed": ("speed_cm_s",),
    "sampled": ("best_sampled_cm_s",),
    "repeat": ("repeat",),
    "updates": ("updates",),
    "rollouts": ("rollouts",),
}


def _range(text):
    lo, hi = (float(v) for v in text.split(":"))
    return lo, hi


def _column(header, key):
    for name in COLUMNS[key]:
        if name in header:
            return name
    return None


def read_grid(path, updates, rollouts):
    """The grid's rows as dicts (stiffness K̂b N·mm/rad, fin_ratio, speed cm/s — the exact reward
    of the repeat's final EPHE mean gait, the paper's protocol —, best sampled rollout cm/s,
    repeat) and its simulation count: updates × rollouts per row, plus the one exact swim of its
    final gait.  ``updates``/``rollouts`` come from the ``settings.json`` that ``mubot-jax explore``
    writes next to ``results.csv`` when it is there (else from the arguments).  Rows with an empty
    or non-finite speed count their simulations but not as optima (a diverged search still ran)."""
    settings = os.path.join(os.path.dirname(os.path.abspath(path)), "settings.json")
    if os.path.isfile(settings):
        with open(settings) as f:
            st = json.load(f)
        st = st.get("settings", st)  # explore nests its settings under "settings" (beside a hash)
        updates, rollouts = int(st.get("updates", updates)), int(st.get("rollouts", rollouts))
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        cols = {k: _column(header, k) for k in COLUMNS}
        missing = [k for k in ("stiffness", "fin_ratio", "speed") if cols[k] is None]
        if missing:
            raise SystemExit(f"{path}: no column for {', '.join(missing)} (columns: {', '.join(header)})")
        rows, sims = [], 0
        for r in reader:
            u = int(float(r[cols["updates"]])) if cols["updates"] and r[cols["updates"]] else updates
            m = int(float(r[cols["rollouts"]])) if cols["rollouts"] and r[cols["rollouts"]] else rollouts
            sims += u * m + 1
            num = lambda key: (float(r[cols[key]]) if cols[key] and r[cols[key]] not in ("", None)  # noqa: E731
                               else math.nan)
            rows.append({"stiffness": float(r[cols["stiffness"]]), "fin_ratio": float(r[cols["fin_ratio"]]),
                         "speed": num("speed"), "sampled": num("sampled"),
                         "repeat": r[cols["repeat"]] if cols["repeat"] else ""})
    return rows, sims, updates, rollouts


def grid_optima(rows):
    """(fastest row, best point by mean over repeats with its mean and spread, {point: speeds})."""
    finite = [r for r in rows if math.isfinite(r["speed"])]
    if not finite:
        raise SystemExit("the grid holds no finite speed")
    best_row = max(finite, key=lambda r: r["speed"])
    points = {}
    for r in finite:
        points.setdefault((r["stiffness"], r["fin_ratio"]), []).append(r["speed"])
    best_point = max(points, key=lambda p: np.mean(points[p]))
    return best_row, best_point, points


def run_grid(args, out):
    """Run the explore engine through its Python API (mubot_jax.study.explore), timed."""
    from mubot_jax.study import explore

    lo_k, hi_k = args.stiffness_range
    lo_g, hi_g = args.fin_ratio_range
    nk, ng = args.grid_points
    settings = explore.ExploreSettings(
        grid={"noa": (args.noa,), "hm": (args.hm,), "stiffness": tuple(np.geomspace(lo_k, hi_k, nk)),
              "fin_ratio": tuple(np.geomspace(lo_g, hi_g, ng))},
        repeats=args.repeats, updates=args.updates, rollouts=args.rollouts)
    t0 = time.perf_counter()
    explore.run_explore(settings, out, progress=False)
    return os.path.join(out, "results.csv"), time.perf_counter() - t0


def figure(path, res, ratio, grid, model, box):
    """Best speed vs forward-equivalent simulations (co-design, with the grid's best and its total as
    references) and the restarts' paths in the (K̂b, Γ) plane over the grid's mean speeds; ``box`` is
    ((K̂b lo, hi) N·mm/rad, (Γ lo, hi)), drawn dashed."""
    from matplotlib.figure import Figure

    from mubot_jax.io import save_figure

    ar4 = float(model.aspect_ratio) ** 4
    fig = Figure(figsize=(10.5, 4.0))
    ax, bx = fig.subplots(1, 2)
    r = res.curves.shape[1]
    sims = ratio * r * np.arange(1, res.curves.shape[0] + 1)
    for i in range(r):
        ax.plot(sims, 100 * np.maximum.accumulate(np.where(np.isfinite(res.curves[:, i]), res.curves[:, i], -np.inf)),
                lw=0.8, alpha=0.6)
    ax.plot(sims, 100 * res.best_curve, "k", lw=2, label=f"co-design, best of {r} restarts")
    if grid is not None:
        ax.axhline(grid["best_row"]["speed"], color="C3", ls="--", label="grid: fastest point × repeat")
        ax.axvline(grid["sims"], color="C3", ls=":", label=f"grid: {grid['sims']:,} simulations")
        ax.axvline(grid["sims"] / 10, color="0.5", ls=":", label="a tenth of the grid")
    ax.set_xscale("log")
    ax.set_xlabel(f"simulations (forward-equivalent; one gradient = {ratio:.2f} swims)")
    ax.set_ylabel("best speed so far (cm/s)")
    ax.legend(fontsize=7, loc="lower right")
    if grid is not None:
        ks = sorted({p[0] for p in grid["points"]})
        gs = sorted({p[1] for p in grid["points"]})
        mean = np.full((len(gs), len(ks)), np.nan)
        for (k, g), v in grid["points"].items():
            mean[gs.index(g), ks.index(k)] = np.mean(v)
        im = bx.pcolormesh(_edges(ks), _edges(gs), mean, shading="flat", cmap="viridis")
        fig.colorbar(im, ax=bx, label="grid: mean EPHE speed over repeats (cm/s)")
    khat = res.design_curves[:, :, res.names.index("joint_stiffness")] * 1e3 / ar4
    gamma = res.design_curves[:, :, res.names.index("fin_stiffness_ratio")]
    ink = "w" if grid is not None else "k"  # paths on the heat map, or on white without a grid
    for i in range(r):
        bx.plot(khat[:, i], gamma[:, i], "-", color=ink, lw=0.8)
        bx.plot(khat[0, i], gamma[0, i], "o", color=ink, ms=3)
        bx.plot(khat[-1, i], gamma[-1, i], "r*", ms=7)
    (k0, k1), (g0, g1) = box
    bx.plot([k0, k1, k1, k0, k0], [g0, g0, g1, g1, g0], "--", color=ink, lw=0.8)
    if grid is not None:
        b = grid["best_row"]
        bx.plot(b["stiffness"], b["fin_ratio"], "s", mfc="none", mec="C3", ms=10, mew=1.5)
    from matplotlib.ticker import FixedLocator, NullLocator

    bx.set_xscale("log")
    bx.set_yscale("log")
    for axis, (lo, hi) in ((bx.xaxis, (k0, k1)), (bx.yaxis, (g0, g1))):
        ticks = np.geomspace(lo, hi, 4)
        axis.set_major_locator(FixedLocator(ticks))
        axis.set_minor_locator(NullLocator())
        axis.set_ticklabels([f"{t:.3g}" for t in ticks])
    bx.set_xlabel("K̂b (N·mm/rad; K̃b = K̂b·AR⁴/10³)")
    bx.set_ylabel("Γ (fin / body joint stiffness)")
    bx.set_title("co-design paths (o start, * end; square: the grid's fastest row)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)  # small enough to keep in docs/


def _edges(values):
    """Cell edges around sorted grid values, geometric (the grids here are log-spaced)."""
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] / 1.2, v[0] * 1.2])
    mid = np.sqrt(v[:-1] * v[1:])
    return np.concatenate([[v[0] ** 2 / mid[0]], mid, [v[-1] ** 2 / mid[-1]]])


def replay(path, model):
    """A co-design run written by ``--json`` before: (result-like, cost, wall, re-swim check)."""
    from types import SimpleNamespace

    with open(path) as f:
        c = json.load(f)
    cost, d = c["cost"], c["codesign"]
    res = SimpleNamespace(names=tuple(d["names"]), curves=np.asarray(d["curves_m_s"], dtype=float),
                          design_curves=np.asarray(d["design_curves"], dtype=float),
                          best_curve=np.asarray(d["best_curve_cm_s"]) / 100, best_reward=d["best_cm_s"] / 100,
                          best_design=d["best_design"], best_restart=d["best_restart"], best_step=d["best_step"],
                          n_swims=d["n_swims"], wall=np.asarray([math.nan]),
                          forward_equivalent=lambda ratio: ratio * d["n_swims"])
    return res, cost, d["wall_s"], d["reswim_cm_s"] / 100


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--noa", type=int, default=4)
    p.add_argument("--hm", default="HM-4")
    p.add_argument("--stiffness", default="H", help="the base model's K̂b (preset or N·mm/rad; co-design moves it)")
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--window", type=float, default=2.0)
    p.add_argument("--stiffness-range", type=_range, default=(0.015625, 0.125), metavar="LO:HI",
                   help="K̂b range, N·mm/rad (the grid's; default 0.015625:0.125 = H/4 … 2H)")
    p.add_argument("--fin-ratio-range", type=_range, default=(1.0, 8.0), metavar="LO:HI",
                   help="Γ range (the grid's; default 1:8)")
    p.add_argument("--restarts", type=int, default=8)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--lr", type=float, default=0.05)
    p.add_argument("--design-lr", type=float, default=None, help="learning rate of ξ (default --lr)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ratio-repeats", type=int, default=3)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--grid-csv", default=None, help="results.csv of 'mubot-jax explore' over the same box")
    g.add_argument("--run-grid", default=None, metavar="DIR", help="run the explore engine into DIR first")
    p.add_argument("--grid-wall", type=float, default=None, help="wall time of the grid run, s (with --grid-csv)")
    p.add_argument("--grid-points", type=lambda t: tuple(int(v) for v in t.split(",")), default=(6, 4),
                   help="K̂b × Γ points for --run-grid (default 6,4; geometric spacing)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--updates", type=int, default=40)
    p.add_argument("--rollouts", type=int, default=50)
    p.add_argument("--codesign-from", default=None, metavar="JSON",
                   help="reuse the co-design run of an earlier --json of this script (same settings) instead of "
                        "running it again: compare one co-design run with a grid that finished later")
    p.add_argument("--figure", default=None, help="learning-curve figure (.png)")
    p.add_argument("--json", default=None, help="write the numbers here")
    args = p.parse_args(argv)

    # the script's own process: compiled kernels persist for the next run (MUBOT_JAX_CACHE_DIR; 'off')
    mj.xla.enable_compilation_cache()
    print(banner())
    print("command: python " + " ".join(shlex.quote(a) for a in [sys.argv[0], *(argv or sys.argv[1:])]))
    opts = mj.SimOptions(duration=args.duration, window=args.window)
    model = mj.make_model(noa=args.noa, stiffness=args.stiffness, hm=args.hm)
    ar4 = float(model.aspect_ratio) ** 4
    bounds = {"joint_stiffness": tuple(k * ar4 / 1e3 for k in args.stiffness_range),
              "fin_stiffness_ratio": args.fin_ratio_range}
    space = cd.design_space(("joint_stiffness", "fin_stiffness_ratio"), bounds)
    config = ephe.EPHEConfig(noa=args.noa)
    print(f"case: NoA {args.noa}, {args.hm}, AR {float(model.aspect_ratio):g}; {args.duration:g} s swims "
          f"({opts.n_steps} steps of {opts.dt:g} s), reward = mean speed over the last {args.window:g} s")
    print(f"box: K̂b {args.stiffness_range[0]:g}..{args.stiffness_range[1]:g} N·mm/rad "
          f"(K̃b {bounds['joint_stiffness'][0]:.4g}..{bounds['joint_stiffness'][1]:.4g} N·m/rad), "
          f"Γ {args.fin_ratio_range[0]:g}..{args.fin_ratio_range[1]:g}")

    grid = None
    grid_wall = args.grid_wall
    csv_path = args.grid_csv
    if args.run_grid:
        csv_path, grid_wall = run_grid(args, args.run_grid)
    if csv_path:
        rows, sims, g_updates, g_rollouts = read_grid(csv_path, args.updates, args.rollouts)
        best_row, best_point, points = grid_optima(rows)
        grid = {"csv": csv_path, "rows": len(rows), "points": points, "sims": sims, "best_row": best_row,
                "best_point": best_point, "wall_s": grid_wall}
        print(f"grid: {len(points)} points, {len(rows)} rows (point × repeat) of {g_updates} EPHE updates × "
              f"{g_rollouts} rollouts + 1 exact swim of the final gait = {sims:,} simulations"
              + (f", wall {grid_wall:.0f} s" if grid_wall else ""))
        sampled = max((r["sampled"] for r in rows if math.isfinite(r["sampled"])), default=math.nan)
        print(f"grid: fastest single sampled rollout {sampled:.3f} cm/s (a sample, not a search's result)")
        print(f"grid optimum (fastest row): {best_row['speed']:.3f} cm/s at K̂b {best_row['stiffness']:.4g} N·mm/rad, "
              f"Γ {best_row['fin_ratio']:.3g} (repeat {best_row['repeat']})")
        v = points[best_point]
        print(f"grid optimum (best mean over repeats): {np.mean(v):.3f} ± {np.std(v):.3f} cm/s at "
              f"K̂b {best_point[0]:.4g} N·mm/rad, Γ {best_point[1]:.3g} ({len(v)} repeats)")

    if args.codesign_from:
        res, cost, wall, check = replay(args.codesign_from, model)
        print(f"co-design: replayed from {args.codesign_from} (its run, same settings: see its 'command')")
    else:
        t0 = time.perf_counter()
        cost = cd.measure_cost_ratio(model, opts, config, space, args.restarts, repeats=args.ratio_repeats)
        cost["measured_in_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = cd.optimize_codesign(model, opts, jax.random.PRNGKey(args.seed), design=space.names,
                                   bounds=space.bounds(), restarts=args.restarts, steps=args.steps,
                                   learning_rate=args.lr, design_learning_rate=args.design_lr, config=config)
        wall = time.perf_counter() - t0
        check = float(mj.reward(res.best_model, res.best_gait, options=opts))
    print(f"cost: one co-design evaluation of {args.restarts} restarts {1e3 * cost['grad_s']:.0f} ms vs their forward "
          f"swims {1e3 * cost['forward_s']:.0f} ms: ratio {cost['ratio']:.2f} (compiles {cost['grad_first_s']:.0f} s "
          f"and {cost['forward_first_s']:.0f} s, measured in {cost['measured_in_s']:.0f} s)")
    khat = res.best_design["joint_stiffness"] * 1e3 / ar4
    equiv = res.forward_equivalent(cost["ratio"])
    print(f"co-design: {args.restarts} restarts × {args.steps} Adam steps (lr {args.lr:g}), {res.n_swims} swims "
          f"simulated (each forward + adjoint) = {equiv:,.0f} forward-equivalent; wall {wall:.0f} s "
          f"(the kernel was compiled by the cost measurement)")
    print(f"co-design optimum: {100 * res.best_reward:.3f} cm/s (forward re-swim {100 * check:.3f} cm/s) at "
          f"K̂b {khat:.4g} N·mm/rad (K̃b {res.best_design['joint_stiffness']:.4g} N·m/rad), "
          f"Γ {res.best_design['fin_stiffness_ratio']:.3g}; restart {res.best_restart}, step {res.best_step}")
    finals = [(float(100 * res.curves[-1, i]), float(res.design_curves[-1, i, 0] * 1e3 / ar4),
               float(res.design_curves[-1, i, 1])) for i in range(args.restarts)]
    print("co-design restarts at the end (cm/s, K̂b, Γ): " + "; ".join(f"{s:.2f}, {k:.3g}, {g:.3g}" for s, k, g in finals))
    out = {"case": {"noa": args.noa, "hm": args.hm, "duration": args.duration, "window": args.window},
           "box": {"stiffness_nmm": args.stiffness_range, "fin_ratio": args.fin_ratio_range},
           "cost": cost, "codesign": {"restarts": args.restarts, "steps": args.steps, "lr": args.lr,
                                      "n_swims": res.n_swims, "forward_equivalent": equiv, "wall_s": wall,
                                      "best_cm_s": 100 * res.best_reward, "reswim_cm_s": 100 * check,
                                      "best_kb_hat_nmm": khat, "best_fin_ratio": res.best_design["fin_stiffness_ratio"],
                                      "best_curve_cm_s": (100 * res.best_curve).tolist(),
                                      "best_restart": res.best_restart, "best_step": res.best_step,
                                      "names": list(res.names), "curves_m_s": np.asarray(res.curves).tolist(),
                                      "design_curves": np.asarray(res.design_curves).tolist(),
                                      "best_design": res.best_design},
           "command": " ".join(shlex.quote(a) for a in [sys.argv[0], *(argv or sys.argv[1:])])}
    if grid is not None:
        speed_ok = 100 * res.best_reward >= grid["best_row"]["speed"]
        sims_ok = equiv <= grid["sims"] / 10
        print(f"requirement: co-design best {100 * res.best_reward:.3f} ≥ grid best {grid['best_row']['speed']:.3f} cm/s: "
              f"{'met' if speed_ok else 'NOT met'}; {equiv:,.0f} ≤ {grid['sims'] / 10:,.0f} (a tenth of the grid's "
              f"simulations): {'met' if sims_ok else 'NOT met'} ({100 * equiv / grid['sims']:.2f} % of the grid)")
        print(f"wall: co-design {wall:.0f} s" + (f" vs grid {grid['wall_s']:.0f} s" if grid["wall_s"] else ""))
        out["grid"] = {"csv": grid["csv"], "rows": grid["rows"], "points": len(grid["points"]), "sims": grid["sims"],
                       "wall_s": grid["wall_s"], "best_row": grid["best_row"],
                       "best_point": {"stiffness": grid["best_point"][0], "fin_ratio": grid["best_point"][1],
                                      "mean_cm_s": float(np.mean(grid["points"][grid["best_point"]]))}}
        out["requirement"] = {"speed": bool(speed_ok), "simulations": bool(sims_ok)}
    if args.figure:
        figure(args.figure, res, cost["ratio"], grid, model, (args.stiffness_range, args.fin_ratio_range))
        print(f"wrote {args.figure}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
