"""``mubot-jax pareto``: the speed–cost Pareto front of one case — one EPHE search per power weight
(J = U − w·P̄_el, docs/model.md §8), all searching together; writes ``pareto.json`` and
``pareto.png`` (speed against cost of transport, the front highlighted) into ``--out``.

Example::

    mubot-jax pareto --noa 4 --stiffness H --hm 3 --weights 0,0.02,0.05,0.1 --updates 15 --out front/
"""

from __future__ import annotations

import math
import os

from . import UsageError, flags


def register(subparsers) -> None:
    from .. import defaults as d

    p = subparsers.add_parser(
        "pareto",
        help="speed against cost of transport: EPHE for a list of power weights on one case",
        description="Run one small EPHE search per power weight w ((m/s)/W; J = U − w·P̄_el, P̄_el the mean "
                    "electrical power over the reward window) on one case, all in one batch per update, and "
                    "write each weight's speed, power and cost of transport, the non-dominated subset "
                    "(pareto.json) and a figure (pareto.png).",
    )
    flags.add_model_args(p)
    flags.add_integration_args(p, save_every=False)
    b = p.add_argument_group("gait bounds")
    flags.add_bounds_args(b)
    p.add_argument("--weights", type=flags.power_weights_type, default=list(d.PARETO_WEIGHTS),
                   help=f"power weights w, (m/s)/W, comma list of numbers in 0..{d.MAX_POWER_WEIGHT:g} "
                        f"(default {','.join(f'{w:g}' for w in d.PARETO_WEIGHTS)})")
    p.add_argument("--cost", choices=("cost_of_transport", "electrical_power_W", "energy_per_metre_J_m"),
                   default="cost_of_transport", help="the cost the front minimises (default cost_of_transport)")
    p.add_argument("--updates", type=flags.positive_int_type, default=d.PARETO_UPDATES,
                   help=f"EPHE updates per weight (default {d.PARETO_UPDATES})")
    p.add_argument("--rollouts", type=flags.positive_int_type, default=d.PARETO_ROLLOUTS,
                   help=f"rollouts per update M (default {d.PARETO_ROLLOUTS})")
    p.add_argument("--elite", type=flags.positive_int_type, default=None, help="best rollouts used K, 1..M (default M/2)")
    p.add_argument("--seed", type=flags.seed_type, default=0, help="PRNG seed, 0..4294967295 (default 0)")
    p.add_argument("--out", required=True, metavar="FOLDER", type=flags.path_type,
                   help="folder for pareto.json and pareto.png (created if missing)")
    p.set_defaults(func=run)


def run(args) -> int:
    weights = list(args.weights)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise UsageError(f"--out: {args.out!r} is a file; give a folder")
    if args.elite is not None and args.elite > args.rollouts:
        raise UsageError(f"--elite must be in 1..--rollouts ({args.rollouts}), got {args.elite}")
    options = flags.build_options(args)
    # two kernels (speed, power) per update over every weight's rollouts
    flags.check_work("this Pareto run", 2 * len(weights) * args.rollouts * args.updates, options.n_steps,
                     memory_bytes=2 * len(weights) * args.rollouts * 4096.0)

    import jax

    from ..optimise import ephe
    from ..physics.integrate import check_resolution
    from ..study.io import atomic_write_json, ensure_folder, save_figure
    from ..study.pareto import pareto_figure, pareto_front

    bounds = flags.bounds_from_args(args)
    check_resolution(bounds.get("frequency_max", ephe.FREQUENCY_MAX), options.dt, "the top of --frequency-band")
    model, labels = flags.build_model(args)
    elite = args.elite if args.elite is not None else max(1, args.rollouts // 2)
    config = ephe.EPHEConfig(noa=model.noa, rollouts=args.rollouts, elite=elite, **bounds)
    hm = labels["hm"] or "custom"
    print(f"pareto: NoA {model.noa}, stiffness {labels['stiffness']}, {hm}, {len(weights)} weights × "
          f"{args.updates} updates × {args.rollouts} rollouts, seed {args.seed}", flush=True)
    res = pareto_front(model, weights, options, jax.random.PRNGKey(args.seed), updates=args.updates,
                       config=config, cost=args.cost)
    print(f"{'w (m/s)/W':>10} {'U cm/s':>8} {'P_el W':>8} {'J/m':>8} {'CoT':>8}  front")
    for i, w in enumerate(res.weights):
        print(f"{w:10.4g} {100 * res.speed_m_s[i]:8.3f} {res.electrical_power_W[i]:8.4f} "
              f"{res.energy_per_metre_J_m[i]:8.3f} {res.cost_of_transport[i]:8.3f}  {'*' if res.front[i] else ''}")
    out = ensure_folder(args.out)
    doc = {"noa": model.noa, "stiffness": labels["stiffness"], "hm": labels["hm"], "seed": args.seed,
           "updates": args.updates, "rollouts": config.rollouts, "elite": config.elite, "duration": args.duration,
           "window": args.window, "dt": args.dt, **res.to_dict()}
    atomic_write_json(os.path.join(out, "pareto.json"), doc)
    save_figure(pareto_figure(res, title=f"Pareto front, NoA {model.noa} {hm} {labels['stiffness']}: "
                                         "one EPHE search per power weight w ((m/s)/W)"),
                os.path.join(out, "pareto.png"))
    print(f"wrote {os.path.join(out, 'pareto.json')} and pareto.png")
    return 0 if any(math.isfinite(float(x)) for x in res.speed_m_s) else 1
