"""Per-link, per-mechanism forces, energies, momenta and powers of a stored swim.

Recomputed from a :class:`~mubot_jax.physics.rollout.Trajectory` (vmapped over samples) so the hot
rollout step carries no diagnostic work.  All outputs are SI; arrays have a leading time axis T.
Wrenches are given both in link frames (τ about the link's anterior point, f_e tail-ward, f_n
lateral) and as world force vectors.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import dynamics, hydro
from ..xla import jit
from .gait import Gait, voltages
from .model import Model, joint_stiffnesses, link_constants
from .rollout import Trajectory, link_frames

MECHANISMS = ("added_mass", "pressure", "friction", "drag")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Diagnostics:
    """Diagnostics of a swim; shapes for one swimmer (T samples, n = NoA+2 links, NoA+1 joints).

    wrench: {mechanism: (T, n, 3)} fluid wrench (τ_p [N·m], f_e [N], f_n [N]) on each link, link frame.
    force_world: {mechanism: (T, n, 2)} the same forces as world vectors (N).
    joint_spring, joint_actuator: (T, NoA+1) spring torque (Eq. 11–12) and actuator torque (Eq. 1;
      0 on the fin joint), N·m.
    voltage, current: (T, NoA) applied voltage E (V, Eq. 14) and coil current i = (E − k_EMF φ̇)/R (A).
    electrical_power: (T,) Σ E·i, W.   joule_power: (T,) Σ i²R, W.
    actuator_power: (T,) Σ T_j φ̇_j, W (mechanical power delivered by the actuators).
    fluid_power: {mechanism: (T,)} power of each fluid mechanism on the body, W (added mass included
      for completeness: it equals −dT_fluid/dt).
    kinetic_body, kinetic_fluid, spring_energy: (T,) J (T_fluid = ½ Σ Vᵀ M_a V, Lighthill's fluid KE).
    momentum_body: (T, 2) linear momentum of the rigid links, kg·m/s; angular_momentum_body: (T,)
      about the world origin, kg·m²/s.
    impulse_fluid: (T, 2) and angular_impulse_fluid: (T,) the added-mass (Kirchhoff) impulse of the
      fluid, same units; body + fluid impulse is conserved when only reactive forces act.
    """

    wrench: Any
    force_world: Any
    joint_spring: Any
    joint_actuator: Any
    voltage: Any
    current: Any
    electrical_power: Any
    joule_power: Any
    actuator_power: Any
    fluid_power: Any
    kinetic_body: Any
    kinetic_fluid: Any
    spring_energy: Any
    momentum_body: Any
    angular_momentum_body: Any
    impulse_fluid: Any
    angular_impulse_fluid: Any

    @property
    def mechanical_energy(self):
        """Body + fluid kinetic energy + spring energy, J."""
        return self.kinetic_body + self.kinetic_fluid + self.spring_energy


def diagnose_state(model: Model, gait: Gait, params, t, q, qd) -> Diagnostics:
    """:class:`Diagnostics` of one swimmer at one state (t, q, q̇ as arrays of NoA+4); traceable."""
    links = params.links
    n = q.shape[-1]
    qs, qds = tuple(q[i] for i in range(n)), tuple(qd[i] for i in range(n))
    _, det = dynamics.accelerations_with_details(params, t, qs, qds)
    kin, acc = det.kin, det.acc
    (px, py, ex, ey), _ = link_frames(links, qs)
    nl = len(kin.omega)
    wrench = {m: [] for m in MECHANISMS}
    power = {m: 0.0 for m in MECHANISMS}
    kin_body = kin_fluid = 0.0
    mom = [0.0, 0.0]
    ang = 0.0
    imp = [0.0, 0.0]
    ang_imp = 0.0
    for i in range(nl):
        w, u, v = kin.omega[i], kin.u[i], kin.v[i]
        al, _, an = acc[i]  # a_e does not enter: no longitudinal added mass (slender-body theory)
        am = hydro.added_mass_wrench(links.added_w[i], links.added_wy[i], links.added_mass[i], w, u, v, al, an)
        per = {"added_mass": am, "pressure": det.pressure[i], "friction": det.friction[i], "drag": det.drag[i]}
        for m in MECHANISMS:
            tau_p, fe, fn = (jnp.asarray(x, dtype=q.dtype) for x in per[m])
            wrench[m].append(jnp.stack([tau_p, fe, fn]))
            power[m] = power[m] + tau_p * w + fe * u + fn * v
        # energies: rigid part and added-mass part of the link inertia
        m_i, c_i, i_c = links.mass[i], links.com[i], links.inertia_com[i]
        kin_body = kin_body + 0.5 * (m_i * (u * u + (v + c_i * w) ** 2) + i_c * w * w)
        hw = links.added_w[i] * w + links.added_wy[i] * v  # M_a V = (h_w, 0, h_n)
        hn = links.added_wy[i] * w + links.added_mass[i] * v
        kin_fluid = kin_fluid + 0.5 * (w * hw + v * hn)
        # momenta in the world: rigid COM momentum, and fluid impulse h_n n about p
        nx, ny = -ey[i], ex[i]
        vcx = u * ex[i] + (v + c_i * w) * nx
        vcy = u * ey[i] + (v + c_i * w) * ny
        cx, cy = px[i] + c_i * ex[i], py[i] + c_i * ey[i]
        mom[0], mom[1] = mom[0] + m_i * vcx, mom[1] + m_i * vcy
        ang = ang + m_i * (cx * vcy - cy * vcx) + i_c * w
        imp[0], imp[1] = imp[0] + hn * nx, imp[1] + hn * ny
        ang_imp = ang_imp + hw + (px[i] * hn * ny - py[i] * hn * nx)
    stiff = joint_stiffnesses(model)
    spring_energy = sum(0.5 * k * qs[3 + j] ** 2 for j, k in enumerate(stiff))
    act = jnp.stack([jnp.asarray(a, q.dtype) for a in det.actuator] + [jnp.zeros((), q.dtype)])
    spring = jnp.stack([jnp.asarray(s, q.dtype) for s in det.spring])
    phid = jnp.stack(qds[3:])
    e = voltages(gait, t)
    current = (e - model.back_emf_constant * phid[: model.noa]) / model.resistance  # Eq. 1
    wr = {m: jnp.stack(wrench[m]) for m in MECHANISMS}
    exs, eys = jnp.stack(ex), jnp.stack(ey)
    fw = {m: jnp.stack([wr[m][:, 1] * exs - wr[m][:, 2] * eys, wr[m][:, 1] * eys + wr[m][:, 2] * exs], -1) for m in MECHANISMS}
    return Diagnostics(
        wrench=wr,
        force_world=fw,
        joint_spring=spring,
        joint_actuator=act,
        voltage=e,
        current=current,
        electrical_power=jnp.sum(e * current),
        joule_power=jnp.sum(current**2) * model.resistance,
        actuator_power=jnp.sum(act * phid),
        fluid_power={m: jnp.asarray(power[m], q.dtype) for m in MECHANISMS},
        kinetic_body=kin_body,
        kinetic_fluid=jnp.asarray(kin_fluid, q.dtype),
        spring_energy=spring_energy,
        momentum_body=jnp.stack(mom),
        angular_momentum_body=ang,
        impulse_fluid=jnp.stack([jnp.asarray(x, q.dtype) for x in imp]),
        angular_impulse_fluid=jnp.asarray(ang_imp, q.dtype),
    )


@jit
def diagnose(model: Model, gait: Gait, trajectory: Trajectory) -> Diagnostics:
    """Diagnostics at every stored sample of ``trajectory`` (one swimmer).  ``ValueError`` when the
    model, gait and trajectory are not of one swimmer (a trajectory of another NoA, a batch)."""
    from .rollout import SimOptions, check_swimmer

    check_swimmer(model, gait, SimOptions(), drive=False)  # the swim's dt is not known here
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a mubot_jax Trajectory (simulate), got {type(trajectory).__name__}")
    n = model.noa + 4
    if np.ndim(trajectory.q) != 2 or np.shape(trajectory.q)[1:] != (n,) or np.shape(trajectory.qd) != np.shape(
            trajectory.q) or np.shape(trajectory.t) != np.shape(trajectory.q)[:1]:
        raise ValueError(f"trajectory must be one swim of the model's NoA={model.noa}: t (T,), q and qd (T, {n}); got "
                         f"{np.shape(trajectory.t)}, {np.shape(trajectory.q)}, {np.shape(trajectory.qd)}")
    params = dynamics.step_params(model, gait)
    return jax.vmap(lambda t, q, qd: diagnose_state(model, gait, params, t, q, qd))(
        trajectory.t, trajectory.q, trajectory.qd
    )


def link_geometry(model: Model, trajectory: Trajectory):
    """World polyline of the chain at each sample: (T, NoA+3, 2) joint points incl. head and fin tips."""
    links = link_constants(model)

    def one(q):
        qs = tuple(q[i] for i in range(q.shape[-1]))
        (px, py, _, _), tip = link_frames(links, qs)
        return jnp.stack([jnp.stack(px + (tip[0],)), jnp.stack(py + (tip[1],))], -1)

    return jax.vmap(one)(trajectory.q)
