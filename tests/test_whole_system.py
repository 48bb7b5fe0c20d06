"""The whole-system linearisation and the multi-delay roots, against independent models."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lmi import characteristic_roots
from lmi._multidelay import char_matrix_multi, multi_delay_margin, multi_delay_roots
from lmi._whole_system import linearise

ROOT = Path(__file__).resolve().parents[1]
G = 9.81


def test_pendulum_frequency_with_stiff_drone():
    """One drone held by stiff gains, a point mass on a 1.3 m cable: omega = sqrt(g / l)."""
    l, mL = 1.3, 0.3
    ws = linearise([1.0], [l], mL, [[0, 0, 0]], [[0, 0, 2.0]], [0, 0, 2.0 - l], np.eye(3),
                   [mL * G], [1e6 * np.eye(3)], [2e3 * np.eye(3)], np.zeros((1, 1, 3, 3)),
                   np.zeros((1, 1, 3, 3)), [0.0])
    assert ws.dim == 2 * (3 + 3 - 1)
    ev = multi_delay_roots(ws.A0, ws.As, ws.taus, count=4).roots
    assert np.allclose(np.abs(ev.imag), np.sqrt(G / l), rtol=1e-5)
    assert np.all(np.abs(ev.real) < 1e-6)


def _triangle_formation(tilt_deg=20.0, l=(1.0, 1.2, 0.9), mL=0.8):
    """Three drones over a triangular plate, cables tilted outwards symmetrically (equilibrium)."""
    r = np.array([[0.3 * np.cos(a), 0.3 * np.sin(a), 0.0] for a in np.deg2rad([90, 210, 330])])
    b = np.deg2rad(tilt_deg)
    u = np.array([[np.sin(b) * ri[0] / 0.3, np.sin(b) * ri[1] / 0.3, np.cos(b)] for ri in r])
    qL = np.array([0.1, -0.2, 1.0])
    q = qL + r + np.array(l)[:, None] * u
    T = np.full(3, mL * G / (3 * np.cos(b)))
    return r, qL, q, T, np.array(l), mL


def _spring_model_jacobian(m, l, mL, J, r, qL0, q0, T, kp, kd, kpc, kdc, k=1e6, eps=1e-6):
    """Finite-difference Jacobian of a nonlinear model with stiff elastic cables (no delay)."""
    n = len(m)
    l0 = l - T / k  # rest lengths: tension T at the equilibrium length l
    Kc = [kp[i] + kpc[i].sum(axis=0) for i in range(n)]
    Dc = [kd[i] + kdc[i].sum(axis=0) for i in range(n)]
    rho0 = r
    c0 = q0 - qL0 - rho0
    u0 = m[:, None] * G * np.array([0, 0, 1.0]) + T[:, None] * c0 / l[:, None]

    def f(x):
        q = x[:3 * n].reshape(n, 3)
        qL, th = x[3 * n:3 * n + 3], x[3 * n + 3:3 * n + 6]
        v = x[3 * n + 6:6 * n + 6].reshape(n, 3)
        vL, w = x[6 * n + 6:6 * n + 9], x[6 * n + 9:]
        Rm = Rotation.from_rotvec(th).as_matrix()
        rho = rho0 @ Rm.T
        acc = np.zeros((n, 3))
        FL = -mL * G * np.array([0, 0, 1.0])
        tq = np.zeros(3)
        for i in range(n):
            c = q[i] - qL - rho[i]
            fc = k * (np.linalg.norm(c) - l0[i]) * c / np.linalg.norm(c)  # pull on the payload
            u = u0[i] - Kc[i] @ (q[i] - q0[i]) - Dc[i] @ v[i]
            for j in range(n):
                if j != i:
                    u = u + kpc[i, j] @ (q[j] - q0[j]) + kdc[i, j] @ v[j]
            acc[i] = (u - m[i] * G * np.array([0, 0, 1.0]) - fc) / m[i]
            FL = FL + fc
            tq = tq + np.cross(rho[i], fc)
        Jw = Rm @ J @ Rm.T
        wdot = np.linalg.solve(Jw, tq - np.cross(w, Jw @ w))
        return np.concatenate([v.ravel(), vL, w, acc.ravel(), FL / mL, wdot])

    x0 = np.concatenate([q0.ravel(), qL0, np.zeros(3), np.zeros(3 * n + 6)])
    d = x0.size
    Jac = np.zeros((d, d))
    for a in range(d):
        e = np.zeros(d)
        e[a] = eps
        Jac[:, a] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
    return Jac


def test_rigid_payload_matches_stiff_spring_model():
    """Constrained linearisation vs finite differences of an elastic-cable model (k -> large)."""
    r, qL, q, T, l, mL = _triangle_formation()
    m = np.array([0.6, 0.7, 0.8])
    J = np.diag([0.02, 0.03, 0.045])
    rng = np.random.default_rng(5)
    kp = np.stack([np.diag(rng.uniform(3, 6, 3)) for _ in range(3)])
    kd = np.stack([np.diag(rng.uniform(2, 4, 3)) for _ in range(3)])
    kpc = np.zeros((3, 3, 3, 3))
    kdc = np.zeros((3, 3, 3, 3))
    for i in range(3):
        for j in range(3):
            if i != j:
                kpc[i, j] = 0.8 * np.eye(3)
                kdc[i, j] = 0.3 * np.eye(3)
    ws = linearise(m, l, mL, r, q, qL, np.eye(3), T, kp, kd, kpc, kdc, np.zeros(3), inertia=J)
    assert ws.rigid and ws.equilibrium_residual_n < 1e-12
    ours = np.linalg.eigvals(ws.A0)
    spring = np.linalg.eigvals(_spring_model_jacobian(m, l, mL, J, r, qL, q, T, kp, kd, kpc, kdc))
    slow = spring[np.abs(spring) < 100.0]  # the cable-stretch modes are at ~sqrt(k/m) ~ 1e3
    assert len(slow) == len(ours) == 2 * (2 * 3 + 6)
    key = lambda z: (round(z.real, 3), round(abs(z.imag), 3), z.imag)  # noqa: E731
    a, b = sorted(ours, key=key), sorted(slow, key=key)
    assert np.allclose(a, b, rtol=2e-3, atol=2e-3)


def test_multi_delay_equal_delays_match_single_delay():
    A = np.array([[-2.0, 0.0], [0.0, -0.9]])
    Ad = np.array([[-1.0, 0.0], [-1.0, -1.0]])
    one = characteristic_roots(A, Ad, 3.0, count=2).roots
    two = multi_delay_roots(A, [0.3 * Ad, 0.7 * Ad], [3.0, 3.0], count=2).roots
    assert np.allclose(np.sort_complex(one), np.sort_complex(two), atol=1e-9)
    # the classic margin along the ray of a single delay
    assert multi_delay_margin(A, [Ad], [1.0]) == pytest.approx(6.1726, abs=1e-4)


def test_multi_delay_root_against_simulation():
    """x' = -x - 0.5 x(t - 1) - 0.6 x(t - 2.5): rightmost root vs the decay of a simulation."""
    a0, a1, a2, t1, t2 = -1.0, -0.5, -0.6, 1.0, 2.5
    r = multi_delay_roots(np.array([[a0]]), [np.array([[a1]]), np.array([[a2]])], [t1, t2], count=3)
    s = r.rightmost
    res = abs(char_matrix_multi(s, np.array([[a0]]), [np.array([[a1]]), np.array([[a2]])],
                                [t1, t2])[0, 0])
    assert r.converged and res < 1e-10
    # independent: Heun steps with history (method of steps), envelope decay fitted
    dt = 1e-3
    n1, n2 = int(round(t1 / dt)), int(round(t2 / dt))
    steps = int(40 / dt)
    x = np.ones(steps + n2 + 1)
    for k in range(n2, steps + n2):
        f0 = a0 * x[k] + a1 * x[k - n1] + a2 * x[k - n2]
        xp = x[k] + dt * f0
        f1 = a0 * xp + a1 * x[k + 1 - n1] + a2 * x[k + 1 - n2]
        x[k + 1] = x[k] + 0.5 * dt * (f0 + f1)
    t = np.arange(x.size) * dt
    late = t > 20
    peaks = [i for i in np.flatnonzero(late)[1:-1] if abs(x[i]) >= abs(x[i - 1]) and abs(x[i]) >= abs(x[i + 1])]
    rate = np.polyfit(t[peaks], np.log(np.abs(x[peaks])), 1)[0]
    assert rate == pytest.approx(s.real, rel=0.03)


def test_cli_whole_system_json(tmp_path):
    out = tmp_path / "c.json"
    r = subprocess.run([sys.executable, "cli.py", "certify", "data/point_mass_ch8.yaml",
                        "--no-sweep", "--quiet", "--json", str(out)], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr
    j = json.loads(out.read_text())
    ws = j["whole_system"]
    assert len(ws) == 1
    w = ws[0]
    for key in ("rightmost_root_real", "rightmost_root_imag", "decay_rate_holds", "delay_margin_s"):
        assert key in w
    assert w["decay_rate_holds"] == (w["rightmost_root_real"] < -j["alpha"])
    assert j["decay_rate_holds"] == w["decay_rate_holds"]
    # the payload slows the system down: the whole system's rightmost root is right of the
    # drones-only one for the chapter-8 point mass
    assert w["rightmost_root_real"] > j["exact"]["rightmost_root_real"]


def test_tune_improves_whole_system_decay(tmp_path):
    """tune on the chapter-8 system: the written controller section drops into the file, and
    certify (an independent run on the edited file) confirms the better whole-system root."""
    import yaml

    out = tmp_path / "ctrl.yaml"
    r = subprocess.run([sys.executable, "cli.py", "tune", "data/point_mass_ch8.yaml", "--quiet",
                        "--max-evals", "40", "--out", str(out)], cwd=ROOT, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    data = yaml.safe_load((ROOT / "data" / "point_mass_ch8.yaml").read_text())
    data["controller"] = yaml.safe_load(out.read_text())["controller"]
    edited = tmp_path / "tuned.yaml"
    edited.write_text(yaml.safe_dump(data))
    runs = {}
    for name, path in (("seed", ROOT / "data" / "point_mass_ch8.yaml"), ("tuned", edited)):
        js = tmp_path / f"{name}.json"
        rr = subprocess.run([sys.executable, "cli.py", "certify", str(path), "--no-sweep",
                             "--quiet", "--json", str(js)], cwd=ROOT, capture_output=True, text=True)
        assert rr.returncode == 0, rr.stderr
        runs[name] = json.loads(js.read_text())
    seed = runs["seed"]["whole_system"][0]["rightmost_root_real"]
    tuned = runs["tuned"]["whole_system"][0]["rightmost_root_real"]
    assert tuned < seed
    assert runs["tuned"]["condition_716"]["passed"] and runs["tuned"]["lmi"]["verified"]


def test_tune_bad_bounds_exit_2():
    r = subprocess.run([sys.executable, "cli.py", "tune", "data/point_mass_ch8.yaml", "--quiet",
                        "--scale-range", "2", "3"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "--scale-range" in r.stderr and "Traceback" not in r.stderr


def test_linearisation_against_mujoco_simulation():
    """The payload swing of data/rigid_plate_4.yaml in the closed-loop MuJoCo simulator (taut
    tendon cables, rigid payload, per-drone delays) decays and oscillates as the rightmost root
    of the linearisation says."""
    from formation_opt.analysis import whole_system_stability
    from formation_opt.formation import solve_mission
    from formation_opt.model import load_system, matrix_to_quat
    from formation_opt.simulation import SimOptions, simulate, static_hold

    sysm = load_system(ROOT / "data" / "rigid_plate_4.yaml")
    fr = solve_mission(sysm).formations[0]
    s = whole_system_stability(sysm, formations=[fr], margins=False)[0].rightmost
    refs = static_hold(sysm, fr.references_m, fr.positions_m, fr.position_m,
                       matrix_to_quat(fr.rotation), fr.thrusts_n, fr.tensions_n)
    run = simulate(sysm, refs, SimOptions(hold_s=14.0),
                   initial_payload_m=fr.position_m + np.array([0.02, 0.0, 0.0]))
    assert run.completed
    x = run.payload_m[:, 0] - fr.position_m[0]
    t = run.t_s
    pk = [i for i in range(1, len(x) - 1)
          if abs(x[i]) >= abs(x[i - 1]) and abs(x[i]) >= abs(x[i + 1]) and t[i] > 2]
    rate = np.polyfit(t[pk], np.log(np.abs(x[pk])), 1)[0]
    half_period = np.median(np.diff(t[pk]))
    assert rate == pytest.approx(s.real, rel=0.05)
    assert np.pi / half_period == pytest.approx(abs(s.imag), rel=0.03)


@pytest.mark.parametrize("family, moved", [("stabilising", range(6)), ("coupling", (6, 7))])
def test_tune_family_moves_only_its_gains(family, moved):
    """--family coupling keeps the file's K_p, K_d exactly (and stabilising keeps K_p_ij, K_d_ij),
    checked on the written gain matrices against the file's, not on the factors alone."""
    from formation_opt.analysis._tune import _scaled, tune
    from formation_opt.formation import solve_mission
    from formation_opt.model import load_system

    sysm = load_system(ROOT / "data" / "point_mass_ch8.yaml")
    forms = solve_mission(sysm).formations
    res = tune(sysm, max_evals=25, formations=forms, simulate_push=False, family=family)
    fixed = [k for k in range(8) if k not in moved]
    assert np.all(res.factors[fixed] == 1.0)
    c0, c = sysm.controller, _scaled(sysm.controller, res.factors)
    if family == "coupling":
        assert np.array_equal(c.kp, c0.kp) and np.array_equal(c.kd, c0.kd)
    else:
        assert np.array_equal(c.kp_coupling, c0.kp_coupling)
        assert np.array_equal(c.kd_coupling, c0.kd_coupling)
    # the search did move the free gains (25 evaluations of a 2- or 6-dimensional simplex)
    assert len({tuple(np.round(h[0], 9)) for h in res.history}) > 1
    assert all(np.all(np.asarray(h[0])[fixed] == 1.0) for h in res.history)


def test_tune_bad_family_exit_2():
    r = subprocess.run([sys.executable, "cli.py", "tune", "data/point_mass_ch8.yaml", "--quiet",
                        "--family", "gains"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "--family" in r.stderr and "Traceback" not in r.stderr
