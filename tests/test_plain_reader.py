"""The plain reader (ASCII text read a block at a time) against the general reader.

Every input is read both ways (``softobs.io.logs.STREAM_PLAIN``): the same Log bit for
bit, or the same error, and the same lines, header and body in the table.
"""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from softobs.errors import DataError, LimitError
from softobs.io import logs

WHITE = [" ", "\t", "\x0b", "\x0c", "\x1c", "\x1d", "\x1e", "\x1f", "  \t "]


def _by_pandas(monkeypatch):
    """The general reader with pandas' parse: the independent reference of the plain one."""
    monkeypatch.setattr(logs, "STREAM_PLAIN", False)
    monkeypatch.setattr(logs._Csv, "_load_compiled", lambda self, body, idx, size=None: None)


def _outcome(path, names, monkeypatch, plain):
    with monkeypatch.context() as m:
        if plain:
            m.setattr(logs, "STREAM_PLAIN", True)
        else:
            _by_pandas(m)
        try:
            log = logs.read_log(path, names)
        except (DataError, LimitError) as exc:
            return type(exc).__name__, str(exc)
    return log


def _same(a, b):
    if isinstance(a, tuple) or isinstance(b, tuple):
        return a == b
    arrays = [(a.time, b.time), (a.pressure, b.pressure), (a.markers, b.markers)]
    arrays += [(a.truth[k], b.truth[k]) for k in a.truth]
    return (a.warnings == b.warnings and a.marker_names == b.marker_names
            and a.truth.keys() == b.truth.keys()
            and all(x.shape == y.shape and np.array_equal(x.view(np.uint64), y.view(np.uint64))
                    for x, y in arrays))


def _table(path, monkeypatch, plain):
    monkeypatch.setattr(logs, "STREAM_PLAIN", plain)
    try:
        t = logs._Csv(path, "log")
    except (DataError, LimitError) as exc:
        return str(exc)
    return t.header_line, t.names, t.n_rows, t.row_lines.tolist(), t.body


def check_both_ways(path, monkeypatch, names=("m1",)):
    """Read ``path`` both ways; return the plain reader's outcome."""
    old = _outcome(path, names, monkeypatch, False)
    new = _outcome(path, names, monkeypatch, True)
    assert _same(old, new), (old, new)
    assert _table(path, monkeypatch, False) == _table(path, monkeypatch, True)
    return new


def _row(rng, k):
    a, b, c = rng.standard_normal(3) * 0.01 + 0.1
    return f"{k / 240:.9g},{2.0 + 0.001 * k:.9g},{a:.9g},{b:.9g},{c:.9g},{k}"


def _random_text(rng):
    """A small log with blank and whitespace-only lines, odd cells and endings."""
    T = int(rng.integers(2, 12))
    rows = [_row(rng, k) for k in range(T)]
    for _ in range(int(rng.integers(0, 4))):                 # odd cells
        r, kind = int(rng.integers(T)), int(rng.integers(6))
        cells = rows[r].split(",")
        if kind == 0:
            cells[int(rng.integers(2, 5))] = ""                # a missing coordinate
        elif kind == 1:
            cells[5] = "-0"                                  # -0 in an integer column
        elif kind == 2:
            cells[int(rng.integers(2, 5))] = rng.choice(["nan", "NaN", "-nan", "1e-30",
                                                          "0.10000000000000001", "abc",
                                                          "inf", " 0.1", "1e400"])
        elif kind == 3:
            cells = cells[:-1]                               # one field short
        elif kind == 4:
            cells.append("7")                                # one field more
        else:
            cells[5] = "12345678901234567890123"             # beyond the fast path
        rows[r] = ",".join(cells)
    lines = ["time,pressure,m1_x,m1_y,m1_z,note"] + rows
    for _ in range(int(rng.integers(0, 5))):                 # blank lines anywhere
        lines.insert(int(rng.integers(0, len(lines) + 1)), rng.choice(["", *WHITE]))
    text = "\n".join(lines)
    ending = int(rng.integers(4))
    if ending == 1:
        text += "\n"
    elif ending == 2:
        text += "\n" + rng.choice(["", " ", "\t\n", "\n\n"])   # trailing blank lines
    elif ending == 3:
        text = text[: -int(rng.integers(1, 6))]              # a truncated last line
    return text


@pytest.mark.parametrize("seed", range(40))
def test_random_small_logs_read_the_same_both_ways(tmp_path, monkeypatch, seed):
    rng = np.random.default_rng(seed)
    text = _random_text(rng)
    path = tmp_path / "log.csv"
    path.write_bytes(text.encode("ascii"))
    check_both_ways(str(path), monkeypatch)
    gz = tmp_path / "log.csv.gz"
    gz.write_bytes(gzip.compress(text.encode("ascii"), mtime=0))
    check_both_ways(str(gz), monkeypatch)


@pytest.mark.parametrize("seed", range(8))
def test_blocks_cut_anywhere_read_the_same(tmp_path, monkeypatch, seed):
    """Blocks of a few bytes: lines span blocks and are longer than the buffer."""
    rng = np.random.default_rng(100 + seed)
    text = _random_text(rng)
    path = tmp_path / "log.csv"
    path.write_bytes(text.encode("ascii"))
    old = _outcome(str(path), ["m1"], monkeypatch, False)
    monkeypatch.setattr(logs, "STREAM_BLOCK_BYTES", int(rng.integers(1, 40)))
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", int(rng.integers(1, 40)))
    assert _same(old, _outcome(str(path), ["m1"], monkeypatch, True))


def test_a_clean_log_is_read_by_the_plain_reader(tmp_path, monkeypatch):
    rows = [_row(np.random.default_rng(1), k) for k in range(20)]
    path = tmp_path / "log.csv"
    path.write_text("\n\n \t\ntime,pressure,m1_x,m1_y,m1_z,note\n" + "\n".join(rows) + "\n\n")
    monkeypatch.setattr(logs, "STREAM_PLAIN", True)
    table = logs._Csv(str(path), "log")
    assert table._plain is not None                  # not the general way
    assert table.header_line == 4 and table.row_lines.tolist() == list(range(5, 25))
    log = check_both_ways(str(path), monkeypatch)
    assert log.n_samples == 20


@pytest.mark.parametrize("text", [
    "time,pressure,m1_x,m1_y,m1_z\r\n0,1,0.1,0.1,0.1\r\n1,1,0.1,0.1,0.1\r\n",   # CRLF
    "time,pressure,m1_x,m1_y,m1_z\r0,1,0.1,0.1,0.1\r1,1,0.1,0.1,0.1",           # lone CR
    "\ufefftime,pressure,m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n1,1,0.1,0.1,0.1\n",   # BOM
    "time,pressure,m1_x,m1_y,m1_z,c\n0,1,0.1,0.1,0.1,\xe9\n1,1,0.1,0.1,0.1,x\n",  # UTF-8
    'time,pressure,m1_x,m1_y,m1_z\n0,1,"0.1",0.1,0.1\n1,1,0.1,0.1,0.1\n',     # quotes
    'time,"pressure",m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n1,1,0.1,0.1,0.1\n',     # a quoted name
    "time,pressure,m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n1,1,0.1,0\x00.1,0.1\n",   # NUL
    "time,time,m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n1,1,0.1,0.1,0.1\n",           # duplicated
    "time,pressure,m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n\n1,1,0.1,0.1\n\n \n",    # truncated
    "time,pressure,m1_x,m1_y,m1_z\n0,1,0.1,0.1\n1,1,0.1,0.1,0.1\n",           # short line
    "time,pressure,m1_x,m1_y,m1_z\n \n\t\n",                                 # no data
    " \n\x0c\n\n",                                                          # empty
    "",                                                                    # nothing
    "time,pressure,m1_x,m1_y,m1_z\n0,1,-0,,0.1\n1,1,0,0.1,0.1",               # -0, empty
    "time,pressure,m1_x,m1_y,m1_z\n0,1,0.1,0.1,0.1\n1,1,0.1,0.1,abc\n",       # text cell
])
def test_special_texts_read_the_same_both_ways(tmp_path, monkeypatch, text):
    path = tmp_path / "log.csv"
    path.write_bytes(text.encode("utf-8"))
    check_both_ways(str(path), monkeypatch)


def test_latin1_and_gzip_refusals_are_the_general_readers(tmp_path, monkeypatch):
    path = tmp_path / "log.csv"
    path.write_bytes(b"time,pressure,m1_x,m1_y,m1_z,c\n0,1,0.1,0.1,0.1,\xe9\n1,1,0.1,0.1,0.1,x\n")
    check_both_ways(str(path), monkeypatch)
    fake = tmp_path / "fake.csv.gz"
    fake.write_bytes(path.read_bytes())
    assert "not gzip-compressed" in check_both_ways(str(fake), monkeypatch)[1]
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(gzip.compress(path.read_bytes())[:-6])
    assert "corrupt or truncated" in check_both_ways(str(cut), monkeypatch)[1]
    utf16 = tmp_path / "u16.csv"
    utf16.write_bytes("time,pressure\n0,1\n".encode("utf-16"))
    assert "UTF-16" in check_both_ways(str(utf16), monkeypatch)[1]


def test_blank_line_bombs_stop_at_the_samples_limit(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTOBS_MAX_SAMPLES", "50")
    path = tmp_path / "log.csv"
    path.write_text("time,pressure,m1_x,m1_y,m1_z\n" + " \n" * 60 + "0,1,0.1,0.1,0.1\n")
    kind, msg = check_both_ways(str(path), monkeypatch)
    assert kind == "LimitError"
    gz = tmp_path / "log.csv.gz"
    gz.write_bytes(gzip.compress(path.read_bytes()))
    assert check_both_ways(str(gz), monkeypatch)[0] == "LimitError"


def test_the_input_cap_holds(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTOBS_MAX_INPUT_MB", "0.001")
    path = tmp_path / "log.csv"
    path.write_text("time,pressure,m1_x,m1_y,m1_z\n" + "0,1,0.1,0.1,0.1\n" * 200)
    assert check_both_ways(str(path), monkeypatch)[0] == "LimitError"


def test_truth_columns_and_a_separate_pressure_file(tmp_path, monkeypatch):
    rng = np.random.default_rng(5)
    rows = [f"{k / 10},{rng.random():.6g},{rng.random():.6g},0.1,0.1,{('-0', 1, -2)[k % 3]}"
            for k in range(30)]
    path = tmp_path / "log.csv"
    path.write_text("time,true_q,m1_x,m1_y,m1_z,true_i\n" + "\n".join(rows) + "\n")
    press = tmp_path / "p.csv"
    press.write_text("time,pressure\n" + "\n".join(f"{k / 5},{k}" for k in range(20)))
    with monkeypatch.context() as m:
        _by_pandas(m)
        old = logs.read_log(str(path), ["m1"], pressure_path=str(press))
    monkeypatch.setattr(logs, "STREAM_PLAIN", True)
    new = logs.read_log(str(path), ["m1"], pressure_path=str(press))
    assert _same(old, new) and set(new.truth) == {"true_q", "true_i"}
    zeros = new.truth["true_i"][::3]
    assert (zeros == 0).all() and not np.signbit(zeros).any()   # an integer column: no -0


@pytest.mark.parametrize("blank_inside", [False, True])
@pytest.mark.parametrize("size", [7, 64, 1 << 22])
def test_the_plain_parse_reads_the_body_itself(tmp_path, monkeypatch, blank_inside, size):
    """Not by falling back: the columns of the blocks, equal to the general reader's."""
    rng = np.random.default_rng(size)
    rows = [_row(rng, k) for k in range(40)]
    rows[3] = ",".join(c if i != 2 else "-0.0" for i, c in enumerate(rows[3].split(",")))
    rows[9] = ",".join(c if i != 5 else "-0" for i, c in enumerate(rows[9].split(",")))
    if blank_inside:
        rows[11:11] = ["", " \x1f\t"]
    text = "\n \ntime,pressure,m1_x,m1_y,m1_z,note\n" + "\n".join(rows) + "\n\x0c\n"
    path = tmp_path / "log.csv"
    path.write_text(text)
    with monkeypatch.context() as m:
        _by_pandas(m)
        old = logs._Csv(str(path), "log")
        body = old.body
        want = old.load({n: "" for n in old.names})
    monkeypatch.setattr(logs, "STREAM_PLAIN", True)
    monkeypatch.setattr(logs, "STREAM_BLOCK_BYTES", size)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", size)
    new = logs._Csv(str(path), "log")
    assert new._contiguous is not blank_inside
    assert new.body == body
    got = new._load_plain(list(range(6)), [2, 3, 4])
    assert got is not None
    assert new.row_lines.tolist() == old.row_lines.tolist()
    for j, name in enumerate(new.names):
        assert np.array_equal(got[j].view(np.uint64), want[name].view(np.uint64)), name
    assert got[5][9] == 0 and not np.signbit(got[5][9])      # an integer column: no -0
    assert got[2][3] == 0 and np.signbit(got[2][3])          # a float column keeps it
    assert new.matrix.flags.c_contiguous and new.matrix.shape == (40, 3)


@pytest.mark.parametrize("threads", ["1", "2", "3"])
def test_threads_parse_the_same_values(tmp_path, monkeypatch, threads):
    rng = np.random.default_rng(7)
    rows = [_row(rng, k) for k in range(300)]
    rows[150] = ",".join(c if i != 5 else "-0" for i, c in enumerate(rows[150].split(",")))
    rows[20:20] = ["", "  "]
    path = tmp_path / "log.csv"
    path.write_text("time,pressure,m1_x,m1_y,m1_z,note\n" + "\n".join(rows) + "\n")
    monkeypatch.setenv("SOFTOBS_NUM_THREADS", "1")
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", 1 << 22)
    whole = logs.read_log(str(path), ["m1"])
    monkeypatch.setenv("SOFTOBS_NUM_THREADS", threads)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", 500)
    table = logs._Csv(str(path), "log")
    got = table._load_plain(list(range(6)), [2, 3, 4])
    assert got is not None and not np.signbit(got[5][150])   # integers over the whole body
    assert _same(whole, logs.read_log(str(path), ["m1"]))


@pytest.mark.parametrize("threads", ["1", "2"])
def test_threads_hold_the_whole_bodys_slow_budget(tmp_path, monkeypatch, threads):
    import softobs.csvparse as cp

    rng = np.random.default_rng(2)
    lines = ["time,x"] + [f"{k},{rng.standard_normal():.17g}" for k in range(400)]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n")
    monkeypatch.setenv("SOFTOBS_NUM_THREADS", threads)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", 300)
    monkeypatch.setattr(cp, "MAX_SLOW_SHARE", 0.0)
    body = "\n".join(lines[1:]).encode()
    slow = cp.parse_columns(body, 2, [0, 1], 400, with_integer=True, max_slow=10**6)[2]
    assert slow > 100                                  # the cells Python's float converts
    monkeypatch.setattr(cp, "MAX_SLOW_CELLS", slow - 1)
    assert logs._Csv(str(path), "log")._load_plain([0, 1], []) is None
    monkeypatch.setattr(cp, "MAX_SLOW_CELLS", slow)
    assert logs._Csv(str(path), "log")._load_plain([0, 1], []) is not None


@pytest.mark.parametrize("source", ["file", "gzip", "blank lines"])
@pytest.mark.parametrize("threads", ["1", "2"])
@pytest.mark.parametrize("size", [256, 1 << 22])
def test_every_block_the_parser_gets_is_read_only(tmp_path, monkeypatch, source, threads,
                                                  size):
    """One array type for the compiled parser, whatever the log: one kernel each (issue 17).

    A file's buffer is writeable and a gzip log's bytes are not; numba loads a kernel per
    type, so a reader that mixed them would load kernels the warm-up of ``--jobs`` had not
    (where the compiled library is not there, :mod:`softobs.compiled`).
    Every kernel's bytes are looked at as it is called (:func:`softobs.csvparse.kernel_bytes`
    makes them one type): in one thread and in two, where the blocks are copies.
    """
    import softobs.csvparse as cp

    seen = []

    def spy(name):
        kernel = getattr(cp.AOT, name)

        def call(buf, *args):
            seen.append((name, buf.dtype, buf.flags.c_contiguous, buf.flags.writeable))
            return kernel(buf, *args)

        monkeypatch.setattr(cp.AOT, name, call)

    for name in ("_scan_lines", "_gather_lines", "_parse_into"):
        spy(name)
    in_threads = logs._Csv._parse_in_threads

    def threaded(self, *args):
        seen.append(("threads", np.dtype(np.uint8), True, False))
        return in_threads(self, *args)

    monkeypatch.setattr(logs._Csv, "_parse_in_threads", threaded)
    rng = np.random.default_rng(3)
    rows = [_row(rng, k) for k in range(60)]
    if source == "blank lines":
        rows[20:20] = ["", "  "]
    text = ("time,pressure,m1_x,m1_y,m1_z,note\n" + "\n".join(rows) + "\n").encode()
    path = tmp_path / ("log.csv.gz" if source == "gzip" else "log.csv")
    path.write_bytes(gzip.compress(text, mtime=0) if source == "gzip" else text)
    monkeypatch.setenv("SOFTOBS_NUM_THREADS", threads)
    monkeypatch.setattr(logs, "STREAM_PLAIN", True)
    monkeypatch.setattr(logs, "STREAM_BLOCK_BYTES", size)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", size)
    log = logs.read_log(str(path), ["m1"])
    assert log.markers.shape == (60, 1, 3)
    called = {name for name, *_ in seen}
    assert {"_scan_lines", "_parse_into"} <= called
    assert ("_gather_lines" in called) is (source == "blank lines")
    assert ("threads" in called) is (threads == "2" and size < len(text))  # both ways
    assert all(dtype == np.uint8 and contiguous and not writeable
               for _, dtype, contiguous, writeable in seen), seen
