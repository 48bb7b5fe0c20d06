"""``formation-opt certify``: parse, validate, run :func:`lmi.certify`, write outputs atomically."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from formation_opt.core import (
    InputError,
    atomic_write_set,
    check_distinct_outputs,
    json_clean,
    note,
    set_lock,
)
from formation_opt.model import CERTIFY_DRONE_KEYS, load_system

MAX_DELAY_S = 1000.0  # communication delays are milliseconds to seconds
MAX_ALPHA_DELAY = 50.0  # e^(alpha h) up to ~5e21: beyond, S* data is not representable in a solver
MAX_ALPHA = 1000.0  # 1/s: a decay rate beyond this is no physical requirement on a quadcopter team
MAX_KI = 1000.0  # 1/s: the simulator's bound on --ki


def plot_path(report: str | Path) -> Path:
    """The figure written next to ``--report`` (``<stem>_rightmost.png``)."""
    rep = Path(report)
    return rep.with_name(rep.stem + "_rightmost.png")


def _check_number(value, key: str, *, positive: bool = False) -> float | None:
    if value is None:
        return None
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"expected a finite number, got {value!r}", key=key)
    if positive and x <= 0:
        raise InputError(f"expected a positive number, got {value!r}", key=key)
    if not positive and x < 0:
        raise InputError(f"expected a number >= 0 (seconds), got {value!r}", key=key)
    return x


def ki_note(args, command: str, system) -> None:
    """``--ki`` given for a controller without integral action: say on stderr that it has no
    effect (``system`` the loaded mission)."""
    if getattr(args, "ki", None) is None or getattr(args, "quiet", False):
        return
    if system.controller.model != "integral":
        print(f"{command}: --ki {args.ki:g} has no effect: {system.source} has controller.model "
              f"'{system.controller.model}' (no integral action)", file=sys.stderr)


def check_delay_alpha_ki(args) -> tuple[float | None, float, float]:
    """The ``--delay`` (<= :data:`MAX_DELAY_S`), ``--alpha`` (0 < alpha <= :data:`MAX_ALPHA`)
    and ``--ki`` (0 < ki <= :data:`MAX_KI`) checks of ``certify`` and ``tune``; returns
    ``(delay or None, alpha, ki)``. Raises InputError naming the option."""
    delay = _check_number(getattr(args, "delay", None), "--delay")
    if delay is not None and delay > MAX_DELAY_S:
        raise InputError(f"expected a delay of at most {MAX_DELAY_S:g} s, got {delay:g}", key="--delay")
    alpha = _check_number(getattr(args, "alpha", 1.0), "--alpha", positive=True)
    if alpha > MAX_ALPHA:
        raise InputError(f"expected a decay rate of at most {MAX_ALPHA:g} 1/s, got {alpha:.4g}",
                         key="--alpha")
    ki = getattr(args, "ki", None)
    ki = _check_number(1.0 if ki is None else ki, "--ki", positive=True)
    if ki > MAX_KI:
        raise InputError(f"expected an integral ratio ki of at most {MAX_KI:g} 1/s, got {ki:.4g}",
                         key="--ki")
    return delay, alpha, ki


def check_alpha_times_delay(alpha: float, h: float, key: str) -> None:
    """``alpha h <= MAX_ALPHA_DELAY`` (beyond, ``e^(alpha h)`` overflows the LMI data)."""
    if alpha * h > MAX_ALPHA_DELAY:
        raise InputError(f"alpha x delay = {alpha * h:.3g} is beyond what Theorem 4 can be "
                         f"evaluated at (e^(alpha h) overflows the LMI data); expected "
                         f"alpha x delay <= {MAX_ALPHA_DELAY:g}", key=key)


def _load_matrix(path: str | None, key: str, d: int) -> np.ndarray | None:
    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", source=str(path), key=key)
    try:
        m = np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None, ndmin=2)
    except ValueError as exc:
        raise InputError(f"expected a whitespace- or comma-separated matrix: {exc}", source=str(path), key=key) from None
    if m.shape != (d, d) or not np.all(np.isfinite(m)):
        raise InputError(f"expected a finite {d} x {d} matrix (state order of eq. 7.22), got shape {m.shape}",
                         source=str(path), key=key)
    return m


def run_certify(args, whole_system=None) -> int:
    """Run the certify subcommand; returns 0 (certified), 1 (not certified, or the ``--verify-p``
    matrix is not a valid certificate). Raises InputError.

    ``whole_system(system, cert, delays_s, margins, progress)``, given by the caller (the analysis
    layer, which may import the formation solver), returns ``(list of dict, note)`` for the
    whole system per waypoint, or ``(None, why not)``.
    """
    from ._certify import certify
    from ._matrices import gains_from_system
    from ._report import markdown, save_plot, summary

    delay, alpha, ki = check_delay_alpha_ki(args)
    # every output: a regular file (or new), none of the inputs, none of the other outputs
    check_distinct_outputs(
        [(args.json, "--json"), (args.report, "--report"),
         (plot_path(args.report) if args.report else None, "--report's figure")],
        inputs=[(args.system, "the system file"),
                (getattr(args, "verify_p", None), "the --verify-p matrix"),
                (getattr(args, "verify_q", None), "the --verify-q matrix"),
                (getattr(args, "formations", None), "the --formations file")])
    system = load_system(args.system, require_payload=False, require_drone=CERTIFY_DRONE_KEYS)
    ki_note(args, "certify", system)
    gains = gains_from_system(system, delay)
    check_alpha_times_delay(alpha, float(np.max(gains.delay_s)) if delay is None else delay,
                            "--alpha" if delay is None else "--delay")
    d = 6 * gains.n
    user_P = _load_matrix(getattr(args, "verify_p", None), "--verify-p", d)
    user_Q = _load_matrix(getattr(args, "verify_q", None), "--verify-q", d)
    if user_Q is not None and user_P is None:
        raise InputError("--verify-q needs --verify-p", key="--verify-q")
    from ._bessel_legendre import parse_method
    try:
        method, order = parse_method(getattr(args, "method", None) or "theorem4")
    except ValueError as exc:
        raise InputError(str(exc), key="--method") from None
    quiet = bool(getattr(args, "quiet", False))
    sweeps = not bool(getattr(args, "no_sweep", False))
    if sweeps and not quiet and gains.n >= 6:
        note(f"certify: {gains.n} drones: the delay-margin and decay-rate sweeps solve about "
             "30-40 LMIs and can take minutes (an estimate follows once the first LMI is "
             "solved; --no-sweep skips them)")
    cert = certify(gains, unit_mass=bool(args.unit_mass), alpha=alpha, sweeps=sweeps,
                   user_P=user_P, user_Q=user_Q, progress=not quiet,
                   method=method, order=order, ki_per_s=ki)
    if whole_system is not None and not getattr(args, "no_whole_system", False):
        cert.set_whole_system(*whole_system(system, cert, gains.delay_s, sweeps, not quiet))
    result = cert.to_json()
    result["system"] = system.source
    files = []  # written as one set: all of them or none (atomic_write_set)
    if args.report:
        import tempfile

        rep = Path(args.report)
        plot = plot_path(rep)
        with tempfile.TemporaryDirectory(prefix="formation-opt-") as tmp:
            saved = save_plot(cert, Path(tmp) / plot.name)
            if saved:
                files.append((plot, Path(saved).read_bytes(), "--report"))
        result["plot"] = str(plot) if saved else None
        files.append((rep, markdown(cert, plot.name if saved else None), "--report"))
        result["report"] = str(rep)
    if args.json:
        files.append((Path(args.json), json.dumps(json_clean(result), indent=2) + "\n", "--json"))
    if files:
        with set_lock([f[0] for f in files], "--json/--report", "certify"):
            atomic_write_set(files)
    if not quiet:
        print(summary(cert))
    # a --verify-p matrix that is no certificate is a well-formed "no" to that question
    return 0 if cert.success and (cert.user is None or cert.user.success) else 1
