"""The simulator starts in equilibrium: the first logged tensions are the formation's.

A cable that started exactly at its length was inactive for MuJoCo's first physics step (its
soft limit carries load only when stretched), so the payload fell for 1 ms and the limit then
engaged with a jolt of about twice the static tension: that first sample was the reported
``max_tension_n`` (5.53 N against the formation's 2.50 N for ``rigid_plate_4.yaml``).

Tolerance 1e-4 N: moving each drone out by MuJoCo's equilibrium stretch (under 1 um here)
changes its controller's pull by at most (K_p + sum K_p_ij) x stretch, about 1.4e-5 N for the
bundled gains (9-12 N/m plus 1.5 N/m per neighbour), and the formations are verified to 1e-9 N;
the old start was off by about 3 N.
"""

import json

import numpy as np
import pandas as pd
import pytest
from test_simulation_physics import G, one_drone, refs_from

import cli
from conftest import DATA
from formation_opt.model import load_system
from formation_opt.simulation import SimOptions, evaluate, hold_references, simulate

TOL_N = 1e-4


def test_hanging_payload_starts_at_m_l_g():
    """Hand derivation: one drone holding a point mass at rest, the cable carries m_L g from
    the first sample on (the old start logged 1.5-2x that)."""
    mL, m, kp, l = 0.5, 1.0, 400.0, 1.0
    sysm = one_drone(kp, 2 * np.sqrt(kp * m), m=m, mL=mL, l=l)
    drone = np.array([0.0, 0.0, 3.0])
    t = np.array([0.0])
    q = (drone + [0.0, 0.0, mL * G / kp])[None, None]          # K_p E balances the cable
    refs = refs_from(t, q, np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), drone0=drone,
                     payload0=drone - [0, 0, l], thrust0=[0, 0, (m + mL) * G])
    opts = SimOptions(hold_s=0.2)
    run = simulate(sysm, refs, opts)
    T = run.tension_n[:, 0]
    assert T[0] == pytest.approx(mL * G, abs=TOL_N)
    assert np.abs(T - mL * G).max() < TOL_N
    rep = evaluate(sysm, refs, run, opts)
    assert rep.summary["max_tension_n"] == pytest.approx(mL * G, abs=TOL_N)
    assert rep.summary["n_slack_blips"] == 0


def test_hold_starts_and_peaks_at_the_formations_tensions(tmp_path):
    """rigid_plate_4, waypoint 0 held: the first logged tensions are formations.csv's (the
    NLP's, independent of MuJoCo), and so are sim_summary.json's peak and minimum."""
    out = tmp_path / "o"
    assert cli.main(["solve", str(DATA / "rigid_plate_4.yaml"), "-o", str(out), "--quiet",
                     "--no-plot", "--no-trajectory"]) == 0
    system = load_system(DATA / "rigid_plate_4.yaml")
    df = pd.read_csv(out / "formations.csv")
    T_form = df[df["waypoint"] == 0].set_index("drone").loc[system.names, "tension"].to_numpy()
    run = simulate(system, hold_references(system, out, 0), SimOptions(hold_s=0.5))
    assert run.tension_n[0] == pytest.approx(T_form, abs=TOL_N)
    sim = tmp_path / "s"
    assert cli.main(["simulate", str(DATA / "rigid_plate_4.yaml"), str(out), "-o", str(sim),
                     "--waypoint", "0", "--hold-s", "0.5", "--no-plot", "--quiet"]) == 0
    s = json.loads((sim / "sim_summary.json").read_text())
    assert s["max_tension_n"] == pytest.approx(T_form.max(), abs=TOL_N)
    assert s["min_tension_n"] == pytest.approx(T_form.min(), abs=TOL_N)
    assert s["n_slack_blips"] == 0
    csv = pd.read_csv(sim / "sim.csv")
    first = csv.iloc[0][[f"{d}_tension" for d in system.names]].to_numpy(float)
    assert first == pytest.approx(T_form, abs=TOL_N)
