"""A MuJoCo model of the same μBot chain: the cross-check and performance peer (docs/peers.md).

Optional dependency: ``mujoco`` (``pip install 'mubot-jax[peers]'``).  It is imported inside the
functions that need it, so ``import mubot_jax`` never requires it.

The MJCF reproduces the chain of :mod:`mubot_jax.physics.model` exactly: the same links, rigid masses,
centres of mass and planar inertias about the centres of mass, the torsion springs of Eq. 11–12 as
joint ``stiffness``, the back-EMF term of Eq. 1 as joint ``damping`` (k_T k_EMF / R, exact: it is
linear in φ̇), the coil torque (k_T/R)·E_j(t) as a ``motor`` on each of the NoA actuated joints,
zero gravity, no contacts, and MuJoCo's RK4 at the chosen dt.  What it cannot reproduce is our
fluid: ``fluid="ellipsoid"`` switches on MuJoCo's own ellipsoid model (a different force law, and
without the added-mass acceleration term, docs/peers.md), so only ``fluid="vacuum"`` is comparable
number for number.

Frames.  Every MuJoCo body is link i with its origin at the link's anterior point p_i and its
local +x axis pointing **head-ward**, −e_i; the link extends along local −x.  The head body
carries a planar floating base: slide x, slide y (world axes: they come first, before any
rotation), then a hinge about z through the body origin — the head's anterior tip.  Its angle is
ψ, because the head's local +x is (cos ψ, sin ψ) = −e_0.  Each child body sits at (−L_{i−1}, 0, 0)
in its parent and rotates by φ_i about z through that point, since rotating −e by φ rotates e by
φ.  Hence MuJoCo's ``qpos`` is exactly our q = (x, y, ψ, φ_1 … φ_{NoA+1}) and ``qvel`` exactly q̇
(:func:`to_mujoco`, :func:`from_mujoco`); ``tests/test_mujoco_peer.py`` checks the mass matrix and
trajectories.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

from .model import Model, joint_stiffnesses, link_constants

FLUIDS = ("vacuum", "ellipsoid")
INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def require_mujoco():
    """Import and return ``mujoco``; a clear ImportError if the optional dependency is missing."""
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "mubot_jax.physics.mujoco_peer needs the optional dependency 'mujoco' "
            "(pip install 'mubot-jax[peers]' or pip install mujoco)"
        ) from exc
    return mujoco


def _scalar(name: str, value: Any) -> float:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 0:
        raise ValueError(f"the MuJoCo peer needs one model: field {name} has shape {arr.shape}")
    return float(arr)


def link_inertials(model: Model) -> list[dict]:
    """Per link (head … fin): name, length, mass, COM offset along the link and the diagonal
    inertia about the COM in the link frame (x along the link, y lateral, z up), SI.

    The z entry is our rigid planar inertia (``link_constants(model).inertia_com``).  The x and y
    entries do not act in planar motion; they are the solid's own (elliptic cylinder: m(w²+h²)/16
    and m(L²/12 + h²/16); plate: m(t²+h²)/12 and m(L²+h²)/12), which satisfy MuJoCo's triangle
    inequalities.
    """
    lc = link_constants(model)
    n = model.n_links
    out = []
    for i in range(n):
        is_fin = i == n - 1
        length = _scalar("length", lc.length[i])
        mass = _scalar("mass", lc.mass[i])
        izz = _scalar("inertia_com", lc.inertia_com[i])
        if is_fin:
            h, t = _scalar("fin_depth", model.fin_depth), _scalar("fin_thickness", model.fin_thickness)
            ixx, iyy = mass * (t * t + h * h) / 12.0, mass * (length * length + h * h) / 12.0
            half = (0.5 * length, 0.5 * t, 0.5 * h)
        else:
            h, w = _scalar("segment_depth", model.segment_depth), _scalar("segment_width", model.segment_width)
            ixx, iyy = mass * (w * w + h * h) / 16.0, mass * (length * length / 12.0 + h * h / 16.0)
            half = (0.5 * length, 0.5 * w, 0.5 * h)
        name = "head" if i == 0 else ("fin" if is_fin else ("peduncle" if i == n - 2 else f"body{i}"))
        out.append(dict(name=name, length=length, mass=mass, com=_scalar("com", lc.com[i]),
                        inertia=(ixx, iyy, izz), half_extent=half, is_fin=is_fin))
    return out


def _f(x: float) -> str:
    return repr(float(x))


def build_mjcf(model: Model, fluid: str = "vacuum", dt: float = 1.0e-3, integrator: str = "RK4",
               fluidcoef: tuple | None = None) -> str:
    """The MJCF (XML string) of ``model``'s chain (see the module docstring for frames).

    Args:
      model: one :class:`~mubot_jax.physics.model.Model` (scalar fields).
      fluid: ``"vacuum"`` (density 0: only the chain, springs, back-EMF damping and motors; this is
        what matches our vacuum model) or ``"ellipsoid"`` (MuJoCo's ellipsoid fluid model on every
        link with the model's fluid density, viscosity 0; segments are ellipsoids with the
        segment's half extents, the fin a box; ``fluidcoef`` the 5 MuJoCo coefficients, default
        MuJoCo's).  Our C_a, C_p, C_f, C_d have no counterpart there.
      dt: time step, s.
      integrator: MuJoCo integrator name (default ``"RK4"``, the same classical RK4 as ours).
    """
    if fluid not in FLUIDS:
        raise ValueError(f"fluid must be one of {', '.join(FLUIDS)}, got {fluid!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    links = link_inertials(model)
    stiff = [_scalar("stiffness", k) for k in joint_stiffnesses(model)]
    emf = _scalar("torque_constant", model.torque_constant) * _scalar("back_emf_constant", model.back_emf_constant) \
        / _scalar("resistance", model.resistance)
    density = _scalar("fluid_density", model.fluid_density) if fluid == "ellipsoid" else 0.0
    if fluidcoef is not None and len(fluidcoef) != 5:
        raise ValueError(f"fluidcoef must have 5 entries, got {fluidcoef!r}")
    fluid_attr = ""
    if fluid == "ellipsoid":
        fluid_attr = ' fluidshape="ellipsoid"'
        if fluidcoef is not None:
            fluid_attr += ' fluidcoef="' + " ".join(_f(c) for c in fluidcoef) + '"'

    lines = [
        f'<mujoco model="mubot_noa{model.noa}_{fluid}">',
        '  <compiler angle="radian" autolimits="true"/>',
        (f'  <option timestep="{_f(dt)}" integrator="{integrator}" gravity="0 0 0" '
         f'density="{_f(density)}" viscosity="0">'),
        '    <flag contact="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    indent = "    "
    for i, link in enumerate(links):
        if i == 0:
            lines.append(f'{indent}<body name="{link["name"]}" pos="0 0 0">')
            lines.append(f'{indent}  <joint name="x" type="slide" axis="1 0 0"/>')
            lines.append(f'{indent}  <joint name="y" type="slide" axis="0 1 0"/>')
            lines.append(f'{indent}  <joint name="psi" type="hinge" axis="0 0 1"/>')
        else:
            lines.append(f'{indent}<body name="{link["name"]}" pos="{_f(-links[i - 1]["length"])} 0 0">')
            damping = emf if i <= model.noa else 0.0  # the fin joint has no coil
            lines.append(f'{indent}  <joint name="phi{i}" type="hinge" axis="0 0 1" '
                         f'stiffness="{_f(stiff[i - 1])}" damping="{_f(damping)}" armature="0"/>')
        ixx, iyy, izz = link["inertia"]
        lines.append(f'{indent}  <inertial pos="{_f(-link["com"])} 0 0" mass="{_f(link["mass"])}" '
                     f'diaginertia="{_f(ixx)} {_f(iyy)} {_f(izz)}"/>')
        gtype = "box" if link["is_fin"] else "ellipsoid"
        size = " ".join(_f(s) for s in link["half_extent"])
        lines.append(f'{indent}  <geom name="{link["name"]}_geom" type="{gtype}" size="{size}" '
                     f'pos="{_f(-0.5 * link["length"])} 0 0" contype="0" conaffinity="0" group="1"{fluid_attr}/>')
        indent += "  "
    for i in range(len(links) - 1, -1, -1):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for j in range(1, model.noa + 1):
        lines.append(f'    <motor name="coil{j}" joint="phi{j}" gear="1"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def build_mujoco(model: Model, fluid: str = "vacuum", dt: float = 1.0e-3, integrator: str = "RK4",
                 fluidcoef: tuple | None = None):
    """Compile :func:`build_mjcf` into a ``mujoco.MjModel``."""
    mujoco = require_mujoco()
    return mujoco.MjModel.from_xml_string(build_mjcf(model, fluid, dt, integrator, fluidcoef))


# ---- state and controls --------------------------------------------------------------------------


def to_mujoco(q, qd):
    """Our (q, q̇) → MuJoCo (qpos, qvel): the identity map (module docstring), as float64 copies."""
    qpos = np.array(q, dtype=np.float64)
    qvel = np.array(qd, dtype=np.float64)
    if qpos.shape != qvel.shape:
        raise ValueError(f"q and qd must have the same shape, got {qpos.shape} and {qvel.shape}")
    return qpos, qvel


def from_mujoco(qpos, qvel):
    """MuJoCo (qpos, qvel) → our :class:`~mubot_jax.physics.rollout.State` (the identity map)."""
    from .rollout import State

    q, qd = to_mujoco(qpos, qvel)
    return State(q=q, qd=qd)


def set_state(mjmodel, data, q, qd, time: float = 0.0) -> None:
    """Put our state into ``data`` (qpos, qvel, time; controls zeroed) and run ``mj_forward``."""
    mujoco = require_mujoco()
    qpos, qvel = to_mujoco(q, qd)
    if qpos.shape != (mjmodel.nq,):
        raise ValueError(f"state has {qpos.shape[-1]} coordinates, the MuJoCo model {mjmodel.nq}")
    mujoco.mj_resetData(mjmodel, data)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    data.time = time
    mujoco.mj_forward(mjmodel, data)


def initial_states(mjmodel, q, qd, time: float = 0.0):
    """``mujoco.rollout`` initial states (B, nstate) (mjSTATE_FULLPHYSICS) from q, q̇ of shape
    (NoA+4,) or (B, NoA+4)."""
    mujoco = require_mujoco()
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    qd = np.atleast_2d(np.asarray(qd, dtype=np.float64))
    q, qd = np.broadcast_arrays(q, qd)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    out = np.empty((q.shape[0], mujoco.mj_stateSize(mjmodel, spec)))
    data = mujoco.MjData(mjmodel)
    for b in range(q.shape[0]):
        set_state(mjmodel, data, q[b], qd[b], time)
        mujoco.mj_getState(mjmodel, data, out[b], spec)
    return out


def actuator_torques(model: Model, gait, t):
    """The coil torques at zero joint rate, (k_T/R)·E_j(t) (Eq. 1, 14), N·m, float64 NumPy.

    ``gait`` may be batched (leading axes B); ``t`` a scalar or an array of times.  Returns shape
    ``t.shape + (B…, NoA)`` for array ``t`` (times first), i.e. (T, B, NoA) or (T, NoA).
    """
    gain = _scalar("torque_constant", model.torque_constant) / _scalar("resistance", model.resistance)
    amp = np.asarray(gait.amplitude, dtype=np.float64)
    phase = np.array(gait.phase, dtype=np.float64)
    phase[..., 0] = 0.0  # Ψ_1 = 0 (Eq. 14)
    freq = np.asarray(gait.frequency, dtype=np.float64)[..., None]
    t = np.asarray(t, dtype=np.float64)
    tt = t.reshape(t.shape + (1,) * freq.ndim)
    return gain * amp * np.sin(2.0 * np.pi * (freq * tt + phase))


def step_controls(model: Model, gait, n_steps: int, dt: float, t0: float = 0.0):
    """Open-loop controls for ``mujoco.rollout``: the torque at the start of each step, held over
    the step (zero-order hold), shape (B, n_steps, NoA) for a batched gait or (n_steps, NoA).

    This is *not* our dynamics, which evaluates E(t) inside each RK4 stage; it is what an
    open-loop ``mujoco.rollout`` can express (the benchmark's workload).  For the exact
    per-stage drive use :func:`per_stage_control`.
    """
    times = t0 + dt * np.arange(n_steps)
    tau = actuator_torques(model, gait, times)  # (T, [B,] NoA)
    return np.ascontiguousarray(np.moveaxis(tau, 0, -2)) if tau.ndim == 3 else tau


@contextlib.contextmanager
def per_stage_control(model: Model, gait):
    """Install ``mjcb_control`` so that every forward evaluation sets ``ctrl`` = (k_T/R)·E(d.time).

    MuJoCo calls the control callback in every ``mj_forward``, i.e. in each of RK4's 4 stages with
    ``d.time`` at that stage's time (docs: "When using the RK integrator, it will be called 4 times
    per step"), so the drive is the same smooth function of time as in our RK4.  One gait (no
    batch).  The previous callback is restored on exit, also on error.  The callback is global
    (process-wide) state: do not combine it with threaded ``mujoco.rollout`` / ``mujoco.batch``.
    """
    mujoco = require_mujoco()
    gain = _scalar("torque_constant", model.torque_constant) / _scalar("resistance", model.resistance)
    amp = np.asarray(gait.amplitude, dtype=np.float64)
    phase = np.array(gait.phase, dtype=np.float64)
    if amp.ndim != 1:
        raise ValueError("per_stage_control takes one gait, not a batch")
    phase[0] = 0.0
    two_pi_f = 2.0 * np.pi * float(np.asarray(gait.frequency))
    two_pi_phase = 2.0 * np.pi * phase
    coef = gain * amp

    def control(m, d):
        d.ctrl[:] = coef * np.sin(two_pi_f * d.time + two_pi_phase)

    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(control)
    try:
        yield control
    finally:
        mujoco.set_mjcb_control(previous)


def simulate_mujoco(model: Model, gait, state, n_steps: int, dt: float = 1.0e-3, fluid: str = "vacuum",
                    integrator: str = "RK4"):
    """One swim in MuJoCo with the exact per-stage drive.  Returns (t, q, qd): (n_steps+1,) and
    (n_steps+1, NoA+4) arrays, including the initial state.  ``gait=None`` means no drive."""
    mujoco = require_mujoco()
    m = build_mujoco(model, fluid, dt, integrator)
    d = mujoco.MjData(m)
    set_state(m, d, state.q, state.qd)
    t = np.empty(n_steps + 1)
    q = np.empty((n_steps + 1, m.nq))
    qd = np.empty((n_steps + 1, m.nv))
    t[0], q[0], qd[0] = d.time, d.qpos, d.qvel
    cm = contextlib.nullcontext() if gait is None else per_stage_control(model, gait)
    with cm:
        for k in range(1, n_steps + 1):
            mujoco.mj_step(m, d)
            t[k], q[k], qd[k] = d.time, d.qpos, d.qvel
    return t, q, qd
