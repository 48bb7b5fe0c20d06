"""Benchmark: ``formation-opt solve`` of the 50-waypoint, 4-drone mission, end to end (issue 13).

The mission is bench_trajectory.py's generated one (rigid_plate_4's team, a seeded random walk
of the payload, one waypoint every 3 s), written as YAML to ``bench/out/``. Timed as a user runs
it, in a fresh subprocess with every figure and file:

- ``python cli.py solve MISSION -o OUT --quiet`` and
- the installed console script ``formation-opt solve ...`` (with ``PYTHONPATH`` on the tree
  under test, so it runs that tree's code),

``--repeat`` times each (fresh output folder each time; min and median wall seconds), and one
more subprocess per repeat that runs the same command in-process with timers around its stages:
interpreter start, imports, formations (``solve_mission``), the trajectory (continuation,
fitting, dense check, CSV and Crazyswarm files), each figure (building and saving), the
formation outputs, the rest (publishing the set, summary).

``--baseline REF`` runs the same measurements on git revision REF (extracted with ``git
archive`` into ``bench/out/``) interleaved with the tree under test, so both see the same load,
and checks that both trees wrote byte-identical CSV files (the readers' contract).

Usage::

    python bench/bench_cli.py [--baseline REF] [--repeat 5] [--waypoints 50] [--json FILE]
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out"
TARGET_S = 5.0


# --------------------------------------------------------------------------- in-process stages
def _stage_run(src: str, mission: str, outdir: str, dump: str) -> None:
    """Run ``solve`` in this process with timers around its stages; write them to ``dump``."""
    t_start = time.perf_counter()
    sys.path.insert(0, src)
    import cli
    import formation_opt._cli as fcli
    import formation_opt.formation._output as fout
    import formation_opt.trajectory._output as tout

    t_import = time.perf_counter() - t_start
    acc: dict[str, float] = {}
    figs: dict[str, dict] = {}
    mark = [0.0]

    def wrap(mod, name, label):
        orig = getattr(mod, name)

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return orig(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.perf_counter() - t
                mark[0] = time.perf_counter()
        setattr(mod, name, timed)

    def wrap_savefig(mod):
        orig = mod.atomic_savefig

        def timed(path, fig, **k):
            t = time.perf_counter()
            try:
                return orig(path, fig, **k)
            finally:
                now = time.perf_counter()
                figs[Path(path).name] = {"build_s": t - mark[0], "save_s": now - t}
                mark[0] = now
        mod.atomic_savefig = timed

    def wrap_mark(mod, name, label):
        orig = getattr(mod, name)

        def timed(*a, **k):
            t = mark[0] = time.perf_counter()
            try:
                return orig(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.perf_counter() - t
        setattr(mod, name, timed)

    wrap(fcli, "load_system", "load_system")
    wrap(fcli, "solve_mission", "formations")
    wrap(fcli, "write_trajectories", "trajectory_total")
    wrap(fcli, "write_outputs", "formation_outputs_total")
    wrap(tout, "_write_csv", "trajectory_csv")
    wrap(tout, "write_crazyswarm", "crazyswarm_csv")
    wrap_mark(tout, "_figures", "trajectory_figures")
    wrap(fout, "atomic_write_csv", "formations_csv")
    wrap(fout, "check_written", "formations_csv_readback")
    wrap_mark(fout, "plot_formations", "formations_png_build")
    wrap_savefig(tout)
    wrap_savefig(fout)
    t_main = time.perf_counter()
    rc = cli.main(["solve", mission, "-o", outdir, "--quiet"])
    t_end = time.perf_counter()
    summ = json.loads((Path(outdir) / "summary.json").read_text())
    tim = summ.get("trajectory", {}).get("timings_s", {})
    Path(dump).write_text(json.dumps({"rc": rc, "import": t_import, "main": t_end - t_main,
                                      "in_process_total": t_end - t_start, "stages": acc,
                                      "figures": figs, "trajectory_timings": tim}))


# --------------------------------------------------------------------------- driver
def _env(src: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    return env


CPU: list[float] = [0.0]   # user + system CPU seconds of the last finished subprocess


def _wall(cmd: list[str], src: Path) -> float:
    """Wall seconds of ``cmd`` (its CPU seconds in ``CPU[0]``)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=src, env=_env(src), capture_output=True, text=True)
    dt = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU[0] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return dt


def _fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    return path


def _extract(ref: str) -> Path:
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", ref], check=True,
                         capture_output=True, text=True).stdout.strip()
    dest = OUT / f"src-{sha}"
    if not (dest / "cli.py").is_file():
        _fresh(dest).mkdir(parents=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", sha], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest


def _one_round(label: str, src: Path, mission: Path, script: Path | None, res: dict) -> None:
    r = res.setdefault(label, {"cli_py": [], "cli_py_cpu": [], "console_script": [],
                               "console_script_cpu": [], "stages": []})
    out = OUT / f"cli-{label}"
    r["cli_py"].append(_wall([sys.executable, "cli.py", "solve", str(mission), "-o",
                              str(_fresh(out)), "--quiet"], src))
    r["cli_py_cpu"].append(CPU[0])
    if script is not None:
        r["console_script"].append(_wall([str(script), "solve", str(mission), "-o",
                                          str(_fresh(out)), "--quiet"], src))
        r["console_script_cpu"].append(CPU[0])
    dump = OUT / f"stages-{label}.json"
    t = time.perf_counter()
    _wall([sys.executable, str(Path(__file__).resolve()), "--_stages", str(src), str(mission),
           str(_fresh(out)), str(dump)], src)
    st = json.loads(dump.read_text())
    st["wall"] = time.perf_counter() - t
    r["stages"].append(st)


def _median_stages(runs: list[dict], startup: float) -> dict:
    med = statistics.median
    out = {"interpreter_start": startup,
           "imports": med(s["import"] for s in runs)}
    for k in runs[0]["stages"]:
        out[k] = med(s["stages"].get(k, 0.0) for s in runs)
    for k in runs[0]["trajectory_timings"]:
        out[f"trajectory.{k}"] = med(s["trajectory_timings"].get(k, 0.0) for s in runs)
    for f in runs[0]["figures"]:
        for part in ("build_s", "save_s"):
            out[f"{f}.{part}"] = med(s["figures"][f][part] for s in runs)
    out["in_process_total"] = med(s["in_process_total"] for s in runs)
    return out


def _same_csv(a: Path, b: Path) -> list[str]:
    """CSV files that differ (or exist in one folder only) between two output folders."""
    names = {p.relative_to(a) for p in a.rglob("*.csv")} | {p.relative_to(b) for p in b.rglob("*.csv")}
    return sorted(str(n) for n in names if not ((a / n).is_file() and (b / n).is_file()
                                                 and filecmp.cmp(a / n, b / n, shallow=False)))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--_stages":
        _stage_run(*argv[1:5])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--waypoints", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline", default=None, help="git revision to compare with in the same run")
    ap.add_argument("--json", type=Path, default=OUT / "bench_cli.json")
    ap.add_argument("--dynamic", action="store_true",
                    help="trajectory.dynamic: true (default false: the quasi-static references "
                         "the issue-13 target was set on; rigid_plate_4.yaml itself now says true)")
    args = ap.parse_args(argv)
    import yaml

    sys.path.insert(0, str(ROOT / "bench"))
    from bench_trajectory import mission_data

    OUT.mkdir(parents=True, exist_ok=True)
    mission = OUT / f"mission_{args.waypoints}wp.yaml"
    doc = mission_data(args.waypoints, trajectory={"dynamic": bool(args.dynamic)})
    mission.write_text(yaml.safe_dump(doc, sort_keys=False))
    script = Path(sys.executable).parent / "formation-opt"
    script = script if script.is_file() else None
    trees = {"current": ROOT}
    if args.baseline:
        trees = {"baseline": _extract(args.baseline), **trees}
    startup = min(_wall([sys.executable, "-c", "pass"], ROOT) for _ in range(3))
    load0 = os.getloadavg()
    res: dict = {}
    for _ in range(args.repeat):                      # interleaved: both trees see the same load
        for label, src in trees.items():
            _one_round(label, src, mission, script, res)
    load1 = os.getloadavg()
    report = {"mission": str(mission), "waypoints": args.waypoints, "repeat": args.repeat,
              "baseline": args.baseline, "load_before": load0, "load_after": load1,
              "interpreter_start_s": startup, "trees": {}}
    print(f"formation-opt solve, {args.waypoints} waypoints x 4 drones, {args.repeat} repeats; "
          f"load average {load0[0]:.2f} -> {load1[0]:.2f}")
    for label, r in res.items():
        summ = {k: {"min": min(v), "median": statistics.median(v)} for k, v in r.items()
                if k != "stages" and v}
        stages = _median_stages(r["stages"], startup)
        report["trees"][label] = {"src": str(trees[label]), "wall_s": summ, "stages_s": stages,
                                  "runs": {k: v for k, v in r.items() if k != "stages"}}
        print(f"\n[{label}] {trees[label]}")
        for k, v in summ.items():
            what = "CPU s" if k.endswith("_cpu") else "wall s"
            print(f"  {k:20s} min {v['min']:6.2f}  median {v['median']:6.2f} ({what})")
        print("  stages (median s):")
        for k, v in stages.items():
            print(f"    {k:36s} {v:7.3f}")
    if "baseline" in res:
        b, c = report["trees"]["baseline"]["wall_s"], report["trees"]["current"]["wall_s"]
        ratios = {k: b[k]["median"] / c[k]["median"] for k in c if k in b}
        diff = _same_csv(OUT / "cli-baseline", OUT / "cli-current")
        report.update(speedup_median=ratios, csv_differences=diff)
        print("\nspeed-up (baseline median / current median): "
              + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items()))
        print("CSV files byte-identical to the baseline's" if not diff
              else f"CSV files that differ from the baseline's: {diff}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2))
    print(f"written {args.json}")
    best = report["trees"]["current"]["wall_s"]["cli_py"]["median"]
    return 0 if best <= TARGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main())
