"""The static description of one μBot and its fluid: geometry, inertia, springs, actuators, fluid.

Everything here is fixed during a swim.  The evolving quantities (:class:`~mubot_jax.physics.rollout.State`)
live in :mod:`mubot_jax.physics.rollout`.  The paper's Table I presets and :func:`make_model` (which
builds a model from them) belong to the study protocol, :mod:`mubot_jax.study.cases`.

Units: SI throughout (m, kg, s, N, V, A, Ω) unless a name says otherwise (``*_nmm`` = N·mm).

Link numbering (see ``docs/model.md``)::

    link 0            head segment                (segment geometry)
    links 1..NoA-1    body segments               (segment geometry)
    link NoA          peduncle segment            (segment geometry)
    link NoA+1        caudal fin                  (rigid plate)
    joint j, j=1..NoA+1, connects link j-1 (anterior) to link j (posterior).
    joints 1..NoA are actuated (Eq. 1) with a parallel spring; joint NoA+1 (fin) is a passive spring.

A :class:`Model` is an immutable pytree: ``noa``, ``n_quad`` and ``pressure_planes`` are static
(they set array shapes, the unrolled link loop and which terms it holds); every other field is a differentiable leaf, so ``jax.grad`` w.r.t.
``ca``, ``cp``, ``joint_stiffness`` or ``resistance`` works and models can be vmapped over a grid.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..defaults import (COIL_RESISTANCE, DEFAULT_PRESSURE_PLANES, FIN_STIFFNESS_RATIO, PAPER_AR,
                        PAPER_CD, PAPER_CF, PRESSURE_PLANES)

# --- Paper constants (Sec. II-A, Table I, Sec. III) --------------------------------------------
SEGMENT_DEPTH = 13.7e-3  # m, nominal body depth h (Sec. II-A)
SEGMENT_WIDTH = 7.0e-3  # m, nominal body width (Sec. II-A)
FIN_THICKNESS = 0.97e-3  # m, caudal-fin plate thickness (Sec. II-A)
TORQUE_CONSTANT = 1.26e-3  # N·m/A  (k_T = 1.26 N·mm/A, Eq. 1)
BACK_EMF_CONSTANT = 1.26e-3  # V·s  (k_EMF = 1.26 mV·s, Eq. 1)

# --- Values the paper does not give: named, and argued in docs/parameters.md ------------------
WATER_DENSITY = 1000.0  # kg/m³; the paper's "1.0 kg/m³" must be water's with neutral buoyancy
FIN_LENGTH = 30.0e-3  # m; from 13.3 cm/s <-> 0.60 BL/s at NoA=6 (BL ≈ 22.2 cm, 7 × 27.4 mm + fin)

# --- The study's fixed design and resistive coefficients (Sec. III); the Model's defaults -----
# (PAPER_AR, PAPER_CF, PAPER_CD, COIL_RESISTANCE and FIN_STIFFNESS_RATIO are defined in
# mubot_jax.defaults, importable without JAX for the CLI, and re-exported here)

# --- Where the boundary pressure of Eq. 5 acts (docs/model.md §3.2.1) --------------------------
#: ``Model.pressure_planes``: which AMV planes carry Eq. 5's C_p term.  ``"every_plane"``: both planes
#: of every link, as Eq. 5 is written (the head's anterior, nose, plane included); ``"no_nose"``: every
#: plane but the head's anterior one; ``"trailing_edge"``: only the chain's last plane, the caudal
#: fin's trailing edge — Lighthill's end term, what slender-body theory gives for the chain.
# (PRESSURE_PLANES and DEFAULT_PRESSURE_PLANES: mubot_jax.defaults)

def _static(**kw: Any) -> Any:
    return dataclasses.field(metadata={"static": True}, **kw)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """One μBot in one fluid.  Dimensional, SI.  Build it with :func:`make_model`.

    Attributes:
      noa: number of actuators NoA ≥ 1 (static).  The chain has NoA+2 links, NoA+1 joints.
      n_quad: Gauss–Legendre points for the drag integral of Eq. 7 on each link (static; default
        4); 0 integrates it exactly (docs/model.md §3.3).
      pressure_planes: which AMV planes carry the boundary pressure of Eq. 5 (static; one of
        :data:`PRESSURE_PLANES`, default :data:`DEFAULT_PRESSURE_PLANES`; docs/model.md §3.2.1).
      segment_length: l, m (head, body and peduncle segments).  AR = l / segment_depth.
      segment_depth: h, m (vertical extent of the elliptic cross-section; sets m̄ by Eq. 6).
      segment_width: m (horizontal extent of the elliptic cross-section).
      fin_length: m (rigid plate, chord along the body axis).
      fin_depth: m (plate height; the paper says "the same body depth").
      fin_thickness: m.
      body_density: kg/m³ (uniform; neutral buoyancy means = fluid_density).
      fluid_density: ρ_f, kg/m³.
      ca: added-mass coefficient C_a (Eq. 6).
      cp: pressure-force correction C_p (Eq. 5).
      cf: friction coefficient C_f (Eq. 7).
      cd: drag coefficient C_d (Eq. 7).
      joint_stiffness: K̃_b, N·m/rad, body-joint spring stiffness (Eq. 11).  (Table I's *normalised*
        stiffness K̂_b, N·mm/rad, is what ``make_model(stiffness=…)`` takes; see
        :attr:`normalized_stiffness_nmm`.)
      fin_stiffness_ratio: Γ(N+1) of Eq. 12 (fin joint stiffness = ratio × K̃_b).
      torque_constant: k_T, N·m/A (Eq. 1).
      back_emf_constant: k_EMF, V·s (Eq. 1); 0 switches back-EMF off.
      resistance: coil resistance R, Ω (Eq. 1).
    """

    noa: int = _static()
    n_quad: int = _static(default=4)
    pressure_planes: str = _static(default=DEFAULT_PRESSURE_PLANES)
    segment_length: Any = PAPER_AR * SEGMENT_DEPTH
    segment_depth: Any = SEGMENT_DEPTH
    segment_width: Any = SEGMENT_WIDTH
    fin_length: Any = FIN_LENGTH
    fin_depth: Any = SEGMENT_DEPTH
    fin_thickness: Any = FIN_THICKNESS
    body_density: Any = WATER_DENSITY
    fluid_density: Any = WATER_DENSITY
    ca: Any = 1.0
    cp: Any = 1.0
    cf: Any = PAPER_CF
    cd: Any = PAPER_CD
    joint_stiffness: Any = 1.0e-3
    fin_stiffness_ratio: Any = FIN_STIFFNESS_RATIO
    torque_constant: Any = TORQUE_CONSTANT
    back_emf_constant: Any = BACK_EMF_CONSTANT
    resistance: Any = COIL_RESISTANCE

    # ---- derived quantities (cheap, pure; safe inside jit) ------------------------------------
    @property
    def n_links(self) -> int:
        """NoA + 2 (head, NoA−1 body segments, peduncle, fin)."""
        return self.noa + 2

    @property
    def n_joints(self) -> int:
        """NoA + 1 (NoA actuated + the passive fin joint)."""
        return self.noa + 1

    @property
    def aspect_ratio(self) -> Any:
        """AR = l / h (Eq. 10)."""
        return self.segment_length / self.segment_depth

    @property
    def normalized_stiffness_nmm(self) -> Any:
        """K̂_b = K̃_b / AR⁴ in N·mm/rad (Eq. 13 as written, Table I units).  The study's other
        readings of Eq. 13: :func:`mubot_jax.study.cases.k_hat_nmm`."""
        return self.joint_stiffness * 1e3 / self.aspect_ratio**4

    @property
    def body_length(self) -> Any:
        """BL = (NoA+1) segments + fin, m (used for BL/s)."""
        return (self.noa + 1) * self.segment_length + self.fin_length

    def with_(self, **changes: Any) -> "Model":
        """A copy with fields replaced (validated again)."""
        return validate(dataclasses.replace(self, **changes))


_POSITIVE = (  # depth before length: make_model derives the length from the depth
    "segment_depth",
    "segment_length",
    "segment_width",
    "fin_length",
    "fin_depth",
    "fin_thickness",
    "body_density",
    "fluid_density",
    "resistance",
    "torque_constant",
)
_NONNEGATIVE = ("ca", "cp", "cf", "cd", "joint_stiffness", "fin_stiffness_ratio", "back_emf_constant")


def validate(model: Model) -> Model:
    """Check a concrete model; raise ``ValueError`` naming the field and value.  Returns it.

    Traced values (inside jit/vmap/grad) are not checked: validation happens at construction.
    """
    if not isinstance(model.noa, (int, np.integer)) or isinstance(model.noa, bool) or model.noa < 1:
        raise ValueError(f"noa must be an integer >= 1, got {model.noa!r}")
    if not isinstance(model.n_quad, (int, np.integer)) or model.n_quad < 0:
        raise ValueError(f"n_quad must be an integer >= 0 (0 = exact drag integral), got {model.n_quad!r}")
    if model.pressure_planes not in PRESSURE_PLANES:
        raise ValueError(f"pressure_planes must be one of {', '.join(PRESSURE_PLANES)}, got {model.pressure_planes!r}")
    for name in _POSITIVE + _NONNEGATIVE:
        value = getattr(model, name)
        if isinstance(value, jax.core.Tracer):
            continue
        arr = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite, got {value!r}")
        if name in _POSITIVE and not np.all(arr > 0):
            raise ValueError(f"{name} must be > 0, got {value!r}")
        if name in _NONNEGATIVE and not np.all(arr >= 0):
            raise ValueError(f"{name} must be >= 0, got {value!r}")
    return model


def model_to_dict(model: Model) -> dict:
    """Every field of one swimmer's model, as JSON numbers and strings: what a results file records
    so that :func:`model_from_dict` rebuilds exactly this robot (co-designed fields included).
    ``ValueError`` for a batch of models (a leaf that is not a scalar)."""
    record = {}
    for field in dataclasses.fields(model):
        value = getattr(model, field.name)
        if field.metadata.get("static"):
            record[field.name] = value if isinstance(value, str) else int(value)
            continue
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != ():
            raise ValueError(f"model_to_dict records one swimmer; {field.name} has shape {arr.shape}")
        record[field.name] = float(arr)
    return record


def model_from_dict(record: dict) -> Model:
    """The :class:`Model` of :func:`model_to_dict`'s record, validated; ``ValueError`` naming an
    unknown field or a value that is not a number (a missing field takes the dataclass default)."""
    if not isinstance(record, dict):
        raise ValueError(f"a model record is a JSON object of Model fields, got {type(record).__name__}")
    fields = {f.name: f for f in dataclasses.fields(Model)}
    unknown = sorted(set(record) - set(fields))
    if unknown:
        raise ValueError(f"a model record has unknown field(s): {', '.join(unknown)}")
    values = {}
    for name, value in record.items():
        if name == "pressure_planes":
            values[name] = value  # validate() names the choices
        elif fields[name].metadata.get("static"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"model field {name} must be an integer, got {value!r}")
            values[name] = value
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"model field {name} must be a number, got {value!r}")
            values[name] = float(value)
    if "noa" not in values:
        raise ValueError("a model record needs noa")
    return validate(Model(**values))


def pressure_plane_weights(pressure_planes: str, n_links: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Weights (anterior, posterior) of Eq. 5's pressure on each link's two AMV planes, 0 or 1.

    Returns two tuples of length ``n_links`` (head … fin); see :data:`PRESSURE_PLANES`.  Static
    Python numbers: they decide which terms the hot step holds, never a traced branch.
    """
    if pressure_planes not in PRESSURE_PLANES:
        raise ValueError(f"pressure_planes must be one of {', '.join(PRESSURE_PLANES)}, got {pressure_planes!r}")
    if pressure_planes == "every_plane":
        return (1.0,) * n_links, (1.0,) * n_links
    if pressure_planes == "no_nose":
        return (0.0,) + (1.0,) * (n_links - 1), (1.0,) * n_links
    return (0.0,) * n_links, (0.0,) * (n_links - 1) + (1.0,)  # trailing_edge


# ---- per-link constants used by the dynamics ---------------------------------------------------


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LinkConstants:
    """Per-link scalars derived from a :class:`Model`; tuples of length NoA+2 (Python tuples of
    scalars so that the hot step never indexes a stacked array).  A pytree: every field is data
    but the pressure-plane weights, which are static (they select terms, docs/model.md §3.2.1).

    All quantities are in the link frame at the link's anterior point p (see docs/model.md):
      length: L (m).
      inertia_w: I_ωω = I_c + m L²/4 + m̄ L³/3   (rigid about p + Lighthill added mass, Eq. 5–6).
      inertia_wy: I_ωy = m L/2 + m̄ L²/2          (ω–lateral coupling).
      mass_x: m (no longitudinal added mass in slender-body theory).
      mass_y: m + m̄ L (lateral: rigid + added).
      added_mass: m̄ L (kg), the lateral added mass of the link alone.
      added_w, added_wy: m̄ L³/3, m̄ L²/2: the other entries of the added-mass matrix M_a.
      mbar: m̄ = C_a π h²ρ_f/4 (kg/m, Eq. 6).
      pressure: ½ C_p m̄ (kg/m), coefficient of the boundary pressure force (Eq. 5).
      pressure_anterior, pressure_posterior: static weights (0 or 1) of that force on the link's
        anterior and posterior AMV plane (:func:`pressure_plane_weights`, ``Model.pressure_planes``).
      friction: ½ ρ_f C_f P L (kg/m), coefficient of |u|u (Eq. 7).
      drag: ½ ρ_f C_d h (kg/m²), coefficient of ∫|w|w ds (Eq. 7).
      quad_s: Gauss–Legendre abscissae along the link, s ∈ (0, L) (m).
      quad_w: their weights (m).
      mass, com: rigid mass (kg) and centre-of-mass offset along the axis (m), for diagnostics.
      inertia_com: rigid rotational inertia about the centre of mass (kg m²).
    """

    length: tuple
    inertia_w: tuple
    inertia_wy: tuple
    mass_x: tuple
    mass_y: tuple
    added_mass: tuple
    added_w: tuple
    added_wy: tuple
    mbar: tuple
    pressure: tuple
    pressure_anterior: tuple = _static()
    pressure_posterior: tuple = _static()
    friction: tuple
    drag: tuple
    quad_s: tuple
    quad_w: tuple
    mass: tuple
    com: tuple
    inertia_com: tuple


def link_constants(model: Model) -> LinkConstants:
    """Derive :class:`LinkConstants` (traceable: works on traced model leaves)."""
    nodes, weights = np.polynomial.legendre.leggauss(model.n_quad) if model.n_quad else ((), ())
    rho_b, rho_f = model.body_density, model.fluid_density

    def link(length, depth, width_or_thickness, is_fin):
        if is_fin:
            mass = rho_b * length * depth * width_or_thickness  # rectangular plate
            i_com = mass * (length**2 + width_or_thickness**2) / 12.0
            # Plate perimeter 2(h + t) (docs/parameters.md: the perimeter P_j of Eq. 7 is not given).
            perimeter = 2.0 * (depth + width_or_thickness)
        else:
            mass = rho_b * math.pi / 4.0 * depth * width_or_thickness * length  # elliptic cylinder
            i_com = mass * (length**2 / 12.0 + width_or_thickness**2 / 16.0)
            perimeter = ellipse_perimeter(depth / 2.0, width_or_thickness / 2.0)
        mbar = model.ca * math.pi / 4.0 * depth**2 * rho_f  # Eq. 6
        return dict(
            length=length,
            inertia_w=i_com + mass * length**2 / 4.0 + mbar * length**3 / 3.0,
            inertia_wy=mass * length / 2.0 + mbar * length**2 / 2.0,
            mass_x=mass,
            mass_y=mass + mbar * length,
            added_mass=mbar * length,
            added_w=mbar * length**3 / 3.0,
            added_wy=mbar * length**2 / 2.0,
            mbar=mbar,
            pressure=0.5 * model.cp * mbar,
            friction=0.5 * rho_f * model.cf * perimeter * length,
            drag=0.5 * rho_f * model.cd * depth,
            quad_s=tuple(0.5 * length * (1.0 + x) for x in nodes),
            quad_w=tuple(0.5 * length * w for w in weights),
            mass=mass,
            com=0.5 * length,
            inertia_com=i_com,
        )

    seg = link(model.segment_length, model.segment_depth, model.segment_width, False)
    fin = link(model.fin_length, model.fin_depth, model.fin_thickness, True)
    links = [seg] * (model.noa + 1) + [fin]
    anterior, posterior = pressure_plane_weights(model.pressure_planes, len(links))
    return LinkConstants(**{k: tuple(d[k] for d in links) for k in seg},
                         pressure_anterior=anterior, pressure_posterior=posterior)


def ellipse_perimeter(a, b):
    """Ramanujan's second approximation of the perimeter of an ellipse with semi-axes a, b (m).

    The segment perimeter P_j of Eq. 7 (relative error < 1e-9 for our 2:1 ellipse).  Traceable.
    """
    hh = ((a - b) / (a + b)) ** 2
    return math.pi * (a + b) * (1.0 + 3.0 * hh / (10.0 + jnp.sqrt(4.0 - 3.0 * hh)))


def joint_stiffnesses(model: Model) -> tuple:
    """K_b^j for j = 1..NoA+1 (Eq. 11–12): K̃_b on body joints, Γ·K̃_b on the fin joint."""
    return (model.joint_stiffness,) * model.noa + (model.fin_stiffness_ratio * model.joint_stiffness,)


def stack_models(models) -> Model:
    """Stack models that share NoA, n_quad and pressure_planes (the static fields) into one model
    with length-B leaves.

    The result feeds :func:`mubot_jax.physics.rollout.batch_rewards` (one model per rollout), e.g. every
    case × repeat × rollout of one NoA in the sweep.  A field equal in every model stays a scalar
    (unbatched: one traced value shared by the batch, and the per-link constants derived from it
    are computed once per call instead of once per rollout), while a field that differs becomes a
    length-B vector.
    """
    models = list(models)
    if not models:
        raise ValueError("stack_models needs at least one model")
    static = {(m.noa, m.n_quad, m.pressure_planes) for m in models}
    if len(static) != 1:
        raise ValueError(f"models to stack must share noa, n_quad and pressure_planes, got {sorted(static)}")

    def stack(*xs):
        arrays = [np.asarray(x, dtype=float) for x in xs]
        if all(a.ndim == 0 for a in arrays) and all(a == arrays[0] for a in arrays):
            return xs[0]
        return np.stack([np.broadcast_to(a, arrays[0].shape) for a in arrays])

    return jax.tree_util.tree_map(stack, *models)
