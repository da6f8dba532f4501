"""Gait-optimised design-space studies: EPHE at every point of a grid of control parameters.

The paper's future work ("only three sample values were used" for the stiffness; "only three
control parameters out of the five") as a command: ``mubot-jax explore`` takes a grid over NoA,
K̂b, Γ(N+1), AR, HM / C_a / C_p, C_f, C_d, R and the voltage cap (:mod:`mubot_jax.study.grid`),
optimises the gait of every point with the paper's EPHE protocol (or a chosen budget), and writes
one row per point and repeat.  It runs on the sweep's engine (:mod:`mubot_jax.study.engine`): all
points of one NoA are one batched call per EPHE update, checkpointed, resumable bit-identically;
the Table I sweep is the grid ``noa=2,4,6 stiffness=H,M,L hm=HM-1..HM-4`` (the ``sweep`` preset),
and gives the sweep's numbers.

Python API::

    from mubot_jax.study.explore import ExploreSettings, run_explore
    res = run_explore(ExploreSettings(), "results/explore")        # the default stiffness study
    s = ExploreSettings(grid=(("noa", (4,)), ("stiffness", (0.03, 0.06, 0.12)), ("fin_ratio", (1.0, 5.0))))
    run_explore(s, "results/k_gamma", progress=False)

Results folder: ``settings.json``, ``checkpoints/noa<N>.npz``, ``points/<name>.json`` (every repeat
with its gait, learning curve and analysis), ``results.csv`` (one row per point × repeat, units in
the column names), ``results.json`` (one entry per point), ``finished.json`` and the figures of
:mod:`mubot_jax.presentation.explore_figures`.

Sampling noise: points that differ only in continuous parameters draw the same EPHE noise (common
random numbers, :class:`~mubot_jax.study.engine.Point`), so a curve over a dense axis shows the
parameter's effect, not the sampler's luck; Table I's labelled cases keep the sweep's streams.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import jax.numpy as jnp

from . import engine
from .grid import COLUMNS, DEFAULT_GRID_SPECS, FIXED, PARAMETERS, PRESETS, format_value, grid_size, parse_grid
from ..io import DamagedFile, atomic_write_json, read_json, write_csv
from .cases import HM_ORDER, STIFFNESS_ORDER, STIFFNESS_PRESETS_NMM, make_model, static_joint_amplitude_rad
from .settings import ModelOptions, SearchProtocol, split_fields

FORMAT = "mubot-jax explore 1"
FINISHED_FILE = engine.FINISHED_FILE
#: bump when the records or the analysis change, so finished folders are re-analysed once
ANALYSIS_VERSION = 4  # 2: efficiency; 3: Strouhal and Reynolds numbers; 4: EPHE's result, spread, certificate
#: stream code of points with a numeric stiffness: 16 + the HM's index (after Table I's 12 codes)
_CRN_BASE = 16
#: settings.json's layout (flat, in the order folders have always had it)
_DICT_ORDER = ("grid", "repeats", "updates", "rollouts", "elite", "duration", "window", "dt", "seed", "amplitude_max",
               "frequency_min", "frequency_max", "sigma_floor", "negative_rewards", "stiffness_scale", "pressure_planes",
               "refine")
#: settings added after the format's first folders, with the value a folder lacking the key was made with
LEGACY_SETTINGS = {"refine": False}


def _grid_tuple(grid) -> tuple:
    """A grid given as specs, a mapping or axis pairs → the checked, normalised axis tuple."""
    if isinstance(grid, str):
        grid = (grid,)
    if isinstance(grid, dict):
        grid = tuple(grid.items())
    grid = tuple(grid)
    if all(isinstance(a, str) for a in grid):
        return parse_grid(grid)
    specs = []
    for axis in grid:
        if not (isinstance(axis, (tuple, list)) and len(axis) == 2):
            raise ValueError(f"grid axes must be (name, values) pairs or NAME=SPEC strings, got {axis!r}")
        name, values = axis
        values = (values,) if isinstance(values, (str, int, float)) else tuple(values)
        specs.append(f"{name}=" + ",".join(format_value(v) if isinstance(v, str) else repr(v) for v in values))
    return parse_grid(specs)


@dataclasses.dataclass(frozen=True, init=False)
class ExploreSettings:
    """Everything that determines an explore study's results (stored as ``settings.json``).

    grid: the axes ``((name, values), …)`` (or ``NAME=SPEC`` strings, or a dict): names from
      :data:`mubot_jax.study.grid.PARAMETERS`; a parameter that is not an axis takes its
      :data:`~mubot_jax.study.grid.FIXED` value (NoA 4, H, HM-4, the paper's design).  Default: the
      stiffness study (:data:`~mubot_jax.study.grid.DEFAULT_GRID_SPECS`).
    protocol: the :class:`~mubot_jax.study.settings.SearchProtocol` (the paper's by default).
    model_options: the :class:`~mubot_jax.study.settings.ModelOptions` (docs/model.md §1.1, §3.2.1).
    Protocol and model-option fields may also be given by name, as :class:`~mubot_jax.study.sweep.SweepSettings` takes them.
    """

    grid: tuple = DEFAULT_GRID_SPECS
    protocol: SearchProtocol = SearchProtocol()
    model_options: ModelOptions = ModelOptions()

    def __init__(self, grid=DEFAULT_GRID_SPECS, protocol=None, model_options=None, **fields):
        protocol, model_options, unknown = split_fields(dict(fields), protocol, model_options)
        if unknown:
            raise TypeError(f"ExploreSettings got unknown field(s): {', '.join(sorted(unknown))}")
        object.__setattr__(self, "grid", _grid_tuple(grid))
        object.__setattr__(self, "protocol", protocol)
        object.__setattr__(self, "model_options", model_options)

    @classmethod
    def preset(cls, name: str, **overrides) -> "ExploreSettings":
        """``"stiffness"`` (the default study), ``"sweep"`` (Table I: the sweep's 36 cases) or
        ``"quick"`` (a smoke run: 3 points, 2 repeats, 2 updates × 8 rollouts, 1 s swims)."""
        if name not in PRESETS:
            raise ValueError(f"unknown explore preset {name!r}; known: {', '.join(PRESETS)}")
        base = dict(grid=PRESETS[name])
        if name == "quick":
            base["protocol"] = SearchProtocol.quick()
        return cls(**{**base, **overrides})

    # ---- the grid ------------------------------------------------------------------------------------
    @property
    def axes(self) -> dict:
        return dict(self.grid)

    @property
    def noa(self) -> tuple:
        return self.axes.get("noa", (FIXED["noa"],))

    @property
    def n_points(self) -> int:
        return grid_size(self.grid)

    def point_values(self, noa: int) -> list:
        """The parameter values of the points of one NoA group: dicts over every parameter, in the
        grid's order (later axes vary fastest)."""
        axes = [(n, v) for n, v in self.grid if n != "noa"]
        out = []
        for combo in itertools.product(*(v for _, v in axes)):
            values = {**FIXED, "noa": noa, **dict(zip((n for n, _ in axes), combo))}
            out.append(values)
        return out

    def points(self, noa: int) -> list:
        return [point(values, self) for values in self.point_values(noa)]

    def to_dict(self) -> dict:
        flat = {"grid": [[n, list(v)] for n, v in self.grid], **dataclasses.asdict(self.protocol),
                **dataclasses.asdict(self.model_options)}
        d = {k: flat[k] for k in _DICT_ORDER}
        d["dtype"] = jnp.dtype(jnp.result_type(float)).name
        d["format"] = FORMAT
        return d


def point_name(values: dict, grid) -> str:
    """File-safe name of a point: its NoA and the values of the grid's other axes, e.g.
    ``noa4_stiffness-0.0625_hm-HM-4``."""
    parts = [f"noa{values['noa']}"] + [f"{n}-{format_value(values[n])}" for n, _ in grid if n != "noa"]
    return "_".join(parts)


def point_model(values: dict, model_options: ModelOptions):
    """The :class:`~mubot_jax.physics.model.Model` of a point (``make_model`` with its values: those
    of :meth:`ExploreSettings.point_values`, or a point record's ``point``) under the study's model
    options."""
    return make_model(values["noa"], values["stiffness"], values["hm"], ca=values["ca"], cp=values["cp"],
                      ar=values["ar"], cf=values["cf"], cd=values["cd"], resistance=values["resistance"],
                      fin_stiffness_ratio=values["fin_ratio"], options=model_options)


def point_stream(values: dict) -> int:
    """A point's EPHE stream code: Table I's case code for a labelled stiffness (the sweep's
    stream), else 16 + the HM's index — common random numbers along every continuous axis."""
    h = HM_ORDER.index(values["hm"])
    if isinstance(values["stiffness"], str):
        return STIFFNESS_ORDER.index(values["stiffness"]) * len(HM_ORDER) + h
    return _CRN_BASE + h


def point(values: dict, settings: ExploreSettings) -> engine.Point:
    return engine.Point(name=point_name(values, settings.grid), model=point_model(values, settings.model_options),
                        stream=point_stream(values), amplitude_max=values["cap"])


def _k_hat(values) -> float:
    s = values["stiffness"]
    return STIFFNESS_PRESETS_NMM[s] if isinstance(s, str) else float(s)


# ---- records -------------------------------------------------------------------------------------



def _nan(x):
    return float("nan") if x is None else x


def _point_record(values, point, reps, settings):
    model = point.model
    best = engine.best_repeat(reps)
    ab = reps[best]["analysis"]
    cap = settings.protocol.amplitude_max if values["cap"] is None else values["cap"]
    params = {
        "noa": values["noa"],
        "stiffness": values["stiffness"],
        "k_hat_nmm": _k_hat(values),
        "fin_ratio": values["fin_ratio"], "ar": values["ar"], "hm": values["hm"],
        "ca": float(model.ca), "cp": float(model.cp), "cf": values["cf"], "cd": values["cd"],
        "resistance": values["resistance"], "cap": cap,
        "joint_stiffness_nm_per_rad": float(model.joint_stiffness),
        "body_length_m": float(model.body_length),
        "static_joint_amplitude_rad": static_joint_amplitude_rad(model, cap),
    }
    summary = {
        "best_repeat": best,
        "speed_cm_s": reps[best]["final_speed_cm_s"],
        "speed_BL_s": reps[best]["final_speed_BL_s"],
        **engine.speed_stats(reps),
        "frequency_Hz": reps[best]["best_gait"]["frequency_Hz"],
        "wavelength_m": ab.get("wavelength_m"),
        "waves_per_segment": ab.get("waves_per_segment"),
        "thrust_total_N": ab.get("thrust_total_N"),
        "balancing_mechanism": engine.balancing(ab["thrust_total_N"]) if ab.get("thrust_total_N") else None,
        **{key: ab.get(key) for key, _ in engine.EFFICIENCY_COLUMNS.values()},
        **{key: ab.get(key) for key, _ in engine.SWIMMING_NUMBER_COLUMNS.values()},
        **engine.optimum_summary(reps, best),
    }
    return {"point": {"name": point.name, **params}, "summary": summary, "repeats": reps}


def _rows(record, max_noa):
    p, reps = record["point"], record["repeats"]
    rows = []
    for rp in reps:
        a = rp["analysis"]
        g = rp["best_gait"]
        row = {COLUMNS[n]: (p["k_hat_nmm"] if n == "stiffness" else p[n]) for n in PARAMETERS}
        row.update({
            "stiffness_label": p["stiffness"] if isinstance(p["stiffness"], str) else "",
            "joint_stiffness_Nm_per_rad": p["joint_stiffness_nm_per_rad"],
            "body_length_m": p["body_length_m"],
            "point": p["name"], "repeat": rp["repeat"], "best_repeat": int(rp["repeat"] == record["summary"]["best_repeat"]),
            "speed_cm_s": rp["final_speed_cm_s"], "speed_BL_s": rp["final_speed_BL_s"],
            "frequency_Hz": g["frequency_Hz"],
            **{f"amplitude_V_{j + 1}": (float(g["amplitude_V"][j]) if j < len(g["amplitude_V"]) else None)
               for j in range(max_noa)},
            **{f"phase_cycles_{j + 1}": (float(g["phase_cycles"][j]) if j < len(g["phase_cycles"]) else None)
               for j in range(max_noa)},
            "wavelength_cm": _nan(a.get("wavelength_m")) * 100,
            "waves_per_segment": a.get("waves_per_segment"),
            **{f"thrust_{k}_mN": v * 1e3 for k, v in (a.get("thrust_total_N") or {}).items()},
            **{col: (None if a.get(key) is None else a.get(key) * f) for col, (key, f) in engine.EFFICIENCY_COLUMNS.items()},
            "best_sampled_cm_s": rp["best_sampled"]["reward_m_s"] * 100, "n_invalid": rp["n_invalid"],
            # added after the first folders: at the end, so the older columns keep their places
            **{col: (None if a.get(key) is None else a.get(key) * f) for col, (key, f) in engine.SWIMMING_NUMBER_COLUMNS.items()},
            **engine.optimum_columns(rp),
        })
        rows.append(row)
    return rows


def read_point(path) -> dict:
    """One point record (``points/<name>.json``), checked: :class:`DamagedFile` when it is not."""
    path = Path(path)
    rec = read_json(path, "explore point record")
    ok = (isinstance(rec, dict) and isinstance(rec.get("point"), dict) and isinstance(rec.get("summary"), dict)
          and isinstance(rec.get("repeats"), list) and rec["point"].get("name") == path.stem)
    if not ok:
        raise DamagedFile(f"point record {path} is not a record of point {path.stem}; delete it and "
                          f"{path.parent.parent / FINISHED_FILE}, then rerun the same command to rewrite it")
    return rec


def load_points(out) -> list:
    """Every point record of a finished explore folder, in the grid's order."""
    out = Path(out)
    index = read_json(out / "results.json", "explore results (results.json)")
    if not (isinstance(index, dict) and isinstance(index.get("points"), list)):
        raise DamagedFile(f"{out / 'results.json'} does not list the points; rerun the same command to rewrite it")
    return [read_point(out / "points" / f"{p['name']}.json") for p in index["points"]]


class ExploreStudy(engine.Study):
    """An explore grid as a study of the engine: point records, results.csv, results.json."""

    derived_files = ("results.csv", "results.json", "points/*.json")

    noun = "explore study"
    analysis_version = ANALYSIS_VERSION
    legacy_settings = LEGACY_SETTINGS

    def groups(self) -> dict:
        return {noa: self.settings.points(noa) for noa in self.settings.noa}

    def finished_records(self, out: Path, log):
        try:
            return load_points(out)
        except (DamagedFile, OSError):
            return None

    def finalise(self, out: Path, groups: dict, log=None) -> list:
        settings = self.settings
        records, rows = [], []
        max_noa = max(settings.noa)
        for noa, points in groups.items():
            analysed = engine.analyse_group(settings.protocol, out, noa, points, log=log)
            for values, p, reps in zip(settings.point_values(noa), points, analysed):
                rec = _point_record(values, p, reps, settings)
                rec["settings"] = settings.to_dict()
                atomic_write_json(out / "points" / f"{p.name}.json", rec)
                records.append(rec)
                rows += _rows(rec, max_noa)
        write_csv(out / "results.csv", rows)
        atomic_write_json(out / "results.json", {
            "format": FORMAT, "grid": [[n, list(v)] for n, v in settings.grid],
            "points": [{**r["point"], **{k: v for k, v in r["summary"].items() if k != "thrust_total_N"},
                        "thrust_total_N": r["summary"]["thrust_total_N"]} for r in records]})
        return records

    def summarise(self, out: Path, records: list) -> dict:
        return {"points": len(records), "rows": sum(len(r["repeats"]) for r in records),
                "done": f"{len(records)} points × {self.settings.protocol.repeats} repeats",
                **engine.failures(records, "point"), "records": records}


def run_explore(settings: ExploreSettings, out="results/explore", *, progress: bool = True,
                stop_after_updates: int | None = None, callback=None, log="stderr") -> dict:
    """Run (or continue) an explore study into ``out`` (:func:`~mubot_jax.study.engine.run_study`;
    its arguments).  Returns a dict: ``complete``, ``rollouts`` (run in this call), ``wall_s``; once
    complete also ``rollouts_per_s``, ``points`` (count), ``rows``, ``no_result`` (names of points
    none of whose repeats has a finite speed), ``diverged`` (point name → non-finite rewards met by
    its searches, points with any) and ``records`` (the point records, as :func:`load_points` reads
    them back).  Figures: :func:`mubot_jax.presentation.explore_figures.write_figures`."""
    res = engine.run_study(ExploreStudy(settings), out, progress=progress, stop_after_updates=stop_after_updates,
                           callback=callback, log=log)
    res.pop("done", None)
    return res


def best_point(records) -> dict:
    """The record with the fastest best repeat (raises when none has a result)."""
    ok = [r for r in records if r["summary"]["speed_cm_s"] is not None and math.isfinite(r["summary"]["speed_cm_s"])]
    if not ok:
        raise ValueError("no point has a valid result")
    return max(ok, key=lambda r: r["summary"]["speed_cm_s"])
