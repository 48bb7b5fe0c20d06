"""formations.png draws a payload's outline (the convex hull of its attachment points in its
plane), not a line through the attachment points in drone order: a plate held at a grid of
attachments used to be drawn as a zig-zag across it.

The expected outlines are worked out by hand below (the corners of a grid, a ring's points, a
bar's two ends), never by the plotting code.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from formation_opt.core import Status
from formation_opt.model import system_from_dict

# A 3 x 3 grid of attachments, drone i at column i % 3, row i // 3 (row-major, as a user lists
# a plate's grid): x = -0.5, 0, 0.5 and y = -0.4, 0, 0.4, 2 cm above the centre of mass.
GRID = np.array([[0.5 * (i % 3 - 1), 0.4 * (i // 3 - 1), 0.02] for i in range(9)])
# Its outline, counter-clockwise seen from above, from the lowest index: the four corners
# (-x, -y) = 0, (+x, -y) = 2, (+x, +y) = 8, (-x, +y) = 6. The side midpoints 1, 3, 5, 7 and the
# centre 4 are not vertices.
GRID_HULL = [0, 2, 8, 6]


def outline(att):
    from formation_opt.formation._plot import payload_outline

    return payload_outline(np.asarray(att, float)).tolist()


def test_grid_outline_is_its_four_corners_in_order():
    assert outline(GRID) == GRID_HULL


def test_outline_follows_the_payload_plane_not_the_drone_order():
    # A ring listed out of order: the outline visits it around the ring, from the lowest index.
    ang = np.radians([0, 180, 90, 270, 45])               # drone i at angle ang[i]
    ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(5)])
    # counter-clockwise from 0 deg: 0 (0), 4 (45), 2 (90), 1 (180), 3 (270)
    assert outline(ring) == [0, 4, 2, 1, 3]
    # a plate standing upright (attachments in the payload's x-z plane): still its rectangle
    upright = GRID[:, [0, 2, 1]]
    got = outline(upright)
    assert sorted(got) == sorted(GRID_HULL) and got[0] == 0
    assert {frozenset(p) for p in zip(got, got[1:] + got[:1])} == \
        {frozenset(p) for p in ((0, 2), (2, 8), (8, 6), (6, 0))}   # the sides, not diagonals


@pytest.mark.parametrize("att, expected", [
    ([[0, 0, 0]] * 3, [0]),                                  # a point mass: one point
    ([[0.1, 0.2, 0.0]], [0]),                                # one cable
    ([[0.3, 0, 0], [-0.3, 0, 0]], [0, 1]),                   # two attachments: a bar
    ([[0.1, 0, 0], [-0.3, 0, 0], [0.3, 0, 0], [0, 0, 0]], [1, 2]),   # collinear: its two ends
    ([[0.2, 0.2, 0], [0.2, 0.2, 0], [-0.2, 0.2, 0], [0, -0.2, 0]], [0, 2, 3]),   # a repeated point
])
def test_degenerate_outlines(att, expected):
    got = outline(att)
    if expected == [0, 2, 3]:          # either copy of the repeated corner may be the vertex
        assert got in ([0, 2, 3], [1, 2, 3])
    else:
        assert got == expected


def plate_system(rpy_deg, position):
    data = {
        "drones": [{"name": f"p{i + 1}", "mass": 0.6, "cable_length": 1.0, "max_thrust": 30.0}
                   for i in range(9)],
        "payload": {"mass": 2.0, "attachments": GRID.tolist()},
        "constraints": {"safe_distance": 0.3},
        "controller": {"model": "pd", "kp": 5.0, "kd": 3.0},
        "mission": {"waypoints": [{"t": 0.0, "position": position, "rpy_deg": rpy_deg}]},
    }
    return system_from_dict(data)


def test_formations_figure_draws_the_outline_not_a_zig_zag():
    from formation_opt.formation._plot import plot_formations

    # yawed 90 deg and moved: the corner (x, y, z) of the payload frame is (-y, x, z) + q_L
    q = np.array([1.0, 2.0, 1.5])
    system = plate_system([0, 0, 90], q.tolist())
    # one waypoint whose formation was not found: only the payload is drawn (no solve needed)
    failed = SimpleNamespace(success=False, status=Status.INFEASIBLE)
    fig = plot_formations(system, SimpleNamespace(formations=[failed]))
    ax3, ax2 = fig.axes[:2]
    corners = GRID[GRID_HULL]
    world = np.column_stack([-corners[:, 1], corners[:, 0], corners[:, 2]]) + q
    closed = np.vstack([world, world[:1]])                 # the polygon closes on its start
    (line3,) = [ln for ln in ax3.get_lines() if ln.get_color() == "0.3"]
    xyz = np.column_stack(line3.get_data_3d())
    xyz = xyz[~np.isnan(xyz).any(axis=1)]
    np.testing.assert_allclose(xyz, closed, atol=1e-12)
    (line2,) = [ln for ln in ax2.get_lines() if ln.get_color() == "0.3"]
    xy = np.column_stack(line2.get_data())
    np.testing.assert_allclose(xy[~np.isnan(xy).any(axis=1)], closed[:, :2], atol=1e-12)
    # every attachment point is still drawn, as a marker
    hooks = GRID @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + q
    np.testing.assert_allclose(ax2.collections[-1].get_offsets(), hooks[:, :2], atol=1e-12)


def test_corner_plate_keeps_its_picture():
    # four corners only (rigid_plate_4's layout): the outline is drone order 1-2-3-4 and the
    # corners are its vertices, so no extra markers are drawn (the picture of before)
    from formation_opt.formation._plot import plot_formations

    corners = [[0.35, 0.30, 0.03], [-0.45, 0.30, 0.03], [-0.45, -0.30, 0.03], [0.35, -0.30, 0.03]]
    assert outline(corners) == [0, 1, 2, 3]
    data = {"drones": [{"name": f"cf{i + 1}", "mass": 0.6, "cable_length": 1.0, "max_thrust": 12.0}
                       for i in range(4)],
            "payload": {"mass": 0.9, "attachments": corners},
            "constraints": {"safe_distance": 0.8},
            "controller": {"model": "pd", "kp": 9.0, "kd": 4.0},
            "mission": {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.0]}]}}
    failed = SimpleNamespace(success=False, status=Status.INFEASIBLE)
    ax3, ax2 = plot_formations(system_from_dict(data), SimpleNamespace(formations=[failed])).axes[:2]
    (line2,) = ax2.get_lines()
    np.testing.assert_allclose(np.column_stack(line2.get_data())[:5],
                               np.array(corners + corners[:1])[:, :2])
    assert len(ax2.collections) == 0 and len(ax3.collections) == 1      # the payload centre only
