"""The claims scorecard (docs/scorecard.md) on synthetic case records — no simulation.

``paper_like()`` builds the 36 records of a sweep that behaves as the paper says; each test then
changes the few fields a claim reads and checks that the claim's verdict flips to "partly" or
"not" (and to "n/a" when the sweep lacks the cases the claim needs), while diverged cases count as
missing and never raise."""

import copy
import json

import pytest

from mubot_jax.cli import main
from mubot_jax.campaign import scorecard as sc
from mubot_jax.study.cases import HM_ORDER, NOA_ORDER, PAPER, STIFFNESS_ORDER, case_name
from mubot_jax.campaign.report import SCORECARD_HEADING, write_report

SEG = 0.0274  # m, segment length at AR 2
FIN = 0.030  # m


def body_length(noa):
    return (noa + 1) * SEG + FIN


# speed in BL/s = HM level × NoA factor (falls with NoA) × a weak stiffness factor, chosen so that
# NoA 6/HM-4/H is the fastest case at 13.3 cm/s and NoA 2/HM-2/H the slowest at 4.32 cm/s.
SLOW, FAST = PAPER["slowest"]["speed_cm_s"], PAPER["fastest"]["speed_cm_s"]  # 2/HM-2/H, 6/HM-4/H
HM_BLS = {"HM-1": 0.50, "HM-2": SLOW / (100 * body_length(2)), "HM-3": 0.60,
          "HM-4": FAST / (100 * body_length(6) * 0.8)}
NOA_FACTOR = {2: 1.0, 4: 0.9, 6: 0.8}
STIFF_FACTOR = {"HM-2": {"H": 1.0, "M": 1.03, "L": 1.06}, "HM-4": {"H": 1.0, "M": 0.97, "L": 0.94}}


def record(noa, st, hm, speed_cm_s):
    """One case record in the layout of cases/*.json (the fields the report and the scorecard read)."""
    n_links = noa + 2
    if hm == "HM-1":
        thrust = {"added_mass": 0.0, "pressure": 0.0, "friction": -1e-3, "drag": 1e-3}
        pressure = [0.0] * n_links
    elif hm == "HM-2":
        thrust = {"added_mass": 0.2e-3, "pressure": 0.0, "friction": -1e-3, "drag": 0.8e-3}
        pressure = [0.0] * n_links
    else:
        thrust = {"added_mass": 0.2e-3, "pressure": 0.6e-3, "friction": -1e-3, "drag": 0.2e-3}
        pressure = [-0.01e-3] * (n_links - 1) + [0.61e-3]  # body pressure resistive, the fin's the thrust
    exception = (noa, hm) == (2, "HM-1")
    drag = [0.1e-3] * (n_links - 1) + [0.1e-3 if exception else 0.005e-3]
    if hm == "HM-1":
        tail = {"added_mass": 0.0, "pressure": 0.0, "friction": 1e-9, "drag": 0.5e-6, "spring": 1e-6}
    else:
        tail = {"added_mass": 2e-6 if st == "L" else 1e-6, "pressure": 1e-7, "friction": 1e-9, "drag": 0.05e-6,
                "spring": 1e-6}
    lam = 0.12 * (1 + 0.03 * (NOA_ORDER.index(noa) - 1) * (-1) ** HM_ORDER.index(hm))
    phases = [(0.25 * j) % 1 for j in range(noa)] + [(0.25 * (noa - 1) + 0.1) % 1]
    analysis = {
        "diverged": False, "joint_amplitude_rad": [0.5] * noa + [0.4 if hm == "HM-1" else 0.1],
        "joint_phase_cycles": phases, "wavelength_m": lam, "waves_per_segment": 0.25,
        "thrust_total_N": thrust, "thrust_per_link_N": {"pressure": pressure, "drag": drag},
        "drag_thrust_per_link_N": drag, "tail_torque_rms_Nm": tail,
    }
    bl = body_length(noa)
    summary = {
        "best_repeat": 0, "speed_cm_s": speed_cm_s, "speed_BL_s": speed_cm_s / 100 / bl,
        "speed_cm_s_mean": speed_cm_s, "speed_cm_s_std": 0.0, "wavelength_m": lam, "waves_per_segment": 0.25,
        "A_bar_over_l": 0.3, "U_over_lf": 0.8, "frequency_Hz": 2.0, "thrust_total_N": thrust,
        "tail_torque_rms_Nm": tail, "drag_thrust_per_link_N": drag,
        "balancing_mechanism": max((k for k in thrust if k != "friction"), key=thrust.get),
    }
    return {"case": {"name": case_name(noa, st, hm), "noa": noa, "stiffness": st, "hm": hm,
                     "ca": 0.0 if hm == "HM-1" else 1.0, "segment_length_m": SEG, "body_length_m": bl},
            "summary": summary,
            "repeats": [{"repeat": 0, "final_speed_cm_s": speed_cm_s, "best_gait": {},
                         "learning_curve": {"max_reward": [0.01, speed_cm_s / 100]}, "analysis": analysis}]}


def paper_like():
    cases = []
    for noa in NOA_ORDER:
        for st in STIFFNESS_ORDER:
            for hm in HM_ORDER:
                f = STIFF_FACTOR.get(hm, {"H": 1.0, "M": 0.98, "L": 0.96})[st]
                cases.append(record(noa, st, hm, 100 * body_length(noa) * HM_BLS[hm] * NOA_FACTOR[noa] * f))
    return cases


def edit(cases, where, fn):
    """A deep copy of ``cases`` with ``fn(record)`` applied to the records for which ``where(case)``."""
    out = copy.deepcopy(cases)
    for c in out:
        if where(c["case"]):
            fn(c)
    return out


def verdict(cases, cid):
    return sc.scorecard(cases)["claims"][cid]["verdict"]


def set_speed(c, cm):
    c["summary"]["speed_cm_s"] = cm
    c["summary"]["speed_BL_s"] = cm / 100 / c["case"]["body_length_m"]


def scale_speed(factor):
    return lambda c: set_speed(c, c["summary"]["speed_cm_s"] * factor)


def set_wavelength(lam):
    def fn(c):
        c["summary"]["wavelength_m"] = lam(c["case"])
        c["summary"]["waves_per_segment"] = SEG / lam(c["case"])
    return fn


def set_thrust(**kw):
    def fn(c):
        th = c["summary"]["thrust_total_N"] = {**c["summary"]["thrust_total_N"], **kw}
        c["summary"]["balancing_mechanism"] = max((k for k in th if k != "friction"), key=th.get)
    return fn


def set_tail(**kw):
    def fn(c):
        c["summary"]["tail_torque_rms_Nm"] = {**c["summary"]["tail_torque_rms_Nm"], **kw}
    return fn


def set_drag(body, fin):
    def fn(c):
        n = c["case"]["noa"] + 1
        c["summary"]["drag_thrust_per_link_N"] = [body] * n + [fin]
    return fn


def set_fin(amp=None, lag=None):
    def fn(c):
        a = c["repeats"][0]["analysis"]
        if amp is not None:
            a["joint_amplitude_rad"][-1] = amp
        if lag is not None:
            a["joint_phase_cycles"][-1] = (a["joint_phase_cycles"][-2] + lag) % 1
    return fn


ALL = lambda k: True  # noqa: E731


def test_the_paper_like_sweep_reproduces_every_claim():
    card = sc.scorecard(paper_like())
    assert {cid: c["verdict"] for cid, c in card["claims"].items()} == {cid: "reproduced" for cid in sc.CLAIMS}
    assert card["line"] == "8 of 8 reproduced, 0 partly" and card["cases"] == card["cases_finite"] == 36
    for c in card["claims"].values():
        assert c["paper"] == PAPER["claims"][c["claim"]]["statement"] and c["rule"] and c["this_sweep"]
        assert all(p["grade"] == "pass" for p in c["parts"])
    assert "midline" not in card["claims"]["C1"]  # no midline wavelength in these records
    json.dumps(card)  # JSON-ready as it is


# (claim, the edit that makes it "partly", the edit that makes it "not"); each edit is (where, fn)
FLIPS = {
    "C1": ((ALL, set_wavelength(lambda k: 0.12 * {2: 0.75, 4: 1.0, 6: 1.25}[k["noa"]])),  # grows with NoA
           (ALL, set_wavelength(lambda k: 0.05 * k["noa"]))),  # 10–30 cm, mean 20 cm
    "C2": ((ALL, lambda c: set_speed(c, {2: 4.0, 4: 8.0, 6: 13.0}[c["case"]["noa"]])),  # BL/s rises
           (ALL, lambda c: set_speed(c, {2: 5.0, 4: 12.0, 6: 6.0}[c["case"]["noa"]]))),  # neither
    "C3": ((lambda k: (k["noa"], k["hm"], k["stiffness"]) == (6, "HM-4", "L"),  # 2% faster than 6/HM-4/H
            scale_speed(1.02 / STIFF_FACTOR["HM-4"]["L"])),
           (lambda k: (k["noa"], k["hm"], k["stiffness"]) in ((2, "HM-2", "H"), (6, "HM-4", "H")),
            lambda c: scale_speed(0.5 if c["case"]["noa"] == 6 else 2.0)(c))),  # the named cases swap places
    "C4": ((lambda k: k["hm"] == "HM-4" and k["noa"] == 6, set_thrust(pressure=0.1e-3, drag=0.5e-3)),
           (lambda k: k["hm"] != "HM-1", lambda c: (set_thrust(pressure=0.05e-3, drag=0.8e-3, added_mass=-0.01e-3)(c),
                                                      c["repeats"][0]["analysis"]["thrust_per_link_N"].update(
                                                          pressure=[0.05e-3] * (c["case"]["noa"] + 1) + [0.0])))),
    "C5": ((lambda k: (k["noa"], k["hm"]) == (2, "HM-1"), set_drag(0.1e-3, 0.001e-3)),  # no exception
           (ALL, lambda c: set_drag(-0.1e-3, 0.001e-3 if (c["case"]["noa"], c["case"]["hm"]) == (2, "HM-1")
                                    else 0.5e-3)(c))),
    "C6": ((lambda k: k["stiffness"] == "L", set_tail(added_mass=1e-6)),  # similar at L too
           (ALL, lambda c: set_tail(added_mass=1e-6 if c["case"]["stiffness"] == "L" else 3e-6, drag=1e-6)(c))),
    "C7": ((lambda k: k["stiffness"] == "L", scale_speed(1.2)), (lambda k: k["stiffness"] == "L", scale_speed(1.5))),
    "C8": ((lambda k: k["hm"] == "HM-1" and k["noa"] == 6, set_fin(amp=0.1)),  # alike in 3 of 9 groups
           (ALL, set_fin(amp=0.05))),  # every fin nearly rigid
}


@pytest.mark.parametrize("cid", sc.CLAIMS)
@pytest.mark.parametrize("expected", ["partly", "not"])
def test_each_claim_flips(cid, expected):
    where, fn = FLIPS[cid][0 if expected == "partly" else 1]
    assert verdict(edit(paper_like(), where, fn), cid) == expected


def set_noise(fraction):
    """The repeats' sd of a case's speed, as a fraction of its speed."""
    return lambda c: c["summary"].update(speed_cm_s_std=fraction * c["summary"]["speed_cm_s"])


def test_differences_within_the_search_noise_are_not_graded():
    """A part comparing optimised speeds is graded "noise" exactly when moving the speeds within
    ±2 sd of their repeats can change its grade; a noise that cannot change it leaves the grade.

    The paper-like sweep's C3 rests on the fastest case leading the runner-up (6/HM-4/M, 3 % behind)
    and C7 on stiffness effects of 3–6 %: a repeat spread of 0.1 % decides neither, 3 % decides both
    parts away (the verdict then rests on what is left, or is "noise" when nothing is)."""
    base = sc.scorecard(paper_like())
    quiet = sc.scorecard(edit(paper_like(), ALL, set_noise(0.001)))
    assert quiet["claims"] == base["claims"] and quiet["line"] == base["line"]
    noisy = sc.scorecard(edit(paper_like(), ALL, set_noise(0.03)))
    c3 = {p["part"]: p for p in noisy["claims"]["C3"]["parts"]}
    assert c3["fastest case"]["grade"] == sc.NOISE and set(c3["fastest case"]["grades_within_noise"]) >= {"pass"}
    assert c3["slowest speed"]["grade"] == "pass"  # exact to the paper: ±6 % stays within the 10 % pass
    assert noisy["claims"]["C3"]["verdict"] == "reproduced"  # graded on the parts the noise cannot move
    assert c3["slowest case"]["grade"] == sc.NOISE  # 2/HM-2/H is 3 % below 2/HM-2/M
    assert noisy["claims"]["C3"]["this_sweep"].endswith("; fastest case, slowest case within search noise")
    c7 = noisy["claims"]["C7"]
    assert c7["parts"][0]["grade"] == sc.NOISE and c7["verdict"] == sc.NOISE
    assert noisy["counts"][sc.NOISE] >= 1 and "within search noise" in noisy["line"]
    # a wavelength or a thrust share is not a speed difference: never graded as noise
    assert all(p["grade"] != sc.NOISE for cid in ("C1", "C4", "C5", "C6", "C8") for p in noisy["claims"][cid]["parts"])
    # C2: NoA 4 → 6 steps are ≥ 7 % in cm/s here, so 3 % noise cannot flip a group's rise
    assert noisy["claims"]["C2"]["parts"][0]["grade"] == "pass"


@pytest.mark.parametrize("cid, keep", [
    ("C2", lambda k: k["noa"] == 4),  # one NoA
    ("C3", lambda k: (k["noa"], k["hm"], k["stiffness"]) not in ((6, "HM-4", "H"), (2, "HM-2", "H"))),
    ("C4", lambda k: False),
    ("C5", lambda k: False),
    ("C6", lambda k: k["hm"] == "HM-1"),  # no added mass
    ("C7", lambda k: k["stiffness"] == "M"),  # one stiffness
    ("C8", lambda k: k["hm"] in ("HM-3", "HM-4")),  # no HM-1
])
def test_claims_without_the_cases_they_need_are_na(cid, keep):
    cases = [c for c in paper_like() if keep(c["case"])]
    assert verdict(cases, cid) == "n/a"


def test_a_part_without_its_cases_is_left_out_of_the_verdict():
    # no NoA 2 / HM-1 cases: C5's exception cannot be graded, the other two parts still pass
    cases = [c for c in paper_like() if (c["case"]["noa"], c["case"]["hm"]) != (2, "HM-1")]
    c5 = sc.scorecard(cases)["claims"]["C5"]
    assert [p["grade"] for p in c5["parts"]] == ["pass", "pass", "n/a"] and c5["verdict"] == "reproduced"


def test_c1_midline_wavelength_is_graded_beside_the_joint_lag_one():
    cases = edit(paper_like(), ALL, lambda c: c["summary"].update(wavelength_midline_m=0.05 * c["case"]["noa"]))
    c1 = sc.scorecard(cases)["claims"]["C1"]
    assert c1["verdict"] == "reproduced" and c1["midline"]["verdict"] == "not"
    assert c1["midline"]["measured"]["definition"] == "wavelength_midline_m"
    assert c1["midline"]["measured"]["wavelength_cm_mean"] == pytest.approx(20.0)
    assert sc.verdict_text(c1) == "reproduced (midline fit: not)"
    assert "midline fit:" in sc.sweep_text(c1)


def test_c1_head_ward_waves_are_counted_not_averaged():
    """A wave running head-ward (λ < 0) is no body wavelength: averaging signed λ gave a quick
    sweep's "-54.9 ± 70 cm".  Such cases leave the statistics and are graded as a share."""
    head_ward = lambda k: k["noa"] == 2  # noqa: E731  (12 of 36 cases)
    cases = edit(paper_like(), head_ward, set_wavelength(lambda k: -0.3))
    c1 = sc.scorecard(cases)["claims"]["C1"]
    assert c1["measured"]["n_cases"] == 24 and c1["measured"]["n_head_ward"] == 12
    assert c1["measured"]["wavelength_cm_mean"] == pytest.approx(12.0)  # the tail-ward cases' λ alone
    assert [p["part"] for p in c1["parts"]][0] == "direction" and c1["parts"][0]["grade"] == "near"  # 24/36
    assert c1["verdict"] == "partly" and "head-ward wave (λ < 0, left out) in 12/36" in c1["this_sweep"]
    assert "-" not in c1["this_sweep"].split(" cm")[0]
    # every wave head-ward: no wavelength to grade, the direction fails
    c1 = sc.scorecard(edit(paper_like(), ALL, set_wavelength(lambda k: -0.3)))["claims"]["C1"]
    assert c1["verdict"] == "not" and c1["this_sweep"].startswith("no tail-ward wave")
    # every wave tail-ward: no direction part, so it cannot dilute the others
    assert "direction" not in [p["part"] for p in sc.scorecard(paper_like())["claims"]["C1"]["parts"]]


def test_c3_the_fitted_speed_is_not_graded():
    # the paper's fastest case at twice its speed (a cap fitted on another target) changes no part
    cases = edit(paper_like(), lambda k: (k["noa"], k["hm"], k["stiffness"]) == (6, "HM-4", "H"), scale_speed(2.0))
    c3 = sc.scorecard(cases)["claims"]["C3"]
    assert c3["verdict"] == "reproduced"
    assert c3["measured"]["paper_fastest_case"]["speed_cm_s"] == pytest.approx(2 * FAST)


def test_c8_phase_shift_of_a_bending_fin_counts_as_categorical():
    # all fins bend by 0.3 rad; HM-1's lags the peduncle by a third of a cycle more
    cases = edit(paper_like(), ALL, set_fin(amp=0.3, lag=0.1))
    cases = edit(cases, lambda k: k["hm"] == "HM-1", set_fin(lag=0.1 + 1 / 3))
    assert verdict(cases, "C8") == "reproduced"
    assert not sc.categorically_different((0.05, 0.0), (0.02, 0.5))  # two nearly rigid fins
    assert sc.categorically_different((0.25, 0.0), (0.1, 0.0))  # ×2.5 in amplitude


def test_grading_helpers():
    assert [sc.grade_fraction(k, 12) for k in (12, 10, 9, 6, 5)] == ["pass", "pass", "near", "near", "fail"]
    assert sc.grade_fraction(0, 0) == "n/a"
    assert [sc.verdict(g) for g in (["pass", "n/a"], ["fail", "fail"], ["fail", "near"], ["n/a"])] == \
        ["reproduced", "not", "partly", "n/a"]


def diverged(c):
    s = c["summary"]
    for k in ("speed_cm_s", "speed_BL_s", "speed_cm_s_mean", "speed_cm_s_std", "wavelength_m", "waves_per_segment",
              "A_bar_over_l", "U_over_lf", "thrust_total_N", "tail_torque_rms_Nm", "drag_thrust_per_link_N",
              "balancing_mechanism"):
        s[k] = None
    c["repeats"][0]["analysis"] = {"diverged": True}


def test_diverged_cases_count_as_missing_and_never_raise():
    some = {(4, "M", "HM-3"), (6, "L", "HM-1"), (2, "H", "HM-4")}
    cases = edit(paper_like(), lambda k: (k["noa"], k["stiffness"], k["hm"]) in some, diverged)
    card = sc.scorecard(cases)
    assert card["cases"] == 36 and card["cases_finite"] == 33
    assert card["line"] == "8 of 8 reproduced, 0 partly"
    assert card["claims"]["C5"]["measured"]["body_drag_thrusts"] == [33, 33]
    card = sc.scorecard(edit(paper_like(), ALL, diverged))
    assert set(c["verdict"] for c in card["claims"].values()) == {"n/a"}
    assert card["line"] == "0 of 8 reproduced, 0 partly (8 n/a)"
    json.dumps(card)
    assert sc.scorecard([])["counts"]["n/a"] == 8


def test_report_writes_the_scorecard_and_the_cli_prints_it(tmp_path, capsys):
    cases = edit(paper_like(), ALL, set_fin(amp=0.05))  # C8 not
    for c in cases:
        (tmp_path / "cases").mkdir(exist_ok=True)
        (tmp_path / "cases" / f"{c['case']['name']}.json").write_text(json.dumps(c))
    res = write_report(tmp_path)
    assert "scorecard.png" in res["figures"] and (tmp_path / "figures" / "scorecard.png").stat().st_size > 0
    stored = json.loads((tmp_path / "scorecard.json").read_text())
    assert stored == json.loads(json.dumps(res["scorecard"])) and stored["claims"]["C8"]["verdict"] == "not"
    md = (tmp_path / "summary.md").read_text()
    above, heading, section = md.partition("\n" + SCORECARD_HEADING + "\n")
    assert heading and "## All cases" in above and "Claims" not in above  # the scorecard is the last section
    assert f"| C8 | {PAPER['claims']['C8']['statement']} (Sec. III-B, Video S1) |" in section
    assert "7 of 8 reproduced, 0 partly" in section
    capsys.readouterr()
    assert main(["report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("36 cases: ") and "| claim | paper | this sweep | verdict |" in out
    assert "7 of 8 reproduced, 0 partly" in out


def test_the_sweep_command_prints_the_scorecard_after_its_report(tmp_path, capsys, monkeypatch):
    """`mubot-jax sweep` ends with write_report and the scorecard table (the sweep itself stubbed out:
    its folder is pre-filled with the paper-like records)."""
    from mubot_jax.study import sweep

    (tmp_path / "cases").mkdir()
    for c in paper_like():
        (tmp_path / "cases" / f"{c['case']['name']}.json").write_text(json.dumps(c))
    monkeypatch.setattr(sweep, "run_sweep", lambda *a, **k: {"complete": True, "no_result": [], "diverged": {}})
    capsys.readouterr()
    assert main(["sweep", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "| claim | paper | this sweep | verdict |" in out and out.rstrip().endswith("8 of 8 reproduced, 0 partly")
    assert (tmp_path / "scorecard.json").is_file()


def test_sparse_records_never_raise():
    """Records holding only a few fields (no repeats, no analysis, missing summary keys, NaN-like
    values) are scored without raising; what they lack is missing."""
    sparse = [
        {"case": {"noa": 2, "stiffness": "H", "hm": "HM-3"}, "summary": {"speed_cm_s": 5.0, "speed_BL_s": 0.25}},
        {"case": {"noa": 4, "stiffness": "H", "hm": "HM-3"}, "summary": {"speed_cm_s": 7.0, "speed_BL_s": 0.2,
                                                                         "wavelength_m": float("nan")}},
        {"case": {"noa": 4, "stiffness": "L", "hm": "HM-1"}, "summary": None, "repeats": [{"analysis": None}]},
        {"case": {"noa": 2, "stiffness": "L", "hm": "HM-1"},
         "summary": {"best_repeat": 3, "drag_thrust_per_link_N": [None, 1.0], "tail_torque_rms_Nm": {"spring": 0.0}}},
    ]
    card = sc.scorecard(sparse)
    v = {cid: c["verdict"] for cid, c in card["claims"].items()}
    assert v["C2"] == "reproduced"  # the one (HM-3, H) group: cm/s rises, BL/s falls
    assert v["C1"] == v["C5"] == v["C6"] == v["C8"] == "n/a"  # no finite wavelength, drag list, torques, fin
    json.dumps(card)
