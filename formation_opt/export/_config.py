"""The mission file's optional ``export:`` section, validated like the rest of the file.

.. code-block:: yaml

    export:
      px4:
        origins: {uav1: [0.0, 0.0, 0.0]}   # each drone's local (NED) origin, world ENU, m
      crazyswarm:
        max_pieces: 31        # pieces the Crazyflie trajectory memory holds
        ground_z: 0.0         # floor height for the initial positions, m
        takeoff_duration: 3.0 # s
        goto_duration: 3.0    # s, from the take-off height to the first reference
        settle: 3.0           # s, let the payload stop swinging before the trajectory starts
        land_height: 0.05     # m above ground_z
        land_duration: 3.0    # s
        uris: {uav1: radio://0/80/2M/E7E7E7E701}
      ros2bag:
        frame_id: world
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core import InputError
from ..model import KeyContext, number_text

FORMATS = ("ros2bag", "px4", "crazyswarm")
SECTION_KEYS = FORMATS
PX4_KEYS = ("origins",)
CS_KEYS = ("max_pieces", "ground_z", "takeoff_duration", "goto_duration", "settle",
           "land_height", "land_duration", "uris")
BAG_KEYS = ("frame_id",)
# PX4's TrajectorySetpoint carries float32 positions (24-bit significand): below 2^14 m =
# 16.4 km they are spaced at most 2^-10 m (~1 mm), at 1e9 m 64 m apart. An origin farther
# than this from the plan's world origin is taken for a unit or frame mistake.
MAX_ORIGIN_M = 1e4
# A ROS 2 name token (rcl/rmw name validation): letters, digits and underscores, not starting
# with a digit. Crazyswarm2's server makes each robot name part of its services and topics
# (``name + "/takeoff"``, ``name + "/cmd_position"``: crazyflie/src/crazyflie_server.cpp).
ROS_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def bad_ros_names(names: list[str]) -> list[str]:
    """The names that are not a valid ROS 2 name token (see :data:`ROS_TOKEN`; ROS 2 also
    forbids repeated underscores)."""
    return [str(n) for n in names if not ROS_TOKEN.fullmatch(str(n)) or "__" in str(n)]


# Crazyswarm2's server offers broadcast services under /all (all/takeoff, all/land, ...)
CS_RESERVED = ("all",)


def check_export_names(formats, names: list[str], source: str | None = None) -> None:
    """Refuse drone names the chosen ``formats`` cannot carry: names Crazyswarm2 cannot use
    (``crazyswarm``), names that map to one ROS 2 bag topic (``ros2bag``: ``cf-1`` and
    ``cf_1``, or a drone named ``formation``).

    Raises
    ------
    InputError
        Naming the drones and the rule.
    """
    if "ros2bag" in formats:
        from ._ros2bag import check_distinct_topics

        check_distinct_topics(names, source)
    if "crazyswarm" not in formats:
        return
    reserved = [str(n) for n in names if str(n) in CS_RESERVED]
    if reserved:
        raise InputError(f"drone name {reserved[0]!r} is Crazyswarm2's broadcast namespace "
                         "(all/takeoff, all/land address every robot): rename the drone",
                         source=source, key="drones")
    bad = bad_ros_names(names)
    if bad:
        shown = ", ".join(repr(b) for b in bad[:6]) + (f", ... ({len(bad)} in all)"
                                                        if len(bad) > 6 else "")
        raise InputError(f"drone names {shown} are not valid ROS 2 names, and Crazyswarm2 makes "
                         "each robot name part of its services and topics (<name>/takeoff, "
                         "<name>/cmd_position): use letters, digits and single underscores, "
                         "not starting with a digit (e.g. cf_1), in the mission and in "
                         "crazyflies.yaml", source=source, key="drones")


def _check_origin_range(xyz: np.ndarray, where: str, source: str | None = None,
                        key: str = "--origin") -> None:
    far = float(np.max(np.abs(xyz)))
    if far > MAX_ORIGIN_M:
        ulp = float(np.spacing(np.float32(far)))
        raise InputError(f"{where}: origin coordinate {far:.6g} m is beyond {MAX_ORIGIN_M:g} m: "
                         f"PX4's float32 positions are {ulp:.3g} m apart there (about 1 mm "
                         f"below 16 km); give each vehicle's local origin near the plan, in m",
                         source=source, key=key)


@dataclass(frozen=True)
class ExportOptions:
    """Validated ``export:`` options (defaults when the section is missing)."""

    origins_m: dict = field(default_factory=dict)
    max_pieces: int = 31
    ground_z_m: float = 0.0
    takeoff_duration_s: float = 3.0
    goto_duration_s: float = 3.0
    settle_s: float = 3.0
    land_height_m: float = 0.05
    land_duration_s: float = 3.0
    uris: dict = field(default_factory=dict)
    frame_id: str = "world"


def parse_formats(text: str | list[str] | None, key: str = "--format") -> list[str]:
    """``"ros2bag,px4"`` (or a list) as a list of known formats, in the given order."""
    if text is None:
        return []
    items = text.split(",") if isinstance(text, str) else list(text)
    out = []
    for item in (i.strip() for i in items):
        if not item:
            continue
        if item not in FORMATS:
            raise InputError(f"unknown export format {item!r}; expected one of "
                             f"{', '.join(FORMATS)}", key=key)
        if item not in out:
            out.append(item)
    if not out:
        raise InputError(f"expected at least one of {', '.join(FORMATS)}", key=key)
    return out


def _per_drone(ctx: KeyContext, raw: Any, key: str, names: list[str]) -> Mapping:
    if not isinstance(raw, Mapping):
        raise ctx.fail(key, f"expected a mapping {{drone name: value}}, got {type(raw).__name__}")
    for k in raw:
        if k not in names:
            raise ctx.fail(f"{key}.{k}", f"unknown drone; drones: {', '.join(names)}")
    return raw


def parse_origin(ctx: KeyContext, value: Any, key: str) -> np.ndarray:
    """One origin ``[x, y, z]`` in the world (ENU) frame, m (each within :data:`MAX_ORIGIN_M`)."""
    xyz = ctx.array(value, key, (3,))
    far = float(np.max(np.abs(xyz)))
    if far > MAX_ORIGIN_M:
        raise ctx.fail(key, f"origin coordinate {far:.6g} m is beyond {MAX_ORIGIN_M:g} m: PX4's "
                            f"float32 positions are {float(np.spacing(np.float32(far))):.3g} m "
                            "apart there; expected each vehicle's local origin in m, near the plan")
    return xyz


def parse_export(raw: Any, source: str, names: list[str]) -> ExportOptions:
    """Validate a mission's ``export:`` section.

    Parameters
    ----------
    raw : mapping or None
    source : str
        File name for messages.
    names : list of str
        The mission's drones.

    Raises
    ------
    InputError
        Naming ``export.<format>.<key>``.
    """
    ctx = KeyContext(source)
    sec = ctx.mapping(raw or {}, "export", SECTION_KEYS)
    kw: dict[str, Any] = {}
    px4 = ctx.mapping(sec.get("px4") or {}, "export.px4", PX4_KEYS)
    if "origins" in px4:
        o = _per_drone(ctx, px4["origins"], "export.px4.origins", names)
        kw["origins_m"] = {k: parse_origin(ctx, v, f"export.px4.origins.{k}") for k, v in o.items()}
    cs = ctx.mapping(sec.get("crazyswarm") or {}, "export.crazyswarm", CS_KEYS)
    if "max_pieces" in cs:
        v = cs["max_pieces"]
        if isinstance(v, bool) or not isinstance(v, int) or not 4 <= v <= 1000:
            raise ctx.fail("export.crazyswarm.max_pieces", f"expected an integer from 4 to 1000, "
                                                           f"got {v!r}")
        kw["max_pieces"] = int(v)
    for key, attr, positive in (("ground_z", "ground_z_m", False),
                                ("takeoff_duration", "takeoff_duration_s", True),
                                ("goto_duration", "goto_duration_s", True),
                                ("settle", "settle_s", False),
                                ("land_height", "land_height_m", False),
                                ("land_duration", "land_duration_s", True)):
        if key in cs:
            x = ctx.number(cs[key], f"export.crazyswarm.{key}", positive=positive,
                           nonneg=not positive and key != "ground_z")
            if positive and x > 600:
                raise ctx.fail(f"export.crazyswarm.{key}", f"expected at most 600 s, got {number_text(x)}")
            kw[attr] = x
    if "uris" in cs:
        u = _per_drone(ctx, cs["uris"], "export.crazyswarm.uris", names)
        for k, v in u.items():
            if not isinstance(v, str) or not v.startswith(("radio://", "usb://", "udp://")):
                raise ctx.fail(f"export.crazyswarm.uris.{k}",
                               f"expected a Crazyflie URI such as radio://0/80/2M/E7E7E7E7E7, "
                               f"got {v!r}")
        kw["uris"] = dict(u)
    bag = ctx.mapping(sec.get("ros2bag") or {}, "export.ros2bag", BAG_KEYS)
    if "frame_id" in bag:
        if not isinstance(bag["frame_id"], str) or not bag["frame_id"]:
            raise ctx.fail("export.ros2bag.frame_id", f"expected a frame name, got "
                                                      f"{bag['frame_id']!r}")
        kw["frame_id"] = bag["frame_id"]
    return ExportOptions(**kw)


def parse_origin_args(items: list[str] | None, names: list[str]) -> dict:
    """``--origin NAME=X,Y,Z`` (repeatable) as ``{name: array(3)}``.

    Raises
    ------
    InputError
        An unknown name, not three finite numbers, a coordinate beyond :data:`MAX_ORIGIN_M`,
        or the same drone given twice.
    """
    out = {}
    for item in items or []:
        name, sep, rest = item.partition("=")
        if not sep or name not in names:
            raise InputError(f"expected NAME=X,Y,Z with NAME one of {', '.join(names)}, got "
                             f"{item!r}", key="--origin")
        try:
            xyz = np.array([float(v) for v in rest.split(",")])
        except ValueError:
            xyz = np.array([])
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise InputError(f"expected three finite numbers X,Y,Z for {name}, got {rest!r}",
                             key="--origin")
        if name in out:
            raise InputError(f"{name} given twice ({','.join(f'{v:g}' for v in out[name])} and "
                             f"{rest}): give each drone's origin once", key="--origin")
        _check_origin_range(xyz, name)
        out[name] = xyz
    return out
