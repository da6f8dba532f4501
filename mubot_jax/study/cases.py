"""The paper's study protocol in one place: Table I, the fixed design, the headline numbers.

"Effects of Design and Hydrodynamic Parameters on Optimized Swimming for Simulated,
Fish-inspired Robots", Sec. III and Table I:

* the control parameters of the 36 cases — NoA ∈ {2, 4, 6}, stiffness H/M/L (K̂b of Table I),
  hydrodynamic model HM-1…HM-4 ((C_a, C_p) of Table I) — and their order;
* the fixed design and resistive coefficients (AR, C_f, C_d; the :class:`Model` defaults);
* the numbers the paper reports that we compare against (:data:`PAPER`), including the eight
  conclusions the claims scorecard grades (``PAPER["claims"]``, :mod:`mubot_jax.campaign.scorecard`);
* one parser for HM and stiffness labels and one case name, used by :func:`make_model`, the
  sweep, the CLI and the report;
* :func:`make_model`, which builds a physics :class:`~mubot_jax.physics.model.Model` from these
  control parameters.

The orders below are part of the sweep's reproducibility: the PRNG stream of a case is derived from
its position in (:data:`STIFFNESS_ORDER` × :data:`HM_ORDER`), so they must never be reordered.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from ..defaults import DEFAULT_STIFFNESS_SCALE, HM_ORDER, NOA_ORDER, STIFFNESS_ORDER
from ..physics.model import (
    COIL_RESISTANCE,
    DEFAULT_PRESSURE_PLANES,
    FIN_STIFFNESS_RATIO,
    PAPER_AR,
    PAPER_CD,
    PAPER_CF,
    PRESSURE_PLANES,
    SEGMENT_DEPTH,
    Model,
    validate,
)
from .settings import STIFFNESS_SCALE_POWERS, ModelOptions

#: Table I normalised stiffness K̂b presets, N·mm/rad (converted to K̃b by Eq. 13).
STIFFNESS_PRESETS_NMM: Mapping[str, float] = {"H": 1.00 / 16, "M": 0.75 / 16, "L": 0.50 / 16}
#: The readings of Eq. 13 (K̂b = K̃b/AR⁴) that turn Table I's K̂b into the joint stiffness K̃b, as
#: the power of AR in K̃b = K̂b·AR^p (docs/model.md §1.1): ``"ar4"`` Eq. 13 as written (K̃b = 1.0,
#: 0.75, 0.5 N·mm/rad at AR = 2), ``"ar2"`` K̃b = K̂b·AR², ``"literal"`` Table I's value used as the
#: joint stiffness (K̃b = K̂b).  (:class:`~mubot_jax.study.settings.ModelOptions` validates the name.)
STIFFNESS_SCALES: Mapping[str, int] = STIFFNESS_SCALE_POWERS
#: Table I hydrodynamic models: (C_a, C_p).
HYDRO_PRESETS: Mapping[str, tuple[float, float]] = {
    "HM-1": (0.0, 0.0),
    "HM-2": (1.0, 0.0),
    "HM-3": (1.0, 0.5),
    "HM-4": (1.0, 1.0),
}
#: The study's orders (do not reorder: the sweep's PRNG keys depend on them).
# (NOA_ORDER, STIFFNESS_ORDER, HM_ORDER: mubot_jax.defaults; they are the presets' orders)
assert STIFFNESS_ORDER == tuple(STIFFNESS_PRESETS_NMM) and HM_ORDER == tuple(HYDRO_PRESETS)

#: What the paper reports (Sec. III–IV) and we compare against.
PAPER = {
    "fastest": {"noa": 6, "hm": "HM-4", "stiffness": "H", "speed_cm_s": 13.3, "speed_BL_s": 0.60},
    "slowest": {"noa": 2, "hm": "HM-2", "stiffness": "H", "speed_cm_s": 4.32, "speed_BL_s": 0.37},
    "wavelength_cm": 12.0,
    "waves_per_segment": 0.25,
    "balancing": {"HM-1": "drag", "HM-2": "drag (primary), added mass (secondary)",
                  "HM-3": "pressure (caudal fin; primary)", "HM-4": "pressure (caudal fin; primary)"},
    # Sec. III-B: the mechanism that balances friction in steady swimming (primary), and those the
    # paper names as secondary contributors; names as in physics.diagnostics.MECHANISMS.
    "balancing_primary": {"HM-1": "drag", "HM-2": "drag", "HM-3": "pressure", "HM-4": "pressure"},
    "balancing_secondary": {"HM-1": (), "HM-2": ("added_mass",), "HM-3": ("drag", "added_mass"),
                            "HM-4": ("drag", "added_mass")},
    # Sec. III-B, Fig. 7: the one group whose caudal-fin drag thrust is not negligible.
    "fin_drag_exception": {"noa": 2, "hm": "HM-1"},
    # Sec. III-B, Fig. 6(d)-(f): tail added-mass torque ≈ spring torque "except the low spring stiffness cases".
    "tail_torque_exception_stiffness": "L",
    # Sec. III-B, Video S1: the model whose caudal-fin kinematics differ categorically (no added mass).
    "fin_kinematics_distinct_hm": "HM-1",
}

#: The eight conclusions the claims scorecard grades (docs/scorecard.md): where the paper states
#: each, and a one-line statement of it (its numbers read from the entries above).
PAPER["claims"] = {
    "C1": {"section": "Sec. III-A; abstract",
           "statement": f"optimised wavelength ≈ {PAPER['wavelength_cm']:g} cm "
                        f"(≈ {PAPER['waves_per_segment']:g} waves/segment) whatever NoA, HM and stiffness"},
    "C2": {"section": "Sec. III-A, IV; abstract",
           "statement": "speed in cm/s rises with NoA, speed in BL/s falls with NoA, for every HM and stiffness"},
    "C3": {"section": "Sec. IV",
           "statement": "fastest NoA {noa}/{hm}/{stiffness} {speed_cm_s:g} cm/s; ".format(**PAPER["fastest"])
                        + "slowest NoA {noa}/{hm}/{stiffness} {speed_cm_s:g} cm/s".format(**PAPER["slowest"])},
    "C4": {"section": "Sec. III-B; abstract",
           "statement": "friction balanced by drag (HM-1), drag + added mass (HM-2), "
                        "caudal-fin pressure primary (HM-3, HM-4)"},
    "C5": {"section": "Sec. III-B, IV",
           "statement": "body drag gives thrust; caudal-fin drag negligible except NoA {noa} {hm}"
                        .format(**PAPER["fin_drag_exception"])},
    "C6": {"section": "Sec. III-B, IV; abstract",
           "statement": "tail added-mass torque ≈ spring torque except low stiffness; drag torque negligible"},
    "C7": {"section": "Sec. IV", "statement": "speed depends only weakly on stiffness"},
    "C8": {"section": "Sec. III-B, Video S1",
           "statement": f"{PAPER['fin_kinematics_distinct_hm']}'s caudal-fin kinematics categorically different "
                        "from the models with added mass"},
}

__all__ = [
    "COIL_RESISTANCE", "DEFAULT_PRESSURE_PLANES", "DEFAULT_STIFFNESS_SCALE", "FIN_STIFFNESS_RATIO", "HM_ORDER", "HYDRO_PRESETS",
    "ModelOptions", "NOA_ORDER", "PAPER", "PAPER_AR", "PAPER_CD", "PAPER_CF", "PRESSURE_PLANES", "STIFFNESS_ORDER",
    "STIFFNESS_PRESETS_NMM", "STIFFNESS_SCALES", "case_label", "case_name", "make_model",
    "k_hat_nmm", "parse_hm", "parse_stiffness", "static_joint_amplitude_rad",
    "stiffness_from_normalized",
]


def parse_hm(text) -> str:
    """``3``, ``"3"``, ``"hm-3"`` or ``"HM-3"`` → ``"HM-3"``; ``ValueError`` for anything else."""
    key = str(text).strip().upper()
    key = key if key.startswith("HM-") else "HM-" + key
    if key not in HYDRO_PRESETS:
        raise ValueError(f"hm must be one of 1-4 or {', '.join(HYDRO_PRESETS)}, got {text!r}")
    return key


def parse_stiffness(text) -> str | float:
    """``"H"``, ``"M"``, ``"L"`` (any case) → the preset label; a number → K̂b in N·mm/rad (float ≥ 0).

    ``ValueError`` for anything else."""
    if isinstance(text, str):
        key = text.strip().upper()
        if key in STIFFNESS_PRESETS_NMM:
            return key
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"stiffness must be H, M, L or a number (K̂b, N·mm/rad), got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"stiffness must be a finite number >= 0 (K̂b, N·mm/rad), got {text!r}")
    return value


def stiffness_from_normalized(normalized_nmm: float, aspect_ratio: float,
                              options: ModelOptions = ModelOptions()) -> float:
    """K̃_b (N·m/rad) from Table I's K̂_b (N·mm/rad): K̃_b = K̂_b · AR^p, p = 4, 2 or 0 for the
    stiffness scale ``"ar4"`` (Eq. 13 as written), ``"ar2"``, ``"literal"`` of ``options``
    (docs/model.md §1.1)."""
    return normalized_nmm * aspect_ratio ** options.stiffness_power * 1e-3


def k_hat_nmm(model: Model, options: ModelOptions = ModelOptions()) -> float:
    """Table I's K̂_b (N·mm/rad) of ``model`` under the reading of Eq. 13 that ``options`` names:
    K̃_b / AR^p (the inverse of :func:`stiffness_from_normalized`)."""
    p = options.stiffness_power
    return model.normalized_stiffness_nmm if p == 4 else model.joint_stiffness * 1e3 / model.aspect_ratio**p


def static_joint_amplitude_rad(model: Model, amplitude_max: float) -> float:
    """k_T·e_max / (R·K̃_b), rad: the joint angle at which a body spring balances the largest
    actuator torque the voltage cap allows (Eq. 1 at zero joint rate, Eq. 11) — the regime
    parameter of the stiffness study (docs/model.md §1.1).  Well below 1 rad the joints are
    torque-limited (a softer spring buys amplitude); far above it the spring barely matters."""
    return float(model.torque_constant * amplitude_max / (model.resistance * model.joint_stiffness))


def case_name(noa: int, stiffness: str, hm: str) -> str:
    """File-safe name of a Table I case, e.g. ``noa6_H_HM-4`` (the sweep's ``cases/*.json``)."""
    return f"noa{noa}_{stiffness}_{hm}"


def case_label(name: str) -> str:
    """``noa6_H_HM-4`` → ``6/HM-4/H`` (NoA/HM/stiffness, as tables print it)."""
    noa, st, hm = name[3:].split("_")
    return f"{noa}/{hm}/{st}"


def make_model(
    noa: int,
    stiffness: str | float = "H",
    hm: str | int | None = "HM-4",
    *,
    ca: float | None = None,
    cp: float | None = None,
    ar: float = PAPER_AR,
    cf: float = PAPER_CF,
    cd: float = PAPER_CD,
    options: ModelOptions | None = None,
    stiffness_scale: str | None = None,
    pressure_planes: str | None = None,
    **overrides: Any,
) -> Model:
    """Build a :class:`Model` from the paper's control parameters.

    Args:
      noa: number of actuators NoA (any integer ≥ 1).
      stiffness: a Table I preset ``"H"``, ``"M"``, ``"L"`` or the normalised stiffness K̂_b in
        N·mm/rad (Eq. 13); stored on the model as K̃_b in N·m/rad (``model.joint_stiffness``), by the
        reading of Eq. 13 that ``stiffness_scale`` names.
      hm: ``"HM-1"`` … ``"HM-4"`` or 1…4 (Table I), or ``None`` to give ``ca`` and ``cp`` explicitly.
      ca, cp: override the preset's C_a / C_p.
      ar: segment aspect ratio AR = l/h; the depth h stays at 13.7 mm, the length becomes AR·h.
      cf, cd: resistive coefficients (Eq. 7).
      options: the :class:`~mubot_jax.study.settings.ModelOptions` — how Eq. 13 turns K̂_b into K̃_b
        (``stiffness_scale``: ``"ar4"`` by default, Eq. 13 as written; docs/model.md §1.1) and where
        the boundary pressure of Eq. 5 acts (``pressure_planes``: ``"trailing_edge"`` by default,
        Lighthill's end term on the caudal fin; §3.2.1).  Default: ``ModelOptions()``.
      stiffness_scale, pressure_planes: the same two options by name (a shorthand for
        ``options=ModelOptions(...)``; not together with ``options``).
      overrides: any other :class:`Model` field (e.g. ``resistance=8.0``, ``fin_length=0.035``).

    Raises:
      ValueError: unknown preset or invalid value (naming the field).
    """
    named = {k: v for k, v in (("stiffness_scale", stiffness_scale), ("pressure_planes", pressure_planes))
             if v is not None}
    if options is not None and named:
        raise ValueError(f"give the model options either as options= or by name ({', '.join(named)}), not both")
    if options is not None and not isinstance(options, ModelOptions):
        raise ValueError(f"options must be a ModelOptions, got {type(options).__name__}")
    options = options if options is not None else ModelOptions(**named)
    stiffness = parse_stiffness(stiffness)
    k_hat = STIFFNESS_PRESETS_NMM[stiffness] if isinstance(stiffness, str) else stiffness
    if hm is not None:
        ca0, cp0 = HYDRO_PRESETS[parse_hm(hm)]
    else:
        if ca is None or cp is None:
            raise ValueError("with hm=None both ca and cp must be given")
        ca0, cp0 = ca, cp
    ca = ca0 if ca is None else ca
    cp = cp0 if cp is None else cp
    # make_model builds ONE model: every number is a real scalar (batches are stack_models' job)
    for name, value in (("ca", ca), ("cp", cp), ("cf", cf), ("cd", cd), ("ar", ar), *overrides.items()):
        if name in ("pressure_planes", "n_quad"):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a real number (one model: a scalar), got {value!r}")
    if not (isinstance(ar, (int, float)) and math.isfinite(ar) and ar > 0):
        raise ValueError(f"ar must be a finite number > 0, got {ar!r}")
    depth = overrides.pop("segment_depth", SEGMENT_DEPTH)
    fields = dict(
        noa=noa,
        segment_length=ar * depth,
        segment_depth=depth,
        fin_depth=depth,
        ca=float(ca),
        cp=float(cp),
        cf=float(cf),
        cd=float(cd),
        joint_stiffness=stiffness_from_normalized(k_hat, ar, options),
        pressure_planes=options.pressure_planes,
    )
    unknown = set(overrides) - {f.name for f in dataclasses.fields(Model)}
    if unknown:
        raise ValueError(f"unknown model field(s): {', '.join(sorted(unknown))}")
    fields.update(overrides)
    return validate(Model(**fields))
