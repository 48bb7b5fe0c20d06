"""Does the plan's controller model match the flight stack an export targets?

The references are right only for the controller they were computed for (README, "Which
``controller`` setting for which flight controller"): with ``controller.model: pd`` each
reference carries the eq. 8.2 offset ``q_ref - q`` that a proportional loop without integral
action needs to hold the cable pull; a loop with integral action settles *on* its reference,
i.e. that far from the planned drone position. From that table:

- PX4's multicopter position control has integral action in its velocity loop
  (``MPC_XY_VEL_I_ACC``, ``MPC_Z_VEL_I_ACC``): it implies ``model: integral``;
- the Crazyflie's default controllers (the PID position controller, and Mellinger with its
  default integral gains ``ki_xy``, ``ki_z`` > 0) imply ``model: integral``; only Mellinger with
  ``ki_xy = ki_z = 0`` is ``model: pd`` (with the mission's gains);
- a ROS 2 bag names no controller: no check.
"""

from __future__ import annotations

import numpy as np

from ._run import Run


def reference_offsets(run: Run) -> tuple[float, str | None]:
    """Largest distance between a drone's reference and its predicted position at the
    waypoints (formations.csv ``x_ref - x``), m, and that drone; (0, None) without the file."""
    import pandas as pd

    path = run.outdir / "formations.csv"
    if not path.is_file():
        return 0.0, None
    try:
        df = pd.read_csv(path)
        d = np.linalg.norm(df[["x_ref", "y_ref", "z_ref"]].to_numpy(float)
                           - df[["x", "y", "z"]].to_numpy(float), axis=1)
    except (KeyError, ValueError):
        return 0.0, None
    d = np.where(np.isfinite(d), d, 0.0)
    if not d.size:
        return 0.0, None
    k = int(np.argmax(d))
    return float(d[k]), str(df["drone"].iloc[k])


def controller_warning(run: Run, fmt: str) -> str | None:
    """One warning line when ``fmt``'s flight stack does not match ``controller.model``.

    Returns
    -------
    str or None
        Naming the model, the stack's, the offset size (formations.csv) and the remedy.
    """
    model = run.summary.get("controller_model")
    if model != "pd" or fmt not in ("px4", "crazyswarm"):
        return None
    off, who = reference_offsets(run)
    size = (f"up to {off:.3f} m ({who}) from the planned drone positions at the waypoints"
            if who else "offset from the planned drone positions")
    dyn = run.summary.get("trajectory", {}).get("dynamic")
    if isinstance(dyn, dict) and isinstance(dyn.get("max_reference_shift_m"), (int, float)) \
            and dyn["max_reference_shift_m"] > 0:
        size += (f", and in motion the controller inversion shifts them up to "
                 f"{dyn['max_reference_shift_m']:.3f} m more")
    if fmt == "px4":
        return (f"px4: the plan is for controller.model: pd, but PX4's position control has "
                f"integral action (model: integral): the setpoints carry the eq. 8.2 offsets, "
                f"{size}, and PX4 would drive each drone onto them; set controller: {{model: "
                f"integral}} in the mission and solve again for PX4")
    return (f"crazyswarm: the plan is for controller.model: pd: the references carry the "
            f"eq. 8.2 offsets, {size}; that is right only for the Mellinger controller with "
            f"ki_xy = ki_z = 0 and the mission's gains. The Crazyflie's default PID controller "
            f"and Mellinger with its default integral gains settle on the reference (model: "
            f"integral): fly Mellinger with zero integral gains, or set controller: {{model: "
            f"integral}} and solve again")
