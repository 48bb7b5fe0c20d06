"""Lift-off and set-down: from a payload on the ground to the first formation, and back.

The drones start on the floor below their places in the first formation, with slack cables.
Planned motion (:func:`plan_liftoff`), all rest-to-rest minimum-snap moves:

1. **rise** (all drones together): straight up to just below the height where each cable
   would come taut (``slack_m`` short of taut, payload still on the ground);
2. **tighten** (one drone after the other): to the place where its cable is exactly taut
   with the payload on the ground, arriving at rest, so each cable comes taut without a jerk;
3. **pre-tension**: on the floor, the cable forces grow to the formation's while the drones
   stay put;
4. **lift** (all together): the taut formation moves up to the first waypoint (a tilted one
   as one rigid body, turning on the way, :mod:`._plan`).

Where that motion brings two drones inside their safe distance (drones stacked above nearly
the same floor spot), the floor spots are spread within the cables' reach, the rise takes two
stages and the drones tighten from the top down (:mod:`._spots`). The validation checks every
pair's safe distance on the planned and the simulated positions.

The references are the controller law inverted along that motion
(:func:`formation_opt.trajectory.reference_errors`): a ``pd`` loop without feed-forward lags
its reference by about ``kd/kp``, so references equal to the motion would still be moving when
the cable comes taut; an ``integral`` loop's law is inverted with its integrators
(:mod:`._integral`). Set-down (:func:`plan_setdown`) is the same motion in reverse from the
last formation. Both are validated in the closed-loop MuJoCo simulation with a floor
(:func:`validate`): peak tension against the formation's, when each cable comes taut, when
the payload leaves (or touches) the ground, and the payload's swing. With the mission key
``liftoff: {enabled: true}`` (:func:`parse_liftoff`) ``formation-opt solve`` adds both to its
files (:func:`add_to_outputs`). It imports ``core``, ``model``, ``trajectory`` and
``simulation``.
"""

from ._options import LiftoffOptions, parse_liftoff
from ._plan import LiftPlan, plan_liftoff, plan_setdown
from ._products import LIFTOFF_JSON, add_to_outputs, report_line, to_pieces
from ._validate import LiftReport, validate

__all__ = ["LiftPlan", "plan_liftoff", "plan_setdown", "LiftReport", "validate",
           "LiftoffOptions", "parse_liftoff", "add_to_outputs", "report_line", "to_pieces",
           "LIFTOFF_JSON"]
