"""The compiled numeric CSV reader against pandas' read_csv, value for value (issue 17)."""

import io
import random

import numpy as np
import pandas as pd
import pytest

from softobs.csvparse import NA_TOKENS, parse_columns

NA = ["", *NA_TOKENS]


def _pandas(body: str, nf: int, fields):
    """What softobs.io.logs reads through pandas: the columns as float, NaN missing."""
    df = pd.read_csv(io.BytesIO(body.encode()), header=None, names=list(range(nf)),
                     usecols=list(fields), index_col=False, keep_default_na=False,
                     na_values=NA, engine="c", low_memory=False)
    return np.column_stack([df[f].to_numpy(dtype=float, na_value=np.nan) for f in fields])


def _same_bits(a, b) -> bool:
    """Equal bit for bit (so -0.0 differs from 0.0), NaN equal to NaN."""
    return a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)) and \
        np.array_equal(a[~np.isnan(a)].view(np.int64), b[~np.isnan(b)].view(np.int64))


def _cell(rng: random.Random) -> str:
    r = rng.random()
    if r < 0.05:
        return ""
    if r < 0.08:
        return rng.choice(NA_TOKENS)
    if r < 0.3:
        return repr(rng.uniform(-1, 1) * 10 ** rng.randint(-30, 30))
    if r < 0.5:
        return "%.9g" % (rng.uniform(-1, 1) * 10 ** rng.randint(-30, 30))  # noqa: UP031
    if r < 0.55:
        return rng.choice(["0", "-0", "0.0", "-0.0", "+0", "1", "-5", "+7", "007", "1.", ".5",
                           "-.5e-3", "1E5", "1e+05", "5e-324", "1e-330", "2.5e-320",
                           "1.7976931348623157e308", "9007199254740993",
                           "123456789012345678", "0.1000000000000000055511151231257827"])
    k = rng.choice([1, 5, 9, 15, 16, 17, 18, 19, 20, 25])
    digits = "".join(rng.choice("0123456789") for _ in range(k))
    pos = rng.randint(0, k)
    s = digits[:pos] + "." + digits[pos:] if rng.random() < 0.8 else digits[:18]
    if rng.random() < 0.4:
        s += rng.choice("eE") + rng.choice(["", "+", "-"]) + str(rng.randint(0, 40))
    if rng.random() < 0.5:
        s = rng.choice("-+") + s
    return s


@pytest.mark.parametrize("seed", range(6))
def test_random_cells_equal_pandas_bit_for_bit(seed):
    rng = random.Random(seed)
    for _ in range(15):
        T, nf = rng.randint(1, 300), rng.randint(2, 7)
        ints = {j for j in range(nf) if rng.random() < 0.25}
        rows = [",".join((str(rng.randint(-10**6, 10**6)) if rng.random() > 0.02 else "-0")
                         if j in ints else _cell(rng) for j in range(nf)) for _ in range(T)]
        body = "\n".join(rows)
        fields = rng.sample(range(nf), rng.randint(1, nf))
        got = parse_columns(body.encode(), nf, fields, T, max_slow=T * nf)
        assert got is not None
        assert _same_bits(got, _pandas(body, nf, fields)), body[:400]


def test_mostly_long_reprs_are_left_to_pandas():
    """17-digit cells take Python's float: beyond the budget, pandas reads the body."""
    rng = np.random.default_rng(1)
    rows = [",".join("%.17g" % x for x in rng.standard_normal(4)) for _ in range(200)]  # noqa: UP031
    body = "\n".join(rows)
    assert parse_columns(body.encode(), 4, range(4), 200, max_slow=100) is None
    got = parse_columns(body.encode(), 4, range(4), 200)
    assert _same_bits(got, _pandas(body, 4, range(4)))


def test_a_huge_exponent_is_pythons():
    """Leading zeros cannot cancel a capped exponent: 0.(100001 zeros)1e1000000 is inf."""
    cell = "0." + "0" * 100001 + "1e1000000"
    assert parse_columns(f"1,{cell}".encode(), 2, [0, 1], 1) is None
    cell = "1" + "0" * 30 + "e-1000030"
    got = parse_columns(f"1,{cell}".encode(), 2, [0, 1], 1)
    assert got[0, 1] == float(cell)


def test_integer_columns_are_decided_over_the_whole_body(tmp_path):
    """A log read in blocks: a block of integers only does not make -0 into 0."""
    from softobs.io.logs import _Csv

    lines = ["time,x"] + [f"{i},-0" for i in range(3000)] + ["3000,1.5"]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    table = _Csv(str(path), "log")
    body = table.body
    idx = [0, 1]
    blocks = table._load_compiled(body, idx, size=1000)
    whole = _pandas(body.decode(), 2, idx)
    assert _same_bits(np.column_stack([blocks[0], blocks[1]]), whole)
    assert np.signbit(blocks[1][0])                 # a float column: -0 stays -0


def test_the_shipped_log_equals_pandas():
    from softobs.io.logs import read_log_text
    from softobs.resources import shipped

    lines = read_log_text(str(shipped("data", "experiment.csv.gz"))).split("\n")
    nf = len(lines[0].split(","))
    body = "\n".join(line for line in lines[1:] if line.strip())
    T = body.count("\n") + 1
    fields = range(nf)
    assert _same_bits(parse_columns(body.encode(), nf, fields, T), _pandas(body, nf, fields))


def test_signed_zero_and_integer_columns():
    body = "-0,-0,-0\n1,2.5,\n3,4,5"
    got = parse_columns(body.encode(), 3, [0, 1, 2], 3)
    assert _same_bits(got, _pandas(body, 3, [0, 1, 2]))
    assert not np.signbit(got[0, 0])      # an integer column: -0 is 0, as in pandas
    assert np.signbit(got[0, 1])          # a float column keeps the sign
    assert not np.signbit(got[0, 2])      # integers and a missing cell: still integers


def test_line_endings_and_a_trailing_newline():
    assert _same_bits(parse_columns(b"1,2\n3,4\n", 2, [1, 0], 2), np.array([[2.0, 1.0],
                                                                             [4.0, 3.0]]))


@pytest.mark.parametrize("body, nf, T", [
    ("1,abc\n2,3", 2, 2),          # text
    ("1, 2\n3,4", 2, 2),           # a space: pandas' own rules
    ("1,2e\n3,4", 2, 2),           # an exponent without digits
    ("1,inf\n3,4", 2, 2),          # infinite
    ("1,1e400\n3,4", 2, 2),        # overflows to infinity
    ("1,True\n3,4", 2, 2),         # a boolean
    ('1,"2"\n3,4', 2, 2),          # quotes
    ("1,2,3\n3,4", 2, 2),          # a line with more fields
    ("1\n3,4", 2, 2),              # a line with fewer fields
    ("1,2\n3,4\n5,6", 2, 2),       # more lines than said
    ("1,2", 2, 2),                 # fewer lines than said
    ("1\n\n2", 1, 3),              # a blank line
    ("12345678901234567890,1", 2, 1),   # an integer beyond int64
    ("1.2.3,4", 2, 1), ("-,4", 2, 1), (".,4", 2, 1), ("1e5e5,4", 2, 1),
])
def test_cells_pandas_must_read_give_none(body, nf, T):
    assert parse_columns(body.encode(), nf, range(nf), T) is None


def test_fields_are_checked():
    with pytest.raises(ValueError, match="field 3 is not in 0..1"):
        parse_columns(b"1,2", 2, [3], 1)


def test_the_slow_cells_budget_is_the_whole_bodys(tmp_path, monkeypatch):
    """Read in blocks, a log's slow cells count against one budget, not one a block."""
    import softobs.csvparse as cp
    from softobs.io.logs import _Csv

    rng = np.random.default_rng(2)
    lines = ["time,x"] + [f"{k},{rng.standard_normal():.17g}" for k in range(400)]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    table = _Csv(str(path), "log")
    monkeypatch.setattr(cp, "MAX_SLOW_SHARE", 0.0)
    monkeypatch.setattr(cp, "MAX_SLOW_CELLS", 100)         # 400 slow cells in all
    assert table._load_compiled(table.body, [0, 1], size=300) is None
    monkeypatch.setattr(cp, "MAX_SLOW_CELLS", 400)
    got = table._load_compiled(table.body, [0, 1], size=300)
    assert _same_bits(np.column_stack([got[0], got[1]]), _pandas(table.body.decode(), 2, [0, 1]))
