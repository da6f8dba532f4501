"""Gradients of the paper's reward through the whole swim: w.r.t. every model field and the gait.

Public, jitted at this edge (docs/gradients.md):
  * :func:`batch_reward_and_grad` — rewards and gradients of a batch of gaits (and optionally of
    models), one vmapped call of the one compiled gradient kernel of the package
    (:func:`~mubot_jax.physics.adjoint.batched_gradient_kernel`, which the gradient rule of
    :func:`mubot_jax.physics.rollout.reward` uses too).
  * :func:`reward_and_grad` — the same for one swimmer.
  * :func:`sensitivities`, :func:`batch_sensitivities` — ∂U/∂C_a, ∂U/∂C_p, ∂U/∂K̂_b, ∂U/∂R.
  * :func:`batch_reward_and_gait_grad` — rewards and gait gradients only, by forward mode (one
    tangent per gait coordinate, :data:`GRADIENT_MODES`): the kernel of the gait refinement
    (:mod:`mubot_jax.optimise.refine`), which compiles several times faster than the adjoint.

How reverse mode runs is a small hashable config from :mod:`mubot_jax.physics.adjoint`
(``reverse=BatchedAdjoint()`` by default; ``CheckpointedReverse()``, ``PlainReverse()``).
Compiling a gradient is expensive (tens of seconds on a 2-core CPU): call the same function with
the same static options, reverse mode and batch size to reuse the compilation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# batched_gradient_kernel and as_float are defined with the adjoint (the public reward's gradient
# rule uses the same kernel) and re-exported here, where the gradient API has always named them.
from ..xla import jit
from .adjoint import BatchedAdjoint, PlainReverse, ReverseMode, as_float, batched_gradient_kernel, reward_scan
from .gait import Gait, gait_to_vector, vector_to_gait
from .model import Model
from .rollout import SimOptions, check_batch, check_drive, check_swimmer, split_over_devices
from .swim import batch_axes

#: how :func:`batch_reward_and_gait_grad` differentiates: ``"forward"`` (forward mode, 2·NoA
#: tangents through one scan) or ``"adjoint"`` (:func:`batch_reward_and_grad`'s reverse mode)
GRADIENT_MODES = ("forward", "adjoint")


def batch_reward_and_grad(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *,
                          reverse: ReverseMode = BatchedAdjoint(), shard: bool = True):
    """Rewards (B,) m/s and gradients of a batch of gaits, in one jitted, vmapped call.

    Args:
      model: a :class:`Model` shared by the batch, or with length-B leaves (one model per rollout,
        from :func:`~mubot_jax.physics.model.stack_models`, e.g. a C_a × C_p grid).
      gaits: a :class:`Gait` with leading axis B: amplitude (B, NoA) V, phase (B, NoA) cycles,
        frequency (B,) Hz.
      options: :class:`SimOptions` (static).
      reverse: how reverse mode runs (:mod:`mubot_jax.physics.adjoint`; static).
      shard: split the batch over the local devices when there are several, as
        :func:`~mubot_jax.physics.rollout.batch_rewards` does (the CLI makes one host device per
        core).  On two CPU cores this makes a batch of 8–12 gradients ≈ 1.2–1.4× faster: each
        device runs the sequential stored-states pass of its half on a core of its own
        (docs/gradients.md).  A rollout's numbers can differ in the last float32 bits with the
        number of rollouts per device (XLA vectorises the batch axis), as for ``batch_rewards``.

    Returns:
      ``(rewards, grad_model, grad_gait)``: every leaf of ``grad_model`` (a :class:`Model` of
      ∂U/∂field, e.g. ``.joint_stiffness`` per N·m/rad of K̃_b) and ``grad_gait`` (a :class:`Gait`:
      ``.amplitude`` per V, ``.phase`` per cycle — entry 0 is 0, Ψ_1 is ignored — ``.frequency``
      per Hz) has a leading axis B.  NaN marks a rollout that diverged.
    """
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    batch = check_batch(model, gaits)
    check_drive(gaits, options)
    model, gaits = split_over_devices(as_float(model), as_float(gaits), shard)
    # state passed as the gradient rule of rollout.reward passes it (positionally), so that a
    # user's jax.grad of the reward reuses this compilation (jit keys on how arguments are passed).
    out = batched_gradient_kernel(model, gaits, options, reverse, None)[:3]
    if np.shape(gaits.frequency)[0] == batch:  # not padded: no per-leaf slicing in the optimiser's loop
        return out
    return jax.tree_util.tree_map(lambda x: x[:batch], out)


def reward_and_grad(model: Model, gait: Gait, options: SimOptions = SimOptions(), *,
                    reverse: ReverseMode = BatchedAdjoint()):
    """``(reward, grad_model, grad_gait)`` of one swim: :func:`batch_reward_and_grad` with B = 1.

    ``gait``: amplitude (NoA,) V, phase (NoA,) cycles, frequency () Hz.  Returns the reward (m/s),
    a :class:`Model` of ∂U/∂field and a :class:`Gait` of ∂U/∂e (per V), ∂U/∂Ψ (per cycle), ∂U/∂f
    (per Hz).  The same numbers as ``jax.value_and_grad`` of :func:`mubot_jax.physics.rollout.reward`
    (whose gradient rule runs this kernel), which composes with user code and transforms.
    """
    check_swimmer(model, gait, options)
    gaits = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], gait)
    v, gm, gg = batch_reward_and_grad(model, gaits, options, reverse=reverse)
    first = lambda t: jax.tree_util.tree_map(lambda x: x[0], t)  # noqa: E731
    return v[0], first(gm), first(gg)


def _sensitivity_dict(value, grad_model: Model, aspect_ratio) -> dict:
    dk = np.asarray(grad_model.joint_stiffness, dtype=float)
    return {
        "reward": np.asarray(value, dtype=float),
        "dU_dCa": np.asarray(grad_model.ca, dtype=float),
        "dU_dCp": np.asarray(grad_model.cp, dtype=float),
        # K̃_b = K̂_b·AR⁴/10³ (Eq. 13, K̂_b in N·mm/rad), so ∂U/∂K̂_b = ∂U/∂K̃_b · AR⁴/10³
        "dU_dKb_hat": dk * np.asarray(aspect_ratio, dtype=float) ** 4 / 1e3,
        "dU_djoint_stiffness": dk,
        "dU_dR": np.asarray(grad_model.resistance, dtype=float),
    }


def sensitivities(model: Model, gait: Gait, options: SimOptions = SimOptions(), **kw) -> dict:
    """∂U/∂C_a, ∂U/∂C_p, ∂U/∂K̂_b, ∂U/∂R at (model, gait) (U in m/s), plus the reward (floats).

    ``dU_dKb_hat`` is per N·mm/rad of the *normalised* stiffness K̂_b (Table I) and
    ``dU_djoint_stiffness`` per N·m/rad of K̃_b (``model.joint_stiffness``).  ``kw`` go to
    :func:`reward_and_grad` (``reverse``)."""
    value, gm, _ = reward_and_grad(model, gait, options, **kw)
    return {k: float(v) for k, v in _sensitivity_dict(value, gm, model.aspect_ratio).items()}


def batch_sensitivities(model: Model, gaits: Gait, options: SimOptions = SimOptions(), **kw) -> dict:
    """:func:`sensitivities` for a batch (arguments as :func:`batch_reward_and_grad`), in one call.

    Returns a dict of numpy arrays of shape (B,): ``reward`` (m/s), ``dU_dCa``, ``dU_dCp`` (m/s per
    unit coefficient), ``dU_dKb_hat`` (m/s per N·mm/rad of K̂_b), ``dU_djoint_stiffness`` (m/s per
    N·m/rad of K̃_b), ``dU_dR`` (m/s per Ω).  NaN marks a rollout that diverged."""
    value, gm, _ = batch_reward_and_grad(model, gaits, options, **kw)
    return _sensitivity_dict(value, gm, model.aspect_ratio)


# ---- gait gradients by forward mode --------------------------------------------------------------


def _forward_gait_gradient(model: Model, gait: Gait, options: SimOptions):
    """Reward (m/s) and ∂U/∂γ (2·NoA,) of one swim by forward mode: the 2·NoA unit tangents of
    γ = [e_1, Ψ_2, e_2, …, f] (Eq. 15) pushed through one plain scan, the primal computed once
    (``out_axes=None``: it does not depend on the tangent)."""
    gamma = gait_to_vector(gait)

    def swim(v):
        return reward_scan(model, vector_to_gait(v), options, None, PlainReverse())

    basis = jnp.eye(gamma.shape[-1], dtype=gamma.dtype)
    value, grad = jax.vmap(lambda t: jax.jvp(swim, (gamma,), (t,)), out_axes=(None, 0))(basis)
    return value, grad


@jit(static_argnames=("options",))
def forward_gait_gradient_kernel(model: Model, gaits: Gait, options: SimOptions):
    """Rewards (B,) m/s and ∂U/∂γ (B, 2·NoA) of a batch by forward mode (float leaves expected;
    no checks): the compiled kernel of :func:`batch_reward_and_gait_grad` with ``mode="forward"``."""
    return jax.vmap(lambda m, g: _forward_gait_gradient(m, g, options), in_axes=(batch_axes(model), 0))(model, gaits)


def batch_reward_and_gait_grad(model: Model, gaits: Gait, options: SimOptions = SimOptions(), *,
                               mode: str = "forward", reverse: ReverseMode = BatchedAdjoint(), shard: bool = True):
    """Rewards (B,) m/s and their gradients w.r.t. the gait only, in one jitted, vmapped call.

    ``mode="forward"`` (default) runs forward mode: each swim carries 2·NoA tangents (one per
    coordinate of γ, Eq. 15) through a single scan, the exact derivative of the discrete (RK4)
    map, as the adjoint is.  It needs no stored states and no backward pass, so its program is
    one scan: it compiles several times faster than the adjoint kernel, at a run time per call
    that grows with NoA (2·NoA tangents against the adjoint's fixed few forward passes); the
    trade at the refinement's batch, both kernels in one run: ``python benchmarks/grad_cost.py
    --batch 36 --variants forward,adjoint,gait-forward`` (docs/gradients.md).  ``mode="adjoint"`` runs :func:`batch_reward_and_grad` (``reverse``) and
    drops the model's gradient.  The two agree to rounding (tests/test_gradients.py).

    Args: as :func:`batch_reward_and_grad` (``model`` shared or with length-B leaves; ``gaits`` with
    leading axis B; ``shard`` over the local devices).

    Returns:
      ``(rewards, grad_gait)``: a :class:`Gait` with leading axis B of ∂U/∂e (per V), ∂U/∂Ψ (per
      cycle; entry 0 is 0, Ψ_1 is not a coordinate) and ∂U/∂f (per Hz).  NaN marks a diverged swim.
    """
    if mode not in GRADIENT_MODES:
        raise ValueError(f"mode must be one of {', '.join(GRADIENT_MODES)}, got {mode!r}")
    if mode == "adjoint":
        v, _, gg = batch_reward_and_grad(model, gaits, options, reverse=reverse, shard=shard)
        return v, gg
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    batch = check_batch(model, gaits)
    check_drive(gaits, options)
    model, gaits = split_over_devices(as_float(model), as_float(gaits), shard)
    value, grad = forward_gait_gradient_kernel(model, gaits, options)
    grad_gait = vector_to_gait(grad)
    if np.shape(gaits.frequency)[0] == batch:
        return value, grad_gait
    return jax.tree_util.tree_map(lambda x: x[:batch], (value, grad_gait))
