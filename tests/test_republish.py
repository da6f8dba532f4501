"""The republish rule's verdicts (benchmarks/republish_check.py): the float32 error may grow to
1.5× the old code's or to 1e-4, no gait may stop being finite, and the change of the sweep's best
speeds must stay within EPHE's own seed-to-seed spread (median and 90th percentile)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "republish_check.py"
_spec = importlib.util.spec_from_file_location("republish_check", _PATH)
rc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rc)


def _group(r64, err):
    """float32 and float64 rewards whose relative errors are ``err`` (speeds above the floor)."""
    r64 = np.asarray(r64, float)
    return {"f32": list(r64 * (1 + np.asarray(err, float))), "f64": list(r64)}


def test_relative_error_uses_the_speed_floor_and_marks_non_finite_rewards():
    err = rc.relative_errors([0.1 + 1e-6, 1e-6, np.nan], [0.1, 0.0, 0.1])
    np.testing.assert_allclose(err[:2], [1e-5, 1e-6 / rc.SPEED_FLOOR])
    assert np.isnan(err[2])


def test_physics_allows_growth_to_one_and_a_half_times_the_old_error_or_to_1e_4():
    r64 = [0.05, 0.1, 0.2]
    old = {"g": _group(r64, [1e-3, 2e-3, 4e-3])}
    assert rc.physics_verdict(old, {"g": _group(r64, [1e-3, 2e-3, 5.9e-3])})[0]["ok"]  # 1.475× the old worst
    row = rc.physics_verdict(old, {"g": _group(r64, [1e-3, 2e-3, 6.1e-3])})[0]
    assert not row["ok"] and row["bound"] == pytest.approx(6e-3)
    tiny = {"g": _group(r64, [1e-7, 1e-7, 1e-7])}  # far below the absolute tolerance: 10x is fine
    assert rc.physics_verdict(tiny, {"g": _group(r64, [1e-6, 1e-6, 9e-5])})[0]["ok"]
    assert not rc.physics_verdict(tiny, {"g": _group(r64, [1e-6, 1e-6, 1.1e-4])})[0]["ok"]


def test_physics_fails_a_gait_that_stops_being_finite():
    old = {"g": {"f32": [0.1, 0.2], "f64": [0.1, 0.2]}}
    row = rc.physics_verdict(old, {"g": {"f32": [0.1, np.nan], "f64": [0.1, 0.2]}})[0]
    assert row["lost_finite"] == 1 and not row["ok"]
    # a gait that already diverged in the old code is not held against the new one
    both = {"g": {"f32": [0.1, np.nan], "f64": [0.1, np.nan]}}
    assert rc.physics_verdict(both, both)[0]["ok"]


def test_study_compares_the_change_with_the_seed_spread():
    old0 = {f"c{i}": 10.0 + i for i in range(10)}
    old1 = {c: v + (0.5 if i % 2 else -0.3) for i, (c, v) in enumerate(old0.items())}  # spread 0.3–0.5
    same = rc.study_verdict(old0, old1, dict(old0))
    assert same["ok"] and same["change_median"] == 0.0 and same["spread_median"] == pytest.approx(0.4)
    within = {c: v + 0.2 for c, v in old0.items()}
    assert rc.study_verdict(old0, old1, within)["ok"]
    one_far = dict(within, c3=old0["c3"] + 5.0)  # one case: moves the 90th percentile beyond the spread's
    assert not rc.study_verdict(old0, old1, one_far)["ok"]
    assert not rc.study_verdict(old0, old1, {c: v + 0.45 for c, v in old0.items()})["ok"]  # median too large
    assert not rc.study_verdict(old0, old1, dict(old0, c0=float("nan")))["ok"]
    with pytest.raises(ValueError, match="c9"):
        rc.study_verdict(old0, old1, {c: v for c, v in old0.items() if c != "c9"})


def test_scorecard_changes_name_each_changed_part():
    def card(grade):
        return {"claims": {"C1": {"parts": [{"part": "level", "grade": "fail"}, {"part": "constancy", "grade": grade}]}}}

    assert rc.scorecard_changes(card("near"), card("near")) == []
    assert rc.scorecard_changes(card("near"), card("pass")) == ["C1/constancy: near → pass"]


def test_best_speeds_take_each_cases_best_finite_repeat(tmp_path):
    csv = tmp_path / "results.csv"
    csv.write_text("noa,stiffness,hm,repeat,speed_cm_s\n2,H,HM-1,0,\n2,H,HM-1,1,4.1\n2,H,HM-1,2,3.9\n"
                   "4,L,HM-4,0,\n4,L,HM-4,1,nan\n")
    best = rc.best_speeds(csv)
    assert best["2/H/HM-1"] == 4.1 and np.isnan(best["4/L/HM-4"])


def _sweep_folder(path, speeds: dict):
    """A finished sweep folder holding only what the study check reads: ``{case: speed}``, one repeat."""
    path.mkdir()
    rows = "".join(f"{c.split('/')[0]},{c.split('/')[1]},{c.split('/')[2]},0,{v}\n" for c, v in speeds.items())
    (path / "results.csv").write_text("noa,stiffness,hm,repeat,speed_cm_s\n" + rows)
    (path / "finished.json").write_text("{}")
    (path / "scorecard.json").write_text('{"claims": {"C1": {"parts": [{"part": "level", "grade": "partly"}]}}}')
    return path


def test_the_study_check_from_finished_folders_counts_cases_left_out_as_unchanged(tmp_path, capsys):
    cases = [f"{n}/H/HM-{h}" for n in (2, 4) for h in (1, 2, 3)]
    base = {c: 5.0 + i for i, c in enumerate(cases)}
    old0 = _sweep_folder(tmp_path / "old0", base)
    old1 = _sweep_folder(tmp_path / "old1", {c: v + (0.01 if i % 2 else 0.0) for i, (c, v) in enumerate(base.items())})
    # a change of the HM-2 and HM-3 cases only, each moved less than the seeds' spread: passes,
    # the HM-1 cases taken from old seed 0 (unchanged); no scorecard comparison of partial sweeps
    part = _sweep_folder(tmp_path / "part", {c: v + 0.001 for c, v in base.items() if not c.endswith("HM-1")})
    assert rc.main(["--from-folders", str(old0), str(old1), str(part)]) == 0
    out = capsys.readouterr().out
    assert "4 of 6 cases from the new folders" in out and "scorecard: not compared" in out and "study PASS" in out
    # the same change beside a full new sweep that moves every case by more than the spread: fails
    moved = _sweep_folder(tmp_path / "moved", {c: v + 0.02 for c, v in base.items()})
    assert rc.main(["--from-folders", str(old0), str(old1), str(moved), "--json", str(tmp_path / "v.json")]) == 1
    out = capsys.readouterr().out
    assert "scorecard part grades: unchanged" in out and "study FAIL" in out
    assert (tmp_path / "v.json").is_file()
    for argv, words in ((["--from-folders", str(old0), str(old1)], "OLD0 OLD1 NEW"),
                        (["HEAD", "--from-folders", str(old0), str(old1), str(part)], "no revision"), ([], "OLD_REV")):
        with pytest.raises(SystemExit) as exc:
            rc.main(argv)
        assert exc.value.code == 2 and words in capsys.readouterr().err
    with pytest.raises(SystemExit, match="not a finished sweep folder"):
        rc.main(["--from-folders", str(old0), str(old1), str(tmp_path / "missing")])


def test_the_command_refuses_bad_input_before_any_work(tmp_path, capsys):
    for argv, words in ((["HEAD", "--sweep-args=--seed 3"], "--seed"), (["HEAD", "--gaits", "1"], "--gaits"),
                        (["no-such-revision-xyz", "--work", str(tmp_path)], "not a revision")):
        with pytest.raises(SystemExit) as exc:
            rc.main(argv)
        assert exc.value.code == 2 and words in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written
    # a work folder of another check (other revisions, gaits or sweep) is not mixed into this one
    other = tmp_path / "other"
    other.mkdir()
    (other / "identity.json").write_text('{"old": "abc1234", "new": "def5678", "gaits": 64, "sweep_args": []}')
    with pytest.raises(SystemExit) as exc:
        rc.main(["HEAD", "--work", str(other)])
    assert exc.value.code == 2 and "holds another check" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["identity.json"]


def test_the_working_trees_digest_follows_its_sources(tmp_path):
    (tmp_path / "mubot_jax").mkdir()
    (tmp_path / "mubot_jax" / "a.py").write_text("x = 1\n")
    first = rc.source_digest(tmp_path)
    assert rc.source_digest(tmp_path) == first
    (tmp_path / "mubot_jax" / "a.py").write_text("x = 2\n")
    assert rc.source_digest(tmp_path) != first
