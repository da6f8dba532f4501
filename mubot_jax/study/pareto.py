"""The speed–cost Pareto front of one case: EPHE for a list of power weights (docs/model.md §8).

For each weight w (m/s per W) one EPHE search maximises J = U − w·P̄_el (Eq. E8); all searches run
together, one batched call per update (:func:`~mubot_jax.optimise.policy_search.ephe_update` with
``power_weights``), through the two kernels of
:func:`~mubot_jax.physics.rollout.batch_speed_and_power` — so the number of weights costs rollouts,
not compiles.  Each search's final policy mean (the gait the sweep reports too) is then evaluated:
speed U, mean electrical power P̄_el, energy per metre and cost of transport (Eq. E4–E5).  The
non-dominated subset — no other weight's gait is at least as fast *and* at most as costly, and
strictly better in one — is the front; with the cost of transport as the cost it is what
:func:`mubot_jax.presentation.pareto_figure.pareto_figure` draws.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..defaults import PARETO_ROLLOUTS, PARETO_UPDATES, PARETO_WEIGHTS, STANDARD_GRAVITY  # noqa: F401 (re-exported)
from ..optimise import ephe
from ..optimise.gait_space import check_search, numpy_gait, z_gaits
from ..optimise.policy_search import ephe_update
from ..physics.gait import Gait, gait_to_dict
from ..physics.model import Model, link_constants
from ..physics.rollout import Objective, SimOptions, batch_speed_and_power
from .settings import PARETO_PROTOCOL

#: the costs a front can be taken on (analysis keys)
COSTS = ("cost_of_transport", "electrical_power_W", "energy_per_metre_J_m")


def non_dominated(benefit, cost) -> np.ndarray:
    """Mask (N,) of the points not dominated when ``benefit`` (N,) is maximised and ``cost`` (N,)
    minimised: point i is dominated when some j has benefit_j ≥ benefit_i and cost_j ≤ cost_i,
    one of them strictly.  A point with a non-finite coordinate is never on the front and
    dominates nothing; equal points are both kept."""
    b, c = np.asarray(benefit, dtype=float), np.asarray(cost, dtype=float)
    if b.shape != c.shape or b.ndim != 1:
        raise ValueError(f"benefit and cost must be two 1-D arrays of one length, got {b.shape} and {c.shape}")
    ok = np.isfinite(b) & np.isfinite(c)
    mask = np.zeros(b.shape, dtype=bool)
    for i in np.flatnonzero(ok):
        better = ok & (b >= b[i]) & (c <= c[i]) & ((b > b[i]) | (c < c[i]))
        mask[i] = not better.any()
    return mask


@dataclasses.dataclass(frozen=True)
class ParetoResult:
    """The outcome of :func:`pareto_front` (S = number of weights; numpy arrays).

    weights: (S,) w, (m/s)/W.  speed_m_s, electrical_power_W, energy_per_metre_J_m,
    cost_of_transport: (S,) of each weight's final mean gait (NaN per metre where U ≤ 0).
    objective_m_s: (S,) its J = U − w·P̄_el.  best_sampled_m_s: (S,) the best J a rollout of the
    search drew.  gaits: :class:`Gait` with leading axis S.  front: (S,) bool, non-dominated in
    (speed, ``cost``).  cost: the cost of the front (one of :data:`COSTS`).  mass_kg: m of Eq. E5.
    """

    weights: np.ndarray
    speed_m_s: np.ndarray
    electrical_power_W: np.ndarray
    energy_per_metre_J_m: np.ndarray
    cost_of_transport: np.ndarray
    objective_m_s: np.ndarray
    best_sampled_m_s: np.ndarray
    gaits: Gait
    front: np.ndarray
    cost: str
    mass_kg: float

    def to_dict(self) -> dict:
        """JSON-ready form (NaN stays NaN, as the case records keep it)."""
        n = len(self.weights)
        gaits = [gait_to_dict(Gait(*(np.asarray(x)[i] for x in (self.gaits.amplitude, self.gaits.phase,
                                                                self.gaits.frequency)))) for i in range(n)]
        out = {k: np.asarray(getattr(self, k)).tolist() for k in
               ("weights", "speed_m_s", "electrical_power_W", "energy_per_metre_J_m", "cost_of_transport",
                "objective_m_s", "best_sampled_m_s", "front")}
        return {**out, "cost": self.cost, "mass_kg": self.mass_kg, "gaits": gaits}


def _check_weights(weights) -> np.ndarray:
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"weights must be numbers in (m/s)/W, got {weights!r}") from None
    if w.ndim != 1 or w.size < 1 or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weights must be a non-empty list of finite numbers >= 0 (m/s)/W, got {weights!r}")
    return w


def pareto_front(model: Model, weights=PARETO_WEIGHTS, options: SimOptions = SimOptions(), key=None, *,
                 updates: int = PARETO_UPDATES, config: ephe.EPHEConfig | None = None,
                 cost: str = "cost_of_transport", callback=None) -> ParetoResult:
    """EPHE for every power weight on one case (module doc) and the front of the results.

    Args:
      model: the case (:class:`~mubot_jax.physics.model.Model`, shared by every search).
      weights: (S,) power weights w ≥ 0, (m/s)/W; w = 0 is the paper's speed objective.
      options: integration settings; its objective must be the default (each search sets its own).
      key: PRNG key (default ``jax.random.PRNGKey(0)``); the searches start as
        :func:`~mubot_jax.optimise.policy_search.optimize_gait_ephe` with ``restarts=S`` would.
      updates: EPHE updates per search (a small budget by default, :data:`PARETO_UPDATES`).
      config: EPHE settings (default: :data:`PARETO_ROLLOUTS` rollouts, best half).
      cost: what the front minimises beside maximising U (:data:`COSTS`).
      callback: called as ``callback(done, updates, best_m_s)`` after each update (``best_m_s``:
        (S,) the best sampled speed of each search so far) — how the command draws its progress
        bar; the function itself prints nothing.

    Returns:
      :class:`ParetoResult`.
    """
    w = _check_weights(weights)
    if cost not in COSTS:
        raise ValueError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    if options.objective != Objective():
        raise ValueError("pareto_front sets each search's objective from its weight; options.objective must be the "
                         f"default speed objective, got {options.objective!r}")
    if config is None:
        config = PARETO_PROTOCOL.ephe_config(model.noa)
    s_count = len(w)
    config = check_search(model.noa, config, s_count, updates=(updates, 1))
    key = jax.random.PRNGKey(0) if key is None else key
    k_run = jax.random.fold_in(key, 1)
    states = ephe.batch_init(jax.random.split(key, s_count), config)
    best = np.full(s_count, -np.inf)
    for u in range(updates):
        keys = jax.random.split(jax.random.fold_in(k_run, u), s_count)
        states, _, _, rewards = ephe_update(states, keys, model, options, config, power_weights=w)
        r = np.asarray(rewards)
        best = np.maximum(best, np.where(np.isfinite(r), r, -np.inf).max(axis=1))
        if callback is not None:
            callback(u + 1, updates, np.where(np.isfinite(best), best, np.nan))
    gaits = numpy_gait(z_gaits(states.mean, config))
    # evaluated padded to the update's S·M batch: the shape the kernels compiled for
    m = config.rollouts
    padded = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), m, axis=0), gaits)
    speed, power = (np.asarray(x, dtype=float)[::m] for x in batch_speed_and_power(model, padded, options))
    mass = float(sum(float(x) for x in link_constants(model).mass))
    advancing = np.isfinite(speed) & (speed > 0)
    safe = np.where(advancing, speed, 1.0)
    per_metre = np.where(advancing, power / safe, np.nan)  # Eq. E4
    cot = per_metre / (mass * STANDARD_GRAVITY)  # Eq. E5
    values = {"cost_of_transport": cot, "electrical_power_W": power, "energy_per_metre_J_m": per_metre}
    return ParetoResult(weights=w, speed_m_s=speed, electrical_power_W=power, energy_per_metre_J_m=per_metre,
                        cost_of_transport=cot, objective_m_s=speed - w * power,
                        best_sampled_m_s=np.where(np.isfinite(best), best, np.nan), gaits=gaits,
                        front=non_dominated(speed, values[cost]), cost=cost, mass_kg=mass)
