"""The three trajectory figures of ``formation-opt solve``: trajectory_3d.png,
trajectory_time.png and power.png (README, "Output files").

Up to :data:`~formation_opt.formation.SMALL_TEAM` drones each figure names every drone in a
legend, in matplotlib's default colours. A larger team gets one colour per drone from a
perceptually ordered colormap (no colour repeats) and a colorbar labelled "drone" beside the
axes instead of a legend (50 names spilled out of the axes and behind the other subplots, or
were cut off); every drone is drawn, the reference lines thinner as the team grows.
"""

from __future__ import annotations

import numpy as np

from ..formation import SMALL_TEAM, drone_colorbar, drone_colors, equal_aspect_3d
from ..model import attachment_points
from ._build import Trajectory

FIGURES = ("trajectory_3d.png", "trajectory_time.png", "power.png")
REJECTED_TITLE = "(rejected: NOT FLYABLE)"   # appended to the titles of a rejected trajectory


def _title(text: str, rejected: bool, sep: str = " ") -> str:
    """A figure title, marked when the dense check rejected the trajectory (the figures are
    kept beside ``rejected/`` and must not be taken for a flyable trajectory's); ``sep``
    ``"\\n"`` puts the mark on its own line where the title fills the width."""
    return text + sep + REJECTED_TITLE if rejected else text


def _waypoint_lines(ax, times_s) -> None:
    """Grey full-height lines at the waypoint times: one collection (was one line each)."""
    ax.vlines(times_s, 0, 1, transform=ax.get_xaxis_transform(), colors="0.8", lw=0.6, zorder=0)


def _line_width(n: int, small: float) -> float:
    """``small`` up to SMALL_TEAM drones, thinner for larger teams (0.5 of it at 40 and more)."""
    return small if n <= SMALL_TEAM else small * max(0.5, 1 - (n - SMALL_TEAM) / 60)


def _team(traj: Trajectory) -> tuple:
    """``(system, names, n, large, colors)`` of the figures (a colorbar above SMALL_TEAM)."""
    sysm = traj.system
    return sysm, sysm.names, sysm.n, sysm.n > SMALL_TEAM, drone_colors(sysm.n)


def figure_3d(traj: Trajectory, pl: dict[str, np.ndarray], *, rejected: bool = False):
    """trajectory_3d.png: payload, references, predicted drones, cables at the waypoints.

    ``pl`` holds the sampled mission: ``t`` (T,), ``pos`` (T, 3) payload, ``ref`` / ``q`` /
    ``vel`` (T, n, 3) references, predicted drones and reference velocities, ``yaw`` (T, n)
    and ``thrust`` (T, n) in N (the same for :func:`figure_time` and :func:`figure_power`).
    ``rejected``: the dense check failed; the title says so (also for the other two figures).
    Returns a matplotlib Figure (no pyplot).
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    sysm, names, n, large, colors = _team(traj)
    fig = Figure(figsize=(8, 7))
    if large:                                     # room on the right for the drone colorbar
        fig.subplots_adjust(left=0.0, right=0.86)
    ax = fig.add_subplot(projection="3d")
    ax.plot(*pl["pos"].T, color="k", lw=2, label="payload")
    lw_ref, lw_q = _line_width(n, 1.2), _line_width(n, 0.8)
    for i, name in enumerate(names):
        ax.plot(*pl["ref"][:, i].T, color=colors[i], lw=lw_ref, label=f"{name} reference")
        ax.plot(*pl["q"][:, i].T, color=colors[i], lw=lw_q, ls="--")
    forms = [traj.segments[0].path.formations[0]] + [f.path.formations[-1] for f in traj.segments]
    cables = []                                   # one NaN-separated line: fast to draw
    for form in forms:
        p = attachment_points(sysm, form.position_m, form.rotation)
        for i in range(n):
            cables += [p[i], form.positions_m[i], np.full(3, np.nan)]
    ax.plot(*np.array(cables).T, color="0.6", lw=0.6)
    point_colors = np.tile(colors, (len(forms), 1))
    ax.scatter(*np.concatenate([f.references_m for f in forms]).T, c=point_colors, s=12)
    ax.scatter(*np.concatenate([f.positions_m for f in forms]).T, c=point_colors, s=14,
               marker="x")
    allp = np.concatenate([pl["pos"], pl["ref"].reshape(-1, 3), pl["q"].reshape(-1, 3)])
    equal_aspect_3d(ax, allp)                     # equal scale: cable tilts look right
    handles = [Line2D([], [], color="k", lw=2, label="payload"),
               Line2D([], [], color="0.4", lw=1.2, marker="o", label="reference"),
               Line2D([], [], color="0.4", lw=0.8, ls="--", marker="x", label="predicted drone"),
               Line2D([], [], color="0.6", lw=0.6, label="cables at waypoints")]
    if not large:
        handles += [Line2D([], [], color=colors[i], lw=1.2, label=name)
                    for i, name in enumerate(names)]
    ax.legend(handles=handles, fontsize=7, loc="upper left")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(_title("References (solid, dots), predicted drones (dashed, x), cables at "
                        "waypoints", rejected, "\n"))
    if large:
        drone_colorbar(fig, names, colors, cax=fig.add_axes((0.88, 0.15, 0.018, 0.7)))
    return fig


def figure_time(traj: Trajectory, pl: dict[str, np.ndarray], *, rejected: bool = False):
    """trajectory_time.png: position, velocity, yaw, yaw rate and thrust fraction against t."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    sysm, names, n, large, colors = _team(traj)
    t, thrust, wt = pl["t"], pl["thrust"], traj.waypoint_times
    fig = Figure(figsize=(12, 9))
    fig.subplots_adjust(left=0.07, right=0.9 if large else 0.98, top=0.94, bottom=0.07,
                        wspace=0.3, hspace=0.15)
    axs = fig.subplots(3, 3, sharex=True)
    lw = _line_width(n, 1.5)                      # matplotlib's default width for small teams
    for k, ax_name in enumerate("xyz"):
        for i, name in enumerate(names):
            axs[0, k].plot(t, pl["ref"][:, i, k], color=colors[i], lw=lw, label=name)
            axs[1, k].plot(t, pl["vel"][:, i, k], color=colors[i], lw=lw)
        axs[0, k].set_ylabel(f"{ax_name} reference [m]")
        axs[1, k].set_ylabel(f"v{ax_name} [m/s]")
        for r in range(2):
            _waypoint_lines(axs[r, k], wt)
    # third row: yaw of every reference, its rate, and the thrust fraction (margins)
    yaw = np.unwrap(pl["yaw"], axis=0)
    rate = np.gradient(yaw, t, axis=0) if len(t) > 2 else np.zeros_like(yaw)
    frac = thrust / sysm.max_thrusts_n[None, :]
    for i in range(n):
        axs[2, 0].plot(t, np.degrees(yaw[:, i]), color=colors[i], lw=lw)
        axs[2, 1].plot(t, np.degrees(rate[:, i]), color=colors[i], lw=lw)
        axs[2, 2].plot(t, 100 * frac[:, i], color=colors[i], lw=lw)
    axs[2, 2].axhline(80, color="r", lw=0.8, ls=":")
    for k, lab in enumerate(("yaw [deg]", "yaw rate [deg/s]", "thrust / max_thrust [%]")):
        axs[2, k].set_ylabel(lab)
        axs[2, k].set_xlabel("t [s]")
        _waypoint_lines(axs[2, k], wt)
    for a in axs.ravel():
        a.yaxis.set_major_locator(MaxNLocator(5))
    if large:
        drone_colorbar(fig, names, colors, cax=fig.add_axes((0.92, 0.07, 0.012, 0.87)))
    else:
        axs[0, 0].legend(fontsize=7)
    fig.suptitle(_title("Drone references: position, velocity, yaw; thrust fraction (waypoints: "
                        "grey lines, dotted: 80 %)", rejected))
    return fig


def figure_power(traj: Trajectory, pl: dict[str, np.ndarray], *, rejected: bool = False):
    """power.png: total and per-drone power along the mission."""
    from matplotlib.figure import Figure

    sysm, names, n, large, colors = _team(traj)
    t, thrust, wt = pl["t"], pl["thrust"], traj.waypoint_times
    fig = Figure(figsize=(9, 6))
    fig.subplots_adjust(left=0.1, right=0.88 if large else 0.98, top=0.93, bottom=0.09,
                        hspace=0.08)
    ax_tot, ax = fig.subplots(2, 1, sharex=True)
    power = sysm.power_coeffs[None, :] * thrust ** 1.5
    ax_tot.plot(t, power.sum(axis=1), color="k", lw=1.5, label="total")
    lw = _line_width(n, 1.0)
    for i, name in enumerate(names):
        ax.plot(t, power[:, i], color=colors[i], lw=lw, label=name)
    for a in (ax_tot, ax):
        _waypoint_lines(a, wt)
    ax_tot.legend(fontsize=7, ncol=2)
    if large:
        box = ax.get_position()
        drone_colorbar(fig, names, colors, cax=fig.add_axes((0.9, box.y0, 0.015, box.height)))
    else:
        ax.legend(fontsize=7, ncol=2)
    ax_tot.set_ylabel("total [W]")
    ax.set_ylabel("per drone [W]")
    ax.set_xlabel("t [s]")
    ax_tot.set_title(_title(r"Power along the mission, $\xi_i\,\|\mu_i + m_i a_i\|^{1.5}$ "
                            "(quasi-static thrust plus m a)", rejected))
    return fig
