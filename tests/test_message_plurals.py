"""Report messages count in words that agree with the count: "1 segment, ... 1 segment stretched"."""

import json

import yaml

import cli
from conftest import DATA


def test_one_stretched_segment_is_singular(tmp_path):
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["mission"]["waypoints"] = d["mission"]["waypoints"][:2]          # one segment
    d["trajectory"] = {"rate_hz": 20, "intermediate": 3, "max_speed": 0.2}   # forces stretching
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 0
    rep = json.loads((out / "summary.json").read_text())["trajectory"]
    assert len(rep["stretched_segments"]) == 1
    assert rep["message"].startswith("1 segment, ")
    assert "; 1 segment stretched" in rep["message"]
    assert "segments" not in rep["message"]
