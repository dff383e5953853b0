"""The compiled CSV formatter (issue 17) writes what printf and pandas write, byte for byte."""

import numpy as np
import pandas as pd
import pytest

from softobs import csvfmt
from softobs.atomic import csv_bytes


def _awkward(rng, n=20000):
    """Values across every magnitude, ties in decimal, boundaries of the notation."""
    x = np.concatenate([
        rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n),
        rng.integers(-10**6, 10**6, n // 4) / 8.0,             # exact binary ties
        np.round(rng.standard_normal(n // 4), 3),
        [0.5, 1.5, 2.5, 1e-5, 1e-4, 1.234e-4, 123456789.5, 999999999.5, 9.9999999995,
         1e9, 1e8, 1e15, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
         0.1, 0.2, 0.3, 1 / 3]])
    return np.concatenate([x, -x])


@pytest.mark.parametrize("P", [1, 3, 6, 9, 12, 15])
def test_cells_equal_python_printf(P, rng):
    x = _awkward(rng)
    got = csvfmt.format_rows(x[:, None], np.array([csvfmt.FLOAT]), P).decode().split("\n")
    assert got[-1] == ""
    assert got[:-1] == [f"%.{P}g" % v for v in x.tolist()]


@pytest.mark.parametrize("piece, threads", [(700, "1"), (8192, "1"), (8192, "2")])
def test_numeric_frames_equal_pandas_to_csv(rng, monkeypatch, piece, threads):
    import softobs.atomic as atomic
    from softobs.parallel import ENV

    # formatted in pieces of 700 rows, whole, or in one block a thread
    monkeypatch.setattr(atomic, "FORMAT_ROWS", piece)
    monkeypatch.setenv(ENV, threads)
    T = 3000
    df = pd.DataFrame({"time": 1.7e9 + np.arange(T) / 240.0,
                       "x": _awkward(rng, 2000)[:T],
                       "k": rng.integers(-5, 5, T),
                       "flag": rng.random(T) > 0.5,
                       "y": rng.standard_normal(T)})
    df.loc[::11, "x"] = np.nan
    df.loc[::13, "time"] = np.nan
    df.loc[3, "y"], df.loc[4, "y"], df.loc[5, "y"] = -0.0, np.inf, -np.inf
    want = df.astype({"flag": "int8"}).assign(
        time=[("" if t != t else repr(t)) for t in df["time"].tolist()]).to_csv(
        None, index=False, lineterminator="\n", float_format=lambda v: f"{v:.9g}", na_rep="")
    assert csv_bytes(df) == want.encode()
    assert csv_bytes(df, float_format="%.6g") == csv_bytes(
        df, float_format=lambda v: f"{v:.6g}")   # compiled == pandas path
