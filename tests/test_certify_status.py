"""certify's status word when the LMI holds but the whole system's decay rate does not.

README ("Results: one vocabulary"): `infeasible` is "the Theorem 4 LMI has no certificate";
a failed check is `verification_failed`. rigid_plate_4.yaml (T = 0.02 s, alpha = 1) has a
verified LMI certificate for its drones, but its payload swing decays at only ~0.278 1/s (the
README's table, checked against a MuJoCo simulation in test_whole_system.py), so the whole
system fails decay rate 1: exit 1 with `verification_failed` (it was `infeasible`).
"""

import json

import numpy as np

import cli
from conftest import DATA


def test_whole_system_failure_is_verification_failed(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert cli.main(["certify", str(DATA / "rigid_plate_4.yaml"), "--no-sweep", "--quiet",
                     "--json", str(out)]) == 1
    j = json.loads(out.read_text())
    # the LMI part holds: a verified certificate and condition 7.16
    assert j["lmi"]["success"] is True and j["lmi"]["status"] == "optimal"
    assert j["condition_716"]["success"] is True
    # the whole system fails the decay rate at every waypoint (the independent value -0.278)
    ws = j["whole_system"]
    re = np.array([w["rightmost_root_real"] for w in ws])
    assert np.all(re > -j["alpha"]) and not any(w["decay_rate_holds"] for w in ws)
    assert abs(re.max() - (-0.2778)) < 5e-3
    assert j["success"] is False and j["decay_rate_holds"] is False
    assert j["status"] == "verification_failed"
    assert "whole system" in j["message"]
