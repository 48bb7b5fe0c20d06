"""What `solve` and `sweep` print for large runs: the failing trajectory's message once, a solve
time readable at any length, one branch-switch warning per segment, and a worker count capped
at the cores the run may use."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import cli
import formation_opt as fo

DATA = Path(__file__).resolve().parents[1] / "data"


def test_a_rejected_trajectory_message_is_printed_once(tmp_path, capsys):
    """The plate's waypoints 1 -> 2 without continuation break the cable lengths: NOT FLYABLE.
    Its long message used to be printed twice (stdout, then stderr with the status)."""
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["mission"]["waypoints"] = d["mission"]["waypoints"][1:3]
    d["trajectory"] = {"intermediate": 0, "cable_tol": 0.002}
    f = tmp_path / "plate.yaml"
    f.write_text(yaml.safe_dump(d))
    assert cli.main(["solve", str(f), "-o", str(tmp_path / "o"), "--no-plot"]) == 1
    cap = capsys.readouterr()
    both = cap.out + cap.err
    assert both.count("NOT FLYABLE") == 1
    assert "trajectory: verification_failed: " in cap.err
    assert "trajectory:" not in cap.out


def test_solve_times_are_readable_from_a_millisecond_to_minutes():
    """The table's time column: 0.8 ms, 231.4 ms, 28.07 s, 130396 ms -> 2.2 min (was
    '130396.2' under 'ms'), 2 h."""
    from formation_opt.formation._output import _duration

    assert [_duration(t) for t in (0.0008, 0.2314, 28.07, 130.3962, 7200.0)] == \
        ["0.8 ms", "231.4 ms", "28.07 s", "2.2 min", "2.0 h"]


def test_the_table_shows_the_time_column(tmp_path, capsys):
    assert cli.main(["solve", str(DATA / "point_mass_ch8.yaml"), "-o", str(tmp_path / "o"),
                     "--no-plot", "--no-trajectory"]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = next(ln for ln in lines if ln.lstrip().startswith("wp"))
    assert head.split()[-2:] == ["time", "starts"]
    row = lines[lines.index(head) + 1].split()
    assert row[-2] in ("ms", "s") and float(row[-3]) > 0


def test_branch_switches_of_a_segment_make_one_warning():
    """Six switches in one segment (a 50-drone ring printed six near-identical lines): one
    warning with the first four intervals, the count, and each drone once in drone order."""
    from formation_opt.trajectory._build import _switch_warning
    from formation_opt.trajectory._continuation import SegmentPath

    system = fo.load_system(DATA / "heavy_lift_8.yaml")
    path = SegmentPath.__new__(SegmentPath)
    path.index = 3
    path.switches = [{"s": (a, a + 0.0114), "drones": dr, "value": 0.3}
                     for a, dr in ((0.0, [5]), (0.0455, [2, 5]), (0.0795, [2, 5]),
                                   (0.0909, [5, 2]), (0.17, [5]), (0.273, [0, 5]))]
    n = system.names
    assert _switch_warning(system, path) == (
        "segment 3: the formation changes branch 6 times, at s = 0-0.0114, 0.0455-0.0569, "
        f"0.0795-0.0909, 0.0909-0.102, ... (6 in all) ({n[0]}, {n[2]}, {n[5]})")
    path.switches = path.switches[:1]
    assert _switch_warning(system, path) == (
        f"segment 3: the formation changes branch once, at s = 0-0.0114 ({n[5]})")


@pytest.fixture
def two_cores(monkeypatch):
    monkeypatch.setattr("formation_opt.core._cores.usable_cores", lambda: 2)


def test_solve_workers_beyond_the_cores_are_capped(tmp_path, capsys, monkeypatch, two_cores):
    """`--workers 64` on two cores: the pool gets 2 processes, and solve says why."""
    from formation_opt.formation import _solver

    pools = []

    class Counted(_solver.StartPool):
        def map(self, key, x0s, par):
            pools.append(self.workers)
            return super().map(key, x0s, par)

    monkeypatch.setattr(_solver, "StartPool", Counted)
    assert cli.main(["solve", str(DATA / "point_mass_ch8.yaml"), "-o", str(tmp_path / "o"),
                     "--no-plot", "--no-trajectory", "--starts", "4", "--workers", "64"]) == 0
    assert pools and set(pools) == {2}
    assert "--workers 64: this machine lets the run use 2 cores, so 2 workers" \
        in capsys.readouterr().err


def test_sweep_workers_beyond_the_cores_are_capped(tmp_path, capsys, two_cores):
    study = tmp_path / "grid.yaml"
    study.write_text("kind: grid\nmission: point_mass_ch8.yaml\nwaypoints: [0]\n"
                     "solver: {starts: 2, seed: 0}\ngrid: {payload_mass: [0.3, 0.4, 0.5]}\n")
    assert cli.main(["sweep", str(study), "-o", str(tmp_path / "s"), "--workers", "64",
                     "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert "sweep: --workers 64: this machine lets the run use 2 cores" in err
    assert "'workers': 2" in err


def test_progress_says_it_is_still_working_during_a_long_item():
    """A 100-drone IPOPT run can take minutes with nothing finishing: the log said nothing.
    Now a heartbeat line comes once nothing has finished for heartbeat_s, and stops at close."""
    import io
    import time

    from formation_opt.core import Progress

    log = io.StringIO()
    with Progress("formation (100 drones)", 8, stream=log, unit="IPOPT runs",
                  heartbeat_s=0.2) as p:
        p.update()
        t_end = time.monotonic() + 20.0            # generous: the machine may be loaded
        while "still working" not in log.getvalue() and time.monotonic() < t_end:
            time.sleep(0.05)
        beat = p._beat
    line = next(ln for ln in log.getvalue().splitlines() if "still working" in ln)
    assert line.startswith("formation (100 drones): 1/8 IPOPT runs, ")
    assert "nothing finished for" in line
    assert not beat.is_alive()
    n = len(log.getvalue())
    time.sleep(0.5)
    assert len(log.getvalue()) == n                # nothing after close
    quiet = io.StringIO()
    with Progress("x", 8, stream=quiet, enabled=False, heartbeat_s=0.05) as p:
        assert p._beat is None


def test_a_progress_never_closed_is_collected_and_its_heartbeat_stops():
    """The heartbeat thread held the Progress through a bound method: one left unclosed (an
    exception past its loop) printed "still working" every 30 s for the rest of the process."""
    import gc
    import io
    import time

    from formation_opt.core import Progress

    log = io.StringIO()
    p = Progress("certify: curve", 11, stream=log, unit="delays", heartbeat_s=0.05)
    p.update(1)
    beat = p._beat
    del p
    gc.collect()
    t_end = time.monotonic() + 20.0
    while beat.is_alive() and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not beat.is_alive()
