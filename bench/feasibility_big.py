"""Is a generated large team feasible at all? Packing bound and an explicit construction.

For ``bench_formation.make_system(n)`` (or ``--layout spaced``):

1. **Packing bound.** Every drone lies on the sphere of radius ``l_i`` about its attachment, and
   drones are pairwise at least ``d`` apart, so the balls of radius ``d/2`` about them are
   disjoint and lie in ``Omega + B(d/2)``, where ``Omega`` is the union of the cable spheres
   (above the payload: ``z >= 0``; the bound is also given without that restriction). Their
   number is at most ``delta * vol(Omega + B(d/2)) / vol(B(d/2))`` with the Kepler density
   ``delta = pi / sqrt(18)`` (a heuristic bound for a finite region, not a proof). The volume
   is estimated by Monte Carlo (seeded).
2. **Construction.** Cable directions that keep every pair at ``d`` (a penalty on the overlap
   of all pairs, minimised with scipy L-BFGS-B from an outward splay with alternating tilts),
   then the tensions from a linear program (force and moment balance, ``T_i >= 0``, thrust
   bound as a box); the result is checked with ``formation_opt.verify_formation``.

    python bench/feasibility_big.py --sizes 100 200
    python bench/feasibility_big.py --sizes 200 --layout spaced
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import linprog, minimize  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench_formation import make_system  # noqa: E402

import formation_opt as fo  # noqa: E402

POS = np.array([0.0, 0.0, 1.0])
KEPLER = np.pi / np.sqrt(18.0)


def packing_bound(s: fo.System, samples: int = 400_000, seed: int = 0) -> dict:
    p = fo.attachment_points(s, np.zeros(3), np.eye(3))
    L = s.cable_lengths_m
    d = float(np.max(s.constraints.safe_distance_m))
    rng = np.random.default_rng(seed)
    lo = p.min(axis=0) - L.max() - d
    hi = p.max(axis=0) + L.max() + d
    box = float(np.prod(hi - lo))
    inside_all = np.zeros(samples, bool)
    inside_up = np.zeros(samples, bool)
    for c in range(0, samples, 20_000):
        x = rng.uniform(lo, hi, (min(20_000, samples - c), 3))
        r = np.linalg.norm(x[:, None, :] - p[None, :, :], axis=2)
        near = np.abs(r - L[None, :]) <= d / 2        # within d/2 of sphere i (whole sphere)
        inside_all[c:c + len(x)] = near.any(axis=1)
        # upper hemisphere only: the closest point of the upper half of sphere i
        up = near & (x[:, 2:3] >= -d / 2)
        inside_up[c:c + len(x)] = up.any(axis=1)
    ball = 4.0 / 3.0 * np.pi * (d / 2) ** 3
    v_all = box * inside_all.mean()
    v_up = box * inside_up.mean()
    return {"n": s.n, "d_m": d, "volume_all_m3": v_all, "volume_up_m3": v_up,
            "max_drones_all": KEPLER * v_all / ball, "max_drones_up": KEPLER * v_up / ball,
            "needed_fraction_up": s.n * ball / v_up}


def lattice_start(p, L, d, rad, tan, rng) -> np.ndarray:
    """Angles of a start that puts the drones on distinct points of an FCC lattice (spacing d,
    random offset) near their cable spheres: a linear assignment of drones to lattice points
    (scipy ``linear_sum_assignment``, cost ``(|x - p_i| - l_i)^2``), each drone then moved
    onto its sphere towards its point."""
    from scipy.optimize import linear_sum_assignment

    lo = p.min(axis=0) - L.max()
    hi = p.max(axis=0) + L.max()
    a = d * np.sqrt(2.0)                       # cubic cell of the FCC lattice of spacing d
    g = [np.arange(lo[k] - a, hi[k] + a, a) for k in range(3)]
    cube = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    pts = (cube[:, None, :] + basis[None]).reshape(-1, 3) + rng.uniform(0, a, 3)
    pts = pts[pts[:, 2] >= p[:, 2].min() + 0.1]
    r = np.linalg.norm(pts[None, :, :] - p[:, None, :], axis=2)
    keep = np.any(np.abs(r - L[:, None]) < d, axis=0)
    pts, r = pts[keep], r[:, keep]
    cost = (r - L[:, None]) ** 2
    rows, cols = linear_sum_assignment(cost)
    u = pts[cols[np.argsort(rows)]] - p
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    b = np.arcsin(np.clip(np.sum(u * tan, axis=1), -1, 1))
    aa = np.arctan2(np.sum(u * rad, axis=1), u[:, 2])
    return np.clip(np.concatenate([aa, b]), -1.39, 1.39)


def construct(s: fo.System, seed: int = 0, margin: float = 1.03) -> dict:
    n = s.n
    p = fo.attachment_points(s, POS, np.eye(3))
    L = s.cable_lengths_m
    d = np.asarray(s.constraints.safe_distance_m) * margin
    iu, ju = np.triu_indices(n, 1)
    reach = np.linalg.norm(p[iu] - p[ju], axis=1) < L[iu] + L[ju] + d[iu, ju]
    iu, ju, dd = iu[reach], ju[reach], d[iu, ju][reach]
    c = p[:, :2] - p[:, :2].mean(axis=0)
    az0 = np.arctan2(c[:, 1], c[:, 0])
    rng = np.random.default_rng(seed)
    rad = np.stack([np.cos(az0), np.sin(az0), np.zeros(n)], 1)
    tan = np.stack([-np.sin(az0), np.cos(az0), np.zeros(n)], 1)
    z0 = lattice_start(p, L, float(np.max(d)), rad, tan, rng)

    def q_of(z):
        a, b = z[:n], z[n:]                      # radial and tangential tilt angles
        rad = np.stack([np.cos(az0), np.sin(az0), np.zeros(n)], 1)
        tan = np.stack([-np.sin(az0), np.cos(az0), np.zeros(n)], 1)
        u = (np.sin(a)[:, None] * np.cos(b)[:, None] * rad + np.sin(b)[:, None] * tan
             + (np.cos(a) * np.cos(b))[:, None] * np.array([0, 0, 1.0]))
        return p + L[:, None] * u

    def fg(z, eps=1e-6):
        q = q_of(z)
        dq = q[iu] - q[ju]
        r2 = np.sum(dq * dq, axis=1)
        v = np.maximum(dd ** 2 - r2, 0.0)
        f = float(np.sum(v ** 2)) + 1e-4 * float(np.sum(z ** 2))
        gq = np.zeros_like(q)
        w = (-4.0 * v)[:, None] * dq
        np.add.at(gq, iu, w)
        np.add.at(gq, ju, -w)
        g = np.zeros_like(z)
        a, b = z[:n], z[n:]
        rad = np.stack([np.cos(az0), np.sin(az0), np.zeros(n)], 1)
        tan = np.stack([-np.sin(az0), np.cos(az0), np.zeros(n)], 1)
        ez = np.array([0, 0, 1.0])
        du_da = (np.cos(a) * np.cos(b))[:, None] * rad - (np.sin(a) * np.cos(b))[:, None] * ez
        du_db = (-(np.sin(a) * np.sin(b)))[:, None] * rad + np.cos(b)[:, None] * tan \
            - (np.cos(a) * np.sin(b))[:, None] * ez
        g[:n] = L * np.sum(gq * du_da, axis=1)
        g[n:] = L * np.sum(gq * du_db, axis=1)
        return f, g + 2e-4 * z

    t = time.perf_counter()
    full = dd.copy()
    z = z0
    for frac in (0.4, 0.6, 0.8, 0.9, 1.0):     # continuation on the safe distance
        dd = frac * full
        z = minimize(fg, z, jac=True, method="L-BFGS-B", bounds=[(-1.4, 1.4)] * (2 * n),
                     options={"maxiter": 5000, "maxfun": 10000, "ftol": 1e-15,
                              "gtol": 1e-10}).x
    q = q_of(z)
    D = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(n) * 1e9
    worst = float(np.min(D - np.asarray(s.constraints.safe_distance_m) - np.eye(n) * 1e9 * 0))
    # tensions: LP, balance of force and moment on the payload, min sum T
    u = (q - p) / L[:, None]
    m = s.payload.mass_kg
    r = p - POS
    A = np.vstack([u.T, np.cross(r, u).T])
    b = np.concatenate([[0, 0, m * s.gravity], np.zeros(3)])
    tmax = np.sqrt(s.max_thrusts_n ** 2 - 0.0) - s.masses_kg * s.gravity   # |mg z + T u| <= max
    lp = linprog(np.ones(n), A_eq=A, b_eq=b, bounds=list(zip(np.zeros(n), tmax)), method="highs")
    out = {"n": n, "geometry_s": time.perf_counter() - t, "worst_pair_margin_m": worst,
           "lp_status": lp.status, "verified": False}
    if lp.status == 0:
        ver = fo.verify_formation(s, POS, np.eye(3), q, lp.x)
        out.update(verified=bool(ver.success), failed=list(ver.failed),
                   min_distance_m=float(D.min()))
        out["x"] = np.concatenate([q.ravel(), lp.x])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200])
    ap.add_argument("--layout", default="ring", choices=["ring", "spaced"])
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args(argv)
    for n in a.sizes:
        s = make_system(n, layout=a.layout)
        # as in bench_scale.py: no cable clearance, the safe distances are the question
        s = dataclasses.replace(s, constraints=dataclasses.replace(
            s.constraints, cable_clearance_m=0.0, rotor_radius_m=np.zeros(n)))
        b = packing_bound(s)
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in b.items()}, flush=True)
        for seed in range(a.seeds):
            c = construct(s, seed)
            c.pop("x", None)
            print("  construction:", {k: round(v, 4) if isinstance(v, float) else v
                                      for k, v in c.items()}, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
