"""Stiffness–gait co-design (mubot_jax.optimise.codesign): the gradient through the log-sigmoid design
map and EPHE's gait map vs central finite differences (float64, conftest), bounds that hold for any
ξ, a short run that improves, and the CLI's one-line refusals before JAX loads.

Gradient compilations are expensive (about a minute on a 2-core CPU), so every gradient here shares
one compiled kernel: NoA 2, a 0.5 s swim (reward on the last 0.2 s), B = 2 restarts.  The co-design
models always carry all four design leaves batched, so the kernel is the same whichever fields a
test co-designs; the finite differences run the forward kernel once more at the same B = 2.
"""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.cli import main
from mubot_jax.optimise import codesign as cd
from mubot_jax.optimise import ephe
from mubot_jax.physics.gradients import as_float

OPTS = mj.SimOptions(dt=4e-3, duration=0.5, window=0.2)
NOA = 2
ALL = cd.DESIGN_FIELDS
# bounds around the paper's robot, wide enough that the FD points sit well inside
BOUNDS = {"joint_stiffness": (2.5e-4, 4e-3), "fin_stiffness_ratio": (1.0, 10.0), "aspect_ratio": (1.2, 3.5),
          "fin_length": (0.015, 0.05)}


@pytest.fixture(scope="module")
def model():
    return mj.make_model(noa=NOA, stiffness="H", hm="HM-3")


@pytest.fixture(scope="module")
def config():
    return ephe.EPHEConfig(noa=NOA)


def _rewards(model, z, xi, space, config):
    """Forward rewards (B,) of the co-design batch (the kernel of mj.batch_rewards, no gradient)."""
    models, gaits = cd.codesign_inputs(as_float(model), jnp.asarray(z), jnp.asarray(xi),
                                       space, config)
    return np.asarray(mj.batch_rewards(models, gaits, OPTS))


def test_design_map_respects_bounds_for_any_xi():
    space = cd.design_space(ALL, BOUNDS)
    lo, hi = np.array(space.lo), np.array(space.hi)
    extreme = np.array([-np.inf, -1e300, -1e30, -745.0, -60.0, -1e-12, 0.0, 1e-12, 30.0, 60.0, 745.0, 1e30, 1e300,
                        np.inf])
    xi = np.repeat(extreme[:, None], space.dim, axis=1)
    theta = np.asarray(cd.xi_to_design(xi, space))
    assert np.all(theta >= lo) and np.all(theta <= hi), theta
    assert np.all(theta[0] == lo) and np.all(theta[-1] == hi)  # saturates onto the bound, not past it
    # strictly inside where sigmoid(ξ) is representably inside (0, 1)
    assert np.all(theta[5:9] > lo) and np.all(theta[5:9] < hi)
    # monotone in ξ, and the gradient is finite (0 where saturated), never NaN
    assert np.all(np.diff(theta, axis=0) >= 0)
    g = jax.vmap(jax.grad(lambda x: jnp.sum(jnp.log(cd.xi_to_design(x, space)))))(jnp.asarray(xi[1:-1]))
    assert np.all(np.isfinite(np.asarray(g)))
    assert np.all(np.isnan(np.asarray(cd.xi_to_design(np.full(space.dim, np.nan), space))))  # NaN is not hidden
    # design_to_xi inverts it inside the bounds
    rng = np.random.default_rng(0)
    inside = np.exp(rng.uniform(np.log(lo), np.log(hi), (5, space.dim)))
    np.testing.assert_allclose(np.asarray(cd.xi_to_design(cd.design_to_xi(inside, space), space)), inside, rtol=1e-12)
    with pytest.raises(ValueError, match="outside"):
        cd.design_to_xi(hi * 1.01, space)


@pytest.mark.parametrize("names, bounds, match", [
    (("stiffness",), None, "unknown design field"),
    (("joint_stiffness", "joint_stiffness"), None, "twice"),
    ((), None, "at least one"),
    (("joint_stiffness",), {"joint_stiffness": (2e-3, 1e-3)}, "inverted"),
    (("joint_stiffness",), {"joint_stiffness": (1e-3, 1e-3)}, "empty"),
    (("fin_length",), {"fin_length": (0.0, 0.05)}, "> 0"),
    (("fin_length",), {"fin_length": (-1.0, 0.05)}, "> 0"),
    (("fin_length",), {"fin_length": (0.01, np.inf)}, "finite"),
    (("fin_length",), {"joint_stiffness": (1e-4, 1e-3)}, "not co-designed"),
    (("fin_length",), {"fin_length": (0.01,)}, "pair"),
])
def test_design_space_refuses_bad_names_and_bounds(names, bounds, match):
    with pytest.raises(ValueError, match=match):
        cd.design_space(names, bounds)


def test_initial_designs_are_stratified_and_inside():
    space = cd.design_space(ALL, BOUNDS)
    for restarts in (1, 3, 8):
        xi = cd.initial_xi(jax.random.PRNGKey(3), space, restarts)
        frac = 1 / (1 + np.exp(-xi))
        a, b = cd.START_SPAN
        assert xi.shape == (restarts, space.dim) and np.all((frac > a) & (frac < b))
        # one start per stratum of every field (Latin hypercube)
        strata = np.floor((frac - a) / (b - a) * restarts).astype(int)
        for d in range(space.dim):
            assert sorted(strata[:, d]) == list(range(restarts))


def test_codesign_gradient_matches_finite_differences(model, config):
    """∂U/∂ξ (all four design fields, through the log-sigmoid map) and ∂U/∂z (through EPHE's gait
    map) of two restarts with different designs vs central differences of the forward reward."""
    space = cd.design_space(ALL, BOUNDS)
    z = jnp.array([[0.4, 0.7, -0.2, 0.3], [-0.3, 0.25, 0.6, -0.5]], dtype=jnp.float64)  # [z_e1, z_Ψ2, z_e2, z_f]
    xi = jnp.array([[0.5, -0.8, 0.3, -0.4], [-1.0, 0.9, -0.6, 0.7]], dtype=jnp.float64)
    v, gz, gxi = cd.batch_value_and_grad_codesign(model, z, xi, OPTS, config, space)
    v, gz, gxi = np.asarray(v), np.asarray(gz), np.asarray(gxi)
    assert gz.shape == (2, config.dim) and gxi.shape == (2, space.dim)
    np.testing.assert_allclose(_rewards(model, z, xi, space, config), v, rtol=1e-10, atol=1e-14)
    h = 1e-5
    for b in range(2):
        for part, grad in (("xi", gxi), ("z", gz)):
            for j in range(grad.shape[1]):
                zz, xx = np.repeat(np.asarray(z)[b:b + 1], 2, 0), np.repeat(np.asarray(xi)[b:b + 1], 2, 0)
                target = xx if part == "xi" else zz
                target[0, j] += h
                target[1, j] -= h
                up, down = _rewards(model, zz, xx, space, config)
                fd = (up - down) / (2 * h)
                # every design field and gait coordinate matters here: a zero gradient would pass
                # a loose check, so require a gradient well above the FD noise floor first
                assert abs(fd) > 1e-7 * abs(v[b]), (part, b, j, fd)
                assert abs(fd - grad[b, j]) <= 1e-4 * abs(fd) + 1e-9 * abs(v[b]), (part, b, j, fd, grad[b, j])


def test_extreme_design_starts_stay_in_bounds_and_finite(model, config):
    space = cd.design_space(ALL, BOUNDS)
    xi0 = np.array([[1e3, -1e3, 50.0, -50.0], [-1e3, 1e3, -50.0, 50.0]])
    res = cd.optimize_codesign(model, OPTS, design=ALL, bounds=BOUNDS, restarts=2, steps=1, config=config, xi0=xi0,
                               learning_rate=0.5)
    lo, hi = np.array(space.lo), np.array(space.hi)
    assert np.all(res.design_curves >= lo) and np.all(res.design_curves <= hi)
    assert np.all(np.isfinite(res.curves)) and res.n_nan == 0
    for n in ALL:
        assert BOUNDS[n][0] <= res.best_design[n] <= BOUNDS[n][1]


def test_short_codesign_run_improves_and_reports_its_cost(model, config):
    lines = []
    res = cd.optimize_codesign(model, OPTS, jax.random.PRNGKey(1), restarts=2, steps=6, learning_rate=0.2,
                               config=config, callback=lambda s, v, b: lines.append((s, b)))
    assert res.names == cd.DEFAULT_CODESIGN and len(lines) == 7
    assert res.curves.shape == (7, 2) and res.design_curves.shape == (7, 2, 2)
    assert res.best_curve[-1] > res.best_curve[0]
    assert res.curves[-1].mean() > res.curves[0].mean()
    assert np.all(np.diff(res.best_curve) >= 0)
    assert res.n_swims == 2 * 7 and res.forward_equivalent(2.5) == pytest.approx(35.0)
    # the design moved, inside its bounds; the fields not co-designed are held
    assert np.any(np.abs(res.design_curves[-1] - res.design_curves[0]) > 0)
    for i, n in enumerate(res.names):
        lo, hi = res.bounds[n]
        assert np.all((res.design_curves[..., i] >= lo) & (res.design_curves[..., i] <= hi))
        assert res.best_design[n] == pytest.approx(float(res.design_curves[res.best_step, res.best_restart, i]))
    assert res.best_design["aspect_ratio"] == pytest.approx(float(model.aspect_ratio))
    assert res.best_design["fin_length"] == float(model.fin_length)
    # the best design and gait reproduce the best reward (forward kernel, on the returned model)
    space = cd.design_space(res.names, res.bounds)
    theta = np.asarray(cd.xi_to_design(res.best_xi, space))
    assert [res.best_design[n] for n in res.names] == pytest.approx(list(theta), rel=1e-12)
    again = _rewards(model, np.stack([res.best_z] * 2), np.stack([res.best_xi] * 2), space, config)
    np.testing.assert_allclose(again, res.best_reward, rtol=1e-9)
    assert float(res.best_model.joint_stiffness) == res.best_design["joint_stiffness"]


def test_cost_ratio_is_measured_on_the_restart_batch(model, config):
    """measure_cost_ratio times the co-design evaluation against the same batch's forward swims
    (the kernels the tests above compiled: nothing new to compile)."""
    space = cd.design_space(ALL, BOUNDS)
    cost = cd.measure_cost_ratio(model, OPTS, config, space, 2, repeats=1)
    assert set(cost) >= {"ratio", "grad_s", "forward_s", "grad_first_s", "forward_first_s"}
    assert cost["grad_s"] > 0 and cost["forward_s"] > 0
    assert cost["ratio"] == pytest.approx(cost["grad_s"] / cost["forward_s"])


def _run_cli(argv):
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


BAD = [
    ["--codesign", "stiffness"],
    ["--codesign", "joint_stiffness,joint_stiffness"],
    ["--codesign", ","],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=0.002:0.001"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=0.001:0.001"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=0:0.001"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=-1:0.001"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=a:b"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=nan:1"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness"],
    ["--codesign", "joint_stiffness", "--design-bounds", "wings=1:2"],
    ["--codesign", "joint_stiffness", "--design-bounds", "fin_length=0.01:0.02"],
    ["--codesign", "joint_stiffness", "--design-bounds", "joint_stiffness=1e-4:1e-3",
     "--design-bounds", "joint_stiffness=1e-4:2e-3"],
    ["--design-bounds", "fin_length=0.01:0.02"],
    ["--codesign", "fin_length", "--method", "ephe"],
    ["--codesign", "fin_length", "--objective", "power-weighted"],
    ["--codesign", "fin_length", "--design-lr", "-1"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_cli_bad_codesign_arguments_exit_2_with_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run_cli(["optimize", *argv, "--out", "x.json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mubot-jax optimize: error:") and "\n" not in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


def test_cli_codesign_checks_run_before_jax_loads():
    code = (
        "import sys\n"
        "from mubot_jax.cli import main\n"
        "def run(argv):\n"
        "    try:\n"
        "        return main(argv)\n"
        "    except SystemExit as exc:\n"
        "        return exc.code\n"
        f"codes = [run(['optimize', *a]) for a in {BAD[3:5] + BAD[11:12] + BAD[-2:-1]!r}]\n"
        "print(codes, 'jax' in sys.modules, 'jaxlib' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    out = proc.stdout.strip().splitlines()[-1]
    assert out == "[2, 2, 2, 2] False False", (proc.stdout, proc.stderr)
    help_text = subprocess.run([sys.executable, "-m", "mubot_jax.cli", "optimize", "--help"], capture_output=True,
                               text=True, timeout=120).stdout
    for n, (lo, hi) in cd.DEFAULT_DESIGN_BOUNDS.items():
        assert f"{n} {cd.DESIGN_UNITS[n]}, default {lo:g}:{hi:g}" in " ".join(help_text.split())


def test_cli_codesign_writes_json(tmp_path, capsys):
    """A two-step co-design on the command line (the tests' compiled kernel: NoA 2, 0.5 s, B = 2)."""
    out = tmp_path / "codesign.json"
    rc = main(["optimize", "--codesign", "joint_stiffness,fin_stiffness_ratio", "--design-bounds",
               "fin_stiffness_ratio=2:8", "--noa", "2", "--hm", "3", "--duration", "0.5", "--window", "0.2",
               "--steps", "2", "--restarts", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert sum(line.startswith("step ") for line in text.splitlines()) == 3 and "best design: joint_stiffness" in text
    doc = json.loads(out.read_text())
    assert text.startswith("optimize: method codesign") and doc["method"] == "codesign" and doc["codesign"] == ["joint_stiffness", "fin_stiffness_ratio"]
    assert doc["design_bounds"]["fin_stiffness_ratio"] == [2.0, 8.0]
    assert doc["design_bounds"]["joint_stiffness"] == list(cd.DEFAULT_DESIGN_BOUNDS["joint_stiffness"])
    assert 2.0 <= doc["design"]["fin_stiffness_ratio"] <= 8.0
    assert np.asarray(doc["curves_m_s"]).shape == (3, 2) and np.asarray(doc["design_curves"]["joint_stiffness"]).shape == (3, 2)
    assert doc["n_swims"] == 6 and max(doc["best_curve_m_s"]) == pytest.approx(doc["best_reward_m_s"])
    gait = mj.gait_from_dict(doc["gait"])
    assert gait.noa == 2
    assert [p.name for p in tmp_path.iterdir()] == ["codesign.json"]  # atomic write: no temp file left
    # the file is a complete swimmer: `simulate --gait` rebuilds the co-designed robot (its joint and
    # fin stiffness, not the flags' defaults) and swims the recorded speed
    assert doc["model"]["fin_stiffness_ratio"] == pytest.approx(doc["design"]["fin_stiffness_ratio"])
    assert doc["model"]["joint_stiffness"] == pytest.approx(doc["design"]["joint_stiffness"])
    capsys.readouterr()
    assert main(["simulate", "--gait", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the robot, gait and swim of this co-design result" in text
    speed = float([ln for ln in text.splitlines() if ln.startswith("speed:")][0].split()[1])
    assert speed == pytest.approx(100 * doc["best_reward_m_s"], abs=5e-4)  # printed to 1e-3 cm/s
