"""core.write_csv_columns against the writer it replaces: pandas' to_csv, byte for byte, and the
doubles read back bit for bit."""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
import pytest

from formation_opt.core import write_csv_columns


def _frame(seed: int = 0, n: int = 400) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    x[:8] = [0.0, -0.0, np.nan, np.inf, -np.inf, 1e16, 1e-5, 4512345.123456789]
    y = rng.uniform(-1, 1, n)
    y[::9] = np.nan
    names = np.array(["cf1", "a,b", 'say "hi"', "two\nlines", "plain"], dtype=object)
    text = names[rng.integers(0, len(names), n)]
    text[3] = None
    return pd.DataFrame({"t": np.arange(n) * 0.01, "drone": text, "x": x, "y": y,
                         "segment": rng.integers(-5, 50, n), "ok": rng.random(n) < 0.5})


def _ours(df: pd.DataFrame, chunks: int = 1, float_format=None) -> str:
    fh = io.StringIO(newline="")
    for k, part in enumerate(np.array_split(np.arange(len(df)), chunks)):
        sub = df.iloc[part]
        write_csv_columns(fh, list(sub.columns), [sub[c].to_numpy() for c in sub.columns],
                          header=k == 0, float_format=float_format)
    return fh.getvalue()


@pytest.mark.parametrize("chunks", [1, 3])
@pytest.mark.parametrize("float_format", [None, "%.17g", "%.9g"])
def test_same_bytes_as_pandas(chunks, float_format):
    df = _frame()
    ref = df.to_csv(index=False, lineterminator="\n", float_format=float_format)
    assert _ours(df, chunks, float_format) == ref


def test_shortest_text_reads_back_bit_for_bit():
    df = _frame(seed=1)
    back = pd.read_csv(io.StringIO(_ours(df)))
    for c in ("t", "x", "y"):
        a, b = df[c].to_numpy(float), back[c].to_numpy(float)
        assert np.array_equal(a, b, equal_nan=True)
        assert np.array_equal(np.signbit(a), np.signbit(b))


def test_mismatched_columns_are_refused():
    with pytest.raises(ValueError, match="different lengths"):
        write_csv_columns(io.StringIO(), ["a", "b"], [np.zeros(2), np.zeros(3)])
    with pytest.raises(ValueError, match="2 names for 1 columns"):
        write_csv_columns(io.StringIO(), ["a", "b"], [np.zeros(2)])
