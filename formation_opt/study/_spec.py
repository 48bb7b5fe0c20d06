"""What a design study asks: the STUDY.yaml contract, validated before anything runs.

```yaml
kind: grid                 # grid | monte_carlo | failure
mission: rigid_plate_4.yaml   # relative to this file, or the name of a bundled example
waypoints: all             # or a list of waypoint indices
solver: {starts: 8, seed: 0}  # formation solver options (grid and failure)
grid:                      # kind grid: every combination of these lists
  n_drones: [3, 4, 6]      # copies of the first drone (point-mass payloads only)
  payload_mass: [0.3, 0.6] # kg
  cable_length: [0.8, 1.2] # m, every cable
  safe_distance: [0.5, 0.7]  # m
  kp_scale: [0.5, 1, 2]    # factor on every K_p, K_p_ij
monte_carlo:               # kind monte_carlo: true parameters around the nominal
  cases: 1000
  seed: 0
  sigma: {cable_length_m: 0.01, drone_mass_kg: 0.005, payload_mass_kg: 0.01,
          attachment_m: 0.005, gain_rel: 0.05}
failure:                   # kind failure: each waypoint x each drone
  failed_drone: hangs      # hangs: it stays on its cable below the payload | released
  distance_tol: 0.005      # m, accepted shortfall below the safe distance at rest
                           # (default: the mission's trajectory.distance_tol, as simulate)
```
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..model import KeyContext, bundled_file, read_yaml, short_repr, system_from_dict

KINDS = ("grid", "monte_carlo", "failure")
TOP_KEYS = ("kind", "mission", "waypoints", "solver", "grid", "monte_carlo", "failure", "name")
GRID_KEYS = ("n_drones", "payload_mass", "cable_length", "safe_distance", "kp_scale")
SIGMA_KEYS = ("cable_length_m", "drone_mass_kg", "payload_mass_kg", "attachment_m", "gain_rel")
SOLVER_KEYS = ("starts", "seed", "refresh")
MAX_CASES = 1_000_000
MAX_GRID_VALUES = 1000


@dataclass(frozen=True)
class StudySpec:
    """A validated design study.

    Attributes
    ----------
    kind : {"grid", "monte_carlo", "failure"}
    mission_raw : dict
        The mission file's content (every case starts from it).
    mission_source : str
    waypoints : tuple of int
    grid : dict of str -> tuple
    n_cases : int
        Monte Carlo cases (for grid and failure, the expansion's size).
    seed : int
    sigma : dict of str -> float
    failed_drone : {"hangs", "released"}
    distance_tol_m : float
        Failure studies: the accepted shortfall below the safe distance in the rest check
        (``failure.distance_tol``, default the mission's ``trajectory.distance_tol``: the same
        tolerance as ``formation-opt simulate``).
    solver : dict
    source : str
    """

    kind: str
    mission_raw: dict
    mission_source: str
    waypoints: tuple[int, ...]
    grid: dict = field(default_factory=dict)
    n_cases: int = 0
    seed: int = 0
    sigma: dict = field(default_factory=dict)
    failed_drone: str = "hangs"
    distance_tol_m: float = 0.005
    solver: dict = field(default_factory=dict)
    source: str = "<dict>"

    def grid_points(self) -> list[dict]:
        """Every combination of the grid's lists, in a fixed order."""
        keys = [k for k in GRID_KEYS if k in self.grid]
        return [dict(zip(keys, vals)) for vals in itertools.product(*(self.grid[k] for k in keys))]


def _mission_path(raw: Any, study_path: Path, ctx: KeyContext) -> Path:
    if not isinstance(raw, str) or not raw:
        raise ctx.fail("mission", f"expected a file name, got {short_repr(raw)}")
    path = (study_path.parent / raw) if not Path(raw).is_absolute() else Path(raw)
    if path.is_file():
        return path
    bundled = bundled_file(raw)     # (NAME or data/NAME, as on the command line)
    if bundled is None:
        raise ctx.fail("mission", f"no file {path} (nor a bundled example {raw!r})")
    return bundled


def _number_list(ctx: KeyContext, raw: Any, key: str, *, integer: bool = False,
                 lo: float = 0.0, hi: float = 1e6) -> tuple:
    if not isinstance(raw, list) or not raw:
        raise ctx.fail(key, f"expected a non-empty list, got {short_repr(raw)}")
    if len(raw) > MAX_GRID_VALUES:
        raise ctx.fail(key, f"expected at most {MAX_GRID_VALUES} values, got {len(raw)}")
    out = []
    for k, v in enumerate(raw):
        if isinstance(v, str):       # (a quoted '1e9': refused as the mission loader does)
            ctx.number(v, f"{key}[{k}]")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            raise ctx.fail(f"{key}[{k}]", f"expected {'an integer' if integer else 'a number'}, "
                                          f"got {short_repr(v)}")
        if not lo < v <= hi:
            raise ctx.fail(f"{key}[{k}]", f"expected a value in ({lo:g}, {hi:g}], got {v:.4g}")
        if v in out:                 # a repeated value is the same case (one case_id) twice
            raise ctx.fail(f"{key}[{k}]", f"repeats {v:g} (item {out.index(v)}); list each "
                                          "value once")
        out.append(v)
    return tuple(out)


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a STUDY.yaml (exit 2 on any problem, naming the key)."""
    path = Path(path)
    raw = read_yaml(path)
    ctx = KeyContext(str(path))
    top = ctx.mapping(raw, "", TOP_KEYS)
    kind = top.get("kind")
    if kind not in KINDS:
        raise ctx.fail("kind", f"expected one of {', '.join(KINDS)}, got {short_repr(kind)}")
    mpath = _mission_path(top.get("mission"), path, ctx)
    mission_raw = read_yaml(mpath)
    system = system_from_dict(mission_raw, str(mpath), require_mission=True)
    nw = len(system.waypoints)
    wp = top.get("waypoints", "all")
    if wp == "all":
        waypoints = tuple(range(nw))
    elif isinstance(wp, list) and wp and all(isinstance(k, int) and not isinstance(k, bool)
                                             and 0 <= k < nw for k in wp):
        waypoints = tuple(dict.fromkeys(wp))
    else:
        raise ctx.fail("waypoints", f"expected 'all' or a list of indices 0..{nw - 1}, "
                                    f"got {short_repr(wp)}")
    solver = dict(ctx.mapping(top.get("solver", {}), "solver", SOLVER_KEYS))
    for k, v in solver.items():
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 10_000:
            raise ctx.fail(f"solver.{k}", f"expected an integer in [0, 10000], got {short_repr(v)}")
    if solver.get("starts", 1) < 1:
        raise ctx.fail("solver.starts", "expected at least 1")
    spec: dict[str, Any] = {"kind": kind, "mission_raw": mission_raw, "mission_source": str(mpath),
                            "waypoints": waypoints, "solver": solver, "source": str(path)}
    if kind == "grid":
        g = ctx.mapping(top.get("grid"), "grid", GRID_KEYS)
        if not g:
            raise ctx.fail("grid", f"expected at least one of {', '.join(GRID_KEYS)}")
        grid = {}
        for k, v in g.items():
            grid[k] = _number_list(ctx, v, f"grid.{k}", integer=(k == "n_drones"),
                                   lo=1 if k == "n_drones" else 0.0,
                                   hi=200 if k == "n_drones" else 1e4)
        if "n_drones" in grid and (system.payload.attachments_m != 0).any():
            raise ctx.fail("grid.n_drones", "changing the team size needs a point-mass payload "
                                            "(this mission's attachments are not all zero)")
        if "n_drones" in grid and min(grid["n_drones"]) < 2:
            raise ctx.fail("grid.n_drones", "expected teams of at least 2 drones")
        spec["grid"] = grid
        n = 1
        for v in grid.values():
            n *= len(v)
        spec["n_cases"] = n
    elif kind == "monte_carlo":
        mc = ctx.mapping(top.get("monte_carlo"), "monte_carlo", ("cases", "seed", "sigma"))
        cases = mc.get("cases", 1000)
        if isinstance(cases, bool) or not isinstance(cases, int) or not 1 <= cases <= MAX_CASES:
            raise ctx.fail("monte_carlo.cases", f"expected an integer in [1, {MAX_CASES}], "
                                                f"got {short_repr(cases)}")
        seed = mc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ctx.fail("monte_carlo.seed", f"expected an integer >= 0, got {short_repr(seed)}")
        sig = ctx.mapping(mc.get("sigma"), "monte_carlo.sigma", SIGMA_KEYS)
        if not sig:
            raise ctx.fail("monte_carlo.sigma", f"expected at least one of {', '.join(SIGMA_KEYS)}")
        sigma = {k: ctx.number(v, f"monte_carlo.sigma.{k}", positive=False) for k, v in sig.items()}
        for k, v in sigma.items():
            if not 0 <= v <= 0.5:
                raise ctx.fail(f"monte_carlo.sigma.{k}", f"expected a value in [0, 0.5], got {v:.4g}")
        spec.update(n_cases=cases, seed=seed, sigma=sigma)
    else:
        from ..simulation import distance_tol

        f = ctx.mapping(top.get("failure", {}), "failure", ("failed_drone", "distance_tol"))
        mode = f.get("failed_drone", "hangs")
        if mode not in ("hangs", "released"):
            raise ctx.fail("failure.failed_drone", f"expected hangs or released, got {short_repr(mode)}")
        if system.n < 3:
            raise ctx.fail("drones", "a failure study needs at least 3 drones (2 must remain)")
        if "distance_tol" in f:
            tol = ctx.number(f["distance_tol"], "failure.distance_tol", nonneg=True)
            if tol > 1.0:
                raise ctx.fail("failure.distance_tol", f"expected at most 1 m, got {tol:g}")
        else:
            tol = distance_tol(system)
        spec.update(failed_drone=mode, n_cases=system.n, distance_tol_m=float(tol))
    return StudySpec(**spec)
