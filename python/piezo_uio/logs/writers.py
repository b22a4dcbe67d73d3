"""Writing logs and CSV tables, atomically: nothing half-written is ever left at the target.

:class:`AtomicWriter` writes to a temporary file in the target's directory and renames it over the target
only on success. :func:`format_csv_block` is the vectorised CSV formatter (values rounded to significant
digits by :func:`round_significant`, shortest text); :func:`write_csv_atomic` writes float blocks under a
header with it, :func:`write_log_csv` and :func:`write_npy` write :class:`LogChunk` streams as CSV or the
binary .npy log (:mod:`~piezo_uio.logs.npy`), whose header :func:`write_npy_header` writes last.
"""

from __future__ import annotations

import io
import os
from typing import IO, Any, Iterable, Iterator, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.files.atomic import AtomicWriter as _AtomicWriter
from piezo_uio.logs.blocks import quiet_fp
from piezo_uio.logs.schema import OPTIONAL, REQUIRED, LogChunk

__all__ = ["AtomicWriter", "round_significant", "format_csv_block", "write_npy_header", "write_csv_atomic",
           "write_log_csv", "write_npy", "NPY_HEADER_BYTES"]

NPY_HEADER_BYTES = 128  #: the fixed .npy (version 1.0) header slot written first and filled in last


class AtomicWriter(_AtomicWriter):
    """:class:`piezo_uio.files.atomic.AtomicWriter` raising :class:`LogError`: a temporary file in the same
    directory, renamed over ``path`` when the block ends normally, deleted when it raises. ``mode`` "w"
    (text, newline "\\n") or "wb". Yields the open file object."""

    def __init__(self, path: str | os.PathLike[str], mode: str = "w"):
        super().__init__(path, mode, error=LogError)


@quiet_fp
def round_significant(x: np.ndarray, digits: int) -> np.ndarray:
    """``x`` rounded to ``digits`` (1..15) significant digits, as the nearest float64 of that decimal.

    The shortest text that reads back to the result is then at most ``digits`` digits long when
    10**(digits - 22) <= |x| < 1e22 (``m / 10**s`` with m an integer and 10**s exact is correctly rounded);
    outside that range the value is as close but its text may be longer.
    Non-finite values and zeros are returned unchanged.
    """
    x = np.asarray(x, dtype=np.float64)
    ax = np.abs(x)
    ok = np.isfinite(x) & (ax > 0)
    e = np.floor(np.log10(np.where(ok, ax, 1.0))).astype(np.int64)
    s = (int(digits) - 1) - e  # decimal places to keep
    big = np.abs(s) >= _POW10.shape[0]  # subnormal-range values: left as they are
    sc = _POW10[np.where(big, 0, np.abs(s))]
    out = np.where(s >= 0, np.rint(x * sc) / sc, np.rint(x / sc) * sc)
    return np.where(ok & ~big & np.isfinite(out), out, x)


_POW10 = np.array([float(f"1e{k}") for k in range(309)])  # exact up to 1e22, correctly rounded beyond


def _arrow_csv(table: Any) -> bytes:
    import pyarrow.csv as pacsv

    buf = io.BytesIO()
    pacsv.write_csv(table, buf, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return buf.getvalue()


def format_csv_block(columns: Sequence[np.ndarray], digits: Sequence[int | None] | int | None = 9,
                     int_columns: Sequence[np.ndarray] = (), threads: int = 2) -> bytes:
    """Format rows as CSV bytes, vectorised (pyarrow's writer, no Python loop over rows).

    columns: float arrays, each (n,) or (n, m) (a 2-D array gives m CSV columns); digits: significant
    digits (1..15) per entry of ``columns`` (or one for all): values are rounded with
    :func:`round_significant` and written in their shortest form (``0.000125730221``, ``-1.5``, ``1e+22``,
    ``nan``, ``inf``); None writes the exact float64 (shortest round-trip text). int_columns: (n,) integer
    arrays (e.g. the 0/1 valid flag) appended last. ``threads`` > 1 formats parts of the block in
    parallel (pyarrow releases the GIL). Returns n lines, each ending with ``\\n``.
    """
    import pyarrow as pa

    cols = [np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in columns]
    n = cols[0].shape[0] if cols else len(int_columns[0])
    if digits is None or isinstance(digits, int):
        digits = [digits] * len(cols)
    arrays: list[np.ndarray] = []
    for c, d in zip(cols, digits):
        if d is not None and not 1 <= int(d) <= 15:
            raise ValueError(f"digits must be 1..15 or None (exact), got {d}")
        ct = np.ascontiguousarray(c.T)  # one contiguous row per CSV column (zero-copy into arrow)
        r = ct if d is None else round_significant(ct, int(d))
        arrays.extend(r[j] for j in range(r.shape[0]))
    arrays.extend(np.asarray(ic).reshape(n).astype(np.int64) for ic in int_columns)
    if not arrays:
        return b"\n" * n
    names = [f"c{j}" for j in range(len(arrays))]
    if threads <= 1 or n < 20_000:
        return _arrow_csv(pa.table(dict(zip(names, arrays))))
    from concurrent.futures import ThreadPoolExecutor

    step = -(-n // threads)
    tables = [pa.table({nm: a[s:s + step] for nm, a in zip(names, arrays)}) for s in range(0, n, step)]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return b"".join(pool.map(_arrow_csv, tables))


def write_npy_header(f: IO[bytes], n: int, k: int) -> None:
    """Write the .npy (version 1.0) header of an (n, k) float64 C-order array into the
    :data:`NPY_HEADER_BYTES` slot at the start of ``f``."""
    head = repr({"descr": "<f8", "fortran_order": False, "shape": (n, k)})
    head = head.ljust(NPY_HEADER_BYTES - 10 - 1) + "\n"
    f.seek(0)
    f.write(b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head.encode("latin1"))


def write_csv_atomic(path: str | os.PathLike[str], header: Sequence[str],
                     chunks: Iterable[np.ndarray], digits: int | None = None,
                     comments: Sequence[str] = ()) -> int:
    """Write (n, k) float blocks as CSV under ``header`` atomically; returns the number of rows.

    digits=None writes the shortest text that reads back to the same float64 (pyarrow's writer, exact);
    an int uses the vectorised :func:`format_csv_block` with that many significant digits (faster, smaller).
    A failure while iterating ``chunks`` (any exception) leaves no file.
    """
    rows = 0
    with AtomicWriter(path, "wb") as f:
        f.write(("".join(f"# {c}\n" for c in comments) + ",".join(header) + "\n").encode("utf-8"))
        for block in chunks:
            block = np.asarray(block, dtype=np.float64)
            block = block.reshape(block.shape[0], -1)
            if block.shape[1] != len(header):
                raise ValueError(f"block has {block.shape[1]} columns, header {len(header)}")
            for s in range(0, block.shape[0], 65536):
                part = block[s:s + 65536]
                f.write(format_csv_block([part], digits))
            rows += block.shape[0]
    return rows


def _log_columns(chunk: LogChunk) -> tuple[list[str], np.ndarray]:
    cols = [chunk.t[:, None], chunk.U, chunk.delta] + ([chunk.F] if chunk.F is not None else [])
    names = list(REQUIRED) + (list(OPTIONAL) if chunk.F is not None else [])
    return names, np.concatenate(cols, axis=1)


def write_log_csv(path: str | os.PathLike[str], chunks: Iterable[LogChunk] | LogChunk,
                  digits: int | None = None) -> int:
    """Write log chunks as a CSV log (``t, Uy, Uz, y, z[, Fy, Fz]``), atomically; returns the row count.

    digits as for :func:`write_csv_atomic` (None: exact round trip)."""
    if isinstance(chunks, LogChunk):
        chunks = [chunks]
    it = iter(chunks)
    first = next(it)
    names, block = _log_columns(first)

    def gen() -> Iterator[np.ndarray]:
        yield block
        for ch in it:
            yield _log_columns(ch)[1]

    return write_csv_atomic(path, names, gen(), digits=digits)


def write_npy(path: str | os.PathLike[str], chunks: Iterable[LogChunk] | LogChunk) -> int:
    """Write log chunks in the binary format (2-D float64 C-order .npy, columns NPY_COLUMNS[:5 or 7]),
    streaming and atomically; returns the number of rows. The .npy header is written last, in a fixed
    128-byte slot (format version 1.0)."""
    if isinstance(chunks, LogChunk):
        chunks = [chunks]
    n = 0
    k = None
    with AtomicWriter(path, "wb") as f:
        f.write(b"\0" * NPY_HEADER_BYTES)
        for ch in chunks:
            block = np.ascontiguousarray(_log_columns(ch)[1], dtype="<f8")
            if k is None:
                k = block.shape[1]
            elif block.shape[1] != k:
                raise ValueError("all chunks must have the same columns")
            f.write(block.tobytes())
            n += block.shape[0]
        write_npy_header(f, n, k or 5)
    return n

