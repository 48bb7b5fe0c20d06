"""formations.png draws one artist per series (not one per waypoint and drone), and every
waypoint's payload, drones and references are still in it, at the solved positions."""

from __future__ import annotations

import numpy as np

import formation_opt as fo
from conftest import DATA


def test_one_collection_per_series_with_every_point():
    from formation_opt.formation._plot import plot_formations

    system = fo.load_system(DATA / "crazyflie_3.yaml")
    mission = fo.solve_mission(system, fo.SolverOptions(starts=4, seed=0))
    ok = [f for f in mission.formations if f.success]
    assert len(ok) == len(mission.formations) >= 4
    ax3, ax2 = plot_formations(system, mission).axes[:2]
    n, K = system.n, len(ok)
    # 3D: payload centres + per drone (positions, references); top view: per drone positions
    assert len(ax3.collections) == 1 + 2 * n and len(ax2.collections) == n
    pts = [np.column_stack(c._offsets3d) for c in ax3.collections]
    np.testing.assert_allclose(pts[0], [w.position_m for w in system.waypoints])
    for i in range(n):
        np.testing.assert_allclose(pts[1 + 2 * i], [f.positions_m[i] for f in ok])
        np.testing.assert_allclose(pts[2 + 2 * i], [f.references_m[i] for f in ok])
        np.testing.assert_allclose(ax2.collections[i].get_offsets(),
                                   [f.positions_m[i][:2] for f in ok])
    # lines: one payload outline and one cable line per drone in 3D (NaN between waypoints)
    solid3 = ax3.get_lines()
    assert len(solid3) == 1 + n
    cable = np.column_stack(solid3[1].get_data_3d())
    assert np.isnan(cable).any(axis=1).sum() == K
    ends = cable[~np.isnan(cable).any(axis=1)].reshape(K, 2, 3)[:, 1]
    np.testing.assert_allclose(ends, [f.positions_m[0] for f in ok])
    assert len(ax3.texts) == 0                            # no failed-waypoint labels
