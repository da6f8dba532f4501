"""The objective flags (:class:`~mubot_jax.physics.swim.Objective`; docs/model.md §8): what EPHE
and gradient ascent maximise, checked without JAX."""

from __future__ import annotations

from .. import defaults as _d
from . import UsageError
from .arguments import power_budget_type, power_weight_type


def add_objective_args(parser) -> None:
    """Add the objective flags (:class:`~mubot_jax.physics.swim.Objective`; docs/model.md §8)."""
    o = parser.add_argument_group("objective (docs/model.md §8; J in m/s, P̄_el the mean electrical power "
                                  "over the reward window)")
    o.add_argument("--objective", choices=_d.OBJECTIVES, default=_d.DEFAULT_OBJECTIVE,
                   help="speed: J = U (the paper's, default); power-weighted: J = U − w·P̄_el; "
                        "power-budget: J = U − w·max(0, P̄_el − P_budget)")
    o.add_argument("--power-weight", type=power_weight_type, default=None, metavar="W",
                   help=f"w, (m/s) per watt, 0..{_d.MAX_POWER_WEIGHT:g} (default {_d.DEFAULT_POWER_WEIGHT:g} for "
                        f"power-weighted, {_d.DEFAULT_BUDGET_PENALTY:g} for power-budget; power objectives only)")
    o.add_argument("--power-budget", type=power_budget_type, default=None, metavar="WATTS",
                   help=f"P_budget, W, >= 0 (default {_d.DEFAULT_POWER_BUDGET:g}; power-budget only)")


def objective_from_args(args) -> dict:
    """The objective flags as :class:`~mubot_jax.physics.swim.Objective` fields (kind, weight,
    budget), checked without JAX; UsageError for a flag the chosen objective does not take."""
    kind = args.objective
    if kind == "speed":
        for flag, value in (("--power-weight", args.power_weight), ("--power-budget", args.power_budget)):
            if value is not None:
                raise UsageError(f"{flag} needs --objective power-weighted or power-budget (the speed objective "
                                 "has no power cost)")
        return {"kind": kind, "weight": 0.0, "budget": 0.0}
    if kind == "power-weighted":
        if args.power_budget is not None:
            raise UsageError("--power-budget needs --objective power-budget")
        weight = _d.DEFAULT_POWER_WEIGHT if args.power_weight is None else args.power_weight
        return {"kind": kind, "weight": weight, "budget": 0.0}
    weight = _d.DEFAULT_BUDGET_PENALTY if args.power_weight is None else args.power_weight
    budget = _d.DEFAULT_POWER_BUDGET if args.power_budget is None else args.power_budget
    return {"kind": kind, "weight": weight, "budget": budget}
