"""Issue 10, items 6-11: names, written precision, tracebacks, physical ranges, bounded work,
and argument checks of the public low-level functions."""

from __future__ import annotations

import copy
import io
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml

import cli
import formation_opt as fo
from conftest import DATA, ROOT
from formation_opt.core import InputError, Progress, _progress

CH8 = fo.read_yaml(DATA / "point_mass_ch8.yaml")


def ch8(**changes):
    d = copy.deepcopy(CH8)
    for path, value in changes.items():
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
    return d


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


# ----------------------------------------------------------------- 6. drone names
@pytest.mark.parametrize("names, bad_index, words", [
    (["a_3", "a", "a/"], 2, "letters, digits"),          # the original collision
    (["a b", "a_b", "c"], 0, "letters, digits"),
    (["", "b", "c"], 0, "letters, digits"),
    ([7, "b", "c"], 0, "expected a text name"),
    (["cf1", "CF1", "c"], 1, "unique"),                 # one file on a case-insensitive disk
    (["_x", "b", "c"], 0, "starting with a letter or digit"),
    (["x" * 33, "b", "c"], 0, "1 to 32"),
    (["../up", "b", "c"], 0, "letters, digits"),
])
def test_unsafe_or_colliding_drone_names_are_refused(names, bad_index, words):
    d = copy.deepcopy(CH8)
    for dr, name in zip(d["drones"], names):
        dr["name"] = name
    with pytest.raises(InputError) as exc:
        fo.system_from_dict(d, "m.yaml")
    assert exc.value.key == f"drones[{bad_index}].name" and words in str(exc.value)


def test_safe_names_each_get_their_own_file(tmp_path, capsys):
    d = copy.deepcopy(CH8)
    for dr, name in zip(d["drones"], ["a_3", "a", "A-2"]):
        dr["name"] = name
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    assert cli.main(["solve", str(f), "-o", str(tmp_path / "o"), "--quiet", "--no-plot"]) == 0
    cs = tmp_path / "o" / "crazyswarm"
    assert sorted(p.name for p in cs.iterdir()) == ["A-2.csv", "a.csv", "a_3.csv"]
    traj = pd.read_csv(tmp_path / "o" / "trajectory.csv")
    for name in ("a_3", "a", "A-2"):     # each file holds its own drone's path
        poly = fo.read_crazyswarm(cs / f"{name}.csv")
        first = traj[traj["drone"] == name].iloc[0]
        assert np.allclose(np.asarray(poly(float(first["t"])))[:3],
                           first[["x", "y", "z"]].to_numpy(float), atol=1e-9)
    bad = copy.deepcopy(d)
    bad["drones"][2]["name"] = "a/"
    f.write_text(yaml.safe_dump(bad))
    assert cli.main(["solve", str(f), "-o", str(tmp_path / "p"), "--quiet"]) == 2
    assert "drones[2].name" in capsys.readouterr().err and not (tmp_path / "p").exists()


# ----------------------------------------------------------------- 7. written precision
def test_written_formation_reproduces_the_verified_one_at_utm_coordinates(tmp_path):
    """The original failure: with %.9g the file's cables were 1.7 mm off at UTM coordinates.
    The written numbers must be the verified doubles, and the physics re-checked from the
    file alone must hold."""
    origin = np.array([512345.0, 4512345.0, 0.6])
    system = fo.system_from_dict(ch8(**{"mission.waypoints.0.position": origin.tolist()}),
                                 "utm.yaml")
    mission = fo.solve_mission(system)
    assert mission.success
    fo.formation.write_outputs(system, mission, tmp_path, plot=False)
    rep = fo.write_trajectories(system, mission, tmp_path, plot=False)
    assert rep.success
    df = pd.read_csv(tmp_path / "formations.csv")
    q = df[["x", "y", "z"]].to_numpy(float)
    f = mission.formations[0]
    assert np.array_equal(q, f.positions_m)                              # exact round trip
    assert np.array_equal(df[["x_ref", "y_ref", "z_ref"]].to_numpy(float), f.references_m)
    payload = df[["payload_x", "payload_y", "payload_z"]].to_numpy(float)
    assert np.array_equal(payload[0], origin)
    # re-check from the file: cable lengths and safe distance (point mass: p_i = payload)
    cable = np.linalg.norm(q - payload, axis=1)
    extent = float(np.ptp(q, axis=0).max())
    assert np.abs(cable - system.cable_lengths_m).max() < 1e-9 * max(extent, 1.0) * 10
    ds = system.constraints.safe_distance_m
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.linalg.norm(q[i] - q[j]) >= ds[i, j] - 1e-8
    # trajectory.csv: the hold's references are the formation's references, to the bit
    traj = pd.read_csv(tmp_path / "trajectory.csv")
    t0 = traj[traj["t"] == traj["t"].min()]
    for i, name in enumerate(system.names):
        row = t0[t0["drone"] == name][["x", "y", "z"]].to_numpy(float)[0]
        assert np.abs(row - f.references_m[i]).max() < 1e-8


def test_a_writer_that_loses_digits_is_caught_before_publishing(tmp_path, monkeypatch):
    """The old %.9g format, put back: the read-back check refuses to publish the file."""
    from formation_opt.formation import _output
    system = fo.system_from_dict(ch8(**{"mission.waypoints.0.position": [512345.0, 4512345.0,
                                                                         0.6]}), "utm.yaml")
    mission = fo.solve_mission(system)
    monkeypatch.setattr(_output, "FLOAT_FORMAT", "%.9g")
    with pytest.raises(RuntimeError, match="does not reproduce the verified numbers"):
        _output.write_outputs(system, mission, tmp_path / "o", plot=False)
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------- 8. tracebacks -> exit 2
def test_negative_seed_exits_2_without_traceback(tmp_path):
    r = run_cli("solve", "--seed", "-1", "-o", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--seed" in r.stderr


def test_yaml_complex_key_and_deep_nesting_exit_2(tmp_path, monkeypatch, capsys):
    (tmp_path / "complex.yaml").write_text("? [1, 2]\n: 3\n")
    (tmp_path / "deep.yaml").write_text("a: " + "[" * 5000 + "]" * 5000 + "\n")
    words = {"complex.yaml": "mapping key must be plain", "deep.yaml": "nested too deeply"}
    # as a user runs it (the shared loader of every command), then the other commands in-process
    for name, argv in (("complex.yaml", ["solve", "complex.yaml", "-o", "o"]),
                       ("deep.yaml", ["certify", "deep.yaml", "--no-sweep"])):
        r = run_cli(*argv, cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert words[name] in r.stderr and name in r.stderr
    monkeypatch.chdir(tmp_path)
    for name in words:
        for argv in (["certify", name, "--no-sweep"], ["solve", name, "-o", "o"],
                     ["calibrate", str(DATA / "calib_example_log.csv"), "--system", name,
                      "-o", "p.yaml"]):
            assert cli.main(argv) == 2
            assert words[name] in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "p.yaml").exists()


def test_yaml_alias_bomb_is_refused_before_use(tmp_path):
    """A sibling of the deep nesting: nine aliases deep expand to 9**9 values."""
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 9)}]" for k in range(1, 9)]
    lines += ["controller: {kp: *a8}"]
    (tmp_path / "bomb.yaml").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="aliases"):
        fo.read_yaml(tmp_path / "bomb.yaml")
    (tmp_path / "loop.yaml").write_text("a: &a [*a]\n")          # a recursive structure
    with pytest.raises(InputError, match="aliases"):
        fo.read_yaml(tmp_path / "loop.yaml")


# ----------------------------------------------------------------- 9. physical ranges
@pytest.mark.parametrize("key, value, words", [
    ("payload.mass", 1e308, "payload.mass: expected a value in [1e-06, 100000] kg, got 1e+308"),
    ("drones.0.max_thrust", 1e300, "drones[0].max_thrust: expected a value in [0.001, 1e+06] N"),
    ("drones.1.cable_length", 1e300, "drones[1].cable_length"),
    ("drones.2.mass", 1e-9, "drones[2].mass: expected a value in [0.001, 10000] kg, got 1e-09"),
    ("constraints.min_tension", 1e300, "constraints.min_tension"),
    ("constraints.safe_distance", 1e300, "constraints.safe_distance"),
    ("mission.waypoints.0.position", [1e300, 0, 0], "mission.waypoints[0].position"),
    ("mission.waypoints.0.t", 1e300, "mission.waypoints[0].t"),
    ("gravity", 1e6, "gravity: expected a value in [0.1, 100] m/s^2"),
    ("controller.kp", [1e300, 1, 1], "controller.kp"),
    ("controller.delay", 1e9, "controller.delay"),
])
def test_absurd_numbers_are_refused_naming_key_and_range(key, value, words):
    with pytest.raises(InputError) as exc:
        fo.system_from_dict(ch8(**{key: value}), "m.yaml")
    assert words in str(exc.value), str(exc.value)


def test_the_top_of_the_thrust_range_still_solves():
    """max_thrust: 1e300 gave numerical_error on a feasible mission; the range's top solves."""
    d = ch8()
    for dr in d["drones"]:
        dr["max_thrust"] = fo.model.RANGES["max_thrust"][1]
    mission = fo.solve_mission(fo.system_from_dict(d, "m.yaml"))
    assert mission.success


# ----------------------------------------------------------------- 10. bounded, reported work
@pytest.mark.parametrize("argv", [["--audit", "1000000000000"], ["--starts", "1000000"],
                                  ["--refresh", "100000"], ["--starts", "0"],
                                  ["--workers", "-1"]])
def test_counts_are_bounded(tmp_path, capsys, argv):
    assert cli.main(["solve", "-o", str(tmp_path / "o"), "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert argv[0] in err and "expected an integer in" in err
    assert not (tmp_path / "o").exists()


class _Clock:
    def __init__(self, step):
        self.t, self.step = 0.0, step

    def __call__(self):
        self.t += self.step
        return self.t


def test_progress_in_a_log_is_plain_lines_with_an_early_estimate(monkeypatch):
    monkeypatch.setattr(_progress.time, "perf_counter", _Clock(2.0))   # 2 s per item
    log = io.StringIO()                                                 # not a terminal
    with Progress("solve: formations", 800, stream=log) as p:
        for _ in range(20):
            p.update()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert lines[0].startswith("solve: formations: estimated") and "min in all" in lines[0]
    assert any("solves" in ln and "left" in ln for ln in lines[1:])
    quiet = io.StringIO()
    with Progress("x", 800, enabled=False, stream=quiet) as p:
        p.update(10)
    assert quiet.getvalue() == ""


def test_progress_estimate_leaves_the_first_items_setup_out(monkeypatch):
    """A multistart whose first run also builds the NLP: 100 s, then 1 s per run. By hand, 64
    runs take 100 + 63 = 163 s; a rate over all finished runs would have said 6,400 s."""
    clock = {"t": 0.0}
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock["t"])
    log = io.StringIO()
    with Progress("formation (20 drones)", 64, stream=log, unit="IPOPT runs") as p:
        clock["t"] = 100.0
        p.update()
        assert p.estimate_s() is None                           # one item: no rate yet
        for _ in range(3):
            clock["t"] += 1.0
            p.update()
        assert p.estimate_s() == pytest.approx(163.0)
    assert log.getvalue().splitlines() == [
        "formation (20 drones): 1/64 IPOPT runs, 1.7 min",      # a plain line, no estimate
        "formation (20 drones): estimated 2.7 min in all (2 of about 64 IPOPT runs in 1.7 min)"]


def test_progress_past_its_plan_says_so(monkeypatch):
    """Growth rounds re-solve some starts: 70 runs of a 64-run plan are not "70/64"."""
    clock = {"t": 0.0}
    monkeypatch.setattr(_progress.time, "perf_counter", lambda: clock["t"])
    log = io.StringIO()
    with Progress("solve: formations", 64, stream=log) as p:
        for _ in range(70):
            clock["t"] += 1.0
            p.update()
    last = log.getvalue().splitlines()[-1]
    assert last == "solve: formations: 70 solves (about 64 planned), 70 s"


def test_progress_on_a_terminal_is_a_bar(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True
    out = Tty()
    with Progress("certify: sweep", None, stream=out) as p:
        p.update(3)
    assert "certify: sweep" in out.getvalue() and "\r" in out.getvalue()   # a tqdm bar


def test_solve_reports_an_estimate_before_long_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(_progress, "ANNOUNCE_OVER_S", 0.0)
    monkeypatch.setattr(_progress, "ESTIMATE_AFTER_S", 0.0)
    assert cli.main(["solve", "-o", str(tmp_path), "--starts", "20", "--no-trajectory",
                     "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert "solve: formations: estimated" in err and "of about 20 solves" in err


# ----------------------------------------------------------------- 11. low-level argument checks
def test_public_low_level_functions_validate_their_arguments():
    system = fo.load_system(DATA / "point_mass_ch8.yaml")
    p, R = np.array([0.0, 0.0, 0.6]), np.eye(3)
    calls = [
        (fo.quat_to_matrix, ([0, 0, 0, 0],), "non-zero, finite quaternion"),
        (fo.quat_to_matrix, ([1, 0, 0],), "non-zero, finite quaternion"),
        (fo.matrix_to_quat, (np.ones((3, 3)),), "rotation matrix"),
        (fo.matrix_to_rpy, (np.zeros((3, 3)),), "rotation matrix"),
        (fo.rpy_to_matrix, ([0, np.nan, 0],), "finite"),
        (fo.thrust_vectors, (system, np.zeros(3)), "shape (3, 3)"),
        (fo.hover_power, (system, np.zeros(3)), "shape (3, 3)"),
        (fo.cable_forces, (system, np.zeros((3, 3)), np.zeros(2), np.zeros((3, 3))), "(3,)"),
        (fo.attachment_points, (system, p, np.zeros((3, 3))), "rotation matrix"),
        (fo.necessary_conditions, (system, p, np.zeros((3, 3))), "rotation matrix"),
        (fo.necessary_conditions, (None, p, R), "expected a System"),
        (fo.FormationSolver, (None,), "expected a System"),
        (fo.slerp, ([1, 0, 0, 0], [0, 0, 0, 0], 0.5), "non-zero, finite quaternion"),
        (fo.stiffness_matrix, (None,), "expected a Controller"),
        (fo.vertical_lower_bound, (None,), "expected a System"),
        (fo.solve_mission, (None,), "expected a System"),
        (fo.SolverOptions, (), "seed"),
    ]
    for fn, args, words in calls:
        kwargs = {"seed": -1} if fn is fo.SolverOptions else {}   # the --seed -1 root cause
        with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
            fn(*args, **kwargs)
    # and the well-formed calls still agree with a hand computation
    mu = fo.thrust_vectors(system, np.zeros((3, 3)))
    assert np.allclose(mu[:, 2], system.masses_kg * system.gravity)
    assert np.allclose(fo.hover_power(system, mu), (system.masses_kg * system.gravity) ** 1.5)
    assert np.allclose(fo.quat_to_matrix([0, 0, 0, 2]), np.diag([-1, -1, 1]))
