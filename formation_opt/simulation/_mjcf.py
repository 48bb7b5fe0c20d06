"""The MuJoCo model of a team: an MJCF XML string generated from the system.

Bodies (all with a free joint, no geoms, so there are no contacts):

- ``drone<i>``: a point mass ``m_i`` with a tiny isotropic inertia and a site at its centre;
  its thrust is applied each control step as an external force (``xfrc_applied``) at the
  centre of mass, so it never turns.
- ``payload``: a rigid body with the payload's mass and inertia about its centre of mass
  (payload frame), with one site per cable at ``r_i``. A point-mass payload (all ``r_i`` zero)
  gets a tiny inertia: every cable pulls through its centre, so its rotation is never excited.

Cables: one spatial tendon per drone, from the drone's site to its attachment site, with the
length limit ``range="0 l_i"``. A tendon limit is a one-sided constraint: it pulls when the
cable would stretch past ``l_i`` and does nothing when the cable is shorter (slack). Its
constraint force (``efc_force`` on the tendon's ``mjCNSTR_LIMIT_TENDON`` row) is the tension.
"""

from __future__ import annotations

import numpy as np

from ..model import System

TINY_INERTIA_KG_M2 = 1e-6   # drones and point-mass payloads: never excited (no torque)


def _v(a) -> str:
    return " ".join(f"{float(x):.12g}" for x in np.ravel(a))


def build_mjcf(system: System, drones_m: np.ndarray, payload_m: np.ndarray,
               payload_quat: np.ndarray, *, timestep_s: float,
               cable_timeconst_s: float | None = None, ground_z_m: float | None = None,
               contact_radius_m: float = 0.01) -> str:
    """The MJCF XML of ``system`` in the given initial configuration.

    Parameters
    ----------
    system : System
    drones_m : ndarray, shape (n, 3)
        Initial drone positions (world frame).
    payload_m : ndarray, shape (3,)
        Initial payload centre of mass.
    payload_quat : ndarray, shape (4,)
        Initial payload orientation ``[w, x, y, z]``.
    timestep_s : float
        Physics time step.
    cable_timeconst_s : float, optional
        Time constant of the cable-limit constraint (MuJoCo ``solreflimit``); default twice
        the time step, the stiffest MuJoCo recommends.
    ground_z_m : float, optional
        Adds a floor (a plane at this height) and contact spheres of ``contact_radius_m``
        below the payload's centre of mass and every attachment, at the lowest of their
        heights (payload frame), so the payload can rest on the ground (lift-off and set-down). The drones still have no geoms.

    Returns
    -------
    str
    """
    tc = 2.0 * timestep_s if cable_timeconst_s is None else cable_timeconst_s
    pl = system.payload
    J = pl.inertia_kgm2
    if J is None or pl.is_point_mass:
        inertial = (f'<inertial pos="0 0 0" mass="{pl.mass_kg:.12g}" '
                    f'diaginertia="{_v([TINY_INERTIA_KG_M2] * 3)}"/>')
    else:
        full = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
        inertial = f'<inertial pos="0 0 0" mass="{pl.mass_kg:.12g}" fullinertia="{_v(full)}"/>'
    sites = "\n".join(f'      <site name="att{i}" pos="{_v(r)}"/>'
                      for i, r in enumerate(pl.attachments_m))
    floor = ""
    if ground_z_m is not None:   # contact only between the floor and the payload's spheres
        floor = (f'    <geom name="floor" type="plane" pos="0 0 {ground_z_m:.12g}" size="0 0 1" '
                 f'friction="1 0.005 0.0001"/>\n')
        # the footprint: below the centre of mass and every attachment, all at the lowest
        # height (attachments above the centre of mass would leave it balancing on one sphere);
        # condim 6 with a rolling friction above the sliding one's lever (mu r): a point-mass
        # payload (one sphere, no inertia to speak of) kicked by a cable would roll on
        low = min(0.0, min(float(r[2]) for r in pl.attachments_m))
        pts = [np.array([0.0, 0.0, low])] + [np.array([r[0], r[1], low], float)
                                             for r in pl.attachments_m]
        sites += "".join(f'\n      <geom name="contact{k}" type="sphere" size="{contact_radius_m:.6g}" '
                         f'pos="{_v(pt)}" mass="0" condim="6" '
                         f'friction="1 0.005 {2 * contact_radius_m:.6g}"/>'
                         for k, pt in enumerate(pts))
    drones = "\n".join(
        f'    <body name="drone{i}" pos="{_v(q)}">\n'
        f'      <freejoint name="drone{i}"/>\n'
        f'      <inertial pos="0 0 0" mass="{d.mass_kg:.12g}" '
        f'diaginertia="{_v([TINY_INERTIA_KG_M2] * 3)}"/>\n'
        f'      <site name="drone{i}"/>\n'
        f'    </body>'
        for i, (d, q) in enumerate(zip(system.drones, drones_m)))
    cables = "\n".join(
        f'    <spatial name="cable{i}" limited="true" range="0 {d.cable_length_m:.12g}" '
        f'solreflimit="{tc:.6g} 1" solimplimit="0.99 0.999 0.0001">\n'
        f'      <site site="drone{i}"/>\n      <site site="att{i}"/>\n    </spatial>'
        for i, d in enumerate(system.drones))
    return f"""<mujoco model="formation-opt">
  <option timestep="{timestep_s:.9g}" gravity="0 0 {-system.gravity:.12g}" integrator="Euler"/>
  <worldbody>
{floor}    <body name="payload" pos="{_v(payload_m)}" quat="{_v(payload_quat)}">
      <freejoint name="payload"/>
      {inertial}
{sites}
    </body>
{drones}
  </worldbody>
  <tendon>
{cables}
  </tendon>
</mujoco>
"""
