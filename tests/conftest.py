import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT / "data"


def ring_team_data(n: int, radius_m: float | None = None, lengths_m=None) -> dict:
    """System dictionary of ``n`` identical drones (0.6 kg, 30 N) on a ring payload of 0.25 kg
    per drone, 0.7 m safe distance; ring radius ``0.3 sqrt(n / 4)`` m and cables evenly spread
    over 1.0-1.5 m unless given (the tests' large teams)."""
    import numpy as np

    radius = 0.3 * np.sqrt(n / 4.0) if radius_m is None else radius_m
    lengths = np.linspace(1.0, 1.5, n) if lengths_m is None else np.asarray(lengths_m, float)
    ang = 2 * np.pi * np.arange(n) / n
    return {
        "name": f"ring {n}",
        "drones": [{"name": f"d{i + 1}", "mass": 0.6, "cable_length": float(lengths[i]),
                    "max_thrust": 30.0, "power_coeff": 1.0} for i in range(n)],
        "payload": {"mass": 0.25 * n,
                    "attachments": [[float(radius * np.cos(a)), float(radius * np.sin(a)), 0.0]
                                    for a in ang]},
        "constraints": {"safe_distance": 0.7},
        "controller": {"model": "integral"},
    }
