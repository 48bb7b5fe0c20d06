"""The smooth path through the formations keeps the cables apart, not only the drones.

The smooth (flat) path of a segment (``trajectory._smooth``: the payload's wrench carried
exactly, the internal forces a polynomial in ``s`` fitted to the solved formations) kept only
the safe distances; the formations keep the cable clearance too, but the path between them did
not: a 50-drone ring's dynamic references came 40 mm from another cable where 50 mm were asked.
Here a 12-drone ring with a 0.22 m cable clearance moves 1 m and pitches 5 degrees; the
formations solved along it get a seeded internal-force perturbation (the noise of formations
along their flat directions). The path fitted without the clearance (the premise, computed
here) breaks it; with it, the path keeps it, checked at every dense sample by an exact
bounded least squares (``scipy.optimize.lsq_linear`` over the two cables' parameters), not by
the closed form the code uses.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

import formation_opt as fo
from conftest import ring_team_data
from formation_opt.trajectory._kinks import formation_forces
from formation_opt.trajectory._polynomial import PosePath
from formation_opt.trajectory._smooth import _grasp, smooth_static_path

CLEARANCE_M = 0.22


def _systems():
    d = ring_team_data(12)
    d["constraints"]["cable_clearance"] = CLEARANCE_M
    with_c = fo.system_from_dict(d, source="ring12_clearance.yaml")
    d["constraints"]["cable_clearance"] = 0.0
    return with_c, fo.system_from_dict(d, source="ring12.yaml")


def _least_clearance(system, pose, q, s):
    """Smallest cable-cable and drone-cable distance along the path: coarse samples find the
    candidates, an exact box-constrained least squares gives their distances."""
    pa = pose.position(s)[:, None, :] + np.einsum("kab,ib->kia", pose.rotation(s),
                                                  system.payload.attachments_m)
    u = np.linspace(0.0, 1.0, 21)
    n = system.n
    best = np.inf
    for k in range(len(s)):
        pts = pa[k][:, None, :] + u[None, :, None] * (q[k] - pa[k])[:, None, :]   # (n, 21, 3)
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                coarse = np.linalg.norm(pts[i][:, None] - pts[j][None, :], axis=-1).min()
                if coarse > CLEARANCE_M + 0.1:
                    continue
                dj = q[k, j] - pa[k, j]
                # drone i's centre against cable j
                r = lsq_linear(dj[:, None], q[k, i] - pa[k, j], bounds=(0.0, 1.0))
                best = min(best, float(np.sqrt(2 * r.cost)))
                if i < j:                    # cable i against cable j
                    A = np.stack([q[k, i] - pa[k, i], -dj], axis=1)
                    r = lsq_linear(A, pa[k, j] - pa[k, i], bounds=(0.0, 1.0))
                    best = min(best, float(np.sqrt(2 * r.cost)))
    return best


def test_the_smooth_path_keeps_the_cable_clearance():
    system, plain = _systems()
    p0, p1 = np.array([0.0, 0.0, 1.5]), np.array([1.0, 0.0, 1.8])
    pose = PosePath.between(p0, np.eye(3), p1, fo.rpy_to_matrix([0.0, 5.0, 0.0]))
    sk = np.linspace(0.0, 1.0, 7)
    forms = []
    with fo.FormationSolver(system, fo.SolverOptions(seed=0, progress=False)) as solver:
        f = None
        for t in sk:
            t1 = np.array([t])
            f = solver.solve(pose.position(t1)[0], pose.rotation(t1)[0], warm=f, refresh=0)
            assert f.success
            forms.append(f)
    forces = np.array([formation_forces(system, f) for f in forms])
    _, _, Nb = _grasp(system)
    rng = np.random.default_rng(3)
    for k in range(1, len(sk) - 1):
        forces[k] += 0.3 * (Nb @ rng.normal(size=Nb.shape[1])).reshape(-1, 3)

    fine = np.linspace(0.0, 1.0, 121)
    without = smooth_static_path(plain, pose, sk, forces, 5e-4)
    assert without is not None
    assert _least_clearance(system, pose, without[0](fine), fine) < CLEARANCE_M - 0.01  # premise

    kept = smooth_static_path(system, pose, sk, forces, 5e-4)
    assert kept is not None
    q = kept[0](fine)
    assert _least_clearance(system, pose, q, fine) >= CLEARANCE_M - 1e-3
    ii, jj = np.triu_indices(system.n, 1)
    assert np.linalg.norm(q[:, ii] - q[:, jj], axis=-1).min() >= 0.7 - 1e-3      # safe distance
    pa = pose.position(fine)[:, None, :] + np.einsum("kab,ib->kia", pose.rotation(fine),
                                                     system.payload.attachments_m)
    assert np.abs(np.linalg.norm(q - pa, axis=-1) - system.cable_lengths_m).max() < 1e-3
