"""``formation-opt certify``: exit codes 0 / 1 / 2, the JSON contract, atomic outputs."""

import json

import numpy as np
import pytest
import yaml

import cli
from conftest import DATA
from lmi import appendix_b_P

SYSTEM = str(DATA / "point_mass_ch8.yaml")


def test_certified_physical_writes_contract(tmp_path, capsys):
    out, rep = tmp_path / "c.json", tmp_path / "r" / "c.md"
    assert cli.main(["certify", SYSTEM, "--json", str(out), "--report", str(rep), "--quiet"]) == 0
    d = json.loads(out.read_text())
    assert d["success"] is True and d["status"] == "verified" and d["convention"] == "physical"
    assert list(d)[:3] == ["success", "status", "message"]
    assert d["certified"] is True  # deprecated key, same value, kept for one version
    assert d["delay_s"] == 0.04 and d["alpha"] == 1.0
    assert d["condition_716"]["success"] is True and d["condition_716"]["passed"] is True
    assert d["condition_716"]["min_eigenvalue_per_drone"] == pytest.approx([1.50375] * 3)
    lmi = d["lmi"]
    assert lmi["success"] and lmi["verified"] and lmi["status"] == "optimal"
    assert lmi["solver"] == "CLARABEL" and lmi["margin"] == pytest.approx(0.01359, abs=1e-5)
    assert d["lmi_q_identity"]["success"] is True
    assert d["exact"]["rightmost_root_real"] == pytest.approx(-1.616669, abs=1e-5)
    assert d["exact"]["decay_rate_holds"] is True
    dm = d["delay_margin"]
    assert dm["exact_s"] is None and dm["delay_independent"] is True
    assert dm["lmi_s"] == pytest.approx(0.08875, rel=3e-3)
    assert dm["lmi_alpha0_s"] > dm["lmi_s"]
    md = rep.read_text()
    assert "CERTIFIED" in md and "physical" in md and "2.7750" in md
    assert "delay independent" in md
    png = tmp_path / "r" / "c_rightmost.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"
    assert "c_rightmost.png" in md
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary files left
    assert capsys.readouterr().out == ""


def test_not_certified_unit_mass(tmp_path, capsys):
    out = tmp_path / "u.json"
    assert cli.main(["certify", SYSTEM, "--unit-mass", "--no-sweep", "--json", str(out)]) == 1
    d = json.loads(out.read_text())
    assert d["success"] is False and d["convention"] == "unit_mass"
    assert d["status"] == "infeasible" and d["certified"] is False
    assert d["condition_716"]["success"] is True
    assert d["lmi"]["success"] is False and d["lmi"]["status"] == "infeasible"
    assert d["exact"]["decay_rate_holds"] is True  # the LMI is conservative: the truth decays faster
    assert d["delay_margin"]["lmi_s"] is None
    assert "NOT CERTIFIED" in capsys.readouterr().out


def test_condition_716_failure_is_exit_1(tmp_path):
    out = tmp_path / "f.json"
    assert cli.main(["certify", SYSTEM, "--delay", "1.0", "--no-sweep", "--quiet", "--json", str(out)]) == 1
    d = json.loads(out.read_text())
    assert d["condition_716"]["success"] is False and d["delay_s"] == 1.0
    assert d["status"] == "verification_failed" and "condition 7.16 fails" in d["message"]


def test_verify_only_appendix_b(tmp_path):
    pfile = tmp_path / "P.txt"
    np.savetxt(pfile, appendix_b_P())
    out = tmp_path / "v.json"
    code = cli.main(["certify", SYSTEM, "--no-sweep", "--quiet", "--verify-p", str(pfile),
                     "--json", str(out)])
    d = json.loads(out.read_text())
    assert d["user_certificate"]["success"] is False and d["user_certificate"]["p_positive_definite"]
    # the solver's own certificate exists in the physical convention (success), but the
    # user's question "is this P a certificate?" is answered no: exit 1 (README, certify)
    assert d["success"] is True and code == 1


@pytest.mark.parametrize("extra,key", [
    (["--delay", "-0.1"], "--delay"),
    (["--delay", "nan"], "--delay"),
    (["--alpha", "0"], "--alpha"),
    (["--alpha", "-1"], "--alpha"),
    (["--alpha", "inf"], "--alpha"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, capsys, extra, key):
    out, rep = tmp_path / "x.json", tmp_path / "x.md"
    assert cli.main(["certify", SYSTEM, "--json", str(out), "--report", str(rep), *extra]) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_bad_input_keeps_existing_output_intact(tmp_path):
    out = tmp_path / "keep.json"
    out.write_text('{"old": true}\n')
    assert cli.main(["certify", SYSTEM, "--delay", "-1", "--json", str(out)]) == 2
    assert out.read_text() == '{"old": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.json"]


def test_missing_controller_and_file_exit_2(tmp_path, capsys):
    data = yaml.safe_load(open(SYSTEM))
    del data["controller"]
    p = tmp_path / "noctl.yaml"
    p.write_text(yaml.safe_dump(data))
    assert cli.main(["certify", str(p), "--json", str(tmp_path / "o.json")]) == 2
    assert "controller" in capsys.readouterr().err
    data["controller"] = {"model": "pd", "kp": [9, 6, 9], "kd": [3.75, 2.25, 2.25],
                          "delay": -0.5}
    p.write_text(yaml.safe_dump(data))
    assert cli.main(["certify", str(p)]) == 2
    assert "controller.delay" in capsys.readouterr().err
    assert cli.main(["certify", str(tmp_path / "missing.yaml")]) == 2
    assert not (tmp_path / "o.json").exists()


def test_bad_verify_matrix_exit_2(tmp_path, capsys):
    p = tmp_path / "P.txt"
    np.savetxt(p, np.eye(5))
    assert cli.main(["certify", SYSTEM, "--verify-p", str(p), "--json", str(tmp_path / "o.json")]) == 2
    assert "--verify-p" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


def test_per_drone_gains_graph_and_delays_from_yaml(tmp_path):
    from formation_opt import load_system
    from lmi import certify, condition_716, delay_matrices, gains_from_system

    data = yaml.safe_load(open(SYSTEM))
    data["drones"][0]["kp"] = [[9, 1, 0], [1, 6, 0], [0, 0, 9]]
    data["drones"][1]["delay"] = 0.06
    data["controller"]["graph"] = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    p = tmp_path / "het.yaml"
    p.write_text(yaml.safe_dump(data))
    g = gains_from_system(load_system(p, require_payload=False))
    A1, A2 = delay_matrices(g)
    assert np.all(A2[3:6, 12:18] == 0) and np.all(A2[15:18, 0:6] == 0)
    np.testing.assert_allclose(A1[3:6, 0:3], -(np.array([[9, 1, 0], [1, 6, 0], [0, 0, 9]]) + 2.25 * np.eye(3)) / 0.67)
    c = condition_716(g)
    # drone 2 has two neighbours, each with T_j = 0.04; its own T_2 = 0.06
    np.testing.assert_allclose(c.matrices[1], np.diag([3.75, 2.25, 2.25]) - 3 * 0.06 * np.eye(3)
                               - 0.25 * 2 * (0.04 * 2.25 ** 2 + 1.05) * np.eye(3))
    cert = certify(g, sweeps=False)
    assert cert.delay_s == 0.06 and not cert.decomposition.reduced
    assert cert.success and cert.lmi.verified


def test_unwritable_report_is_refused_before_computing(tmp_path, monkeypatch, capsys):
    import lmi._certify

    def boom(*a, **k):  # the certification must not even start
        raise AssertionError("computed before checking the outputs")

    monkeypatch.setattr(lmi._certify, "certify", boom)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(["certify", str(DATA / "point_mass_ch8.yaml"),
                   "--report", str(blocker / "r.md"), "--quiet"])
    assert rc == 2 and "--report" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["--alpha", "17000"], ["--delay", "1e6"], ["--delay", "1e308"]])
def test_extreme_alpha_delay_are_bad_input(tmp_path, capsys, args):
    out = tmp_path / "c.json"
    rc = cli.main(["certify", str(DATA / "point_mass_ch8.yaml"), *args, "--json", str(out), "--quiet"])
    assert rc == 2 and not out.exists()
    assert args[0] in capsys.readouterr().err
