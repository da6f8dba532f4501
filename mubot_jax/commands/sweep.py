"""``mubot-jax sweep``: the paper's 36-case EPHE sweep (Table I), resumable (docs/ephe.md)."""

from __future__ import annotations

import argparse

from ..cli import UsageError


def _int_list(text):
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _float_pair(text):
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two comma-separated numbers FMIN,FMAX, got {text!r}") from None
    return lo, hi


def _str_list(text):
    return tuple(v.strip() for v in text.split(",") if v.strip())


def register(subparsers):
    p = subparsers.add_parser(
        "sweep",
        help="EPHE gait optimisation over the Table I cases (paper protocol by default)",
        description="Optimise gaits with EPHE for NoA × stiffness × HM cases. Default: the paper's 36 cases, "
        "3 repeats, 40 updates × 50 rollouts (best 25), 6 s swims, reward on the last 2 s. "
        "Rerunning the same command continues an interrupted run; a folder made with other settings is refused.",
    )
    p.add_argument("--noa", type=_int_list, help="NoA values, e.g. 2,4 (default 2,4,6)")
    p.add_argument("--stiffness", type=_str_list, help="stiffness presets, e.g. H,M (default H,M,L)")
    p.add_argument("--hm", type=_str_list, help="hydrodynamic models, e.g. 3,4 or HM-3,HM-4 (default all)")
    p.add_argument("--repeats", type=int, help="independent searches per case (default 3)")
    p.add_argument("--updates", type=int, help="EPHE updates (default 40)")
    p.add_argument("--rollouts", type=int, help="rollouts per update M (default 50)")
    p.add_argument("--elite", type=int, help="best rollouts used per update K (default 25)")
    p.add_argument("--duration", type=float, help="swim length, s (default 6)")
    p.add_argument("--window", type=float, help="reward window at the end of the swim, s (default 2)")
    p.add_argument("--seed", type=int, help="PRNG seed (default 0)")
    p.add_argument("--resistance", type=float, help="coil resistance R, ohm (calibrated default, docs/calibration.md)")
    p.add_argument("--amplitude-max", type=float, help="voltage amplitude cap e_max, V (calibrated default)")
    p.add_argument("--frequency-band", type=_float_pair, metavar="FMIN,FMAX",
                   help="input frequency band, Hz (calibrated default)")
    p.add_argument("--out", default="results/sweep", help="results folder (default results/sweep)")
    p.add_argument("--quick", action="store_true",
                   help="smoke preset (< 1 min): NoA 2, H, HM-3/HM-4, 2 repeats, 2 updates × 8 rollouts, 1 s swims")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stop-after-updates", type=int, default=None, help=argparse.SUPPRESS)  # test hook
    p.set_defaults(func=run)


def settings_from_args(args):
    from ..sweep import SweepSettings

    fields = {}
    for name in ("noa", "stiffness", "hm", "repeats", "updates", "rollouts", "elite", "duration", "window", "seed",
                 "resistance", "amplitude_max"):
        v = getattr(args, name, None)
        if v is not None:
            fields[name] = v
    if getattr(args, "frequency_band", None) is not None:
        fields["frequency_min"], fields["frequency_max"] = args.frequency_band
    if args.quick:
        return SweepSettings.quick(**fields)
    if "elite" not in fields and "rollouts" in fields:
        fields["elite"] = max(1, fields["rollouts"] // 2)
    return SweepSettings(**fields)


def run(args) -> int:
    from ..sweep import run_sweep

    settings = settings_from_args(args)
    if args.stop_after_updates is not None and args.stop_after_updates < 0:
        raise UsageError("--stop-after-updates must be >= 0")
    res = run_sweep(settings, args.out, progress=not args.no_progress, stop_after_updates=args.stop_after_updates)
    if not res["complete"]:
        print(f"sweep stopped after {res['rollouts']} rollouts; rerun the same command to continue")
        return 3
    return 0
