"""The mission file's optional ``liftoff:`` section, validated like the rest of the file.

.. code-block:: yaml

    liftoff:
      enabled: true      # default false: the products start and end in the first/last formation
      setdown: true      # also the set-down after the last waypoint (default true)
      slack_m: 0.03      # the rise stops this far short of taut, m
      spacing_s: 1.5     # each drone's tightening move; the cables come taut this far apart, s
      rise_s: 3.0        # the drones rise from the floor together, s
      pretension_s: 3.0  # on the floor, the cable forces grow to the formation's, s
      lift_s: 4.0        # the taut formation rises to the first waypoint, s
      settle_s: 2.0      # rest at the end while the references settle, s
      ground_z: 0.0      # floor height, m
      knot_s: 0.25       # longest polynomial piece of the lift-off in the Crazyswarm files, s
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..model import KeyContext

KEYS = ("enabled", "setdown", "slack_m", "spacing_s", "rise_s", "pretension_s", "lift_s",
        "settle_s", "ground_z", "knot_s")


@dataclass(frozen=True)
class LiftoffOptions:
    """Validated ``liftoff:`` options (defaults when the section is missing: disabled)."""

    enabled: bool = False
    setdown: bool = True
    slack_m: float = 0.03
    spacing_s: float = 1.5
    rise_s: float = 3.0
    pretension_s: float = 3.0
    lift_s: float = 4.0
    settle_s: float = 2.0
    ground_z_m: float = 0.0
    knot_s: float = 0.25

    def plan_kwargs(self) -> dict:
        """Keyword arguments of :func:`plan_liftoff` / :func:`plan_setdown`."""
        return {"ground_z_m": self.ground_z_m, "slack_m": self.slack_m, "rise_s": self.rise_s,
                "tighten_s": self.spacing_s, "lift_s": self.lift_s,
                "pretension_s": self.pretension_s, "settle_s": self.settle_s}


def parse_liftoff(raw: Any, source: str) -> LiftoffOptions:
    """Validate a mission's ``liftoff:`` section (None: the defaults, disabled).

    Raises
    ------
    InputError
        Naming ``liftoff.<key>`` and what was expected.
    """
    if raw is None:
        return LiftoffOptions()
    ctx = KeyContext(source)
    sec = ctx.mapping(raw, "liftoff", KEYS)
    kw: dict[str, Any] = {}
    for key in ("enabled", "setdown"):
        if key in sec:
            if not isinstance(sec[key], bool):
                raise ctx.fail(f"liftoff.{key}", f"expected true or false, got {sec[key]!r}")
            kw[key] = sec[key]
    limits = {"slack_m": (0.005, 1.0), "spacing_s": (0.2, 60.0), "rise_s": (0.2, 120.0),
              "pretension_s": (0.0, 120.0), "lift_s": (0.2, 120.0), "settle_s": (0.0, 60.0),
              "knot_s": (0.05, 5.0)}
    for key, (lo, hi) in limits.items():
        if key in sec:
            v = ctx.number(sec[key], f"liftoff.{key}")
            if not lo <= v <= hi:
                raise ctx.fail(f"liftoff.{key}", f"expected a number in [{lo:g}, {hi:g}], got {v:g}")
            kw[key] = v
    if "ground_z" in sec:
        v = ctx.number(sec["ground_z"], "liftoff.ground_z")
        if abs(v) > 1000:
            raise ctx.fail("liftoff.ground_z", f"expected a floor height within 1000 m, got {v:g}")
        kw["ground_z_m"] = v
    return LiftoffOptions(**kw)
