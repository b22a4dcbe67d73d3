"""The Parquet and Feather (Arrow IPC) log reader, with pyarrow.

One numeric column per signal, named as in the CSV header (a ``name [unit]`` name, or a field's
``unit`` metadata, gives its unit); the time is a column ``t`` or ``time``. Parquet is read in batches
of the block size (pyarrow's ``iter_batches``), page by page even within one huge row group; a Feather
file record batch by record batch, so memory stays at a few blocks. Nulls read as NaN (invalid samples).
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping, Sequence

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, shorten
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import ChunkedVector, Signal, signal_source
from piezo_uio.logs.units import split_unit

__all__ = ["open_arrow"]

_PARQUET_BUFFER = 1 << 20  # bytes: the read buffer of a Parquet column (a data page is about 1 MB)


def _numeric(typ: Any) -> bool:
    import pyarrow as pa

    return pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ)


def _signals(path: str, schema: Any, column: Any, n: int) -> list[Signal]:
    """The numeric columns of ``schema`` as signals; ``column(name)`` iterates the column's arrays."""
    out = []
    for fld in schema:
        if not _numeric(fld.type):
            continue
        meta = fld.metadata or {}
        unit = meta.get(b"unit", meta.get(b"units"))
        base, suffix = split_unit(fld.name)
        aliases = (base,) if suffix else ()
        out.append(Signal(fld.name, ChunkedVector(lambda name=fld.name: column(name), n, f"{path}: signal {fld.name}"),
                          unit.decode("utf-8", "replace") if unit else suffix, aliases=aliases))
    return out


def _values(arrays: Iterator[Any]) -> Iterator[Any]:
    for a in arrays:
        yield a.to_numpy(zero_copy_only=False)


class _Batches:
    """The record batches of a Feather file, each read once for all the columns (they read in step):
    the last two stay cached."""

    def __init__(self, reader: Any):
        self.reader = reader
        self.cache: dict[int, Any] = {}

    def get(self, i: int) -> Any:
        if i not in self.cache:
            self.cache[i] = self.reader.get_batch(i)
            for k in [k for k in self.cache if k < i - 1]:
                del self.cache[k]
        return self.cache[i]


def open_arrow(path: str, fmt: str, mapping: Mapping[str, str], block_rows: int,
               required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of a Parquet (``fmt`` "parquet") or Feather / Arrow IPC ("feather") log."""
    import pyarrow as pa

    closers = []
    try:
        if fmt == "parquet":
            import pyarrow.parquet as pq

            def column(name: str) -> Iterator[Any]:
                # page by page (a buffered stream, no pre-buffering): a row group of any size costs a page
                # and a batch per column, not the whole column chunk
                pf = pq.ParquetFile(path, buffer_size=_PARQUET_BUFFER, pre_buffer=False)
                closers.append(pf.close)
                return _values(b.column(0) for b in pf.iter_batches(batch_size=max(block_rows, 1 << 16),
                                                                        columns=[name]))

            pf = pq.ParquetFile(path)
            schema, n = pf.schema_arrow, pf.metadata.num_rows
            pf.close()
        else:
            source = pa.OSFile(path, "r")  # (not a memory map: its pages would all become resident)
            closers.append(source.close)
            reader = pa.ipc.open_file(source)
            schema = reader.schema

            batches = _Batches(reader)

            def column(name: str) -> Iterator[Any]:
                k = schema.get_field_index(name)
                return _values(batches.get(i).column(k) for i in range(reader.num_record_batches))

            n = sum(reader.get_batch(i).num_rows for i in range(reader.num_record_batches))
    except (pa.ArrowException, OSError, ValueError) as exc:
        for c in closers:
            c()
        kind = "Parquet" if fmt == "parquet" else "Feather (Arrow IPC)"
        raise LogError(f"{path}: not a readable {kind} file ({shorten(str(exc), 80)})") from None

    def close() -> None:
        for c in closers:
            c()

    try:
        return signal_source(path, fmt, _signals(path, schema, column, n), mapping, block_rows, required, closer=close)
    except BaseException:
        close()
        raise
