"""Column-wise CSV text, byte for byte what ``pandas.DataFrame.to_csv`` writes, ~3x faster.

Large outputs (``trajectory.csv``: samples x drones rows) spent most of their writing time in
pandas' row writer and in numpy's float-to-text conversion. Here each column is converted once
with Python's ``float.__repr__`` (the shortest text that reads back as the same double: the same
digits numpy's ``astype(str)``, and so pandas' default, produces) and the rows are joined
in C. The rules of ``to_csv(index=False, lineterminator="\\n")``: NaN is an empty field, a
``float_format`` (``"%.17g"``) is applied with ``%``, integers and booleans as ``str``, text
fields holding a comma, a quote or a line break are quoted with doubled quotes (``QUOTE_MINIMAL``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TextIO

_SPECIAL = (",", '"', "\n", "\r")


def _quote(text: str) -> str:
    if any(c in text for c in _SPECIAL):
        return '"' + text.replace('"', '""') + '"'
    return text


def format_column(values, float_format: str | None = None, na_rep: str = "") -> list[str]:
    """The CSV fields of one column.

    Parameters
    ----------
    values : array_like, shape (N,)
        Floats, integers, booleans or text.
    float_format : str, optional
        A ``%`` format for floats; None: the shortest round-trip text.
    na_rep : str
        The field of a NaN (and of a None in a text column).

    Returns
    -------
    list of str, length N
    """
    import numpy as np

    a = np.asarray(values)
    kind = a.dtype.kind
    if kind == "f":
        a = a.astype(float, copy=False)
        fmt = float.__repr__ if float_format is None else float_format.__mod__
        out = list(map(fmt, a.tolist()))
        for k in np.flatnonzero(np.isnan(a)).tolist():
            out[k] = na_rep
        return out
    if kind in "iub":
        return list(map(str, a.tolist()))
    vals = a.tolist()

    def field(v) -> str:
        return na_rep if v is None or (isinstance(v, float) and v != v) else _quote(str(v))
    try:                                  # few distinct names (drones, statuses): map them
        text = {v: field(v) for v in set(vals)}
        return list(map(text.__getitem__, vals))
    except (TypeError, KeyError):         # unhashable objects (or NaNs that are not one object)
        return list(map(field, vals))


def write_csv_columns(fh: TextIO, names: Sequence[str], columns: Sequence, *,
                      header: bool = True, float_format: str | None = None) -> None:
    """Write equal-length ``columns`` under ``names`` to the open text file ``fh``.

    Parameters
    ----------
    fh : text file
        Opened with ``newline=""``; rows end with ``"\\n"``.
    names : sequence of str
        Column names (the header row, when ``header``).
    columns : sequence of array_like, each shape (N,)
    header : bool
        Write the header row first (False: append rows to a file that has one).
    float_format : str, optional
        See :func:`format_column`.
    """
    if len(names) != len(columns):
        raise ValueError(f"{len(names)} names for {len(columns)} columns")
    if header:
        fh.write(",".join(_quote(str(n)) for n in names) + "\n")
    fields = [format_column(c, float_format) for c in columns]
    lengths = {len(f) for f in fields}
    if len(lengths) > 1:
        raise ValueError(f"columns of different lengths: {sorted(lengths)}")
    if fields and fields[0]:
        fh.write("\n".join(map(",".join, zip(*fields))))
        fh.write("\n")
