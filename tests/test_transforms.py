"""The public functions compose with JAX transforms (jit, grad, value_and_grad, vmap, nested), the
gradient of ``reward`` / ``batch_rewards`` is the adjoint's (``reward_and_grad``'s) and agrees with a
central finite difference, and the API documents its signature, defaults and units.

Tiny swims (NoA 1, 0.2 s, dt 4 ms) in float64 (tests/conftest.py); each gradient program still
takes tens of seconds to compile on a 2-core CPU, so the tests share shapes where they can (every
one-swimmer gradient below reuses one compilation of the batched gradient kernel)."""

from __future__ import annotations

import contextlib
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import monitoring

import mubot_jax as mj
from mubot_jax import xla
from mubot_jax.physics import gradients, rollout
from mubot_jax.physics.gait import make_gait

OPTS = mj.SimOptions(dt=4e-3, duration=0.2, window=0.1)
MODEL = mj.make_model(1, "H", "HM-4")
GAIT = mj.make_gait([2.0], [0.0], 2.0)
GAITS = mj.make_gait([[2.0], [1.5]], [[0.0], [0.0]], [2.0, 1.0])  # B = 2

pytestmark = pytest.mark.skipif(not jax.config.jax_enable_x64, reason="float64 reference (conftest)")


def _reward_of_amplitude(e):
    return mj.reward(MODEL, mj.Gait(e, GAIT.phase, GAIT.frequency), OPTS)


def _close(a, b, rtol=1e-9, atol=1e-15):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


@contextlib.contextmanager
def _package_lowerings():
    """The names of the package's kernels lowered in the block (a compile, or a load from the
    compilation cache, starts with one)."""
    seen = []

    def listener(event, duration, **kw):
        name = kw.get("fun_name") or ""
        if event.endswith("jaxpr_to_mlir_module_duration") and name.endswith("_kernel)"):
            seen.append(name)

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        monitoring.unregister_event_duration_listener(listener)


@pytest.fixture(scope="module")
def reference():
    """reward_and_grad at (MODEL, GAIT): the project's gradient API."""
    return gradients.reward_and_grad(MODEL, GAIT, OPTS)


# ---- reward -----------------------------------------------------------------------------------


def test_jit_of_reward_equals_reward_and_runs_inside_a_users_jit():
    value = mj.reward(MODEL, GAIT, OPTS)
    _close(jax.jit(_reward_of_amplitude)(GAIT.amplitude), value, rtol=1e-12)
    # every argument a constant inside the user's jit: the call is still staged (nested jit)
    _close(jax.jit(lambda: mj.reward(MODEL, GAIT, OPTS))(), value, rtol=1e-12)


def test_grad_of_reward_is_reward_and_grads_for_model_and_gait(reference):
    value, grad_model, grad_gait = reference
    v, (gm, gg) = jax.value_and_grad(lambda m, g: mj.reward(m, g, OPTS), argnums=(0, 1))(MODEL, GAIT)
    _close(v, value, rtol=1e-12)
    for a, b in zip(jax.tree_util.tree_leaves((gm, gg)), jax.tree_util.tree_leaves((grad_model, grad_gait))):
        _close(a, b)
    _close(jax.grad(_reward_of_amplitude)(GAIT.amplitude), grad_gait.amplitude)
    assert gm.noa == MODEL.noa and gm.pressure_planes == MODEL.pressure_planes  # static fields kept


def test_grad_of_reward_matches_a_central_difference(reference):
    _, _, grad_gait = reference
    h = 1e-4  # V; the reward is smooth in the amplitude, float64 rounding ~1e-16 / h
    e = np.asarray(GAIT.amplitude)
    fd = (mj.reward(MODEL, mj.Gait(e + h, GAIT.phase, GAIT.frequency), OPTS)
          - mj.reward(MODEL, mj.Gait(e - h, GAIT.phase, GAIT.frequency), OPTS)) / (2 * h)
    _close(grad_gait.amplitude[0], fd, rtol=1e-5)
    _close(jax.grad(_reward_of_amplitude)(GAIT.amplitude)[0], fd, rtol=1e-5)


def test_grad_of_reward_runs_in_jit_and_grad_inside_jit(reference):
    _, _, grad_gait = reference

    def inside(e):  # grad taken inside the user's jitted function, with more code around it
        v, g = jax.value_and_grad(_reward_of_amplitude)(e)
        return v, 2.0 * g

    # mubot_jax.jit and a user's jax.jit given the package's options are the same program: the
    # second call loads the first one's executable from the test run's compilation cache
    for jitted in (mj.jit(inside), jax.jit(inside, compiler_options=xla.compiler_options())):
        v, g2 = jitted(GAIT.amplitude)
        _close(v, reference[0], rtol=1e-12)
        _close(g2, 2.0 * grad_gait.amplitude)


def test_a_plain_jax_jit_stages_the_packages_compiled_kernel_not_the_rollout(reference):
    """A user's plain ``jax.jit`` (no compiler options) around ``reward`` or its ``value_and_grad``
    holds no rollout loop of its own: the kernels run as the package's executables, compiled with
    its options once per shape (a host callback), so the user's program compiles in moments and
    the first call costs what ``mj.jit``'s would.  Before, XLA's defaults compiled the inlined
    rollout for minutes (NoA 6, 6 s: > 8 min and 7.7 GB) into a program several times slower."""
    import time

    value, _, grad_gait = reference
    for fn in (_reward_of_amplitude, jax.value_and_grad(_reward_of_amplitude)):
        lowered = jax.jit(fn).lower(GAIT.amplitude)
        assert "while" not in lowered.as_text() and "callback" in lowered.as_text()
        t0 = time.perf_counter()
        lowered.compile()
        assert time.perf_counter() - t0 < 5.0, "the user's program compiles the rollout itself"
    # the gradient kernel the top-level call compiled (the fixture) serves the user's jit as it is:
    # not lowered again (a callback's arguments arrive committed to a device, another sharding)
    with _package_lowerings() as lowered_again:
        v, g = jax.jit(jax.value_and_grad(_reward_of_amplitude))(GAIT.amplitude)
    assert lowered_again == [], lowered_again
    _close(v, value, rtol=1e-12)
    _close(g, grad_gait.amplitude)
    # the forward kernel inside the user's jit is the top-level one: no further trace of it
    _close(mj.reward(MODEL, GAIT, OPTS), value, rtol=1e-12)
    before = rollout.reward_kernel.traces
    _close(jax.jit(_reward_of_amplitude)(GAIT.amplitude), value, rtol=1e-12)
    _close(jax.jit(lambda: mj.reward(MODEL, GAIT, OPTS))(), value, rtol=1e-12)
    assert rollout.reward_kernel.traces == before
    # vmapped inside the user's jit: one batched call of the vmapped kernel, the same numbers
    vm = jax.jit(jax.vmap(lambda g: mj.reward(MODEL, g, OPTS)))(GAITS)
    _close(vm, mj.batch_rewards(MODEL, GAITS, OPTS), rtol=1e-12)


def test_vmap_of_reward_and_of_its_grad():
    _close(jax.vmap(lambda g: mj.reward(MODEL, g, OPTS))(GAITS), mj.batch_rewards(MODEL, GAITS, OPTS), rtol=1e-12)
    per_gait = np.stack([jax.grad(lambda e, p=p, f=f: mj.reward(MODEL, mj.Gait(e, p, f), OPTS))(a)
                         for a, p, f in zip(GAITS.amplitude, GAITS.phase, GAITS.frequency)])
    vg = jax.vmap(jax.grad(lambda e, p, f: mj.reward(MODEL, mj.Gait(e, p, f), OPTS)))(
        GAITS.amplitude, GAITS.phase, GAITS.frequency)
    _close(vg, per_gait)


def test_grad_of_reward_wrt_the_initial_state_matches_a_central_difference():
    state = mj.rest_state(MODEL)
    grad_state = jax.grad(lambda s: mj.reward(MODEL, GAIT, OPTS, s))(state)
    assert np.shape(grad_state.q) == np.shape(state.q) == np.shape(grad_state.qd)
    h = 1e-6  # m/s of initial forward velocity
    bump = np.zeros_like(state.qd)
    bump[0] = h
    fd = (mj.reward(MODEL, GAIT, OPTS, mj.State(state.q, state.qd + bump))
          - mj.reward(MODEL, GAIT, OPTS, mj.State(state.q, state.qd - bump))) / (2 * h)
    _close(grad_state.qd[0], fd, rtol=1e-5)


# ---- batch_rewards ----------------------------------------------------------------------------


def test_batch_rewards_under_jit_vmap_grad():
    value = mj.batch_rewards(MODEL, GAITS, OPTS)
    _close(jax.jit(lambda g: mj.batch_rewards(MODEL, g, OPTS))(GAITS), value, rtol=1e-12)
    # vmap over an outer axis of two batches (the same batch twice, reversed)
    outer = jax.tree_util.tree_map(lambda x: np.stack([x, x[::-1]]), GAITS)
    both = jax.vmap(lambda g: mj.batch_rewards(MODEL, g, OPTS))(outer)
    _close(both, np.stack([value, value[::-1]]), rtol=1e-12)

    ref_v, ref_gm, ref_gg = gradients.batch_reward_and_grad(MODEL, GAITS, OPTS)
    weights = jnp.array([1.0, -0.5])
    v, (gm, gg) = jax.value_and_grad(lambda m, g: jnp.dot(weights, mj.batch_rewards(m, g, OPTS)),
                                     argnums=(0, 1))(MODEL, GAITS)
    _close(v, jnp.dot(weights, ref_v), rtol=1e-12)
    _close(gg.amplitude, weights[:, None] * ref_gg.amplitude)
    _close(gg.frequency, weights * ref_gg.frequency)
    # a model leaf shared by the batch gets the weighted sum over the lanes
    _close(gm.ca, jnp.dot(weights, ref_gm.ca))
    _close(gm.joint_stiffness, jnp.dot(weights, ref_gm.joint_stiffness))


# ---- simulate ---------------------------------------------------------------------------------


def test_simulate_under_jit_vmap_grad():
    traj = mj.simulate(MODEL, GAIT, OPTS)
    jitted = jax.jit(mj.simulate, static_argnames="options")(MODEL, GAIT, OPTS)
    for a, b in zip(jax.tree_util.tree_leaves(jitted), jax.tree_util.tree_leaves(traj)):
        _close(a, b, rtol=1e-12)
    com = jax.vmap(lambda g: mj.simulate(MODEL, g, OPTS).com)(GAITS)
    _close(com[0], mj.simulate(MODEL, jax.tree_util.tree_map(lambda x: x[0], GAITS), OPTS).com, rtol=1e-12)

    def final_x(e):  # ordinary autodiff through the time loop
        return mj.simulate(MODEL, mj.Gait(e, GAIT.phase, GAIT.frequency), OPTS).com[-1, 0]

    # inside mj.jit: an eager grad of simulate compiles without the package's XLA options (its
    # docstring), minutes for this tiny swim
    v, g = mj.jit(jax.value_and_grad(final_x))(GAIT.amplitude)
    _close(v, traj.com[-1, 0], rtol=1e-12)
    h = 1e-4
    fd = (final_x(GAIT.amplitude + h) - final_x(GAIT.amplitude - h)) / (2 * h)
    _close(g[0], fd, rtol=1e-5)


# ---- the gradient API under transforms ---------------------------------------------------------


def test_reward_and_grad_under_jit_and_vmap(reference):
    value, grad_model, grad_gait = reference
    v, gm, gg = mj.jit(lambda g: gradients.reward_and_grad(MODEL, g, OPTS))(GAIT)
    _close(v, value, rtol=1e-12)
    _close(gg.amplitude, grad_gait.amplitude)
    _close(gm.ca, grad_model.ca)
    # vmapped over the two gaits of GAITS (GAIT is its first): the program that
    # test_vmap_of_reward_and_of_its_grad's vmap of jax.grad compiles, so it is compiled once
    v, gm, gg = jax.vmap(lambda g: gradients.reward_and_grad(MODEL, g, OPTS))(GAITS)
    _close(v[0], value, rtol=1e-12)
    _close(gg.amplitude[0], grad_gait.amplitude)
    _close(gm.ca[0], grad_model.ca)
    v1, gm1, gg1 = gradients.reward_and_grad(MODEL, jax.tree_util.tree_map(lambda x: x[1], GAITS), OPTS)
    _close(v[1], v1, rtol=1e-12)
    _close(gg.amplitude[1], gg1.amplitude)
    _close(gg.frequency[1], gg1.frequency)


# ---- compilation edge and documentation -------------------------------------------------------


def test_backend_jit_nests_and_counts_traces():
    @xla.jit
    def double(x):
        return 2.0 * x

    assert double(1.0) == 2.0 and double.traces == 1
    assert jax.jit(lambda x: double(x) + 1.0)(1.0) == 3.0  # nested: a plain jit inside the user's
    assert jax.grad(double)(3.0) == 2.0
    assert double.__wrapped__.__name__ == "double"
    assert "HloModule" in double.lower(1.0).compile().as_text() or double.lower(1.0).as_text()
    assert xla.compiler_options() == (dict(xla.CPU_COMPILER_OPTIONS) if jax.default_backend() == "cpu" else {})
    assert mj.jit is xla.jit


@pytest.mark.parametrize("fn", [mj.reward, mj.simulate, mj.batch_rewards,
                                gradients.reward_and_grad, gradients.batch_reward_and_grad])
def test_public_functions_show_their_signature_defaults_and_units(fn):
    params = inspect.signature(fn).parameters
    assert params["options"].default == mj.SimOptions()
    doc = inspect.getdoc(fn)
    for unit in ("V", "cycles", "Hz"):
        assert unit in doc, (fn.__name__, unit)
    assert fn.__name__ in {"simulate"} or "m/s" in doc, fn.__name__
    assert fn.__module__.startswith("mubot_jax.physics")


def test_make_gait_documents_its_batch_axis():
    doc = inspect.getdoc(make_gait)
    for words in ("(B, NoA)", "V", "cycles", "Hz"):
        assert words in doc
    assert "options" in inspect.signature(mj.reward).parameters
    assert isinstance(rollout.reward, type(make_gait))  # a plain function, not a wrapper object
