"""A finished study's outputs: ``results.parquet``, the summary and one figure per kind."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import Status
from ._spec import GRID_KEYS, StudySpec

PERCENTILES = (50, 95, 99)


def _stats(x) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0}
    out = {f"p{p}": float(np.percentile(x, p)) for p in PERCENTILES}
    out.update(n=int(len(x)), mean=float(x.mean()), max=float(x.max()), min=float(x.min()))
    return out


def consolidate(spec: StudySpec, parts: list[Path], *, plot: bool = True):
    """Join the parts (in task order) into the final table; summary and figure, in memory.

    Returns
    -------
    blobs : list of (str, bytes)
        ``results.parquet`` and (``plot``) ``study.png``, to be written with ``summary.json`` as
        one set (:func:`formation_opt.core.atomic_write_set`): a failure before the write leaves
        the folder's previous set as it was, never half of a new one.
    summary : dict
    n_rows, n_failed : int
    """
    import io

    import pandas as pd

    frame = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
    if spec.kind == "grid":
        frame = _grid_order(spec, frame)
    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    blobs = [("results.parquet", buf.getvalue())]
    ok_col = "holdable" if spec.kind == "failure" else "success"
    n_failed = int((~frame[ok_col].astype(bool)).sum())
    summary = {"success": True, "status": Status.OPTIMAL.value, "kind": spec.kind,
               "study": spec.source, "mission": spec.mission_source, "n_cases": spec.n_cases,
               "n_rows": int(len(frame)), "n_rows_not_successful": n_failed}
    summary["message"] = f"{len(frame)} rows, {n_failed} not successful"
    summary.update(_KIND[spec.kind](spec, frame))
    if plot:
        fig = _FIG[spec.kind](spec, frame)
        buf = io.BytesIO()   # (dpi and PNG compression as core.atomic_savefig)
        fig.savefig(buf, format="png", dpi=120, pil_kwargs={"compress_level": 3})
        blobs.append(("study.png", buf.getvalue()))
    return blobs, summary, int(len(frame)), n_failed


GRID_COLUMNS = ("case_id", *GRID_KEYS, "waypoint", "success", "status", "cost_w", "lower_bound_w",
                "gap", "max_thrust_fraction", "min_distance_m", "solve_time_s", "message",
                "case_time_s")


def _grid_order(spec: StudySpec, frame):
    """Rows in grid order (waypoints in study order within a case), columns in a fixed order:
    the table does not depend on how the cases were split into tasks or resumed."""
    from ._cases import case_id

    rank = {case_id(p): j for j, p in enumerate(spec.grid_points())}
    frame = frame.drop_duplicates(["case_id", "waypoint"])
    order = frame["case_id"].map(rank)
    frame = frame.iloc[np.argsort(order.to_numpy(), kind="stable")].reset_index(drop=True)
    cols = [c for c in GRID_COLUMNS if c in frame] + [c for c in frame if c not in GRID_COLUMNS]
    return frame[cols]


def _grid_summary(spec: StudySpec, frame) -> dict:
    best = []
    for k, sub in frame[frame["success"].astype(bool)].groupby("waypoint"):
        row = sub.loc[sub["cost_w"].idxmin()]
        best.append({"waypoint": int(k), "cost_w": float(row["cost_w"]),
                     **{g: (int(row[g]) if g == "n_drones" else float(row[g]))
                        for g in GRID_KEYS if g in sub}})
    feas = {}
    for g in (g for g in GRID_KEYS if g in frame):
        feas[g] = {str(v): float(sub["success"].astype(bool).mean())
                   for v, sub in frame.groupby(g)}
    return {"grid": {g: list(v) for g, v in spec.grid.items()}, "best_per_waypoint": best,
            "feasible_fraction_by_value": feas}


def _mc_summary(spec: StudySpec, frame) -> dict:
    out = {"sigma": spec.sigma, "seed": spec.seed, "per_waypoint": []}
    for k, sub in frame.groupby("waypoint"):
        out["per_waypoint"].append({
            "waypoint": int(k), "settled_fraction": float(sub["success"].astype(bool).mean()),
            "payload_position_error_m": _stats(sub["payload_position_error_m"]),
            "payload_orientation_error_deg": _stats(sub["payload_orientation_error_deg"]),
            "thrust_margin": _stats(sub["thrust_margin"]),
            "cases_over_thrust_limit": int((sub["max_thrust_fraction"] > 1).sum()),
            "cases_with_slack_cable": int((sub["n_slack"] > 0).sum())})
    return out


def _failure_summary(spec: StudySpec, frame) -> dict:
    rows = []
    for _, r in frame.iterrows():
        rows.append({"waypoint": int(r["waypoint"]), "failed_drone": r["failed_drone"],
                     "holdable": bool(r["holdable"]),
                     "survivable_at_rest": bool(r.get("survivable_at_rest", False)),
                     "cost_w": None if not np.isfinite(r.get("cost_w", np.nan)) else float(r["cost_w"])})
    return {"failed_drone_model": spec.failed_drone, "cases": rows,
            "all_holdable": bool(frame["holdable"].astype(bool).all()),
            "all_survivable_at_rest": bool(frame.get("survivable_at_rest", frame["holdable"])
                                           .astype(bool).all())}


def _figure(nrows: int, ncols: int, width: float = 4.0):
    from matplotlib.figure import Figure  # no pyplot: never touches the user's backend

    fig = Figure(figsize=(width * ncols, 3.4 * nrows))
    return fig, [fig.add_subplot(nrows, ncols, i + 1) for i in range(nrows * ncols)]


def _grid_figure(spec: StudySpec, frame):
    keys = [g for g in GRID_KEYS if g in frame]
    fig, axes = _figure(1, len(keys))
    ok = frame[frame["success"].astype(bool)]
    for ax, g in zip(axes, keys):
        for k, sub in ok.groupby("waypoint"):
            best = sub.groupby(g)["cost_w"].min()
            ax.plot(best.index, best.values, "o-", ms=4, label=f"wp {k}")
        bad = frame[~frame["success"].astype(bool)]
        if len(bad):
            ax.plot(bad[g], np.full(len(bad), np.nan), "x")
        ax.set_xlabel(g)
        ax.set_ylabel("best hover power [W]")
        ax.grid(alpha=0.3)
    if ok["waypoint"].nunique() <= 8:
        axes[0].legend(fontsize=7)
    fig.suptitle("grid study: lowest power over the other parameters (infeasible points omitted)")
    fig.tight_layout()
    return fig


def _mc_figure(spec: StudySpec, frame):
    fig, axes = _figure(1, 3)
    cols = [("payload_position_error_m", 1e3, "payload position error [mm]"),
            ("payload_orientation_error_deg", 1.0, "payload orientation error [deg]"),
            ("thrust_margin", 100.0, "thrust margin [% of max_thrust]")]
    for ax, (c, scale, label) in zip(axes, cols):
        for k, sub in frame.groupby("waypoint"):
            x = sub[c].to_numpy(float) * scale
            ax.hist(x[np.isfinite(x)], bins=40, histtype="step", label=f"wp {k}")
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
        ax.grid(alpha=0.3)
    if frame["waypoint"].nunique() <= 8:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"Monte Carlo: {spec.n_cases} cases flying the nominal references")
    fig.tight_layout()
    return fig


def _failure_figure(spec: StudySpec, frame):
    fig, (ax,) = _figure(1, 1, width=7.0)
    drones = list(dict.fromkeys(frame["failed_drone"]))
    wps = sorted(frame["waypoint"].unique())
    code = np.zeros((len(wps), len(drones)))
    for _, r in frame.iterrows():
        i, j = wps.index(r["waypoint"]), drones.index(r["failed_drone"])
        code[i, j] = 2 if r.get("survivable_at_rest", False) else (1 if r["holdable"] else 0)
    ax.imshow(code, cmap="RdYlGn", vmin=0, vmax=2, aspect="auto")
    ax.set_xticks(range(len(drones)), drones, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(wps)), [f"wp {k}" for k in wps], fontsize=8)
    ax.set_xlabel("failed drone")
    ax.set_title("N-1: red cannot hold, yellow holdable after re-planning, green survives at rest")
    fig.tight_layout()
    return fig


_KIND = {"grid": _grid_summary, "monte_carlo": _mc_summary, "failure": _failure_summary}
_FIG = {"grid": _grid_figure, "monte_carlo": _mc_figure, "failure": _failure_figure}
