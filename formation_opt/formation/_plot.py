"""formations.png: a 3D view and a top view of every waypoint's formation.

3D axes are equal-aspect (a cable's tilt looks like its tilt), with at most five ticks per
axis so narrow missions keep readable labels. Waypoints at one place share one label. The
legend names the payload, the predicted drones and the references. The top view draws the
safe-distance circles (radius d_s/2) of one waypoint only: the one whose closest pair is
nearest to its safe distance.

The payload is drawn as its outline (:func:`payload_outline`: the convex hull of the attachment
points in the payload's plane, so a grid of attachments is a rectangle, not a zig-zag in drone
order) and its centre as a square; when some attachment points are off the outline (a grid's
inner ones), every attachment point is also marked with a dot.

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


OUTLINE_REL_TOL = 1e-9   # spread below this fraction of the largest: a degenerate direction


def payload_outline(attachments_m: np.ndarray) -> np.ndarray:
    """Indices of the attachment points on the payload's outline, in order around it.

    The outline is the convex hull of the attachment points in the payload's plane: the plane
    through their centroid spanned by their two principal directions (the plane of a plate's
    attachments, whatever its height in the payload frame), computed with
    ``scipy.spatial.ConvexHull`` on the 2-D coordinates in that plane. Interior points (a grid's
    inner attachments) and points on a side between two corners are left out.

    Parameters
    ----------
    attachments_m : ndarray, shape (n, 3)
        ``r_i`` in the payload frame (``Payload.attachments_m``).

    Returns
    -------
    ndarray of int, shape (m,)
        Point indices, counter-clockwise seen from the plane normal with a non-negative
        payload-frame z (seen from above for a level payload), starting at the lowest index.
        Degenerate payloads: one index when every point coincides (a point mass, or a single
        cable), the two extreme points when they lie on one line (two attachments, a bar).
    """
    from scipy.spatial import ConvexHull, QhullError

    r = np.asarray(attachments_m, float).reshape(-1, 3)
    if len(r) == 0:
        return np.zeros(0, dtype=int)
    c = r - r.mean(axis=0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    scale = float(s[0]) if len(s) else 0.0
    if scale <= OUTLINE_REL_TOL * max(1.0, float(np.abs(r).max())):
        return np.zeros(1, dtype=int)                    # one point (a point mass)
    u, v = vt[0], vt[1] if len(vt) > 1 else np.zeros(3)
    if np.cross(u, v) @ np.array([0.0, 0.0, 1.0]) < 0:
        v = -v                                          # counter-clockwise seen from +z
    xy = c @ np.stack([u, v]).T
    idx = None
    if len(r) >= 3 and s[1] > OUTLINE_REL_TOL * scale:
        try:
            idx = ConvexHull(xy).vertices               # counter-clockwise in 2-D (scipy)
        except QhullError:                              # numerically on one line
            idx = None
    if idx is None:                                     # on one line: its two extreme points
        idx = np.array([int(np.argmin(xy[:, 0])), int(np.argmax(xy[:, 0]))])
        return np.sort(idx)
    idx = np.asarray(idx, dtype=int)
    return np.roll(idx, -int(np.argmin(idx)))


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
    # and references, the attachment points), NaN-separated: the picture of one artist per waypoint and drone, drawn
    # in a fraction of the time. Scatters are not depth-shaded (single points never were).
    nan = np.full((1, 3), np.nan)
    hull = payload_outline(system.payload.attachments_m)
    ring = np.append(hull, hull[0]) if len(hull) > 2 else hull   # a polygon closes
    # the attachment points get markers when some are off the outline (a grid's inner ones);
    # otherwise the outline's corners are the attachment points, drawn as they always were
    att = system.payload.attachments_m
    marked = bool(np.linalg.norm(att[:, None] - att[hull][None], axis=2).min(axis=1).max() > 1e-9)
    outline, centres, cables, drones, refs = [], [], [[] for _ in range(system.n)], [], []
    hooks = []
    for k, (w, f) in enumerate(zip(system.waypoints, mission.formations)):
        p = attachment_points(system, w.position_m, w.rotation)
        outline += [p[ring], nan]
        hooks.append(p)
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
    if marked:                             # the attachment points, last of the collections
        hk = np.concatenate(hooks)
        ax3.scatter(*hk.T, color="0.3", marker=".", s=12, depthshade=False)
        ax2.scatter(hk[:, 0], hk[:, 1], color="0.3", marker=".", s=10)
    for xy, label in grouped_labels(np.array([w.position_m[:2] for w in system.waypoints])):
        ax2.annotate(label, xy, fontsize=8, color="0.3", xytext=(3, 3),
                     textcoords="offset points")
    pts = hooks + [f.positions_m for f in mission.formations if f.success]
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
    if marked:
        handles.insert(1, Line2D([], [], color="0.3", marker=".", ls="", label="attachment point"))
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
