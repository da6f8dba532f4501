"""The reproduction study: the claims scorecard under the default model and under each alternative
reading of the paper's ambiguities, every variant with the one calibrated number refitted.

For each variant (one model decision changed at a time, :data:`VARIANTS`):

1. **Fit** the voltage cap e_max on the paper's fastest case only (NoA 6 / HM-4 / H, 13.3 cm/s) by
   the paper's EPHE protocol — a bracketing search (:func:`fit_cap_bracketing`): start at the
   package's cap, step by a constant factor until two caps bracket the target, interpolate
   linearly.  Each trial is an ordinary resumable single-case sweep folder.
2. **Sweep** the 36 cases at the fitted cap (a resumable sweep folder), **report** it (figures,
   summary.md, scorecard.json) and **score** it (:mod:`mubot_jax.study.scorecard`).
3. **Predict** the paper's slowest case (NoA 2 / HM-2 / H, 4.32 cm/s) out of sample: it is never
   fitted.

:func:`run_reproduction` writes ``reproduction.json`` and ``reproduction.md`` (the table of
verdicts per claim and variant, the fitted caps, the out-of-sample check) into its folder;
``mubot-jax reproduce`` is the command, and docs/reproduction.md is its output.  Rerunning resumes.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from .calibration import case_speed, interpolate_crossing
from .io import atomic_write_bytes, atomic_write_json
from .protocol import PAPER, case_label, case_name
from .report import load_cases, write_report
from .scorecard import CLAIMS, scorecard
from .sweep import SweepSettings, run_sweep

#: One change at a time from the package's defaults: key (its folder) -> (label, SweepSettings fields).
VARIANTS = {
    "default": ("default model", {}),
    "every_plane": ("pressure on every AMV plane (the model before)", {"pressure_planes": "every_plane"}),
    "no_nose": ("pressure on every plane but the nose", {"pressure_planes": "no_nose"}),
    "ar2": ("stiffness K̃b = K̂b·AR² (Eq. 13 read with AR²)", {"stiffness_scale": "ar2"}),
}
#: the first cap of every variant's bracketing search, V (the cap fitted for the model before the
#: options existed; fixed here so that the trials do not move when the package's default cap does)
FIT_START_V = 2.68
#: the factor between successive caps of the bracketing search, and its most steps
FIT_STEP = 1.25
FIT_MAX_STEPS = 8


def _paper_case(tag: str) -> tuple:
    p = PAPER[tag]
    return p["noa"], p["stiffness"], p["hm"]


def _case_speed_cm_s(folder: Path, noa, stiffness, hm) -> float:
    v = case_speed(folder, noa, stiffness, hm)["speed_cm_s"]
    return float("nan") if v is None else float(v)


def fit_cap_bracketing(settings: SweepSettings, out, *, start: float, target_cm_s: float | None = None,
                       case=None, step: float = FIT_STEP, max_steps: int = FIT_MAX_STEPS,
                       progress: bool = True) -> dict:
    """The voltage cap (V, 0.01 V) at which ``case`` (default: the paper's fastest) swims at
    ``target_cm_s`` (default: the paper's speed for it) under ``settings``' protocol.

    Trials at ``start``, then ``start·step^k`` upwards or downwards until two successive caps
    bracket the target; linear interpolation between them.  Returns the trials and
    ``amplitude_max_V`` (None if no bracket within ``max_steps``)."""
    out = Path(out)
    noa, stiffness, hm = case or _paper_case("fastest")
    target = PAPER["fastest"]["speed_cm_s"] if target_cm_s is None else float(target_cm_s)
    trials = []

    def trial(cap):
        cap = round(float(cap), 3)
        s = dataclasses.replace(settings, noa=(noa,), stiffness=(stiffness,), hm=(hm,), amplitude_max=cap)
        folder = out / f"e_max_{cap:g}V"
        run_sweep(s, folder, progress=progress, log=None)
        speed = _case_speed_cm_s(folder, noa, stiffness, hm)
        trials.append({"amplitude_max_V": cap, "speed_cm_s": speed})
        return speed

    cap = float(start)
    speed = trial(cap)
    direction = 1.0 if speed < target else -1.0
    for _ in range(max_steps):
        nxt = cap * step**direction
        s2 = trial(nxt)
        if (s2 - target) * (speed - target) <= 0:
            break
        cap, speed = nxt, s2
    caps = [t["amplitude_max_V"] for t in trials]
    speeds = [t["speed_cm_s"] for t in trials]
    fitted = interpolate_crossing(caps[-2:], speeds[-2:], target) if len(trials) >= 2 else None
    return {"case": case_name(noa, stiffness, hm), "target_cm_s": target, "trials": trials,
            "amplitude_max_V": None if fitted is None else round(fitted, 2)}


def run_variant(base: SweepSettings, out, *, progress: bool = True) -> dict:
    """Fit, sweep, report and score one variant (``base`` holds its settings)."""
    out = Path(out)
    fit = fit_cap_bracketing(base, out / "fit", start=FIT_START_V, progress=progress)
    cap = fit["amplitude_max_V"]
    row = {"settings": {"pressure_planes": base.pressure_planes, "stiffness_scale": base.stiffness_scale},
           "fit": fit, "folder": str(out / "sweep")}
    if cap is None:
        row["scorecard"] = None
        return row
    s = dataclasses.replace(base, amplitude_max=cap)
    folder = out / "sweep"
    run_sweep(s, folder, progress=progress)
    write_report(folder)
    cases = load_cases(folder)
    card = scorecard(cases)
    row["scorecard"] = card
    noa, st, hm = _paper_case("slowest")
    slow = _case_speed_cm_s(folder, noa, st, hm)
    target = PAPER["slowest"]["speed_cm_s"]
    row["slowest_prediction"] = {"case": case_name(noa, st, hm), "speed_cm_s": slow, "paper_cm_s": target,
                                 "error": (slow - target) / target if math.isfinite(slow) else None}
    speeds = {c["case"]["name"]: c["summary"]["speed_cm_s"] for c in cases}
    finite = {k: v for k, v in speeds.items() if v is not None and math.isfinite(v)}
    if finite:
        row["fastest"] = max(finite, key=finite.get)
        row["slowest"] = min(finite, key=finite.get)
        row["fastest_cm_s"], row["slowest_cm_s"] = finite[row["fastest"]], finite[row["slowest"]]
    return row


def _f(x, nd=3):
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def markdown(rows: dict, command: str) -> str:
    """The study's report: verdicts per claim and variant, fitted caps, the out-of-sample check."""
    names = list(rows)
    labels = [rows[n].get("label", n) for n in names]
    lines = ["# Reproduction study: the paper's claims under each model decision", "",
             "Generated by `" + command + "` (each variant: the voltage cap refitted on the paper's fastest "
             "case, then the full 36-case sweep under the paper's EPHE protocol, seed 0; rules of the "
             "verdicts: docs/scorecard.md).", "",
             "## Verdicts", "", "| claim | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(names)]
    for cid in CLAIMS:
        cells = []
        for n in names:
            card = rows[n].get("scorecard")
            if card is None:
                cells.append("–")
                continue
            cl = card["claims"][cid]
            cells.append(f"**{cl['verdict']}**: {cl['this_sweep']}")
        lines.append(f"| {cid} | " + " | ".join(cells) + " |")
    lines.append("| total | " + " | ".join((rows[n]["scorecard"] or {}).get("line", "–") if rows[n].get("scorecard")
                                          else "–" for n in names) + " |")
    fast, slow = PAPER["fastest"], PAPER["slowest"]
    lines += ["", "## Calibration and the out-of-sample case", "",
              f"Fitted: the cap at which {case_label(case_name(*_paper_case('fastest')))} swims at "
              f"{fast['speed_cm_s']} cm/s. Predicted, never fitted: "
              f"{case_label(case_name(*_paper_case('slowest')))} (paper {slow['speed_cm_s']} cm/s).", "",
              "| variant | fitted e_max V (trials: cap → cm/s) | fastest of 36 | slowest of 36 | "
              "paper's slowest case, cm/s (error) |", "| --- | --- | --- | --- | --- |"]
    for n in names:
        r = rows[n]
        trials = ", ".join(f"{t['amplitude_max_V']:g} → {_f(t['speed_cm_s'])}" for t in r["fit"]["trials"])
        sp = r.get("slowest_prediction") or {}
        err = sp.get("error")
        lines.append(f"| {r.get('label', n)} | {_f(r['fit']['amplitude_max_V'])} ({trials}) | "
                     f"{case_label(r['fastest']) + ' ' + _f(r['fastest_cm_s']) if r.get('fastest') else '–'} | "
                     f"{case_label(r['slowest']) + ' ' + _f(r['slowest_cm_s']) if r.get('slowest') else '–'} | "
                     f"{_f(sp.get('speed_cm_s'))} ({'–' if err is None else f'{100 * err:+.1f}%'}) |")
    lines.append("")
    return "\n".join(lines)


def run_reproduction(base: SweepSettings = SweepSettings(), out="results/reproduction", *, only=None,
                     progress: bool = True, command: str = "mubot-jax reproduce") -> dict:
    """Every variant of :data:`VARIANTS` (or those named in ``only``), then ``reproduction.json`` and
    ``reproduction.md`` in ``out``.  Returns the rows by variant name."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(only or ()) - set(VARIANTS))
    if unknown:
        raise ValueError(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")
    rows = {}
    for key, (label, changes) in VARIANTS.items():
        if only is not None and key not in only:
            continue
        rows[key] = {"label": label, **run_variant(dataclasses.replace(base, **changes), out / key, progress=progress)}
    atomic_write_json(out / "reproduction.json", rows)
    atomic_write_bytes(out / "reproduction.md", markdown(rows, command).encode())
    return rows


__all__ = ["FIT_START_V", "FIT_STEP", "VARIANTS", "fit_cap_bracketing", "markdown", "run_reproduction", "run_variant"]
