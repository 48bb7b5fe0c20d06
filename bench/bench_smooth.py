"""Quasi-static smoothing of large teams (``smooth_static_path``): the current tree against a
git revision, on the same recorded inputs, in CPU seconds.

Missions: rings of ``n`` drones (radius ``0.3 sqrt(n / 4)`` m, attachments evenly on the ring,
cables 1.0-1.5 m, 0.6 kg / 30 N drones, payload ``5 kg * n / 20``, safe distance 0.7 m) flown
3 m sideways and 0.5 m up while pitching 5 degrees, then 3 m on while yawing 20 degrees. At 50
drones the spline through the formations comes ~1.1 mm inside the safe distance, below the
default check (half of ``distance_tol`` = 5 mm), so that mission sets ``distance_tol: 0.002``
and is smoothed too.

1. Record: ``solve`` each mission once with the current tree (``cli.py solve``, in a
   subprocess) with every quasi-static segment's smoothing inputs recorded (system, pose path,
   ``s``, the formations' cable forces) where the spline check fires; cached in ``bench/out/smooth-inputs-<case>.pkl``.
   The continuation formations do not depend on the smoothing.
2. Time: for each repeat and case, run ``smooth_static_path`` on the recorded inputs in a
   fresh subprocess for the base tree and for this tree (alternating which goes first) and
   compare CPU time (``time.process_time``, one BLAS thread) and the results: least pair
   distance minus the safe distance, largest cable-length error, largest distance from the
   formations at their ``s``, peak drone acceleration in ``s`` units, mean hover power.
3. ``--end-to-end``: ``cli.py solve`` of each mission with both trees (the trajectory's dense
   check: status, min distance, cable error, fit error, peak reference acceleration).

    python bench/bench_smooth.py --base 92a06a4 [--cases 20 50] [--repeat 3] [--end-to-end]
    python bench/bench_smooth.py --base 92a06a4 --cases 20 --degrees 9   # larger fits

Writes ``bench/out/bench_smooth.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out"
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

RECORD = r"""
import os, pickle, sys
import numpy as np
sys.path.insert(0, os.getcwd())
import formation_opt.trajectory._build as B
import formation_opt.trajectory._kinks as K
rec = []
orig = B.smooth_kinked_path
def recorded(system, path, distance_tol, cable_tol):
    info = orig(system, path, distance_tol, cable_tol)
    if info is not None:          # the spline check fired: the segment is smoothed
        rec.append(dict(system=system, pose=path.pose, s=np.asarray(path.s, float),
                        forces=np.stack([K.formation_forces(system, f) for f in path.formations]),
                        q=np.stack([f.positions_m for f in path.formations]),
                        segment=int(path.index)))
    return info
B.smooth_kinked_path = recorded
import cli
rc = cli.main(["solve", sys.argv[1], "-o", sys.argv[2], "--quiet"])
with open(sys.argv[3], "wb") as fh:
    pickle.dump(rec, fh)
sys.exit(rc)
"""

WORKER = r"""
import os, pickle, sys, time
import numpy as np
sys.path.insert(0, os.getcwd())
import formation_opt.trajectory._smooth as S
from formation_opt.trajectory._smooth import DENSE_PER_SEGMENT, smooth_static_path
if os.environ.get("BENCH_SMOOTH_DEGREES"):     # force the candidate degrees (both trees)
    S.SMOOTH_DEGREES = tuple(int(d) for d in os.environ["BENCH_SMOOTH_DEGREES"].split(","))
with open(sys.argv[1], "rb") as fh:
    rec = pickle.load(fh)
fine = np.linspace(0.0, 1.0, DENSE_PER_SEGMENT + 1)
out = {}
for r in rec:
    t0 = time.process_time()
    res = smooth_static_path(r["system"], r["pose"], r["s"], r["forces"], 5e-4)
    cpu = time.process_time() - t0
    seg = str(r["segment"])
    out[seg] = {"cpu_s": cpu, "found": res is not None}
    if res is not None:
        out[seg].update(q=res[0](fine), F=res[1](fine), q_at_s=res[0](r["s"]), degree=int(res[2]))
with open(sys.argv[2], "wb") as fh:
    pickle.dump(out, fh)
"""


def ring_mission(n: int) -> dict:
    """The bench's ring mission of ``n`` drones (as plain data)."""
    radius = 0.3 * np.sqrt(n / 4.0)
    ang = 2 * np.pi * np.arange(n) / n
    lengths = np.linspace(1.0, 1.5, n)
    data = {
        "name": f"ring {n}", "gravity": 9.81,
        "drones": [{"name": f"d{i + 1}", "mass": 0.6, "cable_length": round(float(lengths[i]), 3),
                    "max_thrust": 30.0, "power_coeff": 1.0} for i in range(n)],
        "payload": {"mass": 5.0 * n / 20,
                    "attachments": [[round(float(radius * np.cos(a)), 4),
                                     round(float(radius * np.sin(a)), 4), 0.0] for a in ang]},
        "constraints": {"safe_distance": 0.7},
        "controller": {"model": "integral"},
        "mission": {"waypoints": [
            {"t": 0.0, "position": [0, 0, 1.5], "rpy_deg": [0, 0, 0]},
            {"t": 6.0, "position": [3, 0, 2.0], "rpy_deg": [0, 5, 0]},
            {"t": 12.0, "position": [3, 3, 2.0], "rpy_deg": [0, 0, 20]}]},
    }
    if n >= 50:
        data["trajectory"] = {"distance_tol": 0.002}
    return data


def _extract(ref: str) -> tuple[str, Path]:
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", ref], check=True,
                         capture_output=True, text=True).stdout.strip()
    dest = OUT / f"src-{sha}"
    if not (dest / "cli.py").is_file():
        dest.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", sha], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return sha, dest


def _mission_file(n: int) -> Path:
    import yaml

    path = OUT / f"smooth-ring{n}.yaml"
    text = yaml.safe_dump(ring_mission(n), sort_keys=False)
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
    return path


def _record(n: int) -> Path:
    mission = _mission_file(n)
    pk = OUT / f"smooth-inputs-ring{n}.pkl"
    if pk.is_file() and pk.stat().st_mtime > mission.stat().st_mtime:
        return pk
    print(f"recording the smoothing inputs of ring {n} (one full solve) ...", flush=True)
    script = OUT / "_smooth_record.py"
    script.write_text(RECORD)
    subprocess.run([sys.executable, str(script), str(mission), str(OUT / f"smooth-rec-ring{n}"),
                    str(pk)], cwd=ROOT, env=ENV, check=False)
    if not pk.is_file():
        raise SystemExit(f"recording ring {n} failed")
    return pk


def _run(src: Path, pk: Path, dump: Path, degrees: list[int] | None) -> dict:
    script = OUT / "_smooth_worker.py"
    script.write_text(WORKER)
    env = {**ENV, "BENCH_SMOOTH_DEGREES": ",".join(map(str, degrees))} if degrees else ENV
    subprocess.run([sys.executable, str(script), str(pk), str(dump)], cwd=src, env=env,
                   check=True)
    with open(dump, "rb") as fh:
        return pickle.load(fh)


def _metrics(rec: dict, res: dict) -> dict:
    """Independent checks of a smooth path in numpy (pairs, cables, formations, power)."""
    system, pose = rec["system"], rec["pose"]
    if not res["found"]:
        return {"found": False}
    q, F = res["q"], res["F"]
    fine = np.linspace(0.0, 1.0, len(q))
    ds = system.constraints.safe_distance_m
    i, j = np.triu_indices(system.n, 1)
    keep = ds[i, j] > 0
    i, j = i[keep], j[keep]
    margin = (np.linalg.norm(q[:, i] - q[:, j], axis=-1) - ds[i, j][None, :]).min()
    p = pose.position(fine)[:, None, :] + np.einsum("kab,ib->kia", pose.rotation(fine),
                                                    system.payload.attachments_m)
    cable = np.abs(np.linalg.norm(q - p, axis=-1) - system.cable_lengths_m[None, :]).max()
    thrust = np.linalg.norm(system.masses_kg[None, :, None] * system.gravity
                            * np.array([0.0, 0.0, 1.0]) + F, axis=-1)     # |m_i g z + F_i|
    power = (system.power_coeffs[None, :] * thrust ** 1.5).sum(axis=1)
    acc = np.abs(np.diff(q, 2, axis=0)).max() / (fine[1] - fine[0]) ** 2
    return {"found": True, "degree": res["degree"], "margin_mm": 1e3 * float(margin),
            "cable_error_m": float(cable),
            "deviation_mm": 1e3 * float(np.linalg.norm(res["q_at_s"] - rec["q"], axis=-1).max()),
            "peak_accel_per_s2": float(acc), "mean_power_w": float(power.mean())}


def _end_to_end(label: str, src: Path, mission: Path, n: int) -> dict:
    out = OUT / f"smooth-e2e-{label}-ring{n}"
    t0 = time.perf_counter()
    before = os.times()
    proc = subprocess.run([sys.executable, "cli.py", "solve", str(mission), "-o", str(out),
                           "--quiet"], cwd=src, env=ENV, capture_output=True, text=True)
    after = os.times()
    summary = json.loads((out / "summary.json").read_text())
    t = summary.get("trajectory", {})
    keys = ("status", "min_distance_m", "max_cable_error_m", "max_fit_error_m",
            "max_accel_mps2", "timings_s")
    return {"rc": proc.returncode, "wall_s": time.perf_counter() - t0,
            "cpu_s": (after.children_user + after.children_system
                      - before.children_user - before.children_system),
            **{k: t.get(k) for k in keys},
            "smoothed": [{k: v for k, v in s.items() if k != "cable_tol_m"}
                         for s in t.get("smoothed_segments", [])]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="92a06a4", help="git revision of the old code path")
    ap.add_argument("--cases", type=int, nargs="+", default=[20, 50], help="team sizes")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--end-to-end", action="store_true", help="also cli.py solve with both trees")
    ap.add_argument("--degrees", type=int, nargs="+", default=None,
                    help="force the internal forces' candidate degrees (default: the code's)")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    sha, base = _extract(args.base)
    trees = {f"base {sha}": base, "this tree": ROOT}
    inputs = {n: _record(n) for n in args.cases}
    recs = {}
    for n, pk in inputs.items():
        with open(pk, "rb") as fh:
            recs[n] = {str(r["segment"]): r for r in pickle.load(fh)}
    print(f"uptime: {os.getloadavg()}", flush=True)
    cpu = {n: {lab: [] for lab in trees} for n in args.cases}
    last = {}
    for rep in range(args.repeat):
        for n in args.cases:
            order = list(trees) if rep % 2 == 0 else list(trees)[::-1]
            for lab in order:
                res = _run(trees[lab], inputs[n], OUT / "smooth-result.pkl", args.degrees)
                cpu[n][lab].append(sum(r["cpu_s"] for r in res.values()))
                last[(n, lab)] = res
                print(f"  ring {n:3d} {lab:>14}: {cpu[n][lab][-1]:7.2f} s CPU", flush=True)
    report = {"base": sha, "load": os.getloadavg(), "degrees": args.degrees, "cases": {}}
    for n in args.cases:
        b, t = (np.median(cpu[n][lab]) for lab in trees)
        case = {"cpu_s": cpu[n], "median_ratio_base_over_new": float(b / t), "segments": {}}
        print(f"\nring {n}: CPU median {b:.2f} s -> {t:.2f} s, {b / t:.1f}x faster")
        for seg, rec in recs[n].items():
            m = {lab: _metrics(rec, last[(n, lab)][seg]) for lab in trees}
            case["segments"][seg] = m
            for lab, v in m.items():
                if v["found"]:
                    print(f"  segment {seg} {lab:>14}: degree {v['degree']}, margin "
                          f"{v['margin_mm']:+.4f} mm, cable error {v['cable_error_m']:.1e} m, "
                          f"from formations {v['deviation_mm']:.2f} mm, peak accel "
                          f"{v['peak_accel_per_s2']:.3f} m/s^2 (s units), mean power "
                          f"{v['mean_power_w']:.4f} W")
                else:
                    print(f"  segment {seg} {lab:>14}: no smooth path")
            if all(v["found"] for v in m.values()):
                pb, pt = (m[lab]["mean_power_w"] for lab in trees)
                dq = float(np.abs(np.subtract(*(last[(n, lab)][seg]["q"] for lab in trees))).max())
                m["max_position_difference_m"] = dq
                print(f"  segment {seg} new - base: power {pt - pb:+.2e} W "
                      f"({100 * (pt - pb) / pb:+.5f} %), drone positions up to {dq:.1e} m")
        report["cases"][n] = case
    if args.end_to_end:
        for n in args.cases:
            for lab in trees:
                label = "base" if lab.startswith("base") else "new"
                e = _end_to_end(label, trees[lab], _mission_file(n), n)
                report["cases"][n].setdefault("end_to_end", {})[label] = e
                print(f"\nring {n} solve, {lab}: rc {e['rc']}, {e['status']}, CPU {e['cpu_s']:.1f} s, "
                      f"smoothing {e['timings_s'].get('smoothing', 0.0):.2f} s (wall), "
                      f"min distance {e['min_distance_m']:.6f} m, cable error "
                      f"{e['max_cable_error_m']:.2e} m, fit error {e['max_fit_error_m']:.2e} m, "
                      f"peak accel {e['max_accel_mps2']:.3f} m/s^2")
    name = "bench_smooth.json" if not args.degrees else \
        f"bench_smooth_deg{'-'.join(map(str, args.degrees))}.json"
    (OUT / name).write_text(json.dumps(report, indent=1, default=float))
    print(f"\nwrote {OUT / name}")


if __name__ == "__main__":
    main()
