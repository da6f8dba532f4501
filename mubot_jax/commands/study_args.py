"""The flags of a study's settings, one group each, and the objects they build (no JAX).

* :func:`add_protocol_args` / :func:`protocol_from_args` — the search protocol
  (:class:`~mubot_jax.study.settings.SearchProtocol`: repeats, updates, rollouts, elite, swim
  times, seed, the gait bounds) of ``sweep``, ``explore``, ``pareto`` and ``calibrate``.
* :func:`add_model_option_args` / :func:`model_options_from_args` — the model options
  (:class:`~mubot_jax.study.settings.ModelOptions`: pressure planes, stiffness scale).
* :func:`add_bounds_args` / :func:`bounds_from_args` — the gait bounds alone (``optimize``).

A flag left out keeps the value of the protocol the command starts from (the paper's, the quick
one, or the Pareto front's small budget), so the defaults are defined once, in
:mod:`mubot_jax.defaults` and :mod:`mubot_jax.study.settings`.
"""

from __future__ import annotations

import argparse

from .. import defaults as _d
from ..study.settings import ModelOptions, SearchProtocol
from .arguments import float_pair, seed_type

#: the protocol flags: argparse destination → (flag, type, help; the default is appended)
_PROTOCOL_FLAGS = {
    "repeats": ("--repeats", int, "independent searches per case or point, >= 1"),
    "updates": ("--updates", int, "EPHE updates, >= 1"),
    "rollouts": ("--rollouts", int, "rollouts per update M, >= 1"),
    "elite": ("--elite", int, "best rollouts used per update K, 1..M (M/2 when only --rollouts is given)"),
    "duration": ("--duration", float, "swim length, s, a whole number of --dt steps"),
    "window": ("--window", float, "reward window at the end of the swim, s, <= --duration"),
    "dt": ("--dt", float, "integration step, s, > 0 and <= 1/(10·FMAX) (docs/convergence.md)"),
    "seed": ("--seed", seed_type, "PRNG seed, 0..4294967295"),
}


def add_bounds_args(parser) -> None:
    """Add the optimisers' gait bounds (not in the paper; calibrated defaults, docs/calibration.md)."""
    parser.add_argument("--amplitude-max", type=float, default=None,
                        help=f"voltage amplitude cap e_max, V (default {_d.AMPLITUDE_MAX:g}, calibrated)")
    parser.add_argument("--frequency-band", type=float_pair, metavar="FMIN,FMAX", default=None,
                        help=f"input frequency band, Hz (default {_d.FREQUENCY_MIN:g},{_d.FREQUENCY_MAX:g})")


def bounds_from_args(args) -> dict:
    """The bounds given on the command line as EPHEConfig/SearchProtocol fields (none: defaults)."""
    fields = {}
    if args.amplitude_max is not None:
        fields["amplitude_max"] = args.amplitude_max
    if args.frequency_band is not None:
        fields["frequency_min"], fields["frequency_max"] = args.frequency_band
    return fields


def add_refine_arg(parser, default: bool = True) -> None:
    """Add ``--refine`` / ``--no-refine``: the gradient refinement of every search's final gait to a
    certified optimum (SearchProtocol.refine; docs/ephe.md, Certified optima)."""
    parser.add_argument("--refine", action=argparse.BooleanOptionalAction, default=None,
                        help="after EPHE, refine each search's gait to a certified local optimum with the "
                        "simulator's gradient and report that optimum; --no-refine reproduces the EPHE-only "
                        f"study (default {'on, off in the quick smoke preset' if default else 'off'})")


def add_protocol_args(parser, base: SearchProtocol = SearchProtocol(), *, repeats: bool = True,
                      refine: bool = True) -> None:
    """Add the search-protocol group; the defaults shown are ``base``'s.  ``repeats=False`` leaves
    ``--repeats`` out (a command with one search per weight or start); ``refine=False`` leaves
    ``--refine`` out (a command whose searches are not refined)."""
    g = parser.add_argument_group("search protocol (EPHE, Eq. 16-17; the paper's unless changed)")
    for dest, (flag, kind, text) in _PROTOCOL_FLAGS.items():
        if dest == "repeats" and not repeats:
            continue
        g.add_argument(flag, dest=dest, type=kind, default=None, help=f"{text} (default {getattr(base, dest):g})")
    add_bounds_args(g)
    if refine:
        add_refine_arg(g, base.refine)


def protocol_from_args(args, base: SearchProtocol = SearchProtocol()) -> SearchProtocol:
    """``base`` with the protocol flags given on the command line (the M/2 elite rule of
    :meth:`~mubot_jax.study.settings.SearchProtocol.from_fields`); ValueError naming a bad field."""
    fields = {k: getattr(args, k) for k in (*_PROTOCOL_FLAGS, "refine") if getattr(args, k, None) is not None}
    return SearchProtocol.from_fields(base, **fields, **bounds_from_args(args))


def add_model_option_args(parser) -> None:
    """Add the model-option group (docs/model.md §1.1, §3.2.1)."""
    g = parser.add_argument_group("model options (readings of the paper; docs/model.md)")
    g.add_argument("--pressure-planes", choices=_d.PRESSURE_PLANES, default=None,
                   help="AMV planes that carry the boundary pressure of Eq. 5: trailing_edge (Lighthill's end term "
                   "on the caudal fin), no_nose (all but the head's anterior plane), every_plane (Eq. 5 on every "
                   f"plane); docs/model.md §3.2.1 (default {_d.DEFAULT_PRESSURE_PLANES})")
    g.add_argument("--stiffness-scale", choices=_d.STIFFNESS_SCALE_NAMES, default=None,
                   help="reading of Eq. 13 that turns Table I's K̂b into the joint stiffness K̃b: ar4 (K̂b·AR⁴, as "
                   f"written), ar2 (K̂b·AR²), literal (K̃b = K̂b); docs/model.md §1.1 (default {_d.DEFAULT_STIFFNESS_SCALE})")


def model_options_from_args(args) -> ModelOptions:
    """The :class:`~mubot_jax.study.settings.ModelOptions` of the flags given (the rest default)."""
    fields = {k: getattr(args, k) for k in ("pressure_planes", "stiffness_scale") if getattr(args, k, None) is not None}
    return ModelOptions(**fields)
