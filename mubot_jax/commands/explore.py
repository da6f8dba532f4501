"""``mubot-jax explore``: EPHE-optimised gaits over a grid of design, fluid and drive parameters."""

from __future__ import annotations

import argparse
import sys

from . import UsageError
from .arguments import path_type
from .result_warnings import print_other_process_done, print_result_warnings
from .study_args import add_model_option_args, add_protocol_args, model_options_from_args, protocol_from_args
from .work import check_work

DEFAULT_OUT = "results/explore"
QUICK_OUT = "results/explore_quick"


def _axis_type(text):
    """``--grid`` checks each axis as it is parsed (before JAX loads); kept as the text it was."""
    from ..study.grid import parse_axis

    try:
        parse_axis(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def register(subparsers):
    from ..study.grid import DEFAULT_GRID_SPECS, FIXED, PARAMETERS, PRESETS

    names = "\n".join(f"  {n:<11} {what}" + (f" [{unit}]" if unit else "") for n, (what, unit, *_rest) in PARAMETERS.items())
    fixed = ", ".join(f"{n}={'protocol cap' if v is None and n == 'cap' else 'hm' if v is None else v}"
                      for n, v in FIXED.items())
    p = subparsers.add_parser(
        "explore",
        help="EPHE gait optimisation over a grid of parameters (default: the dense stiffness study)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Optimise the gait of every point of a grid with EPHE (the paper's protocol unless changed), "
        "all points of one NoA in one batched call per update; resumable (rerun the same command), a folder "
        "made with other settings is refused. Writes results.csv (one row per point and repeat), results.json, "
        "summary.md and figures. Default grid: " + " ".join(DEFAULT_GRID_SPECS) + " (K̂b from 0.25 to 2 × "
        "Table I's H; L, M, H among the values).",
        epilog="grid parameters (--grid NAME=VALUES; VALUES a list a,b,c, a range start:stop:count, or "
        "start:stop:count:log):\n" + names + f"\nparameters that are not axes: {fixed}\n"
        "examples:\n  mubot-jax explore --grid noa=4 --grid stiffness=0.02:0.12:6 --grid fin_ratio=1:8:4\n"
        "  mubot-jax explore --preset sweep      # Table I as a grid: the sweep's numbers",
    )
    p.add_argument("--grid", action="append", metavar="NAME=VALUES", default=None, type=_axis_type,
                   help="one axis of the grid (repeatable); with any --grid the grid is exactly the axes given")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="a predefined grid: stiffness (the default study), sweep (Table I's 36 cases), quick "
                   "(a < 1 min smoke run, with a small protocol)")
    p.add_argument("--quick", action="store_true", help="same as --preset quick")
    add_model_option_args(p)
    add_protocol_args(p)
    p.add_argument("--out", default=None, type=path_type,
                   help=f"results folder (default {DEFAULT_OUT}; {QUICK_OUT} with --quick)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stop-after-updates", type=int, default=None, help=argparse.SUPPRESS)  # test hook
    p.set_defaults(func=run)


def grid_from_args(args) -> tuple:
    """The grid the arguments ask for, parsed and checked (no JAX): ``(specs, preset)``."""
    from ..study.grid import PRESETS, parse_grid

    preset = "quick" if args.quick else args.preset
    if args.quick and args.preset not in (None, "quick"):
        raise UsageError("--quick and --preset choose different grids; give one")
    if args.grid and preset is not None:
        raise UsageError("--grid and --preset both give the grid; give one")
    specs = tuple(args.grid) if args.grid else PRESETS[preset or "stiffness"]
    try:
        grid = parse_grid(specs)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return grid, preset


def protocol_of_args(args, preset):
    """The search protocol of the arguments (the quick one with ``--preset quick``), no JAX."""
    from ..study.settings import SearchProtocol

    return protocol_from_args(args, SearchProtocol.quick() if preset == "quick" else SearchProtocol())


def _check_size(grid, protocol) -> None:
    """Refuse, before JAX loads, a study this machine cannot finish or hold (the estimate said)."""
    from ..study.grid import grid_size

    points = grid_size(grid)
    per_group = points // len(dict(grid).get("noa", (4,)))
    check_work(f"this study ({points} points)", protocol.swims(points), protocol.n_steps,
               memory_bytes=per_group * protocol.repeats * protocol.rollouts * 4096.0)


def settings_from_args(args, grid, preset):
    """The :class:`~mubot_jax.study.explore.ExploreSettings` of the arguments (``grid``, ``preset``:
    :func:`grid_from_args`'s)."""
    from ..study.explore import ExploreSettings

    return ExploreSettings(grid=grid, protocol=protocol_of_args(args, preset),
                           model_options=model_options_from_args(args))


def run(args) -> int:
    grid, preset = grid_from_args(args)  # checked before JAX loads
    _check_size(grid, protocol_of_args(args, preset))
    if args.stop_after_updates is not None and args.stop_after_updates < 0:
        raise UsageError("--stop-after-updates must be >= 0")
    from ..study.explore import run_explore

    settings = settings_from_args(args, grid, preset)
    if args.out is None:
        args.out = QUICK_OUT if preset == "quick" else DEFAULT_OUT
    res = run_explore(settings, args.out, progress=not args.no_progress, stop_after_updates=args.stop_after_updates)
    if not res["complete"]:
        print(f"explore stopped after {res['rollouts']} rollouts; rerun the same command to continue")
        return 3
    if res.get("writer") is False:
        return print_other_process_done("explore", args.out)
    return report_explore(res, settings, args.out)


def report_explore(res: dict, settings, out, command: str = "explore") -> int:
    """The end of a finished explore study (also of ``merge``): figures, summary.md (its head
    printed) and the closing warnings; exit status 1 when no point has a result."""
    from pathlib import Path

    from ..io import atomic_write_bytes
    from ..presentation.explore_figures import summary_markdown, write_figures

    if len(res["no_result"]) == res["points"]:
        print(f"mubot-jax {command}: error: none of the {res['points']} points has a valid result (every rollout "
              f"diverged or was invalid; try a smaller --dt or a lower --amplitude-max); see {out}/results.csv",
              file=sys.stderr)
        return 1
    records = res["records"]
    figures = write_figures(out, records, settings.grid)
    text = summary_markdown(records, settings.grid, settings)
    atomic_write_bytes(Path(out) / "summary.md", text.encode())
    print("\n".join(text.splitlines()[:5]))
    print(f"results: {out}/results.csv, {out}/summary.md, figures: " + ", ".join(f"{out}/figures/{f}" for f in figures))
    print_result_warnings(res, "points", res["points"], settings)
    return 0
