"""The compiled CSV block parser (``_core.parse_csv_block``) against the slow path of piezo_uio.logs.csv_reader.

Tolerance everywhere: none. The compiled parser must give the slow path's numbers bit for bit (Python's
``float()`` of the cell text is correctly rounded, and so must be the parser), so values are compared as
their 64-bit patterns; only NaN is compared by position (text has one NaN: the slow path gives math.nan
whatever the sign or payload written). Where the parser refuses a block it must say so (None), never
guess: the caller then takes pyarrow, then the slow path.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from piezo_uio import _core, logs
from piezo_uio.errors import LogError
from piezo_uio.logs import csv_reader, schema
from piezo_uio.logs.blocks import PendingError
from sizes import n_examples

# examples per property: 20 in the quick run, 200 under pytest --full; LOGIO_FUZZ_EXAMPLES=2000 for a
# longer run
N_EXAMPLES = n_examples(full=200, quick=20)
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                             HealthCheck.too_slow])
ALL = schema.ALL_COLUMNS
parse_csv_block = _core.parse_csv_block


@pytest.fixture(scope="module")
def hdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cparser")


def source(directory, fields, delimiter=",", columns=None) -> csv_reader.CsvSource:
    """A _CsvSource whose header is ``fields`` (it has read the header; its file is closed again)."""
    p = directory / "header.csv"
    p.write_bytes((delimiter.join(fields) + "\n").encode())
    src = csv_reader.CsvSource(str(p), logs.parse_column_map(columns), 1 << 16)
    src.f.close()
    return src


def compiled(src, block: bytes, threads: int = 2, pad: bool = True):
    """parse_csv_block on ``block``, inside a larger buffer (bytes before lo and after end, digits right
    after end, which must not be read as part of the last number)."""
    if not pad:
        return parse_csv_block(bytearray(block), 0, len(block), src.col_fields, src.n_fields, src.delimiter, threads)
    buf = bytearray(b"0,1,2\n" + block + b"123456789e5\n")
    return parse_csv_block(buf, 6, 6 + len(block), src.col_fields, src.n_fields, src.delimiter, threads)


def slow(src, block: bytes) -> np.ndarray | None:
    """The slow path's rows as (n, 7) [t, Uy, Uz, y, z, Fy, Fz] (NaN where a column is absent), or None
    when it reports an error."""
    try:
        raw = src._parse_slow(block, 1)
    except PendingError:
        return None
    F = raw.F if raw.F is not None else np.full((len(raw), 2), np.nan)
    return np.column_stack([raw.t, raw.U, raw.delta, F])


def assert_same(a: np.ndarray, b: np.ndarray) -> None:
    """Bit-identical; NaN compared by position only (see the module docstring)."""
    assert a.shape == b.shape and a.dtype == np.float64 and b.dtype == np.float64
    na, nb = np.isnan(a), np.isnan(b)
    assert np.array_equal(na, nb)
    bad = a.view(np.uint64)[~na] != b.view(np.uint64)[~nb]
    assert not bad.any(), (a[~na][bad][:5], b[~nb][bad][:5])


# ------------------------------------------------------------------------------------ generated blocks
ASCII_NUM = re.compile(csv_reader._NUM_RE.pattern.replace(r"\d", "[0-9]"), re.ASCII)  # \d is Unicode in Python
SPECIAL = ["inf", "-inf", "+inf", "Inf", "INF", "infinity", "-Infinity", "+INFINITY", "nan", "NaN", "-nan", "+NAN",
           "nan(123)", "NaN(abc_XYZ_09)", "nan()", "-nan(x)"]
floats = st.one_of(
    st.floats(width=64, allow_nan=False, allow_infinity=False),
    st.floats(-1e4, 1e4),
    st.floats(0, 1e-300),  # subnormals and around
    st.integers(-10**20, 10**20).map(float),
    st.sampled_from([0.0, -0.0, 0.1, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 9007199254740993.0]),
)


@st.composite
def number_text(draw) -> str:
    """A cell the slow path reads as a number: many spellings of random floats, or any text of the grammar."""
    kind = draw(st.sampled_from(["repr", "%.17g", "%e", "%.3E", "fixed", "int", "regex", "special"]))
    if kind == "special":
        return draw(st.sampled_from(SPECIAL))
    if kind == "regex":  # e.g. "+.992998381892002169E36877204160", "00.000e-0000", long digit strings
        return draw(st.from_regex(ASCII_NUM, fullmatch=True))
    x = draw(floats)
    if kind == "repr":
        s = repr(x)
    elif kind == "fixed":
        s = "%.*f" % (draw(st.integers(0, 25)), x)  # up to 300+ digits for large x
    elif kind == "int":
        s = str(int(x))
    else:
        s = kind % x
    if draw(st.booleans()):
        s = s.upper() if draw(st.booleans()) else s.replace("e+0", "e+")  # 1E5; exponents with fewer zeros
    if s.startswith("0.") and draw(st.booleans()):
        s = s[1:]  # .5
    elif s.startswith("-0.") and draw(st.booleans()):
        s = "-" + s[2:]  # -.5
    if s.lstrip("-").isdigit() and draw(st.booleans()):
        s += "."  # 5.
    if not s.startswith("-") and draw(st.booleans()):
        s = "+" + s
    return s


@st.composite
def cell(draw, delimiter: str, wanted: bool, first: bool, t: bool) -> str:
    """A cell of a simple block: a number (possibly padded) or empty for a wanted field (t never empty),
    anything without the delimiter, a quote or a line break for the other fields."""
    if not wanted:
        junk = draw(st.text(alphabet=st.characters(blacklist_characters=delimiter + '"\r\n', max_codepoint=0x2FF),
                            max_size=8))
        return "x" + junk if first and junk.startswith("#") else junk  # a '#' first makes a comment line
    if not t and draw(st.integers(0, 9)) == 0:
        return ""
    pads = " " if delimiter == "\t" else " \t"
    left, right = draw(st.text(alphabet=pads, max_size=2)), draw(st.text(alphabet=pads, max_size=2))
    return left + draw(number_text()) + right


@st.composite
def blocks(draw, max_rows: int = 30):
    """(fields of the header, delimiter, block bytes): canonical columns in any order, optional force
    columns, unwanted extra columns, delimiter , ; or tab, LF or CRLF line ends."""
    delimiter = draw(st.sampled_from([",", ";", "\t"]))
    force = draw(st.sampled_from([(), ("Fy",), ("Fz",), ("Fy", "Fz")]))
    extra = [f"x{i}" for i in range(draw(st.integers(0, 3)))]
    fields = draw(st.permutations(list(logs.REQUIRED) + list(force) + extra))
    eol = draw(st.sampled_from(["\n", "\r\n", "mixed"]))
    lines = []
    for _ in range(draw(st.integers(1, max_rows))):
        cells = [draw(cell(delimiter, f in ALL, i == 0, f == "t")) for i, f in enumerate(fields)]
        end = eol if eol != "mixed" else draw(st.sampled_from(["\n", "\r\n"]))
        lines.append(delimiter.join(cells) + end)
    return fields, delimiter, "".join(lines).encode("utf-8")


@SETTINGS
@given(case=blocks())
def test_generated_blocks_match_the_slow_path_bit_for_bit(hdir, case):
    fields, delimiter, block = case
    src = source(hdir, fields, delimiter)
    want = slow(src, block)
    assert want is not None and want.shape[0] == block.count(b"\n")
    for threads in (1, 2):
        got = compiled(src, block, threads)
        assert got is not None, block
        assert_same(got, want)
    assert_same(compiled(src, block, pad=False), want)


@settings(max_examples=max(400, N_EXAMPLES), deadline=None)
@given(text=st.one_of(number_text(), st.text(alphabet="0123456789.eE+-infatyINFATYx()_ \t\x00\x0b", max_size=12),
                      st.text(max_size=6)))
def test_any_cell_matches_the_slow_path_grammar(hdir, text):
    """One wanted cell: the compiled parser accepts an ASCII cell exactly when the slow path does (and
    gives its number); a non-ASCII cell is always refused (the slow path's \\d also takes other digits)."""
    src = source(hdir, list(logs.REQUIRED))
    block = ("0," + text + ",0,0,0\n").encode("utf-8")
    want = slow(src, block)
    got = compiled(src, block)
    if got is not None:
        assert want is not None
        assert_same(got, want)
    if not text.isascii():
        assert got is None
    elif not any(c in text for c in ',"\r\n'):  # (these change the fields or the lines)
        assert (got is None) == (want is None), (text, got, want)


# ------------------------------------------------------------------------------------- long blocks, threads
def long_block(n: int, seed: int) -> bytes:
    """n rows of 7 numbers in assorted spellings (some empty, some special), LF and CRLF."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 7)) * 10.0 ** rng.integers(-12, 12, (n, 7))
    forms = ["repr", "%.17g", "%.9g", "%e", "%.4f", " %+.6g\t"]
    lines = []
    for k in range(n):
        cells = [repr(k * 5e-5)]
        for j in range(1, 7):
            form = forms[(k + j) % len(forms)]
            cells.append(repr(float(x[k, j])) if form == "repr" else form % x[k, j])
        if k % 97 == 0:
            cells[3] = ""
        if k % 89 == 0:
            cells[4] = ["nan", "-inf", "INFINITY", "1e999", "-1e-999", ".5", "5."][k % 7]
        lines.append(",".join(cells) + ("\r\n" if k % 2 else "\n"))
    return "".join(lines).encode()


def test_long_block_in_parts_matches_the_slow_path(hdir):
    src = source(hdir, list(ALL))
    block = long_block(60_000, 1)  # a few MB: parsed in parts by up to 7 threads
    want = slow(src, block)
    assert want is not None
    for threads in (1, 2, 3, 7):
        assert_same(compiled(src, block, threads), want)


@pytest.mark.parametrize("where", ["first", "middle", "last"])
def test_long_block_with_one_bad_cell_is_refused_by_every_part(hdir, where):
    src = source(hdir, list(ALL))
    lines = long_block(40_000, 2).split(b"\n")[:-1]
    k = {"first": 0, "middle": len(lines) // 2 + 3, "last": len(lines) - 1}[where]
    cells = lines[k].split(b",")
    cells[2] = b"1.2.3"
    lines[k] = b",".join(cells)
    block = b"\n".join(lines) + b"\n"
    for threads in (1, 2, 3):
        assert compiled(src, block, threads) is None


# ------------------------------------------------------------------------------------------- refusals
NOT_SIMPLE = {
    "blank line": b"0,1,2,3,4,x\n\n1,1,2,3,4,x\n",
    "blank CRLF line": b"0,1,2,3,4,x\r\n\r\n1,1,2,3,4,x\r\n",
    "comment": b"0,1,2,3,4,x\n# note\n1,1,2,3,4,x\n",
    "quote in a wanted cell": b'0,"1",2,3,4,x\n',
    "quote in an unwanted cell": b'0,1,2,3,4,"x"\n',
    "1.2.3": b"0,1.2.3,2,3,4,x\n",
    "0x10": b"0,0x10,2,3,4,x\n",
    "1_000": b"0,1_000,2,3,4,x\n",
    "nan(": b"0,nan(,2,3,4,x\n",
    "nan(a b)": b"0,nan(a b),2,3,4,x\n",
    "nan-": b"0,nan-,2,3,4,x\n",
    "infinit": b"0,infinit,2,3,4,x\n",
    "1e": b"0,1e,2,3,4,x\n",
    "1e+": b"0,1e+,2,3,4,x\n",
    "e5": b"0,e5,2,3,4,x\n",
    "point": b"0,.,2,3,4,x\n",
    "sign": b"0,-,2,3,4,x\n",
    "two signs": b"0,+-1,2,3,4,x\n",
    "inner space": b"0,1 2,2,3,4,x\n",
    "sign space": b"0,- 1,2,3,4,x\n",
    "blank cell": b"0,  ,2,3,4,x\n",
    "empty t": b",1,2,3,4,x\n",
    "blank t": b" ,1,2,3,4,x\n",
    "short row": b"0,1,2,3,4\n",
    "long row": b"0,1,2,3,4,x,y\n",
    "bare CR mid-line": b"0,1\r,2,3,4,x\n",
    "bare CR line break": b"0,1,2,3,4,x\r1,1,2,3,4,x\n",
    "CR CR LF": b"0,1,2,3,4,x\r\r\n",
    "not whole lines": b"0,1,2,3,4,x\n1,1,2,3,4,x",
    "non-ASCII digit": "0,\u0661,2,3,4,x\n".encode(),
    "fullwidth digit": "0,\uff11,2,3,4,x\n".encode(),
    "non-ASCII letter": "0,1\u00e9,2,3,4,x\n".encode(),
    "invalid UTF-8": b"0,1\xff,2,3,4,x\n",
    "NUL": b"0,1\x00,2,3,4,x\n",
    "underscore exponent": b"0,1e1_0,2,3,4,x\n",
    "hex float": b"0,0x1p3,2,3,4,x\n",
}


@pytest.mark.parametrize("name", sorted(NOT_SIMPLE))
def test_blocks_not_in_the_simple_form_are_refused(hdir, name):
    src = source(hdir, list(logs.REQUIRED) + ["x"])
    for threads in (1, 2):
        assert compiled(src, NOT_SIMPLE[name], threads) is None
        assert compiled(src, NOT_SIMPLE[name], threads, pad=False) is None


def test_unwanted_cells_are_only_counted(hdir):
    src = source(hdir, ["x"] + list(logs.REQUIRED) + ["y2"])
    junk = ["1.2.3", "\x00", "\u00e9", "#", " ", "", "nan(", "0x10", "\t", "\ufeff"]
    block = "".join(f"{j},{k},1.5,-2,.5,5.,{j}\n" for k, j in enumerate(junk)).replace("\n#,", "\nx#,")
    block = block.replace(",\t\n", ",\t\r\n")
    got = compiled(src, block.encode())
    assert got is not None
    assert_same(got, slow(src, block.encode()))


def test_column_mapping_reading_one_field_twice(hdir):
    # issue 13: a mapping that reads one file column in two roles (Uy=y: the file's y as Uy and as y) is
    # refused by the reader, naming the column
    with pytest.raises(LogError, match="'y' would be read as both"):
        source(hdir, list(logs.REQUIRED), columns={"Uy": "y"})
    # the compiled parser itself still fills two outputs from one field with the slow path's numbers
    src = source(hdir, list(logs.REQUIRED))
    src.col_fields = [0, 3, 2, 3, 4, -1, -1]
    block = b"0,9,1,2.5,3\n1,9,1,-7,3\n"
    got = compiled(src, block)
    assert list(got[:, 1]) == [2.5, -7.0] and list(got[:, 3]) == [2.5, -7.0]


def test_semicolon_and_tab_delimiters(hdir):
    for d in (";", "\t"):
        src = source(hdir, list(ALL), d)
        block = d.join(["0", " 1,5", "2", "3", "4", "5", "6"]).encode() + b"\n"
        assert compiled(src, block) is None  # "1,5" is not a number in a ';' or tab file
        block = d.join(["0", " 1.5 ", "2", "", "4", "5", "6"]).encode() + b"\r\n"
        assert_same(compiled(src, block), slow(src, block))


def test_empty_range_and_bad_arguments(hdir):
    ba = bytearray(b"0,1,2,3,4\n")
    col = [0, 1, 2, 3, 4, -1, -1]
    assert parse_csv_block(ba, 3, 3, col, 5, ",").shape == (0, 7)
    assert parse_csv_block(bytes(ba), 0, len(ba), col, 5, ",").shape == (1, 7)  # any bytes-like object
    assert parse_csv_block(memoryview(ba), 0, len(ba), col, 5, ",").shape == (1, 7)
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 11, col, 5, ",")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 5, 4, col, 5, ",")
    with pytest.raises(ValueError):
        parse_csv_block(ba, -1, 4, col, 5, ",")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 10, col[:5], 5, ",")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 10, [0, 1, 2, 3, 5, -1, -1], 5, ",")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 10, col, 5, ",,")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 10, col, 5, "1")
    with pytest.raises(ValueError):
        parse_csv_block(ba, 0, 10, col, 5, ",", 0)
    with pytest.raises(TypeError):
        parse_csv_block("0,1,2,3,4\n", 0, 10, col, 5, ",")
    assert parse_csv_block(ba, 0, 10, [-1, 1, 2, 3, 4, -1, -1], 5, ",") is None  # no t column


# ------------------------------------------------------------------------------------------ end to end
def mixed_log(n: int, comments: bool) -> str:
    """A CSV log (';', an unwanted column, CRLF, odd spellings, empty and NaN cells); with ``comments``, a
    comment and a blank line in the middle (their blocks take the slow path)."""
    out = ["# a log", "t;Uy;x;Uz;y;z;Fz"]
    for k in range(n):
        u = 0.5 * np.sin(k / 50.0)
        cells = [repr(k * 1e-3), "%.9g" % u, "junk" if k % 3 else "", "%+.17g" % (-u), "%e" % (u / 3),
                 "" if k % 101 == 5 else " %.6f " % (u * 7), ["nan", ".5", "5.", "1E-3"][k % 4]]
        out.append(";".join(cells) + ("\r" if k % 7 == 0 else ""))
        if comments and k == 2100:
            out.append("# mid-log comment")
        if comments and k == 3700:
            out.append("")
    return "\n".join(out) + "\n"


def read_everything(path, compiled_on: bool, monkeypatch, **kw):
    """(("ok", chunk, info, stats, warnings) or ("error", message), blocks the compiled parser took)."""
    calls = {"arrays": 0}
    real = csv_reader._compiled_csv_parser()
    assert real is not None

    def counting(*args):
        a = real(*args)
        calls["arrays"] += a is not None
        return a

    monkeypatch.setattr(csv_reader, "_compiled_csv_parser", (lambda: counting) if compiled_on else (lambda: None))
    try:
        with logs.LogReader(path, **kw) as r:
            ch = r.read_all()
            result = ("ok", ch, r.info, r.stats, r.warnings)
    except LogError as exc:
        result = ("error", str(exc))
    finally:
        monkeypatch.undo()
    return result, calls["arrays"]


@pytest.mark.parametrize("comments", [False, True])
@pytest.mark.parametrize("kw", [{}, {"chunk_size": 1000}, {"chunk_size": 333, "_block_bytes": 4096}])
def test_read_log_is_the_same_with_and_without_the_compiled_parser(tmp_path, monkeypatch, kw, comments):
    p = tmp_path / "mixed.csv"
    p.write_text(mixed_log(20_000, comments))  # 1.4 MB: one block by default, parsed in two parts
    (ok, with_c, info_c, stats_c, warn_c), used = read_everything(p, True, monkeypatch, **kw)
    (ok2, without, info_p, stats_p, warn_p), _ = read_everything(p, False, monkeypatch, **kw)
    assert ok == ok2 == "ok"
    assert used > 0 or (comments and not kw)  # (by default, the whole file is one block with a comment)
    for a, b in ((with_c.t, without.t), (with_c.U, without.U), (with_c.delta, without.delta), (with_c.F, without.F)):
        assert a.flags.c_contiguous and b.flags.c_contiguous
        assert_same(a, b)
    assert np.array_equal(with_c.lines, without.lines)
    assert info_c == info_p and stats_c == stats_p and warn_c == warn_p


@pytest.mark.parametrize("bad", ["1.2.3", "", "0x10"])
def test_errors_are_the_same_with_and_without_the_compiled_parser(tmp_path, monkeypatch, bad):
    text = mixed_log(3000, False).split("\n")
    cells = text[2500].split(";")
    cells[0 if bad == "" else 3] = bad  # an empty t, or a bad Uz
    text[2500] = ";".join(cells)
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(text))
    for kw in ({}, {"chunk_size": 100, "_block_bytes": 2048}):
        res_c, _ = read_everything(p, True, monkeypatch, **kw)
        res_p, _ = read_everything(p, False, monkeypatch, **kw)
        assert res_c[0] == "error" and res_c == res_p, (res_c, res_p)
        assert "line 2501" in res_c[1]
