"""Large teams: the cable pairs that are close in a start get their clearance rows before the
multistart runs (at the ring n = 50 every one of the 64 starts had broken a clearance without
them and was solved again). The pairs added are those within twice the clearance in a start,
computed here independently: exact distances between the cables (and from drones to cables) by
a bounded least squares over the closest points' parameters (scipy's lsq_linear)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

import formation_opt as fo
from conftest import ring_team_data


def _close_by_hand(system, pos, R, q, factor):
    p = pos + system.payload.attachments_m @ R.T
    c = system.constraints.cable_clearance_m
    rho = system.rotor_radii_m          # a drone's rotor disc keeps it from other cables
    out = set()
    n = system.n
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            dj = q[j] - p[j]
            r = lsq_linear(dj[:, None], q[i] - p[j], bounds=(0.0, 1.0))   # drone i, cable j
            if np.sqrt(2 * r.cost) < factor * (rho[i] + c):
                out.add(("cable_drone", i, j))
            if i < j and np.linalg.norm(p[i] - p[j]) >= c:                # cable i, cable j
                A = np.stack([q[i] - p[i], -dj], axis=1)
                r = lsq_linear(A, p[j] - p[i], bounds=(0.0, 1.0))
                if np.sqrt(2 * r.cost) < factor * c:
                    out.add(("cable_cable", i, j))
    return out


def test_cable_pairs_close_in_the_starts_get_rows_before_solving():
    d = ring_team_data(16)
    d["constraints"]["cable_clearance"] = 0.12
    system = fo.system_from_dict(d, source="ring16.yaml")
    pos, R = np.array([0.0, 0.0, 1.5]), np.eye(3)
    with fo.FormationSolver(system, fo.SolverOptions(seed=0, progress=False)) as solver:
        assert system.n > solver.options.large_team and solver.safe_pairs is not None
        rng = np.random.default_rng(5)
        x0s = [solver.random_start(rng, pos, R) for _ in range(4)]
        before = set(solver.clearance_pairs)
        solver._cover_starts(x0s, pos, R)
        expected = set().union(*(_close_by_hand(system, pos, R, x[:3 * system.n].reshape(-1, 3),
                                                2.0) for x in x0s))
        assert expected, "premise: some cables are close in these starts"
        assert solver.clearance_pairs == before | expected
        # the NLP carries them: a row per added pair in the clearance groups
        rows = sum(len(g.drones) for g in solver.nlp.groups
                   if g.name in ("cable_drone", "cable_cable"))
        assert rows == len(solver.clearance_pairs)
