"""``mubot-jax reproduce``: the reproduction study — the claims scorecard under the default model and
under each alternative reading of the paper, every variant with the voltage cap refitted on the
paper's fastest case (docs/reproduction.md)."""

from __future__ import annotations

from . import UsageError
from .arguments import path_type


def register(subparsers):
    from ..campaign.variants import EXPERIMENT_KEYS, VARIANTS

    p = subparsers.add_parser(
        "reproduce",
        help="the paper's claims under each model decision (cap refitted per variant; several full sweeps)",
        description="For each variant (" + "; ".join(f"{k}: {label}" for k, (label, _) in VARIANTS.items())
        + "): fit the voltage cap on NoA 6/HM-4/H to the paper's 13.3 cm/s, run the 36-case sweep, report "
        "and score it. Writes reproduction.md and reproduction.json; every run is a resumable sweep folder, "
        "so rerunning continues. Each variant costs a few full sweeps; then the controlled experiments "
        "(one model field changed at the default model's fitted cap) behind the claims it misses.",
    )
    p.add_argument("--out", default="results/reproduction", type=path_type, help="output folder (default results/reproduction)")
    p.add_argument("--only", default=None,
                   help=f"comma list of variants and experiments to run (default all: {','.join(VARIANTS)},"
                   f"{','.join(EXPERIMENT_KEYS)}; an experiment runs the default variant too)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run, check_args=check_args)


def _only(args):
    """``--only`` as a tuple of names (None: everything)."""
    return None if args.only is None else tuple(v.strip() for v in args.only.split(",") if v.strip())


def check_args(args) -> None:
    """Before JAX loads: ``--only`` names at least one known variant or experiment (an empty
    selection would run nothing and write an empty reproduction table over the folder's)."""
    from ..campaign.variants import EXPERIMENT_KEYS, VARIANTS

    only, choices = _only(args), (*VARIANTS, *EXPERIMENT_KEYS)
    if only is None:
        return
    if not only:
        raise UsageError(f"--only {args.only!r} selects nothing; give a comma list of: {', '.join(choices)}")
    unknown = [v for v in only if v not in choices]
    if unknown:
        raise UsageError(f"--only: unknown variant(s) or experiment(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(choices)}")


def run(args) -> int:
    from ..campaign.reproduction import run_reproduction

    only = _only(args)
    # the command as the report shows it: what decides the content, not where it was written
    command = "mubot-jax reproduce" + ("" if only is None else f" --only {','.join(only)}")
    try:
        rows = run_reproduction(out=args.out, only=only, progress=not args.no_progress, command=command)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for key, row in rows.items():
        if key == "experiments":
            print("experiments: " + ", ".join(row))
            continue
        card = row.get("scorecard")
        print(f"{key}: e_max {row['fit']['amplitude_max_V']} V; " + (card["line"] if card else "no cap fitted"))
    print(f"wrote {args.out}/reproduction.md and reproduction.json")
    return 0
