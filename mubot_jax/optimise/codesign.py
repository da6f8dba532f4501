"""Stiffness–gait co-design: gradient ascent on the gait *and* on design fields of the robot, from
several restarts vmapped in one call per step (docs/codesign.md).

Parameters are unbounded, as in :mod:`.gradient_ascent`:

* the gait lives in EPHE's space z (B, 2·NoA) (:mod:`.gait_space`: amplitude e_max·sigmoid, phase
  z mod 1, frequency f_min + Δ·sigmoid);
* the design lives in ξ (B, D), one coordinate per co-designed field θ ∈ :data:`DESIGN_FIELDS`
  (K̃b ``joint_stiffness``, Γ ``fin_stiffness_ratio``, AR ``aspect_ratio``, ``fin_length``), mapped
  into the user's bounds [lo, hi] by the log-sigmoid map :func:`xi_to_design`::

      θ = lo · (hi/lo)^sigmoid(ξ)      i.e.  log θ = log lo + sigmoid(ξ) · log(hi/lo)

Why this map: every design field here is a positive *scale* (a stiffness, a stiffness ratio, a
length ratio, a length) whose plausible range spans a factor of 4–16, and what matters physically
is relative change (the regime parameter of the stiffness study, k_T·e_max/(R·K̃b), is a ratio).
Uniform in log θ, one optimiser step in ξ is a *relative* step in θ of about the same size anywhere
in the range, so Adam's per-coordinate step (≈ learning rate in ξ) means the same for K̃b ≈ 1e-3
N·m/rad as for Γ ≈ 5 without rescaling.  The sigmoid keeps θ strictly inside (lo, hi) for every
finite ξ, is smooth (the gradient flows through it) and saturates to the bound itself for extreme ξ;
a final clip only removes the last-ulp rounding of exp/log, so bounds hold exactly, always.  The
price: dθ/dξ → 0 at the bounds, so a design pushed hard against a bound stops moving there, which is
what a bounded optimum should do (docs/codesign.md).

Aspect ratio: AR moves ``segment_length`` = AR·h at the model's fixed depth h.  The joint stiffness
co-designed is K̃b itself (``Model.joint_stiffness``, N·m/rad), **held** when AR changes: the design
variable is the spring that is built, not Table I's normalisation K̂b = K̃b/AR⁴ (Eq. 13), which at
fixed K̂b would stiffen the spring 16-fold when AR doubles and couple the two fields.  Read K̂b of a
result from ``best_model.normalized_stiffness_nmm``.

Cost (what :attr:`CodesignResult.n_swims` counts): each step evaluates the reward and its gradient
of every restart, i.e. one swim simulated forward and then run backwards (the batched adjoint,
:mod:`mubot_jax.physics.adjoint`) per restart.  A gradient evaluation costs ``ratio`` forward swims
of wall time (measured by :func:`measure_cost_ratio`; 2–3 at NoA 4 on the 2-core CPU,
docs/gradients.md), so the forward-equivalent count is :meth:`CodesignResult.forward_equivalent`.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..defaults import (DEFAULT_CODESIGN, DEFAULT_DESIGN_BOUNDS, DEFAULT_LEARNING_RATE, DEFAULT_STEPS,
                        DESIGN_FIELDS, DESIGN_UNITS, GRAD_RESTARTS, check_design_interval, check_design_names)
from ..physics.adjoint import BatchedAdjoint, ReverseMode
from ..physics.gait import Gait
from ..physics.gradients import as_float, batch_reward_and_grad
from ..physics.model import Model, validate
from ..physics.rollout import SimOptions, batch_rewards
from ..xla import jit
from . import ephe
from .gait_space import check_search, initial_z, numpy_gait, z_gaits, z_to_gait
from .gradient_ascent import make_optimizer

DEFAULT_RESTARTS = GRAD_RESTARTS  #: restarts (vmapped together) of :func:`optimize_codesign`
#: ξ of the restarts' starting designs is spread over this central part of each interval (in
#: sigmoid(ξ) units): starting at a bound would start where dθ/dξ ≈ 0
START_SPAN = (0.05, 0.95)


@dataclasses.dataclass(frozen=True)
class DesignSpace:
    """The co-designed fields and their bounds (hashable: a static argument of the jitted maps).

    names: field names, a subset of :data:`DESIGN_FIELDS` in the caller's order (the order of ξ's
      last axis).  lo, hi: bounds, same order, 0 < lo < hi, in the units of :data:`DESIGN_UNITS`.
    """

    names: tuple
    lo: tuple
    hi: tuple

    @property
    def dim(self) -> int:
        return len(self.names)

    def bounds(self) -> dict:
        """``{name: (lo, hi)}``."""
        return {n: (lo, hi) for n, lo, hi in zip(self.names, self.lo, self.hi)}


def design_space(names=DEFAULT_CODESIGN, bounds: dict | None = None) -> DesignSpace:
    """A checked :class:`DesignSpace`: ``names`` ⊂ :data:`DESIGN_FIELDS` (no repeats), ``bounds``
    ``{name: (lo, hi)}`` overriding :data:`DEFAULT_DESIGN_BOUNDS` for co-designed names only.

    Raises ``ValueError`` (one line) for an unknown or repeated name, bounds for a field that is not
    co-designed, or an interval that is not 0 < lo < hi finite."""
    if isinstance(names, str):
        names = tuple(n for n in names.split(",") if n.strip())
    names = check_design_names(names)
    bounds = dict(bounds or {})
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise ValueError(f"bounds given for {', '.join(extra)}, which is not co-designed "
                         f"(co-designed: {', '.join(names)})")
    lo, hi = [], []
    for n in names:
        pair = bounds.get(n, DEFAULT_DESIGN_BOUNDS[n])
        try:
            a, b = pair
        except (TypeError, ValueError):
            raise ValueError(f"{n}: bounds must be a pair (lo, hi), got {pair!r}") from None
        a, b = check_design_interval(n, a, b)
        lo.append(a)
        hi.append(b)
    return DesignSpace(names=names, lo=tuple(lo), hi=tuple(hi))


def xi_to_design(xi, space: DesignSpace):
    """Unbounded ξ (…, D) → design values θ (…, D) in [lo, hi] (log-sigmoid map, module docstring).

    Traceable and differentiable; NaN in ξ gives NaN (not a silent bound)."""
    xi = jnp.asarray(xi, dtype=jnp.result_type(float))
    lo = jnp.asarray(space.lo, dtype=xi.dtype)
    hi = jnp.asarray(space.hi, dtype=xi.dtype)
    theta = jnp.exp(jnp.log(lo) + jax.nn.sigmoid(xi) * (jnp.log(hi) - jnp.log(lo)))
    # exp(log hi) may round one ulp past hi: the clip keeps the bound exact (gradient 1 inside)
    return jnp.clip(theta, lo, hi)


def design_to_xi(theta, space: DesignSpace, *, margin: float = 1e-6):
    """Inverse of :func:`xi_to_design` for θ (…, D) inside the bounds (θ at a bound maps to ±logit
    of ``margin``: finite, so it can start a search).  ``ValueError`` for θ outside [lo, hi]."""
    theta = np.asarray(theta, dtype=float)
    lo, hi = np.asarray(space.lo), np.asarray(space.hi)
    if np.any(~np.isfinite(theta)) or np.any(theta < lo) or np.any(theta > hi):
        raise ValueError(f"design values {theta.tolist()} are outside the bounds {space.bounds()}")
    u = np.clip((np.log(theta) - np.log(lo)) / (np.log(hi) - np.log(lo)), margin, 1.0 - margin)
    return np.log(u) - np.log1p(-u)


def apply_design(model: Model, values: dict) -> Model:
    """``model`` with design fields replaced (traceable: leaves may be arrays of shape (B,)).

    ``values`` maps names of :data:`DESIGN_FIELDS` to values: ``aspect_ratio`` sets
    ``segment_length = AR · segment_depth``; the others set the field of that name.  K̃b is held
    when AR changes (module docstring)."""
    fields = {}
    for name, value in values.items():
        if name == "aspect_ratio":
            fields["segment_length"] = value * model.segment_depth
        elif name in DESIGN_FIELDS:
            fields[name] = value
        else:
            raise ValueError(f"unknown design field {name!r}; choose from {', '.join(DESIGN_FIELDS)}")
    return dataclasses.replace(model, **fields)


def design_of(model: Model) -> dict:
    """The value of every field of :data:`DESIGN_FIELDS` on ``model`` (floats, :data:`DESIGN_UNITS`)."""
    return {"joint_stiffness": float(model.joint_stiffness), "fin_stiffness_ratio": float(model.fin_stiffness_ratio),
            "aspect_ratio": float(model.aspect_ratio), "fin_length": float(model.fin_length)}


#: the Model fields the co-design models carry one value per restart (always all of them, whatever
#: is co-designed, so one compiled gradient kernel serves every choice of fields for a batch size)
_BATCHED_FIELDS = ("segment_length", "fin_length", "joint_stiffness", "fin_stiffness_ratio")


def _batched_leaves(base: Model, z, xi, space: DesignSpace, config: ephe.EPHEConfig):
    """(z (B, 2·NoA), ξ (B, D)) → ({field of :data:`_BATCHED_FIELDS`: (B,)}, gaits (B, …)): the
    only model leaves that depend on the parameters, and the gaits.  Traceable."""
    theta = xi_to_design(xi, space)
    batch = z.shape[0]
    held = {f: jnp.broadcast_to(jnp.asarray(getattr(base, f), dtype=z.dtype), (batch,)) for f in _BATCHED_FIELDS}
    models = apply_design(dataclasses.replace(base, **held), {n: theta[:, i] for i, n in enumerate(space.names)})
    return {f: getattr(models, f) for f in _BATCHED_FIELDS}, z_to_gait(z, config)


@jit(static_argnames=("space", "config"))
def codesign_inputs(base: Model, z, xi, space: DesignSpace, config: ephe.EPHEConfig):
    """The batch the kernel evaluates: (models with length-B design leaves, gaits (B, …))."""
    leaves, gaits = _batched_leaves(base, z, xi, space, config)
    return dataclasses.replace(base, **leaves), gaits


@jit(static_argnames=("space", "config"))
def codesign_pullback(base: Model, z, xi, grad_model: Model, grad_gait: Gait, space: DesignSpace,
                      config: ephe.EPHEConfig):
    """(∂U/∂z (B, 2·NoA), ∂U/∂ξ (B, D)) from the kernel's ∂U/∂model and ∂U/∂gait: the vjp of the
    parameters → (design leaves, gaits) map (chain rule through EPHE's gait map and the log-sigmoid
    design map; the model's other leaves do not depend on the parameters)."""
    _, vjp = jax.vjp(lambda zz, xx: _batched_leaves(base, zz, xx, space, config), z, xi)
    return vjp(({f: getattr(grad_model, f) for f in _BATCHED_FIELDS}, grad_gait))


def batch_value_and_grad_codesign(model: Model, z, xi, options: SimOptions, config: ephe.EPHEConfig,
                                  space: DesignSpace, *, reverse: ReverseMode = BatchedAdjoint()):
    """Rewards (B,) m/s, ∂U/∂z (B, 2·NoA) and ∂U/∂ξ (B, D) for B restarts, each its own design.

    One call of the package's compiled gradient kernel
    (:func:`~mubot_jax.physics.gradients.batch_reward_and_grad`, one model per restart) between
    two small jitted maps.  ``model``: the base design (fields not co-designed stay at its values).
    """
    z = jnp.asarray(z, dtype=jnp.result_type(float))
    xi = jnp.asarray(xi, dtype=z.dtype)
    base = as_float(model)
    models, gaits = codesign_inputs(base, z, xi, space, config)
    value, grad_model, grad_gait = batch_reward_and_grad(models, gaits, options, reverse=reverse)
    gz, gxi = codesign_pullback(base, z, xi, grad_model, grad_gait, space, config)
    return value, gz, gxi


def initial_xi(key, space: DesignSpace, restarts: int):
    """Starting ξ (restarts, D): stratified in log θ over :data:`START_SPAN` of each interval.

    Each field's span is cut into ``restarts`` equal strata, one start drawn in each, and the strata
    shuffled independently per field (a Latin hypercube): the restarts cover the design box instead
    of clumping, which independent uniform draws do at 4–8 restarts."""
    k_perm, k_u = jax.random.split(key)
    u = np.asarray(jax.random.uniform(k_u, (restarts, space.dim)), dtype=float)
    perm_keys = jax.random.split(k_perm, space.dim)
    strata = np.stack([np.asarray(jax.random.permutation(k, restarts)) for k in perm_keys], axis=-1)
    frac = (strata + u) / restarts
    a, b = START_SPAN
    frac = a + (b - a) * frac
    return np.log(frac) - np.log1p(-frac)


@functools.lru_cache(maxsize=32)
def make_codesign_optimizer(name: str = "adam", learning_rate: float = DEFAULT_LEARNING_RATE,
                            design_learning_rate: float | None = None, clip: float | None = None):
    """One optax transformation over ``{"z": …, "xi": …}``: :func:`~.gradient_ascent.make_optimizer`
    on each part, the design with its own learning rate (default: the gait's).  Cached, so the
    jitted update compiles once for equal arguments."""
    design_learning_rate = learning_rate if design_learning_rate is None else design_learning_rate
    return optax.multi_transform({"z": make_optimizer(name, learning_rate, clip),
                                  "xi": make_optimizer(name, design_learning_rate, clip)},
                                 {"z": "z", "xi": "xi"})


@jit(static_argnames=("tx",))
def _ascent_step(params, grads, opt_state, tx):
    upd, opt_state = tx.update(jax.tree_util.tree_map(jnp.negative, grads), opt_state, params)
    return optax.apply_updates(params, upd), opt_state


@dataclasses.dataclass
class CodesignResult:
    """Result of :func:`optimize_codesign` (R restarts, S steps, D co-designed fields).

    names: the co-designed fields (D,), ξ's order.  bounds: ``{name: (lo, hi)}``.
    curves: rewards (S+1, R), m/s — row s is the reward at the parameters *before* update s (row 0
      the starts, row S the final parameters).
    design_curves: (S+1, R, D) design values at the same evaluations (units: :data:`DESIGN_UNITS`).
    best_curve: (S+1,) best reward seen so far over all restarts, m/s.
    best_reward: m/s.  best_design: ``{name: value}`` of every :data:`DESIGN_FIELDS` entry of
      ``best_model`` (co-designed or held).  best_model: :class:`Model` (floats).
    best_gait: :class:`Gait` (numpy).  best_z (2·NoA,), best_xi (D,), best_restart, best_step.
    z_final (R, 2·NoA), xi_final (R, D).  n_nan: non-finite gradients met (zeroed; that restart
      kept its parameters that step).
    n_swims: swims simulated = R·(S+1); each is one forward swim and its reverse (adjoint) pass.
    wall: (S+1,) seconds since the start at each evaluation (row 0 includes the compile).
    """

    names: tuple
    bounds: dict
    curves: np.ndarray
    design_curves: np.ndarray
    best_curve: np.ndarray
    best_reward: float
    best_design: dict
    best_model: Model
    best_gait: Gait
    best_z: np.ndarray
    best_xi: np.ndarray
    best_restart: int
    best_step: int
    z_final: np.ndarray
    xi_final: np.ndarray
    n_nan: int
    n_swims: int
    wall: np.ndarray

    def forward_equivalent(self, ratio: float) -> float:
        """Cost in forward swims when one gradient evaluation costs ``ratio`` forward swims
        (:func:`measure_cost_ratio`): ``ratio · n_swims``."""
        return float(ratio) * self.n_swims


def optimize_codesign(model: Model, options: SimOptions = SimOptions(), key=None, *,
                      design=DEFAULT_CODESIGN, bounds: dict | None = None, restarts: int = DEFAULT_RESTARTS,
                      steps: int = DEFAULT_STEPS, optimizer: str = "adam", learning_rate: float = DEFAULT_LEARNING_RATE,
                      design_learning_rate: float | None = None, clip: float | None = None,
                      config: ephe.EPHEConfig | None = None, z0=None, xi0=None,
                      reverse: ReverseMode = BatchedAdjoint(),
                      callback: Callable[[int, np.ndarray, float], Any] | None = None) -> CodesignResult:
    """Joint gradient ascent on gait and design from ``restarts`` starts, vmapped in one call per step.

    Args:
      model: the base robot; its fields not in ``design`` are held (K̃b is held when AR moves).
      options: the swim (:class:`SimOptions`; static).  key: PRNG key (default ``PRNGKey(0)``),
        split into the gait starts (EPHE's initial means, as :func:`~.gradient_ascent.optimize_gait`)
        and the design starts (:func:`initial_xi`).
      design: co-designed fields, a subset of :data:`DESIGN_FIELDS` (or a comma string).
      bounds: ``{name: (lo, hi)}`` in :data:`DESIGN_UNITS` (defaults :data:`DEFAULT_DESIGN_BOUNDS`).
      restarts, steps: R ≥ 1 restarts, S ≥ 0 updates (S+1 evaluations).
      optimizer, learning_rate, clip: as :func:`~.gradient_ascent.make_optimizer` (learning rate in
        the unbounded spaces); design_learning_rate: ξ's (default ``learning_rate``).
      config: EPHE's gait bounds (:class:`~.ephe.EPHEConfig`).  z0 (R, 2·NoA), xi0 (R, D): starts.
      reverse: how reverse mode runs.  callback(step, rewards (R,), best_so_far): after each evaluation.

    Returns a :class:`CodesignResult`.  Raises ``ValueError`` for bad names, bounds or counts.
    """
    config = check_search(model.noa, config, restarts, steps=(steps, 0))
    space = design_space(design, bounds)
    tx = make_codesign_optimizer(optimizer, learning_rate, design_learning_rate, clip)
    key = jax.random.PRNGKey(0) if key is None else key
    k_gait, k_design = jax.random.split(key)
    dtype = jnp.result_type(float)
    z = initial_z(k_gait, config, restarts) if z0 is None else jnp.asarray(z0, dtype=dtype)
    if z.shape != (restarts, config.dim):
        raise ValueError(f"z0 must have shape ({restarts}, {config.dim}), got {z.shape}")
    xi = jnp.asarray(initial_xi(k_design, space, restarts) if xi0 is None else xi0, dtype=dtype)
    if xi.shape != (restarts, space.dim):
        raise ValueError(f"xi0 must have shape ({restarts}, {space.dim}), got {xi.shape}")
    base = as_float(model)
    params = {"z": z, "xi": xi}
    opt_state = tx.init(params)
    curves, designs, best_curve, wall = [], [], [], []
    best, best_at, n_nan = -np.inf, (0, 0, np.asarray(z[0]), np.asarray(xi[0])), 0
    t0 = time.perf_counter()
    for s in range(steps + 1):
        v, gz, gxi = batch_value_and_grad_codesign(base, params["z"], params["xi"], options, config, space,
                                                   reverse=reverse)
        v_np = np.asarray(v)
        wall.append(time.perf_counter() - t0)
        finite = np.all(np.isfinite(np.asarray(gz)), axis=-1) & np.all(np.isfinite(np.asarray(gxi)), axis=-1)
        n_nan += int(np.sum(~finite))
        ranked = np.where(np.isfinite(v_np), v_np, -np.inf)
        i = int(np.argmax(ranked))
        if ranked[i] > best:
            best, best_at = float(ranked[i]), (i, s, np.asarray(params["z"][i]), np.asarray(params["xi"][i]))
        curves.append(v_np)
        designs.append(np.asarray(xi_to_design(params["xi"], space)))
        best_curve.append(best)
        if callback is not None:
            callback(s, v_np, best)
        if s < steps:
            params, opt_state = _ascent_step(params, {"z": gz, "xi": gxi}, opt_state, tx)
    i, s_best, best_z, best_xi = best_at
    theta = np.asarray(xi_to_design(best_xi, space), dtype=float)
    best_model = validate(apply_design(model, {n: float(t) for n, t in zip(space.names, theta)}))
    return CodesignResult(
        names=space.names, bounds=space.bounds(), curves=np.stack(curves), design_curves=np.stack(designs),
        best_curve=np.asarray(best_curve), best_reward=best, best_design=design_of(best_model), best_model=best_model,
        best_gait=numpy_gait(z_gaits(best_z, config)), best_z=best_z, best_xi=best_xi, best_restart=i,
        best_step=s_best, z_final=np.asarray(params["z"]), xi_final=np.asarray(params["xi"]), n_nan=n_nan,
        n_swims=restarts * (steps + 1), wall=np.asarray(wall))


def measure_cost_ratio(model: Model, options: SimOptions, config: ephe.EPHEConfig, space: DesignSpace,
                       restarts: int, *, repeats: int = 3, key=None, reverse: ReverseMode = BatchedAdjoint()) -> dict:
    """Wall time of one co-design evaluation (reward + gradient of R restarts) ÷ that of the R
    forward swims alone (:func:`~mubot_jax.physics.rollout.batch_rewards` on the same models and
    gaits), as ``benchmarks/grad_cost.py`` times them: each compiled first (timed), then ``repeats``
    interleaved rounds, each keeping its fastest call, so load from other processes biases both alike.

    Returns ``{"ratio", "grad_s", "forward_s", "grad_first_s", "forward_first_s"}`` (seconds)."""
    key = jax.random.PRNGKey(1) if key is None else key
    k1, k2 = jax.random.split(key)
    dtype = jnp.result_type(float)
    z = jnp.asarray(initial_z(k1, config, restarts), dtype=dtype)
    xi = jnp.asarray(initial_xi(k2, space, restarts), dtype=dtype)
    base = as_float(model)
    models, gaits = codesign_inputs(base, z, xi, space, config)
    fns = {"forward": lambda: batch_rewards(models, gaits, options),
           "grad": lambda: batch_value_and_grad_codesign(base, z, xi, options, config, space, reverse=reverse)}
    first, best = {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        first[name], best[name] = time.perf_counter() - t0, float("inf")
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[name] = min(best[name], time.perf_counter() - t0)
    return {"ratio": best["grad"] / best["forward"], "grad_s": best["grad"], "forward_s": best["forward"],
            "grad_first_s": first["grad"], "forward_first_s": first["forward"]}


__all__ = ["CodesignResult", "DEFAULT_CODESIGN", "DEFAULT_DESIGN_BOUNDS", "DESIGN_FIELDS", "DESIGN_UNITS",
           "DesignSpace", "apply_design", "batch_value_and_grad_codesign", "design_of", "design_space",
           "design_to_xi", "initial_xi", "measure_cost_ratio", "optimize_codesign", "xi_to_design"]
