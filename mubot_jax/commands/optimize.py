"""``mubot-jax optimize``: optimise one case's gait with EPHE or gradient ascent; prints the learning
curve (one line per update / gradient step) and writes the best gait as JSON.

Example::

    mubot-jax optimize --method grad --noa 4 --stiffness H --hm 3 --steps 100 --restarts 4 \\
        --seed 0 --out best.json
    mubot-jax optimize --method ephe --noa 4 --stiffness H --hm 3 --steps 40 --out best.json

``--steps`` is the number of EPHE updates (M = --rollouts rollouts each) or of gradient steps
(each evaluates the reward and gradient of every restart).  See docs/gradients.md.
"""

from __future__ import annotations

import json
import math
import os
import sys

from ..cli import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "optimize",
        help="optimise a gait (EPHE or gradient ascent) and write the best one as JSON",
        description="Optimise the gait of one case (NoA, stiffness, HM) with EPHE (paper settings: 50 rollouts, "
                    "best 25) or with gradient ascent (optax, several restarts vmapped) through the differentiable "
                    "simulator. Prints one line per update/step and writes the best gait to --out.",
    )
    p.add_argument("--method", choices=("ephe", "grad"), default="grad", help="optimiser (default grad)")
    p.add_argument("--noa", type=int, default=4, help="number of actuators NoA >= 1 (default 4)")
    p.add_argument("--stiffness", default="H", help="H, M, L or K̂b in N·mm/rad (default H)")
    p.add_argument("--hm", default="HM-3", help="hydrodynamic model 1-4 or HM-1..HM-4 (default HM-3)")
    p.add_argument("--steps", type=int, default=None,
                   help="EPHE updates (default 40) or gradient steps (default 100)")
    p.add_argument("--restarts", type=int, default=None,
                   help="independent searches / gradient restarts (default 1 for ephe, 4 for grad)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--duration", type=float, default=6.0, help="swim length, s (default 6)")
    p.add_argument("--window", type=float, default=2.0, help="reward window at the end, s (default 2)")
    p.add_argument("--dt", type=float, default=4e-3, help="time step, s (default 0.004)")
    g = p.add_argument_group("gradient ascent (--method grad)")
    g.add_argument("--optimizer", default="adam", help="optax optimiser: adam (default), sgd, lion, adamw, rmsprop, adabelief")
    g.add_argument("--lr", type=float, default=0.05, help="learning rate in the unbounded space (default 0.05)")
    g.add_argument("--clip", type=float, default=None, help="clip the raw gradient's global norm (default off)")
    g.add_argument("--checkpoint", choices=("adjoint", "chunks", "none"), default="adjoint",
                   help="how reverse mode runs: adjoint (batched discrete adjoint, stores the states; default), "
                        "chunks (√N checkpointing) or none (stores every step)")
    e = p.add_argument_group("EPHE (--method ephe)")
    e.add_argument("--rollouts", type=int, default=50, help="rollouts per update M (default 50)")
    e.add_argument("--elite", type=int, default=None, help="best rollouts used K (default M/2)")
    p.add_argument("--out", default=None, metavar="BEST.json", help="write the best gait and the curve here")
    p.set_defaults(func=run)


def _check(args):
    if args.noa is None or args.noa < 1:
        raise UsageError(f"--noa must be an integer >= 1, got {args.noa!r}")
    if args.steps is not None and args.steps < (1 if args.method == "ephe" else 0):
        raise UsageError(f"--steps must be >= {1 if args.method == 'ephe' else 0}, got {args.steps}")
    if args.restarts is not None and args.restarts < 1:
        raise UsageError(f"--restarts must be >= 1, got {args.restarts}")
    for name in ("duration", "window", "dt", "lr"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{name} must be a finite number > 0, got {v!r}")
    if args.clip is not None and not (math.isfinite(args.clip) and args.clip > 0):
        raise UsageError(f"--clip must be a finite number > 0, got {args.clip!r}")
    if args.out is not None:
        if os.path.splitext(args.out)[1].lower() != ".json":
            raise UsageError(f"--out must end in .json, got {args.out!r}")
        parent = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(parent):
            raise UsageError(f"--out: folder {parent!r} does not exist")
    from ..gradients import OPTIMIZERS

    if args.optimizer.lower() not in OPTIMIZERS:
        raise UsageError(f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {args.optimizer!r}")


def run(args) -> int:
    _check(args)
    from . import _common

    stiffness = _common.parse_stiffness(args.stiffness)
    key = str(args.hm).strip().upper()
    hm = key if key.startswith("HM-") else "HM-" + key

    import jax
    import mubot_jax as mj
    from .. import ephe, gradients

    if hm not in mj.HYDRO_PRESETS:
        raise UsageError(f"--hm must be one of 1-4 or {', '.join(mj.HYDRO_PRESETS)}, got {args.hm!r}")
    model = mj.make_model(noa=args.noa, stiffness=stiffness, hm=hm)
    options = mj.SimOptions(dt=args.dt, duration=args.duration, window=args.window)
    key = jax.random.PRNGKey(args.seed)
    bl = float(model.body_length)
    print(f"optimize: method {args.method}, NoA {args.noa}, stiffness {args.stiffness}, {hm}, "
          f"{args.duration:g} s swims (reward on the last {args.window:g} s), seed {args.seed}")
    sys.stdout.flush()

    if args.method == "ephe":
        steps = 40 if args.steps is None else args.steps
        restarts = 1 if args.restarts is None else args.restarts
        elite = args.elite if args.elite is not None else max(1, args.rollouts // 2)
        config = ephe.EPHEConfig(noa=args.noa, rollouts=args.rollouts, elite=elite)

        def cb(u, mx, best):
            print(f"update {u + 1:4d}  sims {(u + 1) * restarts * config.rollouts:6d}  "
                  f"max {100 * float(mx.max()):8.3f} cm/s  best {100 * best:8.3f} cm/s", flush=True)

        res = gradients.optimize_gait_ephe(model, options, key, restarts=restarts, updates=steps,
                                           config=config, callback=cb)
        curve = res.best_curve
        extra = {"rollouts": config.rollouts, "elite": config.elite, "updates": steps}
    else:
        steps = 100 if args.steps is None else args.steps
        restarts = 4 if args.restarts is None else args.restarts

        def cb(s, v, best):
            vals = " ".join(f"{100 * float(x):7.3f}" for x in v)
            print(f"step {s:4d}  rewards [{vals}] cm/s  best {100 * best:8.3f} cm/s", flush=True)

        res = gradients.optimize_gait(model, options, key, restarts=restarts, steps=steps,
                                      optimizer=args.optimizer, learning_rate=args.lr, clip=args.clip,
                                      checkpoint=args.checkpoint, callback=cb)
        curve = res.best_curve
        extra = {"optimizer": args.optimizer.lower(), "learning_rate": args.lr, "clip": args.clip,
                 "steps": steps, "n_nan_gradients": res.n_nan, "checkpoint": args.checkpoint}

    best = res.best_reward
    print(f"best: {100 * best:.3f} cm/s = {best / bl:.4f} BL/s")
    gd = gradients.gait_dict(res.best_gait)
    print(f"best gait: f {gd['frequency']:.3f} Hz, e [{', '.join(f'{a:.3f}' for a in gd['amplitude'])}] V, "
          f"Ψ [{', '.join(f'{p:.3f}' for p in gd['phase'])}] cycles")
    if args.out is not None:
        doc = {
            "method": args.method, "noa": args.noa, "stiffness": str(args.stiffness), "hm": hm,
            "seed": args.seed, "restarts": restarts, "duration": args.duration, "window": args.window,
            "dt": args.dt, "best_reward_m_s": best, "best_reward_bl_s": best / bl, "gait": gd,
            "best_curve_m_s": [float(x) for x in curve], **extra,
        }
        with open(args.out, "w") as f:
            json.dump(doc, f, indent=2)
        print(f"wrote {args.out}")
    if not math.isfinite(best):
        print("mubot-jax optimize: error: no finite reward was found", file=sys.stderr)
        return 1
    return 0
