"""``mubot-jax calibrate``: fit the voltage cap on the paper's fastest case, then the sensitivity
of the 36-case sweep to R, the cap and the frequency band (docs/calibration.md)."""

from __future__ import annotations

import argparse
import dataclasses

from . import UsageError
from .arguments import VOLTAGE_CAP_RANGE, path_type, voltage_caps_type
from .study_args import add_refine_arg


def register(subparsers):
    p = subparsers.add_parser(
        "calibrate",
        help="fit the voltage cap on the paper's fastest case; sensitivity of the sweep to R, cap, band",
        description="Step 1 (fit): the paper's EPHE protocol on NoA 6/HM-4/H for a grid of voltage caps, "
        "interpolated to the paper's 13.3 cm/s. Step 2 (sensitivity): full sweeps at the fitted cap and with "
        "R, the cap and the frequency band changed one at a time. Every run is a resumable sweep folder; "
        "writes calibration.md and calibration.json. Several full sweeps: tens of minutes.",
    )
    p.add_argument("--out", default="results/calibration", type=path_type, help="output folder (default results/calibration)")
    p.add_argument("--skip-fit", action="store_true", help="sensitivity only, around the current defaults")
    p.add_argument("--skip-sensitivity", action="store_true", help="fit only")
    p.add_argument("--grid", default=None, type=voltage_caps_type,
                   help=f"voltage caps for the fit, V, comma-separated, each in {VOLTAGE_CAP_RANGE[0]:g}.."
                   f"{VOLTAGE_CAP_RANGE[1]:g} V (default: "
                   "mubot_jax.campaign.calibration.FIT_GRID_V, 2,2.5,3,3.5,4,5)")
    p.add_argument("--quick", action="store_true", help=argparse.SUPPRESS)  # smoke test: tiny sweeps, NoA 2 fit
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_refine_arg(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..campaign.calibration import FIT_CASE, FIT_GRID_V, FIT_TARGET_CM_S, run_calibration
    from ..study.sweep import SweepSettings

    if args.skip_fit and args.skip_sensitivity:
        raise UsageError("--skip-fit and --skip-sensitivity together leave nothing to do")
    grid = FIT_GRID_V if args.grid is None else args.grid
    base, case, target = SweepSettings(), FIT_CASE, FIT_TARGET_CM_S
    if args.quick:
        base = SweepSettings(noa=(2,), stiffness=("H",), hm=("HM-2", "HM-4"), repeats=1, updates=2, rollouts=6,
                             elite=3, duration=0.6, window=0.3)
        case = (2, "H", "HM-4")
    if args.refine is not None:
        base = dataclasses.replace(base, refine=args.refine)
    res = run_calibration(base, args.out, fit=not args.skip_fit, sensitivity=not args.skip_sensitivity, grid=grid,
                          case=case, target_cm_s=target, progress=not args.no_progress)
    fit = res["fit"]
    if fit is not None:
        if fit["amplitude_max_V"] is None:
            print(f"fit: the grid {list(grid)} V does not bracket {fit['target_cm_s']} cm/s for {fit['case']}; "
                  "widen --grid (sensitivity ran around the default cap)")
        else:
            print(f"fit: e_max = {fit['amplitude_max_V']} V for {fit['case']} at {fit['target_cm_s']} cm/s")
    print(f"wrote {args.out}/calibration.md and calibration.json")
    return 0
