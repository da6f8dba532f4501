"""Model construction: presets, Eq. 8/12/13 conversions, validation, dtypes."""

from __future__ import annotations

import math
import subprocess
import sys

import jax
import numpy as np
import pytest

import mubot_jax as mj
from mubot_jax.physics.model import ellipse_perimeter, joint_stiffnesses, link_constants


def test_table_one_presets_and_eq13():
    for key, k_hat in (("H", 1.0 / 16), ("M", 0.75 / 16), ("L", 0.5 / 16)):
        m = mj.make_model(4, key, "HM-3")
        # Eq. 13 with AR = 2: K̃b = K̂b·16 N·mm/rad
        assert math.isclose(m.joint_stiffness, k_hat * 16 * 1e-3, rel_tol=1e-12)
        assert math.isclose(m.normalized_stiffness_nmm, k_hat, rel_tol=1e-12)
        # Eq. 12: the fin joint is 5x stiffer, NoA+1 joints
        k = joint_stiffnesses(m)
        assert len(k) == 5 and k[-1] == pytest.approx(5 * k[0]) and len(set(k[:-1])) == 1
    m = mj.make_model(2, 0.05, "HM-2", ar=3.0)
    assert m.aspect_ratio == pytest.approx(3.0)
    assert m.joint_stiffness == pytest.approx(0.05 * 3.0**4 * 1e-3)
    assert (mj.make_model(2, "H", "HM-1").ca, mj.make_model(2, "H", "hm-4").cp) == (0.0, 1.0)
    assert (mj.make_model(2, "H", None, ca=0.3, cp=0.7).ca, mj.make_model(2, "H", "4", cp=0.2).cp) == (0.3, 0.2)


def test_stiffness_scale_readings_of_eq13():
    """The readings of Eq. 13 for Table I's K̂b: K̃b = K̂b·AR⁴ (default), K̂b·AR², K̂b; K̂b is
    recovered by the same reading; the regime parameter k_T·e_max/(R·K̃b) is 0.34 rad at the
    fitted cap for H with AR⁴ (docs/model.md §1.1)."""
    from mubot_jax.study.settings import ModelOptions
    from mubot_jax.study.cases import (DEFAULT_STIFFNESS_SCALE, STIFFNESS_SCALES, k_hat_nmm,
                                          static_joint_amplitude_rad)

    assert DEFAULT_STIFFNESS_SCALE == "ar4" and set(STIFFNESS_SCALES) == {"ar4", "ar2", "literal"}
    for scale, factor in (("ar4", 16.0), ("ar2", 4.0), ("literal", 1.0), ("AR2", 4.0)):
        for key, k_hat in (("H", 1.0 / 16), ("L", 0.5 / 16)):
            m = mj.make_model(2, key, "HM-4", stiffness_scale=scale)
            assert math.isclose(m.joint_stiffness, k_hat * factor * 1e-3, rel_tol=1e-12)
            assert math.isclose(k_hat_nmm(m, ModelOptions(stiffness_scale=scale)), k_hat, rel_tol=1e-12)
    m = mj.make_model(2, 0.05, "HM-2", ar=3.0, stiffness_scale="ar2")
    assert m.joint_stiffness == pytest.approx(0.05 * 3.0**2 * 1e-3)
    assert mj.make_model(2, "H").joint_stiffness == mj.make_model(2, "H", stiffness_scale="ar4").joint_stiffness  # default
    assert static_joint_amplitude_rad(mj.make_model(2, "H"), 2.68) == pytest.approx(0.3377, abs=1e-4)
    assert static_joint_amplitude_rad(mj.make_model(2, "L", stiffness_scale="literal"), 2.68) == pytest.approx(
        0.3377 * 32, rel=1e-4)
    with pytest.raises(ValueError, match="stiffness_scale"):
        mj.make_model(2, "H", stiffness_scale="ar3")


def test_pressure_planes_option():
    """A static Model field with three values; the default is the trailing edge; it sets which
    AMV planes of which links carry the pressure, and models that differ in it do not stack."""
    from mubot_jax.physics.model import DEFAULT_PRESSURE_PLANES, PRESSURE_PLANES

    assert DEFAULT_PRESSURE_PLANES == "trailing_edge" and mj.make_model(3).pressure_planes == DEFAULT_PRESSURE_PLANES
    expected = {  # (anterior, posterior) per link, head … fin (NoA 3: 5 links)
        "every_plane": ((1, 1, 1, 1, 1), (1, 1, 1, 1, 1)),
        "no_nose": ((0, 1, 1, 1, 1), (1, 1, 1, 1, 1)),
        "trailing_edge": ((0, 0, 0, 0, 0), (0, 0, 0, 0, 1)),
    }
    for planes in PRESSURE_PLANES:
        lc = link_constants(mj.make_model(3, "H", "HM-4", pressure_planes=planes))
        assert (lc.pressure_anterior, lc.pressure_posterior) == expected[planes]
    with pytest.raises(ValueError, match="pressure_planes"):
        mj.make_model(2, pressure_planes="nose")
    with pytest.raises(ValueError, match="pressure_planes"):
        mj.stack_models([mj.make_model(2), mj.make_model(2, pressure_planes="every_plane")])
    leaves = jax.tree_util.tree_leaves(mj.make_model(2))
    assert all(not isinstance(x, str) for x in leaves)  # static: not a traced leaf


def test_geometry_and_added_mass():
    m = mj.make_model(6, "H", "HM-4")
    lc = link_constants(m)
    assert len(lc.length) == 8 and m.n_joints == 7
    assert m.segment_length == pytest.approx(27.4e-3)
    assert m.body_length == pytest.approx(7 * 27.4e-3 + 30e-3)
    # Eq. 6: m̄ = Ca π h² ρ / 4; neutrally buoyant segment mass = ρ π h w l / 4
    assert lc.mbar[0] == pytest.approx(math.pi / 4 * 13.7e-3**2 * 1000)
    assert lc.mass[0] == pytest.approx(1000 * math.pi / 4 * 13.7e-3 * 7e-3 * 27.4e-3)
    assert lc.added_mass[-1] > 5 * lc.mass[-1]  # the fin is dominated by added mass
    assert link_constants(mj.make_model(6, "H", "HM-1")).added_mass[0] == 0.0
    # Ramanujan perimeter against a numerical quadrature of the ellipse
    a, b = 13.7e-3 / 2, 7e-3 / 2
    t = np.linspace(0, 2 * np.pi, 200001)
    exact = np.sum(np.hypot(a * np.sin(t), b * np.cos(t))[:-1] * np.diff(t))
    assert float(ellipse_perimeter(a, b)) == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(noa=0), "noa"),
        (dict(noa=2.5), "noa"),
        (dict(noa=2, stiffness="X"), "stiffness"),
        (dict(noa=2, stiffness=-1.0), "stiffness"),
        (dict(noa=2, hm="HM-7"), "hm"),
        (dict(noa=2, resistance=-1.0), "resistance"),
        (dict(noa=2, resistance=0.0), "resistance"),
        (dict(noa=2, fin_length=float("nan")), "fin_length"),
        (dict(noa=2, cd=float("inf")), "cd"),
        (dict(noa=2, ca=-0.1), "ca"),
        (dict(noa=2, ar=0.0), "ar"),
        (dict(noa=2, segment_depth=-1e-3), "segment_depth"),
        (dict(noa=2, bogus=1.0), "bogus"),
    ],
)
def test_invalid_model_raises_naming_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        mj.make_model(**kwargs)


def test_invalid_gait_and_options():
    with pytest.raises(ValueError, match="phase"):
        mj.make_gait([1, 2, 3], [0.1], 2.0)
    with pytest.raises(ValueError, match="frequency"):
        mj.make_gait([1, 2], [0.1], -2.0)
    with pytest.raises(ValueError, match="amplitude"):
        mj.make_gait([1, float("nan")], [0.1], 2.0)
    with pytest.raises(ValueError, match="dt"):
        mj.SimOptions(dt=-1.0)
    with pytest.raises(ValueError, match="whole number"):
        mj.SimOptions(dt=0.0035)
    with pytest.raises(ValueError, match="window"):
        mj.SimOptions(window=7.0)
    with pytest.raises(ValueError, match="integrator"):
        mj.SimOptions(method="leapfrog")
    with pytest.raises(ValueError, match="actuators"):
        mj.reward(mj.make_model(3), mj.make_gait([1, 2], [0.1], 2.0), options=mj.SimOptions(duration=0.2, window=0.1))
    with pytest.raises(ValueError, match="share noa"):
        mj.stack_models([mj.make_model(2), mj.make_model(3)])


def test_gait_vector_roundtrip_eq15():
    g = mj.make_gait([1.0, 2.0, 3.0], [0.2, 0.7], 1.5)
    v = np.asarray(mj.gait_to_vector(g))
    np.testing.assert_allclose(v, [1.0, 0.2, 2.0, 0.7, 3.0, 1.5])  # γ = [e1, Ψ2, e2, Ψ3, e3, f]
    back = mj.vector_to_gait(v)
    np.testing.assert_allclose(back.amplitude, g.amplitude)
    np.testing.assert_allclose(back.phase, g.phase)
    e = np.asarray(mj.voltages(g, np.array([0.1])))
    np.testing.assert_allclose(e[0], [1.0 * np.sin(2 * np.pi * 0.15), 2 * np.sin(2 * np.pi * (0.15 + 0.2)), 3 * np.sin(2 * np.pi * (0.15 + 0.7))])


def test_float32_fast_path_without_x64():
    """Outside the float64 test config the library runs float32 and never flips x64 itself."""
    code = (
        "import jax, mubot_jax as mj\n"
        "m = mj.make_model(1, 'H', 'HM-4')\n"
        "r = mj.reward(m, mj.make_gait([3.0], [0.0], 2.0), options=mj.SimOptions(duration=0.2, window=0.1))\n"
        "assert not jax.config.jax_enable_x64\n"
        "print(r.dtype)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**__import__('os').environ, "JAX_ENABLE_X64": "0"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "float32"


def test_one_name_per_stiffness_quantity():
    """``make_model(stiffness=…)`` takes Table I's normalised stiffness K̂b (a preset or N·mm/rad);
    the model holds the joint stiffness K̃b (N·m/rad) as ``joint_stiffness`` — no field called
    ``stiffness`` means the other one — and its gradient has the same name."""
    import dataclasses

    m = mj.make_model(noa=2, stiffness=0.05)
    names = {f.name for f in dataclasses.fields(mj.Model)}
    assert "stiffness" not in names and "joint_stiffness" in names
    assert float(m.normalized_stiffness_nmm) == pytest.approx(0.05)
    assert float(m.joint_stiffness) == pytest.approx(0.05 * 2.0**4 * 1e-3)  # Eq. 13, AR = 2, N·m/rad
    assert "N·mm/rad" in mj.make_model.__doc__ and "N·m/rad" in mj.Model.__doc__


def test_the_python_floor_agrees_with_jax():
    """pyproject's requires-python is no lower than what the pinned jax itself requires (jax >= 0.7
    needs Python 3.11), and this interpreter meets it."""
    import re
    import sys
    from importlib import metadata
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    ours = tuple(int(x) for x in re.search(r'requires-python\s*=\s*">=(\d+)\.(\d+)"', text).groups())
    jax_floor = tuple(int(x) for x in re.search(r">=\s*(\d+)\.(\d+)", metadata.metadata("jax")["Requires-Python"]).groups())
    assert ours >= jax_floor, (ours, jax_floor)
    assert sys.version_info[:2] >= ours
