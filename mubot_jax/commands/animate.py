"""``mubot-jax animate``: render a swim (simulated now, or saved by ``simulate --out``) to GIF/MP4.

Examples::

    mubot-jax animate --noa 4 --hm 3 --duration 3 --out swim.gif
    mubot-jax simulate --noa 4 --out swim.npz && mubot-jax animate --from-npz swim.npz --out swim.mp4
"""

from __future__ import annotations

import os
import sys

from . import UsageError
from .arguments import check_out_path, path_type
from .swim_args import add_model_gait_args, build, describe, speed_line
from ..trajectory_file import load_npz


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "animate",
        help="render a swim to .gif or .mp4",
        description="Render a top view of one swim (chain, fin, centre-of-mass trail, camera following "
                    "the robot).  .gif needs only Pillow (at most 50 frames/s: a faster --fps keeps every k-th sample); "
                    ".mp4 needs ffmpeg on PATH or pip install 'mubot-jax[movie]' (imageio-ffmpeg).",
    )
    add_model_gait_args(p)
    from ..presentation.animation import FPS_RANGE, MAX_FRAME_PIXELS

    p.add_argument("--out", required=True, metavar="FILE", type=path_type, help="output file, .gif or .mp4")
    p.add_argument("--fps", type=float, default=None,
                   help=f"frames per second, {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g} (default: real time, one frame per "
                        "stored sample)")
    p.add_argument("--from-npz", default=None, metavar="FILE.npz", type=path_type,
                   help="animate a trajectory saved by 'mubot-jax simulate --out' (model/gait flags ignored)")
    p.add_argument("--dpi", type=int, default=100,
                   help=f"resolution of the 6 in × 4 in frame, 10..{MAX_FRAME_PIXELS // 6} (default 100)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..presentation.animation import check_dpi, check_fps, frame_plan, movie_writer, render, swim_title

    check_out_path(args.out, (".gif", ".mp4"))
    try:
        if args.fps is not None:
            check_fps(args.fps)
        check_dpi(args.dpi)
    except ValueError as exc:
        raise UsageError(f"--{str(exc)}") from None
    movie_writer(args.out, args.fps or 25.0)  # .mp4 without ffmpeg: fail before simulating

    if args.from_npz is not None:
        data = load_npz(args.from_npz)
        t, points, com = data["t"], data["points"], data["com"]
        frequency = float(data["frequency"])
        body_length = float(data["body_length_m"])
        speed = float(data["speed_m_s"])
        # files written before hm/stiffness_label were stored read as custom
        hm, st = (str(data[k]) if k in data else "" for k in ("hm", "stiffness_label"))
        title = swim_title(int(data["noa"]), hm, st, frequency, source=os.path.basename(args.from_npz))
        print(f"loaded {args.from_npz}: {len(t)} samples, {t[-1]:g} s")
    else:
        import numpy as np

        from ..physics import rollout
        from ..physics.diagnostics import link_geometry

        model, gait, options, labels = build(args)
        for line in describe(model, gait, options, labels):
            print(line)
        sys.stdout.flush()
        traj = rollout.simulate(model, gait, options=options)
        t, com = np.asarray(traj.t), np.asarray(traj.com)
        points = np.asarray(link_geometry(model, traj))
        speed = float(rollout.reward(model, gait, options=options))
        frequency = float(gait.frequency)
        body_length = float(model.body_length)
        title = swim_title(model.noa, labels.get("hm"), labels.get("stiffness"), frequency)
        print(speed_line(speed, body_length))
    sys.stdout.flush()
    render(t, points, com, args.out, fps=args.fps, frequency=frequency, body_length=body_length,
           title=title, speed=speed, progress=not args.no_progress, dpi=args.dpi)
    stride, fps = frame_plan(t, args.out, args.fps)
    print(f"wrote {args.out} ({len(range(0, len(t), stride))} frames at {fps:.3g} frames/s)")
    return 0
