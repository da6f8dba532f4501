"""Optimiser comparison on fixed Table I cases at equal swim budgets: EPHE, EPHE + refinement,
gradient ascent from EPHE's starts, and an evosax strategy (CMA-ES by default), with learning curves.

    python benchmarks/optimisers.py                                  # full size (below), results/optimisers
    python benchmarks/optimisers.py --quick --out /tmp/opt_quick     # smoke run: 2 NoA-2 cases, 1 s swims
    python benchmarks/optimisers.py --strategy Sep_CMA_ES --cases 6/HM-4/H,2/HM-2/H --out /tmp/opt_sep

Cases (``NoA/HM/stiffness``, Table I): 6/HM-4/H (the paper's fastest, 13.3 cm/s), 2/HM-2/H (the
paper's slowest, 4.32 cm/s), 4/HM-3/H, 6/HM-4/L, 4/HM-1/L, 2/HM-4/M.  The paper's protocol: 6 s
swims, reward = mean forward speed over the last 2 s, EPHE with 40 updates × 50 rollouts (best 25),
3 repeats: 2000 search swims per repeat, 6000 per case.  Methods, each per case and repeat:

* ``ephe`` — exactly the sweep's search: the study engine's PRNG keys
  (:func:`mubot_jax.study.engine.search_keys`: the initial mean from (seed, NoA, repeat), each
  update's samples from (seed, NoA, the case's Table I stream code, repeat, update)), its models
  (:func:`~mubot_jax.study.engine.group_models`) and :func:`~mubot_jax.optimise.policy_search.ephe_update`,
  one batched call per update for every case and repeat of a NoA.  A case's PRNG stream does not
  depend on which other cases run with it, so its samples are the default sweep's, and its rewards
  the sweep's bit for bit or to the last float32 bits (XLA vectorises the batch axis, so a
  rollout's last bits can depend on the batch layout; measured in docs/optimisers.md).  Swims:
  updates × rollouts, plus 1 for the final mean gait's exact reward (the sweep's reported speed).
  The learning curve holds the best rollout so far after each update and, as a diagnostic whose
  swims are not counted (they are timed apart), the reward of the policy mean η after each update.
* ``refine`` — EPHE + :func:`mubot_jax.optimise.refine.refine_gaits` from each repeat's final
  EPHE mean gait, in the EPHEConfig's gait box.  Its swims are ``RefineResult.swims`` (each a
  reward + gradient evaluation) and, converted by the cost ratio measured in the run, forward-swim
  equivalents; both are reported, beside ``swims_total`` (the lanes the lock-step batch ran).
* ``gradient`` — Adam in EPHE's z space (:func:`mubot_jax.optimise.gradient_ascent.optimize_gait`),
  one restart per repeat started from that repeat's EPHE initial mean (the engine's init keys),
  for min(default steps, EPHE's budget in forward-swim equivalents) steps; the JSON and the table
  say which bound.
* ``cmaes`` — an evosax strategy by name (``--strategy``, default ``CMA_ES``; the optional extra
  ``pip install "mubot-jax[evosax]"``), population ``--population`` (default = the rollouts, 50)
  for ``--generations`` (default = the updates, 40), one repeat per EPHE repeat (its initial mean
  is the same repeat's EPHE initial mean; its sampling stream is its own).  It searches EPHE's z
  space, whitened by EPHE's initial σ (y = z / σ₀, σ₀ = 1 logit for amplitudes and the frequency,
  0.25 cycle for phases) with the strategy's initial step 1: its first generation is drawn from
  EPHE's initial distribution, and every sample maps into the gait box without clipping.  One
  ``batch_rewards`` call per generation evaluates every population of the NoA group (all its cases
  and repeats).  Swims: generations × population, plus 1 for the final mean's exact reward for a
  distribution-based strategy (as EPHE's); a population-based strategy's first generation is the
  evaluated initial population.

Budget accounting, per repeat: a forward swim counts 1; a gradient evaluation (reward + gradient
of one swim) counts the measured ratio t(gradient batch) ÷ t(forward batch) of the kernel that
method calls — the batched adjoint for gradient ascent, ``refine_gaits``' own default (forward
mode, where it has the ``gradient=`` option) for the refinement — timed in the run on the same
batch (the NoA group's searches, its per-search models), interleaved, fastest of
``--ratio-repeats`` each.  Learning curves are the best reward so far against forward-swim
equivalents.  Wall times are per NoA group (its cases and repeats run together), compilation
excluded (it is reported apart).

Writes ``<out>/optimisers.json`` (every number; NaN written as null), ``<out>/learning_curves.png``
and ``<out>/table.md``, and prints machine, versions, sizes, progress, per-call medians and the
tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))

import numpy as np

DEFAULT_CASES = ("6/HM-4/H", "2/HM-2/H", "4/HM-3/H", "6/HM-4/L", "4/HM-1/L", "2/HM-4/M")
METHODS = ("ephe", "refine", "gradient", "cmaes")
#: colour and line style of each method in the figure
STYLES = {"ephe": ("tab:blue", "-"), "refine": ("tab:green", "--"), "gradient": ("tab:red", "-."),
          "cmaes": ("tab:purple", ":")}
#: fold-in tag of the evosax strategy's sampling keys (distinct from the engine's tags)
STRATEGY_TAG = 0xC3A5
#: the smoke size (--quick): two NoA-2 cases, 2 repeats, 3 updates of 8 rollouts, 1 s swims
QUICK = {"cases": "2/HM-2/H,2/HM-4/M", "repeats": 2, "updates": 3, "rollouts": 8, "duration": 1.0, "window": 0.5,
         "grad_steps": 4, "refine_steps": 3, "ratio_repeats": 2}
#: the full size's defaults of the options --quick changes
FULL = {"cases": ",".join(DEFAULT_CASES), "repeats": 3, "updates": 40, "rollouts": 50, "duration": 6.0, "window": 2.0,
        "grad_steps": None, "refine_steps": None, "ratio_repeats": 5}


# ---- arguments ----------------------------------------------------------------------------------


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", default=None, help=f"comma list of NoA/HM/stiffness (default {','.join(DEFAULT_CASES)})")
    p.add_argument("--methods", default=",".join(METHODS),
                   help="comma list of ephe, refine (needs ephe), gradient, cmaes (default: all; cmaes is skipped "
                        "with a note when evosax is not installed)")
    p.add_argument("--repeats", type=int, default=None, help="repeats (EPHE searches, gradient restarts, "
                                                             "strategy seeds) per case (default 3)")
    p.add_argument("--updates", type=int, default=None, help="EPHE updates (default 40)")
    p.add_argument("--rollouts", type=int, default=None, help="EPHE rollouts per update M (default 50)")
    p.add_argument("--elite", type=int, default=None, help="EPHE elite K (default M/2)")
    p.add_argument("--duration", type=float, default=None, help="swim length, s (default 6)")
    p.add_argument("--window", type=float, default=None, help="reward window at the end of the swim, s (default 2)")
    p.add_argument("--dt", type=float, default=4e-3)
    p.add_argument("--seed", type=int, default=0, help="the sweep's seed (EPHE's keys are the sweep's for it)")
    p.add_argument("--strategy", default="CMA_ES", help="evosax strategy name (evosax.algorithms), default CMA_ES")
    p.add_argument("--population", type=int, default=None, help="strategy population (default: the rollouts)")
    p.add_argument("--generations", type=int, default=None, help="strategy generations (default: the updates)")
    p.add_argument("--grad-steps", type=int, default=None,
                   help="gradient ascent's steps before the budget cap (default: optimize_gait's DEFAULT_STEPS, 100)")
    p.add_argument("--lr", type=float, default=None, help="Adam's learning rate (default: DEFAULT_LEARNING_RATE)")
    p.add_argument("--refine-steps", type=int, default=None,
                   help="refine_gaits' max_steps (default: its DEFAULT_MAX_STEPS, 50)")
    p.add_argument("--ratio-repeats", type=int, default=None,
                   help="interleaved timing rounds of the gradient/forward cost ratio (default 5)")
    p.add_argument("--devices", type=int, default=os.cpu_count() or 1,
                   help="host CPU devices the batches are split over (default: one per core, as the CLI makes them)")
    p.add_argument("--quick", action="store_true", help="smoke size: " + ", ".join(f"{k}={v}" for k, v in QUICK.items()))
    p.add_argument("--out", default="results/optimisers", help="output folder (default results/optimisers)")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.add_argument("--report-only", action="store_true",
                   help="simulate nothing: redraw table.md and the figure from <out>/optimisers.json")
    p.add_argument("--compile-cache", default=None, metavar="DIR",
                   help="JAX's persistent compilation cache in DIR (default: none, every kernel compiles cold)")
    args = p.parse_args(argv)
    preset = QUICK if args.quick else FULL
    for k, v in preset.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    args.methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    bad = [m for m in args.methods if m not in METHODS]
    if bad:
        p.error(f"unknown method(s) {', '.join(bad)}; choose from {', '.join(METHODS)}")
    if "refine" in args.methods and "ephe" not in args.methods:
        p.error("refine starts from EPHE's final means: add ephe to --methods")
    for name in ("repeats", "updates", "rollouts", "ratio_repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def parse_case(text):
    """``"6/HM-4/H"`` → ``(6, "HM-4", "H")`` (a Table I stiffness preset)."""
    from mubot_jax.study.cases import STIFFNESS_PRESETS_NMM, parse_hm

    parts = str(text).strip().split("/")
    if len(parts) != 3:
        raise SystemExit(f"a case is NoA/HM/stiffness, e.g. 6/HM-4/H; got {text!r}")
    noa, hm, st = parts
    st = st.strip().upper()
    if st not in STIFFNESS_PRESETS_NMM:
        raise SystemExit(f"stiffness of {text!r} must be one of {', '.join(STIFFNESS_PRESETS_NMM)}")
    return int(noa), parse_hm(hm), st


def _use_host_devices(n: int) -> str:
    """Split batches over ``n`` host CPU devices (as the CLI does): set before JAX loads; a user's own
    flag wins, and once JAX is loaded (a test) nothing changes."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "jax" in sys.modules:
        return "JAX already loaded: its devices are kept"
    if n > 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return f"{n} host device(s) requested"


# ---- bookkeeping --------------------------------------------------------------------------------


class Ledger:
    """Every lane this script simulates, by purpose: ``forward[purpose]`` swims sent to
    ``batch_rewards`` (EPHE's through ``ephe_update``), ``gradient[purpose]`` lanes sent to the batched
    gradient.  The tests count the same calls from outside and compare."""

    def __init__(self):
        self.forward = defaultdict(int)
        self.gradient = defaultdict(int)

    def to_dict(self):
        return {"forward": dict(self.forward), "gradient": dict(self.gradient)}


def _forward(ledger, purpose, models, gaits, opts, keep=False):
    """Rewards (B,) of one ``batch_rewards`` call (numpy; ``keep``: the device array), counted under
    ``purpose``."""
    import jax

    from mubot_jax.physics import rollout

    r = jax.block_until_ready(rollout.batch_rewards(models, gaits, opts))
    ledger.forward[purpose] += int(r.shape[0])
    return r if keep else np.asarray(r)


def _gradient(ledger, purpose, models, gaits, opts, mode="adjoint"):
    """One batched reward + gradient call, counted under ``purpose``: the batched adjoint
    (``batch_reward_and_grad``, gradient ascent's kernel) for ``mode="adjoint"``, else
    ``batch_reward_and_gait_grad(mode=mode)`` (the refinement's kernel, where it has one)."""
    import jax

    from mubot_jax.physics import gradients

    if mode == "adjoint":
        out = gradients.batch_reward_and_grad(models, gaits, opts)
    else:
        out = gradients.batch_reward_and_gait_grad(models, gaits, opts, mode=mode)
    out = jax.block_until_ready(out)
    ledger.gradient[purpose] += int(np.shape(out[0])[0])
    return out


def refine_gradient_mode() -> str:
    """How :func:`~mubot_jax.optimise.refine.refine_gaits` computes its gradients by default: its
    ``gradient`` argument's default (``"forward"``: forward mode, ``"adjoint"``), or ``"adjoint"``
    for a version without one (it then calls the batched adjoint)."""
    import inspect

    from mubot_jax.optimise.refine import refine_gaits

    p = inspect.signature(refine_gaits).parameters.get("gradient")
    return "adjoint" if p is None else str(p.default)


def _ranked(r):
    r = np.asarray(r, dtype=float)
    return np.where(np.isfinite(r), r, -np.inf)


def _clean(x):
    """A JSON-ready copy: numpy → Python, NaN/±inf → None, tuples → lists."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def _gait_record(gamma):
    from mubot_jax.physics.gait import gait_to_dict, vector_to_gait

    g = vector_to_gait(np.asarray(gamma, dtype=float))
    return gait_to_dict(type(g)(*(np.asarray(v) for v in (g.amplitude, g.phase, g.frequency))))


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


def strategy_class(name: str):
    """The evosax strategy class named ``name`` (a key of ``evosax.algorithms.algorithms`` or a class
    name of ``evosax.algorithms``); ``SystemExit`` listing the names for anything else."""
    from evosax import algorithms as ea

    table = dict(ea.algorithms)
    cls = table.get(name) or getattr(ea, name, None)
    if cls is None or not isinstance(cls, type):
        raise SystemExit(f"unknown evosax strategy {name!r}; choose from {', '.join(sorted(table))}")
    return cls


# ---- one NoA group --------------------------------------------------------------------------------


def run_group(noa, cases, args, ledger, log):
    """Every method on the cases ``[(noa, hm, stiffness), …]`` of one NoA: returns ``(group, per_case)``,
    the group's timings and ratio, and per case its methods' results."""
    import jax
    import jax.numpy as jnp

    from mubot_jax.defaults import DEFAULT_LEARNING_RATE, DEFAULT_STEPS
    from mubot_jax.optimise import ephe
    from mubot_jax.optimise.gradient_ascent import optimize_gait
    from mubot_jax.optimise.policy_search import ephe_update
    from mubot_jax.optimise.refine import DEFAULT_MAX_STEPS, refine_gaits
    from mubot_jax.physics.gait import Gait, vector_to_gait
    from mubot_jax.physics.model import stack_models
    from mubot_jax.study import engine, sweep
    from mubot_jax.study.cases import case_label, case_name
    from mubot_jax.study.settings import SearchProtocol

    protocol = SearchProtocol.from_fields(
        repeats=args.repeats, updates=args.updates, rollouts=args.rollouts, duration=args.duration,
        window=args.window, dt=args.dt, seed=args.seed, **({} if args.elite is None else {"elite": args.elite}))
    cfg, opts = protocol.ephe_config(noa), protocol.options()
    R, U, M = protocol.repeats, protocol.updates, protocol.rollouts
    # each case's engine point, built as a one-case sweep builds it (its Table I stream code)
    points = [sweep.case_points(sweep.SweepSettings(noa=noa, stiffness=st, hm=hm, protocol=protocol), noa)[0]
              for (_, hm, st) in cases]
    names = [case_label(case_name(noa, st, hm)) for (_, hm, st) in cases]
    S = len(points) * R
    keys, init_keys = engine.search_keys(protocol, noa, points)
    models_roll = engine.group_models(protocol, points)  # one model per rollout (S·M)
    models_search = stack_models([p.model for p in points for _ in range(R)])  # one model per search (S)
    init_states = ephe.batch_init(jnp.asarray(init_keys), cfg)
    z_init = np.asarray(init_states.mean)  # (S, D): EPHE's initial means, every method's start

    def gaits_of_z(z):
        return vector_to_gait(ephe.to_gait_vector(jnp.asarray(z), cfg))

    group = {"noa": noa, "cases": names, "searches": S, "dim": cfg.dim, "load_average_start": os.getloadavg(),
             "batch_search": S * M, "batch_per_search": S, "compile_s": {}, "wall_s": {}, "median_call_s": {}}
    log(f"NoA {noa}: cases {', '.join(names)}; {S} searches (cases × {R} repeats), search dimension {cfg.dim}; "
        f"EPHE batch {S * M} rollouts per update")

    # ---- compile, then the cost ratio of a gradient evaluation (same batch, same models) ----
    t0 = time.perf_counter()
    pad = np.repeat(z_init, M, axis=0)
    r_warm = _forward(ledger, "warm-up", models_roll, gaits_of_z(pad), opts, keep=True).reshape(S, M)
    group["compile_s"]["forward_search_batch"] = time.perf_counter() - t0
    log(f"NoA {noa}: compiled the forward batch of {S * M} in {group['compile_s']['forward_search_batch']:.1f} s")
    g_init = gaits_of_z(z_init)
    # the kernels the gradient methods call: gradient ascent the batched adjoint, the refinement
    # its own default (forward mode where refine_gaits has it)
    mode = refine_gradient_mode() if "refine" in args.methods else "adjoint"
    # timed calls: "swim" (batch_rewards), "gradient_<mode>" (a batched gradient by that mode)
    fns = {"swim": lambda: _forward(ledger, "ratio", models_search, g_init, opts)}
    if "gradient" in args.methods or mode == "adjoint":
        fns["gradient_adjoint"] = lambda: _gradient(ledger, "ratio", models_search, g_init, opts)
    if mode != "adjoint":
        fns[f"gradient_{mode}"] = lambda: _gradient(ledger, "ratio", models_search, g_init, opts, mode=mode)
    first, best = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()
        first[name] = time.perf_counter() - t0
        best[name] = float("inf")
        log(f"NoA {noa}: compiled the {name.replace('_', ' (') + ' mode)' if name != 'swim' else 'forward swim'} "
            f"batch of {S} in {first[name]:.1f} s")
    for _ in range(args.ratio_repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    ratios = {name[len("gradient_"):]: best[name] / best["swim"] for name in fns if name != "swim"}
    ratio = ratios.get("adjoint", float("nan"))  # gradient ascent's
    ratio_refine = ratios.get(mode, float("nan"))
    group["compile_s"].update({f"{name}_per_search_batch": first[name] - best[name] for name in fns})
    group.update({"ratio": ratio, "ratio_refine": ratio_refine, "refine_gradient": mode,
                  "ratio_timing_s": dict(best)})
    log(f"NoA {noa}: cost ratios at batch {S} (fastest of {args.ratio_repeats}; forward swim "
        f"{1e3 * best['swim']:.1f} ms): "
        + ", ".join(f"{m} gradient {1e3 * best['gradient_' + m]:.1f} ms = {r:.2f}" for m, r in ratios.items()))

    res = {name: {} for name in names}

    # ---- EPHE: the engine's search ----
    ephe_out = None
    if "ephe" in args.methods:
        # EPHE's ask and tell trace twice (the state's types after the first update differ from
        # batch_init's): compile both now on the warm-up rewards, so no update's time holds a compile
        t0 = time.perf_counter()
        k0 = jax.vmap(lambda k: jax.random.fold_in(k, 0))(jnp.asarray(keys))
        warm = init_states
        for _ in range(2):
            z_w, _ = ephe.batch_ask(warm, k0, cfg)
            warm, _ = ephe.batch_tell(warm, z_w, r_warm, cfg)
        jax.block_until_ready(warm)
        group["compile_s"]["ephe_ask_tell"] = time.perf_counter() - t0
        states = init_states
        best_so_far = np.full(S, -np.inf)
        best_curve, max_curve, popmean_curve, n_invalid = [], [], [], np.zeros(S, np.int64)
        mean_curve = [_forward(ledger, "ephe_mean_gait", models_search, gaits_of_z(states.mean), opts)]
        times, t_diag = [], 0.0
        every = max(1, U // 8)
        for u in range(U):
            t0 = time.perf_counter()
            ukeys = jax.vmap(lambda k: jax.random.fold_in(k, u))(jnp.asarray(keys))  # the engine's update keys
            states, info, z, rewards = ephe_update(states, ukeys, models_roll, opts, cfg)
            r = np.asarray(jax.block_until_ready(rewards))
            times.append(time.perf_counter() - t0)
            ledger.forward["ephe_search"] += int(r.size)
            best_so_far = np.maximum(best_so_far, _ranked(r).max(axis=1))
            best_curve.append(best_so_far.copy())
            max_curve.append(np.asarray(info["max_reward"]))
            popmean_curve.append(np.asarray(info["mean_reward"]))
            n_invalid += np.asarray(info["n_invalid"]).astype(np.int64)
            t0 = time.perf_counter()
            mean_curve.append(_forward(ledger, "ephe_mean_gait", models_search, gaits_of_z(states.mean), opts))
            t_diag += time.perf_counter() - t0
            if (u + 1) % every == 0 or u + 1 == U:
                log(f"NoA {noa}: EPHE update {u + 1}/{U}: best so far {100 * np.max(best_so_far):.2f} cm/s, "
                    f"{sum(times):.1f} s")
        wall = sum(times)
        group["wall_s"]["ephe"] = wall
        group["wall_s"]["ephe_mean_gait_diagnostic"] = t_diag
        group["median_call_s"]["ephe_update"] = _median(times)
        gam_final = np.asarray(ephe.to_gait_vector(states.mean, cfg))
        gam_best = np.asarray(ephe.to_gait_vector(states.best_z, cfg))
        final_reward = mean_curve[-1]
        best_curve, mean_curve = np.stack(best_curve), np.stack(mean_curve)  # (U, S), (U+1, S)
        ephe_out = {"final_reward": final_reward, "gam_final": gam_final, "best_end": np.maximum(best_so_far, _ranked(final_reward))}
        for c, name in enumerate(names):
            sl = slice(c * R, (c + 1) * R)
            reps = []
            for i in range(sl.start, sl.stop):
                end = float(max(best_so_far[i], _ranked(final_reward[i])))
                reps.append({
                    "best_m_s": end, "final_mean_m_s": final_reward[i], "best_sampled_m_s": float(np.asarray(states.best_reward)[i]),
                    "start_mean_m_s": mean_curve[0, i], "n_invalid": int(n_invalid[i]),
                    "final_mean_gait": _gait_record(gam_final[i]), "best_sampled_gait": _gait_record(gam_best[i]),
                    "final_mean_gamma": gam_final[i], "final_sigma": np.asarray(states.std)[i],
                    "swims": U * M + 1, "forward_equivalent": U * M + 1,
                    "curve": {"swims": [M * (u + 1) for u in range(U)] + [U * M + 1],
                              "best_m_s": list(best_curve[:, i]) + [end]},
                    "mean_gait_curve": {"swims": [M * u for u in range(U + 1)], "reward_m_s": mean_curve[:, i]},
                    "max_reward_per_update": np.stack(max_curve)[:, i],
                    "mean_reward_per_update": np.stack(popmean_curve)[:, i],
                })
            res[name]["ephe"] = {"repeats": reps, "wall_s_group": wall,
                                 "search_swims_per_repeat": U * M, "swims_per_repeat": U * M + 1}
        log(f"NoA {noa}: EPHE done in {wall:.1f} s ({U} updates × {S * M} rollouts; median update "
            f"{_median(times):.2f} s; mean-gait diagnostic {t_diag:.1f} s apart)")

    # ---- EPHE + refinement: refine_gaits from each final mean, in EPHE's box ----
    if "refine" in args.methods:
        max_steps = DEFAULT_MAX_STEPS if args.refine_steps is None else args.refine_steps
        g = vector_to_gait(ephe_out["gam_final"])
        starts = Gait(*(np.asarray(v, dtype=float) for v in (g.amplitude, g.phase, g.frequency)))
        log(f"NoA {noa}: refining {S} final EPHE means (max {max_steps} steps each, one batched gradient call "
            "per iteration) ...")
        t0 = time.perf_counter()
        rr = refine_gaits(models_search, starts, opts, cfg, max_steps=max_steps)
        wall = time.perf_counter() - t0
        ledger.gradient["refine"] += int(rr.swims_total)
        group["wall_s"]["refine"] = wall
        group["median_call_s"]["refine_call"] = wall / max(rr.calls, 1)
        for c, name in enumerate(names):
            reps = []
            for i in range(c * R, (c + 1) * R):
                e_end = float(ephe_out["best_end"][i])
                x0 = U * M + 1
                x1 = x0 + float(rr.swims[i]) * ratio_refine
                end = float(max(e_end, _ranked(rr.reward[i])))
                amp = np.asarray(rr.gaits.amplitude)[i]
                reps.append({
                    "best_m_s": end, "refined_m_s": rr.reward[i], "start_m_s": rr.start_reward[i],
                    "ephe_final_mean_m_s": ephe_out["final_reward"][i],
                    "refine_swims": int(rr.swims[i]), "refine_steps": int(rr.steps[i]),
                    "refine_rejected": int(rr.rejected[i]), "status": str(rr.status[i]),
                    "residual": rr.residual[i], "converged": bool(rr.converged[i]),
                    "active_bounds": list(rr.active[i]), "d_speed_d_cap_m_s_per_V": rr.d_speed_d_cap[i],
                    "d_speed_d_band_top_m_s_per_Hz": rr.d_speed_d_band_top[i],
                    "gait": {"amplitude_V": amp, "phase_cycles": np.asarray(rr.gaits.phase)[i],
                             "frequency_Hz": float(np.asarray(rr.gaits.frequency)[i])},
                    "swims": U * M + 1 + int(rr.swims[i]), "forward_equivalent": x1,
                    "curve": {"swims": [M * (u + 1) for u in range(U)] + [x0, x1],
                              "best_m_s": list(res[name]["ephe"]["repeats"][i - c * R]["curve"]["best_m_s"]) + [end]},
                })
            res[name]["refine"] = {"repeats": reps, "wall_s_group": group["wall_s"]["ephe"] + wall,
                                   "wall_s_refine_group": wall, "swims_total_group": int(rr.swims_total),
                                   "calls": int(rr.calls), "max_steps": max_steps, "method": rr.method,
                                   "tol": rr.tol, "gradient": getattr(rr, "gradient", "adjoint"),
                                   "ratio": ratio_refine}
        log(f"NoA {noa}: refinement done in {wall:.1f} s ({rr.calls} batched calls; swims per search "
            f"{', '.join(str(int(s)) for s in rr.swims)}; status {', '.join(sorted(set(rr.status.tolist())))})")

    # ---- gradient ascent from EPHE's initial means ----
    if "gradient" in args.methods:
        default_steps = DEFAULT_STEPS if args.grad_steps is None else args.grad_steps
        budget_steps = max(0, int((U * M) // ratio) - 1)  # (steps + 1) gradient evaluations ≤ U·M swims
        steps = min(default_steps, budget_steps)
        bound = "EPHE's budget" if budget_steps < default_steps else "default steps"
        lr = DEFAULT_LEARNING_RATE if args.lr is None else args.lr
        log(f"NoA {noa}: gradient ascent, {steps} Adam steps (lr {lr:g}) from EPHE's {S} initial means: bound by "
            f"{bound} (EPHE's budget allows {budget_steps} at ratio {ratio:.2f}) ...")
        every = max(1, steps // 8)

        def progress(s, v, best_):
            if s and (s % every == 0 or s == steps):
                log(f"NoA {noa}: gradient step {s}/{steps}: best so far {100 * best_:.2f} cm/s")

        # compile the mapping's pullback and the Adam step (two traces, as EPHE's) on 3 evaluations
        t0 = time.perf_counter()
        optimize_gait(models_search, opts, restarts=S, steps=2, optimizer="adam", learning_rate=lr, config=cfg,
                      z0=z_init)
        ledger.gradient["gradient_warm-up"] += 3 * S
        group["compile_s"]["gradient_ascent_warm_up"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        gr = optimize_gait(models_search, opts, restarts=S, steps=steps, optimizer="adam", learning_rate=lr,
                           config=cfg, z0=z_init, callback=progress)
        wall = time.perf_counter() - t0
        ledger.gradient["gradient"] += (steps + 1) * S
        group["wall_s"]["gradient"] = wall
        group["median_call_s"]["gradient_step"] = _median(list(np.diff(gr.wall))) if steps else float("nan")
        cum = np.maximum.accumulate(_ranked(gr.curves), axis=0)  # (steps+1, S)
        for c, name in enumerate(names):
            reps = []
            for i in range(c * R, (c + 1) * R):
                reps.append({
                    "best_m_s": cum[-1, i], "start_m_s": gr.curves[0, i], "final_m_s": gr.curves[-1, i],
                    "steps": steps, "gradient_evaluations": steps + 1, "swims": steps + 1,
                    "forward_equivalent": (steps + 1) * ratio, "n_nan": int(gr.n_nan),
                    "final_gait": _gait_record(np.asarray(ephe.to_gait_vector(gr.z_final[i], cfg))),
                    "curve": {"swims": [(s + 1) * ratio for s in range(steps + 1)], "best_m_s": cum[:, i]},
                })
            res[name]["gradient"] = {"repeats": reps, "wall_s_group": wall, "steps": steps, "bound": bound,
                                     "budget_steps": budget_steps, "default_steps": default_steps,
                                     "learning_rate": lr, "optimizer": "adam"}
        log(f"NoA {noa}: gradient ascent done in {wall:.1f} s (median step "
            f"{group['median_call_s']['gradient_step']:.2f} s)")

    # ---- an evosax strategy in EPHE's whitened z space ----
    if "cmaes" in args.methods:
        out = run_strategy(noa, points, names, protocol, cfg, opts, z_init, args, ledger, log, group)
        for name in names:
            res[name]["cmaes"] = out[name]
    # the machine is shared: other processes' load scatters the wall times (the ratios are interleaved)
    group["load_average_end"] = os.getloadavg()
    return group, res


def run_strategy(noa, points, names, protocol, cfg, opts, z_init, args, ledger, log, group):
    """The evosax strategy ``args.strategy`` on the group's cases (see the module docstring)."""
    import jax
    import jax.numpy as jnp
    from evosax.algorithms.distribution_based.base import DistributionBasedAlgorithm

    from mubot_jax.optimise import ephe
    from mubot_jax.physics.gait import vector_to_gait
    from mubot_jax.physics.model import stack_models
    from mubot_jax.study import engine

    R = protocol.repeats
    P = args.population or protocol.rollouts
    G = args.generations or protocol.updates
    S, D = z_init.shape
    cls = strategy_class(args.strategy)
    strategy = cls(population_size=P, solution=jnp.zeros(D, jnp.result_type(float)))
    params = strategy.default_params
    if hasattr(params, "std_init"):
        params = params.replace(std_init=jnp.asarray(1.0, jnp.result_type(float)))
    distribution = isinstance(strategy, DistributionBasedAlgorithm)
    sigma0 = np.where(ephe.phase_mask(noa), cfg.initial_sigma_phase, cfg.initial_sigma_logit)
    y0 = jnp.asarray(z_init / sigma0, jnp.result_type(float))
    models_pop = (engine.group_models(protocol, points) if P == protocol.rollouts else
                  engine.group_models(dataclasses.replace(protocol, rollouts=P, elite=max(1, P // 2)), points))
    models_search = stack_models([p.model for p in points for _ in range(R)])
    base = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(args.seed), noa), STRATEGY_TAG)
    skeys = jnp.stack([jax.random.fold_in(jax.random.fold_in(base, p.stream), r) for p in points for r in range(R)])

    def gaits_of_y(y):
        z = jnp.asarray(y) * jnp.asarray(sigma0, jnp.result_type(float))
        return vector_to_gait(ephe.to_gait_vector(z, cfg).reshape(-1, D))

    def evaluate(pop):
        r = _forward(ledger, "strategy_search", models_pop, gaits_of_y(pop), opts).reshape(S, P)
        fin = np.isfinite(r)
        worst = np.where(fin, -r, -np.inf).max(axis=1, keepdims=True)
        worst = np.where(np.isfinite(worst), worst + 1.0, 1.0)  # a diverged swim ranks below every finite one
        return r, jnp.asarray(np.where(fin, -r, worst), jnp.result_type(float)), int(np.sum(~fin))

    label = f"{args.strategy} (evosax)"
    log(f"NoA {noa}: {label}, population {P} × {G} generations, {S} searches in one batch of {S * P} per generation ...")
    ask = jax.vmap(strategy.ask, in_axes=(0, 0, None))
    tell = jax.vmap(strategy.tell, in_axes=(0, 0, 0, 0, None))
    gen_keys = lambda g: jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, g)))(skeys)  # noqa: E731
    best_so_far, best_y = np.full(S, -np.inf), np.asarray(y0).copy()
    best_curve, mean_curve, times, t_diag, n_invalid = [], [], [], 0.0, 0

    def track(pop, r):
        nonlocal best_so_far
        rk = _ranked(r)
        i = rk.argmax(axis=1)
        better = rk[np.arange(S), i] > best_so_far
        best_y[better] = np.asarray(pop)[np.arange(S), i][better]
        best_so_far = np.maximum(best_so_far, rk.max(axis=1))
        best_curve.append(best_so_far.copy())

    def diag(states):
        nonlocal t_diag
        if distribution:
            t0 = time.perf_counter()
            mean_curve.append(_forward(ledger, "strategy_mean", models_search, gaits_of_y(states.mean), opts))
            t_diag += time.perf_counter() - t0

    def init(pop=None, fit=None):
        if distribution:
            return jax.vmap(strategy.init, in_axes=(0, 0, None))(skeys, y0, params)
        return jax.vmap(strategy.init, in_axes=(0, 0, 0, None))(skeys, pop, fit, params)

    pop0 = y0[:, None, :] + jax.vmap(lambda k: jax.random.normal(k, (P, D), y0.dtype))(skeys)
    # compile init, ask and tell (two traces, the first state's types differ) on dummy fitness
    t0 = time.perf_counter()
    dummy = jnp.asarray(np.zeros((S, P)), jnp.result_type(float))
    warm = init(pop0, dummy)
    for g in range(2):
        k = gen_keys(g)
        pop, warm = ask(k[:, 0], warm, params)
        warm, _ = tell(k[:, 1], pop, dummy, warm, params)
    jax.block_until_ready(warm)
    group["compile_s"]["strategy_ask_tell"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if distribution:
        states = init()
        first = 0
    else:  # a population-based strategy starts from an evaluated population: generation 0
        r, fit, bad = evaluate(pop0)
        n_invalid += bad
        states = init(pop0, fit)
        track(pop0, r)
        first = 1
    jax.block_until_ready(states)
    if first:
        times.append(time.perf_counter() - t0)
    diag(states)
    every = max(1, G // 8)
    for g in range(first, G):
        t0 = time.perf_counter()
        k = gen_keys(g)
        pop, states = ask(k[:, 0], states, params)
        r, fit, bad = evaluate(pop)
        states, _ = tell(k[:, 1], pop, fit, states, params)
        jax.block_until_ready(states)
        times.append(time.perf_counter() - t0)
        n_invalid += bad
        track(pop, r)
        diag(states)
        if (g + 1) % every == 0 or g + 1 == G:
            log(f"NoA {noa}: {args.strategy} generation {g + 1}/{G}: best so far {100 * np.max(best_so_far):.2f} cm/s, "
                f"{sum(times):.1f} s")
    wall = sum(times)
    group["wall_s"]["cmaes"] = wall
    group["wall_s"]["strategy_mean_diagnostic"] = t_diag
    group["median_call_s"]["strategy_generation"] = _median(times)
    best_curve = np.stack(best_curve)  # (G, S)
    final_mean = mean_curve[-1] if distribution else np.full(S, np.nan)
    extra = 1 if distribution else 0
    out = {}
    for c, name in enumerate(names):
        reps = []
        for i in range(c * R, (c + 1) * R):
            end = float(max(best_so_far[i], _ranked(final_mean[i])))
            rep = {
                "best_m_s": end, "best_sampled_m_s": best_so_far[i], "final_mean_m_s": final_mean[i],
                "best_gait": _gait_record(np.asarray(ephe.to_gait_vector(best_y[i] * sigma0, cfg))),
                "swims": G * P + extra, "forward_equivalent": G * P + extra,
                "curve": {"swims": [P * (g + 1) for g in range(G)] + ([G * P + 1] if distribution else []),
                          "best_m_s": list(best_curve[:, i]) + ([end] if distribution else [])},
            }
            if distribution:
                rep["final_mean_gait"] = _gait_record(np.asarray(ephe.to_gait_vector(np.asarray(states.mean)[i] * sigma0, cfg)))
                rep["mean_gait_curve"] = {"swims": [P * g for g in range(G + 1)],
                                          "reward_m_s": np.stack(mean_curve)[:, i]}
            reps.append(rep)
        out[name] = {"repeats": reps, "wall_s_group": wall, "strategy": args.strategy, "population": P,
                     "generations": G, "distribution_based": distribution, "n_invalid_group": n_invalid,
                     "search_swims_per_repeat": G * P, "swims_per_repeat": G * P + extra,
                     "space": "EPHE's z space whitened by its initial sigma (y = z / sigma0), initial step 1"}
    log(f"NoA {noa}: {label} done in {wall:.1f} s (median generation {_median(times):.2f} s; "
        f"mean diagnostic {t_diag:.1f} s apart)")
    return out


# ---- summaries ----------------------------------------------------------------------------------


def method_label(method, args):
    return {"ephe": "EPHE", "refine": "EPHE + refinement", "gradient": "gradient ascent from EPHE's starts",
            "cmaes": f"{args.strategy} (evosax)"}[method]


def summarise(per_case):
    """Per case and method: best of the repeats, mean and sd (cm/s, population sd), swims."""
    for case in per_case.values():
        for method, m in case.items():
            best = np.array([_ranked(r["best_m_s"]) for r in m["repeats"]]) * 100
            fin = best[np.isfinite(best)]
            m["summary"] = {"best_cm_s": float(fin.max()) if fin.size else float("nan"),
                            "mean_cm_s": float(fin.mean()) if fin.size else float("nan"),
                            "sd_cm_s": float(fin.std()) if fin.size else float("nan"),
                            "swims_per_repeat": float(np.mean([r["swims"] for r in m["repeats"]])),
                            "forward_equivalent_per_repeat": float(np.mean([r["forward_equivalent"]
                                                                            for r in m["repeats"]]))}
            if method == "ephe":
                fm = np.array([r["final_mean_m_s"] for r in m["repeats"]], dtype=float) * 100
                m["summary"].update({"final_mean_best_cm_s": float(np.nanmax(fm)),
                                     "final_mean_mean_cm_s": float(np.nanmean(fm)),
                                     "final_mean_sd_cm_s": float(np.nanstd(fm))})


def table_lines(per_case, groups, args):
    lines = []
    for name, case in per_case.items():
        noa = int(name.split("/")[0])
        g = groups[str(noa)]
        lines += [f"### {name}", "",
                  "| method | best of repeats (cm/s) | mean ± sd (cm/s) | swims per repeat | "
                  "forward-swim equivalents per repeat | wall, NoA group (s) |",
                  "|---|---:|---:|---|---:|---:|"]
        for method in METHODS:
            if method not in case:
                continue
            m, s = case[method], case[method]["summary"]
            if method == "ephe":
                swims = f"{s['swims_per_repeat']:.0f}"
            elif method == "refine":
                rs = [r["refine_swims"] for r in m["repeats"]]
                swims = f"{case['ephe']['swims_per_repeat']} + {min(rs)}–{max(rs)} gradient"
            elif method == "gradient":
                swims = f"{m['steps'] + 1} gradient ({m['bound']})"
            else:
                swims = f"{s['swims_per_repeat']:.0f}"
            lines.append(f"| {method_label(method, args)} | {_fmt(s['best_cm_s'])} | {_fmt(s['mean_cm_s'])} ± "
                         f"{_fmt(s['sd_cm_s'])} | {swims} | {_fmt(s['forward_equivalent_per_repeat'], 0)} | "
                         f"{_fmt(m['wall_s_group'], 1)} |")
            if method == "ephe":
                lines.append(f"| EPHE final mean gait (the sweep's speed) | {_fmt(s['final_mean_best_cm_s'])} | "
                             f"{_fmt(s['final_mean_mean_cm_s'])} ± {_fmt(s['final_mean_sd_cm_s'])} | (the same run) "
                             "| | |")
        if "refine" in case:
            act = ["; ".join(r["active_bounds"]) or "none" for r in case["refine"]["repeats"]]
            st = [f"{r['status']} ({r['refine_steps']} steps)" for r in case["refine"]["repeats"]]
            lines += ["", f"Refined optima, per repeat — active bounds: {' | '.join(act)}; stopped: {', '.join(st)}."]
        lines += ["", f"(cost ratios of this NoA group, gradient ÷ forward at batch {g['searches']}: the adjoint "
                      f"(gradient ascent) {_fmt(g['ratio'])}, the refinement's ({g['refine_gradient']}) "
                      f"{_fmt(g['ratio_refine'])})", ""]
    return lines


def group_lines(groups):
    def ms(g, name):
        t = g["ratio_timing_s"].get(name)
        return "—" if t is None else f"{1e3 * t:.1f}"

    def sec(c, key):
        return "—" if key not in c else f"{c[key]:.1f}"

    lines = ["| NoA | searches | forward, batch S (ms) | adjoint gradient, batch S (ms) | ratio | refinement's "
             "gradient, batch S (ms) | ratio | compile (s): forward S·M / forward S / adjoint S / refinement's S | "
             "median EPHE update (s) | median strategy generation (s) | load average, start / end |",
             "|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|"]
    for noa, g in groups.items():
        c, mc, mode = g["compile_s"], g["median_call_s"], g["refine_gradient"]
        lines.append(
            f"| {noa} | {g['searches']} | {ms(g, 'swim')} | {ms(g, 'gradient_adjoint')} | {_fmt(g['ratio'])} | "
            f"{ms(g, 'gradient_' + mode)} ({mode}) | {_fmt(g['ratio_refine'])} | {sec(c, 'forward_search_batch')} / "
            f"{sec(c, 'swim_per_search_batch')} / {sec(c, 'gradient_adjoint_per_search_batch')} / "
            f"{'(the adjoint)' if mode == 'adjoint' else sec(c, 'gradient_' + mode + '_per_search_batch')} | "
            f"{_fmt(mc.get('ephe_update'))} | {_fmt(mc.get('strategy_generation'))} | "
            f"{_load(g.get('load_average_start'))} / {_load(g.get('load_average_end'))} |")
    return lines


def _load(avg):
    return "—" if not avg else f"{avg[0]:.1f}"


def _fmt(v, digits=2):
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def plot(per_case, args, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mubot_jax.study.cases import PAPER

    paper = {f"{d['noa']}/{d['hm']}/{d['stiffness']}": d["speed_cm_s"] for d in (PAPER["fastest"], PAPER["slowest"])}
    n = len(per_case)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.9 * rows), squeeze=False)
    for ax, (name, case) in zip(axes.flat, per_case.items()):
        for method in METHODS:
            if method not in case:
                continue
            colour, style = STYLES[method]
            reps = case[method]["repeats"]
            for k, r in enumerate(reps):
                x, y = np.asarray(r["curve"]["swims"], float), 100 * np.asarray(r["curve"]["best_m_s"], float)
                if method == "refine":  # EPHE's part is EPHE's curve: draw the refinement step only
                    x, y = x[-2:], y[-2:]
                    ax.plot(x, y, color=colour, ls=style, lw=1.6, marker="o", ms=3,
                            label=method_label(method, args) if k == 0 else None)
                else:
                    ax.plot(x, y, color=colour, ls=style, lw=0.9, alpha=0.45)
            if method != "refine":
                x = np.asarray(reps[0]["curve"]["swims"], float)
                y = 100 * np.mean([np.asarray(r["curve"]["best_m_s"], float) for r in reps], axis=0)
                ax.plot(x, y, color=colour, ls=style, lw=2.2, label=f"{method_label(method, args)} (mean)")
        if name in paper and args.duration == 6.0 and args.window == 2.0:  # the paper's protocol only
            ax.axhline(paper[name], color="0.4", ls=(0, (1, 3)), lw=1.2, label=f"paper {paper[name]:g} cm/s")
        ax.set_title(name)
        ax.set_xlabel("forward-swim equivalents per repeat")
        ax.set_ylabel("best reward so far, cm/s")
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.axis("off")
    handles, labels = [], []
    for ax in axes.flat[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), frameon=False)
    fig.suptitle("Best reward so far vs swims (thin: repeats; thick: mean over repeats; gradients counted at the "
                 "measured cost ratio)", fontsize=10)
    fig.tight_layout(rect=(0, 0.07 if rows > 1 else 0.12, 1, 0.96))
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ---- main ---------------------------------------------------------------------------------------


def write_report(results, args, out: Path):
    """``table.md`` (printed too) and, unless ``--no-plot``, ``learning_curves.png`` from ``results``."""
    lines = ["## Per case", ""] + table_lines(results["cases"], results["groups"], args)
    lines += ["## Per NoA group", ""] + group_lines(results["groups"]) + [""]
    lines += ["```", results["machine"], "```", "", f"`{results['command']}`", ""]
    (out / "table.md").write_text("\n".join(lines))
    print("\n".join(lines), flush=True)
    if not args.no_plot:
        plot(results["cases"], args, out / "learning_curves.png")


def main(argv=None):
    args = parse_args(argv)
    out = Path(args.out)
    if args.report_only:
        results = json.loads((out / "optimisers.json").read_text())
        saved = argparse.Namespace(**{**results["settings"], "no_plot": args.no_plot})
        write_report(results, saved, out)
        return results
    devices_note = _use_host_devices(args.devices)
    import jax

    from _machine import banner
    from mubot_jax.xla import enable_compilation_cache

    if args.compile_cache:
        enable_compilation_cache(args.compile_cache)

    command = ("python benchmarks/optimisers.py " + " ".join(shlex.quote(a) for a in (
        sys.argv[1:] if argv is None else argv))).strip()
    machine = banner()
    print(machine, flush=True)
    print(f"devices: {devices_note}; {len(jax.devices())} in use; float dtype {jax.numpy.result_type(float)}",
          flush=True)

    def log(s):
        print(f"[{time.perf_counter() - t_start:7.1f} s] {s}", flush=True)

    t_start = time.perf_counter()
    methods = list(args.methods)
    strategy_version = None
    if "cmaes" in methods:
        try:
            import evosax  # noqa: F401
            from importlib.metadata import version

            strategy_version = version("evosax")
            strategy_class(args.strategy)
        except ImportError:
            print("evosax is not installed (pip install \"mubot-jax[evosax]\"): the strategy is skipped", flush=True)
            methods.remove("cmaes")
    args.methods = tuple(methods)
    cases = [parse_case(t) for t in args.cases.split(",") if t.strip()]
    by_noa = {}
    for case in cases:
        by_noa.setdefault(case[0], []).append(case)
    U, M, R = args.updates, args.rollouts, args.repeats
    print(f"sizes: {len(cases)} cases in {len(by_noa)} NoA group(s) ({', '.join(str(n) for n in by_noa)}), "
          f"{R} repeats; swim {args.duration:g} s (reward on the last {args.window:g} s, dt {args.dt:g} s); "
          f"EPHE {U} updates × {M} rollouts = {U * M} search swims per repeat; methods {', '.join(methods)}"
          + (f"; evosax {strategy_version}, {args.strategy}" if strategy_version else ""), flush=True)

    out.mkdir(parents=True, exist_ok=True)
    ledger = Ledger()
    groups, per_case = {}, {}

    def results_so_far(complete):
        summarise(per_case)
        return _clean({
            "benchmark": "optimisers", "complete": complete, "command": command, "machine": machine,
            "versions": {"jax": jax.__version__, "evosax": strategy_version},
            "settings": {k: v for k, v in vars(args).items()}, "methods": methods,
            "groups": groups, "cases": per_case, "ledger": ledger.to_dict(),
            "wall_s_total": time.perf_counter() - t_start,
        })

    for noa, group_cases in by_noa.items():
        g, res = run_group(noa, group_cases, args, ledger, log)
        groups[str(noa)] = g
        per_case.update(res)
        # after every group (a late failure keeps the groups done; --report-only redraws from it)
        results = results_so_far(complete=len(groups) == len(by_noa))
        (out / "optimisers.json").write_text(json.dumps(results, indent=1))
    write_report(results, args, out)
    print(f"wrote {out / 'optimisers.json'}, {out / 'table.md'}"
          + ("" if args.no_plot else f", {out / 'learning_curves.png'}")
          + f"; total {results['wall_s_total']:.0f} s", flush=True)
    return results


if __name__ == "__main__":
    main()
    sys.exit(0)
