"""The packing (volume) pre-check and the thrust-limit lead of the infeasibility diagnosis.

Volumes are checked against hand formulas (a spherical shell; a ball cut to a shell, integrated
over radii with scipy's quad) and the column bound against seeded Monte Carlo; the
"just feasible" team is the 8-point Tammes configuration (largest safe distance 1.2156 m).
"""

import json
import re

import numpy as np
import pytest
import yaml
from scipy.integrate import quad

import cli
import formation_opt as fo
from conftest import DATA
from formation_opt.formation import necessary_conditions, solve_formation
from formation_opt.model import load_system


def hook_team(tmp_path, n, d, *, mass=1.0, length=1.0, name="hook.yaml"):
    """``n`` drones (0.5 kg, 40 N) on one attachment point, cables ``length``, safe distance d."""
    data = {"name": "hook", "gravity": 9.81,
            "payload": {"mass": mass, "attachments": [[0.0, 0.0, 0.0]] * n},
            "drones": [{"name": f"d{i + 1}", "mass": 0.5, "cable_length": length,
                        "max_thrust": 40.0, "power_coeff": 1.0} for i in range(n)],
            "constraints": {"safe_distance": d}, "controller": {"model": "integral"},
            "mission": {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 2.0]}]}}
    f = tmp_path / name
    f.write_text(yaml.safe_dump(data))
    return f


def ball_in_shell_m3(L, r, t):
    """Hand: volume of B(q, r) with ||q|| = L inside L - t <= ||x|| <= L + t, as the integral
    over radii rho of the area of the sphere of radius rho within r of q (a cap)."""
    def cap(rho):
        cos0 = np.clip((rho ** 2 + L ** 2 - r ** 2) / (2 * rho * L), -1.0, 1.0)
        return 2 * np.pi * rho ** 2 * (1 - cos0)
    return quad(cap, L - t, L + t, epsabs=1e-12)[0]


def test_column_bound_is_an_upper_bound_close_to_monte_carlo():
    from formation_opt.formation._packing import room_upper_bound_m3

    # one ball: exact 4/3 pi; random shells: seeded Monte Carlo (an independent estimate)
    one = room_upper_bound_m3(np.zeros((1, 3)), [1.0], [0.0])
    assert 4 / 3 * np.pi <= one <= 1.03 * 4 / 3 * np.pi
    rng = np.random.default_rng(7)
    c = rng.uniform(-1, 1, (6, 3))
    R = rng.uniform(0.6, 1.2, 6)
    rho = 0.5 * R
    bound = room_upper_bound_m3(c, R, rho, z_lo=-0.5, z_hi=np.inf)
    lo, hi = c.min(0) - R.max(), c.max(0) + R.max()
    pts = rng.uniform(lo, hi, (400_000, 3))
    dist = np.linalg.norm(pts[:, None, :] - c[None], axis=2)
    inside = np.any((dist <= R) & (dist >= rho), axis=1) & (pts[:, 2] >= -0.5)
    box = np.prod(hi - lo)
    mc = inside.mean() * box
    se = np.sqrt(inside.mean() * (1 - inside.mean()) / len(pts)) * box
    assert bound >= mc - 4 * se
    assert bound <= 1.08 * mc


def test_hook_team_refused_before_any_start_with_hand_volumes(tmp_path):
    # 12 drones on one hook, 1 m cables, d = 1.2 m: the shells of half-thickness t = 0.15 m
    # (0.25 d/2) around the unit sphere hold 4/3 pi (1.15^3 - 0.85^3) = 3.798 m^3; each
    # drone's ball cut to that shell needs ball_in_shell_m3(1, 0.6, 0.15) = 0.3322 m^3
    from formation_opt.formation._packing import packing_volumes

    s = load_system(hook_team(tmp_path, 12, 1.2))
    need_hand = 12 * ball_in_shell_m3(1.0, 0.6, 0.15)
    room_hand = 4 / 3 * np.pi * (1.15 ** 3 - 0.85 ** 3)
    assert need_hand > room_hand                     # the hand computation refuses it
    need, room = packing_volumes(s, np.zeros(3), np.eye(3), fraction=0.25)
    assert need == pytest.approx(need_hand, rel=1e-4)
    assert room == pytest.approx(room_hand, rel=5e-4) and room >= room_hand   # (+ tolerances)
    msg = [m for m in necessary_conditions(s, [0, 0, 2.0], np.eye(3)) if m.startswith("packing")]
    assert len(msg) == 1
    nums = [float(v) for v in re.findall(r"([\d.]+) m\^3", msg[0])]
    assert nums == [pytest.approx(need_hand, rel=1e-3), pytest.approx(room_hand, rel=1e-3)]
    # the cap bound n pi rho^2 <= 4 pi L^2 of the thin-shell limit: below 4 / sqrt(12) = 1.155 m
    thr = float(re.search(r"below ([\d.]+) m", msg[0]).group(1))
    assert 1.0515 < thr < 1.2              # above the icosahedron's 1.0515 m (feasible)
    assert "room for the balls of 11 of them" in msg[0] and "fewer drones" in msg[0]
    res = solve_formation(s, [0, 0, 2.0])
    assert res.status.value == "infeasible" and res.n_starts == 0 and "packing" in res.message


def test_just_feasible_team_is_not_refused_and_solves(tmp_path):
    # 8 drones on a hook: the square antiprism keeps them 1.2156 m apart on unit cables (the
    # Tammes number for 8 points, 74.86 degrees); at 1.21 m a formation exists
    s = load_system(hook_team(tmp_path, 8, 1.21))
    assert not [m for m in necessary_conditions(s, [0, 0, 2.0], np.eye(3)) if "packing" in m]
    res = solve_formation(s, [0, 0, 2.0])
    assert res.success
    q = res.positions_m
    gaps = [np.linalg.norm(q[i] - q[j]) for i in range(8) for j in range(i + 1, 8)]
    assert min(gaps) >= 1.21 - 1e-6
    # the same team at 1.5 m, beyond the cap bound 8 pi (d/2)^2 <= 4 pi L^2 (d <= 1.414 m),
    # is refused before any start
    far = load_system(hook_team(tmp_path, 8, 1.5, name="far.yaml"))
    res = solve_formation(far, [0, 0, 2.0])
    assert res.status.value == "infeasible" and res.n_starts == 0
    assert res.message.startswith("packing: 8 drones at safe distance 1.5 m")


def test_bundled_missions_are_not_refused():
    from formation_opt.formation._packing import packing_volumes

    for f in sorted(DATA.glob("*.yaml")):
        try:
            s = load_system(f)
        except Exception:       # study and calibration files: not a mission
            continue
        for w in s.waypoints or []:
            need, room = packing_volumes(s, w.position_m, w.rotation)
            assert need < room, f.name
            assert not [m for m in necessary_conditions(s, w.position_m, w.rotation)
                        if m.startswith("packing")], f.name


def test_cli_refuses_over_packed_mission_with_the_numbers(tmp_path, capsys):
    f = hook_team(tmp_path, 12, 1.2)
    out = tmp_path / "out"
    rc = cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-trajectory"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "infeasible" in err and "packing: 12 drones at safe distance 1.2 m need 3.987 m^3" in err
    assert "reduce safe_distance below" in err
    # the files a failed solve writes (as on main for an infeasible waypoint)
    assert sorted(p.name for p in out.iterdir()) == [".formation-opt-manifest.json",
                                                     "formations.csv", "formations.png",
                                                     "summary.json"]
    wp = json.loads((out / "summary.json").read_text())["waypoints"][0]
    assert wp["status"] == "infeasible" and wp["n_starts"] == 0 and "packing" in wp["message"]


def test_thrust_limit_leads_the_diagnosis(tmp_path):
    # 3 drones (0.6 kg, 30 N) on a point mass of 6.3 kg, 1 m cables 1 m apart: total lift
    # 90 N > 79.5 N weight passes the lift check, but the cables must tilt (an equilateral
    # triangle of side 1 m on the unit sphere: 35.3 degrees), where each drone holds at most
    # 20.4 N < 61.8 / 3 N. Straight up they would have 3 (30 - 0.6 g) - 6.3 g = 10.5 N to spare.
    data = {"name": "heavy 3", "gravity": 9.81,
            "payload": {"mass": 6.3, "attachments": [[0.0, 0.0, 0.0]] * 3},
            "drones": [{"name": f"d{i + 1}", "mass": 0.6, "cable_length": 1.0,
                        "max_thrust": 30.0, "power_coeff": 1.0} for i in range(3)],
            "constraints": {"safe_distance": 1.0}, "controller": {"model": "integral"}}
    f = tmp_path / "heavy3.yaml"
    f.write_text(yaml.safe_dump(data))
    res = solve_formation(load_system(f), [0, 0, 2.0])
    assert res.status.value == "infeasible"
    spare = 3 * (30 - 0.6 * 9.81) - 6.3 * 9.81
    assert res.message.startswith("the team is at its thrust limit (3 of 3 drones at max_thrust)")
    assert f"only {spare:.3g} N" in res.message
    assert "keeping the safe distances tilts the cables" in res.message
    assert "raise max_thrust, lighten the payload or add drones" in res.message
    assert res.message.index("thrust limit") < res.message.index("at the least-infeasible point")


def point_mass_3(tmp_path, mass):
    data = {"name": "point mass 3", "gravity": 9.81,
            "payload": {"mass": mass, "attachments": [[0.0, 0.0, 0.0]] * 3},
            "drones": [{"name": f"d{i + 1}", "mass": 0.6, "cable_length": 1.0,
                        "max_thrust": 30.0, "power_coeff": 1.0} for i in range(3)],
            "constraints": {"safe_distance": 1.0}, "controller": {"model": "integral"}}
    f = tmp_path / f"pm3_{mass}.yaml"
    f.write_text(yaml.safe_dump(data))
    return load_system(f)


def support(c, a=0.6 * 9.81, F=30.0):
    """Hand: the most a drone (weight a, thrust F) pulls up on a cable at cos(tilt) = c."""
    return c * np.sqrt(a ** 2 * c ** 2 + F ** 2 - a ** 2) - a * c ** 2


def test_tilt_bound_refuses_a_point_mass_the_tilted_cables_cannot_hold(tmp_path):
    # 3 drones 1 m apart on unit cables from one point: a pair with equal tilts alpha is at
    # most sqrt((2 sin a)^2 + (1 - cos a)^2) apart, 1 m from 3c^2 + 2c - 4 = 0 on; weights 1/2
    # on the three pairs bound the lift by 3 V(c) = 64.48 N. 6.7 kg (65.73 N) is refused.
    c = (-2 + np.sqrt(52)) / 6
    hand = 3 * support(c)
    assert hand == pytest.approx(64.476, abs=1e-3)
    res = solve_formation(point_mass_3(tmp_path, 6.7), [0, 0, 2.0])
    assert res.status.value == "infeasible" and res.n_starts == 0
    assert res.message.startswith("thrust and tilt:")
    held = float(re.search(r"at most ([\d.]+) N", res.message).group(1))
    assert hand <= held <= 1.01 * hand                  # the grid bound: above, and close
    assert "of the payload's 65.73 N weight" in res.message


def test_tilt_bound_lets_the_heaviest_feasible_point_mass_through(tmp_path):
    # the best the three can do is the equilateral triangle of side 1 m around the vertical
    # (tilt arcsin(1 / sqrt 3)): 3 V(sqrt(2/3)) = 61.24 N, i.e. 6.2426 kg; 6.24 kg solves
    limit = 3 * support(np.sqrt(2 / 3)) / 9.81
    assert limit == pytest.approx(6.2426, abs=1e-4)
    s = point_mass_3(tmp_path, 6.24)
    assert necessary_conditions(s, [0, 0, 2.0], np.eye(3)) == []
    from formation_opt.formation._tilt import tilt_bound
    held, need, _ = tilt_bound(s, np.eye(3))
    assert held > need
    assert solve_formation(s, [0, 0, 2.0]).success


def test_altitude_bound_cuts_the_room(tmp_path):
    # 10 drones on a hook, d = 1.2 m, unit cables: without altitude bounds the thin shells hold
    # them (10 pi 0.6^2 < 4 pi); with min_altitude at the payload's height the balls must lie
    # above z_L - 0.6 m and the shells of half-thickness 0.15 m keep
    # [4/3 pi R^3 - pi a^2 (3 R - a) / 3] for R = 1.15, 0.85 (caps of height a = R - 0.6 cut off)
    f = hook_team(tmp_path, 10, 1.2)
    assert not necessary_conditions(load_system(f), [0, 0, 2.0], np.eye(3))
    d = yaml.safe_load(f.read_text())
    d["constraints"]["min_altitude"] = 2.0
    f.write_text(yaml.safe_dump(d))
    s = load_system(f)

    def above(R, h=0.6):
        a = R - h
        return 4 / 3 * np.pi * R ** 3 - np.pi * a ** 2 * (3 * R - a) / 3
    room_hand = above(1.15) - above(0.85)
    need_hand = 10 * ball_in_shell_m3(1.0, 0.6, 0.15)
    msg = necessary_conditions(s, [0, 0, 2.0], np.eye(3))
    assert len(msg) == 1 and msg[0].startswith("packing: 10 drones")
    nums = [float(v) for v in re.findall(r"([\d.]+) m\^3", msg[0])]
    assert nums == [pytest.approx(need_hand, rel=1e-3), pytest.approx(room_hand, rel=1e-3)]
    assert not necessary_conditions(s, [0, 0, 2.7], np.eye(3))   # higher up: room enough


def test_crowded_team_diagnosis_leads_with_the_safe_distances(tmp_path):
    # 10 drones on a hook at d = 1.2 m: no formation (the best 10 points on the unit sphere are
    # 1.0912 m apart, Tammes), but the volume bound does not prove it: the thin shells are
    # 10 ball_in_shell / (4/3 pi (1.15^3 - 0.85^3)) = 87 % full. The diagnosis says so first.
    fill = 10 * ball_in_shell_m3(1.0, 0.6, 0.15) / (4 / 3 * np.pi * (1.15 ** 3 - 0.85 ** 3))
    s = load_system(hook_team(tmp_path, 10, 1.2))
    res = solve_formation(s, [0, 0, 2.0])
    assert res.status.value == "infeasible" and res.n_starts > 0
    assert res.message.startswith("the team looks too crowded for its cables: the drones' "
                                  f"safe-distance balls fill {100 * fill:.0f} % of the room")
    assert "reduce safe_distance, lengthen the cables or use fewer drones" in res.message


def test_single_shell_screen_is_an_upper_bound_of_the_fill():
    """The per-system screen (need over the largest single shell, no column integration) is
    never below the column bound's need / room, so skipping that bound below 0.5 changes no
    verdict: checked on the bundled teams and rings up to 30 drones at several safe distances."""
    from conftest import ring_team_data
    from formation_opt.formation._packing import SHELL_FRACTIONS, _single_shell_ratios, _verdict

    systems = [fo.load_system(DATA / f) for f in ("point_mass_ch8.yaml", "rigid_plate_4.yaml",
                                                 "heavy_lift_8.yaml", "crazyflie_3.yaml")]
    for n, d in ((6, 0.7), (12, 1.2), (30, 1.6), (30, 1.8)):
        data = ring_team_data(n)
        data["constraints"]["safe_distance"] = d
        systems.append(fo.system_from_dict(data, source=f"ring{n}_{d}.yaml"))
    from dataclasses import replace

    for s in systems:             # (as the screen is used: without altitude bounds)
        s = replace(s, constraints=replace(s.constraints, min_altitude_m=None,
                                           max_altitude_m=None))
        cheap = _single_shell_ratios(s)
        _, full = _verdict(s, np.zeros(3), np.eye(3), SHELL_FRACTIONS, fast=False)
        assert all(c >= f * (1 - 1e-12) for c, f in zip(cheap, full)), s.source
