"""Tests of softobs.atomic: atomic writes, deterministic CSV, ResultsFolder."""

from __future__ import annotations

import gzip
import hashlib
import os

import numpy as np
import pandas as pd
import pytest

from softobs import atomic
from softobs.atomic import (
    ResultsFolder,
    atomic_write_bytes,
    atomic_write_text,
    csv_bytes,
    sha256_file,
    write_csv,
)
from softobs.errors import DataError


def _frame() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "time": [0.0, 0.01, 0.02],
            "pressure": [1.0 / 3.0, np.nan, 2.5],
            "subsystem": [1, 2, 2],
            "measured": [True, False, True],
        }
    )


def _listing(d) -> list[str]:
    return sorted(os.listdir(d))


# ---------------------------------------------------------------------------------------
# atomic_write_bytes / atomic_write_text
# ---------------------------------------------------------------------------------------
def test_write_bytes_creates_and_replaces(tmp_path):
    p = tmp_path / "a.bin"
    atomic_write_bytes(p, b"one")
    assert p.read_bytes() == b"one"
    atomic_write_bytes(str(p), b"two")
    assert p.read_bytes() == b"two"
    assert _listing(tmp_path) == ["a.bin"]


def test_temp_name_is_hidden_tmp_in_same_dir(tmp_path, monkeypatch):
    seen = []
    real = os.replace

    def spy(src, dst):
        seen.append((src, dst))
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", spy)
    atomic_write_bytes(tmp_path / "x.csv", b"data")
    ((src, dst),) = seen
    assert os.path.dirname(src) == str(tmp_path)
    name = os.path.basename(src)
    assert name.startswith(".") and name.endswith(".tmp")
    assert dst == str(tmp_path / "x.csv")


@pytest.mark.parametrize("exc", [OSError("disk full"), KeyboardInterrupt()])
def test_failed_write_removes_temp_and_keeps_old(tmp_path, monkeypatch, exc):
    p = tmp_path / "keep.txt"
    p.write_bytes(b"old")

    def boom(*args, **kwargs):
        raise exc

    monkeypatch.setattr(atomic.os, "replace", boom)
    # a failed write is reported under the user's file name, never the temp file's
    with pytest.raises(DataError if isinstance(exc, OSError) else type(exc)) as info:
        atomic_write_bytes(p, b"new")
    if isinstance(exc, OSError):
        assert str(p) in str(info.value) and ".tmp" not in str(info.value)
    assert p.read_bytes() == b"old"
    assert _listing(tmp_path) == ["keep.txt"]


def test_failed_fsync_removes_temp(tmp_path, monkeypatch):
    def boom(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(tmp_path / "f", b"x")
    assert _listing(tmp_path) == []


def test_write_text_no_newline_translation(tmp_path):
    p = tmp_path / "t.json"
    atomic_write_text(p, "a\nb\n\u00e9")
    assert p.read_bytes() == b"a\nb\n\xc3\xa9"


def test_file_mode_follows_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "m", b"x")
    finally:
        os.umask(old)
    assert (os.stat(tmp_path / "m").st_mode & 0o777) == 0o644


# ---------------------------------------------------------------------------------------
# write_csv
# ---------------------------------------------------------------------------------------
def test_write_csv_format(tmp_path):
    p = tmp_path / "e.csv"
    write_csv(p, _frame())
    assert p.read_bytes() == (
        b"time,pressure,subsystem,measured\n0.0,0.333333333,1,1\n0.01,,2,0\n0.02,2.5,2,1\n"
    )


def test_write_csv_float_format(tmp_path):
    p = tmp_path / "e.csv"
    write_csv(p, pd.DataFrame({"x": [1.0 / 3.0]}), float_format="%.17g")
    assert float(p.read_text().splitlines()[1]) == 1.0 / 3.0


def test_write_csv_gz_deterministic(tmp_path):
    a, b = tmp_path / "a.csv.gz", tmp_path / "sub_b.csv.gz"
    write_csv(a, _frame())
    write_csv(b, _frame())
    da, db = a.read_bytes(), b.read_bytes()
    assert da == db
    assert da[:2] == b"\x1f\x8b"
    assert da[3] == 0  # no FNAME (nor any other) flag
    assert da[4:8] == b"\x00\x00\x00\x00"  # mtime 0
    assert gzip.decompress(da) == csv_bytes(_frame())


def test_write_csv_gz_differs_for_different_data(tmp_path):
    df2 = _frame()
    df2.loc[0, "time"] = 0.5
    assert csv_bytes(_frame(), gz=True) != csv_bytes(df2, gz=True)


def test_write_csv_is_atomic(tmp_path, monkeypatch):
    p = tmp_path / "e.csv"
    p.write_text("old")

    def boom(*a, **k):
        raise OSError("no")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(DataError, match="e.csv: cannot write"):
        write_csv(p, _frame())
    assert p.read_text() == "old"
    assert _listing(tmp_path) == ["e.csv"]


# ---------------------------------------------------------------------------------------
# sha256_file
# ---------------------------------------------------------------------------------------
def test_sha256_file(tmp_path):
    data = os.urandom(3 * (1 << 20) + 17)
    p = tmp_path / "blob"
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()


def test_sha256_missing(tmp_path):
    with pytest.raises(DataError, match="nope"):
        sha256_file(tmp_path / "nope")


# ---------------------------------------------------------------------------------------
# ResultsFolder
# ---------------------------------------------------------------------------------------
def test_results_folder_new(tmp_path):
    out = tmp_path / "deep" / "run"
    with ResultsFolder(out) as rf:
        assert os.path.isdir(rf.staging)
        assert os.path.basename(rf.staging) == f".run.tmp-{os.getpid()}"
        assert os.path.dirname(rf.staging) == str(tmp_path / "deep")
        assert not out.exists()
        rf.write_text("summary.json", "{}\n")
        rf.write_csv("estimates.csv", _frame())
        rf.write_bytes("figs/a.bin", b"\x00\x01")
        rf.write_text("summary.json", '{"a": 1}\n')  # rewritten: listed once
        png = rf.file_path("figs/b.png")
        with open(png, "wb") as fh:
            fh.write(b"png")
    assert rf.path == str(out)
    assert rf.files == ["summary.json", "estimates.csv", "figs/a.bin", "figs/b.png"]
    assert (out / "summary.json").read_text() == '{"a": 1}\n'
    assert (out / "estimates.csv").read_bytes() == csv_bytes(_frame())
    assert (out / "figs" / "b.png").read_bytes() == b"png"
    assert _listing(tmp_path / "deep") == ["run"]


def test_results_folder_refuses_nonempty_on_enter(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "old.txt").write_text("old")
    ran = False
    with pytest.raises(DataError) as ei:
        with ResultsFolder(str(out)):
            ran = True
    assert not ran
    assert str(ei.value) == (
        f"{out}: results folder exists; pass --force to overwrite or choose another -o"
    )
    assert _listing(out) == ["old.txt"]
    assert _listing(tmp_path) == ["res"]


def test_results_folder_empty_existing_ok(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    with ResultsFolder(out) as rf:
        rf.write_text("a.txt", "a")
    assert _listing(out) == ["a.txt"]


def _previous(out):
    """A results folder softobs wrote: old.txt and its manifest."""
    out.mkdir()
    (out / "old.txt").write_text("old")
    (out / "manifest.json").write_text('{"softobs_version": "0", "files": ["old.txt", '
                                       '"manifest.json"]}')


def test_results_folder_force_replaces(tmp_path):
    out = tmp_path / "res"
    _previous(out)
    with ResultsFolder(out, force=True) as rf:
        rf.write_text("new.txt", "new")
        # the old results stay in place until the very end
        assert (out / "old.txt").read_text() == "old"
    assert _listing(out) == ["new.txt"]
    assert _listing(tmp_path) == ["res"]  # no staging or .old- dir left


@pytest.mark.parametrize("exc", [RuntimeError("solver failed"), KeyboardInterrupt()])
def test_results_folder_exception_keeps_previous(tmp_path, exc):
    out = tmp_path / "res"
    _previous(out)
    with pytest.raises(type(exc)):
        with ResultsFolder(out, force=True) as rf:
            rf.write_text("new.txt", "half")
            raise exc
    assert _listing(out) == ["manifest.json", "old.txt"]
    assert (out / "old.txt").read_text() == "old"
    assert not os.path.exists(rf.staging)
    assert _listing(tmp_path) == ["res"]


def test_results_folder_exception_without_previous(tmp_path):
    out = tmp_path / "res"
    with pytest.raises(ValueError):
        with ResultsFolder(out) as rf:
            rf.write_text("a", "a")
            raise ValueError("x")
    assert _listing(tmp_path) == []


def test_results_folder_failed_swap_restores_old(tmp_path, monkeypatch):
    out = tmp_path / "res"
    _previous(out)
    real = os.rename
    calls = []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # moving the new folder in
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "rename", flaky)
    with pytest.raises(DataError, match="cannot move the new results into place"):
        with ResultsFolder(out, force=True) as rf:
            rf.write_text("new.txt", "new")
    assert _listing(out) == ["manifest.json", "old.txt"]
    assert _listing(tmp_path) == ["res"]


def test_results_folder_filled_meanwhile_is_not_clobbered(tmp_path):
    out = tmp_path / "res"
    with pytest.raises(DataError, match="results folder exists"):
        with ResultsFolder(out) as rf:
            rf.write_text("new.txt", "new")
            out.mkdir()
            (out / "theirs.txt").write_text("theirs")
    assert _listing(out) == ["theirs.txt"]
    assert _listing(tmp_path) == ["res"]


def test_results_folder_target_is_file(tmp_path):
    f = tmp_path / "res"
    f.write_text("x")
    with pytest.raises(DataError, match="not a folder"):
        with ResultsFolder(f, force=True):
            pass
    assert f.read_text() == "x"


def test_results_folder_stale_staging_removed(tmp_path):
    stale = tmp_path / f".res.tmp-{os.getpid()}"
    stale.mkdir()
    (stale / "junk").write_text("junk")
    with ResultsFolder(tmp_path / "res") as rf:
        rf.write_text("a", "a")
    assert _listing(tmp_path / "res") == ["a"]
    assert _listing(tmp_path) == ["res"]


@pytest.mark.parametrize("name", ["", "/abs", "../up", "a/../b", "a//b", "."])
def test_results_folder_bad_names(tmp_path, name):
    with ResultsFolder(tmp_path / "res") as rf:
        with pytest.raises(ValueError):
            rf.write_text(name, "x")


def test_results_folder_misuse(tmp_path):
    rf = ResultsFolder(tmp_path / "res")
    with pytest.raises(RuntimeError):
        rf.write_text("a", "a")
    with rf:
        pass
    with pytest.raises(RuntimeError):
        rf.write_text("a", "a")
    with pytest.raises(RuntimeError):
        rf.__enter__()
    assert rf.files == []
    assert _listing(tmp_path / "res") == []


def test_csv_bytes_matches_pandas_format_string():
    rng = np.random.default_rng(1)
    df = pd.DataFrame(rng.normal(size=(200, 4)) * 10.0 ** rng.integers(-12, 12, (200, 4)))
    df.iloc[::7, 1] = np.nan
    df.iloc[3, 2] = -0.0
    df.iloc[4, 2] = np.inf
    df["k"] = np.arange(200)
    expect = df.to_csv(None, index=False, lineterminator="\n", float_format="%.9g", na_rep="")
    assert csv_bytes(df) == expect.encode()


@pytest.mark.parametrize("name", ["chunked.csv", "chunked.csv.gz"])
def test_streamed_csv_equals_one_shot_bytes(tmp_path, monkeypatch, name):
    """write_csv streams in chunks of rows; the bytes are those of csv_bytes."""
    import softobs.atomic as atomic

    monkeypatch.setattr(atomic, "CSV_CHUNK_ROWS", 7)
    rng = np.random.default_rng(1)
    df = pd.DataFrame({"time": np.arange(50) / 240.0, "x": rng.standard_normal(50),
                       "flag": rng.random(50) > 0.5})
    df.loc[3, "x"] = np.nan
    atomic.write_csv(tmp_path / name, df)
    expected = atomic.csv_bytes(df, gz=name.endswith(".gz"))
    assert (tmp_path / name).read_bytes() == expected


def test_time_columns_are_written_exactly(tmp_path):
    """time (and contact start/end) keep every digit: an epoch clock of 1.7e9 s at 240 Hz
    would collapse to a handful of values with 9 significant digits."""
    t = 1.7e9 + np.arange(5) / 240.0
    p = tmp_path / "t.csv"
    write_csv(p, pd.DataFrame({"time": t, "x": np.ones(5) / 3}))
    back = pd.read_csv(p)
    np.testing.assert_array_equal(back["time"].to_numpy(), t)
    assert p.read_text().splitlines()[1].endswith(",0.333333333")


@pytest.mark.skipif(not hasattr(os, "posix_fadvise"), reason="no posix_fadvise here")
@pytest.mark.parametrize("name", ["big.csv", "big.csv.gz"])
def test_large_files_leave_the_page_cache_as_written(tmp_path, monkeypatch, name):
    """Every CACHE_FLUSH_BYTES the written pages are synced and dropped; the same bytes."""
    calls = []
    real_sync, real_advise = os.fdatasync, os.posix_fadvise
    monkeypatch.setattr(os, "fdatasync", lambda fd: (calls.append("sync"), real_sync(fd)))
    monkeypatch.setattr(os, "posix_fadvise", lambda fd, a, b, advice: (
        calls.append(advice), real_advise(fd, a, b, advice)))
    T = 40000                    # the gzip stream's blocks come tens of KB at a time
    df = pd.DataFrame({"t": np.arange(T) / 240.0, "x": np.sin(np.arange(T) * 0.37)})
    atomic.write_csv(tmp_path / "small.csv", df)
    assert calls == []                                   # a small file: never mid-way
    monkeypatch.setattr(atomic, "CACHE_FLUSH_BYTES", 1024)
    monkeypatch.setattr(atomic, "CSV_CHUNK_ROWS", 2000)
    atomic.write_csv(tmp_path / name, df)
    drops = calls.count(os.POSIX_FADV_DONTNEED)
    assert drops >= 2 and calls.count("sync") == drops
    monkeypatch.setattr(atomic, "CACHE_FLUSH_BYTES", 1 << 30)
    atomic.write_csv(tmp_path / ("again_" + name), df)
    assert (tmp_path / name).read_bytes() == (tmp_path / ("again_" + name)).read_bytes()
    if name.endswith(".gz"):
        assert gzip.decompress((tmp_path / name).read_bytes()) == atomic.csv_bytes(df)
    else:
        assert (tmp_path / name).read_bytes() == atomic.csv_bytes(df)


@pytest.mark.skipif(not hasattr(os, "posix_fadvise"), reason="no posix_fadvise here")
def test_a_failing_cache_hint_does_not_fail_the_write(tmp_path, monkeypatch):
    """posix_fadvise is a hint: where it fails (ENOSYS) the file is written all the same."""
    import errno

    calls = []

    def refuse(fd, a, b, advice):
        calls.append(advice)
        raise OSError(errno.ENOSYS, "Function not implemented")

    monkeypatch.setattr(os, "posix_fadvise", refuse)
    monkeypatch.setattr(atomic, "CACHE_FLUSH_BYTES", 1024)
    data = bytes(range(256)) * 64
    chunks = [data[i:i + 2048] for i in range(0, len(data), 2048)]   # each past the bound
    atomic.atomic_write_stream(tmp_path / "f.bin", lambda fh: fh.writelines(chunks))
    assert (tmp_path / "f.bin").read_bytes() == data
    assert len(calls) == 1                               # tried once, then not again
    atomic.atomic_write_stream(tmp_path / "g.bin", lambda fh: fh.writelines(
        [data[:5000], data[5000:]]))
    assert (tmp_path / "g.bin").read_bytes() == data and len(calls) == 2


def test_results_folder_parent_is_a_file(tmp_path):
    """Refused by check(), before any work, naming the parent; nothing is created."""
    (tmp_path / "f.csv").write_text("x")
    rf = ResultsFolder(tmp_path / "f.csv" / "deeper" / "res")
    with pytest.raises(DataError, match=r"a parent of it \(.*f\.csv\) is a file"):
        rf.check()
    with pytest.raises(DataError, match="is a file"):
        with rf:
            pass
    assert _listing(tmp_path) == ["f.csv"]


@pytest.mark.parametrize("exists", ["", "a", "a/b"])
def test_results_folder_removes_the_parents_it_made_when_it_fails(tmp_path, exists):
    """A failed run leaves no empty folders behind; folders that were there stay."""
    if exists:
        (tmp_path / exists).mkdir(parents=True)
    with pytest.raises(ValueError):
        with ResultsFolder(tmp_path / "a" / "b" / "c" / "res") as rf:
            rf.write_text("x.txt", "x")
            raise ValueError("the run failed")
    kept = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert kept == ([] if not exists else ["a"] if exists == "a" else ["a", "a/b"])


def test_a_failed_run_removes_its_parents_when_another_removed_the_deepest(tmp_path):
    """The deepest parent it made is gone already (another failed run): the rest go too."""
    import shutil

    with pytest.raises(ValueError):
        with ResultsFolder(tmp_path / "a" / "b" / "res"):
            shutil.rmtree(tmp_path / "a" / "b")        # with this run's staging folder
            raise ValueError("the run failed")
    assert list(tmp_path.iterdir()) == []


def test_results_folder_keeps_a_parent_another_run_uses(tmp_path):
    """A parent made by a failed run but holding another run's folder is not removed."""
    with pytest.raises(ValueError):
        with ResultsFolder(tmp_path / "out" / "one"):
            (tmp_path / "out" / "two").mkdir()     # another log's results, meanwhile
            raise ValueError
    assert _listing(tmp_path / "out") == ["two"]


@pytest.mark.parametrize("where, target", [
    ("results file", "res"), ("report file", "res"), ("report file", "res/report"),
    ("link to a results file", "res")])
def test_force_never_replaces_a_folder_holding_a_file_to_keep(tmp_path, where, target):
    """An input in the folder (or linked from outside to a file in it) refuses --force."""
    res = tmp_path / "res"
    res.mkdir()
    (res / "estimates.csv").write_text("t\n")
    (res / "manifest.json").write_text(
        '{"softobs_version": "0", "files": ["estimates.csv", "manifest.json"]}')
    (res / "report").mkdir()
    (res / "report" / "index.html").write_text("report made by softobs 0")
    (res / "report" / "errors.csv").write_text("e\n")
    keep = {"results file": res / "estimates.csv", "report file": res / "report" / "errors.csv",
            "link to a results file": tmp_path / "link.csv"}[where]
    if where.startswith("link"):
        keep.symlink_to(res / "estimates.csv")
    outside = tmp_path / "log.csv"
    outside.write_text("t\n")
    ResultsFolder(tmp_path / target, force=True, keep=[outside]).check()   # elsewhere: fine
    with pytest.raises(DataError, match="an input of this run; --force would delete it"):
        ResultsFolder(tmp_path / target, force=True, keep=[outside, keep]).check()


def test_a_report_folder_with_another_csv_is_not_softobs_s(tmp_path):
    """A report folder holds figures, pages and its errors.csv; any other CSV is a user's."""
    from softobs.atomic import softobs_wrote

    rep = tmp_path / "report"
    rep.mkdir()
    (rep / "index.html").write_text("report made by softobs 0")
    (rep / "errors.csv").write_text("e\n")
    (rep / "fig.png").write_bytes(b"png")
    assert softobs_wrote(rep)
    (rep / "mylog.csv").write_text("t\n")
    assert not softobs_wrote(rep)


@pytest.mark.parametrize("step", ["makedirs", "mkdir"])
def test_results_folder_makes_its_parents_again_when_a_failed_run_removes_them(
        tmp_path, monkeypatch, step):
    """Another log's failed run removes the new parent it made while this one makes it."""
    import softobs.atomic as atomic

    real = {"makedirs": os.makedirs, "mkdir": os.mkdir}
    hit = []

    def racing(path, *a, **k):
        staging = os.path.basename(path).startswith(".res.tmp-")
        if not hit and (step == "makedirs" or staging):   # mkdir: that of the staging folder
            hit.append(path)
            real[step](path, *a, **k) if step == "makedirs" else None
            os.rmdir(tmp_path / "new" / "sub")       # the other run's clean-up
            os.rmdir(tmp_path / "new")
            raise FileNotFoundError(2, "No such file or directory", str(path))
        return real[step](path, *a, **k)

    if step == "mkdir":
        os.makedirs(tmp_path / "new" / "sub")         # made by the other run, still there
    monkeypatch.setattr(atomic.os, step, racing)      # (makedirs calls the real mkdir)
    with ResultsFolder(tmp_path / "new" / "sub" / "res") as rf:
        rf.write_text("a.txt", "a")
    assert hit and (tmp_path / "new" / "sub" / "res" / "a.txt").read_text() == "a"


def test_results_folder_parent_that_links_nowhere(tmp_path):
    (tmp_path / "gone").symlink_to(tmp_path / "nowhere")
    with pytest.raises(DataError, match=r"a parent of it \(.*gone\) is a link to nowhere"):
        ResultsFolder(tmp_path / "gone" / "res").check()
