"""Calibration of what the paper leaves unstated, and how the sweep's results move with it.

The paper gives neither the coil resistance R, nor bounds on the voltage amplitude e_j, nor the
input frequency band (docs/parameters.md).  They decide the results, so we pick them by one documented
procedure and report the sensitivity of the 36-case study to each (docs/calibration.md):

1. **Fit** (:func:`fit_amplitude_cap`): the paper's fastest case only (NoA 6, HM-4, high
   stiffness: 13.3 cm/s).  Run the paper's EPHE protocol on that one case for a grid of voltage
   caps e_max (R and the frequency band fixed), and interpolate the cap at which the best repeat
   reaches the paper's speed.  R and e_max are not separately identifiable: the actuator torque
   is k_T(E − k_EMF φ̇)/R (Eq. 1) and the back-EMF term is ~0.1% of the drive here, so only e_max/R
   matters to that precision — we keep R at :data:`mubot_jax.physics.model.COIL_RESISTANCE` and fit
   e_max.  The frequency band is held at the prototype's 0.5–2.5 Hz (docs/calibration.md), then
   varied below.
2. **Sensitivity** (:func:`sensitivity_study`): the full sweep at the calibrated values and with
   each of R, e_max and the band changed one at a time; per variant the fastest and slowest cases,
   the paper's two headline cases, the rank correlation of the 36 speeds with the baseline's,
   the HM ordering, the NoA trends and which mechanism balances friction.

Every run is an ordinary resumable sweep folder under ``out`` (``mubot-jax report`` works on each);
rerunning continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from ..io import DamagedFile, atomic_write_bytes, atomic_write_json, ensure_folder, folder_lock, read_json
from ..study.cases import HM_ORDER, PAPER, STIFFNESS_ORDER, case_label, case_name
from .report import load_cases, write_report
from ..presentation.style import format_number
from ..study.sweep import SweepSettings, read_case, run_sweep

#: voltage caps tried by the fit, V
FIT_GRID_V = (2.0, 2.5, 3.0, 3.5, 4.0, 5.0)
#: the case the fit matches (the paper's fastest) and its speed, cm/s
FIT_CASE = (PAPER["fastest"]["noa"], PAPER["fastest"]["stiffness"], PAPER["fastest"]["hm"])
FIT_TARGET_CM_S = PAPER["fastest"]["speed_cm_s"]


def variations(base: SweepSettings) -> dict:
    """The one-at-a-time changes of the sensitivity table: name -> SweepSettings."""
    e, r = base.protocol.amplitude_max, base.resistance
    rep = dataclasses.replace
    return {
        "baseline": base,
        "e_max x0.8": rep(base, amplitude_max=0.8 * e),
        "e_max x1.2": rep(base, amplitude_max=1.2 * e),
        "R x2": rep(base, resistance=2.0 * r),
        "R x2, e_max x2 (same torque cap)": rep(base, resistance=2.0 * r, amplitude_max=2.0 * e),
        "f <= 2.0 Hz": rep(base, frequency_max=2.0),
        "f <= 3.0 Hz": rep(base, frequency_max=3.0),
        "f <= 6.0 Hz": rep(base, frequency_max=6.0),
    }


def slug(name: str) -> str:
    """Folder name of a variant: 'f <= 2.0 Hz' -> 'f_le_2.0_Hz'."""
    s = "".join(c if c.isalnum() or c in ".-" else "_" for c in name.replace("<=", "le"))
    while "__" in s:
        s = s.replace("__", "_")
    return s.strip("_")


def interpolate_crossing(x, y, target):
    """x at which the piecewise-linear curve through (x, y) (sorted by x) first reaches ``target``.

    Returns None when no segment brackets the target (the grid must then be widened).
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    order = np.argsort(x)
    x, y = x[order], y[order]
    for i in range(len(x) - 1):
        y0, y1 = y[i] - target, y[i + 1] - target
        if not (np.isfinite(y0) and np.isfinite(y1)):
            continue
        if y0 == 0:
            return float(x[i])
        if y0 * y1 < 0 or y1 == 0:
            return float(x[i] + (x[i + 1] - x[i]) * (-y0) / (y1 - y0))
    return None


def spearman(a, b) -> float:
    """Spearman rank correlation of two equal-length sequences (NaN pairs dropped)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    a, b = a[ok], b[ok]
    if len(a) < 2:
        return float("nan")

    def ranks(v):
        r = np.empty(len(v))
        r[np.argsort(v, kind="stable")] = np.arange(len(v))
        for val in np.unique(v):  # average ranks of ties
            m = v == val
            r[m] = r[m].mean()
        return r

    ra, rb = ranks(a), ranks(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    den = math.sqrt(float((ra * ra).sum() * (rb * rb).sum()))
    return float((ra * rb).sum() / den) if den > 0 else float("nan")


def case_speed(out: Path, noa, stiffness, hm) -> dict:
    """The best-repeat speeds (cm/s, BL/s; None if diverged) and frequency of one case of a sweep folder."""
    s = read_case(out / "cases" / f"{case_name(noa, stiffness, hm)}.json")["summary"]
    return {"speed_cm_s": s["speed_cm_s"], "speed_cm_s_mean": s["speed_cm_s_mean"],
            "speed_BL_s": s["speed_BL_s"], "frequency_Hz": s["frequency_Hz"]}


def fit_amplitude_cap(base: SweepSettings, out, *, grid=FIT_GRID_V, case=FIT_CASE, target_cm_s=FIT_TARGET_CM_S,
                      progress: bool = True) -> dict:
    """Step 1: the voltage cap at which ``case``'s best repeat swims at ``target_cm_s``.

    Runs the paper's EPHE protocol (``base``'s repeats, updates, rollouts; then the gradient
    refinement to certified optima when ``base.protocol.refine``) on the single case for each cap in
    ``grid`` and interpolates.  Returns the grid's speeds, ``refined`` and ``amplitude_max`` (V,
    rounded to 0.01 V; None if the grid does not bracket the target).
    """
    out = Path(out)
    noa, stiffness, hm = case
    rows = []
    for e in grid:
        s = dataclasses.replace(base, noa=(noa,), stiffness=(stiffness,), hm=(hm,), amplitude_max=float(e))
        folder = out / f"e_max_{e:g}V"
        run_sweep(s, folder, progress=progress)
        rows.append({"amplitude_max_V": float(e), **case_speed(folder, noa, stiffness, hm)})
    e_fit = interpolate_crossing([r["amplitude_max_V"] for r in rows], [r["speed_cm_s"] for r in rows], target_cm_s)
    return {"case": case_name(noa, stiffness, hm), "target_cm_s": target_cm_s, "resistance_ohm": base.resistance,
            "frequency_band_Hz": [base.protocol.frequency_min, base.protocol.frequency_max], "grid": rows,
            "refined": base.protocol.refine, "amplitude_max_V": None if e_fit is None else round(e_fit, 2)}


#: the factor between successive caps of the bracketing search, and its most steps
FIT_STEP = 1.25
FIT_MAX_STEPS = 8


def case_speed_cm_s(folder: Path, noa, stiffness, hm) -> float:
    """The best-repeat speed of one case of a sweep folder, cm/s (NaN if it diverged)."""
    v = case_speed(folder, noa, stiffness, hm)["speed_cm_s"]
    return float("nan") if v is None else float(v)


def fit_cap_bracketing(settings: SweepSettings, out, *, start: float, target_cm_s: float | None = None,
                       case=None, step: float = FIT_STEP, max_steps: int = FIT_MAX_STEPS,
                       progress: bool = True) -> dict:
    """The voltage cap (V, 0.01 V) at which ``case`` (default: the paper's fastest) swims at
    ``target_cm_s`` (default: the paper's speed for it) under ``settings``' protocol.
    (:func:`fit_amplitude_cap` fits on a fixed grid; this search needs two or three trials.)

    Trials at ``start``, then ``start·step^k`` upwards or downwards until two neighbouring caps
    bracket the target; linear interpolation between them.  The optimum's speed cannot fall as the
    cap rises: every amplitude runs from 0 to the cap, so a larger cap's gait box holds every gait
    of a smaller one.  A trial that swims slower than one at a smaller cap is therefore a search
    that missed an optimum its box holds (EPHE starts from amplitudes that scale with the cap, so
    a large cap can start it where the joints fold over), and the bracket is taken on the best
    speed found at or below each cap (``best_up_to_cm_s`` of each trial, and ``envelope_note``).
    Upwards the search stops when a step finds nothing faster, then tries two steps below the start
    (a smaller box may hold a gait the larger searches missed).  Returns the trials and
    ``amplitude_max_V`` (None, with ``note``, if no bracket)."""
    out = Path(out)
    noa, stiffness, hm = case or FIT_CASE
    target = PAPER["fastest"]["speed_cm_s"] if target_cm_s is None else float(target_cm_s)
    trials = []

    def trial(cap):
        cap = round(float(cap), 3)
        s = dataclasses.replace(settings, noa=(noa,), stiffness=(stiffness,), hm=(hm,), amplitude_max=cap)
        folder = out / f"e_max_{cap:g}V"
        run_sweep(s, folder, progress=progress, log=None)
        speed = case_speed_cm_s(folder, noa, stiffness, hm)
        trials.append({"amplitude_max_V": cap, "speed_cm_s": speed})
        return cap

    def best_up_to(cap):
        """The best speed found at ``cap`` or below (the optimum over the box is at least that)."""
        found = [t["speed_cm_s"] for t in trials if t["amplitude_max_V"] <= cap and math.isfinite(t["speed_cm_s"])]
        return max(found) if found else -math.inf

    def bracket():
        caps = sorted({t["amplitude_max_V"] for t in trials})
        for lo, hi in zip(caps, caps[1:]):
            if best_up_to(lo) < target <= best_up_to(hi):
                return (lo, hi), (best_up_to(lo), best_up_to(hi))
        return None

    def search(cap, direction, steps):
        """Step from ``cap`` until a bracket, or a reason not to go on."""
        for _ in range(steps):
            nxt = trial(cap * step**direction)
            found = bracket()
            if found:
                return found, None
            if direction > 0 and not best_up_to(nxt) > best_up_to(cap):
                return None, (f"the best speed found stopped rising below {target:g} cm/s "
                              f"({format_number(best_up_to(cap))} cm/s at or below {cap:g} V, none faster at "
                              f"{nxt:g} V)")
            cap = nxt
        return None, f"no bracket of {target:g} cm/s within {steps} steps of ×{step:g}"

    s0 = trial(float(start))
    up = best_up_to(s0) < target
    found, note = search(s0, 1.0 if up else -1.0, max_steps)
    if found is None and up:
        found, back = search(s0, -1.0, 2)
        note = None if found is not None else f"{note}; and below {s0:g} V: {back}"
    fitted = None if found is None else interpolate_crossing(*found, target)
    if found is None:
        note = f"{note}: no cap fits"
    for t in trials:
        t["best_up_to_cm_s"] = best_up_to(t["amplitude_max_V"])
    missed = [t for t in trials if math.isfinite(t["speed_cm_s"]) and t["speed_cm_s"] < t["best_up_to_cm_s"]]
    envelope_note = ("; ".join(
        f"the search at {t['amplitude_max_V']:g} V swam {format_number(t['speed_cm_s'], 4)} cm/s, slower than "
        f"{format_number(t['best_up_to_cm_s'], 4)} cm/s found at a smaller cap, whose gaits its box holds" for t in missed)
        + ": the fit takes the best speed found at or below each cap") if missed else None
    return {"case": case_name(noa, stiffness, hm), "target_cm_s": target, "trials": trials,
            "amplitude_max_V": None if fitted is None else round(fitted, 2), "note": note,
            "envelope_note": envelope_note}


def summarize_sweep(out) -> dict:
    """The sensitivity table's quantities for one finished sweep folder."""
    cases = load_cases(out)
    names = [c["case"]["name"] for c in cases]
    S = {c["case"]["name"]: c["summary"] for c in cases}
    speed = {n: (np.nan if S[n]["speed_cm_s"] is None else float(S[n]["speed_cm_s"])) for n in names}
    bl = {n: (np.nan if S[n]["speed_BL_s"] is None else float(S[n]["speed_BL_s"])) for n in names}
    v = np.array([speed[n] for n in names])
    res = {"speeds_cm_s": speed, "n_cases": len(names), "n_valid": int(np.sum(np.isfinite(v)))}
    if res["n_valid"]:
        fi, si = int(np.nanargmax(v)), int(np.nanargmin(v))
        res["fastest"] = {"case": names[fi], "speed_cm_s": v[fi], "speed_BL_s": bl[names[fi]]}
        res["slowest"] = {"case": names[si], "speed_cm_s": v[si], "speed_BL_s": bl[names[si]]}
    else:  # every case diverged: nothing to rank
        res["fastest"] = res["slowest"] = {"case": None, "speed_cm_s": float("nan"), "speed_BL_s": float("nan")}
    for tag in ("fastest", "slowest"):
        p = PAPER[tag]
        n = case_name(p["noa"], p["stiffness"], p["hm"])
        if n in speed:
            res[f"paper_{tag}"] = {"case": n, "speed_cm_s": speed[n], "speed_BL_s": bl[n]}
    hms = sorted({c["case"]["hm"] for c in cases}, key=HM_ORDER.index)
    def mean(values):  # NaN (no warning) when every value is NaN
        values = np.asarray(values, float)
        return float(np.mean(values[np.isfinite(values)])) if np.any(np.isfinite(values)) else float("nan")

    mean_hm = {h: mean([speed[c["case"]["name"]] for c in cases if c["case"]["hm"] == h]) for h in hms}
    res["hm_mean_cm_s"] = mean_hm
    res["hm_order"] = sorted(hms, key=lambda h: -mean_hm[h] if math.isfinite(mean_hm[h]) else math.inf)
    # NoA trends over the (stiffness, HM) pairs present at every NoA
    noas = sorted({c["case"]["noa"] for c in cases})
    up = down_bl = total = 0
    if len(noas) > 1:
        for st in STIFFNESS_ORDER:
            for h in hms:
                ns = [case_name(n, st, h) for n in noas]
                if all(n in speed for n in ns):
                    total += 1
                    up += all(speed[a] < speed[b] for a, b in zip(ns, ns[1:]))
                    down_bl += all(bl[a] > bl[b] for a, b in zip(ns, ns[1:]))
    res["speed_rises_with_noa"] = f"{up}/{total}"
    res["BL_s_falls_with_noa"] = f"{down_bl}/{total}"
    bal = {}
    for h in hms:
        counts = {}
        for c in cases:
            if c["case"]["hm"] == h:
                m = c["summary"]["balancing_mechanism"] or "none (diverged)"
                counts[m] = counts.get(m, 0) + 1
        bal[h] = max(counts, key=counts.get) + f" ({max(counts.values())}/{sum(counts.values())})"
    res["balancing"] = bal
    return res


def sensitivity_study(base: SweepSettings, out, *, progress: bool = True, only=None) -> dict:
    """Step 2: full sweeps for :func:`variations` of ``base``; a table row per variant."""
    out = Path(out)
    rows = {}
    ref = None
    for name, s in variations(base).items():
        if only is not None and name not in only:
            continue
        folder = out / slug(name)
        run_sweep(s, folder, progress=progress)
        write_report(folder)
        r = summarize_sweep(folder)
        r.update(folder=str(folder), resistance_ohm=s.resistance, amplitude_max_V=s.protocol.amplitude_max,
                 frequency_band_Hz=[s.protocol.frequency_min, s.protocol.frequency_max])
        if ref is None:
            ref = r
        names = list(ref["speeds_cm_s"])
        r["spearman_vs_baseline"] = spearman([ref["speeds_cm_s"][n] for n in names],
                                             [r["speeds_cm_s"].get(n, np.nan) for n in names])
        rows[name] = r
    return rows


def _short(name):  # noa6_H_HM-4 -> 6/HM-4/H; "–" for no case
    return "–" if name is None else case_label(name)


def _paper_case(tag: str) -> str:
    p = PAPER[tag]
    return case_label(case_name(p["noa"], p["stiffness"], p["hm"]))


def _paper_line() -> str:
    return "Paper: " + ", ".join(
        f"{tag} {_paper_case(tag)} {PAPER[tag]['speed_cm_s']} cm/s ({PAPER[tag]['speed_BL_s']:.2f} BL/s)"
        for tag in ("fastest", "slowest")) + "."


def markdown(fit: dict | None, rows: dict) -> str:
    lines = ["# Calibration of R, the voltage cap and the frequency band", ""]
    if fit:
        lines += [f"## Fit on the paper's fastest case ({_short(fit['case'])}, target {fit['target_cm_s']} cm/s)", "",
                  f"R = {fit['resistance_ohm']} Ω, f ∈ {fit['frequency_band_Hz']} Hz; best repeat of the paper's "
                  + ("EPHE protocol, each repeat refined to a certified optimum," if fit.get("refined") else "EPHE protocol")
                  + " per voltage cap:", "", "| e_max V | best cm/s | mean cm/s | BL/s | f Hz |",
                  "| --- | --- | --- | --- | --- |"]
        for g in fit["grid"]:
            lines.append(f"| {g['amplitude_max_V']:g} | {format_number(g['speed_cm_s'])} | {format_number(g['speed_cm_s_mean'])} | "
                         f"{format_number(g['speed_BL_s'])} | {format_number(g['frequency_Hz'])} |")
        if fit["amplitude_max_V"] is None:
            lines += ["", "The grid does not bracket the target: no cap fitted (widen the grid).", ""]
        else:
            lines += ["", f"Interpolated cap: **e_max = {fit['amplitude_max_V']} V**.", ""]
    if rows:
        lines += ["## Sensitivity of the 36-case sweep (one change at a time)", "",
                  "NoA/HM/stiffness; speeds of the best repeat. " + _paper_line(), "",
                  f"| variant | R Ω | e_max V | f Hz | fastest | slowest | {_paper_case('fastest')} cm/s | "
                  f"{_paper_case('slowest')} cm/s | "
                  "ρ vs baseline | HM order (mean speed) | speed ↑ NoA | BL/s ↓ NoA | friction balanced by (HM-1..4) |",
                  "| " + " | ".join(["---"] * 13) + " |"]
        for name, r in rows.items():
            fa, sl = r["fastest"], r["slowest"]
            lines.append(
                f"| {name} | {r['resistance_ohm']:g} | {r['amplitude_max_V']:.3g} | "
                f"{r['frequency_band_Hz'][0]:g}–{r['frequency_band_Hz'][1]:g} | "
                f"{_short(fa['case'])} {format_number(fa['speed_cm_s'])} | {_short(sl['case'])} {format_number(sl['speed_cm_s'])} | "
                f"{format_number(r.get('paper_fastest', {}).get('speed_cm_s'))} | {format_number(r.get('paper_slowest', {}).get('speed_cm_s'))} | "
                f"{format_number(r['spearman_vs_baseline'], 2)} | {' > '.join(r['hm_order'])} | {r['speed_rises_with_noa']} | "
                f"{r['BL_s_falls_with_noa']} | {'; '.join(f'{h}: {m}' for h, m in r['balancing'].items())} |")
    lines.append("")
    return "\n".join(lines)


def run_calibration(base: SweepSettings, out="results/calibration", *, fit: bool = True, sensitivity: bool = True,
                    grid=FIT_GRID_V, case=FIT_CASE, target_cm_s=FIT_TARGET_CM_S, progress: bool = True,
                    only=None) -> dict:
    """Both steps; writes ``calibration.json`` and ``calibration.md`` in ``out``.

    The sensitivity study runs around ``base`` with the fitted cap (when the fit brackets the
    target; else around ``base`` as given).  ``only``: names of :func:`variations` to run (the
    first one run is the reference of the rank correlations).
    """
    out = ensure_folder(out)
    with folder_lock(out):
        return _calibrate_locked(base, out, fit, sensitivity, grid, case, target_cm_s, progress, only)


def _calibrate_locked(base, out, fit, sensitivity, grid, case, target_cm_s, progress, only) -> dict:
    res = {"fit": None, "sensitivity": {}}
    previous = out / "calibration.json"
    if previous.is_file():  # keep the step not rerun now
        try:
            old = read_json(previous, "calibration record")
            if not isinstance(old, dict):
                raise DamagedFile(f"{previous} does not hold a calibration record")
            res.update({k: old[k] for k in ("fit", "sensitivity") if k in old})
        except DamagedFile as exc:  # its steps are resumable sweep folders: recomputing it is safe
            print(f"{exc}; its results are recomputed from the sweep folders", file=sys.stderr)
    if fit:
        res["fit"] = fit_amplitude_cap(base, out / "fit", grid=grid, case=case, target_cm_s=target_cm_s,
                                       progress=progress)
        if res["fit"]["amplitude_max_V"] is not None:
            base = dataclasses.replace(base, amplitude_max=res["fit"]["amplitude_max_V"])
    if sensitivity:
        res["sensitivity"] = sensitivity_study(base, out / "sensitivity", progress=progress, only=only)
    atomic_write_json(out / "calibration.json", res)
    atomic_write_bytes(out / "calibration.md", markdown(res["fit"], res["sensitivity"]).encode())
    return res


__all__ = ["FIT_CASE", "FIT_GRID_V", "FIT_MAX_STEPS", "FIT_STEP", "FIT_TARGET_CM_S", "fit_amplitude_cap",
           "case_speed", "case_speed_cm_s", "fit_cap_bracketing", "interpolate_crossing",
           "markdown", "run_calibration", "sensitivity_study", "spearman", "summarize_sweep", "variations"]
