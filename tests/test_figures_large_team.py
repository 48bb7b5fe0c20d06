"""The solve figures stay legible from 3 to 100 drones: every drone drawn in its own colour,
every drone keyed (a legend naming all of them up to 10 drones, a colorbar labelled "drone"
above), and every legend / colorbar inside the figure without covering other axes.

The figures are built from synthetic samples (a ring of drones above a payload moving in a
straight line), so 50 drones cost no solve. A 50-drone team used to get one legend of 50
names that ran out of its axes and behind the others, a power legend cut off at uav44, a 3D
legend of only 12 names and colours repeating every 10 drones.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba

from conftest import ring_team_data
from formation_opt.formation import SMALL_TEAM, drone_colors
from formation_opt.formation._plot import plot_formations
from formation_opt.model import system_from_dict
from formation_opt.trajectory._figures import figure_3d, figure_power, figure_time

WAYPOINTS = ([0.0, 0.0, 1.5], [2.0, 0.0, 1.8])


def ring_system(n: int):
    data = ring_team_data(n)
    for d in data["drones"]:
        d["name"] = d["name"].replace("d", "uav")
    data["mission"] = {"waypoints": [{"t": 6.0 * k, "position": p}
                                     for k, p in enumerate(WAYPOINTS)]}
    return system_from_dict(data)


def synthetic(n: int):
    """A system, a trajectory-like object, the sampled arrays and a mission-like object."""
    sysm = ring_system(n)
    t = np.linspace(0.0, 6.0, 61)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 6.0)
    a, b = np.array(WAYPOINTS)
    pos = a + s[:, None] * (b - a)                                    # (T, 3)
    ang = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([1.5 * np.cos(ang), 1.5 * np.sin(ang), np.full(n, 1.0)])
    ref = pos[:, None, :] + ring[None]                                # (T, n, 3)
    q = ref - np.array([0.0, 0.0, 0.02])
    vel = np.gradient(ref, t, axis=0)
    thrust = 8.0 + 0.05 * np.arange(n)[None, :] + 0.5 * np.sin(t)[:, None]
    pl = {"t": t, "pos": pos, "ref": ref, "q": q, "vel": vel, "yaw": np.zeros((len(t), n)),
          "thrust": thrust}

    def form(k):
        return SimpleNamespace(position_m=pos[k], rotation=np.eye(3), positions_m=q[k],
                               references_m=ref[k], success=True)

    traj = SimpleNamespace(system=sysm, waypoint_times=np.array([0.0, 6.0]),
                           segments=[SimpleNamespace(path=SimpleNamespace(
                               formations=[form(0), form(-1)]))])
    mission = SimpleNamespace(formations=[form(0), form(-1)])
    return sysm, traj, pl, mission


def rendered(fig):
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig


def inside(inner, outer, tol=1.0) -> bool:
    return (inner.x0 >= outer.x0 - tol and inner.y0 >= outer.y0 - tol
            and inner.x1 <= outer.x1 + tol and inner.y1 <= outer.y1 + tol)


def overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def check_keys(fig, names, drone_rgba):
    """Every legend within its axes, every colorbar within the figure and clear of the other
    axes; the drones keyed by name (legend) or in order by colour (colorbar)."""
    rend = fig.canvas.get_renderer()
    cbars = [a for a in fig.axes if getattr(a, "_colorbar", None) is not None]
    plots = [a for a in fig.axes if a not in cbars]
    labels = set()
    for ax in plots:
        leg = ax.get_legend()
        if leg is not None:
            box = leg.get_window_extent(rend)
            assert inside(box, ax.get_window_extent(rend)), "legend spills out of its axes"
            assert inside(box, fig.bbox)
            labels |= {tx.get_text() for tx in leg.get_texts()}
    for cax in cbars:
        box = cax.get_tightbbox(rend)                         # bar, ticks, tick labels, label
        assert inside(box, fig.bbox), "colorbar cut off"
        for ax in plots:
            assert not overlap(cax.get_window_extent(rend), ax.get_window_extent(rend))
    if len(names) <= SMALL_TEAM:
        assert not cbars and set(names) <= labels
    else:
        assert len(cbars) == 1 and not set(names) & labels
        cb = cbars[0]._colorbar
        assert cb.cmap.N == len(names)
        np.testing.assert_allclose(cb.cmap(np.arange(len(names))), drone_rgba)
        ticks = [tx.get_text() for tx in cb.ax.get_yticklabels()]
        assert ticks[0] == names[0] and ticks[-1] == names[-1] and set(ticks) <= set(names)
        assert cb.ax.get_ylabel().startswith("drone")


def line_colors(lines) -> np.ndarray:
    return np.array([to_rgba(ln.get_color()) for ln in lines])


@pytest.mark.parametrize("n", [3, 10, 11, 50, 100])
def test_drone_colors_distinct_and_default_for_small_teams(n):
    rgba = drone_colors(n)
    assert rgba.shape == (n, 4)
    assert len(np.unique(np.round(rgba, 6), axis=0)) == n            # no colour repeats
    if n <= SMALL_TEAM:                                               # the figures' old colours
        np.testing.assert_allclose(rgba, [to_rgba(f"C{i}") for i in range(n)])


@pytest.mark.parametrize("n", [4, 50])
def test_trajectory_figures_key_every_drone(n):
    sysm, traj, pl, _ = synthetic(n)
    names, rgba = sysm.names, drone_colors(n)

    fig = rendered(figure_time(traj, pl))
    check_keys(fig, names, rgba)
    for ax in fig.axes[:9]:                                           # 3 x 3 grid: all drones
        np.testing.assert_allclose(line_colors(ax.get_lines()[:n]), rgba)

    fig = rendered(figure_power(traj, pl))
    check_keys(fig, names, rgba)
    per_drone = fig.axes[1].get_lines()
    assert len(per_drone) == n
    np.testing.assert_allclose(line_colors(per_drone), rgba)
    np.testing.assert_allclose(per_drone[-1].get_ydata(), sysm.power_coeffs[-1]
                               * pl["thrust"][:, -1] ** 1.5)

    fig = rendered(figure_3d(traj, pl))
    check_keys(fig, names, rgba)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2 + 2 * n                          # payload, 2 per drone, cables
    np.testing.assert_allclose(line_colors(lines[1:1 + 2 * n:2]), rgba)   # references
    np.testing.assert_allclose(np.column_stack(lines[2 * n - 1].get_data_3d()),
                               pl["ref"][:, -1])


@pytest.mark.parametrize("n", [4, 50])
def test_formations_figure_keys_every_drone(n):
    sysm, _, _, mission = synthetic(n)
    fig = rendered(plot_formations(sysm, mission))
    rgba = drone_colors(n)
    check_keys(fig, sysm.names, rgba)
    top = fig.axes[1]
    assert len(top.collections) == n                        # one scatter per drone
    np.testing.assert_allclose([c.get_facecolor()[0] for c in top.collections], rgba)
