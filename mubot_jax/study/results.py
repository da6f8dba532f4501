"""Results back into Python: :func:`load_study` reads a results folder into one tidy table.

A folder of ``mubot-jax sweep``, ``explore``, ``pareto`` or ``reproduce`` becomes a
:class:`StudyResults`: one row per repeat (sweep, explore), per power weight (pareto) or per model
variant (reproduce), the folder's settings, the software that made it (:mod:`mubot_jax.provenance`)
and each column's unit.  The table is a ``pandas.DataFrame`` when pandas is installed, else a dict
of NumPy arrays (one per column, equal lengths); nothing here imports JAX.

One vocabulary: a sweep's and an explore's tables share their column names.  The sweep's
``results.csv`` names Table I's stiffness level ``stiffness`` (H, M, L); in the table it is
``stiffness_label`` beside the numeric ``stiffness_k_hat_Nmm_per_rad``, as in an explore's, and
every model parameter explore records (C_a, C_p, C_f, C_d, AR, fin ratio, R, cap, joint stiffness,
body length) is a column of both, taken from the case records and the settings.  A Pareto
folder's speeds and powers are in the sweep's units (cm/s, mW).  Units are in the column names
(``speed_cm_s``, ``electrical_power_mW``); :attr:`StudyResults.units` spells each one out ("1"
for a dimensionless number, "" for a label or count).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..io import read_json
from ..provenance import folder_software

#: the kinds of folder :func:`load_study` reads, and the file that tells each apart
KINDS = {"reproduce": "reproduction.json", "pareto": "pareto.json", "explore": "results.csv", "sweep": "results.csv"}

#: units by column-name suffix, longest first (a column matches the first suffix it ends with)
_SUFFIX_UNITS = (
    ("_cm_s_per_V", "cm/s per V"), ("_cm_s_per_Hz", "cm/s per Hz"), ("_Nmm_per_rad", "N·mm/rad"),
    ("_Nm_per_rad", "N·m/rad"), ("_m_s_per_W", "(m/s)/W"), ("_cm_s", "cm/s"), ("_BL_s", "body lengths/s"),
    ("_J_m", "J/m"), ("_uNm", "µN·m"), ("_mN", "mN"), ("_mW", "mW"), ("_Hz", "Hz"), ("_rad", "rad"),
    ("_ohm", "Ω"), ("_cm", "cm"), ("_kg", "kg"), ("_m", "m"), ("_V", "V"), ("_cycles", "cycles"), ("_s", "s"),
)
#: dimensionless columns (unit "1")
_DIMENSIONLESS = frozenset({
    "waves_per_segment", "A_bar_over_l", "U_over_lf", "cost_of_transport", "mechanical_efficiency", "strouhal",
    "reynolds", "ca", "cp", "cf", "cd", "aspect_ratio", "fin_stiffness_ratio", "error",
})
#: the refinement's residual: m/s per full range of each scaled gait coordinate (docs/ephe.md)
_SPECIAL_UNITS = {"refine_residual": "m/s per scaled unit"}


def unit_of(column: str) -> str:
    """The unit of a results column from its name: "cm/s" for ``speed_cm_s``, "V" for
    ``amplitude_V_3``, "1" for a dimensionless number, "" for a label or a count."""
    if column in _SPECIAL_UNITS:
        return _SPECIAL_UNITS[column]
    base = re.sub(r"_\d+$", "", column)  # per-actuator columns: amplitude_V_3, phase_cycles_3
    if base in _DIMENSIONLESS or base.endswith("_error"):
        return "1"
    for suffix, unit in _SUFFIX_UNITS:
        if base.endswith(suffix):
            return unit
    return ""


@dataclasses.dataclass(frozen=True)
class StudyResults:
    """A results folder read back (:func:`load_study`).

    Attributes:
      kind: ``"sweep"``, ``"explore"``, ``"pareto"`` or ``"reproduce"``.
      path: the folder.
      table: ``pandas.DataFrame`` (pandas installed, ``frame`` not False) or ``dict`` of (N,) NumPy
        arrays: numeric columns float64 (NaN where a cell is empty), the others strings.
      settings: the folder's settings (``settings.json``'s, or the Pareto search's; for a reproduce
        folder the variants' settings by name).
      units: column → unit (:func:`unit_of`).
      software: what created the folder (:func:`mubot_jax.provenance.software`), or None.
    """

    kind: str
    path: Path
    table: Any
    settings: dict
    units: dict
    software: dict | None

    @property
    def columns(self) -> list:
        return list(self.table.keys()) if isinstance(self.table, dict) else list(self.table.columns)

    def __len__(self) -> int:
        return len(self.table[self.columns[0]]) if self.columns else 0


def _column(values: list) -> np.ndarray:
    """A column from cells (strings, numbers, None): float64 when every non-empty cell is a number."""
    numbers = []
    for v in values:
        if v is None or v == "":
            numbers.append(math.nan)
            continue
        if isinstance(v, bool):
            numbers.append(float(v))
            continue
        try:
            numbers.append(float(v))
        except (TypeError, ValueError):
            return np.array(["" if x is None else str(x) for x in values], dtype=object)
    return np.array(numbers, dtype=np.float64)


def _table(rows: list[dict]) -> dict:
    names: list = []
    for r in rows:
        names += [k for k in r if k not in names]
    return {k: _column([r.get(k) for r in rows]) for k in names}


def _csv_rows(path: Path) -> list[dict]:
    try:
        with path.open(newline="") as f:
            return list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path}: not a readable results table ({exc})") from None


def read_settings(folder) -> dict:
    """The ``settings`` object of a sweep's or explore study's ``settings.json``; ``ValueError``
    (:class:`~mubot_jax.io.DamagedFile` for a damaged file) in one line naming the file."""
    folder = Path(folder)
    if not (folder / "settings.json").is_file():
        raise ValueError(f"{folder} is not a study's results folder (no settings.json)")
    rec = read_json(folder / "settings.json", "study's settings (settings.json)")
    if not (isinstance(rec, dict) and isinstance(rec.get("settings"), dict)):
        raise ValueError(f"{folder / 'settings.json'} does not hold a study's settings")
    return rec["settings"]


def study_kind(settings: dict) -> str:
    """"explore" or "sweep": which study a :func:`read_settings` object is of."""
    return "explore" if "grid" in settings else "sweep"


def _sweep_rows(folder: Path, settings: dict) -> list[dict]:
    """results.csv's rows in the shared vocabulary, with each case's model parameters."""
    cases = {}
    for p in sorted((folder / "cases").glob("*.json")):
        rec = read_json(p, "case record")
        c = rec.get("case") if isinstance(rec, dict) else None
        if isinstance(c, dict):
            cases[(str(c.get("noa")), c.get("stiffness"), c.get("hm"))] = c
    rows = []
    for r in _csv_rows(folder / "results.csv"):
        c = cases.get((r.get("noa"), r.get("stiffness"), r.get("hm")), {})
        params = {"noa": r.get("noa"), "stiffness_k_hat_Nmm_per_rad": c.get("k_hat_nmm"),
                  "fin_stiffness_ratio": c.get("fin_stiffness_ratio", settings.get("fin_stiffness_ratio")),
                  "aspect_ratio": c.get("ar", settings.get("ar")), "hm": r.get("hm"), "ca": c.get("ca"),
                  "cp": c.get("cp"), "cf": c.get("cf", settings.get("cf")), "cd": c.get("cd", settings.get("cd")),
                  "resistance_ohm": settings.get("resistance"), "amplitude_max_V": settings.get("amplitude_max"),
                  "stiffness_label": r.get("stiffness"), "joint_stiffness_Nm_per_rad": c.get("stiffness_nm_per_rad"),
                  "body_length_m": c.get("body_length_m"), "point": c.get("name")}
        rows.append({**params, **{k: v for k, v in r.items() if k not in ("noa", "stiffness", "hm")}})
    # the best repeat of each case, as explore's table marks it
    best = {}
    for i, r in enumerate(rows):
        try:
            speed = float(r.get("speed_cm_s"))
        except (TypeError, ValueError):
            continue
        key = r["point"] or (r["noa"], r["stiffness_label"], r["hm"])
        if math.isfinite(speed) and (key not in best or speed > best[key][1]):
            best[key] = (i, speed)
    chosen = {i for i, _ in best.values()}
    order = list(rows[0]) if rows else []
    at = order.index("repeat") + 1 if "repeat" in order else len(order)
    keys = order[:at] + ["best_repeat"] + order[at:]
    return [{k: (int(i in chosen) if k == "best_repeat" else r.get(k)) for k in keys} for i, r in enumerate(rows)]


def _pareto_rows(doc: dict) -> list[dict]:
    n = len(doc.get("weights") or [])
    gaits = doc.get("gaits") or [{}] * n

    def at(key, i, factor=1.0):
        v = (doc.get(key) or [None] * n)[i]
        return None if v is None else float(v) * factor

    rows = []
    for i in range(n):
        g = gaits[i] if i < len(gaits) and isinstance(gaits[i], dict) else {}
        rows.append({"power_weight_m_s_per_W": at("weights", i), "speed_cm_s": at("speed_m_s", i, 100.0),
                     "electrical_power_mW": at("electrical_power_W", i, 1e3),
                     "energy_per_metre_J_m": at("energy_per_metre_J_m", i),
                     "cost_of_transport": at("cost_of_transport", i), "objective_cm_s": at("objective_m_s", i, 100.0),
                     "best_sampled_cm_s": at("best_sampled_m_s", i, 100.0),
                     "on_front": int(bool((doc.get("front") or [False] * n)[i])),
                     "frequency_Hz": g.get("frequency_Hz"),
                     **{f"amplitude_V_{j + 1}": a for j, a in enumerate(g.get("amplitude_V") or [])},
                     **{f"phase_cycles_{j + 1}": a for j, a in enumerate(g.get("phase_cycles") or [])}})
    return rows


def _reproduce_rows(doc: dict) -> tuple[list[dict], dict]:
    rows, settings = [], {}
    for name, row in doc.items():
        if not (isinstance(row, dict) and isinstance(row.get("fit"), dict)):
            continue  # the experiments and the software record
        settings[name] = row.get("settings") or {}
        pred = row.get("slowest_prediction") or {}
        card = row.get("scorecard") or {}
        claims = card.get("claims") or {}
        rows.append({"variant": name, "label": row.get("label", name),
                     "fitted_amplitude_max_V": row["fit"].get("amplitude_max_V"),
                     "fastest_case": row.get("fastest", ""), "fastest_speed_cm_s": row.get("fastest_cm_s"),
                     "slowest_case": row.get("slowest", ""), "slowest_speed_cm_s": row.get("slowest_cm_s"),
                     "paper_slowest_case_speed_cm_s": pred.get("speed_cm_s"),
                     "paper_slowest_case_error": pred.get("error"),
                     "scorecard": card.get("line", ""),
                     **{f"verdict_{cid}": (c.get("verdict", "") if isinstance(c, dict) else "")
                        for cid, c in sorted(claims.items())}})
    return rows, settings


def load_study(path, *, frame: bool | None = None) -> StudyResults:
    """Read a results folder (``mubot-jax sweep``, ``explore``, ``pareto`` or ``reproduce``) into a
    :class:`StudyResults`: a tidy table with units in its column names, the settings and the
    software that made it.

    Args:
      path: the folder (``--out`` of the command).
      frame: True for a ``pandas.DataFrame`` (pandas must be installed), False for a dict of NumPy
        arrays, None (default) for a DataFrame when pandas is installed.

    Raises ``ValueError`` (one line naming the file) for a folder that is none of these or whose
    files cannot be read, and ``FileNotFoundError`` for a missing folder.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"results folder {folder} does not exist")
    if (folder / KINDS["reproduce"]).is_file():
        doc = read_json(folder / KINDS["reproduce"], "reproduction record")
        if not isinstance(doc, dict):
            raise ValueError(f"{folder / KINDS['reproduce']} does not hold a reproduction record")
        rows, settings = _reproduce_rows(doc)
        kind, software = "reproduce", doc.get("software") if isinstance(doc.get("software"), dict) else None
    elif (folder / KINDS["pareto"]).is_file():
        doc = read_json(folder / KINDS["pareto"], "Pareto front (pareto.json)")
        if not (isinstance(doc, dict) and isinstance(doc.get("weights"), list)):
            raise ValueError(f"{folder / KINDS['pareto']} does not hold a Pareto front")
        rows = _pareto_rows(doc)
        settings = {k: doc[k] for k in ("noa", "stiffness", "hm", "seed", "updates", "rollouts", "elite",
                                        "duration", "window", "dt", "cost", "mass_kg") if k in doc}
        kind, software = "pareto", doc.get("software") if isinstance(doc.get("software"), dict) else None
    elif (folder / "settings.json").is_file():
        settings = read_settings(folder)
        if not (folder / "results.csv").is_file():
            raise ValueError(f"{folder} has no results.csv yet: the study is not finished (rerun its command "
                             "to continue it)")
        kind = study_kind(settings)
        rows = _sweep_rows(folder, settings) if kind == "sweep" else _csv_rows(folder / "results.csv")
        software = folder_software(folder)
    else:
        raise ValueError(f"{folder} is not a results folder of sweep, explore, pareto or reproduce "
                         "(no settings.json, pareto.json or reproduction.json)")
    table = _table(rows)
    units = {k: unit_of(k) for k in table}
    if frame or frame is None:
        try:
            import pandas as pd
        except ImportError:
            if frame:
                raise ValueError("frame=True needs pandas (pip install pandas); frame=False gives a dict "
                                 "of NumPy arrays") from None
        else:
            table = pd.DataFrame({k: (v.astype(str) if v.dtype == object else v) for k, v in table.items()})
    return StudyResults(kind=kind, path=folder, table=table, settings=settings, units=units, software=software)


__all__ = ["KINDS", "StudyResults", "load_study", "unit_of"]
