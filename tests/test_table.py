"""atomic.Table (issue 17): results tables written without pandas, with pandas' bytes."""

import gzip
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from softobs import resources
from softobs.atomic import ResultsFolder, Table, csv_bytes, csv_text, write_csv, write_csv_frames

#: text cells that need quoting or look like numbers or NaN
TEXTS = ["", "a", "x,y", 'say "hi"', '"', "line\nbreak", "cr\rhere", "crlf\r\n", " pad ",
         "nan", "NaN", "1e5", ",", '""', "tab\there", "beta1", "rim 180.2", "a,b\n\"c\""]


def _pandas_text(rows, columns, float_format="%.9g"):
    """What main wrote: pandas' frame from records, through csv_text's DataFrame path."""
    return csv_text(pd.DataFrame(rows, columns=columns), float_format=float_format)


def _floats(rng, n):
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-20, 20, n)
    special = np.array([np.nan, 0.0, -0.0, np.inf, -np.inf, 1e300, -5e-324, 1 / 3, 0.5,
                        123456789.5, 1.7e9 + 1 / 240])
    x[rng.integers(0, n, 12)] = rng.choice(special, 12)
    return x


def _random_rows(rng, n):
    """Records like contacts.csv's: floats, ints, ints with None, str with None, bools."""
    rows = []
    for _ in range(n):
        rows.append({
            "start": float(_floats(rng, 1)[0]),
            "x": float(_floats(rng, 1)[0]),
            "xs": np.float64(_floats(rng, 1)[0]),
            "k": int(rng.integers(-10**12, 10**12)),
            "kn": None if rng.random() < 0.3 else int(rng.integers(0, 9)),
            "name": None if rng.random() < 0.2 else str(rng.choice(TEXTS)),
            "flag": bool(rng.random() < 0.5),
            "mix": int(rng.integers(0, 5)) if rng.random() < 0.5 else float(rng.random()),
        })
        if rng.random() < 0.2:
            del rows[-1]["x"]                          # a missing key: NaN
    return rows


COLUMNS = ["start", "x", "xs", "k", "kn", "name", "flag", "mix", "absent"]


@pytest.mark.parametrize("seed", range(6))
def test_random_records_write_pandas_bytes(seed):
    rng = np.random.default_rng(seed)
    rows = _random_rows(rng, int(rng.integers(0, 60)))
    t = Table.from_rows(rows, COLUMNS)
    assert len(t) == len(rows) and t.columns == tuple(COLUMNS)
    for ff in ("%.9g", "%.6g", "%.17g", lambda v: f"{v:.4e}"):
        assert csv_text(t, float_format=ff) == _pandas_text(rows, COLUMNS, ff)
        assert csv_text(t, float_format=ff, header=False) == csv_text(
            pd.DataFrame(rows, columns=COLUMNS), float_format=ff, header=False)
    # the inferred kinds are pandas' (dtypes and values of to_pandas() too)
    pd.testing.assert_frame_equal(t.to_pandas(), pd.DataFrame(rows, columns=COLUMNS))


@pytest.mark.parametrize("cols", [["name"], ["name", "k"], ["flag", "name"]])
def test_text_tables_with_few_columns(cols):
    """A lone empty text cell is quoted by the csv module ('""'): so is it here."""
    rows = [{"name": s, "k": i, "flag": i % 2 == 0} for i, s in enumerate([*TEXTS, None])]
    t = Table.from_rows(rows, cols)
    assert csv_text(t) == _pandas_text(rows, cols)


@pytest.mark.parametrize("seed", range(4))
def test_numeric_tables_equal_frames_and_pandas(seed, tmp_path):
    rng = np.random.default_rng(100 + seed)
    T = int(rng.integers(1, 3000))
    cols = {"time": 1.7e9 + np.arange(T) / 240.0, "x": _floats(rng, T),
            "k": rng.integers(-2**60, 2**60, T) if seed == 3 else rng.integers(-9, 9, T),
            "flag": rng.random(T) > 0.5, "small": rng.integers(0, 3, T).astype(np.int8),
            "y": _floats(rng, T)}
    cols["time"][::17] = np.nan
    df = pd.DataFrame(cols)
    t = Table(cols)
    want = df.astype({"flag": "int8"}).assign(
        time=[("" if v != v else repr(v)) for v in df["time"].tolist()]).to_csv(
        None, index=False, lineterminator="\n", float_format=lambda v: f"{v:.9g}", na_rep="")
    assert csv_bytes(t) == csv_bytes(df) == want.encode()
    assert csv_bytes(t, float_format="%.17g") == csv_bytes(df, float_format="%.17g")
    assert csv_bytes(t, gz=True) == csv_bytes(df, gz=True)
    write_csv(tmp_path / "t.csv.gz", t)
    assert gzip.decompress((tmp_path / "t.csv.gz").read_bytes()) == want.encode()


def test_blocks_written_as_one_file(tmp_path):
    rng = np.random.default_rng(5)
    rows = _random_rows(rng, 40)
    t = Table.from_rows(rows, COLUMNS)
    write_csv_frames(tmp_path / "a.csv", [t[0:13], t[13:13], t[13:40]])
    assert (tmp_path / "a.csv").read_bytes() == _pandas_text(rows, COLUMNS).encode()
    with ResultsFolder(tmp_path / "res") as rf:
        rf.write_csv_frames("b.csv", iter([t[:20], t[20:]]))
        rf.write_csv("c.csv", t)
    assert (tmp_path / "res" / "b.csv").read_bytes() == csv_bytes(t)
    assert (tmp_path / "res" / "c.csv").read_bytes() == csv_bytes(t)


def test_empty_tables():
    rows = []
    for cols in (["start", "coord"], ["a"]):
        t = Table.from_rows(rows, cols)
        assert len(t) == 0 and csv_text(t) == _pandas_text(rows, cols) == ",".join(cols) + "\n"
        pd.testing.assert_frame_equal(t.to_pandas(), pd.DataFrame(rows, columns=cols))
    rows = [{"a": None}, {"a": None}]                    # nothing but None: object
    pd.testing.assert_frame_equal(Table.from_rows(rows, ["a", "b"]).to_pandas(),
                                  pd.DataFrame(rows, columns=["a", "b"]))
    t = Table({"a": np.zeros(0), "b": np.zeros(0, int)})
    assert csv_text(t) == "a,b\n" and csv_text(t, header=False) == ""


def test_mixed_columns_fall_back_to_pandas():
    """str and numbers in one column, bools with None: pandas writes them (str(), 'True')."""
    rows = [{"a": "x", "b": True, "c": 1.5}, {"a": 2.5, "b": None, "c": 2},
            {"a": 3, "b": False, "c": None}]
    t = Table.from_rows(rows, ["a", "b", "c"])
    assert t.kinds == ("other", "other", "float")
    assert csv_text(t) == _pandas_text(rows, ["a", "b", "c"])
    assert csv_text(t).splitlines()[1:] == ["x,True,1.5", "2.5,,2", "3,False,"]


def test_non_ascii_text_and_quoted_names():
    rows = [{"é,1": "ü\"x", "n": 1.25}, {"é,1": "€", "n": None}]
    t = Table.from_rows(rows, ["é,1", "n"])
    assert csv_bytes(t) == csv_bytes(pd.DataFrame(rows, columns=["é,1", "n"]))
    t = Table({"a b ": np.arange(3.0), 'q"': np.arange(3)})     # names pandas quotes
    assert csv_text(t) == csv_text(t.to_pandas())


def test_construction_is_checked():
    with pytest.raises(ValueError, match=r"'b'.*shape \(3,\).*2 rows"):
        Table({"a": np.zeros(3), "b": np.zeros(2)})
    with pytest.raises(ValueError, match=r"'m'.*1-D.*shape \(n_rows,\).*\(3, 2\)"):
        Table({"m": np.zeros((3, 2))})
    with pytest.raises(ValueError, match=r"'s'.*1-D.*scalar"):
        Table({"s": 3.0})
    with pytest.raises(ValueError, match="'a'.*twice"):
        Table([("a", np.zeros(1)), ("a", np.zeros(1))])
    with pytest.raises(ValueError, match="must be str"):
        Table({1: np.zeros(1)})


def test_immutable_and_sliced():
    x = np.arange(5.0)
    t = Table({"x": x, "s": ["a", None, "b", "c", "d"]})
    with pytest.raises(AttributeError):
        t.foo = 1
    with pytest.raises(ValueError):
        t["x"][0] = 1.0                      # read-only view
    assert t.kinds == ("float", "text") and t.shape == (5, 2)
    part = t[1:3]
    assert len(part) == 2 and part["s"] == (None, "b")
    np.testing.assert_array_equal(part["x"], [1.0, 2.0])
    with pytest.raises(KeyError):
        t["nope"]


# -- the results tables of both contact estimators -----------------------------------------

@pytest.fixture(scope="module")
def contact_runs(tmp_path_factory, model, tables, robot_cfg, observer_cfg):
    """Both contact estimators on the first 6 s of the shipped contact log (one contact)."""
    import dataclasses

    from softobs.app.pipeline import run_log

    d = tmp_path_factory.mktemp("contact")
    src = resources.shipped("data", "contact.csv.gz")
    with gzip.open(src, "rt") as fh:
        lines = [next(fh) for _ in range(1 + 6 * 240)]
    log = d / "short.csv"
    log.write_text("".join(lines))
    none = dataclasses.replace(observer_cfg, contact_estimator="none")
    from types import SimpleNamespace

    runs = {}
    for key, ocfg in (("structured", observer_cfg), ("none", none)):
        run = run_log(str(log), d / key, rcfg=robot_cfg, ocfg=ocfg, model=model,
                      tables=tables, force=True, force_residual=True)
        runs[key] = SimpleNamespace(run=run, folder=d / key)
    return runs


def test_contacts_tables_of_both_estimators_write_main_bytes(contact_runs, model):
    from softobs.io.results import (
        CONTACT_COLUMNS,
        STRUCTURED_COLUMNS,
        contacts_frame,
        structured_frame,
    )

    coords = model.coord_names
    s = contact_runs["structured"].run.contacts.structured
    assert s is not None and len(s.contacts) >= 1
    rows = [c.row(coords) for c in s.contacts]
    old = pd.DataFrame(rows, columns=STRUCTURED_COLUMNS)              # main's frame
    new = structured_frame(s, coords)
    assert csv_bytes(new) == csv_bytes(old)
    pd.testing.assert_frame_equal(new.to_pandas(), old)
    assert new.kinds[STRUCTURED_COLUMNS.index("coord")] == "text"

    c = contact_runs["none"].run.contacts
    assert c.identified and len(c.intervals) >= 1
    new = contacts_frame(c.intervals, coords, c.identified)
    assert new.kinds[CONTACT_COLUMNS.index("disc")] == "int"
    rows = []
    for iv, ident in zip(c.intervals, c.identified, strict=True):
        pw = np.asarray(ident.point_world, dtype=float)
        rows.append({"start": iv.start, "end": iv.end, "peak_tau": iv.peak_tau,
                     "coord": coords[iv.coord], **ident.row(),
                     "rim_deg": float("nan") if ident.rim_deg is None else float(ident.rim_deg),
                     "point_x": pw[0], "point_y": pw[1], "point_z": pw[2]})
    old = pd.DataFrame(rows, columns=CONTACT_COLUMNS)
    assert csv_bytes(new) == csv_bytes(old)
    # without the identification: the interval columns and empty cells
    bare = contacts_frame(c.intervals, coords)
    assert csv_bytes(bare) == csv_bytes(pd.DataFrame(
        [{"start": iv.start, "end": iv.end, "peak_tau": iv.peak_tau,
          "coord": coords[iv.coord]} for iv in c.intervals], columns=CONTACT_COLUMNS))
    # the files written are those bytes
    written = {key: (contact_runs[key].folder / "contacts.csv").read_bytes()
               for key in ("structured", "none")}
    assert written["structured"] == csv_bytes(structured_frame(s, coords))
    assert written["none"] == csv_bytes(new)
    assert contact_runs["structured"].run.summary["contacts"] >= 1


def test_structured_rows_with_a_not_point_contact(contact_runs, model):
    """A 'not a point contact' row has None for disc: the column turns float, as in pandas."""
    import dataclasses

    from softobs.io.results import STRUCTURED_COLUMNS, structured_frame

    s = contact_runs["structured"].run.contacts.structured
    first = s.contacts[0]
    other = dataclasses.replace(first, kind="not a point contact")
    s2 = dataclasses.replace(s, contacts=(first, other, first))
    coords = model.coord_names
    old = pd.DataFrame([c.row(coords) for c in s2.contacts], columns=STRUCTURED_COLUMNS)
    new = structured_frame(s2, coords)
    assert new.kinds[STRUCTURED_COLUMNS.index("disc")] == "float"
    assert csv_bytes(new) == csv_bytes(old)


# -- pandas is not imported to write --------------------------------------------------------

def _python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip()


def test_writer_alone_does_not_import_pandas(tmp_path):
    out = _python(f"""
        import sys
        import numpy as np
        from softobs.atomic import ResultsFolder, Table
        from softobs.io.results import STRUCTURED_COLUMNS, estimates_frame  # noqa: F401
        num = Table({{"time": np.arange(4) / 240, "x": np.array([1.5, np.nan, -0.0, 1e-7]),
                      "k": np.arange(4), "f": np.arange(4) > 1}})
        txt = Table.from_rows([{{"start": 1.0, "coord": "a,b", "disc": None}},
                               {{"start": 2.0, "coord": 'q"', "disc": 3}}],
                              ["start", "coord", "disc"])
        with ResultsFolder({str(tmp_path / "res")!r}) as rf:
            rf.write_csv_frames("n.csv", [num[:2], num[2:]])
            rf.write_csv_frames("t.csv.gz", [txt])
        print("pandas" in sys.modules)
        """)
    assert out == "False"
    assert (tmp_path / "res" / "n.csv").read_text().splitlines()[1:] == [
        "0.0,1.5,0,0", "0.004166666666666667,,1,0", "0.008333333333333333,-0,2,1",
        "0.0125,1e-07,3,1"]
    assert gzip.decompress((tmp_path / "res" / "t.csv.gz").read_bytes()) == \
        b'start,coord,disc\n1.0,"a,b",\n2.0,"q""",3\n'


def test_estimate_does_not_import_pandas(tmp_path):
    """The whole `softobs estimate` of a plain log (read, estimate, contacts, write) runs
    with pandas barred: its import costs about 0.2 s of a 1.5 s call (issue 17)."""
    src = resources.shipped("data", "contact.csv.gz")
    with gzip.open(src, "rt") as fh:
        lines = [next(fh) for _ in range(1 + 5 * 240)]
    log = tmp_path / "short.csv"
    log.write_text("".join(lines))
    out = _python(f"""
        import importlib.abc, sys

        tried = []

        class Bar(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "pandas" or name.startswith("pandas."):
                    tried.append(name)
                    raise ImportError("pandas imported by softobs estimate")

        sys.meta_path.insert(0, Bar())
        from softobs.cli import main

        main.main(args=["estimate", {str(log)!r}, "-o", {str(tmp_path / "out")!r},
                        "--quiet", "--forces", "--force-residual"], standalone_mode=False)
        print(tried, "pandas" in sys.modules)
        """)
    assert out == "[] False"
    assert (tmp_path / "out" / "contacts.csv").read_text().count("\n") >= 2
    assert (tmp_path / "out" / "estimates.csv").read_text().count("\n") == 1 + 5 * 240


def test_estimate_of_a_quiet_log_does_not_import_scipy_special(tmp_path, model, tables):
    """The contact analysis' chi^2 quantiles import scipy.special at their first use: a
    log in which nothing is active never asks; a log with a contact does."""
    from softobs.app.warm import synthetic_log

    quiet = synthetic_log(tmp_path / "quiet.csv", model, tables)
    src = resources.shipped("data", "contact.csv.gz")
    code = """
        import sys
        from softobs.cli import main

        main.main(args=["estimate", {log!r}, "-o", {out!r}, "--quiet", "--force-residual"],
                  standalone_mode=False)
        print("scipy.special" in sys.modules)
        """
    assert _python(code.format(log=str(quiet), out=str(tmp_path / "q"))) == "False"
    assert _python(code.format(log=str(src), out=str(tmp_path / "c"))) == "True"
    assert (tmp_path / "c" / "contacts.csv").read_text().count("\n") >= 2


def test_numeric_table_with_non_ascii_names_is_pandas_bytes(tmp_path):
    """A UTF-8 header over the compiled (ASCII) body: the bytes of pandas' writer."""
    rng = np.random.default_rng(4)
    cols = {"t": np.arange(20) / 240.0, "Δq_µ": rng.standard_normal(20),
            "n": rng.integers(-3, 3, 20)}
    t = Table(cols)
    want = pd.DataFrame(cols).to_csv(index=False, lineterminator="\n",
                                     float_format=lambda x: f"{x:.9g}").encode("utf-8")
    assert csv_bytes(t) == csv_bytes(pd.DataFrame(cols)) == want
    write_csv(tmp_path / "t.csv", t)
    assert (tmp_path / "t.csv").read_bytes() == want
