"""EPHE — EM-based Policy Hyper-parameter Exploration (paper Sec. II-D, Eq. 16–17), ask/tell.

A pure optimiser over parameter vectors: it knows the Eq. 15 layout of a gait vector and its
bounds, and nothing of the simulator (it imports nothing from :mod:`mubot_jax.physics`).  The
drivers that run it on the simulator are in :mod:`mubot_jax.optimise.policy_search`.

Pure ``jax.numpy`` functions over an immutable :class:`EPHEState` pytree; jittable and vmappable
over independent searches (cases × repeats).  The static settings live in a hashable
:class:`EPHEConfig`.  See ``docs/ephe.md`` for the design decisions.

Search space.  EPHE samples ``z ~ N(η, diag σ²)`` in an *unbounded* space of the same layout as
Eq. 15, ``z = [z_e1, z_Ψ2, z_e2, …, z_ΨN, z_eN, z_f]``, and maps it smoothly to the bounded gait
vector γ (:func:`to_gait_vector`):

* amplitude  ``e = e_max · sigmoid(z_e)``               ∈ (0, e_max) V
* phase      ``Ψ = z_Ψ mod 1``                            ∈ [0, 1) cycles (phase is periodic)
* frequency  ``f = f_min + (f_max − f_min) · sigmoid(z_f)`` ∈ (f_min, f_max) Hz

so no sample is ever clipped (clipping would pile samples on the bound and bias σ).  η and σ of
Eq. 16–17 are computed on ``z``.

Update (:func:`tell`).  Rewards that are NaN/±inf are excluded (and counted); the best ``K`` valid
rollouts form the elite; weights are the rewards themselves when every elite reward is > 0
(the letter of Eq. 16–17), otherwise shifted, ``w = R − min(R_elite) + ε`` with
``ε = SHIFT_EPS_REL · (max − min)`` (+ a tiny absolute term), so the worst elite member keeps a
small positive weight; if all weights vanish (all elite rewards equal) the weights are uniform.
σ is floored at ``sigma_floor`` after each update.  With no valid reward at all the state is kept.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..defaults import (AMPLITUDE_MAX, DEFAULT_ELITE, DEFAULT_ROLLOUTS, FREQUENCY_MAX, FREQUENCY_MIN,
                        SIGMA_FLOOR)
from ..checks import check_count, check_ephe
from ..xla import jit

# ---- settings (docs/ephe.md; the bounds are not in the paper: docs/parameters.md) ---------------
# M, K, the voltage cap e_max (the model's one fitted number: its derivation is documented where it
# is defined), the frequency band and σ's floor live in mubot_jax.defaults (importable without JAX,
# for the CLI) and are re-exported here.
INITIAL_SIGMA_LOGIT = 1.0  #: initial σ of amplitude / frequency logits
INITIAL_SIGMA_PHASE = 0.25  #: initial σ of phases, cycles
INITIAL_MEAN_LOGIT_RANGE = 1.0  #: initial logit means ~ U(−r, r) (e ∈ [1.34, 3.66] V at r = 1)
SHIFT_EPS_REL = 1e-3  #: ε of the shifted weights, relative to the elite reward spread


@dataclasses.dataclass(frozen=True)
class EPHEConfig:
    """Static EPHE settings (hashable; a change recompiles).

    Attributes:
      noa: number of actuators; the search dimension is ``2·noa`` (Eq. 15).
      rollouts: M.  elite: K (≤ M).
      amplitude_max: e_max, V.  frequency_min, frequency_max: f band, Hz.
      initial_sigma_logit, initial_sigma_phase, initial_mean_logit_range: initial distribution.
      sigma_floor: σ lower bound.
      negative_rewards: ``"shift"`` (default: shift weights when any elite reward is ≤ 0) or
        ``"clip"`` (weights ``max(R, 0)``, uniform if they all vanish).
    """

    noa: int
    rollouts: int = DEFAULT_ROLLOUTS
    elite: int = DEFAULT_ELITE
    amplitude_max: float = AMPLITUDE_MAX
    frequency_min: float = FREQUENCY_MIN
    frequency_max: float = FREQUENCY_MAX
    initial_sigma_logit: float = INITIAL_SIGMA_LOGIT
    initial_sigma_phase: float = INITIAL_SIGMA_PHASE
    initial_mean_logit_range: float = INITIAL_MEAN_LOGIT_RANGE
    sigma_floor: float = SIGMA_FLOOR
    negative_rewards: str = "shift"

    def __post_init__(self):
        # NumPy integers are accepted (as make_model accepts them) and stored as ints: the config is a
        # static argument of the jitted update, hashed by value
        for name in ("noa", "rollouts", "elite"):
            value = getattr(self, name)
            if not isinstance(value, bool) and isinstance(value, np.integer):
                object.__setattr__(self, name, int(value))
        object.__setattr__(self, "noa", check_count("noa", self.noa))
        check_ephe(rollouts=self.rollouts, elite=self.elite, amplitude_max=self.amplitude_max,
                   frequency_min=self.frequency_min, frequency_max=self.frequency_max, sigma_floor=self.sigma_floor,
                   negative_rewards=self.negative_rewards,
                   initial_sigmas={"initial_sigma_logit": self.initial_sigma_logit,
                                   "initial_sigma_phase": self.initial_sigma_phase})

    @property
    def dim(self) -> int:
        return 2 * self.noa


def phase_mask(noa: int) -> np.ndarray:
    """Boolean mask of the phase entries Ψ_2..Ψ_N in the Eq. 15 layout (odd indices but the last)."""
    idx = np.arange(2 * noa)
    return (idx % 2 == 1) & (idx < 2 * noa - 1)


def frequency_mask(noa: int) -> np.ndarray:
    """Boolean mask of the frequency entry f in the Eq. 15 layout (the last)."""
    m = np.zeros(2 * noa, dtype=bool)
    m[-1] = True
    return m


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EPHEState:
    """State of one search (leading axes are batch axes of independent searches).

    mean: η, (..., 2·NoA), unbounded space.   std: σ, same shape.
    update: number of completed updates, int (...).
    best_z, best_reward: best valid rollout seen so far (unbounded params; reward, −inf if none).
    n_invalid: total number of non-finite rewards excluded so far, int (...).
    """

    mean: Any
    std: Any
    update: Any
    best_z: Any
    best_reward: Any
    n_invalid: Any


def _sigmoid(x):
    return jax.nn.sigmoid(x)


def _logit(p):
    return jnp.log(p) - jnp.log1p(-p)


def to_gait_vector(z, config: EPHEConfig):
    """Map unbounded ``z`` (..., 2·NoA) to the bounded gait vector γ of Eq. 15 (see module doc)."""
    z = jnp.asarray(z)
    pm, fm = phase_mask(config.noa), frequency_mask(config.noa)
    amp = config.amplitude_max * _sigmoid(z)
    freq = config.frequency_min + (config.frequency_max - config.frequency_min) * _sigmoid(z)
    phase = jnp.mod(z, 1.0)
    return jnp.where(pm, phase, jnp.where(fm, freq, amp))


def scale_amplitudes(gamma, scale, noa: int):
    """γ (S, ..., 2·NoA) with its amplitude entries times ``scale`` (S,): the gait vectors of
    searches whose voltage caps are ``scale · amplitude_max`` (the cap enters Eq. 15's map
    linearly).  ``scale`` None: γ unchanged."""
    if scale is None:
        return gamma
    gamma = jnp.asarray(gamma)
    scale = jnp.asarray(scale, dtype=gamma.dtype)
    if scale.ndim != 1 or scale.shape[0] != gamma.shape[0]:
        raise ValueError(f"amplitude scale must have shape ({gamma.shape[0]},) (one per search), got {scale.shape}")
    amp = ~(phase_mask(noa) | frequency_mask(noa))
    return jnp.where(amp, gamma * scale.reshape((-1,) + (1,) * (gamma.ndim - 1)), gamma)


def from_gait_vector(gamma, config: EPHEConfig):
    """Inverse of :func:`to_gait_vector` (phases taken in [0, 1); amplitudes/frequency strictly inside)."""
    gamma = jnp.asarray(gamma)
    pm, fm = phase_mask(config.noa), frequency_mask(config.noa)
    pa = gamma / config.amplitude_max
    pf = (gamma - config.frequency_min) / (config.frequency_max - config.frequency_min)
    return jnp.where(pm, jnp.mod(gamma, 1.0), _logit(jnp.where(fm, pf, pa)))


def init(key, config: EPHEConfig, dtype=None) -> EPHEState:
    """A fresh search: random initial mean (seeded by ``key``), initial σ from ``config``.

    Amplitude and frequency logits of η are ~ U(−r, r) with r = ``initial_mean_logit_range``;
    phases ~ U(0, 1) cycles.  σ = ``initial_sigma_logit`` on logits, ``initial_sigma_phase`` on phases.
    """
    check_key(key)
    dtype = dtype or jnp.result_type(float)
    d = config.dim
    pm = phase_mask(config.noa)
    ku, kp = jax.random.split(key)
    r = config.initial_mean_logit_range
    logits = jax.random.uniform(ku, (d,), dtype, -r, r)
    phases = jax.random.uniform(kp, (d,), dtype)
    mean = jnp.where(pm, phases, logits)
    std = jnp.where(pm, config.initial_sigma_phase, config.initial_sigma_logit).astype(dtype)
    return EPHEState(
        mean=mean,
        std=std,
        update=jnp.zeros((), jnp.int32),
        best_z=mean,
        best_reward=jnp.asarray(-jnp.inf, dtype),
        n_invalid=jnp.zeros((), jnp.int32),
    )


def _check_state(state: EPHEState, config: EPHEConfig) -> None:
    """Shape checks at trace time (shapes are static, so these cost nothing inside ``jit``/``vmap``)."""
    if not isinstance(state, EPHEState):
        raise ValueError(f"state must be an EPHEState, got {type(state).__name__}")
    if jnp.shape(state.mean) != (config.dim,) or jnp.shape(state.std) != (config.dim,):
        raise ValueError(f"state.mean and state.std must have shape (2·NoA,) = ({config.dim},) for config.noa="
                         f"{config.noa}, got {jnp.shape(state.mean)} and {jnp.shape(state.std)}")


def check_key(key) -> None:
    if not (hasattr(key, "shape") and hasattr(key, "dtype")) or not (
            jnp.issubdtype(key.dtype, jax.dtypes.prng_key) or (key.shape == (2,) and key.dtype == jnp.uint32)):
        raise ValueError(f"key must be a JAX PRNG key (jax.random.PRNGKey(seed) or jax.random.key(seed)), got {key!r}")


def ask(state: EPHEState, key, config: EPHEConfig):
    """Sample M unbounded parameter vectors ``z`` (M, 2·NoA) from N(η, diag σ²)."""
    _check_state(state, config)
    check_key(key)
    eps = jax.random.normal(key, (config.rollouts, config.dim), state.mean.dtype)
    return state.mean + state.std * eps


def elite_weights(rewards, config: EPHEConfig):
    """Elite indices, their weights and validity for one search's rewards (M,).

    Returns ``(idx (K,), w (K,), valid (K,), n_valid)``; invalid (non-finite) rewards are never
    selected unless fewer than K are valid, and then carry weight 0.  Weights are normalised to sum 1
    (or are all 0 when no reward is valid).
    """
    rewards = jnp.asarray(rewards)
    finite = jnp.isfinite(rewards)
    ranked = jnp.where(finite, rewards, -jnp.inf)
    _, idx = jax.lax.top_k(ranked, config.elite)
    r = rewards[idx]
    valid = finite[idx]
    n_valid = jnp.sum(valid)
    r0 = jnp.where(valid, r, 0.0)
    big = jnp.finfo(r0.dtype).max
    rmin = jnp.min(jnp.where(valid, r, big))
    rmax = jnp.max(jnp.where(valid, r, -big))
    if config.negative_rewards == "shift":
        spread = jnp.maximum(rmax - rmin, 0.0)
        eps = SHIFT_EPS_REL * spread + 1e-30 + 1e-12 * jnp.abs(rmax)
        shifted = r0 - rmin + eps
        w = jnp.where(rmin > 0, r0, shifted)
    else:  # clip
        w = jnp.maximum(r0, 0.0)
    w = jnp.where(valid, w, 0.0)
    total = jnp.sum(w)
    uniform = valid.astype(w.dtype)
    w = jnp.where(total > 0, w, uniform)
    total = jnp.sum(w)
    w = jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), 0.0)
    return idx, w, valid, n_valid


def tell(state: EPHEState, z, rewards, config: EPHEConfig):
    """EPHE update (Eq. 16–17) from samples ``z`` (M, D) and their rewards (M,).

    Returns ``(new_state, info)`` with ``info`` a dict: ``mean_reward`` / ``max_reward`` over the
    valid rewards (NaN if none), ``n_invalid`` (this update), ``n_valid_elite``.
    """
    _check_state(state, config)
    for name, v in (("z", z), ("rewards", rewards)):
        if jnp.iscomplexobj(v):  # a cast to the float dtype would drop the imaginary part silently
            raise ValueError(f"{name} must be real numbers, got a complex array")
    z = jnp.asarray(z)
    if not isinstance(z, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(z))):
        # a non-finite sample would become the mean and σ (NaN) of every later update
        raise ValueError("z must be finite: a sample holds NaN or inf (samples come from ask)")
    if z.shape != (config.rollouts, config.dim):
        raise ValueError(f"z must have shape (rollouts, 2·NoA) = ({config.rollouts}, {config.dim}), got {z.shape}")
    rewards = jnp.asarray(rewards, z.dtype)
    if rewards.shape != (config.rollouts,):
        raise ValueError(f"rewards must have shape (rollouts,) = ({config.rollouts},), one per sample of z, "
                         f"got {rewards.shape}")
    finite = jnp.isfinite(rewards)
    n_invalid = jnp.sum(~finite).astype(jnp.int32)
    idx, w, valid, n_valid = elite_weights(rewards, config)
    ze = z[idx]
    mean = jnp.sum(w[:, None] * ze, axis=0)  # Eq. 16
    var = jnp.sum(w[:, None] * (ze - mean) ** 2, axis=0)  # Eq. 17 (about the new η)
    std = jnp.maximum(jnp.sqrt(var), config.sigma_floor)
    # Phases are periodic: re-wrap η into [0, 1) (σ and the sampled gaits are unchanged by this).
    mean = jnp.where(phase_mask(config.noa), jnp.mod(mean, 1.0), mean)
    ok = n_valid > 0
    mean = jnp.where(ok, mean, state.mean)
    std = jnp.where(ok, std, state.std)
    ranked = jnp.where(finite, rewards, -jnp.inf)
    ib = jnp.argmax(ranked)
    better = ranked[ib] > state.best_reward
    new = EPHEState(
        mean=mean,
        std=std,
        update=state.update + 1,
        best_z=jnp.where(better, z[ib], state.best_z),
        best_reward=jnp.where(better, ranked[ib], state.best_reward),
        n_invalid=state.n_invalid + n_invalid,
    )
    n_fin = jnp.sum(finite)
    mean_reward = jnp.where(n_fin > 0, jnp.sum(jnp.where(finite, rewards, 0.0)) / jnp.maximum(n_fin, 1), jnp.nan)
    max_reward = jnp.where(n_fin > 0, jnp.max(ranked), jnp.nan)
    info = {"mean_reward": mean_reward, "max_reward": max_reward, "n_invalid": n_invalid, "n_valid_elite": n_valid}
    return new, info


def mean_gait_vector(state: EPHEState, config: EPHEConfig):
    """γ of the current policy mean η (the learned gait)."""
    return to_gait_vector(state.mean, config)


# ---- batched, jitted helpers (vmapped over independent searches) -------------------------------


@jit(static_argnames=("config",))
def batch_init(keys, config: EPHEConfig) -> EPHEState:
    """:func:`init` for a batch of keys (S, 2) → states with leading axis S."""
    return jax.vmap(lambda k: init(k, config))(keys)


@jit(static_argnames=("config",))
def batch_ask(states: EPHEState, keys, config: EPHEConfig):
    """Samples ``z`` (S, M, D) and gait vectors γ (S, M, D) for S searches."""
    z = jax.vmap(lambda s, k: ask(s, k, config))(states, keys)
    return z, to_gait_vector(z, config)


@jit(static_argnames=("config",))
def batch_tell(states: EPHEState, z, rewards, config: EPHEConfig):
    """:func:`tell` for S searches: ``z`` (S, M, D), ``rewards`` (S, M)."""
    return jax.vmap(lambda s, zz, r: tell(s, zz, r, config))(states, z, rewards)
