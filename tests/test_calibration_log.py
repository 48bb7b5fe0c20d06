"""Log validation for the calibration: every bad-input class names file, line and column."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from calibration import HoverLog, log_to_frame, read_log, select_steady, simulate_log
from conftest import DATA
from formation_opt import InputError, load_system

SYSTEM = DATA / "calib_system.yaml"
NAMES = ("uav1", "uav2", "uav3")


@pytest.fixture(scope="module")
def system():
    return load_system(SYSTEM)


@pytest.fixture(scope="module")
def sim(system):
    return simulate_log(system, hover_s=4.0, rate_hz=50.0, seed=3)


@pytest.fixture()
def long_df(sim):
    return log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], NAMES)


def _write(tmp_path, df, name="log.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def _err(path, **kw) -> InputError:
    with pytest.raises(InputError) as exc:
        read_log(path, NAMES, **kw)
    return exc.value


def test_long_and_wide_round_trip(tmp_path, sim, long_df):
    a = read_log(_write(tmp_path, long_df), NAMES)
    wide = log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], NAMES, fmt="wide")
    b = read_log(_write(tmp_path, wide, "wide.csv"), NAMES)
    assert isinstance(a, HoverLog) and a.fmt == "long" and b.fmt == "wide"
    np.testing.assert_allclose(a.positions_m, sim["positions_m"], atol=1e-12)
    np.testing.assert_allclose(b.references_m, sim["references_m"], atol=1e-12)
    np.testing.assert_allclose(a.t_s, b.t_s)
    assert not a.aligned and a.rows_dropped == 0


def test_shuffled_rows_and_column_case_accepted(tmp_path, long_df):
    df = long_df.sample(frac=1.0, random_state=0).sort_values(["drone", "t"])
    df.columns = [c.upper() if c != "drone" else " Drone " for c in df.columns]
    log = read_log(_write(tmp_path, df), NAMES)
    assert log.n_frames == len(long_df) // 3


def test_missing_column(tmp_path, long_df):
    e = _err(_write(tmp_path, long_df.drop(columns=["y_ref"])))
    assert e.key == "column y_ref" and "y_ref" in str(e) and str(tmp_path) in str(e)


def test_missing_column_hint(tmp_path, long_df):
    e = _err(_write(tmp_path, long_df.rename(columns={"x_ref": "xref"})))
    assert "did you mean 'xref'" in str(e)


def test_unknown_drone(tmp_path, long_df):
    df = long_df.copy()
    df.loc[5, "drone"] = "uav9"
    e = _err(_write(tmp_path, df))
    assert "uav9" in e.message and e.key == "line 7, column drone"


def test_missing_drone(tmp_path, long_df):
    e = _err(_write(tmp_path, long_df[long_df.drone != "uav2"]))
    assert "uav2" in e.message and e.key == "column drone"


@pytest.mark.parametrize("kind", ["duplicate", "decreasing"])
def test_time_stamps(tmp_path, long_df, kind):
    df = long_df.copy()
    rows = df.index[df.drone == "uav3"]
    df.loc[rows[10], "t"] = df.loc[rows[9], "t"] - (0.0 if kind == "duplicate" else 0.5)
    e = _err(_write(tmp_path, df))
    assert ("duplicated" if kind == "duplicate" else "not increasing") in e.message
    assert "uav3" in e.message and e.key == f"line {rows[10] + 2}, column t"


def test_nan_rows_dropped_and_counted(tmp_path, long_df):
    df = long_df.copy()
    df.loc[[3, 40, 41], "z"] = np.nan
    df.loc[50, "x_ref"] = np.inf
    log = read_log(_write(tmp_path, df), NAMES)
    assert log.rows_dropped == 4 and log.aligned       # uav timestamps no longer identical
    assert log.valid.sum() >= log.n_frames - 4


def test_too_many_nan_rows_refused(tmp_path, long_df):
    df = long_df.copy()
    df.loc[df.index[: int(0.3 * len(df))], "y"] = np.nan
    e = _err(_write(tmp_path, df))
    assert "30.0 %" in e.message and "limit 20 %" in e.message and e.key.startswith("line 2")


def test_non_numeric_cell(tmp_path, long_df):
    df = long_df.astype({"x": object})
    df.loc[17, "x"] = "1.2.3"
    e = _err(_write(tmp_path, df))
    assert e.key == "line 19, column x" and "'1.2.3'" in e.message


def test_too_few_samples(tmp_path, long_df):
    e = _err(_write(tmp_path, long_df.iloc[:15]))
    assert "too few samples" in e.message


def test_empty_missing_and_header_only(tmp_path, long_df):
    assert "not found" in _err(tmp_path / "nope.csv").message
    (tmp_path / "empty.csv").write_text("")
    assert "empty" in _err(tmp_path / "empty.csv").message
    (tmp_path / "head.csv").write_text(",".join(long_df.columns) + "\n")
    assert "no data rows" in _err(tmp_path / "head.csv").message


def test_ragged_csv(tmp_path):
    (tmp_path / "bad.csv").write_text("t,drone,x,y,z,x_ref,y_ref,z_ref\n0,uav1,1,2,3,4,5,6\n0,uav2,1,2,3,4,5,6,7,8\n")
    assert "malformed CSV" in _err(tmp_path / "bad.csv").message


def test_wide_format_errors(tmp_path, sim):
    wide = log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], NAMES, fmt="wide")
    e = _err(_write(tmp_path, wide.drop(columns=["uav2_z_ref"])))
    assert "uav2_z_ref" in e.message
    e = _err(_write(tmp_path, wide.rename(columns={"uav3_x": "cf3_x"})))
    assert "cf3" in e.message
    log = read_log(_write(tmp_path, wide.assign(battery=3.7)), NAMES)   # extra columns ignored
    assert log.fmt == "wide"
    e = _err(_write(tmp_path, wide[["t"]].assign(battery=3.7)))
    assert "no position columns" in e.message


def test_unequal_time_stamps_aligned(system, sim):
    df = log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], NAMES)
    df.loc[df.drone == "uav2", "t"] += 0.004            # drone 2 logged 4 ms later
    from calibration import log_from_frame
    log = log_from_frame(df, NAMES)
    assert log.aligned and log.n_frames == len(sim["t_s"]) - 1
    # nearest sample of drone 2 (4 ms later -> the same index), references held
    np.testing.assert_allclose(log.positions_m[:, 1], sim["positions_m"][1:, 1])
    np.testing.assert_allclose(log.positions_m[:, 0], sim["positions_m"][1:, 0])
    np.testing.assert_allclose(log.references_m[:, 1], sim["references_m"][:-1, 1])


def test_steady_selection_reasons(system):
    s = simulate_log(system, hover_s=6.0, seed=1, outliers=0.01)
    from calibration import log_from_frame
    log = log_from_frame(log_to_frame(s["t_s"], s["positions_m"], s["references_m"], NAMES), NAMES)
    sel = select_steady(log)
    assert sel.n_windows == len(s["equilibria"])
    assert sel.kept + sum(sel.dropped.values()) == sel.total
    assert sel.dropped["reference_changing"] > 0 and sel.dropped["moving"] > 0
    assert sel.dropped["spike"] > 0
    # no kept frame is a spike, and every kept frame is near its hover's equilibrium
    assert not (s["outlier_mask"].any(axis=1) & sel.mask).any()
    eq = np.stack([e.positions_m for e in s["equilibria"]])[s["hover_index"]]
    dev = np.abs(log.positions_m - eq)[sel.mask]
    assert dev.max() < 6e-3
    assert 0.7e-3 < sel.noise_m.mean() < 1.3e-3           # noise estimated from the data


def test_frame_input_not_csv():
    df = pd.DataFrame({"t": [0.0], "drone": ["uav1"]})
    from calibration import log_from_frame
    with pytest.raises(InputError, match="missing column"):
        log_from_frame(df, NAMES)


@pytest.mark.parametrize("kw,needle", [
    ({"sep": ";"}, "';'-separated"),
    ({"sep": ";", "decimal": ","}, "';'-separated"),       # spreadsheet export, decimal commas
    ({"sep": "\t"}, "tab-separated"),
])
def test_semicolon_or_tab_delimited_log_refused_clearly(tmp_path, long_df, kw, needle):
    p = tmp_path / "log.csv"
    long_df.to_csv(p, index=False, **kw)
    e = _err(p)
    assert "expected comma-separated values" in str(e) and needle in str(e)
    assert e.key == "line 1" and "missing column" not in str(e)
    # the same table already in a DataFrame (read with the default ',' separator)
    from calibration import log_from_frame
    with pytest.raises(InputError, match="comma-separated"):
        log_from_frame(pd.read_csv(p) if "decimal" not in kw else pd.read_csv(p, sep="\x01"),
                       NAMES)


def test_comma_log_with_semicolons_in_a_text_column_accepted(tmp_path, long_df):
    df = long_df.assign(note="a;b")
    log = read_log(_write(tmp_path, df), NAMES)
    assert log.n_frames == len(long_df) // 3
