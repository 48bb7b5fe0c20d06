"""Markdown report, plot and terminal summary of a :class:`~lmi._certify.Certification`."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from formation_opt.core import atomic_savefig

from ._bessel_legendre import method_label
from ._certify import Certification

SEED_NOTE = ("The thesis (chapter 7.3) prints diag(2.7750, 1.2750, 1.2750) for condition 7.16 with "
             "its gains; its own formula gives diag(3.00375, 1.50375, 1.50375). This report uses the "
             "formula. Both are positive definite.")


def _fmt(x, nd=4) -> str:
    if x is None:
        return "none"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return f"{x:.{nd}g}"


def _mat(m: np.ndarray) -> str:
    m = np.asarray(m)
    if np.allclose(m, np.diag(np.diag(m))):
        return "diag(" + ", ".join(f"{v:.6g}" for v in np.diag(m)) + ")"
    return "[" + "; ".join(", ".join(f"{v:.6g}" for v in row) for row in m) + "]"


def convention_text(c: Certification) -> str:
    if c.convention == "unit_mass":
        return ("unit mass: the thesis' matrices of eqs. 7.23-7.25 as printed (no masses; gains are "
                "per unit mass)")
    return ("physical: each drone's velocity rows divided by its mass m_i ("
            + ", ".join(f"{m:g} kg" for m in c.gains.masses_kg[:6])
            + (", ..." if c.gains.n > 6 else "") + ")")


def save_plot(c: Certification, path: str | Path) -> Path | None:
    """Rightmost root's real part against the delay, with the LMI-certified range marked."""
    if not c.curve:
        return None
    from matplotlib.figure import Figure  # no pyplot: never touches the user's backend

    hs = np.array(c.curve["delay_s"])
    re = np.array(c.curve["rightmost_real"])
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    ax.plot(hs, re, "-", color="C0", label="exact: Re of the rightmost root")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhline(-c.alpha, color="C3", ls="--", lw=1, label=f"-alpha = {-c.alpha:g}")
    if c.lmi_margin_s:
        ax.axvspan(0, c.lmi_margin_s, color="C2", alpha=0.25,
                   label=f"LMI certifies decay {c.alpha:g}: h <= {c.lmi_margin_s:.4g} s")
    if c.lmi_margin_alpha0_s and c.lmi_margin_alpha0_s > (c.lmi_margin_s or 0):
        ax.axvspan(c.lmi_margin_s or 0, c.lmi_margin_alpha0_s, color="C2", alpha=0.1,
                   label=f"LMI certifies stability: h <= {c.lmi_margin_alpha0_s:.4g} s")
    if c.exact_alpha_margin_s and c.exact_alpha_margin_s <= hs[-1]:
        ax.axvline(c.exact_alpha_margin_s, color="C3", ls=":", lw=1,
                   label=f"exact: decay rate {c.alpha:g} up to h = {c.exact_alpha_margin_s:.4g} s")
    if math.isfinite(c.exact_margin_s) and c.exact_margin_s <= hs[-1]:
        ax.axvline(c.exact_margin_s, color="C1", ls=":", label=f"exact delay margin {c.exact_margin_s:.4g} s")
    ax.axvline(c.delay_s, color="0.4", lw=1, label=f"delay {c.delay_s:g} s")
    ax.set_xlabel("delay h (s)")
    ax.set_ylabel("max Re(s)")
    ax.set_title(f"Rightmost characteristic root ({c.convention})")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return atomic_savefig(path, fig)


def markdown(c: Certification, plot_name: str | None = None) -> str:
    """The Markdown report."""
    g = c.gains
    L = []
    L.append("# Delay certification (thesis chapter 7)\n")
    L.append(f"**Verdict: {'CERTIFIED' if c.success else 'NOT CERTIFIED'}** at delay "
             f"h = {c.delay_s:g} s and decay rate alpha = {c.alpha:g} "
             "(condition 7.16 for every drone, a numpy-verified certificate of the "
             f"{method_label(c.method, c.order)} LMI"
             + (", and the whole system's exact decay rate at every waypoint" if c.whole_system
                else "") + ").\n")
    L.append("**Which model each number belongs to.** The LMI certifies the *drone subsystem* "
             "(eqs. 7.22-7.25: drones under the outer loop, single worst-case delay); the payload "
             "and cables are covered by the passivity argument of the theorem, not by the LMI. "
             "'Exact answer' is the same drone-only model. 'Whole system' is the linearisation of "
             "drones + taut cables + rigid payload about each waypoint's formation with every "
             "drone's own delay" + (": the verdict's decay rate refers to it." if c.whole_system
                                    else " (not analysed here).") + "\n")
    L.append(f"Status `{c.status.value}`: {c.message}.\n")
    if c.integral:
        from ._certify import INTEGRAL_NOTE
        r = c.rightmost_integral
        L.append(f"**Integral controller (ki = {c.ki_per_s:g}/s).** The "
                 f"{INTEGRAL_NOTE}. Drones only with the integrators at h = {c.delay_s:g} s: "
                 f"rightmost root {r.real:.6g} +- {abs(r.imag):.6g}i, decay rate "
                 f"{-r.real:.6g} {'>' if r.real < -c.alpha else '<='} alpha = {c.alpha:g}.\n")
    L.append(f"- Convention: {convention_text(c)}.")
    L.append("- State per drone [qt_i - q*_i; d/dt qt_i], stacked (6n); single worst-case delay "
             "h = max_i T_i.")
    if c.decomposition.reduced:
        L.append(f"- Structure used: {c.decomposition.kind}, {len(c.decomposition.blocks)} distinct "
                 "block(s); restricting P, Q to it is exact (group averaging).\n")
    else:
        L.append("- Structure used: none (the gains have no common axes and the drones are not "
                 "identical): the full 6n-state problem.\n")
    L.append("## Gains\n")
    L.append("| drone | mass (kg) | K_p | K_d | delay T_i (s) |")
    L.append("|---|---|---|---|---|")
    for i in range(min(g.n, 12)):
        L.append(f"| {g.names[i]} | {g.masses_kg[i]:g} | {_mat(g.kp[i])} | {_mat(g.kd[i])} | "
                 f"{g.delay_s[i]:g} |")
    if g.n > 12:
        L.append(f"| ... ({g.n - 12} more) | | | | |")
    nz = [(i, j) for i in range(g.n) for j in range(g.n) if i != j and np.abs(g.kp_coupling[i, j]).max() + np.abs(g.kd_coupling[i, j]).max() > 0]
    if nz:
        i, j = nz[0]
        same = all(np.allclose(g.kp_coupling[a, b], g.kp_coupling[i, j]) and np.allclose(g.kd_coupling[a, b], g.kd_coupling[i, j]) for a, b in nz)
        L.append(f"\nCoupling: {len(nz) // 2} neighbour pair(s); "
                 + ("every pair: " if same else f"e.g. pair ({g.names[i]}, {g.names[j]}): ")
                 + f"K_p_ij = {_mat(g.kp_coupling[i, j])}, K_d_ij = {_mat(g.kd_coupling[i, j])}.\n")
    else:
        L.append("\nNo coupling (K_p_ij = K_d_ij = 0).\n")

    L.append("## Condition 7.16 (Theorem 5)\n")
    L.append("K_d_i - n T_i I - (1/4) sum_{j != i} (T_j K_p_ij^2 + K_d_ij) > 0 for every drone "
             "(mass-free).\n")
    L.append("| drone | matrix | min eigenvalue | passed |")
    L.append("|---|---|---|---|")
    for i in range(min(g.n, 12)):
        L.append(f"| {g.names[i]} | {_mat(c.condition.matrices[i])} | "
                 f"{c.condition.min_eigenvalues[i]:.6g} | {'yes' if c.condition.success_per_drone[i] else 'NO'} |")
    L.append(f"\n{SEED_NOTE}\n")

    if c.method != "theorem4":
        L.append(f"## {method_label(c.method, c.order)}\n")
        L.append("Exponential transformation z = e^(alpha t) x (A = A1 + alpha I, A_d = "
                 "e^(alpha h) A2), Lyapunov-Krasovskii functional with Legendre-weighted integrals "
                 "of x and the Bessel inequality; normalised max t s.t. tI <= P, S, R <= I, "
                 "Phi <= -tI. The certificate counts only after numpy rebuilds P, S, R, Phi.\n")
        w = c.lmi.worst_verification()
        L.append(f"Status {c.lmi.status.value}, margin t* = {_fmt(c.lmi.margin)}, max eig Phi = "
                 f"{_fmt(None if w is None else w.s_max_eig)}, verified "
                 f"{'yes' if c.lmi.verified else 'no'} ({c.lmi.solver}).\n")
        L.append("Theorem 4 (the thesis' LMI) for comparison:\n")
    L.append("## Theorem 4 LMI (eq. 7.2)\n")
    L.append("S* = [[Abar^T P + P Abar + hQ, h e^{alpha h} Abar^T P A2], [.., -hQ]], "
             "Abar = A1 + alpha I + A2 e^{alpha h}. Normalised (never a bare feasibility "
             "problem); a certificate counts only after numpy confirms P > 0, Q > 0, S* < 0.\n")
    L.append("| Q | normalisation | status | margin t* | max eig S* | verified | solver |")
    L.append("|---|---|---|---|---|---|---|")
    for name, r, norm in (("free", c.lmi, "tI <= P, Q <= I, S* <= -tI"),
                          ("I (thesis)", c.lmi_q_identity, "P >= tI, S* <= -tI")):
        w = r.worst_verification()
        L.append(f"| {name} | {norm} | {r.status.value} | {_fmt(r.margin)} | "
                 f"{_fmt(None if w is None else w.s_max_eig)} | {'yes' if r.verified else 'no'} | {r.solver} |")
    L.append("\nFixing Q = I (as the thesis did) is more conservative than leaving Q free.")
    if c.user is not None:
        u = c.user
        L.append(f"\nUser-supplied certificate (verify-only): min eig P = {u.p_min_eig:.4g}, "
                 f"min eig Q = {u.q_min_eig:.4g}, max eig S* = {u.s_max_eig:.4g}: "
                 f"{'VALID' if u.success else 'NOT valid'}.")
    L.append("")

    L.append("## Exact answer" + (" (PD part of the integral controller)" if c.integral else "")
             + "\n")
    r = c.rightmost
    holds = r.real < -c.alpha
    L.append(f"- Rightmost characteristic root at h = {c.delay_s:g} s: {r.real:.6g} "
             f"{'+-' if abs(r.imag) > 0 else ''}{abs(r.imag):.6g}i (spectral discretisation of the "
             f"infinitesimal generator, Newton-polished; converged: {'yes' if c.roots_converged else 'no'}).")
    L.append(f"- Exact decay rate {c.exact_decay_rate:.6g} {'>' if holds else '<='} alpha = {c.alpha:g}: "
             f"the requested decay rate {'holds' if holds else 'does NOT hold'}.")
    if not c.stable_at_zero:
        L.append("- The system is unstable even without delay.")
    elif c.delay_independent:
        L.append("- Exact delay margin: **none** (no crossing frequency: stable for every delay, "
                 "delay independent).")
    else:
        w, hh = c.crossings[0]
        L.append(f"- Exact delay margin: **{c.exact_margin_s:.6g} s** (first crossing at omega = {w:.6g} rad/s).")
    L.append("")
    L.append("## Margins: how conservative is the LMI"
             + (" (PD part of the integral controller)" if c.integral else "") + "\n")
    L.append(f"| quantity | LMI ({method_label(c.method, c.order)}) | exact (drones only) |")
    L.append("|---|---|---|")
    ex = "inf (delay independent)" if c.delay_independent else _fmt(c.exact_margin_s, 6)
    exa = c.exact_alpha_margin_s
    exa_txt = (f"> {c.exact_alpha_cap_s:.4g} (not reached in the search)"
               if exa is None and c.exact_alpha_cap_s else _fmt(exa, 6))
    L.append(f"| largest delay with decay rate {c.alpha:g} (s) | {_fmt(c.lmi_margin_s, 6)} | {exa_txt} |")
    if c.best_method is not None and c.best_lmi_margin_s is not None:
        L.append(f"| ... best bound available ({method_label(*c.best_method)}) | "
                 f"{_fmt(c.best_lmi_margin_s, 6)} | {exa_txt} |")
    L.append(f"| largest stable delay (s) | {_fmt(c.lmi_margin_alpha0_s, 6)} (alpha -> 0) | {ex} |")
    L.append(f"| largest decay rate at h = {c.delay_s:g} s | {_fmt(c.lmi_max_alpha, 6)} | "
             f"{c.exact_decay_rate:.6g} |")
    if c.lmi_margin_s is None:
        L.append("\n(sweeps skipped)")
    L.append("")
    L.extend(_whole_system_md(c))
    if plot_name:
        L.append(f"![rightmost root against delay]({plot_name})\n")
        L.append("Shaded: delays the LMI certifies (dark: with decay rate alpha; light: stability).\n")
    return "\n".join(L) + "\n"


def _whole_system_md(c: Certification) -> list:
    if c.whole_system is None:
        return ([f"## Whole system\n\n{c.whole_system_note}\n"] if c.whole_system_note else [])
    L = ["## Whole system (drones + taut cables + rigid payload, per waypoint)\n",
         "Linearised about each waypoint's minimum-power formation on the cable constraint "
         "manifold (independent coordinates), every drone with its own delay T_i; exact "
         "rightmost root by the multi-delay spectral method; delay margin with the delays "
         "scaled together.\n",
         "| waypoint | states | rightmost root (whole) | decay rate alpha holds | delay margin (s) "
         "| rightmost root (drones only) |", "|---|---|---|---|---|---|"]
    d = c.rightmost
    for w in c.whole_system:
        if w["decay_rate_holds"] is None:
            L.append(f"| {w['waypoint']} | | not analysed: {w['message']} | | | |")
            continue
        L.append(f"| {w['waypoint']} | {w['n_states']} | {w['rightmost_root_real']:.5g} +- "
                 f"{w['rightmost_root_imag']:.4g}i | {'yes' if w['decay_rate_holds'] else 'NO'} | "
                 f"{_margin_txt(w)} | {d.real:.5g} +- {abs(d.imag):.4g}i |")
    if any(w.get("integrators") for w in c.whole_system):
        L.append(f"\nIntegral controller: the whole system includes the 3n integrators (K_I = "
                 f"{c.ki_per_s:g} K_p); its rightmost roots and delay margins are the integral "
                 "loop's.")
    if c.whole_system_source:
        L.append(f"\nFormations: {c.whole_system_source}.")
    if c.whole_system_note:
        L.append(f"\nAssumption: {c.whole_system_note}.")
    L.append("")
    return L


def _margin_txt(w: dict) -> str:
    dm, cap = w["delay_margin_s"], w["delay_margin_searched_up_to_s"]
    if not w.get("delay_margin_computed", True):
        return "not computed (--no-sweep)"
    if dm is not None:
        return f"{dm:.5g}"
    if cap is None:
        return "none (delay independent)"
    return f"none up to {cap:.3g} s"


def summary(c: Certification) -> str:
    """A short terminal summary."""
    d = c.to_json()
    lines = [
        f"certify: {'CERTIFIED' if c.success else 'NOT CERTIFIED'}  ({c.convention}, h = {c.delay_s:g} s, alpha = {c.alpha:g})"
        + ("" if c.user is None else
           f"; your --verify-p certificate: {'VALID' if c.user.success else 'NOT VALID'}"),
        f"  status {c.status.value}: {c.message}",
        f"  condition 7.16: {'pass' if c.condition.success else 'FAIL'} (min eig per drone "
        + ", ".join(f"{v:.5g}" for v in c.condition.min_eigenvalues[:6]) + (" ..." if c.gains.n > 6 else "") + ")",
        f"  {'Theorem 4, Q free' if c.method == 'theorem4' else method_label(c.method, c.order)}: "
        f"{c.lmi.status.value}, margin {_fmt(c.lmi.margin)}, verified {'yes' if c.lmi.verified else 'no'};"
        f"  Theorem 4 with Q = I: {c.lmi_q_identity.status.value}",
        f"  LMI method: {method_label(c.method, c.order)}",
        *([f"  controller.model integral (ki = {c.ki_per_s:g}/s): condition 7.16, the LMIs and "
           "the margins below are for the PD part (law 7.8) only",
           f"  exact rightmost root with the integrators (drones only) "
           f"{c.rightmost_integral.real:.5g}+-{abs(c.rightmost_integral.imag):.4g}i (decay rate "
           f"{'holds' if c.rightmost_integral.real < -c.alpha else 'FAILS'})"]
          if c.integral else []),
        f"  exact rightmost root (drones only{', PD part' if c.integral else ''}) {c.rightmost.real:.5g}{'+-' + format(abs(c.rightmost.imag), '.4g') + 'i' if c.rightmost.imag else ''}"
        f" (decay rate {'holds' if d['exact']['decay_rate_holds'] else 'fails'})",
        # like with like: the same question asked of the LMI and of the exact roots
        f"  largest delay keeping decay rate {c.alpha:g}: LMI "
        + (_fmt(c.lmi_margin_s) + " s" if c.lmi_margin_s is not None else "not swept (--no-sweep)")
        + ", exact " + (_fmt(c.exact_alpha_margin_s) + " s" if c.exact_alpha_margin_s is not None
                        else "not swept"),
        "  delay margin (stability, decay rate -> 0): LMI "
        + (_fmt(c.lmi_margin_alpha0_s) + " s" if c.lmi_margin_alpha0_s is not None
           else "not swept (--no-sweep)") + ", exact "
        + ("none (delay independent)" if c.delay_independent else _fmt(c.exact_margin_s) + " s"),
    ]
    if c.best_method is not None and c.best_lmi_margin_s is not None:
        lines.append(f"  best LMI bound: {_fmt(c.best_lmi_margin_s)} s ({method_label(*c.best_method)})")
    for w in c.whole_system or []:
        if w["decay_rate_holds"] is None:
            lines.append(f"  whole system {w['waypoint']}: not analysed ({w['message']})")
            continue
        lines.append(f"  whole system {w['waypoint']}"
                     f"{' (with integrators)' if w.get('integrators') else ''}: rightmost "
                     f"{w['rightmost_root_real']:.5g}"
                     f"+-{w['rightmost_root_imag']:.4g}i (decay rate "
                     f"{'holds' if w['decay_rate_holds'] else 'FAILS'}), delay margin {_margin_txt(w)}")
    if c.whole_system is None and c.whole_system_note:
        lines.append(f"  whole system: {c.whole_system_note}")
    elif c.whole_system_note:
        lines.append(f"  whole system assumption: {c.whole_system_note}")
    if c.whole_system is not None and c.whole_system_source:
        lines.append(f"  whole system formations: {c.whole_system_source}")
    if c.user is not None:
        u = c.user
        lines.append(f"  your certificate (--verify-p): {'VALID' if u.success else 'NOT VALID'} "
                     f"at h = {c.delay_s:g} s, alpha = {c.alpha:g} (min eig P {u.p_min_eig:.4g}, "
                     f"min eig Q {u.q_min_eig:.4g}, max eig S* {u.s_max_eig:.4g})"
                     + ("" if u.success else f": {u.message}; exit status 1"))
    return "\n".join(lines)
