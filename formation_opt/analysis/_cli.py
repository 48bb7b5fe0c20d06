"""``formation-opt certify`` with the whole-system analysis (lmi's command + the formations)."""

from __future__ import annotations

import numpy as np

SOLVED_HERE = ("solved here with the default solver options (random seed 0, as `formation-opt solve` "
               "without --seed); where equal-cost optimal formations exist (a point-mass "
               "payload's circle) the whole-system numbers are this formation's: "
               "--formations OUTDIR analyses the ones a solve wrote")


def formations_for(system, path):
    """``(formations or None, source text)``: read and verified from ``path`` (``--formations``),
    or None (the caller solves: seed 0)."""
    if path is None:
        return None, SOLVED_HERE
    from ._formations_csv import read_formations

    forms = read_formations(system, path)
    bad = [k for k, f in enumerate(forms) if not f.success]
    return forms, (f"read from {path} and re-verified against the physics"
                   + (f" (not analysed: waypoint(s) {bad})" if bad else ""))


def _whole_system(system, cert, delays_s, margins: bool, progress: bool, formations_path=None):
    from ._whole_system import whole_system_stability

    if not system.waypoints:
        return None, "no waypoints in the file: the whole system was not analysed"
    if system.payload.mass_kg <= 0:
        return None, "no payload: the whole system was not analysed"
    if not np.all(np.isfinite(system.cable_lengths_m)) or not np.all(np.isfinite(system.masses_kg)):
        return None, ("the file gives no cable lengths (drones[i].cable_length): the whole "
                      "system was not analysed")
    forms, source = formations_for(system, formations_path)
    res = whole_system_stability(system, alpha=cert.alpha, delays_s=delays_s, margins=margins,
                                 progress=progress, ki_per_s=cert.ki_per_s, formations=forms)
    note = ""
    if any(r.inertia_assumed for r in res):
        from lmi import DEFAULT_INERTIA_NOTE
        note = DEFAULT_INERTIA_NOTE
    return [r.to_json() for r in res], note, source


def run_certify(args) -> int:
    """lmi's ``certify`` with the whole system (drones, cables, payload) per waypoint."""
    from functools import partial

    from formation_opt.model import example_path
    from lmi import run_certify as run

    args.system = example_path(args.system, quiet=args.quiet, command="certify")
    path = getattr(args, "formations", None)
    if path is not None and getattr(args, "no_whole_system", False):
        from formation_opt.core import InputError
        raise InputError("--formations gives the formations of the whole-system analysis, "
                         "which --no-whole-system skips", key="--formations")
    return run(args, whole_system=partial(_whole_system, formations_path=path))


SLOW_DECAY_PER_S = 0.5   # the 8 s push run resolves decay rates above about this


def run_tune(args) -> int:
    """``formation-opt tune``: 0 when certified gains better than the file's were found, else 1."""
    import sys
    from pathlib import Path

    import yaml

    from formation_opt.core import InputError, atomic_write_text, check_writable_dir
    from formation_opt.model import example_path, load_system
    from lmi import check_alpha_times_delay, check_delay_alpha_ki, ki_note

    from ._tune import tune

    delay, alpha, ki = check_delay_alpha_ki(args)   # the same limits as certify
    if args.max_evals < 1:
        raise InputError(f"expected at least 1 objective evaluation, got {args.max_evals}",
                         key="--max-evals")
    lo, hi = args.scale_range
    for opt, target in (("--out", args.out), ("--report", args.report)):
        if target:
            if Path(target).is_dir():
                raise InputError("expected a file name, got a folder", source=str(target), key=opt)
            check_writable_dir(Path(target).parent, opt)
    args.system = example_path(args.system, quiet=args.quiet, command="tune")
    system = load_system(args.system)
    ki_note(args, "tune", system)
    forms, source = formations_for(system, getattr(args, "formations", None))
    if not system.has_controller:
        raise InputError("missing (required: the gains to start from)", source=system.source,
                         key="controller")
    check_alpha_times_delay(alpha, float(np.max(system.controller.delay_s)) if delay is None
                            else delay, "--alpha" if delay is None else "--delay")
    res = tune(system, delay_s=delay, objective=args.objective, alpha=alpha,
               bounds=(lo, hi), max_evals=args.max_evals, family=args.family,
               progress=not args.quiet and sys.stderr.isatty(), ki_per_s=ki, formations=forms)
    res.formations_source = source
    text = yaml.safe_dump({"controller": res.controller}, sort_keys=False, default_flow_style=None)
    if args.out:
        head = "# formation-opt tune: " + res.message + "\n"
        if system.controller.model == "integral":   # (ki is an option, not a mission key)
            head += (f"# tuned with the integral ratio ki = {ki:g}/s (K_I = ki K_p): give --ki "
                     f"{ki:g} to certify, tune and simulate\n")
        atomic_write_text(args.out, head + text)
    if args.report:
        fig = None
        if res.step_seed is not None and res.step_tuned is not None:
            from ._step import step_figure
            fig = Path(args.report).with_name(Path(args.report).stem + "_step.png")
            step_figure(fig, res.step_seed, res.step_tuned)
        atomic_write_text(args.report, tune_markdown(system, res, args.objective,
                                                     None if fig is None else fig.name))
    if not args.quiet:
        s, t = res.seed, res.tuned
        print(f"tune: {'IMPROVED' if res.success else 'NO CERTIFIED IMPROVEMENT'} ({res.message}; "
              f"family {res.family}, {res.evaluations} evaluations, {res.seconds:.1f} s)")
        at = f"at delay {_delay_txt(res.simulated_delay_s or system.controller.delay_s)} s"
        print(f"  formations: {res.formations_source}")
        if res.ki_per_s is not None:
            print(f"  controller.model integral (ki = {res.ki_per_s:g}/s): the exact roots and "
                  "the simulations include the integrators; condition 7.16 and the LMI "
                  "certificate are for the PD part (law 7.8) only")
        print(f"  whole-system exact decay rate {at}"
              f"{' (with integrators)' if res.ki_per_s is not None else ''}: file "
              f"{s['decay_rate']:.5g} -> tuned {t['decay_rate']:.5g}")
        print(f"  condition 7.16 min eig: file {s['condition_716_min_eig']:.4g} -> tuned "
              f"{t['condition_716_min_eig']:.4g}")
        if res.simulated_decay_seed is not None and res.simulated_decay_tuned is not None:
            slow = min(s["decay_rate"], t["decay_rate"]) < SLOW_DECAY_PER_S
            print(f"  simulated payload-push decay (MuJoCo, {at}): file "
                  f"{res.simulated_decay_seed:.4g} -> tuned {res.simulated_decay_tuned:.4g} 1/s"
                  + (f" (an 8 s run: it cannot resolve modes slower than ~{SLOW_DECAY_PER_S:g}/s;"
                     " the exact roots are the reference)" if slow else ""))
        if res.step_seed is not None and res.step_tuned is not None:
            a, b = res.step_seed, res.step_tuned
            print(f"  simulated {100 * a.step_m:g} cm step of the payload reference (MuJoCo, {at}): "
                  f"settling {_opt(a.settling_time_s)} -> {_opt(b.settling_time_s)} s, "
                  f"overshoot {a.overshoot_pct:.3g} -> {b.overshoot_pct:.3g} %, peak tension "
                  f"{a.peak_tension_n:.4g} -> {b.peak_tension_n:.4g} N")
        if not args.out:
            print(text)
    return 0 if res.success else 1


def tune_markdown(system, res, objective: str, step_png: str | None = None) -> str:
    s, t = res.seed, res.tuned
    L = ["# Gain tuning (whole system)\n",
         f"**{'Improved' if res.success else 'No certified improvement'}**: {res.message}. "
         f"Objective: {objective} of the whole system (drones + cables + payload), worst "
         f"waypoint; gains searched: {res.family}; {res.evaluations} evaluations in {res.seconds:.1f} s. "
         f"Every number (exact roots, certificate, MuJoCo runs) is at delay "
         f"{_delay_txt(res.simulated_delay_s or system.controller.delay_s)} s. Formations: "
         f"{res.formations_source}.\n",
         *([f"Integral controller (ki = {res.ki_per_s:g}/s): the exact roots and the MuJoCo runs "
            "include the integrators; condition 7.16 and the LMI certificate are derived for the "
            "PD law 7.8 and hold for its PD part only.\n"] if res.ki_per_s is not None else []),
         "| | file's gains | tuned |", "|---|---|---|",
         f"| exact decay rate (whole system) | {s['decay_rate']:.6g} | {t['decay_rate']:.6g} |",
         f"| exact delay margin (whole system, s) | {_dm(s)} | {_dm(t)} |",
         f"| condition 7.16 min eigenvalue | {s['condition_716_min_eig']:.6g} | "
         f"{t['condition_716_min_eig']:.6g} |",
         f"| decay of a 2 cm payload push, MuJoCo closed loop (1/s) | "
         f"{_opt(res.simulated_decay_seed)} | {_opt(res.simulated_decay_tuned)} |"]
    a, b = res.step_seed, res.step_tuned
    if a is not None and b is not None:
        what = f"{100 * a.step_m:g} cm step of the payload reference along {'xyz'[a.axis]}"
        L += [f"| {what}: rise time 10-90 % (s) | {_opt(a.rise_time_s)} | {_opt(b.rise_time_s)} |",
              f"| {what}: settling time, 2 % band (s) | {_opt(a.settling_time_s)} | "
              f"{_opt(b.settling_time_s)} |",
              f"| {what}: overshoot (%) | {a.overshoot_pct:.3g} | {b.overshoot_pct:.3g} |",
              f"| {what}: peak cable tension (N; static {a.static_tension_n:.4g}) | "
              f"{a.peak_tension_n:.4g} | {b.peak_tension_n:.4g} |"]
    else:
        L.append("| step of the payload reference | n/a (simulator unavailable or run failed) | |")
    for k, (a, b) in enumerate(zip(s["rightmost"], t["rightmost"])):
        L.append(f"| rightmost root, waypoint {k} | {a.real:.5g} +- {abs(a.imag):.4g}i | "
                 f"{b.real:.5g} +- {abs(b.imag):.4g}i |")
    if step_png:
        L.append(f"\nStep of the payload reference, MuJoCo closed loop at waypoint 0 (the "
                 f"drones' references move by the step: the translated formation):\n\n"
                 f"![step response]({step_png})\n")
    L.append("\nFactors (K_p x, y, z; K_d x, y, z; K_p_ij; K_d_ij): "
             + ", ".join(f"{f:.4g}" for f in res.factors) + "\n")
    L.append("Controller section (drops into the system file):\n")
    import yaml
    L.append("```yaml\n" + yaml.safe_dump({"controller": res.controller}, sort_keys=False,
                                          default_flow_style=None) + "```\n")
    return "\n".join(L)


def _delay_txt(T) -> str:
    T = [float(x) for x in np.atleast_1d(T)]
    return f"{T[0]:g}" if len(set(T)) == 1 else "[" + ", ".join(f"{x:g}" for x in T) + "]"


def _opt(x) -> str:
    return "n/a" if x is None else f"{x:.5g}"


def _dm(ev) -> str:
    v = ev["delay_margin_s"]
    if v is None:
        return "not computed (objective decay)"
    return "none found (<= 10 s searched)" if v == float("inf") else f"{v:.5g}"
