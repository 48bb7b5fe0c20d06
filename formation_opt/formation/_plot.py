"""formations.png: a 3D view and a top view of every waypoint's formation.

3D axes are equal-aspect (a cable's tilt looks like its tilt), with at most five ticks per
axis so narrow missions keep readable labels. Waypoints at one place share one label. The
legend names the payload, the predicted drones and the references. The top view draws the
safe-distance circles (radius d_s/2) of one waypoint only: the one whose closest pair is
nearest to its safe distance.

Drone colours (:func:`drone_colors`, shared with the trajectory figures): a team of up to
:data:`SMALL_TEAM` drones gets matplotlib's ten distinct default colours and a legend naming
every drone; a larger team gets one colour per drone from a perceptually ordered colormap
(no colour repeats) and a colorbar labelled "drone" instead of a legend (:func:`drone_colorbar`),
so figures stay legible from 3 to 100 drones.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points
from ._mission import MissionResult

SMALL_TEAM = 10          # up to this many drones: tab10 colours and a per-drone legend
LARGE_TEAM_CMAP = "viridis"
LARGE_TEAM_RANGE = (0.0, 0.9)   # viridis' last tenth is too pale on white


def drone_colors(n: int) -> np.ndarray:
    """One RGBA colour per drone, shape (n, 4); all distinct.

    Up to :data:`SMALL_TEAM` drones: the default colour cycle (``C0``...``C9``, i.e. tab10),
    as the figures always used. Above: :data:`LARGE_TEAM_CMAP` sampled evenly in drone order
    (a colour repeated every ten drones made uav1, uav11, uav21... look the same).
    """
    from matplotlib import colormaps

    if n <= SMALL_TEAM:
        return colormaps["tab10"](np.arange(n))
    return colormaps[LARGE_TEAM_CMAP](np.linspace(*LARGE_TEAM_RANGE, n))


def colorbar_ticks(n: int, max_ticks: int = 11) -> list[int]:
    """Drone numbers (1-based) to label on a colorbar of ``n`` drones: 1, n and round steps."""
    step = next(s for s in (1, 2, 5, 10, 20, 25, 50, 100, 200, 500, 1000, 10 ** 9)
                if n // s + 2 <= max_ticks)
    ticks = {1, n} | {k for k in range(step, n, step) if k - 1 >= step / 2 and n - k >= step / 2}
    return sorted(ticks)


def drone_colorbar(fig, names, colors, **kwargs):
    """A discrete colorbar keying ``colors`` (one per drone) to drone ``names``.

    One colour band per drone, labelled "drone", ticks named after the drones at
    :func:`colorbar_ticks`. ``kwargs`` go to ``fig.colorbar`` (``ax=`` or ``cax=``...).
    Returns the colorbar.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import BoundaryNorm, ListedColormap

    n = len(names)
    sm = ScalarMappable(norm=BoundaryNorm(np.arange(n + 1) + 0.5, n),
                        cmap=ListedColormap(np.asarray(colors)))
    cb = fig.colorbar(sm, **kwargs)
    ticks = colorbar_ticks(n)
    cb.set_ticks(ticks, labels=[names[k - 1] for k in ticks])
    cb.ax.tick_params(labelsize=7)
    cb.ax.minorticks_off()
    cb.set_label(f"drone ({n}, in system order)")
    return cb


def equal_aspect_3d(ax, points: np.ndarray, nbins: int = 5) -> None:
    """Equal scale on the three axes of ``ax`` around ``points`` (shape (N, 3))."""
    from matplotlib.ticker import MaxNLocator

    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        half = max(0.5 * float(np.max(hi - lo)), 0.05) * 1.05
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins))


def grouped_labels(xy: np.ndarray, tol: float = 0.01) -> list[tuple[np.ndarray, str]]:
    """``wpK`` labels, one per distinct place: waypoints within ``tol`` share one label."""
    groups: list[tuple[np.ndarray, list[int]]] = []
    for k, p in enumerate(np.asarray(xy, float)):
        for g in groups:
            if np.linalg.norm(g[0] - p) <= tol:
                g[1].append(k)
                break
        else:
            groups.append((p, [k]))
    return [(p, ", ".join(f"wp{k}" for k in ks)) for p, ks in groups]


def tightest_waypoint(system: System, mission: MissionResult) -> int | None:
    """The solved waypoint whose closest drone pair is nearest to its safe distance."""
    ds = system.constraints.safe_distance_m
    iu = np.triu_indices(system.n, 1)
    best, arg = np.inf, None
    for k, f in enumerate(mission.formations):
        if not f.success:
            continue
        q = f.positions_m
        d = np.linalg.norm(q[:, None] - q[None], axis=2)[iu]
        slack = float(np.min(d - ds[iu])) if len(d) else np.inf
        if slack < best:
            best, arg = slack, k
    return arg


def plot_formations(system: System, mission: MissionResult):
    """Figure: 3D view and top view of every waypoint's formation (matplotlib Figure)."""
    from matplotlib.figure import Figure  # no pyplot: never touches the user's backend
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    colors = drone_colors(system.n)
    ds = system.constraints.safe_distance_m
    radius = np.array([ds[i][np.arange(system.n) != i].max() / 2 if system.n > 1 else 0
                       for i in range(system.n)])
    th = np.linspace(0, 2 * np.pi, 60)
    circled = tightest_waypoint(system, mission)
    # One artist per series (payload outlines, payload centres, each drone's cables, positions
    # and references), NaN-separated: the picture of one artist per waypoint and drone, drawn
    # in a fraction of the time. Scatters are not depth-shaded (single points never were).
    nan = np.full((1, 3), np.nan)
    outline, centres, cables, drones, refs = [], [], [[] for _ in range(system.n)], [], []
    for k, (w, f) in enumerate(zip(system.waypoints, mission.formations)):
        p = attachment_points(system, w.position_m, w.rotation)
        outline += [p, p[:1], nan]
        centres.append(w.position_m)
        if not f.success:
            ax3.text(*w.position_m, f" wp{k}: {f.status.value}", color="red", fontsize=8)
            continue
        for i in range(system.n):
            cables[i] += [p[i], f.positions_m[i], nan[0]]
        drones.append(f.positions_m)
        refs.append(f.references_m)
        if k == circled:
            for i in range(system.n):
                if radius[i] > 0:
                    q = f.positions_m[i]
                    ax2.plot(q[0] + radius[i] * np.cos(th), q[1] + radius[i] * np.sin(th),
                             color=colors[i], lw=0.6, ls="--")
    outline = np.concatenate(outline)
    ax3.plot(*outline.T, color="0.3", lw=1.5)
    ax2.plot(outline[:, 0], outline[:, 1], color="0.3", lw=1.0)
    ax3.scatter(*np.array(centres).T, color="k", marker="s", s=20, depthshade=False)
    for i in range(system.n):
        if not cables[i]:
            continue
        c = np.array(cables[i])
        q = np.array([d[i] for d in drones])
        qr = np.array([r[i] for r in refs])
        ax3.plot(*c.T, color=colors[i], lw=1)
        ax3.scatter(*q.T, color=colors[i], s=30, depthshade=False)
        ax3.scatter(*qr.T, color=colors[i], s=15, marker="x", depthshade=False)
        ax2.plot(c[:, 0], c[:, 1], color=colors[i], lw=0.8)
        ax2.scatter(q[:, 0], q[:, 1], color=colors[i], s=25)
    for xy, label in grouped_labels(np.array([w.position_m[:2] for w in system.waypoints])):
        ax2.annotate(label, xy, fontsize=8, color="0.3", xytext=(3, 3),
                     textcoords="offset points")
    pts = [attachment_points(system, w.position_m, w.rotation) for w in system.waypoints]
    pts += [f.positions_m for f in mission.formations if f.success]
    pts += [f.references_m for f in mission.formations if f.success]
    equal_aspect_3d(ax3, np.vstack(pts))
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("formations (equal scale)")
    handles = [Line2D([], [], color="0.3", marker="s", mfc="k", lw=1.5, label="payload"),
               Line2D([], [], color="0.5", marker="o", ls="", label="predicted drone"),
               Line2D([], [], color="0.5", marker="x", ls="", label="reference"),
               Line2D([], [], color="0.5", lw=1, label="cable")]
    if system.n <= SMALL_TEAM:
        handles += [Line2D([], [], color=colors[i], marker="o", ls="", label=system.names[i])
                    for i in range(system.n)]
    ax3.legend(handles=handles, loc="upper left", fontsize=7)
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.xaxis.set_major_locator(MaxNLocator(6))
    ax2.yaxis.set_major_locator(MaxNLocator(6))
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    circ = f" at wp{circled}, the closest pair" if circled is not None and radius.max() > 0 else ""
    ax2.set_title(f"top view (dashed: half safe distance{circ})")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    if system.n > SMALL_TEAM:                     # every drone keyed, beside the top view
        fig.subplots_adjust(right=0.9)
        box = ax2.get_position()
        drone_colorbar(fig, system.names, colors,
                       cax=fig.add_axes((0.92, box.y0, 0.012, box.height)))
    return fig
