"""``mubot-jax optimize``: optimise one case's gait with EPHE or gradient ascent; prints the learning
curve (one line per update / gradient step) and writes the best gait as JSON.

Example::

    mubot-jax optimize --method grad --noa 4 --stiffness H --hm 3 --steps 100 --restarts 4 \\
        --seed 0 --out best.json
    mubot-jax optimize --method ephe --noa 4 --stiffness H --hm 3 --updates 40 --out best.json
    mubot-jax optimize --codesign joint_stiffness,fin_stiffness_ratio \\
        --design-bounds joint_stiffness=0.00025:0.002 --design-bounds fin_stiffness_ratio=1:8 \\
        --noa 4 --hm 4 --steps 60 --restarts 8 --out codesign.json

``--updates`` is the number of EPHE updates (M = --rollouts rollouts each; the word sweep and
explore use), ``--steps`` the number of gradient steps (each evaluates the reward and gradient of
every restart).  See docs/gradients.md.  ``--codesign``
moves design fields of the robot with the gait, each restart its own design (gradient ascent only;
docs/codesign.md).

``--objective power-weighted --power-weight 0.05`` maximises U − w·P̄_el instead of the speed U
(``power-budget`` penalises only the power above ``--power-budget``; docs/model.md §8); the best
gait's speed, electrical power and cost of transport are then printed and written too.
"""

from __future__ import annotations

import argparse
import math
import sys

from ..defaults import default_elite
from . import UsageError
from .arguments import check_out_path, path_type, positive_int_type, seed_type
from .objective_args import add_objective_args, objective_from_args
from .study_args import add_bounds_args, bounds_from_args
from .swim_args import add_integration_args, add_model_args, build_model, build_options
from .work import check_work


def register(subparsers) -> None:
    from .. import defaults as d

    p = subparsers.add_parser(
        "optimize",
        help="optimise a gait (EPHE or gradient ascent) and write the best one as JSON",
        description="Optimise the gait of one case (NoA, stiffness, HM) with EPHE (paper settings: 50 rollouts, "
                    "best 25) or with gradient ascent (optax, several restarts vmapped) through the differentiable "
                    "simulator. Prints one line per update/step and writes the best gait to --out.",
    )
    p.add_argument("--method", choices=("ephe", "grad"), default="grad", help="optimiser (default grad)")
    add_model_args(p)
    add_integration_args(p, save_every=False)
    add_objective_args(p)
    b = p.add_argument_group("gait bounds (both methods)")
    add_bounds_args(b)
    p.add_argument("--updates", type=positive_int_type, default=None,
                   help=f"EPHE updates, --method ephe (default {d.DEFAULT_UPDATES}; as in sweep and explore)")
    p.add_argument("--steps", type=positive_int_type, default=None,
                   help=f"gradient steps, --method grad and --codesign (default {d.DEFAULT_STEPS})")
    p.add_argument("--restarts", type=positive_int_type, default=None,
                   help=f"independent searches / gradient restarts (default {d.EPHE_RESTARTS} for ephe, "
                        f"{d.GRAD_RESTARTS} for grad)")
    p.add_argument("--seed", type=seed_type, default=0, help="PRNG seed, 0..4294967295 (default 0)")
    g = p.add_argument_group("gradient ascent (--method grad)")
    g.add_argument("--optimizer", default="adam", help=f"optax optimiser: {', '.join(d.OPTIMIZERS)} (default adam)")
    g.add_argument("--lr", type=float, default=d.DEFAULT_LEARNING_RATE,
                   help=f"learning rate in the unbounded space (default {d.DEFAULT_LEARNING_RATE:g})")
    g.add_argument("--clip", type=float, default=None, help="clip the raw gradient's global norm (default off)")
    g.add_argument("--checkpoint", choices=("adjoint", "chunks", "none"), default="adjoint",
                   help="how reverse mode runs: adjoint (batched discrete adjoint, stores the states; default), "
                        "chunks (√N checkpointing) or none (stores every step)")
    c = p.add_argument_group("stiffness–gait co-design (gradient ascent; docs/codesign.md)")
    units = "; ".join(f"{n} {d.DESIGN_UNITS[n]}, default {lo:g}:{hi:g}" for n, (lo, hi) in d.DEFAULT_DESIGN_BOUNDS.items())
    c.add_argument("--codesign", type=_codesign_type, default=None, metavar="FIELD[,FIELD…]",
                   help=f"co-design these fields with the gait, each restart its own design: a comma list of "
                        f"{', '.join(d.DESIGN_FIELDS)} (default off; K̃b is held when AR moves)")
    c.add_argument("--design-bounds", type=_bound_type, action="append", default=None, metavar="FIELD=LO:HI",
                   help=f"bounds of a co-designed field, 0 < LO < HI, repeatable ({units})")
    c.add_argument("--design-lr", type=float, default=None,
                   help="learning rate of the design's unbounded coordinates (default: --lr)")
    e = p.add_argument_group("EPHE (--method ephe)")
    e.add_argument("--rollouts", type=positive_int_type, default=d.DEFAULT_ROLLOUTS,
                   help=f"rollouts per update M (default {d.DEFAULT_ROLLOUTS})")
    e.add_argument("--elite", type=positive_int_type, default=None, help="best rollouts used K, 1..M (default M/2)")
    p.add_argument("--out", default=None, metavar="BEST.json", type=path_type,
                   help="write the best gait and the curve here")
    p.set_defaults(func=run, check_args=check_args)


def _codesign_type(text):
    from .. import defaults as d

    try:
        return d.check_design_names(n for n in text.split(",") if n.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bound_type(text):
    from .. import defaults as d

    try:
        return d.parse_design_bound(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _iterations(args) -> None:
    """One word per kind of iteration, as sweep and explore say it: ``--updates`` counts EPHE
    updates, ``--steps`` gradient steps.  ``--steps`` with ``--method ephe`` (this command's old
    spelling) is still read as ``--updates``, with a warning."""
    ephe_run = args.method == "ephe" and args.codesign is None
    if not ephe_run and args.updates is not None:
        raise UsageError("--updates counts EPHE updates (--method ephe); gradient ascent takes --steps")
    if ephe_run and args.steps is not None:
        if args.updates is not None:
            raise UsageError("--method ephe counts EPHE updates with --updates; drop --steps")
        print("mubot-jax optimize: warning: --steps with --method ephe is read as --updates, the word sweep and "
              "explore use; write --updates (--steps will mean gradient steps only)", file=sys.stderr)
        args.updates, args.steps = args.steps, None


def check_args(args) -> None:
    """Checks across flags, run by the CLI after parsing and before JAX loads (one line, exit 2)."""
    _iterations(args)
    if args.codesign is None:
        if args.design_bounds or args.design_lr is not None:
            raise UsageError("--design-bounds and --design-lr need --codesign FIELD[,FIELD…]")
        return
    if args.method != "grad":
        raise UsageError("--codesign runs gradient ascent; drop --method ephe")
    if args.objective != "speed":
        # co-design maximises the speed; a power objective would be ignored, so it is refused
        raise UsageError(f"--codesign maximises the speed; --objective {args.objective} is for the gait-only "
                         "optimisers (drop --codesign or --objective)")
    named = [b[0] for b in args.design_bounds or ()]
    twice = sorted({n for n in named if named.count(n) > 1})
    if twice:
        raise UsageError(f"--design-bounds gives {', '.join(twice)} twice")
    extra = [n for n in named if n not in args.codesign]
    if extra:
        raise UsageError(f"--design-bounds {', '.join(extra)}: not co-designed (--codesign {','.join(args.codesign)})")
    if args.design_lr is not None and not (math.isfinite(args.design_lr) and args.design_lr > 0):
        raise UsageError(f"--design-lr must be a finite number > 0, got {args.design_lr!r}")


def _check_work(args) -> None:
    """Refuse, before compiling, a run this machine cannot finish (time or memory), and a drive the
    step cannot resolve."""
    from ..optimise import ephe, gradient_ascent as ga, policy_search as ps
    from ..physics.integrate import check_resolution

    options = build_options(args)
    noa, n = args.noa, options.n_steps
    band = bounds_from_args(args)
    check_resolution(band.get("frequency_max", ephe.FREQUENCY_MAX), options.dt, "the top of --frequency-band")
    if args.method == "ephe":
        steps = ps.DEFAULT_UPDATES if args.updates is None else args.updates
        restarts = ps.DEFAULT_RESTARTS if args.restarts is None else args.restarts
        batch = restarts * args.rollouts
        # one update holds every rollout's state, model and gait on the device (a few kB each)
        check_work("this EPHE run", batch * steps, n, memory_bytes=batch * 4096.0)
    else:
        steps = ga.DEFAULT_STEPS if args.steps is None else args.steps
        restarts = ga.DEFAULT_RESTARTS if args.restarts is None else args.restarts
        # reverse mode stores every step's state of every restart (2·(NoA+4) floats), and costs about
        # three forward swims per gradient
        check_work("this gradient ascent", 3 * restarts * (steps + 1), n,
                         memory_bytes=restarts * n * 2 * (noa + 4) * 8.0 * 2)


def run(args) -> int:
    if args.out is not None:
        check_out_path(args.out, (".json",))
    objective_fields = objective_from_args(args)  # before JAX: a flag that does not fit is one line
    _check_work(args)

    import jax

    from ..optimise import ephe, gradient_ascent as ga, policy_search as ps
    from ..physics.adjoint import reverse_mode
    from ..physics.gait import gait_to_dict
    from ..physics.model import model_to_dict
    from ..physics.rollout import Objective

    model, labels = build_model(args)
    options = build_options(args)
    objective = Objective(**objective_fields)
    key = jax.random.PRNGKey(args.seed)
    bl = float(model.body_length)
    hm = labels["hm"] or "custom"
    method = "codesign" if args.codesign is not None else args.method
    print(f"optimize: method {method}, NoA {model.noa}, stiffness {labels['stiffness']}, {hm}, "
          f"{args.duration:g} s swims (reward on the last {args.window:g} s), seed {args.seed}")
    unit = "cm/s"
    if objective.needs_power:
        cost = (f"{objective.weight:g} (m/s)/W × P̄_el" if objective.kind == "power-weighted" else
                f"{objective.weight:g} (m/s)/W × max(0, P̄_el − {objective.budget:g} W)")
        print(f"objective: {objective.kind}, J = U − {cost} (printed in cm/s)")
        unit = "cm/s of J"
    sys.stdout.flush()

    bounds = bounds_from_args(args)
    if args.codesign is not None:
        return _run_codesign(args, model, labels, options, key, bounds)
    if args.method == "ephe":
        steps = ps.DEFAULT_UPDATES if args.updates is None else args.updates
        restarts = ps.DEFAULT_RESTARTS if args.restarts is None else args.restarts
        elite = args.elite if args.elite is not None else default_elite(args.rollouts)
        config = ephe.EPHEConfig(noa=model.noa, rollouts=args.rollouts, elite=elite, **bounds)

        def cb(u, mx, best):
            print(f"update {u + 1:4d}  sims {(u + 1) * restarts * config.rollouts:6d}  "
                  f"max {100 * float(mx.max()):8.3f} {unit}  best {100 * best:8.3f} {unit}", flush=True)

        res = ps.optimize_gait_ephe(model, options, key, restarts=restarts, updates=steps, config=config,
                                    objective=objective, callback=cb)
        extra = {"rollouts": config.rollouts, "elite": config.elite, "updates": steps}
    else:
        steps = ga.DEFAULT_STEPS if args.steps is None else args.steps
        restarts = ga.DEFAULT_RESTARTS if args.restarts is None else args.restarts
        config = ephe.EPHEConfig(noa=model.noa, **bounds)

        def cb(s, v, best):
            vals = " ".join(f"{100 * float(x):7.3f}" for x in v)
            print(f"step {s:4d}  rewards [{vals}] {unit}  best {100 * best:8.3f} {unit}", flush=True)

        res = ga.optimize_gait(model, options, key, restarts=restarts, steps=steps, optimizer=args.optimizer,
                            learning_rate=args.lr, clip=args.clip, config=config,
                            reverse=reverse_mode(args.checkpoint), objective=objective, callback=cb)
        extra = {"optimizer": args.optimizer.lower(), "learning_rate": args.lr, "clip": args.clip,
                 "steps": steps, "n_nan_gradients": res.n_nan, "checkpoint": args.checkpoint}

    best = res.best_reward
    gd = gait_to_dict(res.best_gait)
    efficiency = {}
    if objective.needs_power:
        print(f"best: J = {100 * best:.3f} cm/s")
        if math.isfinite(best):
            # the best gait's own speed and power: one re-simulated swim (docs/model.md §8)
            from ..study.analysis import analyze

            a = analyze(model, res.best_gait, options)
            efficiency = {k: a.get(k) for k in ("speed_sim_m_s", "electrical_power_W", "energy_per_metre_J_m",
                                                "cost_of_transport", "mechanical_efficiency")}
            if not a.get("diverged"):
                # U of the re-simulated trajectory (docs/model.md §8), which can differ from the reward's
                # in its heading average in a short, yawing swim
                print(f"best gait, re-simulated: U {100 * a['speed_sim_m_s']:.3f} cm/s = "
                      f"{a['speed_sim_m_s'] / bl:.4f} BL/s, P̄_el {a['electrical_power_W']:.4g} W, "
                      f"cost of transport {a['cost_of_transport']:.4g}")
    else:
        print(f"best: {100 * best:.3f} cm/s = {best / bl:.4f} BL/s")
    print(f"best gait: f {gd['frequency_Hz']:.3f} Hz, e [{', '.join(f'{a:.3f}' for a in gd['amplitude_V'])}] V, "
          f"Ψ [{', '.join(f'{p:.3f}' for p in gd['phase_cycles'])}] cycles")
    doc = None
    if args.out is not None:
        doc = {
            "method": args.method, "noa": model.noa, "stiffness": labels["stiffness"], "hm": labels["hm"],
            "model": model_to_dict(model),  # the whole robot: 'simulate --gait' rebuilds exactly this one
            "ca": float(model.ca), "cp": float(model.cp), "ar": float(model.aspect_ratio), "cf": float(model.cf),
            "cd": float(model.cd), "resistance": float(model.resistance),
            "amplitude_max": config.amplitude_max, "frequency_band": [config.frequency_min, config.frequency_max],
            "seed": args.seed, "restarts": restarts, "duration": args.duration, "window": args.window,
            "dt": args.dt, "best_reward_m_s": best, "best_reward_bl_s": best / bl, "gait": gd,
            "best_curve_m_s": [float(x) for x in res.best_curve], **extra,
        }
        if objective.needs_power:  # the speed objective's file keeps its old fields only
            doc["objective"] = objective_fields
            doc["efficiency"] = efficiency
    return _finish(args.out, doc, best)


def _finish(out, doc, best) -> int:
    """Write the run's JSON (when ``--out`` was given) and the exit code: 1 when no finite reward
    was found."""
    if out is not None:
        from ..io import atomic_write_json

        atomic_write_json(out, doc)
        print(f"wrote {out}")
    if not math.isfinite(best):
        print("mubot-jax optimize: error: no finite reward was found", file=sys.stderr)
        return 1
    return 0


def _run_codesign(args, model, labels, options, key, bounds) -> int:
    from ..optimise import codesign as cd, ephe
    from ..physics.adjoint import reverse_mode
    from ..physics.gait import gait_to_dict
    from ..physics.model import model_to_dict

    steps = cd.DEFAULT_STEPS if args.steps is None else args.steps
    restarts = cd.DEFAULT_RESTARTS if args.restarts is None else args.restarts
    config = ephe.EPHEConfig(noa=model.noa, **bounds)
    space = cd.design_space(args.codesign, {n: (lo, hi) for n, lo, hi in args.design_bounds or ()})
    for n, (lo, hi) in space.bounds().items():
        print(f"co-design {n} in [{lo:g}, {hi:g}] {cd.DESIGN_UNITS[n]}")

    def cb(s, v, best):
        vals = " ".join(f"{100 * float(x):7.3f}" for x in v)
        print(f"step {s:4d}  swims {(s + 1) * restarts:6d}  rewards [{vals}] cm/s  best {100 * best:8.3f} cm/s",
              flush=True)

    res = cd.optimize_codesign(model, options, key, design=space.names, bounds=space.bounds(), restarts=restarts,
                               steps=steps, optimizer=args.optimizer, learning_rate=args.lr,
                               design_learning_rate=args.design_lr, clip=args.clip, config=config,
                               reverse=reverse_mode(args.checkpoint), callback=cb)
    best, bl = res.best_reward, float(res.best_model.body_length)
    print(f"best: {100 * best:.3f} cm/s = {best / bl:.4f} BL/s (restart {res.best_restart}, step {res.best_step}; "
          f"{res.n_swims} swims simulated, each a forward swim and its adjoint)")
    unit = {n: u.split(" (")[0].replace("—", "") for n, u in cd.DESIGN_UNITS.items()}  # "N·m/rad (K̃b)" → "N·m/rad"
    print("best design: " + ", ".join(f"{n} {res.best_design[n]:.4g} {unit[n]}".rstrip() for n in space.names)
          + f" (K̂b {float(res.best_model.normalized_stiffness_nmm):.4g} N·mm/rad)")
    gd = gait_to_dict(res.best_gait)
    print(f"best gait: f {gd['frequency_Hz']:.3f} Hz, e [{', '.join(f'{a:.3f}' for a in gd['amplitude_V'])}] V, "
          f"Ψ [{', '.join(f'{p:.3f}' for p in gd['phase_cycles'])}] cycles")
    doc = None
    if args.out is not None:
        doc = {
            "method": "codesign", "noa": model.noa, "stiffness": labels["stiffness"], "hm": labels["hm"],
            "model": model_to_dict(res.best_model),  # the co-designed robot, every field
            "ca": float(model.ca), "cp": float(model.cp), "cf": float(model.cf), "cd": float(model.cd),
            "resistance": float(model.resistance), "amplitude_max": config.amplitude_max,
            "frequency_band": [config.frequency_min, config.frequency_max], "seed": args.seed,
            "restarts": restarts, "steps": steps, "duration": args.duration, "window": args.window, "dt": args.dt,
            "optimizer": args.optimizer.lower(), "learning_rate": args.lr,
            "design_learning_rate": args.lr if args.design_lr is None else args.design_lr, "clip": args.clip,
            "checkpoint": args.checkpoint,
            "codesign": list(space.names), "design_units": {n: cd.DESIGN_UNITS[n] for n in cd.DESIGN_FIELDS},
            "design_bounds": {n: list(b) for n, b in space.bounds().items()},
            "design": res.best_design, "normalized_stiffness_nmm": float(res.best_model.normalized_stiffness_nmm),
            "ar": res.best_design["aspect_ratio"], "best_reward_m_s": best, "best_reward_bl_s": best / bl,
            "best_restart": res.best_restart, "best_step": res.best_step, "gait": gd,
            "best_curve_m_s": res.best_curve, "curves_m_s": res.curves,
            "design_curves": {n: res.design_curves[:, :, i] for i, n in enumerate(space.names)},
            "n_swims": res.n_swims, "n_nan_gradients": res.n_nan, "wall_s": res.wall,
        }
    return _finish(args.out, doc, best)
