"""The paper's 36-case gait-optimisation sweep (Table I × 3 repeats × 40 EPHE updates), resumable.

Python API::

    from mubot_jax.study.sweep import SweepSettings, run_sweep
    from mubot_jax.campaign.report import write_report
    run_sweep(SweepSettings(), "results/sweep")            # the paper protocol
    write_report("results/sweep")                          # Figs. 4-7 and summary.md
    run_sweep(SweepSettings.quick(), "/tmp/q")             # a smoke run

The cases are points of the study engine (:mod:`mubot_jax.study.engine`, which ``mubot-jax
explore`` runs too).  Per NoA group, each EPHE update is ONE :func:`~mubot_jax.optimise.policy_search.ephe_update` over
every rollout of every selected case and repeat (``stack_models``: one model per rollout).  After every update
the group's EPHE states and learning curves are checkpointed atomically; each update's PRNG key
is derived from (seed, NoA, case, repeat, update index), so an interrupted run continues exactly
where it stopped and gives bit-identical results.  Results-folder layout: docs/ephe.md.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import engine
from .engine import EFFICIENCY_COLUMNS, EFFICIENCY_KEYS, SWIMMING_NUMBER_COLUMNS
from ..io import DamagedFile, atomic_write_json, read_json, write_csv
from .cases import (COIL_RESISTANCE, FIN_STIFFNESS_RATIO, HM_ORDER, HYDRO_PRESETS, NOA_ORDER, PAPER_AR, PAPER_CD,
                       PAPER_CF, STIFFNESS_ORDER, case_name, k_hat_nmm, make_model, parse_hm,
                       static_joint_amplitude_rad)
from .settings import ModelOptions, SearchProtocol, split_fields

SettingsMismatch = engine.SettingsMismatch  # the results folder was made with different settings
FORMAT_VERSION = 1
#: Settings added to format 1 after its first folders were written, with the value a folder whose
#: settings.json lacks the key was made with (the model before the option existed).
LEGACY_SETTINGS = {"pressure_planes": "every_plane", "stiffness_scale": "ar4", "fin_stiffness_ratio": FIN_STIFFNESS_RATIO,
                   "refine": False}
#: the design every case shares (the Table I cases differ in NoA, stiffness and HM only)
DESIGN_FIELDS = ("ar", "cf", "cd", "resistance", "fin_stiffness_ratio")
#: settings.json's layout (flat, in the order folders have always had it)
_DICT_ORDER = ("noa", "stiffness", "hm", "repeats", "updates", "rollouts", "elite", "duration", "window", "dt", "seed",
               "ar", "cf", "cd", "resistance", "amplitude_max", "frequency_min", "frequency_max", "sigma_floor",
               "negative_rewards", "pressure_planes", "stiffness_scale", "fin_stiffness_ratio", "refine")


@dataclasses.dataclass(frozen=True, init=False)
class SweepSettings:
    """Everything that determines a sweep's results (stored as ``settings.json``).

    noa, stiffness, hm: the Table I cases (their product; one value may be given bare).
    ar, cf, cd, resistance, fin_stiffness_ratio: the design every case shares.
    protocol: the :class:`~mubot_jax.study.settings.SearchProtocol` (the paper's by default).
    model_options: the :class:`~mubot_jax.study.settings.ModelOptions` (pressure planes, stiffness scale).
    Any protocol or model-option field may also be given by name (``SweepSettings(updates=5,
    pressure_planes="no_nose")``), changing the given or default object; :func:`dataclasses.replace`
    takes them the same way.
    """

    noa: tuple = NOA_ORDER
    stiffness: tuple = STIFFNESS_ORDER
    hm: tuple = HM_ORDER
    ar: float = PAPER_AR
    cf: float = PAPER_CF
    cd: float = PAPER_CD
    resistance: float = COIL_RESISTANCE
    fin_stiffness_ratio: float = FIN_STIFFNESS_RATIO
    protocol: SearchProtocol = SearchProtocol()
    model_options: ModelOptions = ModelOptions()

    def __init__(self, noa=NOA_ORDER, stiffness=STIFFNESS_ORDER, hm=HM_ORDER, ar=PAPER_AR, cf=PAPER_CF, cd=PAPER_CD,
                 resistance=COIL_RESISTANCE, fin_stiffness_ratio=FIN_STIFFNESS_RATIO, protocol=None,
                 model_options=None, **fields):
        protocol, model_options, unknown = split_fields(dict(fields), protocol, model_options)
        if unknown:
            raise TypeError(f"SweepSettings got unknown field(s): {', '.join(sorted(unknown))}")
        values = dict(noa=noa, stiffness=stiffness, hm=hm)
        for name, v in values.items():  # one value may be given bare: noa=4, stiffness="H"
            if isinstance(v, (str, int, np.integer)):
                values[name] = (v,)
            elif not isinstance(v, (tuple, list)):
                raise ValueError(f"{name} must be a value or a tuple of values, got {v!r}")
        if any(isinstance(n, bool) or not isinstance(n, (int, np.integer)) for n in values["noa"]):
            raise ValueError(f"noa must be distinct integers >= 1, got {noa!r}")
        noas = tuple(int(n) for n in values["noa"])
        if not noas or any(n < 1 for n in noas) or len(set(noas)) != len(noas):
            raise ValueError(f"noa must be distinct integers >= 1, got {noa!r}")
        st = tuple(str(s).strip().upper() for s in values["stiffness"])
        if not st or any(s not in STIFFNESS_ORDER for s in st) or len(set(st)) != len(st):
            raise ValueError(f"stiffness must be distinct values of H, M, L, got {stiffness!r}")
        hms = tuple(parse_hm(h) for h in values["hm"])
        if not hms or len(set(hms)) != len(hms):
            raise ValueError(f"hm must be distinct, got {hm!r}")
        if not (isinstance(resistance, (int, float)) and math.isfinite(resistance) and resistance > 0):
            raise ValueError(f"resistance must be a finite number of ohms > 0, got {resistance!r}")
        design = {"ar": ar, "cf": cf, "cd": cd, "fin_stiffness_ratio": fin_stiffness_ratio}
        for name, v in design.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= (0 if name != "ar" else 1e-9)):
                raise ValueError(f"{name} must be a finite number {'> 0' if name == 'ar' else '>= 0'}, got {v!r}")
        for name, v in (("noa", noas), ("stiffness", st), ("hm", hms), ("resistance", resistance),
                        *((k, float(v)) for k, v in design.items()), ("protocol", protocol),
                        ("model_options", model_options)):
            object.__setattr__(self, name, v)

    @classmethod
    def quick(cls, **overrides) -> "SweepSettings":
        """A smoke preset (< 1 minute): NoA 2, 2 cases, 2 repeats, 2 updates × 8 rollouts, 1 s swims."""
        base = dict(noa=(2,), stiffness=("H",), hm=("HM-3", "HM-4"), protocol=SearchProtocol.quick())
        return cls(**{**base, **overrides})

    def cases(self):
        return [(s, h) for s in self.stiffness for h in self.hm]

    def to_dict(self) -> dict:
        flat = {**{k: getattr(self, k) for k in ("noa", "stiffness", "hm", *DESIGN_FIELDS)},
                **dataclasses.asdict(self.protocol), **dataclasses.asdict(self.model_options)}
        d = {k: list(flat[k]) if isinstance(flat[k], tuple) else flat[k] for k in _DICT_ORDER}
        d["dtype"] = jnp.dtype(jnp.result_type(float)).name
        d["format"] = FORMAT_VERSION
        return d


def check_settings(out: Path, settings: SweepSettings) -> dict:
    """Create ``settings.json`` or refuse a folder made with different settings (a folder from
    before a setting existed counts as made with its :data:`LEGACY_SETTINGS` value)."""
    return engine.check_settings(out, settings, legacy=LEGACY_SETTINGS)


# ---- the cases ----------------------------------------------------------------------------------


def settings_case_model(settings: SweepSettings, noa: int, stiffness: str, hm: str):
    """The model of one case under ``settings`` (the shared design and the model options)."""
    return make_model(noa, stiffness, hm, ar=settings.ar, cf=settings.cf, cd=settings.cd,
                      resistance=settings.resistance, fin_stiffness_ratio=settings.fin_stiffness_ratio,
                      options=settings.model_options)


def case_points(settings: SweepSettings, noa: int) -> list:
    """The cases of one NoA group as the engine's points, with their Table I stream codes: a
    case's code is its position in (STIFFNESS_ORDER × HM_ORDER), whichever cases are selected."""
    return [engine.Point(name=case_name(noa, s, h), model=settings_case_model(settings, noa, s, h),
                         stream=STIFFNESS_ORDER.index(s) * len(HM_ORDER) + HM_ORDER.index(h))
            for s, h in settings.cases()]


# ---- finalisation: per-case analyses, JSON, CSV --------------------------------------------------


def _finalize_group(settings, out, noa, points, log=None):
    """Analyse one finished NoA group, write its case records; returns (records, results.csv rows)."""
    records, rows = [], []
    for ((s, h), point, reps) in zip(settings.cases(), points,
                                      engine.analyse_group(settings.protocol, out, noa, points, log=log)):
        model = point.model
        bl = float(model.body_length)
        best = engine.best_repeat(reps)
        ab = reps[best]["analysis"]
        summary = {
            "best_repeat": best,
            "speed_cm_s": reps[best]["final_speed_cm_s"],
            "speed_BL_s": reps[best]["final_speed_BL_s"],
            # over the repeats with a result (NaN, stored as null, when none has one)
            **engine.speed_stats(reps),
            "wavelength_m": ab.get("wavelength_m"),
            "waves_per_segment": ab.get("waves_per_segment"),
            "wavelength_midline_m": ab.get("wavelength_midline_m"),
            "A_bar_over_l": ab.get("A_bar_over_l"),
            "U_over_lf": ab.get("U_over_lf"),
            "frequency_Hz": reps[best]["best_gait"]["frequency_Hz"],
            "thrust_total_N": ab.get("thrust_total_N"),
            "tail_torque_rms_Nm": ab.get("tail_torque_rms_Nm"),
            "drag_thrust_per_link_N": ab.get("drag_thrust_per_link_N"),
            "balancing_mechanism": engine.balancing(ab["thrust_total_N"]) if ab.get("thrust_total_N") else None,
            # efficiency of the best repeat's gait (docs/model.md, Efficiency)
            **{k: ab.get(k) for k in EFFICIENCY_KEYS},
            # the best gait's Strouhal and Reynolds numbers (mubot_jax.study.analysis)
            **{key: ab.get(key) for key, _ in SWIMMING_NUMBER_COLUMNS.values()},
            # EPHE's own result, the repeats' spread and the optimum's certificate
            **engine.optimum_summary(reps, best),
        }
        ca, cp = HYDRO_PRESETS[h]
        static_joint = static_joint_amplitude_rad(model, settings.protocol.amplitude_max)  # the regime parameter
        record = {
            "case": {"name": case_name(noa, s, h), "noa": noa, "stiffness": s, "hm": h, "ca": ca, "cp": cp,
                     "k_hat_nmm": float(k_hat_nmm(model, settings.model_options)),
                     "ar": settings.ar, "cf": settings.cf,
                     "cd": settings.cd, "segment_length_m": float(model.segment_length), "body_length_m": bl,
                     "stiffness_scale": settings.model_options.stiffness_scale, "stiffness_nm_per_rad": float(model.joint_stiffness),
                     "static_joint_amplitude_rad": static_joint,
                     "pressure_planes": settings.model_options.pressure_planes,
                     "fin_stiffness_ratio": settings.fin_stiffness_ratio},
            "settings": settings.to_dict(),
            "summary": summary,
            "repeats": reps,
        }
        atomic_write_json(out / "cases" / f"{case_name(noa, s, h)}.json", record)
        records.append(record)
        for rp in reps:
            a = rp["analysis"]
            rows.append({
                "noa": noa, "stiffness": s, "hm": h, "repeat": rp["repeat"],
                "speed_cm_s": rp["final_speed_cm_s"], "speed_BL_s": rp["final_speed_BL_s"],
                "frequency_Hz": rp["best_gait"]["frequency_Hz"],
                # one column per actuator (filled up to the sweep's largest NoA by _csv_rows)
                **{f"amplitude_V_{j + 1}": float(v) for j, v in enumerate(rp["best_gait"]["amplitude_V"])},
                **{f"phase_cycles_{j + 1}": float(v) for j, v in enumerate(rp["best_gait"]["phase_cycles"])},
                "wavelength_cm": (a.get("wavelength_m") or float("nan")) * 100,
                "waves_per_segment": a.get("waves_per_segment"),
                "A_bar_over_l": a.get("A_bar_over_l"), "U_over_lf": a.get("U_over_lf"),
                **{f"thrust_{k}_mN": v * 1e3 for k, v in (a.get("thrust_total_N") or {}).items()},
                **{f"tail_torque_{k}_uNm": v * 1e6 for k, v in (a.get("tail_torque_rms_Nm") or {}).items()
                   if k not in AXIAL_MECHANISMS},
                "best_sampled_cm_s": rp["best_sampled"]["reward_m_s"] * 100, "n_invalid": rp["n_invalid"],
                # columns added after format 1's first folders: at the end, so the old ones keep their places
                "wavelength_midline_cm": (a.get("wavelength_midline_m") or float("nan")) * 100,
                "static_joint_amplitude_rad": static_joint,
                **{col: (None if a.get(key) is None else a.get(key) * f) for col, (key, f) in EFFICIENCY_COLUMNS.items()},
                **{col: (None if a.get(key) is None else a.get(key) * f) for col, (key, f) in SWIMMING_NUMBER_COLUMNS.items()},
                **engine.optimum_columns(rp),
            })
    return records, rows



#: mechanisms whose force on the fin has no moment about the fin joint: Eq. 5's boundary pressure
#: acts on the AMV planes normal to the link axis and Eq. 7's friction along it, so their tail
#: torques are zero by construction — kept in the case records, left out of results.csv
AXIAL_MECHANISMS = ("pressure", "friction")


def _csv_rows(rows: list, max_noa: int) -> list:
    """The rows of results.csv with the per-actuator columns of every NoA in the same place (blank
    beyond a row's own NoA): amplitude_V_1..N, then phase_cycles_1..N, where the gait goes."""
    out = []
    for r in rows:
        row = {}
        for k, v in r.items():
            if k.startswith(("amplitude_V_", "phase_cycles_")):
                continue
            if k == "wavelength_cm":  # the gait's columns go just before the analysis
                row.update({f"amplitude_V_{j}": r.get(f"amplitude_V_{j}") for j in range(1, max_noa + 1)})
                row.update({f"phase_cycles_{j}": r.get(f"phase_cycles_{j}") for j in range(1, max_noa + 1)})
            row[k] = v
        out.append(row)
    return out


#: what every case record holds (the report, the scorecard and the calibration read these); a
#: value may be None (no valid result) but the key must be there
CASE_KEYS = ("name", "noa", "stiffness", "hm")
SUMMARY_KEYS = ("best_repeat", "speed_cm_s", "speed_BL_s", "speed_cm_s_mean", "frequency_Hz", "wavelength_m",
                "waves_per_segment", "thrust_total_N", "tail_torque_rms_Nm", "drag_thrust_per_link_N",
                "balancing_mechanism")


def _number_or_none(v) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def read_case(path) -> dict:
    """One case record (``cases/<name>.json``), checked: :class:`DamagedFile` naming the file and
    the first thing wrong when it is not a readable record of one case."""
    path = Path(path)
    rec = read_json(path, "case record")

    def damaged(what):
        return DamagedFile(f"case record {path} {what}; rerun the sweep into this folder to rewrite it "
                           f"(delete {path.parent.parent / FINISHED_FILE} first) or delete the file")

    if not isinstance(rec, dict) or not all(isinstance(rec.get(k), dict) for k in ("case", "summary")):
        raise damaged("lacks its 'case' or 'summary' object")
    case, summary = rec["case"], rec["summary"]
    missing = [f"case.{k}" for k in CASE_KEYS if k not in case] + [f"summary.{k}" for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise damaged(f"lacks {', '.join(missing)}")
    if case["name"] != path.stem:
        raise damaged(f"is named {case['name']!r} inside")
    if not (isinstance(case["noa"], int) and case["noa"] >= 1) or case["stiffness"] not in STIFFNESS_ORDER \
            or case["hm"] not in HM_ORDER or case_name(case["noa"], case["stiffness"], case["hm"]) != case["name"]:
        raise damaged(f"has an impossible case {({k: case[k] for k in CASE_KEYS})}")
    bad = [k for k in ("speed_cm_s", "speed_BL_s", "speed_cm_s_mean", "frequency_Hz", "wavelength_m",
                       "waves_per_segment") if not _number_or_none(summary[k])]
    # the mechanisms' thrusts and torques (by name) and the drag thrust per link (a list), None for a
    # case without a valid result: the report and figures index them, so text in their place was an
    # AttributeError there instead of this file named
    bad += [k for k in ("thrust_total_N", "tail_torque_rms_Nm") if not (
        summary[k] is None or isinstance(summary[k], dict) and all(_number_or_none(v) for v in summary[k].values()))]
    if not (summary["drag_thrust_per_link_N"] is None or isinstance(summary["drag_thrust_per_link_N"], list)
            and all(_number_or_none(v) for v in summary["drag_thrust_per_link_N"])):
        bad.append("drag_thrust_per_link_N")
    if bad:
        raise damaged(f"has non-numeric {', '.join('summary.' + k for k in bad)}")
    if not (summary["balancing_mechanism"] is None or isinstance(summary["balancing_mechanism"], str)):
        raise damaged(f"names balancing mechanism {summary['balancing_mechanism']!r}, not a mechanism's name")
    reps = rec.get("repeats")
    if not (isinstance(reps, list) and reps and all(isinstance(r, dict) and _number_or_none(r.get("final_speed_cm_s"))
                                                     and isinstance(r.get("best_gait"), dict) for r in reps)):
        raise damaged("lacks its list of repeats (each with final_speed_cm_s and best_gait)")
    if not (isinstance(summary["best_repeat"], int) and 0 <= summary["best_repeat"] < len(reps)):
        raise damaged(f"names best repeat {summary['best_repeat']!r} of {len(reps)}")
    return rec


FINISHED_FILE = engine.FINISHED_FILE
#: bump when :func:`~mubot_jax.study.analysis.analyze` or the case records change (:class:`~engine.Study`)
ANALYSIS_VERSION = 6  # 3: results.csv with one column per actuator, no always-zero torques; 4: efficiency;
#                        5: Strouhal and Reynolds numbers; 6: EPHE's result, the spread and the certificate


class SweepStudy(engine.Study):
    """The Table I sweep as a study of the engine: one point per case, case records, results.csv."""

    derived_files = ("results.csv", "cases/*.json")

    noun = "sweep"
    analysis_version = ANALYSIS_VERSION
    legacy_settings = LEGACY_SETTINGS

    def groups(self) -> dict:
        return {noa: case_points(self.settings, noa) for noa in self.settings.noa}

    def finished_records(self, out: Path, log):
        records = []
        for n in self.settings.noa:
            for s, h in self.settings.cases():
                path = out / "cases" / f"{case_name(n, s, h)}.json"
                if not path.is_file():
                    return None
                try:
                    records.append(read_case(path))
                except DamagedFile as exc:
                    if log is not None:
                        print(f"{exc.args[0].split(';')[0]}; re-analysing the sweep from its checkpoints", file=log)
                    return None
        return records

    def finalise(self, out: Path, groups: dict, log=None) -> list:
        records, rows = [], []
        for noa, points in groups.items():
            recs, group_rows = _finalize_group(self.settings, out, noa, points, log)
            records += recs
            rows += group_rows
        write_csv(out / "results.csv", _csv_rows(rows, max(self.settings.noa)))
        return records

    def summarise(self, out: Path, records: list) -> dict:
        rows = sum(len(r["repeats"]) for r in records)
        return {"rows": rows, "done": f"{rows} case×repeat rows", **engine.failures(records, "case")}


def run_sweep(settings: SweepSettings, out="results/sweep", *, progress: bool = True,
              stop_after_updates: int | None = None, callback=None, log="stderr") -> dict:
    """Run (or continue) a sweep into ``out``: checkpoints, ``cases/*.json`` and ``results.csv``
    (:func:`~mubot_jax.study.engine.run_study`; its arguments).  Returns a dict with ``complete`` and
    timing; once complete also ``rows``, ``no_result`` (cases none of whose repeats has a finite
    speed) and ``diverged`` (case name → non-finite rewards its searches met, cases with any).
    Figures and ``summary.md`` are the report's (:func:`mubot_jax.campaign.report.write_report`)."""
    res = engine.run_study(SweepStudy(settings), out, progress=progress, stop_after_updates=stop_after_updates,
                           callback=callback, log=log)
    res.pop("done", None)
    return res
