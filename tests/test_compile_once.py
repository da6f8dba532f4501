"""The hot jitted functions compile once per shape: new values of the same shapes must not retrace.

Each API-edge function is a :func:`mubot_jax.xla.jit` whose ``traces`` attribute counts its traces
(the counting ``chex.assert_max_traces`` does for functions the caller jits).  A silent retrace
per call would recompile the step every EPHE update (seconds each).

The shapes are those of tests/test_transforms.py (NoA 1, HM-4, a batch of 2, the same swim), so the
first call of each kernel here loads that file's compilation from the test run's cache."""

from __future__ import annotations

import chex
import numpy as np

import mubot_jax as mj
from mubot_jax.optimise import ephe
from mubot_jax.physics import gradients, rollout
from mubot_jax.physics.adjoint import ADJOINT_BLOCK, BatchedAdjoint
from mubot_jax.study.sweep import SweepSettings, run_sweep
from test_transforms import MODEL, OPTS  # its model and swim, so its compilations are reused


def _gaits(rng, b, noa):
    return mj.make_gait(rng.uniform(0.5, 2.5, (b, noa)), rng.uniform(0, 1, (b, noa)), rng.uniform(0.5, 2.5, b))


def test_batch_rewards_traces_once_per_shape():
    rng = np.random.default_rng(0)
    kernel = rollout.batched_reward_kernel
    first = mj.batch_rewards(MODEL, _gaits(rng, 2, 1), OPTS)
    n = kernel.traces
    for _ in range(3):  # new values, same shapes and dtypes
        again = mj.batch_rewards(MODEL, _gaits(rng, 2, 1), OPTS)
    assert kernel.traces == n
    chex.assert_shape([first, again], (2,))
    # a stacked model of the same batch is a new (model-batched) signature: one more trace, then none
    stacked = mj.stack_models([mj.make_model(1, "H", "HM-4", ca=0.5 + 0.1 * i) for i in range(2)])
    mj.batch_rewards(stacked, _gaits(rng, 2, 1), OPTS)
    mj.batch_rewards(stacked, _gaits(rng, 2, 1), OPTS)
    assert kernel.traces == n + 1


def test_gradient_kernel_traces_once_per_shape():
    rng = np.random.default_rng(1)
    kernel = gradients.batched_gradient_kernel
    reverse = BatchedAdjoint()
    gradients.batch_reward_and_grad(MODEL, _gaits(rng, 2, 1), OPTS, reverse=reverse)
    n = kernel.traces
    v, gm, gg = gradients.batch_reward_and_grad(MODEL, _gaits(rng, 2, 1), OPTS, reverse=reverse)
    gradients.batch_reward_and_grad(MODEL, _gaits(rng, 2, 1), OPTS, reverse=BatchedAdjoint(block=ADJOINT_BLOCK))  # equal config
    assert kernel.traces == n
    chex.assert_shape([v, gm.ca, gg.frequency], (2,))
    chex.assert_shape(gg.amplitude, (2, 1))


def test_a_sweep_compiles_each_update_function_once(tmp_path):
    """Three EPHE updates and the final re-evaluation of a sweep trace ask, tell and the reward kernel
    once each (the re-evaluation is padded to the update's batch so it reuses the compilation)."""
    settings = SweepSettings(noa=(1,), stiffness=("H",), hm=("HM-4",), repeats=2, updates=3, rollouts=4, elite=2,
                             duration=0.2, window=0.1, seed=7, refine=False)
    hot = (ephe.batch_ask, ephe.batch_tell, rollout.batched_reward_kernel)
    before = [f.traces for f in hot]
    assert run_sweep(settings, tmp_path / "s", progress=False, log=None)["complete"]
    # at most one trace each (none when an earlier test compiled the same shapes), never one per update
    assert all(f.traces - b <= 1 for f, b in zip(hot, before)), [f.traces - b for f, b in zip(hot, before)]
