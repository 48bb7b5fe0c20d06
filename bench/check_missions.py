"""Every bundled mission: each waypoint's answer against the best of 50 cold random starts.

``solve_mission(..., audit_starts=50)`` re-solves each waypoint from 50 fresh random starts
(seed + 1, independent of the mission's own draws) and reports whether the mission's cost
matches their best (the default warm-start and comparison policy in between).

    python bench/check_missions.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import formation_opt as fo  # noqa: E402

DATA = Path(__file__).resolve().parent.parent / "data"


def main() -> int:
    bad = 0
    for f in sorted(DATA.glob("*.yaml")):
        if f.name.startswith("study_"):   # design studies, not missions
            continue
        s = fo.load_system(f)
        if not getattr(s, "waypoints", None):
            continue
        t = time.perf_counter()
        m = fo.solve_mission(s, audit_starts=50)
        ok = m.success and all(a["matches"] for a in m.audit)
        bad += not ok
        print(f"{f.name:24s} n={s.n:2d} waypoints={len(s.waypoints):3d} "
              f"matches={sum(a['matches'] for a in m.audit)}/{len(m.audit)} "
              f"origins={[x.origin for x in m.formations]} {time.perf_counter() - t:.1f} s",
              flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
