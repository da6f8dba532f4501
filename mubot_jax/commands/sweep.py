"""``mubot-jax sweep``: the paper's 36-case EPHE sweep (Table I), resumable (docs/ephe.md)."""

from __future__ import annotations

import argparse
import sys

from .. import defaults as _d
from . import UsageError
from .arguments import path_type
from .result_warnings import print_other_process_done, print_result_warnings
from .study_args import add_model_option_args, add_protocol_args, model_options_from_args, protocol_from_args
from .work import check_work

DEFAULT_OUT = "results/sweep"
QUICK_OUT = "results/sweep_quick"


def _int_list(text):
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _str_list(text):
    return tuple(v.strip() for v in text.split(",") if v.strip())


def register(subparsers):
    p = subparsers.add_parser(
        "sweep",
        help="EPHE gait optimisation over the Table I cases (paper protocol by default)",
        description="Optimise gaits with EPHE for NoA × stiffness × HM cases. Default: the paper's 36 cases, "
        "3 repeats, 40 updates × 50 rollouts (best 25), 6 s swims, reward on the last 2 s. "
        "Rerunning the same command continues an interrupted run; a folder made with other settings is refused. "
        "Work estimated at over a day on two cores is refused up front (docs/reliability.md).",
    )

    def show(v):
        return ",".join(str(x) for x in v)

    p.add_argument("--noa", type=_int_list, help=f"NoA values, e.g. 2,4 (default {show(_d.NOA_ORDER)})")
    p.add_argument("--stiffness", type=_str_list, help=f"stiffness presets, e.g. H,M (default {show(_d.STIFFNESS_ORDER)})")
    p.add_argument("--hm", type=_str_list, help=f"hydrodynamic models, e.g. 3,4 or HM-3,HM-4 (default {show(_d.HM_ORDER)})")
    d = p.add_argument_group("the design every case shares")
    d.add_argument("--resistance", type=float, help=f"coil resistance R, ohm (default {_d.COIL_RESISTANCE:g}, docs/calibration.md)")
    d.add_argument("--ar", type=float, help=f"segment aspect ratio AR = l/h (default {_d.PAPER_AR:g})")
    d.add_argument("--cf", type=float, help=f"friction coefficient C_f, Eq. 7 (default {_d.PAPER_CF:g})")
    d.add_argument("--cd", type=float, help=f"drag coefficient C_d, Eq. 7 (default {_d.PAPER_CD:g})")
    d.add_argument("--fin-stiffness-ratio", type=float,
                   help=f"fin-joint spring over body spring, Γ(N+1) of Eq. 12 (default {_d.FIN_STIFFNESS_RATIO:g})")
    add_model_option_args(p)
    add_protocol_args(p)
    p.add_argument("--out", default=None, type=path_type,
                   help=f"results folder (default {DEFAULT_OUT}; {QUICK_OUT} with --quick, so a smoke run never "
                   "blocks the full one)")
    p.add_argument("--quick", action="store_true",
                   help="smoke preset (< 1 min): NoA 2, H, HM-3/HM-4, 2 repeats, 2 updates × 8 rollouts, 1 s swims")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stop-after-updates", type=int, default=None, help=argparse.SUPPRESS)  # test hook
    p.set_defaults(func=run)


def settings_from_args(args):
    """The :class:`~mubot_jax.study.sweep.SweepSettings` of the arguments (the quick preset's with
    ``--quick``); ValueError naming a bad value."""
    from ..study.settings import SearchProtocol
    from ..study.sweep import SweepSettings

    fields = {k: getattr(args, k) for k in ("noa", "stiffness", "hm", "resistance", "ar", "cf", "cd",
                                            "fin_stiffness_ratio") if getattr(args, k, None) is not None}
    protocol = protocol_from_args(args, SearchProtocol.quick() if args.quick else SearchProtocol())
    make = SweepSettings.quick if args.quick else SweepSettings
    return make(**fields, protocol=protocol, model_options=model_options_from_args(args))


def run(args) -> int:
    from ..study.sweep import run_sweep

    settings = settings_from_args(args)
    if args.out is None:
        args.out = QUICK_OUT if args.quick else DEFAULT_OUT
    if args.stop_after_updates is not None and args.stop_after_updates < 0:
        raise UsageError("--stop-after-updates must be >= 0")
    n_cases = len(settings.noa) * len(settings.cases())
    p = settings.protocol
    check_work("this sweep", p.swims(n_cases), p.n_steps, memory_bytes=len(settings.cases()) * p.repeats * p.rollouts * 4096.0)
    res = run_sweep(settings, args.out, progress=not args.no_progress, stop_after_updates=args.stop_after_updates)
    if not res["complete"]:
        print(f"sweep stopped after {res['rollouts']} rollouts; rerun the same command to continue")
        return 3
    if res.get("writer") is False:
        return print_other_process_done("sweep", args.out)
    return report_sweep(res, settings, args.out)


def report_sweep(res: dict, settings, out, command: str = "sweep") -> int:
    """The end of a finished sweep (also of ``merge``): the report (figures, summary.md, the
    scorecard, printed) and the closing warnings; exit status 1 when no case has a result."""
    from ..campaign.report import write_report
    from ..campaign.scorecard import markdown_table

    n_cases = len(settings.noa) * len(settings.cases())
    missing = res["no_result"]
    if len(missing) == n_cases:
        # nothing to report: say so instead of drawing empty figures
        print(f"mubot-jax {command}: error: none of the {n_cases} cases has a valid result (every rollout diverged "
              f"or was invalid; try a smaller --dt or a lower --amplitude-max); see {out}/results.csv",
              file=sys.stderr)
        return 1
    report = write_report(out)
    print("\n".join(["Claims scorecard (docs/scorecard.md):", *markdown_table(report["scorecard"])]))
    print_result_warnings(res, "cases", n_cases, settings)
    return 0
