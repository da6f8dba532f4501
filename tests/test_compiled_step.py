"""The compiled rollout keeps its materialisation points (mubot_jax.xla.materialize).

Not a timing test: it reads the optimised HLO.  Without the barriers XLA:CPU fused the whole RK4
step into every state output's kernel (at NoA 2: 612 cosines in the program where the model
evaluates ~40, and a 5x slower rollout, docs/performance.md).  If a jaxlib upgrade renames the
pass we disable or starts dropping the barriers again, this fails instead of the sweep quietly
getting 5x slower.
"""

import functools

import jax
import jax.numpy as jnp
import pytest

import mubot_jax as mj
from mubot_jax.physics import rollout
from mubot_jax.xla import loop_kernels

pytestmark = pytest.mark.skipif(jax.default_backend() != "cpu", reason="the fusion problem and its fix are XLA:CPU's")


@functools.lru_cache(maxsize=None)
def _reward_hlo(noa: int) -> str:
    """The optimised HLO of the batched reward kernel (batch 4; two time loops of one RK4 step)."""
    batch = 4
    opts = mj.SimOptions(dt=4e-3, duration=0.4, window=0.2)
    model = mj.make_model(noa, "H", "HM-4")
    gaits = mj.Gait(amplitude=jnp.ones((batch, noa)), phase=jnp.zeros((batch, noa)), frequency=jnp.ones(batch))
    return rollout.batched_reward_kernel.lower(model, gaits, opts).compile().as_text()


def test_rollout_hlo_keeps_barriers_and_does_not_duplicate_the_step():
    noa = 2
    hlo = _reward_hlo(noa)
    assert hlo.count("opt-barrier") > 0
    # cosines the model evaluates: per RHS one for the heading, one per joint (NoA+1), one for
    # the drive phase; 4 RHS per RK4 step; the reward runs two time loops.  Each is a kernel of
    # its own since the trig barrier (dynamics.accelerations_with_details): the program holds
    # them plus the few of the centre of mass outside the loops (48 at NoA 2; 118 before the
    # trig barrier, when every velocity kernel re-evaluated them; 612 without any barriers).
    evaluated = 2 * 4 * (1 + (noa + 1) + 1)
    assert hlo.count("cosine(") <= 2 * evaluated, hlo.count("cosine(")


#: kernels per RK4 step allowed in the reward's time loops, a little above the counts measured
#: with jax 0.10.2 (batch 4; the second loop, which also sums the heading, has 2 more):
#:   NoA 2 / 4 / 6: 384 / 606 / 828 before (commit 9603718), 382 / 600 / 818 now (trig barrier,
#:   stage velocities no longer stored: mubot_jax.physics.dynamics and .integrate).
#: At ~1 µs fixed cost per kernel on XLA:CPU the count bounds the step (docs/performance.md):
#: a barrier dropped, or a new value materialised per link, shows up here first.
KERNEL_BOUNDS = {2: 400, 4: 630, 6: 860}


@pytest.mark.parametrize("noa", sorted(KERNEL_BOUNDS))
def test_kernels_per_rk4_step_bounded(noa):
    counts = loop_kernels(_reward_hlo(noa))
    assert len(counts) == 2, counts  # the reward's two time loops (up to and over the window)
    assert max(counts) <= KERNEL_BOUNDS[noa], counts
