"""A certified local optimum of the gait: projected gradient ascent in the gait's bounded box, from
a batch of starting gaits (e.g. EPHE's results), with a first-order optimality certificate and the
KKT multipliers of the bounds that hold the optimum.

The box (the gait of Eq. 14, its parameters laid out as γ of Eq. 15, ``[e_1, Ψ_2, e_2, …, Ψ_N,
e_N, f]``; the bounds of :class:`~mubot_jax.optimise.ephe.EPHEConfig`, docs/ephe.md):

* amplitude  e_j ∈ [0, e_max] V        (``amplitude_max``, the cap)
* frequency  f   ∈ [f_min, f_max] Hz   (``frequency_min``, ``frequency_max``, the band)
* phase      Ψ_j free, cycles          (periodic; Ψ_1 = 0 by Eq. 14 is not a coordinate)

so 2·NoA coordinates.  Unlike EPHE's sigmoid map (:mod:`.gait_space`), whose derivative vanishes
at the bounds, the search runs in the physical coordinates themselves: a gait *on* a bound is a
point of the search, and its KKT conditions can be checked there.

Scaling.  The step and the optimality test are measured in scaled coordinates u = γ / s, with
s = e_max (per amplitude), f_max − f_min (frequency) and 1 cycle (phase): one unit is the whole
cap, the whole band or one period, so the three kinds of coordinate (V, Hz, cycles) are comparable
and the scaled gradient ∂U/∂u = s·∂U/∂γ is in m/s per "full range".

Algorithm: projected ascent with a monotone Armijo line search along the projection arc, per
search, on the reward U of ``options.objective`` (m/s).  At the base point u_k (scaled gradient
g_k) a direction p_k (scaled) is chosen, and the trials are u(λ) = P(u_k + λ p_k), P the
projection onto the box (a clip per coordinate; phases unclipped), λ = 1 first:

1. Direction, ``method=``:

   * ``"bfgs"`` (default): the two-metric projected quasi-Newton direction (Bertsekas, SIAM J.
     Control Optim. 20 (1982) 221).  Coordinates within ε of a bound whose gradient points out of
     the box (ε = min(10⁻³, ‖P(u_k + g_k) − u_k‖)) are *binding*: they take a diagonally scaled
     gradient step (which the projection stops at the bound); the others take the quasi-Newton step
     p_F = B_FF⁻¹ g_F, B ≈ −∇²U a damped BFGS approximation (Powell's damping keeps it positive
     definite; the first B is ‖pg‖/``initial_step`` · I, rescaled by yᵀy/sᵀy after the first step,
     Nocedal & Wright Eq. 6.20; the secant pair drops the binding coordinates).  If the arc does not ascend
     (⟨g_k, u(1) − u_k⟩ ≤ 0), or the line search fails along it, B is reset and the step is the
     scaled gradient one.  On a box with an interior optimum in some coordinates (the phases, the
     last amplitudes, the frequency) this converges far faster than the gradient: the free
     subspace is ill-conditioned (a narrow ridge in phase and frequency).
   * ``"spg"``: the spectral projected gradient (Birgin, Martínez & Raydan, SIAM J. Optim. 10
     (2000) 1196): p_k = α_k g_k with the Barzilai–Borwein step α_k = ⟨s, s⟩ / ⟨s, −y⟩ (s = u_k −
     u_{k−1}, y = g_k − g_{k−1}), capped so that α_k‖g‖ ≤ ``max_step`` (``max_step`` itself when
     ⟨s, −y⟩ ≤ 0); the first step has length ``initial_step``.

   Either way the projected step ‖u(1) − u_k‖ is capped at ``max_step``.

2. Backtracking (Armijo) on the projected step: u(λ) is accepted when U(u(λ)) ≥ U(u_k) +
   σ ⟨g_k, u(λ) − u_k⟩ with ⟨g_k, u(λ) − u_k⟩ > 0 (σ = ``armijo``; for the gradient arc
   ⟨g, u(λ) − u⟩ ≥ ‖u(λ) − u‖²/(λα) > 0 always).  Otherwise λ shrinks (the maximiser of the
   quadratic through U(u_k), the arc's slope and U(u(λ)), kept in [0.1 λ, 0.5 λ]; 0.1 λ for a
   diverged trial).  A step that lowers the reward is never taken, so the refined reward is
   ≥ the start's.
3. Stop when the KKT residual at the base point is ≤ ``tol`` (converged), after ``max_steps``
   accepted steps, or when the line search fails along the gradient arc (``max_backtracks``
   shrinks in a row, a step shorter than 1e-12 scaled units, or a next trial whose first-order gain
   ⟨g, Δu⟩ is below 8 ulps of |U|: no ascent left that the reward resolves).  In float32
   (the library's default dtype) that rounding sets a floor on the residual that can be reached,
   ≈ √(2·curvature·8ε·U): on NoA 4 at the paper's 6 s swim (4 searches from EPHE's means) three
   of four stopped there at 1.3e-4–7.2e-4 m/s per scaled unit, so certificates at ``tol`` = 1e-4
   need float64 (``jax_enable_x64``), where all four converged in 15–27 steps (20–28 swims).

Tolerance.  The default ``tol`` follows the float dtype (:func:`default_tol`): 1e-4 in float64,
1e-3 in float32 (:data:`FLOAT32_TOL`).  What a residual r promises: near a maximum whose curvature
along the free coordinates is κ (m/s per scaled unit², of the order of U itself — the speed changes
by its own size over a full range), the gain still available is about r²/(2κ); at r = 1e-3 and
U ≈ κ ≈ 0.1 m/s that is 5e-6 m/s, 0.005 % of the speed, far below the repeat-to-repeat spread the
certificate is there to remove.  1e-3 is also several times the float32 floor above (1.3e-4–7.2e-4),
so a float32 search reaches it instead of ending in the rounding (the default sweep's searches:
docs/ephe.md, Certified optima).

Every trial is evaluated *with* its gradient, in one batched call for all B searches
(:func:`~mubot_jax.physics.gradients.batch_reward_and_gait_grad`): an accepted trial is the next
base point, its gradient already known, so an accepted step costs one gradient evaluation and a
rejected one one more.  (Forward-only trials would need a second compiled kernel and a second call
per step.)  ``gradient=`` picks how the gradient is computed: ``"forward"`` (default; forward mode,
2·NoA tangents through one scan) or ``"adjoint"`` (the batched adjoint of
:func:`~mubot_jax.physics.gradients.batch_reward_and_grad`).  Both are the exact derivative of the
discrete swim; forward mode compiles several times faster, which is what a study that refines
once per NoA group pays (``python benchmarks/grad_cost.py --batch 36 --variants
forward,adjoint,gait-forward``, docs/gradients.md).  The B
searches advance in lock step, one batched call per iteration, each with its own direction and
step; a search that has stopped keeps its lane (re-evaluated at its point, so one kernel of batch
B serves the whole run) until the last one stops.

KKT residual (the optimality test), in the scaled coordinates: the norm of the projected gradient,
whose component is g_i for a free coordinate, max(g_i, 0) for one at its lower bound (only an
increase is feasible) and min(g_i, 0) at its upper bound.  It is zero exactly at a first-order
stationary point of U in the box (a KKT point), and for a feasible step δ (scaled units) the
first-order gain is ⟨g, δ⟩ ≤ residual · ‖δ‖.

Multipliers (the envelope theorem): with the optimum U*(e_max, f_min, f_max) held by the active
bounds, ∂U*/∂e_max = Σ_{j: e_j = e_max} ∂U/∂e_j (m/s per V: raising the cap lets every capped
amplitude rise with it), ∂U*/∂f_max = ∂U/∂f if f = f_max, ∂U*/∂f_min = ∂U/∂f if f = f_min (m/s per
Hz; ≤ 0 at a KKT point: raising the bottom of the band can only cost), 0 for a bound that is not
active.  They hold for small changes of the bound when the active set does not change (strict
complementarity); tests/test_refine.py checks the cap's against finite differences of U*.

Starts outside the box.  An amplitude above the cap or below 0, or a frequency outside the band, is
**projected** onto the box (clipped) by default — what refining EPHE's gait under a lower cap or a
narrower band needs; :attr:`RefineResult.projected` marks those searches, and ``start_reward`` is
the reward of the projected start (the first feasible point), so "never worse than the start" is
about a gait inside the box.  ``project=False`` rejects such a start with a ``ValueError``.

Public: :func:`refine_gaits` → :class:`RefineResult`; :func:`refine_record` (one search as a
JSON-ready dict); :func:`kkt_residual`, :func:`active_bounds`, :func:`box_bounds` (the
certificate's pieces, for checks outside the search).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..checks import check_count
from ..physics.adjoint import BatchedAdjoint, ReverseMode
from ..physics.gait import Gait, gait_to_dict
from ..physics.gradients import GRADIENT_MODES, batch_reward_and_gait_grad
from ..physics.model import Model
from ..physics.rollout import SimOptions, check_batch
from . import ephe

DEFAULT_TOL = 1e-4  #: KKT residual to stop at in float64, m/s per scaled unit (full cap, band or cycle)
#: the same in float32, the library's default dtype: 10x its rounding floor (module docstring, Tolerance)
FLOAT32_TOL = 1e-3
DEFAULT_MAX_STEPS = 50  #: accepted steps per search at most
DEFAULT_MAX_BACKTRACKS = 8  #: line-search shrinks in a row before a search gives up
INITIAL_STEP = 0.05  #: length of the first step, scaled units (5 % of the cap / band, 0.05 cycle)
MAX_STEP = 0.25  #: longest projected step ‖u(1) − u_k‖ of a direction, scaled units
ARMIJO = 1e-4  #: σ of the sufficient-increase condition
MIN_STEP = 1e-12  #: a trial step shorter than this (scaled units, max norm) ends the line search
#: the line search ends when the next trial's first-order gain ⟨g, Δu⟩ is below this many ulps of |U|
RESOLUTION_ULPS = 8.0
BINDING_EPS = 1e-3  #: ε of the binding set of the quasi-Newton direction, scaled units
METHODS = ("bfgs", "spg")  #: directions of :func:`refine_gaits` (module docstring)

#: ``RefineResult.status`` values
STATUSES = ("converged", "max_steps", "line_search", "diverged")


@dataclasses.dataclass(frozen=True)
class RefineResult:
    """Result of :func:`refine_gaits` for B searches (numpy arrays; leading axis B).

    Attributes:
      start_reward: (B,) reward of the (projected) start, m/s.
      reward: (B,) reward of the refined gait, m/s (≥ ``start_reward``; NaN only if the start
        diverged).
      gaits: the refined :class:`Gait` (numpy leaves): amplitude (B, NoA) V, phase (B, NoA) cycles
        in [0, 1) (Ψ_1 = 0), frequency (B,) Hz.
      start_gaits: the starts as searched (after projection onto the box), same layout.
      grad: the :class:`Gait` of ∂U/∂e (per V), ∂U/∂Ψ (per cycle), ∂U/∂f (per Hz) at ``gaits``.
      steps: (B,) accepted steps.  rejected: (B,) rejected line-search trials.
      swims: (B,) swims run for the search: its start and every trial (each a reward + gradient
        evaluation), = 1 + steps + rejected.
      swims_total: swims run in all, B per batched call: the lanes of stopped searches are
        re-evaluated until the last search stops (the cost of the run is this, not Σ swims).
      calls: batched gradient calls made (``swims_total = B · calls``).
      residual: (B,) KKT residual (scaled projected-gradient norm, module docstring) at ``gaits``,
        m/s per scaled unit.  tol: the tolerance it was tested against.
      converged: (B,) ``residual <= tol``.
      status: (B,) why each search stopped, one of :data:`STATUSES`.
      projected: (B,) the start was outside the box and was projected onto it.
      active: per search, the bounds active at ``gaits`` as names, e.g. ``"amplitude_3=cap"``,
        ``"amplitude_1=0"``, ``"frequency=band_top"``, ``"frequency=band_bottom"`` (a tuple of
        tuples of str).
      d_speed_d_cap: (B,) ∂U*/∂e_max = Σ ∂U/∂e_j over the amplitudes at the cap, m/s per V.
      d_speed_d_band_top: (B,) ∂U*/∂f_max = ∂U/∂f if f is at the band top, else 0; m/s per Hz.
      d_speed_d_band_bottom: (B,) ∂U*/∂f_min = ∂U/∂f if f is at the band bottom, else 0; m/s per Hz.
      amplitude_max, frequency_min, frequency_max: (B,) the box of each search (V, Hz).
      method: the direction used, ``"bfgs"`` or ``"spg"``.  gradient: how the gradients were
        computed, ``"forward"`` or ``"adjoint"``.
    """

    start_reward: np.ndarray
    reward: np.ndarray
    gaits: Gait
    start_gaits: Gait
    grad: Gait
    steps: np.ndarray
    rejected: np.ndarray
    swims: np.ndarray
    swims_total: int
    calls: int
    residual: np.ndarray
    tol: float
    converged: np.ndarray
    status: np.ndarray
    projected: np.ndarray
    active: tuple
    d_speed_d_cap: np.ndarray
    d_speed_d_band_top: np.ndarray
    d_speed_d_band_bottom: np.ndarray
    amplitude_max: np.ndarray
    frequency_min: np.ndarray
    frequency_max: np.ndarray
    method: str
    gradient: str = "forward"

    def __len__(self) -> int:
        return int(np.shape(self.reward)[0])


# ---- the box in the Eq. 15 layout ---------------------------------------------------------------


def _masks(noa: int):
    pm, fm = ephe.phase_mask(noa), ephe.frequency_mask(noa)
    return ~(pm | fm), pm, fm


def coordinate_names(noa: int) -> tuple:
    """Names of the 2·NoA coordinates in the Eq. 15 layout: ``amplitude_1, phase_2, amplitude_2, …,
    phase_N, amplitude_N, frequency`` (1-based actuator numbers)."""
    names = ["amplitude_1"]
    for j in range(2, noa + 1):
        names += [f"phase_{j}", f"amplitude_{j}"]
    return tuple(names + ["frequency"])


def box_bounds(noa: int, cap, fmin, fmax):
    """``(lo, hi, scale)``, each (B, 2·NoA) in the Eq. 15 layout: the box of B searches with caps
    ``cap`` (B,) V and bands [``fmin``, ``fmax``] (B,) Hz (phases: ±inf, scale 1 cycle)."""
    am, pm, fm = _masks(noa)
    cap, fmin, fmax = (np.asarray(v, dtype=float)[:, None] for v in (cap, fmin, fmax))
    lo = np.where(am, 0.0, np.where(fm, fmin, -np.inf))
    hi = np.where(am, cap, np.where(fm, fmax, np.inf))
    scale = np.where(am, cap, np.where(fm, fmax - fmin, 1.0))
    return lo, hi, scale


def _vector(gaits: Gait) -> np.ndarray:
    """γ (B, 2·NoA) of Eq. 15 from a batch of gaits (numpy; Ψ_1 dropped)."""
    amp, phase = np.asarray(gaits.amplitude, dtype=float), np.asarray(gaits.phase, dtype=float)
    noa = amp.shape[-1]
    am, pm, fm = _masks(noa)
    x = np.empty(amp.shape[:-1] + (2 * noa,))
    x[..., am] = amp
    x[..., pm] = phase[..., 1:]
    x[..., fm] = np.asarray(gaits.frequency, dtype=float)[..., None]
    return x


def _gait(x: np.ndarray, wrap: bool = False) -> Gait:
    """The :class:`Gait` (numpy leaves) of γ (B, 2·NoA); ``wrap``: phases into [0, 1)."""
    noa = x.shape[-1] // 2
    am, pm, fm = _masks(noa)
    phase = x[..., pm] % 1.0 if wrap else x[..., pm]
    phase = np.concatenate([np.zeros(x.shape[:-1] + (1,)), phase], axis=-1)
    return Gait(amplitude=x[..., am].copy(), phase=phase, frequency=x[..., fm][..., 0].copy())


def kkt_residual(x, grad, lo, hi, scale) -> np.ndarray:
    """The KKT residual (B,) at γ ``x`` (B, D) with physical gradient ``grad`` (B, D) (per V, cycle,
    Hz) in the box ``lo, hi, scale`` of :func:`box_bounds`: the norm of the projected scaled gradient
    (module docstring), m/s per scaled unit.  NaN gradients give NaN."""
    g = np.asarray(grad, dtype=float) * scale
    pg = np.where(x <= lo, np.maximum(g, 0.0), np.where(x >= hi, np.minimum(g, 0.0), g))
    return np.sqrt(np.sum(pg * pg, axis=-1))


def active_bounds(x, lo, hi) -> tuple:
    """The active bounds at γ ``x`` (B, 2·NoA) of the box ``lo, hi`` (:func:`box_bounds`) as names,
    a tuple per search: ``"amplitude_j=cap"``, ``"amplitude_j=0"``, ``"frequency=band_top"``,
    ``"frequency=band_bottom"`` (j from 1; phases have no bounds)."""
    noa = np.shape(x)[-1] // 2
    names = coordinate_names(noa)
    out = []
    for xb, lb, hb in zip(np.asarray(x), np.asarray(lo), np.asarray(hi)):
        found = []
        for i, name in enumerate(names):
            if name.startswith("phase"):
                continue
            if xb[i] >= hb[i]:
                found.append(f"{name}=cap" if name != "frequency" else "frequency=band_top")
            elif xb[i] <= lb[i]:
                found.append(f"{name}=0" if name != "frequency" else "frequency=band_bottom")
        out.append(tuple(found))
    return tuple(out)


def default_tol() -> float:
    """The KKT tolerance of the default float dtype: :data:`DEFAULT_TOL` in float64,
    :data:`FLOAT32_TOL` in float32 (module docstring, Tolerance)."""
    return DEFAULT_TOL if jnp.result_type(float) == jnp.float64 else FLOAT32_TOL


def _per_search(name: str, value, default: float, batch: int) -> np.ndarray:
    v = np.asarray(default if value is None else value, dtype=float)
    if v.ndim == 0:
        v = np.full(batch, float(v))
    if v.shape != (batch,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite number or {batch} of them (one per search), got {value!r}")
    return v


def _check_positive(name: str, value, upper: float = math.inf) -> float:
    if not (isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
            and math.isfinite(value) and 0 < value < upper):
        bound = "" if upper == math.inf else f" and < {upper:g}"
        raise ValueError(f"{name} must be a finite number > 0{bound}, got {value!r}")
    return float(value)


# ---- the search ----------------------------------------------------------------------------------


def _evaluate(model, x, options, gradient, reverse, shard):
    """Rewards (B,) and physical gradients (B, 2·NoA) at γ ``x`` (B, 2·NoA): one batched call."""
    v, gg = batch_reward_and_gait_grad(model, _gait(x), options, mode=gradient, reverse=reverse, shard=shard)
    return np.array(v, dtype=float), _vector(gg)  # writable copies (the search updates them in place)


def refine_gaits(model: Model, gaits: Gait, options: SimOptions = SimOptions(),
                 config: ephe.EPHEConfig | None = None, *, max_steps: int = DEFAULT_MAX_STEPS,
                 tol: float | None = None, max_backtracks: int = DEFAULT_MAX_BACKTRACKS,
                 initial_step: float = INITIAL_STEP, max_step: float = MAX_STEP, armijo: float = ARMIJO,
                 method: str = "bfgs", amplitude_max=None, frequency_min=None, frequency_max=None,
                 project: bool = True, gradient: str = "forward", reverse: ReverseMode = BatchedAdjoint(),
                 shard: bool = True, on_call=None) -> RefineResult:
    """Refine B starting gaits to certified local optima of the reward in the gait box.

    Projected ascent (quasi-Newton or spectral projected gradient directions) with an Armijo
    backtracking line search on the projected step, in scaled physical coordinates (module
    docstring), all B searches advancing together: one call of
    :func:`~mubot_jax.physics.gradients.batch_reward_and_grad` per iteration.

    Args:
      model: a :class:`Model` shared by the searches, or one with length-B leaves
        (:func:`~mubot_jax.physics.model.stack_models`), as ``batch_reward_and_grad`` takes it.
      gaits: the starts, a :class:`Gait` with leading axis B: amplitude (B, NoA) V, phase (B, NoA)
        cycles (Ψ_1 ignored), frequency (B,) Hz — e.g. EPHE's best gaits.
      options: :class:`SimOptions` (static); the reward is ``options.objective``'s, m/s.
      config: the :class:`~mubot_jax.optimise.ephe.EPHEConfig` whose bounds make the box
        (``amplitude_max`` V, ``frequency_min``, ``frequency_max`` Hz); default ``EPHEConfig(noa)``.
      max_steps: accepted steps per search at most (0: evaluate and certify the starts only).
      tol: KKT residual (m/s per scaled unit) at which a search has converged, > 0; default
        :func:`default_tol` (:data:`DEFAULT_TOL` in float64, :data:`FLOAT32_TOL` in float32).
      max_backtracks: line-search shrinks in a row before a search stops (status "line_search").
      initial_step: length of each search's first step, scaled units.  max_step: the longest step
        (|p|, scaled units).  armijo: σ of the sufficient increase, in (0, 1).
      method: ``"bfgs"`` (projected quasi-Newton, default) or ``"spg"`` (spectral projected
        gradient): the direction (module docstring).
      amplitude_max, frequency_min, frequency_max: per-search bounds overriding ``config``'s (a
        number or (B,)), e.g. a cap per search to measure U*(e_max) in one run.
      project: project a start outside the box onto it (default) or raise ``ValueError``.
      gradient: ``"forward"`` (forward mode, default) or ``"adjoint"``: how each gradient is
        computed (module docstring); ``reverse``: the adjoint's reverse mode.  shard: split each
        batch over the local devices.
      on_call: called as ``on_call(calls, running)`` after every batched call (the calls made so
        far, the searches still running): progress for a caller's bar.

    Returns:
      A :class:`RefineResult`.  ``ValueError`` (one line) for a bad argument: tol ≤ 0, a NoA that
      differs between model, gaits and config, non-finite starts, an empty band, …
    """
    if not isinstance(model, Model):
        raise ValueError(f"model must be a mubot_jax Model (make_model), got {type(model).__name__}")
    if not isinstance(gaits, Gait):
        raise ValueError(f"gaits must be a mubot_jax Gait with leading axis B (make_gait), got {type(gaits).__name__}")
    if not isinstance(options, SimOptions):
        raise ValueError(f"options must be a SimOptions, got {type(options).__name__}")
    noa = model.noa
    config = config or ephe.EPHEConfig(noa=noa)
    if not isinstance(config, ephe.EPHEConfig):
        raise ValueError(f"config must be an EPHEConfig, got {type(config).__name__}")
    if config.noa != noa:
        raise ValueError(f"config.noa={config.noa} but the model has NoA={noa}")
    if np.ndim(gaits.amplitude) != 2 or np.shape(gaits.amplitude)[-1] != noa:
        raise ValueError(f"gaits must have amplitude of shape (B, NoA={noa}) (the model's NoA), "
                         f"got {np.shape(gaits.amplitude)}")
    batch = check_batch(model, gaits)
    max_steps = check_count("max_steps", max_steps, 0)
    max_backtracks = check_count("max_backtracks", max_backtracks, 1)
    tol = default_tol() if tol is None else _check_positive("tol", tol)
    initial_step = _check_positive("initial_step", initial_step)
    max_step = _check_positive("max_step", max_step)
    armijo = _check_positive("armijo", armijo, 1.0)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if gradient not in GRADIENT_MODES:
        raise ValueError(f"gradient must be one of {', '.join(GRADIENT_MODES)}, got {gradient!r}")
    cap = _per_search("amplitude_max", amplitude_max, config.amplitude_max, batch)
    fmin = _per_search("frequency_min", frequency_min, config.frequency_min, batch)
    fmax = _per_search("frequency_max", frequency_max, config.frequency_max, batch)
    if np.any(cap <= 0):
        raise ValueError(f"amplitude_max must be > 0 V, got {cap.tolist()}")
    if np.any(fmin <= 0) or np.any(fmin >= fmax):
        raise ValueError(f"need 0 < frequency_min < frequency_max, got {fmin.tolist()}, {fmax.tolist()}")

    lo, hi, scale = box_bounds(noa, cap, fmin, fmax)
    x0 = _vector(gaits)
    if not np.all(np.isfinite(x0)):
        raise ValueError("starting gaits must be finite")
    x = np.clip(x0, lo, hi)
    projected = np.any(x != x0, axis=-1)
    if not project and np.any(projected):
        raise ValueError(f"starts {np.flatnonzero(projected).tolist()} lie outside the box (amplitude in [0, cap], "
                         "frequency in the band); pass project=True to clip them onto it")

    u_val, g = _evaluate(model, x, options, gradient, reverse, shard)
    calls = 1
    swims = np.ones(batch, dtype=np.int64)
    start_reward = u_val.copy()
    steps = np.zeros(batch, dtype=np.int64)
    rejected = np.zeros(batch, dtype=np.int64)
    status = np.full(batch, "", dtype=object)
    residual = kkt_residual(x, g, lo, hi, scale)
    ok = np.isfinite(u_val) & np.all(np.isfinite(g), axis=-1)
    status[~ok] = "diverged"
    status[ok & (residual <= tol)] = "converged"
    status[ok & (residual > tol) & (max_steps == 0)] = "max_steps"
    running = status == ""
    if on_call is not None:
        on_call(calls, int(np.sum(running)))

    # the reward's rounding, relative (float32: 1e-6; the kernels compute in the default float dtype)
    resolution = RESOLUTION_ULPS * float(np.finfo(jnp.result_type(float)).eps)
    dim = x.shape[1]
    eye = np.eye(dim)
    pdir = np.zeros_like(x)  # p_k, scaled
    lam = np.ones(batch)
    backtracks = np.zeros(batch, dtype=np.int64)
    fresh = np.ones(batch, dtype=bool)  # the direction is the (scaled) gradient one
    first = np.ones(batch, dtype=bool)  # no step accepted yet (B's first rescaling is due)
    # first direction: a step of length initial_step along the scaled gradient (α₀ = step / ‖pg‖);
    # B₀ = I/α₀ gives the same step for the quasi-Newton direction
    alpha = initial_step / np.where(running, np.maximum(residual, 1e-300), 1.0)
    hess = eye[None] / alpha[:, None, None]  # B ≈ −∇²U (scaled), per search
    held = np.zeros_like(x, dtype=bool)  # the binding set of each search's direction

    def arc(idx, step):
        """u(λ) of the searches ``idx`` in γ: P(x + λ·s·p)."""
        return np.clip(x[idx] + step[:, None] * scale[idx] * pdir[idx], lo[idx], hi[idx])

    def direction(idx):
        """p_k of the searches ``idx`` (a boolean mask) at their base points."""
        if not np.any(idx):
            return
        gs = g[idx] * scale[idx]
        if method == "spg":
            pdir[idx] = alpha[idx, None] * gs
            fresh[idx] = True
        else:
            u_lo, u_hi = (x[idx] - lo[idx]) / scale[idx], (hi[idx] - x[idx]) / scale[idx]
            w = np.linalg.norm((np.clip(x[idx] + scale[idx] * gs, lo[idx], hi[idx]) - x[idx]) / scale[idx], axis=-1)
            eps = np.minimum(BINDING_EPS, w)[:, None]
            binding = ((u_lo <= eps) & (gs < 0)) | ((u_hi <= eps) & (gs > 0))
            held[idx] = binding
            hb = hess[idx]
            diag = np.diagonal(hb, axis1=-2, axis2=-1)
            reduced = np.where(~binding[:, :, None] & ~binding[:, None, :], hb, 0.0) + \
                eye * np.where(binding, diag, 0.0)[:, None, :]
            p = np.linalg.solve(reduced, gs[..., None])[..., 0]
            pdir[idx] = p
            fresh[idx] = False
            # not an ascent along the arc: reset B, take the scaled gradient step
            tgt = arc(idx, np.ones(int(np.sum(idx))))
            up = np.sum(g[idx] * (tgt - x[idx]), axis=-1) <= 0
            if np.any(up):
                sub = np.flatnonzero(idx)[up]
                reset(sub)
        cap_length(idx)
        lam[idx] = 1.0
        backtracks[idx] = 0

    def cap_length(idx):
        """Scale p of the searches ``idx`` so that the projected step ‖u(1) − u‖ is ≤ max_step (the
        binding coordinates' part of p, cut off by the projection, does not count)."""
        n = int(np.sum(idx)) if np.asarray(idx).dtype == bool else len(idx)
        long = np.linalg.norm((arc(idx, np.ones(n)) - x[idx]) / scale[idx], axis=-1)
        pdir[idx] *= np.minimum(1.0, max_step / np.maximum(long, 1e-300))[:, None]

    def reset(sub):
        """B of the searches ``sub`` (indices) back to ‖pg‖/initial_step · I; gradient direction."""
        a0 = initial_step / np.maximum(residual[sub], 1e-300)
        hess[sub] = eye[None] / a0[:, None, None]
        pdir[sub] = a0[:, None] * g[sub] * scale[sub]
        fresh[sub] = True

    direction(running)
    while np.any(running):
        trial = x.copy()
        trial[running] = arc(running, lam[running])
        u_t, g_t = _evaluate(model, trial, options, gradient, reverse, shard)
        calls += 1
        swims += running
        slope = np.sum(g * (trial - x), axis=-1)  # ⟨∂U/∂γ, u(λ) − u⟩, invariant under the scaling
        finite = np.isfinite(u_t) & np.all(np.isfinite(g_t), axis=-1)
        accept = running & finite & (slope > 0) & (u_t >= u_val + armijo * slope)
        reject = running & ~accept

        # accepted: the trial is the new base point; the next step from the scaled s and y
        if np.any(accept):
            a = accept
            s_u = (trial[a] - x[a]) / scale[a]
            y_u = -(g_t[a] - g[a]) * scale[a]  # y of −U (B ≈ −∇²U is positive definite at a maximum)
            ss, sy = np.sum(s_u * s_u, axis=-1), np.sum(s_u * y_u, axis=-1)
            x[a], u_val[a], g[a] = trial[a], u_t[a], g_t[a]
            steps[a] += 1
            residual[a] = kkt_residual(x[a], g[a], lo[a], hi[a], scale[a])
            if method == "spg":
                longest = max_step / np.maximum(residual[a], 1e-300)
                alpha[a] = np.where(sy > 0, np.minimum(ss / np.where(sy > 0, sy, 1.0), longest), longest)
            else:
                # the secant pair of the free subspace: a binding coordinate did not move (s_i = 0),
                # and its gradient change would only inflate B (and the first rescaling yᵀy/sᵀy)
                y_f = np.where(held[a], 0.0, y_u)
                hess[a] = _bfgs_update(hess[a], s_u, y_f, first[a])
            first[a] = False
            done = a.copy()
            done[a] = residual[a] <= tol
            status[done] = "converged"
            cap_hit = a & ~done & (steps >= max_steps)
            status[cap_hit] = "max_steps"
            direction(a & ~done & ~cap_hit)

        # rejected: shrink λ (safeguarded quadratic interpolation; 0.1 for a diverged trial)
        if np.any(reject):
            r = reject
            rejected[r] += 1
            backtracks[r] += 1
            l0, phi0 = lam[r], u_val[r]
            dphi = slope[r] / l0  # the arc's mean slope per unit λ
            curv = (u_t[r] - phi0 - dphi * l0) / (l0 * l0)  # < 0 for a rejected, finite trial
            with np.errstate(invalid="ignore", divide="ignore"):
                l_q = np.where(np.isfinite(curv) & (curv < 0) & (dphi > 0),
                               -dphi / (2.0 * np.where(curv < 0, curv, -1.0)), 0.0)
            lam[r] = np.where(finite[r], np.clip(l_q, 0.1 * l0, 0.5 * l0), 0.1 * l0)
            short = np.max(np.abs(lam[r, None] * pdir[r]), axis=-1) < MIN_STEP
            # the next trial's first-order gain below the reward's rounding: not resolved any more
            unresolved = finite[r] & (slope[r] * lam[r] / l0 <= resolution * np.abs(phi0))
            fail = r.copy()
            fail[r] = (backtracks[r] > max_backtracks) | short | unresolved
            # a quasi-Newton direction that failed: one more try along the gradient
            retry = fail & ~fresh
            if np.any(retry):
                sub = np.flatnonzero(retry)
                reset(sub)
                cap_length(sub)
                lam[sub] = 1.0
                backtracks[sub] = 0
            status[fail & fresh & ~retry] = "line_search"
        running = status == ""
        if on_call is not None:
            on_call(calls, int(np.sum(running)))

    converged = residual <= tol
    am, _, fm = _masks(noa)
    at_cap = (x >= hi) & am
    d_cap = np.sum(np.where(at_cap, g, 0.0), axis=-1)
    f_idx = np.flatnonzero(fm)[0]
    d_top = np.where(x[:, f_idx] >= fmax, g[:, f_idx], 0.0)
    d_bottom = np.where(x[:, f_idx] <= fmin, g[:, f_idx], 0.0)
    return RefineResult(
        start_reward=start_reward, reward=u_val, gaits=_gait(x, wrap=True), start_gaits=_gait(np.clip(x0, lo, hi)),
        grad=_gait(g), steps=steps, rejected=rejected, swims=swims, swims_total=int(batch * calls), calls=calls,
        residual=residual, tol=tol, converged=converged, status=status.astype(str), projected=projected,
        active=active_bounds(x, lo, hi), d_speed_d_cap=d_cap, d_speed_d_band_top=d_top,
        d_speed_d_band_bottom=d_bottom, amplitude_max=cap, frequency_min=fmin, frequency_max=fmax, method=method,
        gradient=gradient)


def _bfgs_update(hess, s, y, first):
    """Damped BFGS update (Powell; Nocedal & Wright Procedure 18.2) of B (n, D, D) ≈ −∇²U with
    steps s (n, D) and y (n, D) of −U, all scaled; ``first`` (n,): rescale B to yᵀy/sᵀy · I first
    (N&W Eq. 6.20) where sᵀy > 0.  B stays symmetric positive definite."""
    sy = np.sum(s * y, axis=-1)
    yy = np.sum(y * y, axis=-1)
    eye = np.eye(hess.shape[-1])
    rescale = first & (sy > 0)
    hess = np.where(rescale[:, None, None], eye * (yy / np.where(sy > 0, sy, 1.0))[:, None, None], hess)
    bs = np.einsum("nij,nj->ni", hess, s)
    sbs = np.sum(s * bs, axis=-1)
    theta = np.where(sy >= 0.2 * sbs, 1.0, 0.8 * sbs / np.where(sbs - sy != 0, sbs - sy, 1.0))
    r = theta[:, None] * y + (1.0 - theta)[:, None] * bs
    sr = np.sum(s * r, axis=-1)
    ok = (sbs > 1e-300) & (sr > 1e-300)
    upd = hess - np.einsum("ni,nj->nij", bs, bs) / np.where(ok, sbs, 1.0)[:, None, None] + \
        np.einsum("ni,nj->nij", r, r) / np.where(ok, sr, 1.0)[:, None, None]
    upd = 0.5 * (upd + np.swapaxes(upd, -1, -2))
    return np.where(ok[:, None, None], upd, hess)


def _float(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None  # JSON has no NaN / inf


def refine_record(result: RefineResult, index: int = 0) -> dict[str, Any]:
    """Search ``index`` of ``result`` as a JSON-ready dict (plain floats, ints, strings, lists; NaN
    written as None): the refined and the start gait in :func:`~mubot_jax.physics.gait.gait_to_dict`'s
    schema, rewards (m/s), the certificate (residual, tol, converged, status), the budget (steps,
    rejected trials, swims), the box, the active bounds and their multipliers."""
    n = len(result)
    if not (isinstance(index, (int, np.integer)) and not isinstance(index, bool) and -n <= index < n):
        raise ValueError(f"index must be an integer in [0, {n}), got {index!r}")
    pick = lambda gait: Gait(*(np.asarray(leaf)[index] for leaf in  # noqa: E731
                               (gait.amplitude, gait.phase, gait.frequency)))
    grad = pick(result.grad)
    return {
        "gait": gait_to_dict(pick(result.gaits)),
        "start_gait": gait_to_dict(pick(result.start_gaits)),
        "start_reward_m_s": _float(result.start_reward[index]),
        "reward_m_s": _float(result.reward[index]),
        "steps": int(result.steps[index]),
        "rejected_trials": int(result.rejected[index]),
        "swims": int(result.swims[index]),
        "residual": _float(result.residual[index]),
        "tol": float(result.tol),
        "method": result.method,
        "gradient": result.gradient,
        "converged": bool(result.converged[index]),
        "status": str(result.status[index]),
        "projected_start": bool(result.projected[index]),
        "amplitude_max_V": float(result.amplitude_max[index]),
        "frequency_band_Hz": [float(result.frequency_min[index]), float(result.frequency_max[index])],
        "active_bounds": list(result.active[index]),
        "d_speed_d_cap_m_s_per_V": _float(result.d_speed_d_cap[index]),
        "d_speed_d_band_top_m_s_per_Hz": _float(result.d_speed_d_band_top[index]),
        "d_speed_d_band_bottom_m_s_per_Hz": _float(result.d_speed_d_band_bottom[index]),
        "grad": {"amplitude_m_s_per_V": [_float(v) for v in grad.amplitude],
                 "phase_m_s_per_cycle": [_float(v) for v in grad.phase],
                 "frequency_m_s_per_Hz": _float(grad.frequency)},
    }
