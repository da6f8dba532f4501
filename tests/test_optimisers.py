"""The optimiser comparison (benchmarks/optimisers.py) at a tiny size: its swim budgets are the swims
actually simulated (counted here from outside, at the library's batched calls), EPHE's and the
strategy's budgets are equal, EPHE is the study engine's search bit for bit, refinement never lowers
a reward, every learning curve is a best-so-far curve, and the JSON round-trips."""

from __future__ import annotations

import importlib
import importlib.util
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "optimisers.py"
_spec = importlib.util.spec_from_file_location("optimisers_benchmark", _PATH)
ob = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ob)

HAS_EVOSAX = importlib.util.find_spec("evosax") is not None
#: two NoA-1 cases (one group, one batched call per update for both), 2 repeats, 0.2 s swims
CASES = "1/HM-3/H,1/HM-4/L"
R, U, M = 2, 2, 4
ARGS = ["--cases", CASES, "--repeats", str(R), "--updates", str(U), "--rollouts", str(M), "--duration", "0.2",
        "--window", "0.1", "--grad-steps", "2", "--refine-steps", "2", "--ratio-repeats", "1",
        "--methods", "ephe,refine,gradient" + (",cmaes" if HAS_EVOSAX else "")]


def _counting(counts, key, fn, lanes):
    def wrapped(*a, **k):
        out = fn(*a, **k)
        counts[key] += lanes(out)
        return out
    return wrapped


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """main() at the tiny size, with every batched forward and gradient call counted from outside."""
    ps = importlib.import_module("mubot_jax.optimise.policy_search")
    rollout = importlib.import_module("mubot_jax.physics.rollout")
    refine = importlib.import_module("mubot_jax.optimise.refine")
    ga = importlib.import_module("mubot_jax.optimise.gradient_ascent")
    counts = Counter()
    out = tmp_path_factory.mktemp("optimisers")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ps, "batch_rewards", _counting(counts, "ephe", ps.batch_rewards, lambda r: int(np.size(r))))
        mp.setattr(rollout, "batch_rewards", _counting(counts, "forward", rollout.batch_rewards,
                                                       lambda r: int(np.size(r))))
        grad_lanes = lambda o: int(np.size(o[0]))  # noqa: E731
        # the refinement's batched gait gradient, and gradient ascent's
        mp.setattr(refine, "batch_reward_and_gait_grad",
                   _counting(counts, "refine", refine.batch_reward_and_gait_grad, grad_lanes))
        mp.setattr(ga, "batch_reward_and_grad", _counting(counts, "gradient", ga.batch_reward_and_grad, grad_lanes))
        results = ob.main(ARGS + ["--out", str(out)])
    return results, counts, out


def _searches(results):
    return sum(len(c["ephe"]["repeats"]) for c in results["cases"].values())


def test_swims_reported_are_the_swims_simulated(run):
    results, counts, _ = run
    led = results["ledger"]
    s_total = _searches(results)
    assert s_total == 2 * R
    # EPHE: every rollout goes through ephe_update's batch_rewards, U·M per search
    assert counts["ephe"] == led["forward"]["ephe_search"] == s_total * U * M
    for case in results["cases"].values():
        assert case["ephe"]["search_swims_per_repeat"] == U * M
        assert all(r["swims"] == U * M + 1 for r in case["ephe"]["repeats"])  # + the final mean's reward
    # every other forward lane the script ran is in its ledger, and vice versa
    assert counts["forward"] == sum(v for k, v in led["forward"].items() if k != "ephe_search")
    # the gradient lanes of refinement and gradient ascent
    assert counts["refine"] == led["gradient"]["refine"] == sum(
        c["refine"]["swims_total_group"] for c in results["cases"].values()) // 2  # two cases share one group
    assert counts["gradient"] == led["gradient"]["gradient"] + led["gradient"]["gradient_warm-up"]
    grad_evals = sum(r["gradient_evaluations"] for c in results["cases"].values() for r in c["gradient"]["repeats"])
    assert grad_evals == led["gradient"]["gradient"]


def test_gradient_budget_is_the_smaller_of_default_steps_and_ephes(run):
    results, _, _ = run
    ratio = results["groups"]["1"]["ratio"]  # the adjoint's, gradient ascent's kernel
    for case in results["cases"].values():
        g = case["gradient"]
        assert g["default_steps"] == 2
        assert g["steps"] == min(g["default_steps"], g["budget_steps"])
        assert g["bound"] == ("EPHE's budget" if g["budget_steps"] < g["default_steps"] else "default steps")
        for r in g["repeats"]:
            assert r["gradient_evaluations"] == g["steps"] + 1
            assert r["forward_equivalent"] == pytest.approx(r["gradient_evaluations"] * ratio)
        if g["budget_steps"] > 0:  # the most steps whose evaluations fit EPHE's U·M swims
            assert (g["budget_steps"] + 1) * ratio <= U * M < (g["budget_steps"] + 2) * ratio


@pytest.mark.skipif(not HAS_EVOSAX, reason="evosax not installed (the optional extra mubot-jax[evosax])")
def test_strategy_budget_equals_ephes_and_is_simulated(run):
    pytest.importorskip("evosax")
    results, _, _ = run
    led = results["ledger"]["forward"]
    assert led["strategy_search"] == led["ephe_search"]  # one population of M per update's M rollouts
    for case in results["cases"].values():
        cm, ep = case["cmaes"], case["ephe"]
        assert cm["strategy"] == "CMA_ES" and cm["distribution_based"]
        assert cm["population"] * cm["generations"] == U * M
        assert [r["swims"] for r in cm["repeats"]] == [r["swims"] for r in ep["repeats"]]
        for r in cm["repeats"]:
            assert len(r["curve"]["swims"]) == len(r["curve"]["best_m_s"]) == U + 1


def test_ephe_is_the_engines_search_bit_for_bit(run, tmp_path):
    """The same cases run by the study engine's own run_group give the same final EPHE means."""
    import jax.numpy as jnp

    from mubot_jax.optimise import ephe
    from mubot_jax.study import engine, sweep
    from mubot_jax.study.settings import SearchProtocol

    results, _, _ = run
    protocol = SearchProtocol.from_fields(repeats=R, updates=U, rollouts=M, duration=0.2, window=0.1)
    points = [sweep.case_points(sweep.SweepSettings(noa=1, stiffness=st, hm=hm, protocol=protocol), 1)[0]
              for hm, st in (("HM-3", "H"), ("HM-4", "L"))]
    engine.run_group(protocol, tmp_path, 1, points)
    states, curves, done, _ = engine.load_checkpoint(engine.checkpoint_path(tmp_path, 1), protocol, 1, len(points))
    assert done == U
    gamma = np.asarray(ephe.to_gait_vector(jnp.asarray(states.mean), protocol.ephe_config(1)))
    ours = np.array([r["final_mean_gamma"] for c in results["cases"].values() for r in c["ephe"]["repeats"]])
    np.testing.assert_array_equal(ours, gamma)
    theirs_max = curves["max_reward"].T  # (S, U)
    ours_max = np.array([r["max_reward_per_update"] for c in results["cases"].values() for r in c["ephe"]["repeats"]])
    np.testing.assert_array_equal(ours_max, theirs_max)


def test_refinement_never_lowers_the_reward_and_curves_are_best_so_far(run):
    results, _, _ = run
    for case in results["cases"].values():
        for r in case["refine"]["repeats"]:
            assert r["refined_m_s"] >= r["start_m_s"]  # refine_gaits' monotone line search
            assert r["refine_swims"] == 1 + r["refine_steps"] + r["refine_rejected"]
            assert r["swims"] == U * M + 1 + r["refine_swims"]
            assert r["best_m_s"] >= r["refined_m_s"]
        for r in case["gradient"]["repeats"]:
            assert r["best_m_s"] >= r["start_m_s"]  # the start is an evaluation of the curve
        for method, m in case.items():
            for r in m["repeats"]:
                x, y = np.asarray(r["curve"]["swims"], float), np.asarray(r["curve"]["best_m_s"], float)
                assert len(x) == len(y) and np.all(np.diff(x) > 0), method
                assert np.all(np.diff(y) >= 0), method  # best so far never falls
                assert y[-1] == r["best_m_s"], method
                assert x[-1] == pytest.approx(r["forward_equivalent"]), method
            s = m["summary"]
            best = [r["best_m_s"] * 100 for r in m["repeats"]]
            assert s["best_cm_s"] == pytest.approx(max(best))
            assert s["mean_cm_s"] == pytest.approx(np.mean(best))


def test_json_round_trips_and_holds_the_table(run):
    results, _, out = run
    on_disk = json.loads((out / "optimisers.json").read_text())
    assert on_disk == results
    assert json.loads(json.dumps(on_disk)) == on_disk
    assert (out / "learning_curves.png").stat().st_size > 10_000
    # --report-only redraws the same table from the JSON, simulating nothing
    table = (out / "table.md").read_text()
    redrawn = ob.main(["--out", str(out), "--report-only", "--no-plot"])
    assert redrawn == results and (out / "table.md").read_text() == table
    for name in ("1/HM-3/H", "1/HM-4/L"):
        assert f"### {name}" in table
        assert f"{results['cases'][name]['ephe']['summary']['best_cm_s']:.2f}" in table


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        ob.parse_args(["--methods", "refine"])  # refinement needs EPHE's means
    with pytest.raises(SystemExit):
        ob.parse_args(["--methods", "ephe,annealing"])
    with pytest.raises(SystemExit):
        ob.parse_case("6/HM-4")
