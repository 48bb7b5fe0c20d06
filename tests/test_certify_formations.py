"""certify / tune on the formations a solve wrote (--formations), and the terminal report of
--verify-p and of an assumed payload inertia."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.test_certify_integral import _read_csv_formation, spring_model_roots

ROOT = Path(__file__).resolve().parents[1]
CH8 = ROOT / "data" / "point_mass_ch8.yaml"


def _cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def two_solves(tmp_path_factory):
    """The chapter-8 point mass solved with seeds 0 and 3: equal cost, other azimuths."""
    d = tmp_path_factory.mktemp("solves")
    out = {}
    for seed in (0, 3):
        r = _cli("solve", CH8, "-o", d / f"s{seed}", "--seed", seed, "--quiet")
        assert r.returncode == 0, r.stderr
        out[seed] = d / f"s{seed}"
    return out


def test_certify_analyses_the_written_formation(two_solves, tmp_path):
    """certify --formations OUTDIR linearises the formation in OUTDIR/formations.csv: its
    whole-system root (delay 0) is the stiff-spring model's at the positions read here, for
    both seeds, and the two differ (the verdict depends on the formation flown)."""
    from formation_opt.model import load_system

    s = load_system(CH8)
    c = s.controller
    got = {}
    for seed, outdir in two_solves.items():
        js = tmp_path / f"{seed}.json"
        r = _cli("certify", CH8, "--no-sweep", "--delay", "0", "--formations", outdir,
                 "--json", js)
        assert r.returncode in (0, 1), r.stderr
        d = json.loads(js.read_text())
        assert "read from" in d["whole_system_formations"] and "read from" in r.stdout
        q, T, qL = _read_csv_formation(outdir, s)
        ev = spring_model_roots(s.masses_kg, s.cable_lengths_m, s.payload.mass_kg, qL, q, T,
                                c.kp, c.kd, c.kp_coupling, c.kd_coupling)
        got[seed] = d["whole_system"][0]["rightmost_root_real"]
        assert got[seed] == pytest.approx(ev.real.max(), rel=1e-3)
    costs = [json.loads((o / "summary.json").read_text())["waypoints"][0]["cost_w"]
             for o in two_solves.values()]
    assert costs[0] == pytest.approx(costs[1], rel=1e-6)
    assert abs(got[0] - got[3]) > 0.01


def test_certify_default_says_which_formation(tmp_path):
    js = tmp_path / "c.json"
    r = _cli("certify", CH8, "--no-sweep", "--json", js)
    assert r.returncode in (0, 1)
    assert "seed 0" in json.loads(js.read_text())["whole_system_formations"]
    assert "seed 0" in r.stdout and "--formations" in r.stdout


def test_formations_of_another_run_or_edited_exit_2(two_solves, tmp_path):
    import pandas as pd

    df = pd.read_csv(two_solves[3] / "formations.csv")
    df.loc[0, "tension"] *= 1.1                     # no longer balances the payload
    bad = tmp_path / "edited"
    bad.mkdir()
    df.to_csv(bad / "formations.csv", index=False)
    r = _cli("certify", CH8, "--no-sweep", "--formations", bad)
    assert r.returncode == 2 and "physics check" in r.stderr and "Traceback" not in r.stderr
    other = yaml.safe_load(CH8.read_text())
    other["mission"]["waypoints"][0]["position"] = [0.3, 0, 0.6]
    f = tmp_path / "other.yaml"
    f.write_text(yaml.safe_dump(other))
    r = _cli("tune", f, "--quiet", "--formations", two_solves[3])
    assert r.returncode == 2 and "same mission" in r.stderr and "Traceback" not in r.stderr
    r = _cli("certify", CH8, "--no-sweep", "--formations", tmp_path / "nothing")
    assert r.returncode == 2 and "--formations" in r.stderr


def test_verify_p_verdict_on_the_terminal(tmp_path):
    """A non-symmetric P with a negative eigenvalue (numpy says so here) is no certificate:
    the terminal says NOT VALID and the exit status is 1, though the LMI's own is CERTIFIED."""
    rng = np.random.default_rng(0)
    P = np.eye(18) + rng.normal(size=(18, 18))
    P[0, 0] = -6.0
    assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() < 0
    pf = tmp_path / "p.csv"
    np.savetxt(pf, P, delimiter=",")
    r = _cli("certify", CH8, "--verify-p", pf, "--no-sweep", "--no-whole-system")
    assert r.returncode == 1
    assert "CERTIFIED" in r.stdout.splitlines()[0] and "NOT VALID" in r.stdout


def test_assumed_inertia_on_the_terminal(tmp_path):
    data = yaml.safe_load((ROOT / "data" / "rigid_plate_4.yaml").read_text())
    del data["payload"]["inertia"]
    data["mission"]["waypoints"] = data["mission"]["waypoints"][:1]
    f = tmp_path / "plate.yaml"
    f.write_text(yaml.safe_dump(data))
    r = _cli("certify", f, "--no-sweep")
    assert r.returncode in (0, 1), r.stderr
    assert "payload inertia not given" in r.stdout
