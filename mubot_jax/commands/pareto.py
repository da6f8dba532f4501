"""``mubot-jax pareto``: the speed–cost Pareto front of one case — one EPHE search per power weight
(J = U − w·P̄_el, docs/model.md §8), all searching together; writes ``pareto.json`` and
``pareto.png`` (speed against cost of transport, the front highlighted) into ``--out``.

Example::

    mubot-jax pareto --noa 4 --stiffness H --hm 3 --weights 0,0.02,0.05,0.1 --updates 15 --out front/
"""

from __future__ import annotations

import math
import os
import sys

from .arguments import path_type, power_weights_type
from .result_warnings import print_other_process_done
from .study_args import add_protocol_args, protocol_from_args
from .swim_args import add_model_args, build_model
from .work import check_work


def register(subparsers) -> None:
    from .. import defaults as d
    from ..study.settings import PARETO_PROTOCOL

    p = subparsers.add_parser(
        "pareto",
        help="speed against cost of transport: EPHE for a list of power weights on one case",
        description="Run one small EPHE search per power weight w ((m/s)/W; J = U − w·P̄_el, P̄_el the mean "
                    "electrical power over the reward window) on one case, all in one batch per update, and "
                    "write each weight's speed, power and cost of transport, the non-dominated subset "
                    "(pareto.json) and a figure (pareto.png).",
    )
    add_model_args(p)
    add_protocol_args(p, PARETO_PROTOCOL, repeats=False, refine=False)
    p.add_argument("--weights", type=power_weights_type, default=list(d.PARETO_WEIGHTS),
                   help=f"power weights w, (m/s)/W, comma list of numbers in 0..{d.MAX_POWER_WEIGHT:g} "
                        f"(default {','.join(f'{w:g}' for w in d.PARETO_WEIGHTS)})")
    p.add_argument("--cost", choices=("cost_of_transport", "electrical_power_W", "energy_per_metre_J_m"),
                   default="cost_of_transport", help="the cost the front minimises (default cost_of_transport)")
    p.add_argument("--out", required=True, metavar="FOLDER", type=path_type,
                   help="folder for pareto.json and pareto.png (created if missing)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..io import atomic_write_json, ensure_folder, save_figure
    from ..provenance import software
    from ..study.settings import PARETO_PROTOCOL

    weights = list(args.weights)
    protocol = protocol_from_args(args, PARETO_PROTOCOL)
    # two kernels (speed, power) per update over every weight's rollouts
    check_work("this Pareto run", 2 * len(weights) * protocol.rollouts * protocol.updates, protocol.n_steps,
               memory_bytes=2 * len(weights) * protocol.rollouts * 4096.0)

    import jax
    import numpy as np

    from ..presentation.pareto_figure import pareto_figure
    from ..study.engine import update_bar
    from ..study.pareto import pareto_front

    model, labels = build_model(args)
    config, options = protocol.ephe_config(model.noa), protocol.options()
    # the folder is made and probed for writing once the arguments are checked, before any compile,
    # as sweep and explore make theirs: a --out under a file, in an unwritable folder or under /proc
    # is refused in one line at once, not after the whole front has been searched
    from .. import distributed

    writer = distributed.is_writer()  # a multi-process front: every process searches, process 0 writes
    distributed.check_same_settings("pareto settings", repr((model, list(weights), protocol, args.cost)))
    out = ensure_folder(args.out) if writer else args.out
    hm = labels["hm"] or "custom"
    print(f"pareto: NoA {model.noa}, stiffness {labels['stiffness']}, {hm}, {len(weights)} weights × "
          f"{protocol.updates} updates × {protocol.rollouts} rollouts, seed {protocol.seed}", flush=True)
    with update_bar(protocol.updates, desc="EPHE updates (all weights)", log=sys.stderr,
                    enabled=writer and not args.no_progress) as bar, distributed.across_processes():

        def progress(done, total, best_m_s):
            if bar is not None:
                bar.update(done - bar.n)
                if np.isfinite(best_m_s).any():
                    bar.set_postfix_str(f"fastest so far {100 * np.nanmax(best_m_s):.2f} cm/s")

        res = pareto_front(model, weights, options, jax.random.PRNGKey(protocol.seed), updates=protocol.updates,
                           config=config, cost=args.cost, callback=progress)
    if not writer:
        return print_other_process_done("pareto", out)
    print(f"{'w (m/s)/W':>10} {'U cm/s':>8} {'P_el mW':>8} {'J/m':>8} {'CoT':>8}  front")
    for i, w in enumerate(res.weights):
        print(f"{w:10.4g} {100 * res.speed_m_s[i]:8.3f} {1e3 * res.electrical_power_W[i]:8.2f} "
              f"{res.energy_per_metre_J_m[i]:8.3f} {res.cost_of_transport[i]:8.3f}  {'*' if res.front[i] else ''}")
    doc = {"noa": model.noa, "stiffness": labels["stiffness"], "hm": labels["hm"], "seed": protocol.seed,
           "updates": protocol.updates, "rollouts": protocol.rollouts, "elite": protocol.elite,
           "duration": protocol.duration, "window": protocol.window, "dt": protocol.dt, **res.to_dict(),
           "software": software()}
    atomic_write_json(os.path.join(out, "pareto.json"), doc)
    save_figure(pareto_figure(res, title=f"Pareto front, NoA {model.noa} {hm} {labels['stiffness']}: "
                                         "one EPHE search per power weight w ((m/s)/W)"),
                os.path.join(out, "pareto.png"))
    print(f"wrote {os.path.join(out, 'pareto.json')} and pareto.png")
    return 0 if any(math.isfinite(float(x)) for x in res.speed_m_s) else 1
