"""certify / tune with ``controller.model: integral``, against hand derivations and an
independent finite-difference model with stiff elastic cables and explicit integrators."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
G = 9.81
CH8 = ROOT / "data" / "point_mass_ch8.yaml"


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def spring_model_roots(m, l, mL, qL0, q0, T, kp, kd, kpc, kdc, KI=None, k=1e6, eps=1e-6):
    """Eigenvalues of a finite-difference Jacobian of a nonlinear point-mass model: stiff
    elastic cables (rest length so that the tension is T), law 7.8 without delay and, with
    ``KI``, integrators ``Z_i' = q0_i - q_i`` whose ``K_I,i Z_i`` adds to drone i's force.
    The cable-stretch modes (|s| ~ sqrt(k / m) ~ 1e3) are dropped."""
    n = len(m)
    l0 = l - T / k
    c0 = q0 - qL0
    u0 = m[:, None] * G * np.array([0, 0, 1.0]) + T[:, None] * c0 / l[:, None]
    nz = 3 * n if KI is not None else 0

    def f(x):
        Z = x[:nz].reshape(-1, 3)
        y = x[nz:]
        q, qL = y[:3 * n].reshape(n, 3), y[3 * n:3 * n + 3]
        v, vL = y[3 * n + 3:6 * n + 3].reshape(n, 3), y[6 * n + 3:]
        acc = np.zeros((n, 3))
        FL = -mL * G * np.array([0, 0, 1.0])
        for i in range(n):
            c = q[i] - qL
            fc = k * (np.linalg.norm(c) - l0[i]) * c / np.linalg.norm(c)
            u = u0[i] - (kp[i] + kpc[i].sum(axis=0)) @ (q[i] - q0[i]) \
                - (kd[i] + kdc[i].sum(axis=0)) @ v[i]
            for j in range(n):
                if j != i:
                    u = u + kpc[i, j] @ (q[j] - q0[j]) + kdc[i, j] @ v[j]
            if KI is not None:
                u = u + KI[i] @ Z[i]
            acc[i] = (u - m[i] * G * np.array([0, 0, 1.0]) - fc) / m[i]
            FL = FL + fc
        dZ = (q0 - q).ravel() if KI is not None else np.zeros(0)
        return np.concatenate([dZ, v.ravel(), vL, acc.ravel(), FL / mL])

    x0 = np.concatenate([np.zeros(nz), q0.ravel(), qL0, np.zeros(3 * n + 3)])
    d = x0.size
    Jac = np.zeros((d, d))
    for a in range(d):
        e = np.zeros(d)
        e[a] = eps
        Jac[:, a] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
    ev = np.linalg.eigvals(Jac)
    return ev[np.abs(ev) < 100.0]


def _gains_of(path):
    from formation_opt.model import load_system

    s = load_system(path)
    return s, s.controller


def _read_csv_formation(outdir, system):
    """Drone positions, tensions and the payload position of waypoint 0, read here."""
    import pandas as pd

    df = pd.read_csv(Path(outdir) / "formations.csv")
    df = df[df["waypoint"] == 0].set_index("drone").loc[list(system.names)]
    return (df[["x", "y", "z"]].to_numpy(float), df["tension"].to_numpy(float),
            df[["payload_x", "payload_y", "payload_z"]].to_numpy(float)[0])


@pytest.fixture(scope="module")
def integral_case(tmp_path_factory):
    """The chapter-8 point mass under a soft integral loop (kp = kd = 1, coupling 0.2), one
    waypoint, solved once by `formation-opt solve`."""
    d = tmp_path_factory.mktemp("integral")
    data = yaml.safe_load(CH8.read_text())
    data["controller"] = {"model": "integral", "kp": 1.0, "kd": 1.0, "kp_coupling": 0.2,
                          "kd_coupling": 0.2, "delay": 0.04}
    f = d / "pm_integral.yaml"
    f.write_text(yaml.safe_dump(data))
    r = _cli("solve", f, "-o", d / "out", "--quiet")
    assert r.returncode == 0, r.stderr
    system, c = _gains_of(f)
    q, T, qL = _read_csv_formation(d / "out", system)
    ev = spring_model_roots(system.masses_kg, system.cable_lengths_m, system.payload.mass_kg,
                            qL, q, T, c.kp, c.kd, c.kp_coupling, c.kd_coupling, KI=1.0 * c.kp)
    ev_pd = spring_model_roots(system.masses_kg, system.cable_lengths_m,
                               system.payload.mass_kg, qL, q, T, c.kp, c.kd, c.kp_coupling,
                               c.kd_coupling)
    return f, d / "out", ev, ev_pd


def test_one_drone_integral_linearisation_hand_derivation():
    """One drone (m) holding a point mass (m_L) on a cable l: vertically the two move together,
    (m + m_L) s^3 + kd s^2 + kp s + ki kp = 0; horizontally a pendulum with the integrator,
    state [Z, x, x_L, x', x_L'] built here by hand. lmi.linearise with integral_gains must have
    exactly these 13 eigenvalues."""
    from lmi import linearise

    m, mL, l, ki = 0.67, 0.41, 1.1, 0.8
    kp, kd = np.diag([4.0, 3.0, 5.0]), np.diag([3.0, 2.5, 3.5])
    T = mL * G
    ws = linearise([m], [l], mL, [[0, 0, 0]], [[0, 0, 1.0 + l]], [0, 0, 1.0], np.eye(3), [T],
                   [kp], [kd], np.zeros((1, 1, 3, 3)), np.zeros((1, 1, 3, 3)), [0.0],
                   integral_gains=[ki * kp])
    ours = np.linalg.eigvals(ws.A0)
    hand = list(np.roots([m + mL, kd[2, 2], kp[2, 2], ki * kp[2, 2]]))
    for a in (0, 1):
        p, d = kp[a, a], kd[a, a]
        A = np.array([[0, -1, 0, 0, 0],
                      [0, 0, 0, 1, 0],
                      [0, 0, 0, 0, 1],
                      [ki * p / m, -(p + T / l) / m, T / (l * m), -d / m, 0],
                      [0, T / (l * mL), -T / (l * mL), 0, 0]])
        hand += list(np.linalg.eigvals(A))
    assert ws.A0.shape == (13, 13) and ws.n_integrators == 3
    key = lambda z: (round(z.real, 6), round(z.imag, 6))  # noqa: E731
    assert np.allclose(sorted(ours, key=key), sorted(hand, key=key), atol=1e-8)


def test_drones_only_integral_roots_hand_derivation():
    """Two identical drones, symmetric coupling: the sum / difference modes per axis have
    s (m s^2 + (kd + kdc) s + kp + kpc -+ (kpc + kdc s) e^(-s h)) + ki kp = 0. At h = 0 the
    rightmost root is the largest of the cubics' roots (np.roots); at h > 0 the root the
    spectral method returns makes one of the characteristic functions vanish."""
    from lmi import integral_delay_matrices, make_gains, multi_delay_roots

    m, kp, kd, kpc, kdc, ki = 0.7, 3.0, 2.0, 0.9, 0.4, 1.5
    g = make_gains(kp, kd, kpc, kdc, delay_s=0.0, masses_kg=[m, m])
    A1, A2 = integral_delay_matrices(g, ki * np.asarray(g.kp))
    assert A1.shape == (18, 18)
    r0 = multi_delay_roots(A1 + A2, [], [], count=1).rightmost
    # the e^(-sh) term at h = 0: -+ (kpc + kdc s) moves into the s^1 and s^2 coefficients
    cubic = [np.roots([m, kd + kdc - sgn * kdc, kp + kpc - sgn * kpc, ki * kp]) for sgn in (1, -1)]
    best = max(np.concatenate(cubic), key=lambda z: z.real)
    assert r0.real == pytest.approx(best.real, abs=1e-9)
    h = 0.3
    r = multi_delay_roots(A1, [A2], [h], count=1).rightmost
    f = [r * (m * r**2 + (kd + kdc) * r + kp + kpc - sgn * (kpc + kdc * r) * np.exp(-r * h))
         + ki * kp for sgn in (1, -1)]
    assert min(abs(x) for x in f) < 1e-8


def test_certify_integral_whole_system_against_spring_model(integral_case, tmp_path):
    """The tester's case: the soft integral loop decays at ~0.04/s with its integrators, the
    PD part at ~0.49/s. certify --alpha 0.05 must say no (exit 1), and its whole-system root
    (at delay 0, the spring model's) must be the integral loop's."""
    f, out, ev, ev_pd = integral_case
    js = tmp_path / "c.json"
    r = _cli("certify", f, "--no-sweep", "--alpha", "0.05", "--delay", "0", "--formations", out,
             "--json", js)
    assert r.returncode == 1, r.stdout + r.stderr
    d = json.loads(js.read_text())
    w = d["whole_system"][0]
    assert w["integrators"] is True and w["ki_per_s"] == 1.0
    assert w["rightmost_root_real"] == pytest.approx(ev.real.max(), rel=1e-3)
    assert ev.real.max() > -0.05 > ev_pd.real.max()        # the case discriminates
    assert d["controller_model"] == "integral" and "PD part" in d["integral"]["note"]
    assert "PD part" in r.stdout and "with integrators" in r.stdout


def test_certify_integral_default_delay_says_no(integral_case):
    """The reported command (file's delay 0.04 s, no --formations): NOT CERTIFIED, exit 1."""
    f, _, _, _ = integral_case
    r = _cli("certify", f, "--no-sweep", "--alpha", "0.05")
    assert r.returncode == 1 and "NOT CERTIFIED" in r.stdout


def test_tune_integral_keeps_integrators(integral_case):
    """tune evaluates the integral loop with its integrators: the file's gains' whole-system
    decay rate at delay 0 is the spring model's, not the PD part's."""
    from formation_opt.analysis._formations_csv import read_formations
    from formation_opt.analysis._tune import tune
    from formation_opt.model import load_system

    f, out, ev, ev_pd = integral_case
    s = load_system(f)
    res = tune(s, delay_s=0.0, max_evals=3, simulate_push=False, alpha=0.01,
               formations=read_formations(s, out))
    assert res.seed["decay_rate"] == pytest.approx(-ev.real.max(), rel=1e-3)
    assert res.ki_per_s == 1.0


@pytest.mark.parametrize("extra,key", [
    (["--alpha", "nan"], "--alpha"), (["--alpha", "inf"], "--alpha"),
    (["--alpha", "-1"], "--alpha"), (["--alpha", "0"], "--alpha"),
    (["--max-evals", "-5"], "--max-evals"), (["--delay", "1e9"], "--delay"),
    (["--ki", "0"], "--ki"),
])
def test_tune_option_validation(extra, key, tmp_path):
    out = tmp_path / "ctrl.yaml"
    r = _cli("tune", CH8, "--quiet", "--out", out, *extra)
    assert r.returncode == 2 and key in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_tune_simulates_at_the_analysed_delay():
    """At --delay 0.4 the whole-system root of the chapter-8 gains is about -0.92 (against
    -1.28 at the file's 0.04 s); the MuJoCo push decay, a second, nonlinear method, must follow
    it (at 0.04 s the push gives -1.49)."""
    from formation_opt.analysis._tune import tune
    from formation_opt.model import load_system

    s = load_system(CH8)
    res = tune(s, delay_s=0.4, max_evals=1)
    re = res.seed["rightmost"][0].real
    assert re == pytest.approx(-0.92, abs=0.01)
    assert res.simulated_decay_seed == pytest.approx(re, rel=0.08)
    assert res.simulated_delay_s == [0.4, 0.4, 0.4]


def test_integral_team_larger_than_the_payloads_freedoms(tmp_path):
    """Four drones on a point mass (n > 3): the integrators of one tension split move nothing
    (the cables take the force up), which made an exact eigenvalue 0 and every such team "not
    certified", whatever its gains. The motion's rightmost root must be the spring model's
    (its tension-split modes, near zero with stiff elastic cables, are not motion and are
    left out there too: |s| < 1e-3)."""
    from conftest import ring_team_data

    data = ring_team_data(4, radius_m=0.0)
    data["constraints"]["safe_distance"] = 0.6
    data["controller"] = {"model": "integral", "kp": [6.0, 6.0, 8.0], "kd": [4.0, 4.0, 5.0],
                          "delay": 0.0}
    data["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.2]}]}
    f = tmp_path / "pm4_integral.yaml"
    f.write_text(yaml.safe_dump(data))
    r = _cli("solve", f, "-o", tmp_path / "out", "--quiet", "--no-trajectory")
    assert r.returncode == 0, r.stderr
    system, c = _gains_of(f)
    q, T, qL = _read_csv_formation(tmp_path / "out", system)
    assert (T > 1e-3).all()                               # every cable carries load
    ev = spring_model_roots(system.masses_kg, system.cable_lengths_m, system.payload.mass_kg,
                            qL, q, T, c.kp, c.kd, c.kp_coupling, c.kd_coupling, KI=1.0 * c.kp)
    motion = ev[np.abs(ev) > 1e-3]
    assert len(ev) - len(motion) == 1                     # the premise: one tension-split mode
    js = tmp_path / "c.json"
    r = _cli("certify", f, "--no-sweep", "--alpha", "0.01", "--formations", tmp_path / "out",
             "--json", js)
    w = json.loads(js.read_text())["whole_system"][0]
    assert w["rightmost_root_real"] == pytest.approx(motion.real.max(), rel=1e-3)
    assert w["rightmost_root_real"] < -0.01 and r.returncode == 0, r.stdout + r.stderr


def test_ki_is_named_where_it_matters(tmp_path):
    """tune --ki K on an integral loop writes K into the section's header (ki is an option,
    not a mission key); --ki on a PD controller says it has no effect."""
    r = _cli("certify", ROOT / "data" / "crazyflie_3.yaml", "--ki", "2", "--no-sweep",
             "--no-whole-system")
    assert "--ki 2 has no effect" in r.stderr and "'pd'" in r.stderr
    data = yaml.safe_load(CH8.read_text())
    data["controller"]["model"] = "integral"
    f = tmp_path / "int.yaml"
    f.write_text(yaml.safe_dump(data))
    out = tmp_path / "t.yaml"
    r = _cli("tune", f, "--ki", "3", "--max-evals", "2", "--out", out, "--alpha", "0.1")
    assert out.exists(), r.stdout + r.stderr
    assert "ki = 3/s" in out.read_text() and "--ki 3" in out.read_text()
