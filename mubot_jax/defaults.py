"""The package's user-facing defaults as plain numbers and names, importable without JAX.

Why a module of its own: the command line parses and checks its arguments — and prints ``--help``
with every default — before JAX is imported (a mistyped flag is answered in a fraction of a second,
not after the seconds JAX takes to load).  So the defaults a command shows cannot live only in
modules that import JAX.  Each value is defined here once and the module that owns it imports it
from here (``physics.model``, ``physics.swim``, ``optimise.ephe``, ``optimise.gait_space``,
``optimise.gradient_ascent``, ``optimise.policy_search``, ``study.cases``, ``study.sweep``), where
the rest of the package and the documentation keep naming it.

The bottom layer of the package: it imports nothing of it (and nothing but the standard library).
"""

# ---- the model (physics.model; docs/parameters.md) -------------------------------------------
COIL_RESISTANCE = 10.0  # Ω; calibration parameter (docs/parameters.md)
PAPER_AR = 2.0  # segment aspect ratio AR = l/h (Sec. III)
PAPER_CF = 0.06  # friction coefficient C_f (Eq. 7)
PAPER_CD = 2.25  # drag coefficient C_d (Eq. 7)
FIN_STIFFNESS_RATIO = 5.0  # Γ(N+1) of Eq. 12
#: where Eq. 5's boundary pressure acts (docs/model.md §3.2.1; physics.model explains each)
PRESSURE_PLANES = ("trailing_edge", "no_nose", "every_plane")
DEFAULT_PRESSURE_PLANES = "trailing_edge"

# ---- integration (physics.swim.SimOptions; docs/convergence.md) ----------------------------------
DT = 4.0e-3  # s, fixed time step
DURATION = 6.0  # s, swim length (the paper's)
WINDOW = 2.0  # s, reward window at the end of the swim (the paper's)
SAVE_EVERY = 10  # steps between stored samples of a trajectory

# ---- the objective of the optimisers (physics.swim.Objective; docs/model.md §8) ------------------
#: what EPHE and gradient ascent maximise: the paper's speed U, or U with a cost of the mean
#: electrical power P̄_el over the reward window (weighted, or above a budget)
OBJECTIVES = ("speed", "power-weighted", "power-budget")
DEFAULT_OBJECTIVE = "speed"
#: w of "power-weighted" (J = U − w·P̄_el) and the penalty of "power-budget", (m/s)/W.  0.05 makes
#: 1 W of electrical power worth 5 cm/s: the order of the optimised speeds (≈ 10 cm/s) per the order
#: of their powers (≈ 1 W at e_max, R = 10 Ω), so that neither term swamps the other
DEFAULT_POWER_WEIGHT = 0.05
#: P_budget of "power-budget", W (J = U − w·max(0, P̄_el − P_budget)): about half of what NoA 4
#: draws at the cap (Σ e_max²/(2R) = 1.24 W; nearly all of P_el is Joule heat, docs/model.md §8)
DEFAULT_POWER_BUDGET = 0.5
#: w of "power-budget", (m/s)/W: steep, so the budget acts as a soft limit (0.1 W over costs 10 cm/s)
DEFAULT_BUDGET_PENALTY = 1.0
#: the largest power weight the CLI takes, (m/s)/W: at 10, 10 mW would cost 10 cm/s, every gait
#: is best standing still and the front has collapsed long before
MAX_POWER_WEIGHT = 10.0
STANDARD_GRAVITY = 9.80665  #: g, m/s² (cost of transport, docs/model.md §8)
#: ν of water at 20 °C, m²/s: the Reynolds number of the analyses (the model's forces do not use it:
#: Eq. 7's C_f and C_d are constants)
WATER_KINEMATIC_VISCOSITY = 1.0e-6
#: the Strouhal band of cruising fish, cetaceans and efficient robotic swimmers (Taylor, Nudds &
#: Thomas 2003, Nature 425:707), which the analyses report beside each optimum's St
STROUHAL_BAND = (0.2, 0.4)
#: the Pareto front of one case (study.pareto): power weights w, (m/s)/W, and a small EPHE budget
#: per weight (all weights search together, one batched call per update)
PARETO_WEIGHTS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2)
PARETO_UPDATES = 15
PARETO_ROLLOUTS = 20

# ---- gait optimisation (optimise.*; docs/ephe.md, docs/gradients.md) ----------------------------
DEFAULT_ROLLOUTS = 50  #: M, rollouts per EPHE update (paper Sec. III)
DEFAULT_ELITE = 25  #: K, best rollouts used for the update (paper Sec. III)
#: e_max, V: voltage amplitude cap (not in the paper) — the model's one fitted number.  Fitted so
#: that the paper's fastest case (NoA 6 / HM-4 / H) swims at the paper's 13.3 cm/s under the paper's
#: EPHE protocol with each repeat refined to a certified optimum, R = 10 Ω, f in [0.5, 2.5] Hz and
#: the default model (boundary pressure at the trailing edge): ``mubot-jax reproduce``
#: (docs/reproduction.md; trials 2.144 V → 12.81 cm/s and 2.68 V → 14.83 cm/s, interpolated).
#: Fitted on EPHE's final gaits alone, which are not optima, it was 2.49 V (docs/calibration.md).
AMPLITUDE_MAX = 2.27
#: how far from the paper's values the CLI lets a study vary a model parameter, as a factor either
#: side (explore's grid axes, study.grid.RANGES; calibrate's voltage caps).  Three orders of
#: magnitude leave every study of the model room (the default stiffness study spans a factor 8, the
#: docs' drag study C_d 0.5–4 against the paper's 2.25, the calibration caps 2–5 V) while refusing
#: what no swimmer is: K̂b = 1e30 N·mm/rad or C_d = 1e308 overflow the forces to NaN and a 1 MV cap
#: drives 100 kA through the coil, each found out only after compiling and swimming every rollout
PARAMETER_RANGE_FACTOR = 1000.0
#: the voltage caps e_max the CLI takes where a study varies the cap (calibrate --grid, explore's
#: cap axis), V: a factor :data:`PARAMETER_RANGE_FACTOR` either side of :data:`AMPLITUDE_MAX`
AMPLITUDE_CAP_RANGE_V = (AMPLITUDE_MAX / PARAMETER_RANGE_FACTOR, AMPLITUDE_MAX * PARAMETER_RANGE_FACTOR)
FREQUENCY_MIN = 0.5  #: f_min, Hz (not in the paper; calibration choice, docs/calibration.md)
FREQUENCY_MAX = 2.5  #: f_max, Hz (not in the paper; calibration choice, docs/calibration.md)
SIGMA_FLOOR = 0.01  #: lower bound on EPHE's σ (logit units / cycles) so the search never freezes
DEFAULT_UPDATES = 40  #: EPHE updates per search (paper Sec. III)


def default_elite(rollouts: int) -> int:
    """K for M rollouts when K is not given: the best half, as the paper's 25 of 50 (Sec. III)."""
    return max(1, int(rollouts) // 2)


EPHE_RESTARTS = 1  #: independent searches of optimise.policy_search.optimize_gait_ephe
OPTIMIZERS = ("adam", "sgd", "lion", "adamw", "rmsprop", "adabelief")  #: optax optimisers of gradient ascent
DEFAULT_STEPS = 100  #: gradient steps of optimise.gradient_ascent.optimize_gait
GRAD_RESTARTS = 4  #: restarts (vmapped together) of optimise.gradient_ascent.optimize_gait
DEFAULT_LEARNING_RATE = 0.05  #: in EPHE's unbounded space (logits, cycles); docs/gradients.md
# ---- stiffness–gait co-design (optimise.codesign; docs/codesign.md) ------------------------------
#: the design fields gradient co-design may move, with the unit of their bounds (SI, as on the Model;
#: aspect_ratio is AR = l/h, moved through segment_length = AR·h at fixed depth h)
DESIGN_FIELDS = ("joint_stiffness", "fin_stiffness_ratio", "aspect_ratio", "fin_length")
DESIGN_UNITS = {"joint_stiffness": "N·m/rad (K̃b)", "fin_stiffness_ratio": "— (Γ, Eq. 12)",
                "aspect_ratio": "— (AR = l/h)", "fin_length": "m"}
#: default bounds (lo, hi), all > 0: K̃b 0.25–4 N·mm/rad (K̂b 1/64–1/4 N·mm/rad at AR 2, around
#: Table I's 1/32–1/16), Γ 1–10 around the paper's 5, AR 1–4 around the paper's 2, fin 1–6 cm around 3 cm
DEFAULT_DESIGN_BOUNDS = {"joint_stiffness": (2.5e-4, 4.0e-3), "fin_stiffness_ratio": (1.0, 10.0),
                         "aspect_ratio": (1.0, 4.0), "fin_length": (0.01, 0.06)}
DEFAULT_CODESIGN = ("joint_stiffness", "fin_stiffness_ratio")  #: co-designed when none are named


def parse_design_bound(text) -> tuple:
    """``"name=lo:hi"`` → ``(name, lo, hi)`` with 0 < lo < hi finite and ``name`` in
    :data:`DESIGN_FIELDS`; ``ValueError`` with one line saying what is wrong (the CLI checks
    ``--design-bounds`` with it before JAX loads, the API checks its ``bounds`` the same way)."""
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    if not sep or ":" not in rest:
        raise ValueError(f"expected name=lo:hi, e.g. joint_stiffness=0.00025:0.002, got {text!r}")
    check_design_names((name,))
    lo_text, _, hi_text = rest.partition(":")
    try:
        lo, hi = float(lo_text), float(hi_text)
    except ValueError:
        raise ValueError(f"{name}: bounds must be two numbers lo:hi, got {rest!r}") from None
    return (name, *check_design_interval(name, lo, hi))


def check_design_names(names) -> tuple:
    """The names as a tuple, each in :data:`DESIGN_FIELDS` and none twice; ``ValueError`` otherwise."""
    names = tuple(str(n).strip() for n in names)
    for n in names:
        if n not in DESIGN_FIELDS:
            raise ValueError(f"unknown design field {n!r}; choose from {', '.join(DESIGN_FIELDS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a design field is named twice: {', '.join(names)}")
    if not names:
        raise ValueError(f"name at least one design field of {', '.join(DESIGN_FIELDS)}")
    return names


def design_bound_range(name: str) -> tuple:
    """The interval a co-design bound of ``name`` must lie in: :data:`PARAMETER_RANGE_FACTOR` below
    and above its default bounds (as the grid's axes allow around the paper's values), so that a
    bound orders of magnitude beyond any robot is refused before the gradient compiles."""
    lo, hi = DEFAULT_DESIGN_BOUNDS[name]
    return lo / PARAMETER_RANGE_FACTOR, hi * PARAMETER_RANGE_FACTOR


def check_design_interval(name: str, lo, hi) -> tuple:
    """``(lo, hi)`` as floats, or ``ValueError``: both finite, lo > 0 (the map is logarithmic),
    lo < hi (an empty or inverted interval leaves nothing to design) and both inside
    :func:`design_bound_range`."""
    import math

    if isinstance(lo, bool) or isinstance(hi, bool):
        raise ValueError(f"{name}: bounds must be numbers, got {lo!r}:{hi!r}")
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name}: bounds must be finite, got {lo:g}:{hi:g}")
    if lo <= 0:
        raise ValueError(f"{name}: the lower bound must be > 0 (the design map is logarithmic), got {lo:g}")
    if not lo < hi:
        raise ValueError(f"{name}: the interval {lo:g}:{hi:g} is {'empty' if lo == hi else 'inverted'}; give lo < hi")
    a, b = design_bound_range(name)
    if not (a <= lo and hi <= b):
        unit = "" if DESIGN_UNITS[name].startswith("—") else " " + DESIGN_UNITS[name].split(" (")[0]
        raise ValueError(f"{name}: the bounds {lo:g}:{hi:g} leave the accepted {a:g}..{b:g}{unit} "
                         f"(a factor {PARAMETER_RANGE_FACTOR:g} around the default {DEFAULT_DESIGN_BOUNDS[name][0]:g}:"
                         f"{DEFAULT_DESIGN_BOUNDS[name][1]:g})")
    return lo, hi


#: seeds that give distinct PRNG streams: jax.random.PRNGKey keeps 32 bits of its seed when 64-bit
#: mode is off (the float32 fast path), so 2**32 would repeat seed 0 and -1 seed 2**32 - 1
SEED_MAX = 2**32 - 1


def check_seed(seed) -> int:
    """``seed`` as an int in 0..:data:`SEED_MAX`, or ``ValueError`` saying the range (a seed outside
    it is refused rather than silently aliased to another one)."""
    if isinstance(seed, bool) or not hasattr(seed, "__index__") or not 0 <= int(seed) <= SEED_MAX:
        raise ValueError(f"seed must be an integer in 0..{SEED_MAX} (JAX keeps 32 bits of a seed), got {seed!r}")
    return int(seed)

# ---- the study (study.cases, study.sweep) ----------------------------------------------------
#: readings of Eq. 13 that turn Table I's K̂b into K̃b (study.cases.STIFFNESS_SCALES)
STIFFNESS_SCALE_NAMES = ("ar4", "ar2", "literal")
DEFAULT_STIFFNESS_SCALE = "ar4"
#: the study's orders (do not reorder: the sweep's PRNG keys depend on them)
NOA_ORDER = (2, 4, 6)
STIFFNESS_ORDER = ("H", "M", "L")
HM_ORDER = ("HM-1", "HM-2", "HM-3", "HM-4")
SWEEP_REPEATS = 3  #: independent searches per case (paper Sec. III)
