"""The CSV log reader: streamed in byte blocks of whole lines, each parsed by the fastest parser that takes it.

Format (``.csv``, ``.txt``, ``.dat``, ``.tsv``, any of them ``.gz``-compressed; ``-`` is standard input):
one header row with the column names, then one row per sample. Lines whose first character is ``#`` are
comments, anywhere (also before the header); empty lines are skipped. The delimiter is ``,`` (``;`` or tab
when the header has no comma). Extra columns are ignored (their cells are not even checked). A numeric
cell is a decimal number (``1``, ``-2.5``, ``.5``, ``1e-3``; spaces and tabs around it allowed),
``nan``/``inf``/``infinity`` in any case with an optional sign, or empty (= NaN). Quoted cells are
accepted (one line per row).

Parsing: the file is read in byte blocks of whole lines (about ``chunk_size`` rows); a block without
``#`` or quotes is parsed by the compiled parser ``_core.parse_csv_block`` (two threads, the slow path's
grammar and Python's correctly rounded numbers), or, where it refuses the block, by pyarrow's
multithreaded CSV reader (correctly rounded); any other block, or one both refuse, is re-read line by
line with Python's csv module with the same number grammar, which finds the exact line and column of a
problem. pyarrow is optional: without it such blocks take the slow path (same results, about 20x slower).

Bounds (:mod:`piezo_uio.limits`, docs/robustness.md): a line longer than ``MAX_LINE_BYTES`` (1 MiB) is an
error naming the line (reading is linear in the file size whatever the content: NUL tails, CR-only line
ends, /dev/zero).
"""

from __future__ import annotations

import csv
import gzip
import math
import os
import re
import sys
from typing import IO, Any, Iterator, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.limits import MAX_LINE_BYTES
from piezo_uio.logs.blocks import BufferPool, PendingError, RawBlock, column_views, empty_block, os_error, shorten
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.schema import ALL_COLUMNS, REQUIRED
from piezo_uio.logs.units import split_unit, unit_factor

__all__ = ["CsvSource"]

# A numeric cell, as the fast parsers (the compiled one, pyarrow) accept it; the slow path uses the same
# grammar, so that the result never depends on which parser saw a line.
_NUM_RE = re.compile(  # ASCII digits only (re.ASCII: "\d" would match full-width and other Unicode digits)
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|(?i:inf|infinity)|(?i:nan)(?:\([A-Za-z0-9_]*\))?)",
    re.ASCII,
)


_UNIT_CELL = re.compile(r"[\[(]?\s*[A-Za-z\u00b5\u03bc]{1,8}\s*[\])]?")  # a unit row's t cell: s, [s], (ms)


def _cell_value(text: str) -> float | None:
    """The slow path's numeric-cell grammar (identical to the fast parser's); None if not a number."""
    if text == "":
        return math.nan
    s = text.strip(" \t")
    if not _NUM_RE.fullmatch(s):
        return None
    low = s.lower()
    if "nan" in low:  # nan, nan(...)
        return math.nan
    return float(s)


def _compiled_csv_parser() -> Any:
    """``_core.parse_csv_block``, or None when the extension is missing or was built without it."""
    try:
        from piezo_uio import _core
    except ImportError:  # pragma: no cover - the extension is always built with the package
        return None
    return getattr(_core, "parse_csv_block", None)


class CsvSource:
    """Streams a CSV log in byte blocks; each block parsed by the compiled parser or pyarrow, or line by
    line on any doubt.

    The bytes live in one reused bytearray ``ba``; the unparsed data is ``ba[lo:n]``.
    """

    format = "csv"

    def __init__(self, path: str, mapping: Mapping[str, str], block_bytes: int, target_rows: int | None = None,
                 required: Sequence[str] = REQUIRED):
        self.path = path
        self.target_rows = target_rows  # adapt block_bytes so that a block holds about this many rows
        try:
            # unbuffered (readinto fills the big buffer directly): closing it from another thread never waits
            # for a read blocked on a pipe
            if path == "-":  # standard input (a duplicate of it, closed at the end like a file)
                self.f = os.fdopen(os.dup(sys.stdin.fileno()), "rb", buffering=0)
                self.size = 0
            elif path.lower().endswith(".gz"):
                self.f: IO[bytes] = gzip.open(path, "rb")  # type: ignore[assignment]
                self.size = 0
            else:
                self.f = open(path, "rb", buffering=0)
                self.size = os.fstat(self.f.fileno()).st_size
        except OSError as exc:
            raise os_error(path, "open", exc) from None
        self.block_bytes = max(1, int(block_bytes))
        self.ba = bytearray(max(self.block_bytes, 1 << 16) + (1 << 16))
        self.lo = 0
        self.n = 0
        self.eof = False
        self.line_no = 1  # line number of the line starting at ba[lo]
        self.consumed = 0  # bytes of the file before ba[lo]
        self.rows_parsed = 0
        self.bytes_parsed = 0
        try:
            self._read_header(mapping, required)
        except BaseException:
            self.f.close()
            raise

    # -- low-level reading
    def _fill(self, want: int) -> None:
        """Read until ``ba[lo:n]`` holds ``want`` bytes or the file ends (compacting / growing ``ba``)."""
        while not self.eof and self.n - self.lo < want:
            if self.lo and (self.n == len(self.ba) or self.lo > len(self.ba) // 2):
                k = self.n - self.lo
                self.ba[:k] = self.ba[self.lo:self.n]
                self.lo, self.n = 0, k
            if self.n == len(self.ba):
                self._grow(len(self.ba) + max(1 << 16, want - (self.n - self.lo)))
            try:
                with memoryview(self.ba) as mv:
                    got = self.f.readinto(mv[self.n:])  # type: ignore[attr-defined]
            except (OSError, EOFError, gzip.BadGzipFile) as exc:
                raise LogError(f"{self.path}: cannot read: {exc}") from None
            if not got:
                self.eof = True
            else:
                self.n += got

    def _grow(self, size: int) -> None:
        """A bigger buffer. A new bytearray, not a resize: pyarrow may still hold a view of the old one
        (released asynchronously), and a bytearray with live views cannot be resized."""
        k = self.n - self.lo
        new = bytearray(size - self.lo) if self.lo else bytearray(size)
        new[:k] = self.ba[self.lo:self.n]
        self.ba, self.lo, self.n = new, 0, k

    def _line_end(self, start: int) -> int:
        """Index of the newline ending the line that starts at ``ba[lo]`` (line ``line_no``), searched from
        ``start`` (>= lo; -1 at the end of the file). Each byte is searched once and the buffer grows
        geometrically (linear time whatever the content); a line longer than :data:`MAX_LINE_BYTES` is a
        LogError naming it (a file without line breaks: a NUL tail, CR-only line ends, /dev/zero)."""
        off = start - self.lo  # where to search from, relative to lo (lo moves when the buffer is compacted)
        while True:
            pos = self.ba.find(b"\n", self.lo + off, self.n)
            if pos >= 0:
                return pos
            off = self.n - self.lo
            if off > MAX_LINE_BYTES:
                head = bytes(self.ba[self.lo:self.lo + min(off, 1 << 16)])
                why = ("the line ends are CR only: convert them to LF or CR LF" if b"\r" in head else
                       "binary data or a NUL-filled tail: a preallocated log that was never finished?"
                       if b"\x00" in head else "no line break")
                raise LogError(f"{self.path}: line {self.line_no}: longer than {MAX_LINE_BYTES} bytes, the "
                               f"longest line a log may have ({why})")
            if self.eof:
                return -1
            self._fill(off + max(1 << 16, off // 2))

    def _next_line(self, first: bool = False) -> tuple[bytes, int] | None:
        """The next line that is not a comment or blank (without its line end) and its number; None at
        the end of the file. ``first``: a UTF-8 byte order mark is dropped."""
        while True:
            end = self._line_end(self.lo)
            if end < 0:
                if self.lo == self.n:
                    return None
                end = self.n
            raw = bytes(self.ba[self.lo:end])
            self.consumed += min(end + 1, self.n) - self.lo
            self.lo = min(end + 1, self.n)
            lineno = self.line_no
            self.line_no += 1
            if first and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            first = False
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if not raw or raw[:1] == b"#":
                continue
            return raw, lineno

    def _read_header(self, mapping: Mapping[str, str], required: Sequence[str] = REQUIRED) -> None:
        line = self._next_line(first=True)
        if line is None:
            raise LogError(f"{self.path}: empty file (no header row)")
        raw, lineno = line
        if b"\x00" in raw:
            raise LogError(f"{self.path}: line {lineno}: not a text CSV file (binary data in the header)")
        text = raw.decode("utf-8", errors="replace")
        self.delimiter = "," if "," in text else ";" if ";" in text else "\t" if "\t" in text else ","
        try:
            names = next(csv.reader([text], delimiter=self.delimiter))
        except (csv.Error, StopIteration) as exc:
            raise LogError(f"{self.path}: line {lineno}: malformed header row ({exc})") from None
        full = [n.strip() for n in names]
        # "y [mm]" / "y (mm)": the name and its unit (a --columns value naming the whole header cell wins)
        split = [(n, None) if n in mapping.values() else split_unit(n) for n in full]
        self.names = [n for n, _ in split]
        self.header_line = lineno
        where = f"{self.path}: line {lineno} (header)"
        self.col_index = resolve_columns(self.names, mapping, where, required)
        self.columns = {c: full[i] for c, i in self.col_index.items()}
        self.has_force = "Fy" in self.columns or "Fz" in self.columns
        self.n_fields = len(self.names)
        units = {c: split[i][1] for c, i in self.col_index.items() if split[i][1]}
        self._unit_row(units)
        self.units = {c: u for c, u in units.items() if u}
        self.factors = {c: unit_factor(u, c, f"{self.path}: line {lineno}, column {self.columns[c]}")
                        for c, u in self.units.items()}
        self.col_fields = [self.col_index.get(c, -1) for c in ALL_COLUMNS]  # for _core.parse_csv_block
        self.pool = BufferPool(len(ALL_COLUMNS))  # the compiled parser's output blocks
        self._rows_hint = 0  # rows of a pool buffer: room above the largest block so far
        self.header_end = self.consumed

    def _peek_lines(self, k: int) -> list[tuple[bytes, int, int]]:
        """Up to ``k`` next lines that are not comments or blank, without consuming them: (bytes, line
        number, buffer index after the line), looked for in the next 64 KiB only."""
        self._fill(1 << 16)
        out: list[tuple[bytes, int, int]] = []
        pos, lineno = self.lo, self.line_no
        while len(out) < k and pos < self.n:
            end = self.ba.find(b"\n", pos, self.n)
            stop = self.n if end < 0 else end + 1
            if end < 0 and not self.eof:
                break
            raw = bytes(self.ba[pos:stop]).rstrip(b"\r\n")
            if raw and raw[:1] != b"#":
                out.append((raw, lineno, stop))
            pos, lineno = stop, lineno + 1
        return out

    def _unit_row(self, units: dict[str, str | None]) -> None:
        """Read a unit row under the header (a row whose t cell is a unit, not a number: ``s;V;V;um;um``)
        into ``units``, and find whether the data use decimal commas (``;`` or tab between the columns
        and a digit, comma, digit in the first data row); the data rows are left unread."""
        lines = self._peek_lines(2)
        self.decimal_comma = False
        if not lines:
            return
        raw, lineno, stop = lines[0]
        try:
            cells = next(csv.reader([raw.decode("utf-8", errors="replace")], delimiter=self.delimiter))
        except (csv.Error, StopIteration):
            cells = []
        t_cell = cells[self.col_index["t"]].strip() if len(cells) == self.n_fields else "0"
        if _UNIT_CELL.fullmatch(t_cell) and _cell_value(t_cell) is None:
            for c, i in self.col_index.items():
                u = cells[i].strip().strip("[]()").strip()
                if u and units.get(c) and u != units[c]:
                    raise LogError(f"{self.path}: line {lineno}, column {self.columns[c]}: unit {u!r} in the "
                                   f"unit row, {units[c]!r} in the header")
                if u:
                    units[c] = u
            self.consumed += stop - self.lo
            self.line_no = lineno + 1
            self.lo = stop
            self.header_end = self.consumed
            lines = lines[1:]
        if lines:
            self.decimal_comma = self.delimiter != "," and re.search(rb"\d,\d", lines[0][0]) is not None

    # -- blocks
    def close(self) -> None:
        self.f.close()

    def estimated_rows(self, no_error: bool) -> int:
        """The data rows of the file: the rows parsed so far when the whole file is parsed (and ``no_error``:
        none stopped the parsing), else those extrapolated over the file's size by the bytes per row so far
        (the rows so far when the size is unknown: standard input, .gz)."""
        rows, used = self.rows_parsed, self.bytes_parsed
        if self.eof and self.lo == self.n and no_error:
            return rows
        if self.size and rows:
            return rows + int(max(0, self.size - self.header_end - used) / (used / rows))
        return rows

    def blocks(self) -> Iterator[RawBlock]:
        """Yield parsed blocks; raise PendingError(error, rows before it) on the first bad line."""
        any_rows = False
        try:
            while True:
                self._fill(self.block_bytes)
                if self.lo == self.n:
                    break
                lim = min(self.n, self.lo + self.block_bytes)
                cut = self.ba.rfind(b"\n", self.lo, lim)
                if cut < 0:
                    cut = self._line_end(lim)
                if cut < 0:  # last line without a newline
                    if self.n == len(self.ba):
                        self._grow(len(self.ba) + 16)
                    self.ba[self.n:self.n + 1] = b"\n"
                    self.n += 1
                    cut = self.n - 1
                lo, end = self.lo, cut + 1
                first_line = self.line_no
                raw, nl = self._parse_block(lo, end, first_line)
                self.line_no += nl
                self.consumed += end - lo
                self.lo = end
                self.rows_parsed += len(raw)
                self.bytes_parsed += end - lo
                if self.target_rows and len(raw) > 1000:
                    bpr = (end - lo) / len(raw)
                    self.block_bytes = max(1 << 16, min(int(self.target_rows * bpr * 0.97), 1 << 28))
                if len(raw):
                    any_rows = True
                    yield raw
        except PendingError as p:
            if p.raw is not None and len(p.raw):
                any_rows = True
            raise
        finally:
            self.f.close()
        if not any_rows:
            raise LogError(f"{self.path}: no data rows after the header (line {self.header_line})")

    def _parse_block(self, lo: int, end: int, first_line: int) -> tuple[RawBlock, int]:
        """Parse ``ba[lo:end]`` (whole lines); returns the rows and the number of lines in the block."""
        ba = self.ba
        # The compiled parser first: it checks the simple form itself (every line a data row: no comment,
        # quote, blank line or bare CR), so the scans below are paid only when it refuses the block.
        raw = self._parse_compiled(lo, end)
        if raw is None:
            # pyarrow when every line is a row for it: no comments, no quotes, no bare CR (a line break
            # for pyarrow, not for us). Then rows == lines; a blank line is a row of nulls, and a null t
            # sends the block to the slow path (which skips blank lines and reports a bad t).
            simple = ba.find(b"#", lo, end) < 0 and ba.find(b'"', lo, end) < 0
            if simple and ba.find(b"\r", lo, end) >= 0:
                simple = (ba.count(b"\r", lo, end) == ba.count(b"\r\n", lo, end)
                          and ba.find(b"\n\r\n", lo, end) < 0 and not ba.startswith(b"\r\n", lo, end))
            if simple:
                raw = self._parse_arrow(lo, end)
        if raw is not None:
            raw.lines = np.arange(first_line, first_line + len(raw), dtype=np.int64)
            return raw, len(raw)
        block = bytes(ba[lo:end])
        return self._parse_slow(block, first_line), block.count(b"\n")

    def _parse_compiled(self, lo: int, end: int) -> RawBlock | None:
        """The rows of ``ba[lo:end]`` by the compiled parser (the slow path's grammar and numbers, exactly),
        or None when it is missing or refuses the block. The rows land in a reused (rows, 7) buffer; t, U,
        delta and F are column views of it (the reader's checks run over them in one compiled pass)."""
        parse = _compiled_csv_parser()
        if parse is None:
            return None
        want = self._rows_hint
        a = parse(self.ba, lo, end, self.col_fields, self.n_fields, self.delimiter, 2,
                  self.pool.get(want) if want else None)
        if a is None:
            return None
        if a.shape[0] > self._rows_hint:  # room for 25 % more, in whole 4096-row steps (few reallocations)
            self._rows_hint = -(-int(a.shape[0] * 1.25) // 4096) * 4096
        return RawBlock.of_rows(a, self.has_force)

    def _parse_arrow(self, lo: int, end: int) -> RawBlock | None:
        try:
            import pyarrow as pa
            import pyarrow.csv as pacsv
        except ImportError:  # pragma: no cover - without pyarrow every block takes the (slow) Python path
            return None

        names = [f"c{i}" for i in range(self.n_fields)]
        wanted = {c: f"c{i}" for c, i in self.col_index.items()}
        mv = memoryview(self.ba)[lo:end]
        buf = pa.py_buffer(mv)
        try:
            table = pacsv.read_csv(
                buf,
                read_options=pacsv.ReadOptions(column_names=names, block_size=1 << 22),
                parse_options=pacsv.ParseOptions(delimiter=self.delimiter, quote_char=False,
                                                 newlines_in_values=False, ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(
                    include_columns=list(wanted.values()),
                    column_types={v: pa.float64() for v in wanted.values()},
                    null_values=[""],
                    strings_can_be_null=False,
                    decimal_point="," if self.decimal_comma else ".",
                ),
            )
        except (pa.ArrowException, ValueError):
            return None
        finally:
            del buf
            try:
                mv.release()
            except BufferError:  # pragma: no cover - pyarrow still holds it; freed with the table
                pass
        nrows = table.num_rows
        if table.column(wanted["t"]).null_count:  # a blank line or an empty t: let the slow path judge
            return None
        raw = empty_block(nrows, self.has_force, False)
        for canon, target in column_views(raw).items():
            if canon not in wanted:
                target[:] = np.nan
                continue
            off = 0
            for chunk in table.column(wanted[canon]).chunks:
                k = len(chunk)
                vals = chunk.to_numpy(zero_copy_only=False) if chunk.null_count == 0 else \
                    chunk.fill_null(math.nan).to_numpy(zero_copy_only=False)
                target[off:off + k] = vals
                off += k
        return raw

    def _number_hint(self, cell: str) -> str:
        """Why a cell may not be a number in this file: a decimal comma in a file whose columns are
        separated by commas, or a decimal point in a file written with decimal commas."""
        if self.decimal_comma and "." in cell:
            return " (this file writes decimal commas: '.' is not accepted in its numbers)"
        if re.fullmatch(r"\s*[+-]?\d*,\d+\s*", cell):
            if self.delimiter != ",":
                return " (a decimal comma: decimal commas are read when the first data row has them)"
            return (" (a decimal comma: separate the columns with ';' or tabs to use decimal commas, or "
                    "write '.' as the decimal point)")
        return ""

    def _parse_slow(self, block: bytes, first_line: int) -> RawBlock:
        order = [c for c in ALL_COLUMNS if c in self.col_index]
        wanted = [(self.col_index[c], c) for c in order]
        rows: list[list[float]] = []
        lines: list[int] = []
        error: LogError | None = None
        parts = block.split(b"\n")
        parts.pop()  # the block ends with a newline
        for k, raw in enumerate(parts):
            lineno = first_line + k
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if len(raw) > MAX_LINE_BYTES:  # (comments included)
                error = LogError(f"{self.path}: line {lineno}: longer than {MAX_LINE_BYTES} bytes, the longest "
                                 "line a log may have")
                break
            if not raw or raw[:1] == b"#":
                continue
            text = raw.decode("utf-8", errors="replace").replace("\x00", "\ufffd")
            try:
                fields = next(csv.reader([text], delimiter=self.delimiter, strict=False))
            except (csv.Error, StopIteration) as exc:
                error = LogError(f"{self.path}: line {lineno}: malformed CSV row ({exc})")
                break
            if len(fields) != self.n_fields:
                kind = "short row" if len(fields) < self.n_fields else "long row"
                error = LogError(
                    f"{self.path}: line {lineno}: {kind}: expected {self.n_fields} fields "
                    f"(as in the header), found {len(fields)}"
                )
                break
            row = []
            for i, canon in wanted:
                cell = fields[i]
                if self.decimal_comma:
                    cell = "x" if "." in cell else cell.replace(",", ".")
                value = _cell_value(cell)
                if value is None:
                    error = LogError(
                        f"{self.path}: line {lineno}, column {self.columns.get(canon, self.names[i])}: not a "
                        f"number: {shorten(fields[i])!r}{self._number_hint(fields[i])}"
                    )
                    break
                row.append(value)
            if error is not None:
                break
            rows.append(row)
            lines.append(lineno)
        n = len(rows)
        data = np.array(rows, dtype=np.float64).reshape(n, len(order))
        raw = empty_block(n, self.has_force, False)
        raw.lines = np.array(lines, dtype=np.int64)
        for canon, target in column_views(raw).items():
            target[:] = data[:, order.index(canon)] if canon in order else np.nan
        if error is not None:
            raise PendingError(error, raw)
        return raw
