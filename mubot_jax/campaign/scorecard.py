"""The claims scorecard: the paper's eight conclusions C1–C8, measured on a sweep and graded.

"Effects of Design and Hydrodynamic Parameters on Optimized Swimming for Simulated, Fish-inspired
Robots", Sec. III–IV and the abstract, state eight findings of the 36-case sweep (the statements
are in ``PAPER["claims"]`` of :mod:`mubot_jax.study.cases`).  :func:`scorecard` measures each of
them from a sweep's case records (the dicts of ``cases/*.json``, as
:func:`mubot_jax.campaign.report.load_cases` returns them) and grades it by the rules of
docs/scorecard.md, which were fixed from the paper's wording before any real sweep was scored.

Only what the records hold is used — each case's ``summary`` and the ``analysis`` of its best
repeat; nothing is simulated.  A diverged case (speed ``None``, balancing ``None``, analysis
``{"diverged": True}``) counts as missing; it never raises.

A claim is split into parts; each part is graded ``"pass"``, ``"near"``, ``"fail"``, ``"n/a"``
(the cases it needs are missing) or ``"noise"`` (within search noise: the parts that compare
optimised speeds — C2, C3, C7 — are graded again with every speed moved within its case's search
noise, ±:data:`NOISE_SIGMAS` × the sd of its repeats' speeds, and when that can change the grade
the part says so instead of counting as a pass or fail), and the claim's verdict is ``"reproduced"`` (every graded part
passes), ``"not"`` (every graded part fails), ``"partly"`` (anything between) or ``"n/a"`` (no part
could be graded).  The thresholds are the constants below; docs/scorecard.md says why each is what
it is.
"""

from __future__ import annotations

import functools
import math
import statistics

from ..study.cases import HM_ORDER, HYDRO_PRESETS, PAPER
from ..presentation.style import format_number

FORMAT_VERSION = 1
CLAIMS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8")
#: a part whose grade the search's noise can change is graded this, and counts neither way; a claim
#: all of whose graded parts are within the noise has this verdict
NOISE = "noise"
VERDICTS = ("reproduced", "partly", "not", NOISE, "n/a")
#: how far a case's speed can move by the search's noise: this many sd of its repeats' speeds
#: (two sd: the difference of two speeds each that noisy is then ±2√2 sd at most, ~95 % of it for
#: normal noise)
NOISE_SIGMAS = 2.0

# A statement the paper makes "for every HM and stiffness" / "in all cases" holds when it holds in
# ≥ 5/6 of the cases or groups (room for one or two of 12 flipped by optimiser noise); a tendency
# (near) when in ≥ 1/2.
FRACTION_PASS = 5 / 6
FRACTION_NEAR = 1 / 2
# "negligible": an order of magnitude below what it is compared with.
NEGLIGIBLE = 0.10
# "similar magnitude": within this factor either way.
SIMILAR_FACTOR = 1.5

# C1: "approximately 12 cm / 0.25", "approximately constant", "only weakly correlated".
WAVELENGTH_LEVEL_PASS, WAVELENGTH_LEVEL_NEAR = 0.15, 0.30  # relative error of the means
WAVELENGTH_CV_PASS, WAVELENGTH_CV_NEAR = 0.20, 0.35  # sd/mean over cases
WAVELENGTH_FACTOR_PASS, WAVELENGTH_FACTOR_NEAR = 0.20, 0.40  # (max − min level mean)/mean
# C3: a ranking decided by less than repeat-to-repeat noise is near; the out-of-sample speed.
RANK_TIE = 0.05
SPEED_PASS, SPEED_NEAR = 0.10, 0.25
# C4: a secondary contribution is visible in Fig. 6 above this fraction of the friction magnitude;
# "mainly from the caudal fin" = at least this share of the positive pressure thrust.
SECONDARY_MIN = 0.05
FIN_PRESSURE_SHARE = 0.5
# C7: max/min speed over Table I's stiffnesses (a factor 2 in K̂b) minus one; 0.15 ≈ elasticity 0.2.
STIFFNESS_EFFECT_PASS, STIFFNESS_EFFECT_NEAR = 0.15, 0.30
# C8: a difference in kind of the fin joint's motion.
FIN_AMPLITUDE_FACTOR = 2.0
FIN_VISIBLE_RAD = 0.10  # below this the fin follows the peduncle rigidly (3 mm at a 30 mm fin's tip)
FIN_PHASE_SHIFT_CYCLES = 0.25


# ---- small helpers ------------------------------------------------------------------------------


def _num(x):
    """A finite float, or ``None`` for None / NaN / inf / anything that is not a number."""
    if isinstance(x, bool) or x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _nums(xs):
    """A list of finite floats, or ``None`` if ``xs`` is not a list of numbers all finite."""
    if not isinstance(xs, (list, tuple)) or not xs:
        return None
    out = [_num(x) for x in xs]
    return None if any(v is None for v in out) else out


def _case(c):
    return c.get("case", {})


def _summary(c):
    return c.get("summary") or {}


def _label(c):
    k = _case(c)
    return f"{k.get('noa')}/{k.get('hm')}/{k.get('stiffness')}"


def _best_analysis(c):
    """The best repeat's analysis dict, or ``None`` when it is missing or diverged."""
    i = _summary(c).get("best_repeat")
    reps = c.get("repeats") or []
    if not isinstance(i, int) or not 0 <= i < len(reps):
        return None
    a = reps[i].get("analysis") or {}
    return None if a.get("diverged", False) else a


def _wrap(x):
    """A phase difference in cycles wrapped into (−½, ½]."""
    return x - math.ceil(x - 0.5)


#: the numbers of a claim's text: a dash for None; NaN and ±inf written out (a ratio of a tiny
#: spring torque shows as ``inf``, not as a missing number)
_g = functools.partial(format_number, nonfinite="show")


def _frac(k, n):
    return f"{k}/{n}"


def grade_fraction(k: int, n: int) -> str:
    """Grade a statement that holds in ``k`` of ``n`` cases or groups (n/a when n = 0)."""
    if n == 0:
        return "n/a"
    return "pass" if k >= FRACTION_PASS * n - 1e-12 else "near" if k >= FRACTION_NEAR * n - 1e-12 else "fail"


def grade_at_most(value, pass_at: float, near_at: float) -> str:
    """Grade an error-like ``value`` (smaller is better): pass ≤ pass_at, near ≤ near_at."""
    if value is None:
        return "n/a"
    return "pass" if value <= pass_at else "near" if value <= near_at else "fail"


def verdict(grades) -> str:
    """The claim's verdict from its parts' grades (docs/scorecard.md, "How a verdict is formed");
    parts within search noise count neither way."""
    graded = [g for g in grades if g not in ("n/a", NOISE)]
    if not graded:
        return NOISE if NOISE in grades else "n/a"
    if all(g == "pass" for g in graded):
        return "reproduced"
    if all(g == "fail" for g in graded):
        return "not"
    return "partly"


def _part(name, value, grade, rule):
    return {"part": name, "value": value, "grade": grade, "rule": rule}


def _noisy_part(name, value, grades, rule):
    """A part graded at the two ends of the search noise (``grades``: the grades the speeds moved
    to either end give, the measured one among them): its grade when they agree, else
    :data:`NOISE`, with the grades it could take."""
    grades = list(dict.fromkeys(grades))  # distinct, in order (the measured grade first)
    part = _part(name, value, grades[0] if len(grades) == 1 else NOISE,
                 rule + f"; {NOISE} when moving each speed by ±{NOISE_SIGMAS:g} sd of its repeats can change the grade")
    if len(grades) > 1:
        part["grades_within_noise"] = grades
    return part


def _speed_noise(c, key="speed_cm_s"):
    """How far the case's speed (``key``: cm/s or BL/s) can move by the search's noise:
    :data:`NOISE_SIGMAS` × the sd of its repeats' speeds (0 when not recorded)."""
    sd = _num(_summary(c).get("speed_cm_s_std"))
    if sd is None:
        return 0.0
    if key == "speed_BL_s":
        cm, bl = _num(_summary(c).get("speed_cm_s")), _num(_summary(c).get("speed_BL_s"))
        sd = sd * bl / cm if cm and bl is not None else 0.0
    return NOISE_SIGMAS * sd


def _fraction_part(name, k, n, what):
    return _part(name, [k, n], grade_fraction(k, n),
                 f"{name}: fraction of {what}; pass ≥ {FRACTION_PASS:.3g}, near ≥ {FRACTION_NEAR:.3g}")


_COMBINE = "reproduced = every graded part passes, not = every graded part fails, else partly"


def _claim(cid, paper_values, measured, parts, this_sweep):
    grades = [p["grade"] for p in parts]
    return {
        "claim": cid,
        "section": PAPER["claims"][cid]["section"],
        "paper": PAPER["claims"][cid]["statement"],
        "paper_values": paper_values,
        "measured": measured,
        "parts": parts,
        "verdict": verdict(grades),
        "rule": "; ".join(p["rule"] for p in parts) + f" ({_COMBINE})",
        "this_sweep": this_sweep,
    }


def _groups(cases, keys):
    """Cases grouped by the ``case`` fields ``keys`` (insertion order of first appearance)."""
    out = {}
    for c in cases:
        out.setdefault(tuple(_case(c).get(k) for k in keys), []).append(c)
    return out


def _ca(c):
    """C_a of a case: the record's, else its HM preset's."""
    ca = _num(_case(c).get("ca"))
    return ca if ca is not None else HYDRO_PRESETS.get(_case(c).get("hm"), (0.0, 0.0))[0]


# ---- C1: wavelength ------------------------------------------------------------------------------


def _wavelength(cases, field):
    """C1 under one wavelength definition: ``field`` of the summary (m); waves per segment is the
    summary's for the joint-lag definition, segment length / λ for another (Sec. III-A, Fig. 5)."""
    rows = []
    for c in cases:
        lam = _num(_summary(c).get(field))
        if lam is None:
            continue
        if field == "wavelength_m":
            wps = _num(_summary(c).get("waves_per_segment"))
        else:
            seg = _num(_case(c).get("segment_length_m"))
            wps = seg / lam if seg is not None and lam != 0 else None
        rows.append((c, lam * 100, wps))  # λ in cm
    # λ < 0 is a wave running head-ward (a standing wave has |λ| → ∞): the claim is about the
    # tail-ward body wave, and a mean over both signs is no wavelength at all, so the statistics
    # are over tail-ward waves and the others are counted (and graded, "direction")
    n_all = len(rows)
    rows = [r for r in rows if r[1] > 0]
    lam_cm = [r[1] for r in rows]
    wps = [r[2] for r in rows if r[2] is not None]
    p_lam, p_wps = PAPER["wavelength_cm"], PAPER["waves_per_segment"]
    mean = statistics.fmean(lam_cm) if lam_cm else None
    sd = statistics.pstdev(lam_cm) if len(lam_cm) >= 2 else None
    mean_wps = statistics.fmean(wps) if wps else None
    sd_wps = statistics.pstdev(wps) if len(wps) >= 2 else None
    level = None
    if mean is not None and mean_wps is not None:
        level = max(abs(mean / p_lam - 1), abs(mean_wps / p_wps - 1))
    cv = sd / abs(mean) if sd is not None and mean else None
    effects = {}
    for factor in ("noa", "hm", "stiffness"):
        by = {}
        for c, lam, _ in rows:
            by.setdefault(_case(c).get(factor), []).append(lam)
        if len(by) >= 2 and mean:
            means = [statistics.fmean(v) for v in by.values()]
            effects[factor] = (max(means) - min(means)) / abs(mean)
    worst = max(effects, key=effects.get) if effects else None
    parts = [] if len(rows) == n_all else [
        _part("direction", len(rows) / n_all, grade_fraction(len(rows), n_all),
              "direction: share of cases whose body wave runs tail-ward (λ > 0); graded only when one "
              f"does not; pass ≥ {FRACTION_PASS:.3g}, near ≥ {FRACTION_NEAR:.3g}")]
    parts += [
        _part("level", level, grade_at_most(level, WAVELENGTH_LEVEL_PASS, WAVELENGTH_LEVEL_NEAR),
              f"level: worse relative error of mean λ vs {p_lam:g} cm and mean waves/segment vs {p_wps:g}; "
              f"pass ≤ {WAVELENGTH_LEVEL_PASS:g}, near ≤ {WAVELENGTH_LEVEL_NEAR:g}"),
        _part("constancy", cv, grade_at_most(cv, WAVELENGTH_CV_PASS, WAVELENGTH_CV_NEAR),
              f"constancy: coefficient of variation of λ over cases; pass ≤ {WAVELENGTH_CV_PASS:g}, "
              f"near ≤ {WAVELENGTH_CV_NEAR:g}"),
        _part("independence", effects.get(worst), grade_at_most(effects.get(worst), WAVELENGTH_FACTOR_PASS,
                                                                 WAVELENGTH_FACTOR_NEAR),
              "independence: largest (max − min mean λ over a factor's levels)/mean λ for NoA, HM, stiffness; "
              f"pass ≤ {WAVELENGTH_FACTOR_PASS:g}, near ≤ {WAVELENGTH_FACTOR_NEAR:g}"),
    ]
    measured = {
        "definition": field, "n_cases": len(rows), "n_head_ward": n_all - len(rows), "wavelength_cm_mean": mean, "wavelength_cm_sd": sd,
        "wavelength_cm_min": min(lam_cm) if lam_cm else None, "wavelength_cm_max": max(lam_cm) if lam_cm else None,
        "wavelength_cv": cv, "waves_per_segment_mean": mean_wps, "waves_per_segment_sd": sd_wps,
        "factor_effects": effects,
        "largest_factor": worst,
    }
    lo, hi = measured["wavelength_cm_min"], measured["wavelength_cm_max"]
    text = (f"{_g(mean)} ± {_g(sd, 2)} cm ({_g(lo)}–{_g(hi)}), "
            f"{_g(mean_wps, 2)} waves/seg; CV {_g(cv, 2)}"
            + (f"; {worst} moves mean λ by {effects[worst]:.0%}" if worst else "")) if rows else (
        "no tail-ward wave" if n_all else "no finite wavelength")
    if n_all > len(rows):
        text += f"; head-ward wave (λ < 0, left out) in {n_all - len(rows)}/{n_all}"
    return measured, parts, text


def claim_c1(cases) -> dict:
    """C1: optimised wavelength ≈ 12 cm (≈ 0.25 waves/segment) whatever NoA, HM, stiffness.

    The joint-angle-lag wavelength (``summary.wavelength_m``) gives the verdict; when the records
    carry ``summary.wavelength_midline_m`` the same rules are applied to it under ``"midline"``."""
    measured, parts, text = _wavelength(cases, "wavelength_m")
    out = _claim("C1", {"wavelength_cm": PAPER["wavelength_cm"], "waves_per_segment": PAPER["waves_per_segment"]},
                 measured, parts, text)
    if any("wavelength_midline_m" in _summary(c) for c in cases):
        m, p, t = _wavelength(cases, "wavelength_midline_m")
        out["midline"] = {"measured": m, "parts": p, "verdict": verdict([q["grade"] for q in p]), "this_sweep": t}
    return out


# ---- C2: speed vs NoA ----------------------------------------------------------------------------


def _monotone(pts, key_index, rising):
    """Whether the values at ``key_index`` of ``pts`` (sorted by NoA; each (noa, cm/s, BL/s,
    noise cm/s, noise BL/s)) rise (``rising``) or fall with NoA, and whether some step between
    neighbours is smaller than their noise (the outcome could flip)."""
    holds, unsure = True, False
    for a, b in zip(pts, pts[1:]):
        d = b[key_index] - a[key_index]
        holds &= d > 0 if rising else d < 0
        unsure |= abs(d) <= math.hypot(a[key_index + 2], b[key_index + 2])
    return holds, unsure


def claim_c2(cases) -> dict:
    """C2: cm/s rises with NoA and BL/s falls with NoA in every (HM, stiffness) group (Sec. III-A)."""
    rises = falls = n = 0
    rises_unsure = falls_unsure = 0  # groups whose outcome a difference within the noise decides
    for _, sel in _groups(cases, ("hm", "stiffness")).items():
        pts = [(_case(c).get("noa"), _num(_summary(c).get("speed_cm_s")), _num(_summary(c).get("speed_BL_s")),
                _speed_noise(c), _speed_noise(c, "speed_BL_s")) for c in sel]
        pts = sorted((p for p in pts if p[1] is not None and p[2] is not None), key=lambda p: p[0])
        if len({p[0] for p in pts}) < 2:
            continue
        n += 1
        r, r_unsure = _monotone(pts, 1, True)
        f, f_unsure = _monotone(pts, 2, False)
        rises += r
        falls += f
        rises_unsure += r_unsure
        falls_unsure += f_unsure
    by_noa = {}
    for c in cases:
        v = _num(_summary(c).get("speed_BL_s")), _num(_summary(c).get("speed_cm_s"))
        if None not in v:
            by_noa.setdefault(_case(c).get("noa"), []).append(v)
    noas = sorted(by_noa)
    mean_bl = {str(k): statistics.fmean(v[0] for v in by_noa[k]) for k in noas}
    mean_cm = {str(k): statistics.fmean(v[1] for v in by_noa[k]) for k in noas}

    def fraction(name, k, unsure, what):
        # the unsure groups could go either way: the grade at k − unsure (all those that hold flip)
        # and at k + unsure (all those that fail flip), bounded by 0..n
        rule = f"{name}: fraction of {what}; pass ≥ {FRACTION_PASS:.3g}, near ≥ {FRACTION_NEAR:.3g}"
        grades = [grade_fraction(k, n), grade_fraction(max(0, k - unsure), n), grade_fraction(min(n, k + unsure), n)]
        part = _noisy_part(name, [k, n], grades, rule)
        part["groups_within_noise"] = unsure
        return part

    parts = [fraction("cm/s rises", rises, rises_unsure, "(HM, stiffness) groups where cm/s increases with NoA"),
             fraction("BL/s falls", falls, falls_unsure, "(HM, stiffness) groups where BL/s decreases with NoA")]
    measured = {"groups": n, "cm_s_rises": rises, "BL_s_falls": falls, "mean_BL_s_by_noa": mean_bl,
                "mean_cm_s_by_noa": mean_cm, "groups_within_noise": {"cm_s": rises_unsure, "BL_s": falls_unsure}}
    text = (f"cm/s rises {_frac(rises, n)}; BL/s falls {_frac(falls, n)} (mean BL/s NoA "
            + "/".join(str(k) for k in noas) + " = " + "/".join(f"{mean_bl[str(k)]:.2f}" for k in noas) + ")"
            + _noise_note(parts) if n else "needs ≥ 2 NoA values")
    return _claim("C2", {"cm_s": "rises with NoA", "BL_s": "falls with NoA", "groups": "every HM and stiffness"},
                  measured, parts, text)


def _noise_note(parts) -> str:
    """``; <part> within search noise`` for the parts graded :data:`NOISE` ('' when none is)."""
    noisy = [p["part"] for p in parts if p["grade"] == NOISE]
    return f"; {', '.join(noisy)} within search noise" if noisy else ""


# ---- C3: fastest and slowest case ----------------------------------------------------------------


def claim_c3(cases) -> dict:
    """C3: the fastest and slowest of the cases and the slowest one's speed (Sec. IV).

    The paper's fastest case's speed is what the voltage cap is fitted to (docs/calibration.md):
    it is reported, not graded."""
    speeds = [(c, _num(_summary(c).get("speed_cm_s"))) for c in cases]
    speeds = [(c, v) for c, v in speeds if v is not None]
    named = {}
    for tag in ("fastest", "slowest"):
        p = PAPER[tag]
        hit = [(c, v) for c, v in speeds if (_case(c).get("noa"), _case(c).get("hm"), _case(c).get("stiffness"))
               == (p["noa"], p["hm"], p["stiffness"])]
        named[tag] = hit[0] if hit else None
    parts, measured = [], {}
    for tag, pick, worse in (("fastest", max, lambda a, b: a >= (1 - RANK_TIE) * b),
                             ("slowest", min, lambda a, b: a <= (1 + RANK_TIE) * b)):
        p = PAPER[tag]
        hit = named[tag]

        def grade(moved):
            """The part's grade with the paper's case at speed ``moved``, the others as measured."""
            field = [(c, moved if c is hit[0] else v) for c, v in speeds]
            ext = pick(field, key=lambda cv: cv[1])
            if ext[0] is hit[0]:
                return "pass"
            return "near" if worse(moved, ext[1]) else "fail"

        ext = pick(speeds, key=lambda cv: cv[1]) if speeds else None
        rule = (f"{tag} case: pass if it is {p['noa']}/{p['hm']}/{p['stiffness']}, near if that case is "
                f"within {RANK_TIE:.0%} of the {tag} speed")
        if ext is None or hit is None:
            parts.append(_part(f"{tag} case", _label(ext[0]) if ext else None, "n/a", rule))
        else:
            # the paper's case moved within its noise and the other cases within theirs: the rank is
            # decided by the difference to the nearest rival, so moving the paper's case by both
            # noises (added in quadrature) covers either moving
            rivals = [(c, v) for c, v in speeds if c is not hit[0]]
            rival = pick(rivals, key=lambda cv: cv[1]) if rivals else None
            spread = math.hypot(_speed_noise(hit[0]), _speed_noise(rival[0]) if rival else 0.0)
            parts.append(_noisy_part(f"{tag} case", _label(ext[0]),
                                     [grade(hit[1]), grade(hit[1] - spread), grade(hit[1] + spread)], rule))
        measured[tag] = ({"case": _label(ext[0]), "speed_cm_s": ext[1],
                          "speed_BL_s": _num(_summary(ext[0]).get("speed_BL_s"))} if ext else None)
        measured[f"paper_{tag}_case"] = ({"case": _label(hit[0]), "speed_cm_s": hit[1],
                                          "speed_BL_s": _num(_summary(hit[0]).get("speed_BL_s"))} if hit else None)
    ps = PAPER["slowest"]["speed_cm_s"]
    err = abs(named["slowest"][1] / ps - 1) if named["slowest"] else None
    rule = (f"slowest speed: relative error of the paper's slowest case vs {ps:g} cm/s; "
            f"pass ≤ {SPEED_PASS:g}, near ≤ {SPEED_NEAR:g} (the fastest case's speed is fitted: not graded)")
    if err is None:
        parts.append(_part("slowest speed", err, "n/a", rule))
    else:
        u, du = named["slowest"][1], _speed_noise(named["slowest"][0])
        ends = [abs(v / ps - 1) for v in (u - du, u + du)] + ([0.0] if u - du <= ps <= u + du else [])
        parts.append(_noisy_part("slowest speed", err, [grade_at_most(e, SPEED_PASS, SPEED_NEAR) for e in [err, *ends]],
                                 rule))
    measured["paper_slowest_speed_error"] = err

    def txt(d):
        return f"{d['case']} {_g(d['speed_cm_s'])}" if d else "–"

    text = (f"fastest {txt(measured['fastest'])}, slowest {txt(measured['slowest'])} cm/s; the paper's cases "
            f"{_g((measured['paper_fastest_case'] or {}).get('speed_cm_s'))} (fitted) and "
            f"{_g((measured['paper_slowest_case'] or {}).get('speed_cm_s'))} cm/s" + _noise_note(parts))
    return _claim("C3", {"fastest": dict(PAPER["fastest"]), "slowest": dict(PAPER["slowest"])}, measured, parts, text)


# ---- C4: what balances friction -----------------------------------------------------------------


def claim_c4(cases) -> dict:
    """C4: the friction-balancing mechanism per HM, the secondary ones, the fin's pressure (Sec. III-B)."""
    primary, secondary = PAPER["balancing_primary"], PAPER["balancing_secondary"]
    per_hm = {}
    for c in cases:
        hm, b = _case(c).get("hm"), _summary(c).get("balancing_mechanism")
        if hm in primary and b is not None:
            k, n = per_hm.get(hm, (0, 0))
            per_hm[hm] = (k + (b == primary[hm]), n + 1)
    per_hm = {hm: per_hm[hm] for hm in HM_ORDER if hm in per_hm}
    worst = min(per_hm, key=lambda h: per_hm[h][0] / per_hm[h][1]) if per_hm else None
    g_primary = grade_fraction(*per_hm[worst]) if worst else "n/a"

    sec_k = sec_n = fin_k = fin_n = 0
    am_rel = []
    for c in cases:
        hm = _case(c).get("hm")
        thr = _summary(c).get("thrust_total_N") or {}
        fric = _num(thr.get("friction"))
        if secondary.get(hm) and fric is not None:
            vals = [_num(thr.get(m)) for m in secondary[hm]]
            if None not in vals:
                sec_n += 1
                sec_k += all(v > SECONDARY_MIN * abs(fric) for v in vals)
                am = _num(thr.get("added_mass"))
                if am is not None and fric:
                    am_rel.append(am / abs(fric))
        if primary.get(hm) == "pressure":
            a = _best_analysis(c)
            pr = _nums(((a or {}).get("thrust_per_link_N") or {}).get("pressure"))
            if pr is not None:
                fin_n += 1
                pos = sum(max(v, 0.0) for v in pr)
                fin_k += pos > 0 and max(pr[-1], 0.0) >= FIN_PRESSURE_SHARE * pos
    parts = [
        _part("primary", {hm: list(kn) for hm, kn in per_hm.items()}, g_primary,
              "primary: per HM, fraction of its cases whose balancing mechanism is the paper's primary one "
              f"({', '.join(f'{h} {m}' for h, m in primary.items())}); the smallest is graded, "
              f"pass ≥ {FRACTION_PASS:.3g}, near ≥ {FRACTION_NEAR:.3g}"),
        _fraction_part("secondary", sec_k, sec_n,
                       "HM-2…4 cases where every mechanism the paper names secondary gives a mean thrust "
                       f"> {SECONDARY_MIN:g} × |friction|"),
        _fraction_part("fin pressure", fin_k, fin_n,
                       f"pressure-balanced HMs' cases where the fin gives ≥ {FIN_PRESSURE_SHARE:g} of the positive "
                       "pressure thrust"),
    ]
    measured = {"primary_by_hm": {hm: list(kn) for hm, kn in per_hm.items()}, "secondary": [sec_k, sec_n],
                "fin_pressure_main": [fin_k, fin_n],
                "added_mass_over_friction_mean": statistics.fmean(am_rel) if am_rel else None}
    text = ("paper's primary in " + ", ".join(f"{h} {_frac(*kn)}" for h, kn in per_hm.items())
            + f"; secondary > {SECONDARY_MIN:.0%} friction {_frac(sec_k, sec_n)}"
            + f"; fin pressure main {_frac(fin_k, fin_n)}"
            + (f"; mean AM thrust {measured['added_mass_over_friction_mean']:+.1%} of friction" if am_rel else "")
            if per_hm else "no finite case")
    return _claim("C4", {"primary": dict(primary), "secondary": {k: list(v) for k, v in secondary.items()},
                         "pressure": "mainly from the caudal fin"}, measured, parts, text)


# ---- C5: drag thrust along the body --------------------------------------------------------------


def claim_c5(cases) -> dict:
    """C5: body drag thrusts; the fin's drag thrust is negligible except at NoA 2 / HM-1 (Fig. 7)."""
    exc = PAPER["fin_drag_exception"]
    body_k = body_n = neg_k = neg_n = exc_k = exc_n = 0
    shares = []
    for c in cases:
        d = _nums(_summary(c).get("drag_thrust_per_link_N"))
        if d is None or len(d) < 2:
            continue
        total = sum(abs(v) for v in d)
        share = abs(d[-1]) / total if total > 0 else 0.0
        shares.append(share)
        body_n += 1
        body_k += sum(d[:-1]) > 0
        if (_case(c).get("noa"), _case(c).get("hm")) == (exc["noa"], exc["hm"]):
            exc_n += 1
            exc_k += share >= NEGLIGIBLE
        else:
            neg_n += 1
            neg_k += share < NEGLIGIBLE
    parts = [
        _fraction_part("body drag thrusts", body_k, body_n, "cases whose body links' summed drag thrust is > 0"),
        _fraction_part("fin negligible", neg_k, neg_n,
                       f"cases other than NoA {exc['noa']}/{exc['hm']} with fin share of |drag thrust| "
                       f"< {NEGLIGIBLE:g}"),
        _fraction_part("the exception", exc_k, exc_n,
                       f"NoA {exc['noa']}/{exc['hm']} cases with fin share of |drag thrust| ≥ {NEGLIGIBLE:g}"),
    ]
    measured = {"body_drag_thrusts": [body_k, body_n], "fin_negligible": [neg_k, neg_n],
                "exception_not_negligible": [exc_k, exc_n],
                "fin_share_median": statistics.median(shares) if shares else None,
                "fin_share_max": max(shares) if shares else None}
    text = (f"body drag > 0 {_frac(body_k, body_n)}; fin share < {NEGLIGIBLE:.0%} in {_frac(neg_k, neg_n)} "
            f"(median {_g(measured['fin_share_median'], 2)}); NoA {exc['noa']}/{exc['hm']} ≥ {NEGLIGIBLE:.0%} "
            f"{_frac(exc_k, exc_n)}" if body_n else "no finite case")
    return _claim("C5", {"body_drag": "thrust", "fin_drag": "negligible", "exception": dict(exc)},
                  measured, parts, text)


# ---- C6: torques about the fin joint -------------------------------------------------------------


def claim_c6(cases) -> dict:
    """C6: tail added-mass ≈ spring torque except at low stiffness; tail drag torque negligible.

    The records hold the torques about the fin joint only: the body-segment half of the paper's
    "drag negligible" is not measured here (docs/scorecard.md)."""
    low = PAPER["tail_torque_exception_stiffness"]
    sim_k = sim_n = low_k = low_n = drag_k = drag_n = 0
    ratios, drag_rel = [], []
    for c in cases:
        if _ca(c) <= 0:  # no added mass (HM-1): the claim is about the reactive models
            continue
        tq = _summary(c).get("tail_torque_rms_Nm") or {}
        am, sp, dr = (_num(tq.get(k)) for k in ("added_mass", "spring", "drag"))
        if am is None or sp is None or dr is None or sp <= 0:
            continue
        r = am / sp
        ratios.append(r)
        similar = 1 / SIMILAR_FACTOR <= r <= SIMILAR_FACTOR
        if _case(c).get("stiffness") == low:
            low_n += 1
            low_k += not similar
        else:
            sim_n += 1
            sim_k += similar
        drag_n += 1
        ref = max(am, sp)
        drag_rel.append(dr / ref)
        drag_k += dr < NEGLIGIBLE * ref
    parts = [
        _fraction_part("AM ≈ spring", sim_k, sim_n,
                       f"HM-2…4 cases not at stiffness {low} with tail added-mass/spring RMS torque in "
                       f"[1/{SIMILAR_FACTOR:g}, {SIMILAR_FACTOR:g}]"),
        _fraction_part("except low stiffness", low_k, low_n,
                       f"HM-2…4 cases at stiffness {low} with that ratio outside "
                       f"[1/{SIMILAR_FACTOR:g}, {SIMILAR_FACTOR:g}]"),
        _fraction_part("tail drag negligible", drag_k, drag_n,
                       f"HM-2…4 cases with tail drag RMS torque < {NEGLIGIBLE:g} × max(added-mass, spring); "
                       "body-segment torques are not in the records, not graded"),
    ]
    measured = {"am_similar_to_spring": [sim_k, sim_n], "low_stiffness_not_similar": [low_k, low_n],
                "tail_drag_negligible": [drag_k, drag_n],
                "am_over_spring_min": min(ratios) if ratios else None,
                "am_over_spring_max": max(ratios) if ratios else None,
                "drag_over_max_min": min(drag_rel) if drag_rel else None,
                "drag_over_max_max": max(drag_rel) if drag_rel else None,
                "body_torques": "not in the records"}
    text = (f"AM/spring {_g(measured['am_over_spring_min'], 2)}–{_g(measured['am_over_spring_max'], 2)}: similar "
            f"{_frac(sim_k, sim_n)} (H, M), not similar at {low} {_frac(low_k, low_n)}; tail drag/max "
            f"{_g(measured['drag_over_max_min'], 2)}–{_g(measured['drag_over_max_max'], 2)}, negligible "
            f"{_frac(drag_k, drag_n)}; body torques not recorded" if drag_n else "no finite HM-2…4 case")
    return _claim("C6", {"tail_am_vs_spring": "similar magnitude", "exception_stiffness": low,
                         "drag_torque": "negligible"}, measured, parts, text)


# ---- C7: speed vs stiffness ----------------------------------------------------------------------


def claim_c7(cases) -> dict:
    """C7: speed depends only weakly on stiffness (Sec. IV): median over (NoA, HM) groups of max/min − 1."""
    effects, lh = [], []
    effects_low, effects_high = [], []  # each group's effect with its speeds moved within their noise
    low_fastest = n_low = 0
    for _, sel in _groups(cases, ("noa", "hm")).items():
        v = {_case(c).get("stiffness"): _num(_summary(c).get("speed_cm_s")) for c in sel}
        noise = {_case(c).get("stiffness"): _speed_noise(c) for c in sel}
        v = {k: x for k, x in v.items() if x is not None}
        if len(v) < 2:
            continue
        lo, hi = min(v.values()), max(v.values())
        effects.append(hi / lo - 1 if lo > 0 else math.inf)
        # smallest: every speed moved towards the group's middle; largest: the extremes apart
        moved_lo = [x + noise[k] if x < (lo + hi) / 2 else x - noise[k] for k, x in v.items()]
        lo2, hi2 = min(moved_lo), max(moved_lo)
        effects_low.append(max(0.0, hi2 / lo2 - 1) if lo2 > 0 else math.inf)
        lo3, hi3 = min(x - noise[k] for k, x in v.items()), max(x + noise[k] for k, x in v.items())
        effects_high.append(hi3 / lo3 - 1 if lo3 > 0 else math.inf)
        if "L" in v:
            n_low += 1
            low_fastest += v["L"] == hi
        if "L" in v and "H" in v and v["H"] > 0:
            lh.append(v["L"] / v["H"])
    med = statistics.median(effects) if effects else None
    med = None if med is not None and not math.isfinite(med) else med  # a group that does not swim forward
    g = grade_at_most(med, STIFFNESS_EFFECT_PASS, STIFFNESS_EFFECT_NEAR)
    if effects and med is None:
        g = "fail"
    rule = ("weak dependence: median over (NoA, HM) groups of max/min speed over stiffness − 1; "
            f"pass ≤ {STIFFNESS_EFFECT_PASS:g}, near ≤ {STIFFNESS_EFFECT_NEAR:g}")
    if med is None:
        parts = [_part("weak dependence", med, g, rule)]
    else:
        ends = [statistics.median(e) for e in (effects_low, effects_high)]
        parts = [_noisy_part("weak dependence", med, [g] + [grade_at_most(e if math.isfinite(e) else None,
                                                                           STIFFNESS_EFFECT_PASS, STIFFNESS_EFFECT_NEAR)
                                                             if math.isfinite(e) else "fail" for e in ends], rule)]
    finite = [e for e in effects if math.isfinite(e)]
    measured = {"groups": len(effects), "effect_median": med, "effect_max": max(finite) if finite else None,
                "low_fastest": [low_fastest, n_low], "L_over_H_min": min(lh) if lh else None,
                "L_over_H_max": max(lh) if lh else None}
    text = (f"max/min over stiffness − 1: median {_g(med, 2)} (max {_g(measured['effect_max'], 2)}); "
            f"L fastest {_frac(low_fastest, n_low)}"
            + (f", L/H {min(lh):.2f}–{max(lh):.2f}" if lh else "") + _noise_note(parts)
            if effects else "needs ≥ 2 stiffnesses")
    return _claim("C7", {"stiffness_effect": "weak"}, measured, parts, text)


# ---- C8: caudal-fin kinematics -------------------------------------------------------------------


def _fin_motion(c):
    """(fin-joint amplitude rad, fin lag behind the last actuated joint in cycles) of the best repeat."""
    a = _best_analysis(c)
    amp = _nums((a or {}).get("joint_amplitude_rad"))
    ph = _nums((a or {}).get("joint_phase_cycles"))
    if amp is None or ph is None or len(ph) < 2:
        return None
    return amp[-1], _wrap(ph[-1] - ph[-2])


def categorically_different(m1, m2) -> bool:
    """Two fin motions (amplitude rad, lag cycles) differ in kind (docs/scorecard.md, C8)."""
    (a1, l1), (a2, l2) = m1, m2
    big, small = max(a1, a2), min(a1, a2)
    if big >= FIN_VISIBLE_RAD and big >= FIN_AMPLITUDE_FACTOR * small:
        return True
    return small >= FIN_VISIBLE_RAD and abs(_wrap(l1 - l2)) >= FIN_PHASE_SHIFT_CYCLES


def claim_c8(cases) -> dict:
    """C8: HM-1's caudal-fin kinematics differ categorically from HM-2…4 in every (NoA, stiffness) group."""
    distinct = PAPER["fin_kinematics_distinct_hm"]
    k = n = 0
    amp1, amp_other = [], []
    for _, sel in _groups(cases, ("noa", "stiffness")).items():
        ref = [_fin_motion(c) for c in sel if _case(c).get("hm") == distinct]
        others = [_fin_motion(c) for c in sel if _case(c).get("hm") != distinct]
        ref = [m for m in ref if m is not None]
        others = [m for m in others if m is not None]
        if not ref or not others:
            continue
        n += 1
        k += all(categorically_different(ref[0], m) for m in others)
        amp1.append(ref[0][0])
        amp_other += [m[0] for m in others]
    parts = [_fraction_part("categorical difference", k, n,
                            f"(NoA, stiffness) groups where {distinct}'s fin differs in kind from every other HM's "
                            f"(amplitude ×{FIN_AMPLITUDE_FACTOR:g} with the larger ≥ {FIN_VISIBLE_RAD:g} rad, "
                            "or both "
                            f"≥ {FIN_VISIBLE_RAD:g} rad and lags ≥ {FIN_PHASE_SHIFT_CYCLES:g} cycle apart)")]
    rng = lambda xs: [min(xs), max(xs)] if xs else None  # noqa: E731
    measured = {"groups": n, "categorically_different": [k, n], "fin_amplitude_rad_distinct": rng(amp1),
                "fin_amplitude_rad_others": rng(amp_other)}

    def r(x):
        return f"{x[0]:.2g}–{x[1]:.2g}" if x else "–"

    text = (f"different in kind {_frac(k, n)}; fin amplitude {distinct} {r(rng(amp1))} rad, others "
            f"{r(rng(amp_other))} rad" if n else f"needs {distinct} and another HM")
    return _claim("C8", {"distinct_hm": distinct, "fin_kinematics": "categorically different"},
                  measured, parts, text)


# ---- the card ------------------------------------------------------------------------------------

_CLAIM_FUNCS = {"C1": claim_c1, "C2": claim_c2, "C3": claim_c3, "C4": claim_c4, "C5": claim_c5,
                "C6": claim_c6, "C7": claim_c7, "C8": claim_c8}


def scorecard(cases) -> dict:
    """Measure and grade C1–C8 on a sweep's case records (a list of ``cases/*.json`` dicts).

    Returns a JSON-ready dict: ``claims`` (C1…C8 → {``section``, ``paper`` (the statement),
    ``paper_values``, ``measured`` (numbers: speeds cm/s and BL/s, wavelengths cm, counts as
    [k, n]), ``parts`` (each {``part``, ``value``, ``grade``, ``rule``}), ``verdict``, ``rule``,
    ``this_sweep`` (one line)}; C1 may carry ``midline``), ``counts`` (verdict → number of claims),
    ``line`` ("N of 8 reproduced, M partly"), ``cases`` and ``cases_finite`` (cases with a finite
    speed).  Never raises on diverged or missing cases; they count as missing."""
    cases = list(cases)
    claims = {cid: _CLAIM_FUNCS[cid](cases) for cid in CLAIMS}
    counts = {v: sum(c["verdict"] == v for c in claims.values()) for v in VERDICTS}
    counts["parts_within_noise"] = sum(p["grade"] == NOISE for c in claims.values() for p in c["parts"])
    return {
        "format": FORMAT_VERSION,
        "cases": len(cases),
        "cases_finite": sum(_num(_summary(c).get("speed_cm_s")) is not None for c in cases),
        "claims": claims,
        "counts": counts,
        "line": summary_line(counts),
        "rules": "docs/scorecard.md",
    }


def summary_line(counts) -> str:
    """"N of 8 reproduced, M partly" (with the n/a count when there are any)."""
    line = f"{counts['reproduced']} of {len(CLAIMS)} reproduced, {counts['partly']} partly"
    line += f", {counts[NOISE]} within search noise" if counts.get(NOISE) else ""
    line += f" ({counts['n/a']} n/a)" if counts.get("n/a") else ""
    noisy = counts.get("parts_within_noise", 0)
    return line + (f"; {noisy} graded part{'s' if noisy != 1 else ''} within search noise" if noisy else "")


def verdict_text(claim: dict) -> str:
    """The verdict of a claim as a table prints it (C1's midline verdict beside the default)."""
    v = claim["verdict"]
    if "midline" in claim:
        v += f" (midline fit: {claim['midline']['verdict']})"
    return v


def sweep_text(claim: dict) -> str:
    """The measured side of a claim in one line (C1's midline numbers beside the default)."""
    t = claim["this_sweep"]
    if "midline" in claim:
        t += f"; midline fit: {claim['midline']['this_sweep']}"
    return t


def markdown_table(card: dict) -> list:
    """The scorecard as markdown lines: a table (claim, paper, this sweep, verdict) and the count line."""
    lines = ["| claim | paper | this sweep | verdict |", "| --- | --- | --- | --- |"]
    for cid, c in card["claims"].items():
        lines.append(f"| {cid} | {c['paper']} ({c['section']}) | {sweep_text(c)} | {verdict_text(c)} |")
    return lines + ["", card["line"]]
