"""The fast paths of `estimate` (issue 5) give the same results as the plain ones they replace:
the compiled CSV formatter (format_estimate_csv / format_estimate_rows) against format_csv_block, on hard
values and as a property over all floats, Estimator.run_rows against Estimator.run, the threaded
estimate_log against a sequential reference, and the ErrorAccumulator shortcut against its masked
computation. Correctness only, no timing."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_uio import _core, logs
from piezo_uio.errors import LogError
from piezo_uio.logs import blocks, direct_io
from piezo_uio.observer.design import design_observer
from piezo_uio.pipeline.estimate import estimate_log
from piezo_uio.pipeline.summary import ErrorAccumulator
from piezo_uio.runtime.plant import Estimator
from sizes import n_examples

# examples of the property test: 50 in the quick run, 200 under pytest --full; LOGIO_FUZZ_EXAMPLES=2000
# for a longer run (as in test_logio_fuzz.py)
N_EXAMPLES = n_examples(full=200, quick=50)


@pytest.fixture(scope="module")
def observer():
    return design_observer("paper")


def _values(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    p = 10.0 ** rng.integers(-25, 25, n)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, -1e-310, 1.7976931348623157e308, 0.5, 0.05,
                        9.999999995, 999999999.5, 1e22, 1e23, 123456789012.5, 1e-7, 1e-6, 1e9, 1e10])
    return [
        rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n),
        p * (1 + rng.integers(-5, 6, n) * 2.2e-16),  # within ulps of powers of ten
        np.nextafter(p, 0),
        -np.nextafter(p, np.inf),
        np.rint(rng.standard_normal(n) * 1e6) / 10.0 ** rng.integers(0, 12, n),
        rng.standard_normal(n) * 10.0 ** rng.integers(-320, 308, n),
        np.resize(special, n),
        # the compiled fast path's edges: fixed against scientific notation (exponents -7 / -6 and 9 / 10),
        # short decimals and integers (trailing zeros, 0.000ddd, ddd00), ties, rounding up to a power of ten
        np.nextafter(rng.uniform(1, 10, n) * 10.0 ** rng.choice([-7, -6, 9, 10], n), rng.choice([0, np.inf], n)),
        rng.choice([-1, 1], n) * rng.integers(1, 10**7, n) * 10.0 ** rng.integers(-13, 7, n),
        (rng.integers(0, 10**6, n) + rng.choice([0.5, 0.49999999999, 0.50000000001], n))
        / 10.0 ** rng.integers(-4, 12, n),
        (1 - 0.5 * 10.0 ** -rng.integers(1, 13, n)) * 10.0 ** rng.integers(-8, 12, n)
        * (1 + rng.integers(-2, 3, n) * 2.2e-16),
    ]


@pytest.mark.parametrize("digits", [9, 12, 1, 5])
def test_compiled_formatter_matches_format_csv_block(digits):
    rng = np.random.default_rng(digits)
    n = 20_000
    with np.errstate(all="ignore"):
        for v in _values(rng, n):
            X = np.stack([v, v[::-1], rng.permutation(v), v * 3], axis=1)
            t = rng.permutation(v)
            valid = rng.integers(0, 2, n).astype(bool)
            want = logs.format_csv_block([t, X], [12, digits], [valid])
            for threads in (1, 2, 3):
                got = b"".join(_core.format_estimate_csv(t, [X[:, :2], X[:, 2:]], valid.view(np.uint8), 12, digits,
                                                         threads))
                assert got == want
            rows = np.column_stack([t, X, valid.astype(float)])
            assert b"".join(_core.format_estimate_rows(rows, 12, digits, 2)) == want


# values for the property test: every float (nan, inf, subnormals, huge), the fixed-notation range, and short
# decimals and their ties (the compiled formatter's fast path and its edges)
_FLOATS = st.one_of(
    st.floats(),
    st.floats(min_value=-1e10, max_value=1e10),
    st.builds(lambda m, k: m * 10.0 ** k, st.integers(-10**13, 10**13), st.integers(-20, 12)),
    st.builds(lambda m, k: (m + 0.5) * 10.0 ** k, st.integers(-10**12, 10**12), st.integers(-20, 2)),
)


@pytest.mark.parametrize("digits", [9, 12])
@settings(max_examples=N_EXAMPLES, deadline=None)
@given(values=st.lists(_FLOATS, min_size=1, max_size=40))
def test_compiled_formatter_matches_format_csv_block_fuzz(digits, values):
    v = np.array(values, dtype=np.float64)
    X = np.stack([v, -v[::-1]], axis=1)
    valid = np.arange(len(v)) % 3 != 0
    with np.errstate(all="ignore"):
        want = logs.format_csv_block([v, X], [12, digits], [valid])
    rows = np.column_stack([v, X, valid.astype(float)])
    assert b"".join(_core.format_estimate_rows(rows, 12, digits, 1)) == want


def test_compiled_formatter_small_and_empty():
    t = np.array([0.0, 5e-05, 0.1])
    X = np.array([[1.5, -0.000125730221], [np.nan, 1e-7], [-0.0, 3.0]])
    valid = np.array([1, 0, 1], np.uint8)
    want = logs.format_csv_block([t, X], [12, 9], [valid])
    assert b"".join(_core.format_estimate_csv(t, [X], valid, 12, 9, 2)) == want
    assert b"".join(_core.format_estimate_csv(t[:0], [X[:0]], valid[:0], 12, 9, 2)) == b""
    with pytest.raises(ValueError):
        _core.format_estimate_csv(t, [X], valid, 12, 15, 2)  # more than 12 digits: not the compiled path


def _log(rng, n, gaps=True):
    t = np.arange(n) * 5e-5
    U = np.column_stack([3 * np.sin(2 * np.pi * 50 * t), 2 * np.cos(2 * np.pi * 30 * t)]) + 5
    delta = np.column_stack([0.3 * U[:, 0], 0.2 * U[:, 1]]) + 1e-3 * rng.standard_normal((n, 2))
    F = 1e-2 * rng.standard_normal((n, 2))
    if gaps:
        delta[300:340] = np.nan
        U[900:905, 1] = np.inf
        F[50:60, 0] = np.nan
    return t, U, delta, F


def test_run_rows_matches_run(observer):
    rng = np.random.default_rng(0)
    t, U, delta, _ = _log(rng, 5000)
    for with_state in (True, False):
        a, b = Estimator(observer), Estimator(observer)
        for s in range(0, 5000, 1700):  # chunked: the state carries over the same way
            r = a.run(U[s:s + 1700], delta[s:s + 1700], with_state=with_state)
            rows, status = b.run_rows(t[s:s + 1700], U[s:s + 1700], delta[s:s + 1700], with_state=with_state)
            assert rows.shape == (len(r.status), 6 + (observer.nx if with_state else 0))
            np.testing.assert_array_equal(rows[:, 0], t[s:s + 1700])
            np.testing.assert_array_equal(rows[:, 1:3], r.F_hat)
            np.testing.assert_array_equal(rows[:, 3:5], r.delta_hat)
            np.testing.assert_array_equal(rows[:, 5:-1], r.x_hat)
            np.testing.assert_array_equal(status, r.status)
            np.testing.assert_array_equal(rows[:, -1], r.valid.astype(float))


def _reference(observer, t, U, delta, F, states, chunk):
    """The plain sequential path: run + format_csv_block / concatenated rows, masked error sums."""
    est = Estimator(observer)
    acc = ErrorAccumulator()
    text, blocks = [], []
    for s in range(0, len(t), chunk):
        sl = slice(s, s + chunk)
        r = est.run(U[sl], delta[sl], with_state=states)
        rest = np.concatenate([r.F_hat, r.delta_hat] + ([r.x_hat] if states else []), axis=1)
        text.append(logs.format_csv_block([t[sl], rest], [12, 9], [r.valid]))
        blocks.append(np.column_stack([t[sl], rest, r.valid.astype(float)]))
        err = r.F_hat - F[sl]
        ok = r.valid[:, None] & np.isfinite(err)
        e = np.where(ok, err, 0.0)
        acc.n += ok.sum(axis=0)
        acc.sq += np.sum(e * e, axis=0)
        acc.max = np.maximum(acc.max, np.max(np.abs(e), axis=0))
    header = ",".join(logs.estimate_header(observer.nx if states else 0)) + "\n"
    return header.encode() + b"".join(text), np.concatenate(blocks), acc.result()


def _same_errors(got, want):
    assert got.keys() == want.keys()
    for ax in want:
        assert got[ax]["samples"] == want[ax]["samples"]
        assert got[ax]["max_error_mN"] == want[ax]["max_error_mN"]
        assert got[ax]["rms_error_mN"] == pytest.approx(want[ax]["rms_error_mN"], rel=1e-12)


@pytest.mark.parametrize("writer", ["default", "small-buffers", "page-cache"])
@pytest.mark.parametrize("states", [True, False])
def test_estimate_log_matches_sequential_reference(tmp_path, observer, states, writer, monkeypatch):
    """The pipeline's CSV and npy outputs are the sequential reference's, byte for byte, with each writer:
    the default (direct I/O on Linux; this output fits in one staging buffer), direct I/O with 64 KB
    staging buffers (many hand-overs, carried tails, two I/O threads), and the page-cache writer."""
    if writer == "small-buffers":
        monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 16 * 4096)
    elif writer == "page-cache":
        monkeypatch.setattr(direct_io, "supported", lambda: False)
    rng = np.random.default_rng(1)
    n = 12_000
    t, U, delta, F = _log(rng, n)
    path = tmp_path / "log.csv"
    with open(path, "w") as f:
        f.write("t,Uy,Uz,y,z,Fy,Fz\n")
        for row in np.column_stack([t, U, delta, F]):
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    chunk = 2500
    want_csv, want_rows, want_err = _reference(observer, t, U, delta, F, states, chunk)
    out_csv = tmp_path / "out.csv"
    res = estimate_log(observer, str(path), str(out_csv), quiet=True, chunk_size=chunk, states=states)
    assert out_csv.read_bytes() == want_csv
    _same_errors(res["errors"], want_err)  # the reader's blocks may group the sums differently
    assert res["samples"] == n
    np.save(tmp_path / "log.npy", np.column_stack([t, U, delta, F]))
    out_npy = tmp_path / "out.npy"
    res2 = estimate_log(observer, str(tmp_path / "log.npy"), str(out_npy), quiet=True, chunk_size=chunk,
                        states=states)
    np.testing.assert_array_equal(np.load(out_npy), want_rows)
    _same_errors(res2["errors"], want_err)


def test_pipeline_error_late_in_the_log_leaves_no_output(tmp_path, observer):
    rng = np.random.default_rng(2)
    t, U, delta, F = _log(rng, 6000, gaps=False)
    path = tmp_path / "bad.csv"
    lines = ["t,Uy,Uz,y,z"] + [",".join(repr(float(v)) for v in row) for row in np.column_stack([t, U, delta])]
    lines[5000] = lines[5000].split(",", 1)[0] + ",1.0,oops,0,0"
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.csv"
    with pytest.raises(LogError, match=r"line 5001, column Uz: not a number"):
        estimate_log(observer, str(path), str(out), quiet=True, chunk_size=1000)
    assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".out.csv")]


def test_error_accumulator_matches_masked_numpy_sums():
    """The compiled one-pass sums (strided views, invalid rows and non-finite errors left out) against
    numpy's masked computation. Counts and maxima exact; the sums of squares to 1e-14 relative (numpy sums
    pairwise, the compiled pass in blocks of 1024: the same terms in another order)."""
    rng = np.random.default_rng(3)
    n = 5000
    block = rng.standard_normal((n, 9))
    F, F_hat = block[:, 1:3], block[:, 4:6] * 1e-3 + block[:, 1:3]  # strided views, as the pipeline passes
    F = F.copy()
    F[rng.integers(0, n, 40), 0] = np.nan
    F[rng.integers(0, n, 40), 1] = np.inf
    valid = rng.random(n) > 0.1
    acc = ErrorAccumulator()
    for s in range(0, n, 1300):
        acc.add(F[s:s + 1300], F_hat[s:s + 1300], valid[s:s + 1300])
    err = F_hat - F
    with np.errstate(invalid="ignore"):
        ok = valid[:, None] & np.isfinite(err)
    e = np.where(ok, err, 0.0)
    np.testing.assert_array_equal(acc.n, ok.sum(axis=0))
    np.testing.assert_allclose(acc.sq, np.sum(e * e, axis=0), rtol=1e-14, atol=0)
    np.testing.assert_array_equal(acc.max, np.max(np.abs(e), axis=0))
    res = acc.result()
    assert res["Fy"]["samples"] == ok[:, 0].sum() and res["Fz"]["samples"] == ok[:, 1].sum()
    empty = ErrorAccumulator()
    empty.add(F[:3], F_hat[:3], np.zeros(3, bool))
    assert empty.result() == {}


def test_run_rows_into_buffers_and_strided_inputs(observer):
    """run_rows reading strided columns and writing into reusable buffers gives the same numbers (exact:
    the same operations) as with fresh contiguous arrays; a wrong buffer is refused with its name."""
    rng = np.random.default_rng(4)
    t, U, delta, _ = _log(rng, 3000)
    block = np.column_stack([t, U, delta])  # (n, 5): U and delta are strided views below
    a, b = Estimator(observer), Estimator(observer)
    want, want_st = a.run_rows(t, U, delta)
    out = np.full((4000, 6 + observer.nx), -1.0)
    st = np.full(4000, 7, np.uint8)
    got, got_st = b.run_rows(block[:, 0], block[:, 1:3], block[:, 3:5], out=out, status=st)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_st, want_st)
    assert np.shares_memory(got, out) and np.all(out[3000:] == -1.0)
    with pytest.raises(ValueError, match="out: expected a writeable C-contiguous"):
        b.run_rows(t, U, delta, out=np.zeros((10, 6 + observer.nx)))
    with pytest.raises(ValueError, match="out: expected"):
        b.run_rows(t, U, delta, with_state=False, out=out)
    with pytest.raises(TypeError, match="status: expected a uint8 array"):
        b.run_rows(t, U, delta, out=out, status=np.zeros(4000))


def test_estimate_writer_non_flag_valid_falls_back(tmp_path):
    out = tmp_path / "w.csv"
    with logs.EstimateWriter(str(out), 0) as w:
        w.write(np.array([0.0, 1.0]), np.zeros((2, 2)), np.ones((2, 2)), None, np.array([2, 1]))
    assert out.read_text().splitlines()[1:] == ["0,0,0,1,1,2", "1,0,0,1,1,1"]


def test_write_rows_valid_other_than_0_1_is_written_as_1(tmp_path):
    """write_rows writes a valid value other than 0 (2, 0.5, NaN) as 1, as write() does with valid != 0:
    the compiled formatter's rule, with no separate check of the column."""
    rows = np.zeros((4, 6))
    rows[:, 0] = np.arange(4) * 5e-5
    rows[:, -1] = [2.0, np.nan, 0.0, 0.5]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    with logs.EstimateWriter(str(a), 0) as w:
        w.write_rows(rows)
    with logs.EstimateWriter(str(b), 0) as w:
        w.write(rows[:, 0], rows[:, 1:3], rows[:, 3:5], None, rows[:, -1] != 0)
    assert a.read_bytes() == b.read_bytes()
    assert [line.rsplit(",", 1)[1] for line in a.read_text().splitlines()[1:]] == ["1", "1", "0", "1"]


def test_block_summary_matches_numpy():
    """The reader's one-pass block checks (block_summary, and the interval from the previous block added by
    _interval_range) against the numpy expressions they replace (exact: min, max and differences of the
    same doubles), on strided views with NaN / inf planted in every column."""
    rng = np.random.default_rng(5)
    for trial in range(40):
        n = int(rng.integers(1, 300))
        a = np.column_stack([np.cumsum(rng.random(n) + 0.5) - 3, rng.standard_normal((n, 6)) * 8])
        for _ in range(int(rng.integers(0, 3))):
            a[rng.integers(0, n), rng.integers(0, 7)] = rng.choice([np.nan, np.inf, -np.inf])
        if trial % 4 == 1:  # a NaN voltage beside the other axis' extreme: that extreme still counts
            k = int(np.argmax(a[:, 2]))
            a[k, 1] = np.nan
        prev = float(rng.choice([np.nan, a[0, 0] - 0.7, a[0, 0] + 0.1]))
        F = a[:, 5:7] if trial % 3 else None
        raw = blocks.RawBlock(a[:, 0], a[:, 1:3], a[:, 3:5], F, None)
        got = (*blocks.interval_range(raw, None if np.isnan(prev) else prev), *blocks.block_summary(raw)[2:])
        assert blocks.block_summary(raw) is blocks.block_summary(raw)  # computed once per block
        np.testing.assert_array_equal(np.array(blocks.block_summary(raw), dtype=float),
                                      np.array(_core.block_summary(a[:, 0], a[:, 1:3], a[:, 3:5], F), dtype=float))
        t = a[:, 0]
        d = np.diff(np.concatenate([[prev], t])) if np.isfinite(prev) else np.diff(t)
        with np.errstate(invalid="ignore"):
            if d.size:
                bad = ~np.isfinite(d).all() and np.isnan(d - d).any()
                want_d = (np.nan, np.nan) if bad else (d.min(), d.max())
            else:
                want_d = (np.inf, -np.inf)
        U = a[:, 1:3]
        U_num = U[~np.isnan(U)]  # the voltage extremes skip NaN (flagged as not finite instead)
        want = (*want_d, bool(np.isfinite(U).all()), bool(np.isfinite(a[:, 3:5]).all()),
                True if F is None else bool(np.isfinite(F).all()),
                U_num.min() if U_num.size else np.inf, U_num.max() if U_num.size else -np.inf)
        np.testing.assert_array_equal(np.array(got, dtype=float), np.array(want, dtype=float), err_msg=str(trial))


def test_buffer_pool_reuses_only_free_buffers():
    """A buffer comes back from the pool only when no view of it is alive anywhere."""
    pool = logs.BufferPool(3)
    a = pool.get(10)
    assert a.shape == (10, 3)
    view = a[2:5, 1]  # a chunk handed on (queue, writer thread, caller)
    del a
    b = pool.get(10)
    assert not np.shares_memory(b, view)  # the first one is still in use
    del view
    c = pool.get(8)
    assert c.shape[0] >= 8 and (np.shares_memory(c, b) is False)  # the first one again, free now
    del b, c
    big = pool.get(50, 64)  # the free buffers are too small: one of them is dropped, a new one made
    assert big.shape == (64, 3)
    assert len(pool._bufs) <= 2
    flags = logs.BufferPool(0, np.uint8).get(5)
    assert flags.shape == (5,) and flags.dtype == np.uint8


def _long_rows(n=40_000, k=4, seed=6):
    rng = np.random.default_rng(seed)
    return np.column_stack([np.arange(n) * 5e-5, rng.standard_normal((n, k)), np.ones(n)])


def _write_in_blocks(path, rows, block=3000):
    with logs.EstimateWriter(str(path), rows.shape[1] - 6) as w:
        for s in range(0, len(rows), block):
            w.write_rows(rows[s:s + block])
    return w


def test_write_behind_long_output_is_intact_and_errors_name_the_file(tmp_path, monkeypatch):
    """With direct I/O unavailable (the page-cache path): an output longer than the write-behind threshold
    (handed to the disk and dropped from the page cache as it goes) reads back byte for byte; a failing
    sync_file_range is a LogError naming the file, and no output is left."""
    monkeypatch.setattr(direct_io, "supported", lambda: False)
    monkeypatch.setattr(direct_io.WriteBehind, "START", 1 << 20)
    monkeypatch.setattr(direct_io.WriteBehind, "STEP", 1 << 18)
    monkeypatch.setattr(direct_io.WriteBehind, "KEEP", 1 << 19)
    rows = _long_rows()
    out = tmp_path / "big.npy"
    w = _write_in_blocks(out, rows)
    assert isinstance(w._out, direct_io.WriteBehind)
    if direct_io.sync_file_range() is not None:
        assert w._out.dropped > 0  # the write-behind did run
    np.testing.assert_array_equal(np.load(out), rows)
    csv_out = tmp_path / "big.csv"
    _write_in_blocks(csv_out, rows)
    assert csv_out.read_bytes().count(b"\n") == len(rows) + 1
    if direct_io.sync_file_range() is None:
        pytest.skip("no sync_file_range here (not Linux): the write-behind is off")
    monkeypatch.setattr(direct_io, "sync_file_range", lambda: (lambda fd, a, b, c: -1))
    bad = tmp_path / "bad.npy"
    with pytest.raises(LogError, match=r"bad\.npy: cannot write"):
        _write_in_blocks(bad, rows)
    assert not bad.exists() and not [p for p in os.listdir(tmp_path) if p.startswith(".bad")]


needs_direct = pytest.mark.skipif(not direct_io.supported(), reason="direct I/O (O_DIRECT, os.pwrite) is Linux only")


@needs_direct
@pytest.mark.parametrize("n", [1, 1000, 40_000, 40_001])
def test_direct_writer_output_is_the_page_cache_output(tmp_path, monkeypatch, n):
    """The direct-I/O writer (staging buffers shrunk to 64 KB so that a test output spans many, with an
    unaligned tail) writes the same bytes as the page-cache path, for npy and CSV, lengths from less than
    one buffer to many buffers plus a partial one."""
    rows = _long_rows(n, k=12)
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 16 * 4096)
    for ext in ("npy", "csv"):
        direct = _write_in_blocks(tmp_path / f"d.{ext}", rows, block=2999)
        assert isinstance(direct._out, direct_io.DirectWriter)
        with monkeypatch.context() as m:
            m.setattr(direct_io, "supported", lambda: False)
            _write_in_blocks(tmp_path / f"c.{ext}", rows, block=2999)
        assert (tmp_path / f"d.{ext}").read_bytes() == (tmp_path / f"c.{ext}").read_bytes()
        size = (tmp_path / f"d.{ext}").stat().st_size
        assert direct._out.written == size  # every byte went through pwrite
        if size > 16 * 4096 and direct._out.direct_bytes == 0:
            pytest.skip("this file system refuses O_DIRECT: the writer fell back to the page cache (checked above)")
        if size > 16 * 4096:
            assert direct._out.direct_bytes >= size // (16 * 4096) * 16 * 4096 - 16 * 4096
    np.testing.assert_array_equal(np.load(tmp_path / "d.npy"), rows)


@needs_direct
def test_direct_writer_falls_back_when_direct_writes_are_refused(tmp_path, monkeypatch):
    """A file system that accepts the O_DIRECT flag but refuses the writes (EINVAL) gets the same bytes
    through the page cache, with the write-behind."""
    import fcntl

    rows = _long_rows(20_000)
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 8 * 4096)
    monkeypatch.setattr(direct_io.WriteBehind, "START", 1 << 18)
    monkeypatch.setattr(direct_io.WriteBehind, "STEP", 1 << 16)
    monkeypatch.setattr(direct_io.WriteBehind, "KEEP", 1 << 17)
    real = os.pwrite

    def pwrite(fd, data, offset):
        if fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_DIRECT:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", pwrite)
    w = _write_in_blocks(tmp_path / "f.npy", rows)
    assert w._out.direct_bytes == 0 and w._out.written == (tmp_path / "f.npy").stat().st_size
    if direct_io.sync_file_range() is not None:
        assert w._out._behind.dropped > 0
    np.testing.assert_array_equal(np.load(tmp_path / "f.npy"), rows)


@needs_direct
@pytest.mark.parametrize("fail_at", [0, 3, "last"])
def test_direct_writer_failure_names_the_file_and_leaves_nothing(tmp_path, monkeypatch, fail_at):
    """A write failing in the I/O thread (disk full at the first, a middle, or the final write) is a LogError
    naming the file, raised by a later write or at the end; no output and no temporary file is left."""
    rows = _long_rows(30_000)
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 8 * 4096)
    real, calls = os.pwrite, [0]
    if fail_at == "last":  # count the writes of a good run first
        monkeypatch.setattr(os, "pwrite", lambda fd, data, offset: (calls.__setitem__(0, calls[0] + 1),
                                                                    real(fd, data, offset))[1])
        _write_in_blocks(tmp_path / "count.csv", rows)
        os.unlink(tmp_path / "count.csv")
        fail_at, calls[0] = calls[0] - 1, 0
        assert fail_at > 3

    def pwrite(fd, data, offset):
        calls[0] += 1
        if calls[0] > fail_at:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", pwrite)
    bad = tmp_path / "full.csv"
    with pytest.raises(LogError, match=r"full\.csv: cannot write: No space left on device"):
        _write_in_blocks(bad, rows)
    assert not bad.exists() and os.listdir(tmp_path) == []


@needs_direct
def test_direct_writer_unexpected_failure_is_a_log_error_not_a_hang(tmp_path, monkeypatch):
    """Any exception in the I/O thread (not only an OSError) returns its buffer and comes out as a LogError
    naming the file, instead of leaving the writer waiting for a buffer."""
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 8 * 4096)

    def pwrite(fd, data, offset):
        raise RuntimeError("boom")

    monkeypatch.setattr(os, "pwrite", pwrite)
    with pytest.raises(LogError, match=r"odd\.npy: cannot write: RuntimeError: boom"):
        _write_in_blocks(tmp_path / "odd.npy", _long_rows(30_000))
    assert os.listdir(tmp_path) == []


@needs_direct
def test_direct_writer_abort_leaves_nothing_and_stops_its_threads(tmp_path, monkeypatch):
    """An exception (here a KeyboardInterrupt) while the I/O threads hold pending writes: nothing is left,
    the file is not written further, and the I/O threads end."""
    import threading

    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 8 * 4096)
    rows = _long_rows(30_000)
    before = {t.ident for t in threading.enumerate()}
    with pytest.raises(KeyboardInterrupt):
        with logs.EstimateWriter(str(tmp_path / "cut.csv"), 0) as w:
            w.write_rows(rows)
            assert w._out._started  # buffers were handed to the I/O threads
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []
    assert not [t for t in threading.enumerate() if t.ident not in before and t.name.startswith("piezo_uio-io")]


@needs_direct
@pytest.mark.parametrize("k", [0, 12])
def test_rows_computed_in_place_are_the_written_rows(tmp_path, monkeypatch, k):
    """Rows filled straight into the staging buffers (rows_room / commit_rows, 64 KB buffers so that the
    rooms end short of a buffer's end and rows carry over), mixed with write_rows, give the file write_rows
    alone gives; a room never holds more than asked, and reserving and committing are checked."""
    rows = _long_rows(9_001, k=k + 4)  # t, F_hat, delta_hat, k states, valid
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 16 * 4096)
    want = tmp_path / "want.npy"
    _write_in_blocks(want, rows, block=777)
    got = tmp_path / "got.npy"
    sizes = []
    with logs.EstimateWriter(str(got), k) as w:
        assert w.in_place
        s, i = 0, 0
        while s < len(rows):
            n = min(len(rows) - s, [1, 500, 3000, 7][i % 4])
            if i % 5 == 4:
                w.write_rows(rows[s:s + n])  # the copying path in between
                s += n
            else:
                room = w.rows_room(n)
                m = room.shape[0]
                assert 1 <= m <= n and room.flags.c_contiguous and room.flags.writeable
                room[:] = rows[s:s + m]
                sizes.append(m)
                del room
                w.commit_rows(m)
                s += m
            i += 1
        with pytest.raises(ValueError, match="commit"):
            w._out.commit(direct_io.DirectWriter.BUFFER + 1)
        mv, m = w._out.reserve(8 * rows.shape[1], 3)
        mv.release()
        with pytest.raises(ValueError, match="room reserved is"):
            w._out.commit(8 * rows.shape[1] * (m + 1))  # more than the room: refused, nothing appended
        w._out.commit(0)
        with pytest.raises(ValueError, match="room reserved is 0 B"):
            w._out.commit(8)  # a room is committed once
        with pytest.raises(ValueError, match="reserve"):
            w._out.reserve(direct_io.DirectWriter.BUFFER, 1)
    assert got.read_bytes() == want.read_bytes()
    assert any(m < n for m, n in zip(sizes, [1, 500, 3000, 7] * len(sizes)))  # some rooms were short
    with logs.EstimateWriter(str(tmp_path / "t.csv"), k) as w:
        assert not w.in_place  # text is formatted, not computed in place
        with pytest.raises(RuntimeError, match="in place"):
            w.rows_room(10)


@needs_direct
def test_failure_while_a_room_is_filled_leaves_nothing(tmp_path, observer, monkeypatch):
    """An exception while the observer fills a room of the staging buffer (its view still alive in the
    traceback): the error comes out as it is, no output or temporary file is left."""
    rng = np.random.default_rng(7)
    t, U, delta, F = _log(rng, 50_000, gaps=False)
    np.save(tmp_path / "log.npy", np.column_stack([t, U, delta, F]))
    real, calls = Estimator.run_rows, [0]

    def run_rows(self, *a, **kw):
        calls[0] += 1
        if calls[0] == 3:
            kw["out"][:] = 1.0
            raise RuntimeError("observer failed")
        return real(self, *a, **kw)

    monkeypatch.setattr(Estimator, "run_rows", run_rows)
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 16 * 4096)
    with pytest.raises(RuntimeError, match="observer failed"):
        estimate_log(observer, str(tmp_path / "log.npy"), str(tmp_path / "out.npy"), quiet=True, chunk_size=4096)
    assert sorted(os.listdir(tmp_path)) == ["log.npy"]


def test_npy_output_with_plot_and_summary_in_parts(tmp_path, observer, monkeypatch):
    """The binary output's rows computed in parts (small staging buffers): the summary's error sums and the
    plot's decimated series are those of the CSV run over the same log."""
    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 16 * 4096)
    rng = np.random.default_rng(8)
    t, U, delta, F = _log(rng, 30_000)
    np.save(tmp_path / "log.npy", np.column_stack([t, U, delta, F]))
    seen = []
    import piezo_uio.plots as plots

    monkeypatch.setattr(plots, "save_estimate_plot", lambda path, *arrays, **kw: seen.append(arrays))
    a = estimate_log(observer, str(tmp_path / "log.npy"), str(tmp_path / "a.npy"), plot=str(tmp_path / "a.png"),
                     quiet=True, chunk_size=5000)
    monkeypatch.setattr(direct_io, "supported", lambda: False)  # the copying path (page-cache writer)
    b = estimate_log(observer, str(tmp_path / "log.npy"), str(tmp_path / "b.npy"), plot=str(tmp_path / "b.png"),
                     quiet=True, chunk_size=5000)
    assert (tmp_path / "a.npy").read_bytes() == (tmp_path / "b.npy").read_bytes()
    _same_errors(a["errors"], b["errors"])
    assert a["samples"] == b["samples"] == 30_000 and a["invalid_samples"] == b["invalid_samples"] > 0
    for x, y in zip(seen[0], seen[1]):
        np.testing.assert_array_equal(x, y)


@needs_direct
def test_direct_writes_refused_while_both_io_threads_write(tmp_path, monkeypatch):
    """Both I/O threads get EINVAL at about the same time (the refusal comes while the other one is switching
    the file back to the page cache): every write ends up through the cache, counted so, and the bytes are
    right. The refusal is slowed down to widen that window; 20 outputs of 120+ small writes each."""
    import fcntl
    import time

    monkeypatch.setattr(direct_io.DirectWriter, "BUFFER", 2 * 4096)
    real = os.pwrite

    def pwrite(fd, data, offset):
        time.sleep(0.001)  # between the writer's look at its flag and the write: the other thread may switch
        if fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_DIRECT:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real(fd, data, offset)

    monkeypatch.setattr(os, "pwrite", pwrite)
    rows = _long_rows(3_000)
    for i in range(20):
        w = _write_in_blocks(tmp_path / f"r{i}.npy", rows, block=50)
        assert w._out.direct_bytes == 0 and w._out.written == (tmp_path / f"r{i}.npy").stat().st_size
        np.testing.assert_array_equal(np.load(tmp_path / f"r{i}.npy"), rows)
