"""The tune report's simulated step of the payload reference, against independent references.

* the MuJoCo closed loop's step response against the linearised whole-system model's
  (lmi.linearise: taut cables as constraints), integrated here by RK4 with the delayed
  signals' history: a step of every reference by the same offset is, in the coordinates of
  the new (translated) equilibrium, the start ``-offset`` with the transmitted signals of the
  old equilibrium (deviation zero) before the step;
* the step metrics against the closed forms of first- and second-order responses.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_opt.analysis._step import simulated_step, step_metrics

ROOT = Path(__file__).resolve().parents[1]


def _linear_step(ws, n, step_m, axis, t_end, dt=1e-3):
    """Payload displacement / step of the linearised model after a reference step."""
    N = ws.basis
    k = N.shape[1]
    e = np.zeros(3)
    e[axis] = step_m
    te = np.zeros(N.shape[0])
    te[:3 * n + 3] = np.tile(e, n + 1)  # every drone and the payload translated
    assert np.abs(N @ (N.T @ te) - te).max() < 1e-12  # a translation keeps the cables taut
    (A,), (T,) = ws.As, ws.taus
    m = int(round(T / dt))
    K = int(round(t_end / dt))
    X = np.zeros((K + 1, 2 * k))
    X[0, :k] = -(N.T @ te)

    def delayed(j):  # x(j dt - T); zero deviation before the step
        s = j - m
        if s < 0:
            return np.zeros(2 * k)
        lo = int(np.floor(s))
        f = s - lo
        return X[lo] if f == 0 else (1 - f) * X[lo] + f * X[lo + 1]

    def rhs(x, j):
        return ws.A0 @ x + A @ delayed(j)

    for i in range(K):
        k1 = rhs(X[i], i)
        k2 = rhs(X[i] + 0.5 * dt * k1, i + 0.5)
        k3 = rhs(X[i] + 0.5 * dt * k2, i + 0.5)
        k4 = rhs(X[i] + dt * k3, i + 1)
        X[i + 1] = X[i] + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    t = dt * np.arange(K + 1)
    return t, 1.0 + (N[3 * n + axis] @ X[:, :k].T) / step_m


def test_simulated_step_matches_the_linearised_whole_system():
    from formation_opt.formation import solve_mission
    from formation_opt.model import load_system
    from lmi import linearise

    s = load_system(ROOT / "data" / "point_mass_ch8.yaml")
    fr = solve_mission(s).formations[0]
    c = s.controller
    r = simulated_step(s, c, fr, step_m=0.05, axis=0, hold_s=6.0)
    assert r is not None and r.static_tension_n == pytest.approx(max(fr.tensions_n))
    ws = linearise(s.masses_kg, s.cable_lengths_m, s.payload.mass_kg, s.payload.attachments_m,
                   fr.positions_m, fr.position_m, fr.rotation, fr.tensions_n, c.kp, c.kd,
                   c.kp_coupling, c.kd_coupling, c.delay_s, gravity=s.gravity)
    tl, yl = _linear_step(ws, s.n, 0.05, 0, 6.0)
    # 500 Hz zero-order hold, delay in whole control steps, soft cable limits: within 1 % of
    # the step (measured 0.13 %)
    assert np.abs(np.interp(tl, r.t_s, r.response) - yl).max() < 0.01
    rise, settle, over = step_metrics(tl, yl)
    assert r.rise_time_s == pytest.approx(rise, rel=0.02)
    assert r.settling_time_s == pytest.approx(settle, rel=0.02)
    assert r.overshoot_pct == pytest.approx(over, abs=0.5)
    assert over > 5  # the file's gains overshoot: the comparison is not of two flat lines
    assert r.peak_tension_n > r.static_tension_n


def test_step_metrics_closed_forms():
    t = np.linspace(0.0, 20.0, 200001)
    tau = 0.7
    rise, settle, over = step_metrics(t, 1 - np.exp(-t / tau))
    assert rise == pytest.approx(tau * np.log(9), rel=1e-4)
    assert settle == pytest.approx(tau * np.log(50), abs=2e-4)
    assert over == 0.0
    z, w = 0.3, 2.0
    wd = w * np.sqrt(1 - z * z)
    y = 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))
    assert step_metrics(t, y)[2] == pytest.approx(100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)),
                                                  rel=1e-5)
    assert step_metrics(t[:100], 1 - np.exp(-t[:100] / tau))[1] is None  # not settled yet


def test_tune_report_has_the_step_and_its_figure(tmp_path):
    rep = tmp_path / "report.md"
    r = subprocess.run([sys.executable, "cli.py", "tune", "data/point_mass_ch8.yaml", "--quiet",
                        "--max-evals", "10", "--report", str(rep)], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr
    text = rep.read_text()
    assert "step of the payload reference along x: overshoot" in text
    assert "![step response](report_step.png)" in text
    png = tmp_path / "report_step.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
