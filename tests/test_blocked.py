"""Blocked computations for long logs equal the one-shot ones, bit for bit.

A one-hour 240 Hz log has 864,000 samples; the per-sample steps run a block of samples
at a time to bound their temporaries. Each test runs a step with blocks much smaller
than a short record (and block sizes that do not divide it) against the whole-record
formula written out here, and compares the bytes: a changed summation order would show
in the last bit.
"""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from softobs.contact import identify, segment, structured
from softobs.io import logs, registration
from softobs.io.results import estimates_frame, marker_errors, marker_rows, markers_frame
from softobs.observe import observer, residual

BLOCKS = (1, 2, 7, 64, 10**6)


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def record(rng, T, n=15, gaps=0.05):
    """A smooth record (T, n) with noise and NaN rows (dropouts), and its time."""
    t = np.cumsum(rng.uniform(0.9, 1.1, T)) / 240.0
    x = np.sin(np.outer(t, rng.uniform(0.5, 3.0, n)) + rng.uniform(0, 6, n))
    x += 1e-4 * rng.standard_normal((T, n))
    x[rng.random(T) < gaps] = np.nan
    return t, x


# ----------------------------------------------------------------------- contact torque
def one_shot_local_poly(time, x, half, order=3):
    dt = float(np.median(np.diff(time)))
    k = np.arange(-half, half + 1) * dt
    P = np.linalg.pinv(np.vander(k, order + 1, increasing=True))
    xp = np.concatenate([np.repeat(x[:1], half, 0), x, np.repeat(x[-1:], half, 0)])
    win = np.lib.stride_tricks.sliding_window_view(xp, 2 * half + 1, axis=0)
    c = np.einsum("pk,tnk->tpn", P[:3], win)
    return c[:, 0], c[:, 1], 2.0 * c[:, 2]


@pytest.mark.parametrize("block", BLOCKS)
def test_local_poly_in_blocks_is_the_one_shot_fit(rng, block):
    t, x = record(rng, 301, 4, gaps=0.0)
    for got, want in zip(structured.local_poly(t, x, 6, block=block),
                         one_shot_local_poly(t, x, 6), strict=True):
        assert same(got, want)


def test_offline_torque_in_blocks_is_the_one_shot_torque(model, rng):
    T = 250
    t, qm = record(rng, T)
    qm = 0.05 * qm + model.rest
    qm[:3] = np.nan                                  # a dropout at the start, and at the end
    qm[-2:] = np.nan
    measured = np.isfinite(qm).all(axis=1)
    P = np.linspace(1.5, 3.5, T) * 6894.757293168361
    est = SimpleNamespace(time=t, q_meas=qm, measured=measured, pressure=P,
                          tau_raw=np.zeros((T, model.n)))
    # the whole record at once: gaps interpolated, one fit, one inverse dynamics
    q = qm.copy()
    for i in range(q.shape[1]):
        q[~measured, i] = np.interp(t[~measured], t[measured], qm[measured, i])
    qs, qds, qdds = one_shot_local_poly(t, q, 6)
    want = (model.inverse_dynamics(qs, qds, qdds, P)[0]
            + model.static_batch(q, P) - model.static_batch(qs, P))
    for block in (1, 5, 13, 64, 10**6):
        tau, ok = structured.offline_torque(model, est, block=block)
        assert same(ok, measured)
        assert same(tau, want), block


# ----------------------------------------------------------------------- activity, noise
def one_shot_centred_sum(x, half):
    T = x.shape[0]
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    k = np.arange(T)
    lo, hi = np.maximum(k - half, 0), np.minimum(k + half + 1, T)
    return c[hi] - c[lo], (hi - lo).astype(float)


@pytest.mark.parametrize("block", BLOCKS)
def test_centred_sums_and_activity_in_blocks(rng, block):
    T, n = 400, 15
    w = rng.standard_normal((T, n)) * 10.0 ** rng.uniform(-3, 3, (T, 1))
    w[150:230] += 2.0
    valid = rng.random(T) > 0.1
    for half in (1, 12):
        s, cnt = segment.centred_sum(w, half, block=block)
        s0, cnt0 = one_shot_centred_sum(w, half)
        assert same(s, s0) and same(cnt, cnt0)
    # the score, written out over the whole record
    half = 12
    w = rng.standard_normal((T, n))
    w[150:230] += 2.0
    s0, _ = one_shot_centred_sum(np.where(valid[:, None], w, 0.0), half)
    m, _ = one_shot_centred_sum(valid.astype(float), half)
    m = np.maximum(m, 1.0)
    mean = s0 / m[:, None]
    n_eff = np.clip(m * (1 / 240) / max(0.02, 1 / 240), 1.0, m)
    score0 = np.sqrt(n_eff * np.einsum("ti,ti->t", mean, mean) / n)
    score0[:5] = 0.0
    runs, score = segment.active_intervals(w, valid, 1 / 240, 0.02, skip=5, block=block)
    assert same(score, score0)
    assert len(runs) == 1 and abs(runs[0][0] - 150) <= 15 and abs(runs[0][1] - 229) <= 15


@pytest.mark.parametrize("block", BLOCKS)
def test_marker_noise_floor_in_blocks(rng, block):
    y = 1e-4 * rng.standard_normal((500, 7, 3)) + np.linspace(0, 1, 500)[:, None, None]
    y[rng.random((500, 7)) < 0.1] = np.nan
    d2 = (y[2:] - 2.0 * y[1:-1] + y[:-2]).ravel()
    d2 = d2[np.isfinite(d2)]
    want = float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))
    assert registration.noise_floor(y, block=block) == want
    assert np.isnan(registration.noise_floor(y[:2], block=block))
    assert np.isnan(registration.noise_floor(np.full((9, 2, 3), np.nan), block=block))
    robot = np.array([2, 3, 5, 6])          # some markers, taken a block at a time
    r = y[:, robot]
    d2 = (r[2:] - 2.0 * r[1:-1] + r[:-2]).ravel()
    d2 = d2[np.isfinite(d2)]
    want = float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))
    assert registration.noise_floor(y, block=block, columns=robot) == want
    assert registration.noise_floor(y, block=block, columns=robot) != \
        registration.noise_floor(y, block=block)


@pytest.mark.parametrize("block", BLOCKS)
def test_covariance_of_the_kept_rows_is_numpys(rng, block):
    x = rng.standard_normal((300, 15)) * rng.uniform(0.1, 10.0, 15) + 3.0
    keep = rng.random(300) < 0.7
    want_keep, want_all = np.cov(x[keep].T), np.cov(x.T)
    assert same(structured._cov_rows(x.copy(), keep, block=block), want_keep)
    assert same(structured._cov_rows(x.copy(), block=block), want_all)


def test_free_motion_noise_statistics(model, rng):
    """The per-coordinate medians of the noise models: the whole-record formulas."""
    T, n = 2000, model.n
    t = np.arange(T) / 240.0
    tau = rng.standard_normal((T, n)) * rng.uniform(0.01, 1.0, n)
    tau[700:800] += 5.0
    valid = rng.random(T) > 0.05
    runs = [(700, 799)]
    nm = structured.empirical_noise(t, tau, valid, runs, skip=10)
    free = valid.copy()
    free[:10] = False
    free &= ~((t >= t[700] - 0.2) & (t <= t[799] + 0.2))
    x = tau[free] - np.median(tau[free], axis=0)
    sig = np.maximum(1.4826 * np.median(np.abs(x), axis=0), 1e-300)
    keep = np.all(np.abs(x) <= 5.0 * sig, axis=1)
    C = np.cov(x[keep].T)
    assert same(nm.cov, 0.95 * C + 0.05 * np.diag(np.diag(C)))
    est = SimpleNamespace(time=t, tau_raw=tau, q=np.tile(model.rest, (T, 1)),
                          pressure=np.full(T, 2.5 * 6894.757293168361))
    got = identify.noise_model(model, est, (), signal="raw", corr_time=0.0, shape="diagonal")
    fm = identify.free_mask(t, ()) & np.all(np.isfinite(tau), axis=1)
    xf = tau[fm]
    sigma = np.maximum(1.4826 * np.median(np.abs(xf - np.median(xf, axis=0)), axis=0),
                       1e-12)
    assert same(got.cov, np.eye(n) * np.outer(sigma, sigma))


def test_abs_max_in_blocks(rng):
    x = rng.standard_normal((257, 15))
    valid = rng.random(257) > 0.5
    for block in (1, 10, 1000):
        assert structured._abs_max(x, valid, block=block) == float(np.max(np.abs(x[valid])))


# ----------------------------------------------------------------------- observer
def test_zero_phase_filter_in_place_is_the_reversed_copy_filter(rng):
    t, x = record(rng, 500, 6, gaps=0.0)
    alpha = 1.0 - np.exp(-np.diff(t) / 0.25)
    def forward(x, alpha):                      # y_k = y_{k-1} + a_{k-1} (x_k - y_{k-1})
        y = np.empty_like(x)
        y[0] = x[0]
        for k in range(1, len(x)):
            y[k] = y[k - 1] + alpha[k - 1] * (x[k] - y[k - 1])
        return y

    y = forward(x, alpha)
    want = forward(y[::-1], alpha[::-1])[::-1]
    assert same(observer.low_pass(t, x, 0.25, zero_phase=True), np.ascontiguousarray(want))
    assert same(observer.low_pass(t, x, 0.25), y)
    # into a strided part of a larger array (the differentiator's spent state)
    Z = np.zeros((500, 3, 6))
    out = observer.low_pass(t, x, 0.25, zero_phase=True, out=Z[:, 2])
    assert np.shares_memory(out, Z) and same(np.ascontiguousarray(out), want)
    assert same(observer.low_pass(t, x, 0.0), x)


def test_nonlinear_torques_in_blocks(model, tables, rng):
    T = 101
    q = model.rest + 0.05 * rng.standard_normal((T, model.n))
    qd, a = rng.standard_normal((2, T, model.n))
    P = np.full(T, 2.0 * 6894.757293168361)
    want = model.inverse_dynamics(q, qd, a, P)
    sub = np.zeros(T, dtype=int)
    for block in (1, 10, 10**6):
        got = observer.model_torques(model, tables, "nonlinear", sub, q, qd, a, P, block=block)
        assert same(got[0], want[0]) and same(got[1], want[1])


def test_estimate_without_stored_markers(model, tables, observer_cfg, rng):
    """The residual check and the writer's markers from q^: those of the stored ones."""
    from softobs.io.logs import log_from_arrays

    T = 300
    t = np.arange(T) / 240.0
    q = model.rest + 0.02 * np.sin(np.outer(t, np.arange(1, model.n + 1)))
    y = model.markers_batch(q) + 5e-5 * rng.standard_normal((T, len(model.marker_names), 3))
    y[100:110, 2] = np.nan
    P = np.full(T, 2.0 * 6894.757293168361)
    full = observer.run_observer(model, tables, observer_cfg, t, P, y)
    lean = observer.run_observer(model, tables, observer_cfg, t, P, y, store_markers=False)
    assert lean.markers is None and same(lean.q, full.q) and same(lean.tau, full.tau)
    assert same(marker_rows(model, lean, slice(40, 77)), full.markers[40:77])
    log = log_from_arrays(t, P, y, model.marker_names)
    assert residual.check_residual(log, lean, model, tables) == \
        residual.check_residual(log, full, model, tables)
    assert same(marker_errors(lean, log, model), marker_errors(full, log))
    a = markers_frame(lean, log, rows=slice(13, 250), model=model)
    b = markers_frame(full, log, rows=slice(13, 250))
    assert a.columns == b.columns
    assert all(np.array_equal(a[c], b[c], equal_nan=True) for c in a.columns)
    with pytest.raises(ValueError, match="pass the model"):
        marker_errors(lean, log)
    # the pipeline's slimmed estimate: nothing it writes changes
    slim = dataclasses.replace(lean, tau_raw=None, q_meas=None)
    assert same(marker_errors(slim, log, model), marker_errors(full, log))


def test_estimate_without_stored_momentum(model, tables, observer_cfg, rng):
    """A long log's p^ is not kept: the writer's p^ rows are the stored ones, bit for bit."""
    T = 300
    t = np.arange(T) / 240.0
    q = model.rest + 0.02 * np.sin(np.outer(t, np.arange(1, model.n + 1)))
    y = model.markers_batch(q) + 5e-5 * rng.standard_normal((T, len(model.marker_names), 3))
    P = np.full(T, 2.5 * 6894.757293168361)
    cfg = dataclasses.replace(observer_cfg, model="nonlinear")
    full = observer.run_observer(model, tables, cfg, t, P, y)
    lean = observer.run_observer(model, tables, cfg, t, P, y, store_momentum=False)
    assert lean.p is None and full.p is not None
    assert same(lean.q, full.q) and same(lean.tau, full.tau) and same(lean.qd, full.qd)
    assert same(model.momentum(full.q, full.qd), full.p)
    for rows in (slice(0, T), slice(17, 230)):
        a = estimates_frame(lean, model.coord_names, rows=rows, model=model)
        b = estimates_frame(full, model.coord_names, rows=rows)
        assert a.columns == b.columns
        assert all(np.array_equal(a[c], b[c], equal_nan=True) for c in a.columns)
    with pytest.raises(ValueError, match="pass the model"):
        estimates_frame(lean, model.coord_names)
    # the LPV models' p^ is kept whatever is asked
    frozen = dataclasses.replace(observer_cfg, model="frozen")
    assert observer.run_observer(model, tables, frozen, t, P, y,
                                 store_momentum=False).p is not None


# ----------------------------------------------------------------------- reader
def write_log(path, rows, header="time,pressure,m1_x,m1_y,m1_z"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return str(path)


def lines(rng, T):
    v = rng.standard_normal((T, 3)) * 0.01 + 0.1
    return [f"{k / 240:.9g},{2.0 + 0.001 * k:.9g},{a:.9g},{b:.9g},{c:.9g}"
            for k, (a, b, c) in enumerate(v)]


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of a few lines when the reader splits and parses the text."""
    monkeypatch.setattr(logs, "LINE_BLOCK_CHARS", 200)
    monkeypatch.setattr(logs, "PARSE_BLOCK_BYTES", 300)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", 250)


def read_both(path, monkeypatch):
    whole = logs.read_log(path, ["m1"])
    monkeypatch.setattr(logs, "LINE_BLOCK_CHARS", 200)
    monkeypatch.setattr(logs, "PARSE_BLOCK_BYTES", 300)
    monkeypatch.setattr(logs, "COMPILED_BLOCK_BYTES", 250)
    return whole, logs.read_log(path, ["m1"])


def test_reader_in_blocks_reads_the_same_numbers(tmp_path, rng, monkeypatch):
    rows = lines(rng, 400)
    rows[17] = "   "                                  # a blank line, kept out
    rows[50] = rows[50].replace(rows[50].split(",")[3], "")    # an empty cell: missing
    rows[90] = rows[90].replace(rows[90].split(",")[2], "1e-3")
    whole, blocked = read_both(write_log(tmp_path / "a.csv", rows), monkeypatch)
    for k in ("time", "pressure", "markers"):
        assert same(getattr(blocked, k), getattr(whole, k))
    assert blocked.n_samples == 399 and np.isnan(blocked.markers[49]).all()


def test_reader_in_blocks_falls_back_to_the_whole_parse(tmp_path, rng, monkeypatch):
    """Integer cells in some blocks only (the pressure at 0 for a while): the same log."""
    rows = lines(rng, 300)
    for k in range(120):
        f = rows[k].split(",")
        f[1] = "0"
        rows[k] = ",".join(f)
    whole, blocked = read_both(write_log(tmp_path / "b.csv", rows), monkeypatch)
    for k in ("time", "pressure", "markers"):
        assert same(getattr(blocked, k), getattr(whole, k))


def test_reader_in_blocks_names_the_bad_line(tmp_path, rng, small_blocks):
    from softobs.errors import DataError

    rows = lines(rng, 300)
    rows[200] = rows[200] + ",9"                       # a damaged line in a later block
    with pytest.raises(DataError, match="line 202: has 6 fields.*damaged"):
        logs.read_log(write_log(tmp_path / "c.csv", rows), ["m1"])
    rows = lines(rng, 300)
    rows[-1] = ",".join(rows[-1].split(",")[:3])      # the last line cut short
    with pytest.raises(DataError, match="line 301: has 3 fields.*truncated"):
        logs.read_log(write_log(tmp_path / "d.csv", rows), ["m1"])
    rows = lines(rng, 300)
    rows[250] = rows[250].replace(rows[250].split(",")[4], "abc")
    with pytest.raises(DataError, match="line 252, column 'm1_z': 'abc'"):
        logs.read_log(write_log(tmp_path / "e.csv", rows), ["m1"])


def _in_order(x, W):
    """x @ W.T with each element summed over j = 0, 1, ..., n-1 (numpy, no fused steps)."""
    acc = np.zeros((x.shape[0], W.shape[0]))
    for j in range(x.shape[1]):
        acc = acc + x[:, j, None] * W[None, :, j]
    return acc


@pytest.mark.parametrize("T", (1, 2, 3, 129, 130, 131))
def test_whitening_sums_each_row_in_order_in_place_or_not(rng, T):
    from softobs.contact.whiten import whiten_into

    x = rng.standard_normal((T, 15)) * 10.0 ** rng.uniform(-3, 3, (T, 1))
    W = rng.standard_normal((15, 15))
    want = _in_order(x, W)
    # the matrix product, to its rounding: n eps times the sum of |x_ij W_kj|
    assert np.all(np.abs(want - x @ W.T) <= 15 * 2.3e-16 * (np.abs(x) @ np.abs(W).T))
    assert same(whiten_into(x, W, np.empty_like(x)), want)
    got = whiten_into(x, W, x)
    assert got is x and same(got, want)
    x = rng.standard_normal((T, 15))
    want = _in_order(x, W)
    assert same(whiten_into(np.asfortranarray(x), np.asfortranarray(W), np.empty_like(x)),
                want)                                   # any layout of x and W
    with pytest.raises(ValueError, match=r"whiten_into: x \(\d+, 15\), W \(14, 14\)"):
        whiten_into(x, W[:14, :14], x)
    with pytest.raises(ValueError, match=r"whiten_into: x \(15,\)"):
        whiten_into(x[0], W, x[0])
    for bad in (np.empty((T, 30))[:, ::2], np.empty_like(x, dtype=np.float32)):
        with pytest.raises(ValueError, match="out must be a writeable float64 array in C"):
            whiten_into(x, W, bad)
    frozen = np.empty_like(x)
    frozen.flags.writeable = False
    with pytest.raises(ValueError, match="writeable False"):
        whiten_into(x, W, frozen)


def test_running_median_of_five_is_numpys(rng):
    from softobs.io.outliers import find_outliers, running_median

    for scale in (1.0, 1e-3):
        pad = rng.integers(-3, 4, size=(300, 3)).astype(float) * scale     # many ties
        want = np.median(np.lib.stride_tricks.sliding_window_view(pad, 5, axis=0), axis=2)
        assert np.array_equal(running_median(pad, 5), want)
    pad[7, 1] = np.nan                                    # NaN: numpy's own median
    want = np.median(np.lib.stride_tricks.sliding_window_view(pad, 5, axis=0), axis=2)
    assert np.array_equal(running_median(pad, 5), want, equal_nan=True)
    # a spike of one sample on a smooth track is the one outlier
    t = np.linspace(0, 2, 481)
    y = np.stack([np.column_stack([0.1 * np.sin(t + k), 0.1 * np.cos(t), t * 0.01])
                  for k in range(3)], axis=1) + 1e-5 * rng.standard_normal((481, 3, 3))
    y[200, 1] += 0.3
    bad = find_outliers(y)
    assert bad.sum() == 1 and bad[200, 1]


def test_whitened_rows_on_demand_are_the_whole_records_rows(rng):
    """The first pass's whitened record, made as sliced: the whole record's rows, bit for bit.

    Whatever rows a slice holds (BLAS's matrix product changes a row's last bits with the
    rows around it on some CPUs: the record is summed a row at a time instead).
    """
    from softobs.contact.structured import _Whitened
    from softobs.contact.whiten import whiten_into

    x = rng.standard_normal((301, 15))
    W = rng.standard_normal((15, 15))
    whole = whiten_into(x, W, np.empty_like(x))
    lazy = _Whitened(x, W)
    assert lazy.shape == x.shape
    for lo, hi in [(0, 301), (0, 1), (5, 6), (300, 301), (17, 200), (299, 301), (4, 4),
                   (9, 3)]:
        assert same(lazy[lo:hi], whole[lo:hi]), (lo, hi)
    assert lazy[9:3].shape == (0, 15)
    with pytest.raises(IndexError):
        lazy[0:10:2]


@pytest.mark.parametrize("kind", ["normal", "ties", "zeros", "positive", "one"])
def test_median_of_blocks_is_numpys(rng, kind):
    """The median without holding the values: np.median's value, for any blocking."""
    for _ in range(40):
        n = 1 if kind == "one" else int(rng.integers(2, 2000))
        v = rng.standard_normal(n) * 10.0 ** float(rng.integers(-8, 3))
        if kind == "ties":
            v = np.round(v, 1)
        elif kind == "zeros":
            v[rng.random(n) < 0.4] = 0.0
            v[rng.random(n) < 0.1] = -0.0
        elif kind == "positive":
            v = np.abs(v)
        parts = np.array_split(v, int(rng.integers(1, 9)))
        assert registration.median_of_blocks(lambda p=parts: iter(p)) == float(np.median(v))
    assert np.isnan(registration.median_of_blocks(lambda: iter([np.zeros(0)])))


def test_run_without_stored_momentum_writes_the_same_bytes(tmp_path, monkeypatch):
    """The whole pipeline on a shipped log: a long log's path (p^ recomputed) is the same."""
    from click.testing import CliRunner

    from softobs.app import pipeline
    from softobs.cli import main
    from softobs.resources import shipped

    log = str(shipped("data", "contact.csv.gz"))

    def run(name):
        import json

        r = CliRunner().invoke(main, ["estimate", log, "-o", str(tmp_path / name), "--quiet"])
        assert r.exit_code == 0, r.output
        got = {f: (tmp_path / name / f).read_bytes()
               for f in ("estimates.csv", "markers.csv", "contacts.csv", "columns.json")}
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        summary.pop("timings")
        assert "p" in summary["errors_vs_truth"]              # p^'s errors against the truth
        got["summary"] = summary
        return got

    kept = run("kept")
    monkeypatch.setattr(pipeline, "MOMENTUM_KEPT_BYTES", 0)
    assert run("recomputed") == kept


@pytest.mark.parametrize("samples, trims", [(12_001, 0), (1 << 17, 1), (864_000, 1)])
def test_memory_is_given_back_between_the_steps_of_a_long_log_only(monkeypatch, samples,
                                                                   trims):
    """malloc_trim for a long log's peak; a short log's pages would only come back."""
    import ctypes

    from softobs.app import pipeline

    calls = []

    class Libc:
        def __init__(self, name):
            assert name == "libc.so.6"

        def malloc_trim(self, pad):
            calls.append(pad)

    monkeypatch.setattr(ctypes, "CDLL", Libc)
    pipeline.release_memory(samples)
    assert calls == [0] * trims


def test_a_run_gives_release_memory_its_log_length(tmp_path, monkeypatch, model, tables,
                                                    robot_cfg, observer_cfg):
    """Every step's release_memory is told the log's samples (a short log: no trim)."""
    from softobs.app import pipeline
    from softobs.app.warm import SAMPLES, synthetic_log

    seen = []
    monkeypatch.setattr(pipeline, "release_memory", seen.append)
    log = synthetic_log(tmp_path / "quiet.csv", model, tables)
    pipeline.run_log(str(log), tmp_path / "out", rcfg=robot_cfg, ocfg=observer_cfg,
                     model=model, tables=tables, force_residual=True)
    assert len(seen) >= 4 and set(seen) == {SAMPLES}
