"""The Crazyswarm2 flight script written to ``OUTDIR/fly_crazyswarm2.py``.

The script is self-contained: the upload plan is embedded as a Python literal, the part files
are read relative to the script. It only uses the Crazyswarm2 Python API
(``crazyflie_py.Crazyswarm``, ``uav_trajectory.Trajectory.loadcsv``, ``Crazyflie.takeoff``,
``goTo``, ``uploadTrajectory``, ``CrazyflieServer.startTrajectory`` and ``land``). With the
mission's ``liftoff:`` enabled the plan starts on the floor: no take-off and no go-to.
"""

from __future__ import annotations

import pprint

TEMPLATE = '''#!/usr/bin/env python3
"""Fly {mission} with Crazyswarm2 (written by `formation-opt export`; do not edit the plan).

1. Merge crazyswarm/crazyflies.yaml into crazyflie/config/crazyflies.yaml (robot names, URIs,
   initial positions) and start the server: `ros2 launch crazyflie launch.py`.
2. Place each drone at its initial position, cables attached, payload below the formation.
3. `python3 fly_crazyswarm2.py`. {timescale_doc}

{sequence}
"""

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
PLAN = {plan}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timescale", type=float, default=1.0,
                        help={timescale_help!r})
    args = parser.parse_args(argv)
    if not args.timescale > 0:
        sys.exit("--timescale must be positive")
    if args.timescale != 1.0 and PLAN.get("fixed_timescale"):
        sys.exit(f"--timescale {{args.timescale:g}} refused: " + PLAN["fixed_timescale"])
    scale = args.timescale

    from crazyflie_py import Crazyswarm
    from crazyflie_py.uav_trajectory import Trajectory

    swarm = Crazyswarm()
    time_helper, allcfs = swarm.timeHelper, swarm.allcfs
    missing = [n for n in PLAN["drones"] if n not in allcfs.crazyfliesByName]
    if missing:
        sys.exit("not in the Crazyswarm2 server: " + ", ".join(missing) +
                 " (merge crazyswarm/crazyflies.yaml into your crazyflies.yaml)")
    cfs = {{n: allcfs.crazyfliesByName[n] for n in PLAN["drones"]}}

    trajs = []
    for part in PLAN["parts"]:
        loaded = {{}}
        for name in PLAN["drones"]:
            traj = Trajectory()
            traj.loadcsv(str(HERE / part["files"][name]))
            loaded[name] = traj
        trajs.append(loaded)

    def upload(k):
        part = PLAN["parts"][k]
        for name, cf in cfs.items():
            cf.uploadTrajectory(part["trajectory_id"], part["piece_offset"], trajs[k][name])

    n_parts = len(PLAN["parts"])
    for k in range(min(2, n_parts)):
        upload(k)

    if not PLAN.get("from_floor"):   # with the planned lift-off the first part starts on the floor
        for name, cf in cfs.items():
            cf.takeoff(targetHeight=PLAN["first"][name][2], duration=PLAN["takeoff_duration_s"])
        time_helper.sleep(PLAN["takeoff_duration_s"] + 0.5)
        for name, cf in cfs.items():
            x, y, z, yaw = PLAN["first"][name]
            cf.goTo([x, y, z], yaw, PLAN["goto_duration_s"])
        time_helper.sleep(PLAN["goto_duration_s"] + PLAN["settle_s"])

    t0 = time_helper.time()
    for k, part in enumerate(PLAN["parts"]):
        wait = t0 + scale * part["start_s"] - time_helper.time()
        if wait > 0:
            time_helper.sleep(wait)
        elif k and wait < -0.05:
            print(f"part {{k}} starts {{-wait:.2f}} s late (upload too slow); the drones held "
                  "the previous part's end", file=sys.stderr)
        allcfs.startTrajectory(part["trajectory_id"], timescale=scale, relative=False)
        if 1 <= k and k + 1 < n_parts:
            upload(k + 1)
    rest = t0 + scale * PLAN["duration_s"] - time_helper.time()
    time_helper.sleep(max(rest, 0.0) + 1.0)

    if PLAN.get("to_floor"):   # the planned set-down ended on the floor: the firmware's landing
        allcfs.land(targetHeight=PLAN["floor_z_m"], duration=1.0)   # from there ends the flight
        time_helper.sleep(2.0)
    else:
        allcfs.land(targetHeight=PLAN["land_height_m"], duration=PLAN["land_duration_s"])
        time_helper.sleep(PLAN["land_duration_s"] + 1.0)


if __name__ == "__main__":
    main()
'''


SEQ_TAKEOFF = """Sequence: upload the first part(s); each drone takes off straight up to the height of its
first reference; all go to their first reference and wait {settle:g} s for the payload to stop
swinging; the parts start on time with relative=False (absolute coordinates; part k + 1 is
uploaded while part k flies, into the memory part k - 1 used); hold the last reference for
1 s; land straight down."""

SEQ_FLOOR = """Sequence: the drones start on the floor, cables slack, the payload on the floor below the
formation; the first part holds the planned lift-off (no firmware take-off): the parts start
on time with relative=False (absolute coordinates; part k + 1 is uploaded while part k flies,
into the memory part k - 1 used); {end}"""


TIMESCALE_HELP = ("S > 1 stretches the references in time (the firmware's startTrajectory "
                  "timescale; take-off, goTo and landing are not stretched): the same "
                  "reference path S times slower. The formations are quasi-static, so the "
                  "drones fly the same path only approximately (their lag and the payload's "
                  "swing change with speed). Default 1")
FIXED_HELP = ("must stay 1 for this plan: its references depend on the planned speed "
              "(re-plan slower instead)")


def render(plan: dict, mission: str, settle_s: float) -> str:
    """The script's text for ``plan`` (a dict of plain Python values).

    A plan with ``fixed_timescale`` (the reason, a string) refuses any ``--timescale`` but 1.
    """
    text = pprint.pformat(plan, width=96, sort_dicts=False)
    if plan.get("from_floor"):
        end = ("the last part ends with the planned set-down on the floor; a 1 s firmware "
               "landing at floor height ends the flight." if plan.get("to_floor") else
               "hold the last reference for 1 s; land straight down.")
        seq = SEQ_FLOOR.format(end=end)
    else:
        seq = SEQ_TAKEOFF.format(settle=settle_s)
    if plan.get("fixed_timescale"):
        doc = ("`--timescale` must stay 1: this plan's references depend on its planned speed "
               "(see PLAN['fixed_timescale']).")
        hlp = FIXED_HELP
    else:
        doc = ("`--timescale 2` stretches the trajectory to half speed (the same reference "
               "path; the flown path only approximately the same).")
        hlp = TIMESCALE_HELP
    return TEMPLATE.format(plan=text, mission=mission, sequence=seq, timescale_doc=doc,
                           timescale_help=hlp)
