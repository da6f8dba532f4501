"""The design-space grid of ``mubot-jax explore``: its parameters, the axis syntax, the presets.

Plain data and parsing, importable without JAX (the command line checks a grid before JAX loads).
A grid is an ordered tuple of axes ``(name, values)``; its points are their Cartesian product,
grouped by NoA (:mod:`mubot_jax.study.explore` runs them).

Axis syntax (one ``--grid NAME=SPEC`` per axis)::

    noa=2,4,6                 a list
    stiffness=0.015625:0.125:15   start:stop:count, evenly spaced, both ends included
    cd=0.5:4:6:log            start:stop:count:log, geometrically spaced (start > 0)
    stiffness=H,M,L           Table I's labels (stiffness, hm)
"""

from __future__ import annotations

import math
from typing import Mapping

from .. import defaults as _d

#: K̂b of Table I's stiffness labels, N·mm/rad (study.cases.STIFFNESS_PRESETS_NMM, checked there)
STIFFNESS_LABELS_NMM = {"H": 1.00 / 16, "M": 0.75 / 16, "L": 0.50 / 16}

#: name → (what it is, unit, the paper's sample value(s) marked on the figures, lowest value, exclusive?)
PARAMETERS: Mapping[str, tuple] = {
    "noa": ("number of actuators NoA", "", (2, 4, 6), 1, False),
    "stiffness": ("normalised body stiffness K̂b (Table I; Eq. 13 turns it into K̃b)", "N·mm/rad",
                  tuple(STIFFNESS_LABELS_NMM.values()), 0.0, True),
    "fin_ratio": ("fin-joint stiffness ratio Γ(N+1) (Eq. 12)", "", (_d.FIN_STIFFNESS_RATIO,), 0.0, True),
    "ar": ("segment aspect ratio AR = l/h (Eq. 10; depth h fixed)", "", (_d.PAPER_AR,), 0.0, True),
    "hm": ("hydrodynamic model (Table I: sets C_a, C_p)", "", ("HM-1", "HM-2", "HM-3", "HM-4"), None, False),
    "ca": ("added-mass coefficient C_a (Eq. 6; overrides hm's)", "", (0.0, 1.0), 0.0, False),
    "cp": ("boundary-pressure coefficient C_p (Eq. 5; overrides hm's)", "", (0.0, 0.5, 1.0), 0.0, False),
    "cf": ("friction coefficient C_f (Eq. 7)", "", (_d.PAPER_CF,), 0.0, False),
    "cd": ("drag coefficient C_d (Eq. 7)", "", (_d.PAPER_CD,), 0.0, False),
    "resistance": ("coil resistance R (Eq. 1)", "ohm", (_d.COIL_RESISTANCE,), 0.0, True),
    "cap": ("voltage amplitude cap e_max of the gaits (Eq. 14)", "V", (_d.AMPLITUDE_MAX,), 0.0, True),
}
#: the flags' and the Python API's names of the axes that the grid spells shorter: either word
#: names the axis (folders keep the short one, so that their settings and point names stay)
ALIASES: Mapping[str, str] = {"amplitude_max": "cap", "fin_stiffness_ratio": "fin_ratio", "aspect_ratio": "ar"}
#: the value a parameter takes when it is not an axis of the grid (the paper's design, NoA 4, H, HM-4)
FIXED = {"noa": 4, "stiffness": "H", "fin_ratio": _d.FIN_STIFFNESS_RATIO, "ar": _d.PAPER_AR, "hm": "HM-4",
         "ca": None, "cp": None, "cf": _d.PAPER_CF, "cd": _d.PAPER_CD, "resistance": _d.COIL_RESISTANCE,
         "cap": None}
#: the CSV column of each parameter (units in the name)
COLUMNS = {"noa": "noa", "stiffness": "stiffness_k_hat_Nmm_per_rad", "fin_ratio": "fin_stiffness_ratio",
           "ar": "aspect_ratio", "hm": "hm", "ca": "ca", "cp": "cp", "cf": "cf", "cd": "cd",
           "resistance": "resistance_ohm", "cap": "amplitude_max_V"}
MAX_NOA = 32
MAX_VALUES = 1000  # per axis: beyond this a typo (a count of 1e6) is more likely than a study

#: how far from the paper's values a numeric axis may go, as a factor either side (the reasons:
#: mubot_jax.defaults.PARAMETER_RANGE_FACTOR)
RANGE_FACTOR = _d.PARAMETER_RANGE_FACTOR


def _accepted_range(name: str) -> tuple:
    """(lo, hi) of a numeric axis: :data:`RANGE_FACTOR` below the smallest and above the largest of
    the paper's values; from 0 for the coefficients that may be switched off (C_a, C_p, C_f, C_d:
    lowest 0, inclusive), whose largest value then sets the top alone."""
    _, _, paper, low, exclusive = PARAMETERS[name]
    hi = max(paper) * RANGE_FACTOR
    return (min(paper) / RANGE_FACTOR if exclusive else float(low)), hi


#: the accepted range of each numeric axis (noa and hm have their own checks)
RANGES: Mapping[str, tuple] = {n: _accepted_range(n) for n in PARAMETERS if n not in ("noa", "hm")}


def format_range(name: str) -> str:
    """``"lo..hi unit"`` of axis ``name``, as the refusals say it."""
    lo, hi = RANGES[name]
    unit = PARAMETERS[name][1]
    return f"{lo:g}..{hi:g}" + (f" {unit}" if unit else "")

#: ``explore``'s default: the stiffness study the paper asked for — K̂b from 0.25 to 2 times Table
#: I's H in steps of H/8 (15 values; L, M and H are among them) × NoA 2/4/6 × HM-3/HM-4
DEFAULT_GRID_SPECS = ("noa=2,4,6", "stiffness=0.015625:0.125:15", "hm=HM-3,HM-4")
#: Table I as a grid (the sweep's 36 cases; explore with it gives the sweep's numbers)
SWEEP_GRID_SPECS = ("noa=2,4,6", "stiffness=H,M,L", "hm=HM-1,HM-2,HM-3,HM-4")
#: a smoke run (< 1 min; with study.settings.QUICK_PROTOCOL)
QUICK_GRID_SPECS = ("noa=2", "stiffness=0.03125:0.0625:3", "hm=HM-4")
PRESETS = {"stiffness": DEFAULT_GRID_SPECS, "sweep": SWEEP_GRID_SPECS, "quick": QUICK_GRID_SPECS}


def _number(text: str, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"grid axis {name}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"grid axis {name}: {text!r} is not a finite number")
    return v


def _check_value(name: str, v):
    """One value of axis ``name``, normalised (int NoA, HM label, stiffness label or float)."""
    if name == "hm":
        key = str(v).strip().upper()
        key = key if key.startswith("HM-") else "HM-" + key
        if key not in PARAMETERS["hm"][2]:
            raise ValueError(f"grid axis hm: {v!r} is not one of 1-4 or HM-1..HM-4")
        return key
    if name == "stiffness" and isinstance(v, str) and v.strip().upper() in STIFFNESS_LABELS_NMM:
        return v.strip().upper()
    x = _number(v, name) if isinstance(v, str) else float(v)
    if name == "noa":
        if x != int(x) or not 1 <= x <= MAX_NOA:
            raise ValueError(f"grid axis noa: {v!r} is not an integer in 1..{MAX_NOA}")
        return int(x)
    lo, hi = RANGES[name]
    if not lo <= x <= hi:
        raise ValueError(f"grid axis {name}: {v!r} must be in {format_range(name)}")
    return x


def parse_axis(spec: str) -> tuple:
    """``"NAME=SPEC"`` → ``(name, values)``; ``ValueError`` with one line for anything wrong."""
    if "=" not in spec:
        raise ValueError(f"grid axis {spec!r} must be NAME=VALUES (e.g. stiffness=0.02:0.12:12 or noa=2,4,6)")
    name, body = (s.strip() for s in spec.split("=", 1))
    name = name.lower().replace("-", "_")
    name = ALIASES.get(name, name)
    if name not in PARAMETERS:
        raise ValueError(f"unknown grid parameter {name!r}; known: {', '.join(PARAMETERS)} "
                         f"(or {', '.join(f'{a} for {n}' for a, n in ALIASES.items())})")
    if not body:
        raise ValueError(f"grid axis {name} has no values")
    if ":" in body:
        parts = [p.strip() for p in body.split(":")]
        if name in ("hm", "noa") or len(parts) not in (3, 4) or (len(parts) == 4 and parts[3].lower() != "log"):
            raise ValueError(f"grid axis {name}: range {body!r} must be start:stop:count or start:stop:count:log"
                             + (" (noa and hm take lists)" if name in ("hm", "noa") else ""))
        start, stop = _number(parts[0], name), _number(parts[1], name)
        try:
            count = int(parts[2])
        except ValueError:
            raise ValueError(f"grid axis {name}: count {parts[2]!r} is not an integer") from None
        if not 1 <= count <= MAX_VALUES:
            raise ValueError(f"grid axis {name}: count must be in 1..{MAX_VALUES}, got {count}")
        if count > 1 and not start < stop:
            raise ValueError(f"grid axis {name}: range {body!r} is empty or inverted (need start < stop)")
        if count == 1 and start != stop:
            raise ValueError(f"grid axis {name}: one value from {start:g} to {stop:g}? give start:start:1 or a list")
        log = len(parts) == 4
        if log and start <= 0:
            raise ValueError(f"grid axis {name}: a log range needs start > 0, got {start:g}")
        if count == 1:
            raw = [start]
        elif log:
            raw = [start * (stop / start) ** (i / (count - 1)) for i in range(count)]
        else:
            raw = [start + (stop - start) * i / (count - 1) for i in range(count)]
        raw[-1] = stop  # exactly the end the user typed
    else:
        raw = [p.strip() for p in body.split(",")]
        if any(not p for p in raw):
            raise ValueError(f"grid axis {name}: empty value in {body!r}")
    values = tuple(_check_value(name, v) for v in raw)
    if len(set(values)) != len(values):
        raise ValueError(f"grid axis {name}: repeated values in {body!r}")
    if name == "stiffness":
        numeric = {STIFFNESS_LABELS_NMM.get(v, v) if isinstance(v, str) else v for v in values}
        if len(numeric) != len(values):
            raise ValueError(f"grid axis stiffness: {body!r} gives one K̂b twice (a label and its value)")
    return name, values


def parse_grid(specs) -> tuple:
    """Axis specs → the grid ``((name, values), …)`` in the order given; one axis per name."""
    axes = [parse_axis(s) for s in specs]
    names = [n for n, _ in axes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"grid axis {', '.join(dup)} given more than once")
    if not axes:
        raise ValueError("the grid has no axes")
    return tuple(axes)


def grid_size(grid) -> int:
    """Number of points of ``grid``."""
    return math.prod(len(v) for _, v in grid)


def format_value(v) -> str:
    """A value as it appears in point names: labels as they are, numbers with 6 significant digits."""
    return v if isinstance(v, str) else str(v) if isinstance(v, int) else f"{v:.6g}"
