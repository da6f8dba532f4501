"""What every study's settings hold: the search protocol and the model options, JAX-free.

A study (the Table I sweep, an explore grid, a Pareto front) optimises gaits under one
:class:`SearchProtocol` — how many searches, how long each swims, EPHE's budget and bounds — and
builds its models under one :class:`ModelOptions` — the readings of the paper's ambiguous passages
that select model terms.  Both are frozen, validated once when built, and importable without JAX,
so the command line builds and checks them (and estimates the work) before JAX loads.  They are
recorded flat in a results folder's ``settings.json`` (the study's ``to_dict``), in the layout
folders have always had.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .. import defaults as _d
from ..checks import check_count, check_ephe, check_resolution, check_swim_times

#: the protocol of a smoke run (2 repeats × 2 updates × 8 rollouts, 1 s swims): ``sweep --quick``,
#: ``explore --preset quick`` and the command line's work estimate read it here
#: (without the gradient refinement: a smoke run checks the plumbing, and its 1 s swims are not a
#: study whose optima are worth certifying; ``refine=True`` turns it on)
QUICK_PROTOCOL = {"repeats": 2, "updates": 2, "rollouts": 8, "elite": 4, "duration": 1.0, "window": 0.5,
                  "refine": False}


@dataclasses.dataclass(frozen=True)
class SearchProtocol:
    """How a study searches each point's gait (the paper's EPHE protocol by default, Sec. III).

    repeats: independent EPHE searches per point.  updates: EPHE updates per search.
    rollouts, elite: M rollouts per update, the best K of them used (Eq. 16–17).
    duration, window, dt: swim length, reward window at its end, integration step (s).
    seed: PRNG seed, 0..2³²−1.
    amplitude_max (V), frequency_min, frequency_max (Hz): the gait box EPHE maps into (Eq. 14).
    sigma_floor: EPHE's lower bound on σ.  negative_rewards: ``"shift"`` or ``"clip"``.
    refine: after EPHE, refine each search's final gait to a certified local optimum with the
      simulator's gradient (:func:`~mubot_jax.optimise.refine.refine_gaits`; docs/ephe.md,
      "Certified optima"), and report that optimum; False reproduces the EPHE-only study.
    """

    repeats: int = _d.SWEEP_REPEATS
    updates: int = _d.DEFAULT_UPDATES
    rollouts: int = _d.DEFAULT_ROLLOUTS
    elite: int = _d.DEFAULT_ELITE
    duration: float = _d.DURATION
    window: float = _d.WINDOW
    dt: float = _d.DT
    seed: int = 0
    amplitude_max: float = _d.AMPLITUDE_MAX
    frequency_min: float = _d.FREQUENCY_MIN
    frequency_max: float = _d.FREQUENCY_MAX
    sigma_floor: float = _d.SIGMA_FLOOR
    negative_rewards: str = "shift"
    refine: bool = True

    def __post_init__(self):
        if not isinstance(self.refine, (bool, np.bool_)):
            raise ValueError(f"refine must be True or False, got {self.refine!r}")
        object.__setattr__(self, "refine", bool(self.refine))
        for name in ("repeats", "updates", "rollouts", "elite"):
            object.__setattr__(self, name, check_count(name, getattr(self, name)))
        object.__setattr__(self, "seed", _d.check_seed(self.seed))
        check_ephe(rollouts=self.rollouts, elite=self.elite, amplitude_max=self.amplitude_max,
                   frequency_min=self.frequency_min, frequency_max=self.frequency_max,
                   sigma_floor=self.sigma_floor, negative_rewards=self.negative_rewards)
        check_swim_times(self.dt, self.duration, self.window)
        check_resolution(self.frequency_max, self.dt, "frequency_max")

    @classmethod
    def from_fields(cls, base: "SearchProtocol | None" = None, **fields) -> "SearchProtocol":
        """``base`` (default: the paper's protocol) with ``fields`` changed.  When the rollouts M
        change and the elite K is not given, K is M/2 (the paper's best half, Sec. III)."""
        if "rollouts" in fields and "elite" not in fields:
            fields["elite"] = _d.default_elite(fields["rollouts"])
        return dataclasses.replace(base or cls(), **fields)

    @classmethod
    def quick(cls, **fields) -> "SearchProtocol":
        """The smoke protocol :data:`QUICK_PROTOCOL` with ``fields`` changed."""
        return cls.from_fields(cls(**QUICK_PROTOCOL), **fields)

    @property
    def n_steps(self) -> int:
        """Integration steps of one swim."""
        return int(round(self.duration / self.dt))

    def swims(self, n_points: int) -> int:
        """Swims a study of ``n_points`` points runs: every rollout of every update, and one
        evaluation of each search's final gait per rollout slot (the update's compiled shape)."""
        return n_points * self.repeats * self.rollouts * (self.updates + 1)

    def options(self):
        """The swim's :class:`~mubot_jax.physics.swim.SimOptions` (loads JAX)."""
        from ..physics.swim import SimOptions

        return SimOptions(dt=self.dt, duration=self.duration, window=self.window)

    def ephe_config(self, noa: int):
        """The :class:`~mubot_jax.optimise.ephe.EPHEConfig` of a NoA group (loads JAX)."""
        from ..optimise.ephe import EPHEConfig

        return EPHEConfig(noa=noa, rollouts=self.rollouts, elite=self.elite, amplitude_max=self.amplitude_max,
                          frequency_min=self.frequency_min, frequency_max=self.frequency_max,
                          sigma_floor=self.sigma_floor, negative_rewards=self.negative_rewards)


#: the Pareto front's small budget per power weight (one search per weight: ``mubot-jax pareto``)
#: (no refinement: the front's searches optimise a power-weighted objective, not the study's speed)
PARETO_PROTOCOL = SearchProtocol(repeats=1, updates=_d.PARETO_UPDATES, rollouts=_d.PARETO_ROLLOUTS,
                                 elite=_d.default_elite(_d.PARETO_ROLLOUTS), refine=False)

#: the readings of Eq. 13 that turn Table I's K̂b into the joint stiffness K̃b = K̂b·AR^p, by p
STIFFNESS_SCALE_POWERS = {"ar4": 4, "ar2": 2, "literal": 0}
assert tuple(STIFFNESS_SCALE_POWERS) == _d.STIFFNESS_SCALE_NAMES


@dataclasses.dataclass(frozen=True)
class ModelOptions:
    """The model's readings of the paper where its letter is ambiguous (docs/model.md).

    pressure_planes: the AMV planes that carry Eq. 5's boundary pressure — ``"trailing_edge"``
      (Lighthill's end term on the caudal fin), ``"no_nose"`` (every plane but the head's
      anterior one) or ``"every_plane"`` (Eq. 5 on both planes of every link); §3.2.1.
    stiffness_scale: the reading of Eq. 13 (K̂b = K̃b/AR⁴) that turns Table I's K̂b into the joint
      stiffness — ``"ar4"`` (as written), ``"ar2"`` or ``"literal"`` (K̃b = K̂b); §1.1.
    Names are normalised (case, spaces); anything else is a ``ValueError`` naming the field.
    """

    pressure_planes: str = _d.DEFAULT_PRESSURE_PLANES
    stiffness_scale: str = _d.DEFAULT_STIFFNESS_SCALE

    def __post_init__(self):
        planes = str(self.pressure_planes).strip().lower()
        if planes not in _d.PRESSURE_PLANES:
            raise ValueError(f"pressure_planes must be one of {', '.join(_d.PRESSURE_PLANES)}, "
                             f"got {self.pressure_planes!r}")
        scale = str(self.stiffness_scale).strip().lower()
        if scale not in STIFFNESS_SCALE_POWERS:
            raise ValueError(f"stiffness_scale must be one of {', '.join(STIFFNESS_SCALE_POWERS)}, "
                             f"got {self.stiffness_scale!r}")
        object.__setattr__(self, "pressure_planes", planes)
        object.__setattr__(self, "stiffness_scale", scale)

    @property
    def stiffness_power(self) -> int:
        """p of K̃b = K̂b·AR^p."""
        return STIFFNESS_SCALE_POWERS[self.stiffness_scale]


PROTOCOL_FIELDS = tuple(f.name for f in dataclasses.fields(SearchProtocol))
MODEL_OPTION_FIELDS = tuple(f.name for f in dataclasses.fields(ModelOptions))


def split_fields(fields: dict, protocol: SearchProtocol | None, model_options: ModelOptions | None):
    """A study's flat keyword arguments → ``(protocol, model_options, the rest)``: protocol and
    model-option names given flat change the given (or default) objects; the rest is returned."""
    flat_p = {k: fields.pop(k) for k in PROTOCOL_FIELDS if k in fields}
    flat_m = {k: fields.pop(k) for k in MODEL_OPTION_FIELDS if k in fields}
    if protocol is not None and not isinstance(protocol, SearchProtocol):
        raise ValueError(f"protocol must be a SearchProtocol, got {type(protocol).__name__}")
    if model_options is not None and not isinstance(model_options, ModelOptions):
        raise ValueError(f"model_options must be a ModelOptions, got {type(model_options).__name__}")
    protocol = SearchProtocol.from_fields(protocol, **flat_p) if flat_p or protocol is None else protocol
    model_options = (dataclasses.replace(model_options or ModelOptions(), **flat_m)
                     if flat_m or model_options is None else model_options)
    return protocol, model_options, fields
