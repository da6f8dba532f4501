"""The compiled rollout keeps its materialisation points (mubot_jax.xla.materialize).

Not a timing test: it reads the optimised HLO.  Without the barriers XLA:CPU fused the whole RK4
step into every state output's kernel (at NoA 2: 612 cosines in the program where the model
evaluates ~40, and a 5x slower rollout, docs/performance.md).  If a jaxlib upgrade renames the
pass we disable or starts dropping the barriers again, this fails instead of the sweep quietly
getting 5x slower.
"""

import jax
import jax.numpy as jnp
import pytest

import mubot_jax as mj
from mubot_jax.physics import rollout


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the fusion problem and its fix are XLA:CPU's")
def test_rollout_hlo_keeps_barriers_and_does_not_duplicate_the_step():
    noa, batch = 2, 4
    opts = mj.SimOptions(dt=4e-3, duration=0.4, window=0.2)
    model = mj.make_model(noa, "H", "HM-4")
    gaits = mj.Gait(amplitude=jnp.ones((batch, noa)), phase=jnp.zeros((batch, noa)), frequency=jnp.ones(batch))
    hlo = rollout.batched_reward_kernel.lower(model, gaits, opts).compile().as_text()
    assert hlo.count("opt-barrier") > 0
    # cosines the model evaluates: per RHS one for the heading, one per joint (NoA+1), one for
    # the drive phase; 4 RHS per RK4 step; the reward runs two time loops.
    evaluated = 2 * 4 * (1 + (noa + 1) + 1)
    assert hlo.count("cosine(") <= 4 * evaluated, hlo.count("cosine(")
