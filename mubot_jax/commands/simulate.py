"""``mubot-jax simulate``: one swim; prints the forward speed (cm/s, BL/s) and optionally saves it.

Example::

    mubot-jax simulate --noa 4 --stiffness H --hm 3 --amplitude 2.4 --phase 0.75,0.5,0.25 \\
        --frequency 2 --out swim.npz
"""

from __future__ import annotations

import math
import sys

from .arguments import check_out_path, path_type
from .swim_args import add_model_gait_args, build, describe, speed_line
from ..trajectory_file import save_npz


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one swim and print its speed",
        description="Simulate one swim of the μBot and print the paper's reward (forward speed of the "
                    "centre of mass over the last --window seconds) in cm/s and BL/s.",
    )
    add_model_gait_args(p)
    p.add_argument("--out", default=None, metavar="FILE.npz", type=path_type,
                   help="write t, q, qd, com, points and the model/gait metadata to this .npz file")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.out is not None:
        check_out_path(args.out, (".npz",))
    model, gait, options, labels = build(args)
    for line in describe(model, gait, options, labels):
        print(line)
    sys.stdout.flush()

    from ..physics import rollout
    from ..physics.diagnostics import link_geometry

    speed = float(rollout.reward(model, gait, options=options))
    body_length = float(model.body_length)
    print(speed_line(speed, body_length))
    if args.out is not None:
        traj = rollout.simulate(model, gait, options=options)
        points = link_geometry(model, traj)
        save_npz(args.out, model, gait, options, labels, traj, points, speed)
        print(f"wrote {args.out}")
    if not math.isfinite(speed):
        print("mubot-jax simulate: error: the simulation diverged (speed is not finite); "
              "try a smaller --dt", file=sys.stderr)
        return 1
    return 0
