"""Fuzzing of the log readers of piezo_uio.logs (hypothesis): no input crashes the readers, and valid logs round-trip."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from piezo_uio.errors import LogError
from piezo_uio.logs import LogChunk, LogReader, csv_reader, open_log, write_log_csv, write_npy
from sizes import n_examples

# examples per property: 20 in the quick run, 200 under pytest --full; LOGIO_FUZZ_EXAMPLES=2000 for a
# longer run
N_EXAMPLES = n_examples(full=200, quick=20)
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                             HealthCheck.too_slow])

VALID = (b"# a log\nt,Uy,Uz,y,z,Fy\n0,1.5,-2,0.25,1e-3,0\n0.001,1.5,nan,0.25,,0\n"
         b"# mid\n0.002,11,-2,0.25,1e-3,\n0.003,1.5,-2,inf,1e-3,3\n0.004,1.5,-2,0.25,1e-3,4\n")


@pytest.fixture(scope="module")
def fuzzdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def outcome(path, **kw):
    """('ok', arrays...) or ('error', message): anything else (another exception) fails the test."""
    try:
        r = LogReader(path, **kw)
        ch = r.read_all()
    except LogError as exc:
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg
        return ("error", msg)
    return ("ok", ch.t.tobytes(), ch.U.tobytes(), ch.delta.tobytes(),
            None if ch.F is None else ch.F.tobytes(), None if ch.lines is None else ch.lines.tobytes())


def check_all_chunkings(path):
    results = {outcome(path, chunk_size=cs, _block_bytes=bb) for cs, bb in ((10**6, None), (1, 1), (2, 7), (3, 23))}
    assert len(results) == 1, results  # the same data or the same error whatever the chunking


@SETTINGS
@given(data=st.binary(max_size=400), ext=st.sampled_from([".csv", ".mat", ".npy", ".dat", ".bin"]))
def test_random_bytes_only_log_errors(fuzzdir, data, ext):
    p = fuzzdir / f"rand{ext}"
    p.write_bytes(data)
    outcome(p)


@SETTINGS
@given(data=st.binary(max_size=300))
def test_random_bytes_after_magic_only_log_errors(fuzzdir, data):
    for magic, ext in ((b"\x93NUMPY\x01\x00", ".npy"), (b"MATLAB 5.0 MAT-file".ljust(116) + b"\0" * 12, ".mat"),
                       (b"t,Uy,Uz,y,z\n", ".csv")):
        p = fuzzdir / f"magic{ext}"
        p.write_bytes(magic + data)
        outcome(p)


ALPHABET = b"0123456789.,,,\n\n#\"\r -+eEnaifNIty\t;x\x00\xff"


@st.composite
def mutated(draw):
    data = bytearray(VALID)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        pos = draw(st.integers(0, len(data)))
        if op == "insert":
            data[pos:pos] = bytes([draw(st.sampled_from(ALPHABET))])
        elif op == "delete" and pos < len(data):
            del data[pos:pos + draw(st.integers(1, 4))]
        elif pos < len(data):
            data[pos] = draw(st.sampled_from(ALPHABET))
    return bytes(data)


@SETTINGS
@given(data=mutated())
def test_mutated_csv_only_log_errors_and_chunking_does_not_matter(fuzzdir, data):
    p = fuzzdir / "mut.csv"
    p.write_bytes(data)
    check_all_chunkings(p)


CELL = st.text(alphabet="0123456789.eE+-infatyINFATYx() \t_", max_size=10)


@settings(max_examples=max(400, N_EXAMPLES), deadline=None)
@given(cell=CELL)
def test_cell_grammar_matches_the_fast_parser(cell):
    """The slow path's numeric-cell grammar is the fast parser's (pyarrow), so results never differ."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    fast: float | None
    try:
        table = pacsv.read_csv(
            pa.py_buffer(("a,b\n" + cell + ",0\n").encode()),
            parse_options=pacsv.ParseOptions(quote_char=False),
            convert_options=pacsv.ConvertOptions(column_types={"a": pa.float64(), "b": pa.float64()},
                                                 null_values=[""], strings_can_be_null=False),
        )
        value = table.column("a")[0].as_py()
        fast = math.nan if value is None else value
    except pa.ArrowInvalid:
        fast = None
    slow = csv_reader._cell_value(cell)
    if fast is None or slow is None:
        assert fast is None and slow is None, (cell, fast, slow)
    else:
        assert (math.isnan(fast) and math.isnan(slow)) or fast == slow, (cell, fast, slow)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def logs(draw):
    n = draw(st.integers(2, 40))
    ts = draw(st.sampled_from([5e-5, 1e-3, 0.1, 1.0]))
    t0 = draw(st.sampled_from([0.0, -3.0, 12345.678]))
    t = t0 + np.arange(n) * ts
    force = draw(st.booleans())
    column = st.lists(st.one_of(finite, any_float), min_size=n, max_size=n)
    cols = [np.array(draw(column)) for _ in range(6 if force else 4)]
    F = np.c_[cols[4], cols[5]] if force else None
    return LogChunk(t=t, U=np.c_[cols[0], cols[1]], delta=np.c_[cols[2], cols[3]], F=F, first_row=0)


def same(a, b):
    """Bit-identical, except that every NaN is the same NaN (text has one 'nan')."""
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and \
        np.array_equal(np.signbit(a[~np.isnan(a)]), np.signbit(b[~np.isnan(b)]))


@SETTINGS
@given(log=logs())
def test_valid_logs_round_trip_csv_and_npy(fuzzdir, log):
    pc, pn = fuzzdir / "rt.csv", fuzzdir / "rt.npy"
    write_log_csv(pc, log)
    write_npy(pn, log)
    for p in (pc, pn):
        with open_log(p, chunk_size=7) as r:
            back = r.read_all()
        assert same(back.t, log.t) and same(back.U, log.U) and same(back.delta, log.delta) and same(back.F, log.F)
        assert r.stats.n_invalid == int((~log.valid).sum())
    check_all_chunkings(pc)


@SETTINGS
@given(log=logs(), seed=st.integers(0, 2**32 - 1))
def test_mutated_npy_and_mat_only_log_errors(fuzzdir, log, seed):
    import scipy.io

    rng = np.random.default_rng(seed)
    pn, pm = fuzzdir / "m.npy", fuzzdir / "m.mat"
    write_npy(pn, log)
    scipy.io.savemat(pm, {"t": log.t, "Uy": log.U[:, 0], "Uz": log.U[:, 1], "y": log.delta[:, 0],
                          "z": log.delta[:, 1]})
    for p in (pn, pm):
        data = bytearray(p.read_bytes())
        for _ in range(int(rng.integers(1, 8))):
            data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        if rng.random() < 0.3:
            data = data[: int(rng.integers(0, len(data)))]
        p.write_bytes(bytes(data))
        outcome(p)
    assume(os.path.exists(pn))
