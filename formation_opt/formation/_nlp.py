"""How eq. 8.3 is discretised into one CasADi NLP, built once per system.

The payload pose is an NLP parameter, so the same IPOPT instance (exact first and second
derivatives from CasADi's SX graph) serves every waypoint of a mission.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ._pairrows import safe_distance_block
from ._problem import FormationProblem, SolverOptions

_EPS_THRUST = 1e-12  # keeps ||mu||^1.5 twice differentiable at mu = 0 (never reached in hover)
# cold solves of teams above this size get IPOPT's adaptive barrier update (docs/performance.md,
# "The barrier update of mid-size teams", re-checked at real tilts in "Deterministic starts
# carried with the payload" and for n = 20-30 in "The barrier threshold raised to 28"): from
# the spread starts it found lower minima more often at n = 30-50, while at n = 13-28 the
# monotone default was as fast or faster (1.01-1.31x) and lower on average (n = 22-28: lower in
# 28 of 64 cases, higher in 18). Warm solves use it from large_team on.
ADAPTIVE_MU_ABOVE_N = 28


@dataclass(frozen=True)
class ConstraintGroup:
    """A block of rows of ``g``: its name, rows, and the drones it concerns."""

    name: str
    rows: slice
    drones: tuple[tuple[int, ...], ...]  # per row
    kind: str  # "eq" (g = 0), "le" (g <= 0), "ge" (g >= 0)
    unit_scale: np.ndarray  # multiply a row's violation by this to get SI units


@dataclass(frozen=True, eq=False)
class CompiledNLP:
    """The compiled NLP and its bounds; ``x = [q (3n, drone-major), T (n)]``."""

    problem: FormationProblem
    cold: ca.Function
    g_fun: ca.Function
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    groups: tuple[ConstraintGroup, ...]
    _nlp: dict = field(repr=False, default_factory=dict)
    _warm_opts: dict = field(repr=False, default_factory=dict)
    _sqp_opts: dict = field(repr=False, default_factory=dict)
    _cache: dict = field(repr=False, default_factory=dict)

    @property
    def warm(self) -> ca.Function:
        """The warm-start IPOPT instance, built on first use (a one-waypoint job never needs it)."""
        if "warm" not in self._cache:
            self._cache["warm"] = ca.nlpsol("formation_warm", "ipopt", self._nlp, self._warm_opts)
        return self._cache["warm"]

    @property
    def sqp(self) -> ca.Function:
        """CasADi's SQP method on the same NLP (``SolverOptions.nlp_solver``), built on first use.

        L-BFGS Hessian (the exact one is indefinite away from a minimum) and dense QPs solved
        by DAQP, a dual active-set solver for small dense QPs: about 0.04 ms per iteration at
        n = 6, against about 0.2 ms for an IPOPT iteration with its sparse MUMPS factorisation.
        """
        if "sqp" not in self._cache:
            self._cache["sqp"] = ca.nlpsol("formation_sqp", "sqpmethod", self._nlp, self._sqp_opts)
        return self._cache["sqp"]


def raw_answer(sol: dict, stats: dict, solver: str) -> dict:
    """A solver call's answer as plain numpy (what a pool worker sends back): ``x``,
    multipliers, cost, return status, iterations and which solver ("ipopt", "sqpmethod")."""
    return {"x": np.asarray(sol["x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel(),
            "lam_x": np.asarray(sol["lam_x"]).ravel(), "f": float(sol["f"]),
            "return_status": str(stats.get("return_status", "unknown")),
            "iter_count": int(stats.get("iter_count", 0)), "solver": solver}


def build_nlp(problem: FormationProblem, options: SolverOptions,
              clearance_pairs: frozenset = frozenset(),
              safe_pairs: frozenset | None = None, cache: dict | None = None) -> CompiledNLP:
    """Build the CasADi/IPOPT solvers (a cold and a warm-start variant) for ``problem``.

    ``clearance_pairs`` holds ``("cable_drone", i, j)`` / ``("cable_cable", i, j)`` entries
    whose cable clearance becomes a constraint (only pairs that came close, see _clearance).
    ``safe_pairs`` holds the drone pairs ``(i, j)``, ``i < j``, that get a safe-distance row
    (the active set, see ``FormationSolver``); None: every pair with a positive safe distance.
    With an active set the safe-distance rows' derivatives are written out (``_pairrows``) and
    the other rows' derivatives are kept in ``cache`` (a dict owned by the caller, one entry per
    clearance set), so that a rebuild after the active set grew is cheap.
    """
    analytic = safe_pairs is not None
    key = frozenset(clearance_pairs)
    gr = cache.get(key) if cache is not None else None
    if gr is None:
        gr = _graph(problem, key, analytic)
        if cache is not None:
            cache[key] = gr
    s = problem.system
    n = s.n
    cons = s.constraints
    x, par, cost = gr["x"], gr["p"], gr["f"]
    g_rows: list[ca.SX] = []
    lbg: list[float] = []
    ubg: list[float] = []
    groups: list[ConstraintGroup] = []

    def add(name: str, rows, kind: str, drones: list[tuple[int, ...]], scale) -> None:
        start = sum(int(g.shape[0]) for g in g_rows)
        g_rows.append(rows if isinstance(rows, ca.SX) else ca.vertcat(*rows))
        k = int(g_rows[-1].shape[0])
        lo, hi = {"eq": (0.0, 0.0), "le": (-np.inf, 0.0), "ge": (0.0, np.inf)}[kind]
        lbg.extend([lo] * k)
        ubg.extend([hi] * k)
        groups.append(ConstraintGroup(name, slice(start, start + k), tuple(drones), kind,
                                      np.broadcast_to(np.asarray(scale, float), (k,)).copy()))

    for spec in gr["pre"]:
        add(*spec)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if cons.safe_distance_m[i, j] > 0
             and (safe_pairs is None or (i, j) in safe_pairs)]
    d = cons.safe_distance_m
    block = None
    if pairs and analytic:
        block = safe_distance_block(x, n, pairs, np.array([d[i, j] for i, j in pairs]))
        add("safe_distance", block[0], "ge", pairs, 0.5)
    elif pairs:
        q = gr["q"]
        add("safe_distance",
            [(ca.dot(q[i] - q[j], q[i] - q[j]) - d[i, j] ** 2) / d[i, j] for i, j in pairs],
            "ge", pairs, 0.5)
    for spec in gr["post"]:
        add(*spec)
    g = ca.vertcat(*g_rows)
    derivs = {}
    if analytic:
        jac = ca.vertcat(gr["jac_pre"], *([block[1]] if block else []), gr["jac_post"])
        lam = ca.vertcat(gr["lam_pre"], *([block[2]] if block else []), gr["lam_post"])
        hess = gr["hess"] + block[3] if block else gr["hess"]
        derivs = {"grad_f": gr["grad_f"],
                  "jac_g": ca.Function("nlp_jac_g", [x, par], [g, jac]),
                  "hess_lag": ca.Function("nlp_hess_l", [x, par, gr["lam_f"], lam], [hess])}
    return _compile(problem, options, x, par, cost, g, lbg, ubg, groups, derivs)


def _graph(problem: FormationProblem, clearance_pairs: frozenset, derivatives: bool) -> dict:
    """Variables, cost and every row but the safe distances (``pre``: before them, ``post``:
    after them), with their derivatives when ``derivatives`` (see :func:`build_nlp`)."""
    s = problem.system
    n = s.n
    g0 = s.gravity
    m = s.masses_kg
    L = s.cable_lengths_m
    xi = s.power_coeffs
    fsat = s.usable_thrusts_n          # max_thrust x constraints.thrust_margin
    r = s.payload.attachments_m
    cons = s.constraints

    x = ca.SX.sym("x", 4 * n)
    par = ca.SX.sym("p", problem.n_parameters)
    qL = par[0:3]
    R = ca.reshape(par[3:12], 3, 3)  # column-major, matches FormationProblem.parameter
    aL, Mb = par[12:15], par[15:18]  # payload acceleration (world), inertial moment (body)
    acc = [par[18 + 3 * i:21 + 3 * i] for i in range(n)]  # drone accelerations
    q = [x[3 * i:3 * i + 3] for i in range(n)]
    T = [x[3 * n + i] for i in range(n)]
    ez = ca.DM([0.0, 0.0, 1.0])

    f_list, mu_list, c_list = [], [], []
    for i in range(n):
        p_i = qL + ca.mtimes(R, ca.DM(r[i]))
        c_i = q[i] - p_i
        f_i = T[i] * c_i / L[i]
        c_list.append(c_i)
        f_list.append(f_i)
        mu_list.append(m[i] * (g0 * ez + acc[i]) + f_i)
    cost = sum(xi[i] * (ca.dot(mu_list[i], mu_list[i]) + _EPS_THRUST) ** 0.75 for i in range(n))

    pre: list = []
    post: list = []
    specs = pre

    def add(name: str, rows: list, kind: str, drones: list[tuple[int, ...]], scale) -> None:
        specs.append((name, ca.vertcat(*rows), kind, drones, scale))

    # taut cables, scaled to be dimensionless: ||c_i||^2 / l_i^2 - 1 = 0  (violation * l_i/2 ~ m)
    add("cable_length", [ca.dot(c_list[i], c_list[i]) / L[i] ** 2 - 1.0 for i in range(n)],
        "eq", [(i,) for i in range(n)], L / 2.0)
    fsum = sum(f_list[1:], f_list[0]) - s.payload.mass_kg * (g0 * ez + aL)
    add("force_balance", [fsum[k] for k in range(3)], "eq", [tuple(range(n))] * 3, 1.0)
    B = problem.moment_basis
    if B.shape[0]:
        # body-frame moment about the COM: sum_i r_i x (R^T f_i) = M_b (zero at rest), projected
        # on the reachable rows
        mom = sum((ca.cross(ca.DM(r[i]), ca.mtimes(R.T, f_list[i])) for i in range(n)), -Mb)
        mrows = ca.mtimes(ca.DM(B), mom)
        add("moment_balance", [mrows[k] for k in range(B.shape[0])], "eq",
            [tuple(range(n))] * B.shape[0], 1.0)
    add("thrust_limit", [(ca.dot(mu_list[i], mu_list[i]) - fsat[i] ** 2) / fsat[i] for i in range(n)],
        "le", [(i,) for i in range(n)], 0.5)
    specs = post
    # ---- cable clearance (issue 11): only the pairs that came close, scaled like safe_distance
    if clearance_pairs:
        from ._clearance import casadi_point_segment_sq, casadi_segment_segment_sq

        p_att = [qL + ca.mtimes(R, ca.DM(r[i])) for i in range(n)]
        rho, clr = s.rotor_radii_m, cons.cable_clearance_m
        for kind in ("cable_drone", "cable_cable"):
            prs = sorted((i, j) for k, i, j in clearance_pairs if k == kind)
            if not prs:
                continue
            if kind == "cable_drone":
                req = [rho[i] + clr for i, _ in prs]
                sq = [casadi_point_segment_sq(ca, q[i], p_att[j], q[j]) for i, j in prs]
            else:
                req = [clr] * len(prs)
                sq = [casadi_segment_segment_sq(ca, p_att[i], q[i], p_att[j], q[j]) for i, j in prs]
            add(kind, [(sq[k] - req[k] ** 2) / max(req[k], 1e-6) for k in range(len(prs))],
                "ge", prs, 0.5)
    if cons.equal_altitude:
        add("equal_altitude", [q[i][2] - q[0][2] for i in range(1, n)], "eq",
            [(0, i) for i in range(1, n)], 1.0)

    out = {"x": x, "p": par, "f": cost, "q": q, "pre": pre, "post": post}
    if derivatives:
        g_pre = ca.vertcat(*[sp[1] for sp in pre])
        g_post = ca.vertcat(*[sp[1] for sp in post]) if post else ca.SX(0, 1)
        lam_f = ca.SX.sym("lam_f")
        lam_pre = ca.SX.sym("lam_pre", g_pre.shape[0])
        lam_post = ca.SX.sym("lam_post", g_post.shape[0])
        lag = lam_f * cost + ca.dot(lam_pre, g_pre) + (ca.dot(lam_post, g_post) if post else 0)
        out.update(jac_pre=ca.jacobian(g_pre, x), jac_post=ca.jacobian(g_post, x),
                   lam_f=lam_f, lam_pre=lam_pre, lam_post=lam_post,
                   hess=ca.triu(ca.hessian(lag, x)[0]),
                   grad_f=ca.Function("nlp_grad_f", [x, par], [cost, ca.gradient(cost, x)]))
    return out


def _compile(problem, options, x, par, cost, g, lbg, ubg, groups, derivs) -> CompiledNLP:
    s = problem.system
    n = s.n
    cons = s.constraints
    lbx = np.full(4 * n, -np.inf)
    ubx = np.full(4 * n, np.inf)
    lbx[3 * n:] = cons.min_tension_n
    for i in range(n):
        if cons.min_altitude_m is not None:
            lbx[3 * i + 2] = cons.min_altitude_m
        if cons.max_altitude_m is not None:
            ubx[3 * i + 2] = cons.max_altitude_m

    nlp = {"x": x, "p": par, "f": cost, "g": g}
    base = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": options.tol, "ipopt.max_iter": options.max_iter,
            "ipopt.constr_viol_tol": 1e-9, "ipopt.acceptable_tol": 1e-6,
            "ipopt.acceptable_iter": 10, "error_on_fail": False}
    if options.time_limit_s is not None:
        base["ipopt.max_wall_time"] = float(options.time_limit_s)
    warm_opts = dict(base)
    if n > ADAPTIVE_MU_ABOVE_N:
        base["ipopt.mu_strategy"] = "adaptive"
    if n > options.large_team:
        # warm solves of large teams: adaptive from n = 13 (3 IPOPT iterations instead of 4-5
        # along a tilted path at n = 13-24, the same formations; docs/performance.md)
        warm_opts["ipopt.mu_strategy"] = "adaptive"
    for opts in (base, warm_opts):
        opts.update({f"ipopt.{k}": v for k, v in options.ipopt.items()})
        opts.update(derivs)
    warm_opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                      "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9,
                      "ipopt.warm_start_mult_bound_push": 1e-9})
    sqp_opts = {"qpsol": "daqp", "hessian_approximation": "limited-memory",
                "max_iter": int(options.sqp_max_iter), "tol_pr": 1e-9, "tol_du": 1e-9,
                "print_time": False, "print_iteration": False, "print_header": False,
                "print_status": False, "error_on_fail": False,
                "qpsol_options": {"error_on_fail": False}}
    cold = ca.nlpsol("formation_cold", "ipopt", nlp, base)
    return CompiledNLP(
        problem=problem, cold=cold, _nlp=nlp, _warm_opts=warm_opts, _sqp_opts=sqp_opts,
        g_fun=ca.Function("g", [x, par], [g]),
        lbx=lbx, ubx=ubx, lbg=np.array(lbg), ubg=np.array(ubg), groups=tuple(groups))


def violations(nlp: CompiledNLP, x: np.ndarray, par: np.ndarray, active_tol: float = 1e-6
               ) -> list[tuple[float, str, tuple[int, ...]]]:
    """Constraint violations at ``x`` in (approximate) SI units, largest first.

    Inequalities (and bounds) that are active at ``x`` (within ``active_tol``) follow with a
    violation of 0: at a least-infeasible point they are the constraints that block the rest.

    Returns
    -------
    list of (violation, group name, drones)
    """
    g = np.asarray(nlp.g_fun(x, par)).ravel()
    out = []
    for grp in nlp.groups:
        vals = g[grp.rows]
        lo, hi = nlp.lbg[grp.rows], nlp.ubg[grp.rows]
        v = np.maximum(lo - vals, 0.0) + np.maximum(vals - hi, 0.0)
        for k, vk in enumerate(v * grp.unit_scale):
            if vk > active_tol:
                out.append((float(vk), grp.name, grp.drones[k]))
            elif grp.kind != "eq" and min(abs(vals[k] - lo[k]), abs(vals[k] - hi[k])) < active_tol:
                out.append((0.0, grp.name, grp.drones[k]))
    n = nlp.problem.n
    bx = np.maximum(nlp.lbx - x, 0.0) + np.maximum(x - nlp.ubx, 0.0)
    near = np.minimum(np.abs(x - nlp.lbx), np.abs(x - nlp.ubx)) < active_tol
    for idx in np.nonzero((bx > active_tol) | near)[0]:
        name = "tension_min" if idx >= 3 * n else "altitude_bounds"
        out.append((float(bx[idx]) if bx[idx] > active_tol else 0.0, name,
                    (int(idx - 3 * n) if idx >= 3 * n else int(idx // 3),)))
    return sorted(out, key=lambda t: -t[0])


def describe_violations(viol, names: list[str], limit: int = 4) -> str:
    """Sentence naming what is violated and which inequalities block it."""
    def who(dr):
        return ", ".join(names[d] for d in dr)
    bad = [f"{g} ({who(d)}) violated by {v:.3g}" for v, g, d in viol if v > 0][:limit]
    active: dict[str, list[str]] = {}
    for v, g, d in viol:
        if v == 0:
            active.setdefault(g, []).append(who(d))
    txt = "; ".join(bad) if bad else "no constraint clearly violated"
    if active:
        txt += "; binding: " + "; ".join(f"{g} of {' / '.join(ds[:6])}" for g, ds in active.items())
    return txt
