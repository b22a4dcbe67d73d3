"""The MATLAB .mat v5 log reader (also v6 and v7, compressed): a strict parser of numeric vectors.

One numeric vector per column, named as in the CSV header (row or column vectors, all of one length).
scipy.io.loadmat can crash the process on a corrupt file, so the file is read by this parser: every size
is checked against the file, and a corrupt file is a clean error. Bounded (:mod:`piezo_uio.limits`,
docs/robustness.md): the wanted variables may hold ``MAT5_MAX_BYTES`` (512 MiB) as float64, checked from
their headers before anything is inflated, and variables not wanted are never inflated. A v5 log's wanted
variables are read whole (v7.3, CSV or .npy stream instead).
"""

from __future__ import annotations

import os
import zlib
from typing import IO, Any, Mapping, NamedTuple, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.limits import MAT5_MAX_BYTES
from piezo_uio.logs.blocks import ArraySource, shorten
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.mat_structs import struct_signals
from piezo_uio.logs.schema import ALL_COLUMNS, REQUIRED
from piezo_uio.logs.signals import matrix_signals, signal_source

__all__ = ["open_mat5"]

# MAT v5 data types and classes (MATLAB "MAT-File Format", level 5): only what numeric vectors need.
_MI_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 9: "f8", 12: "i8", 13: "u8"}
_MI_INT8, _MI_UINT8, _MI_INT32, _MI_UINT32 = 1, 2, 5, 6
_MI_MATRIX, _MI_COMPRESSED = 14, 15
_MX_NUMERIC = set(range(6, 16))  # double, single, int8 .. uint64
_MX_NAMES = {1: "cell", 2: "struct", 3: "object", 4: "char", 5: "sparse", 16: "function", 17: "opaque"}
_FILE_HEADER_BYTES = 128  # the text header, version and byte-order marker before the first element
# An miMATRIX header (array flags, dimensions, name) is at most a few hundred bytes: this much of an
# element is read to parse it, and a wanted element may declare this much beyond its data.
_MATRIX_HEADER_BYTES = 4096


class _Mat5Error(Exception):
    """Internal: the file is not a well-formed MAT v5 file (turned into a LogError by the caller)."""


def _as_vector(value: Any, name: str, where: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise LogError(f"{where}: variable {name!r} is not a real numeric vector (type {arr.dtype})")
    if arr.ndim > 1 and sum(1 for s in arr.shape if s != 1) > 1:
        raise LogError(f"{where}: variable {name!r} is not a vector (shape {arr.shape})")
    return arr.reshape(-1)


def _tag_fields(buf: Any, pos: int, bo: str) -> tuple[int, int, bool]:
    """(type, nbytes, small) of the 8-byte data element tag at ``buf[pos:pos + 8]``; a small data element
    has its type and size in the first word and its data (at most 4 bytes) in the second."""
    first, second = (int(v) for v in np.frombuffer(buf, dtype=bo + "u4", count=2, offset=pos))
    if first >> 16:
        return first & 0xFFFF, first >> 16, True
    return first, second, False


def _mat5_tag(buf: Any, pos: int, end: int, bo: str) -> tuple[int, int, int, int]:
    """(type, nbytes, data start, next element) of the data element at ``pos``; checks the bounds."""
    if pos + 8 > end:
        raise _Mat5Error(f"truncated data element at byte {pos}")
    typ, nbytes, small = _tag_fields(buf, pos, bo)
    if small:
        if nbytes > 4:
            raise _Mat5Error(f"bad small data element at byte {pos}")
        return typ, nbytes, pos + 4, pos + 8
    start = pos + 8
    if start + nbytes > end:
        raise _Mat5Error(f"data element at byte {pos} runs past the end ({nbytes} bytes)")
    return typ, nbytes, start, start + nbytes + (-nbytes % 8)


class _MatrixHeader(NamedTuple):
    """The header of an miMATRIX element: what the variable is, and where its real part starts."""

    name: str
    cls: int
    is_complex: bool
    dims: tuple
    data_pos: int

    def not_real_numeric(self) -> str | None:
        """What the variable is when it is not a real numeric array ("complex", "char", ...), else None."""
        if self.is_complex:
            return "complex"
        if self.cls not in _MX_NUMERIC:
            return _MX_NAMES.get(self.cls, f"class {self.cls}")
        return None


def _matrix_header(buf: Any, start: int, end: int, bo: str) -> _MatrixHeader:
    """The header of the miMATRIX body ``buf[start:end]`` (its first bytes suffice)."""
    typ, n, p, pos = _mat5_tag(buf, start, end, bo)  # array flags
    if typ != _MI_UINT32 or n != 8:
        raise _Mat5Error("bad array flags")
    flags = int(np.frombuffer(buf, dtype=bo + "u4", count=1, offset=p)[0])
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # dimensions
    if typ != _MI_INT32 or n % 4 or n == 0:
        raise _Mat5Error("bad dimensions")
    dims = tuple(int(d) for d in np.frombuffer(buf, dtype=bo + "i4", count=n // 4, offset=p))
    if any(d < 0 for d in dims):
        raise _Mat5Error("negative dimension")
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # name
    if typ not in (_MI_INT8, _MI_UINT8):
        raise _Mat5Error("bad array name")
    return _MatrixHeader(bytes(buf[p:p + n]).decode("latin1"), flags & 0xFF, bool(flags & 0x0800), dims, pos)


def _matrix_data(buf: Any, start: int, end: int, bo: str) -> np.ndarray:
    """The real numeric miMATRIX body ``buf[start:end]`` (whole) as a float64 array of its dimensions."""
    head = _matrix_header(buf, start, end, bo)
    typ, n, p = _mat5_tag(buf, head.data_pos, end, bo)[:3]  # real part
    dt = _MI_DTYPES.get(typ)
    if dt is None:
        raise _Mat5Error(f"bad data type {typ} of {head.name!r}")
    count = int(np.prod(head.dims, dtype=np.int64))
    if n != count * np.dtype(dt).itemsize:
        raise _Mat5Error(f"{head.name!r}: {n} data bytes for {head.dims} elements")
    data = np.frombuffer(buf, dtype=bo + dt, count=count, offset=p).astype(np.float64)
    return data.reshape(head.dims[::-1]).T


def _mat5_budget(name: str, dims: tuple, budget: int) -> int:
    """Bytes (as float64) of a wanted variable of ``dims``; _Mat5Error beyond what is left of the budget."""
    count = 1
    for d in dims:
        count *= d
    need = 8 * count
    if need > budget:
        raise _Mat5Error(f"variable {name!r} ({'x'.join(map(str, dims))}) is larger than a MATLAB v5 log may be "
                         f"here ({MAT5_MAX_BYTES >> 20} MiB of samples in all); save it as v7.3 (HDF5), CSV or .npy")
    return need


class _Inflater:
    """The inflated bytes of the miCOMPRESSED element at byte ``pos``, whose ``nbytes`` of zlib data ``f``
    reads from its position, inflated on demand."""

    def __init__(self, f: IO[bytes], pos: int, nbytes: int):
        self.f = f
        self.pos = pos
        self.left = nbytes  # compressed bytes not read yet
        self.stream = zlib.decompressobj()

    def read(self, k: int) -> bytearray:
        """Up to k more inflated bytes (fewer at the end of the stream)."""
        d = self.stream
        out = bytearray()
        try:
            if d.unconsumed_tail:
                out += d.decompress(d.unconsumed_tail, k)
            while len(out) < k and (self.left > 0 or d.unconsumed_tail):
                if d.unconsumed_tail:
                    out += d.decompress(d.unconsumed_tail, k - len(out))
                    continue
                piece = self.f.read(min(self.left, 1 << 20))
                if not piece:
                    raise _Mat5Error(f"compressed element at byte {self.pos} runs past the end")
                self.left -= len(piece)
                out += d.decompress(piece, k - len(out))
        except zlib.error as exc:
            raise _Mat5Error(f"bad compressed data at byte {self.pos} ({exc})") from None
        return out

    def complete(self, element: bytearray, size: int, name: str) -> bytearray:
        """``element`` (the first inflated bytes) inflated to its declared ``size``, which must be where
        the stream ends (at most padding after it)."""
        if size > len(element):
            element += self.read(size - len(element))
        if len(element) < size:
            raise _Mat5Error(f"{name!r}: the compressed data is shorter than its declared size")
        if len(self.read(16)) > 8:
            raise _Mat5Error(f"{name!r}: the compressed data inflates beyond its declared size")
        return element


def _read_mat5(path: str, wanted: set[str], heads: dict[str, "_MatrixHeader"] | None = None
               ) -> tuple[list[str], dict[str, Any]]:
    """Names of all variables, and the wanted ones (numeric arrays, or a string naming their type);
    ``heads`` (when given) receives every variable's header.

    Read element by element; of a compressed element only its header is inflated until its name, class
    and dimensions are known; a wanted variable is inflated only when its declared size fits
    :data:`MAT5_MAX_BYTES` (with the others wanted), and never beyond that declared size (a stream that
    inflates further is refused). Variables not wanted are skipped without inflating them.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise _Mat5Error(f"cannot open: {exc.strerror or exc}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        header = f.read(_FILE_HEADER_BYTES)
        if len(header) < _FILE_HEADER_BYTES:
            raise _Mat5Error("shorter than the 128-byte header")
        marker = header[126:128]
        if marker == b"IM":
            bo = "<"
        elif marker == b"MI":
            bo = ">"
        else:
            raise _Mat5Error("no MAT v5 header (MATLAB v4 files are not supported)")
        names: list[str] = []
        found: dict[str, Any] = {}
        budget = MAT5_MAX_BYTES  # float64 bytes of the wanted variables still allowed
        pos = _FILE_HEADER_BYTES
        while pos < size:
            f.seek(pos)
            tag = f.read(8)
            if len(tag) < 8:
                break  # trailing padding
            typ, n, small = _tag_fields(tag, 0, bo)
            if small:
                nxt = pos + 8  # (data in the tag)
            else:
                if pos + 8 + n > size:
                    raise _Mat5Error(f"data element at byte {pos} runs past the end ({n} bytes)")
                nxt = pos + 8 + n + (-n % 8)
            inflater = None
            if typ == _MI_COMPRESSED:  # zlib data holding one element
                nxt = pos + 8 + n
                inflater = _Inflater(f, pos, n)
                tag = inflater.read(8)
                if len(tag) < 8:
                    raise _Mat5Error(f"bad compressed element at byte {pos}")
                typ, n = _tag_fields(tag, 0, bo)[:2]
                if typ != _MI_MATRIX:
                    pos = nxt
                    continue
                element = tag + inflater.read(min(n, _MATRIX_HEADER_BYTES))
            elif typ == _MI_MATRIX:
                element = tag + f.read(min(n, _MATRIX_HEADER_BYTES))
            else:
                pos = nxt
                continue
            head = _matrix_header(element, 8, len(element), bo)
            names.append(head.name)
            if heads is not None:
                heads.setdefault(head.name, head)
            if head.name in wanted and head.name not in found:
                kind = head.not_real_numeric()
                if kind is not None:
                    found[head.name] = kind
                else:
                    need = _mat5_budget(head.name, head.dims, budget)
                    budget -= need
                    if n > need + _MATRIX_HEADER_BYTES:  # (the data are at most 8 bytes per element)
                        raise _Mat5Error(f"{head.name!r}: declared size {n} does not match its dimensions "
                                         f"{head.dims}")
                    if inflater is None:
                        f.seek(pos)
                        element = f.read(8 + n)
                    else:
                        element = inflater.complete(element, 8 + n, head.name)
                    found[head.name] = _matrix_data(element, 8, 8 + n, bo)
            pos = nxt
    return names, found


def _load(path: str, wanted: set[str], heads: dict[str, _MatrixHeader] | None = None
          ) -> tuple[list[str], dict[str, Any]]:
    try:
        return _read_mat5(path, wanted, heads)
    except _Mat5Error as exc:
        raise LogError(f"{path}: not a readable MATLAB .mat file ({exc})") from None
    except (OSError, ValueError, MemoryError) as exc:
        raise LogError(f"{path}: not a readable MATLAB .mat file ({shorten(str(exc), 80)})") from None


def _lab_source(path: str, heads: dict[str, _MatrixHeader], mapping: Mapping[str, str], block_rows: int,
                required: Sequence[str]) -> ArraySource | None:
    """The source of a ControlDesk / Simulink struct or a single N x 5 / N x 7 matrix (see
    :mod:`~piezo_uio.logs.mat_structs`), or None when the file has neither."""
    structs = [h.name for h in heads.values() if h.cls == 2]
    if structs:
        if os.path.getsize(path) > MAT5_MAX_BYTES:
            raise LogError(f"{path}: a MATLAB v5 recording larger than {MAT5_MAX_BYTES >> 20} MiB; export it "
                           "as MDF4 or .mat v7.3")
        import scipy.io

        try:
            data = scipy.io.loadmat(path, variable_names=structs, simplify_cells=True)
        except Exception as exc:  # a struct the strict parser let through but scipy cannot read
            raise LogError(f"{path}: not a readable MATLAB struct ({type(exc).__name__}: "
                           f"{shorten(str(exc), 80)})") from None
        signals, times = struct_signals(data, path)
        if signals:
            return signal_source(path, "mat-v5", signals, mapping, block_rows, required, times=times)
    mats = [h for h in heads.values() if h.not_real_numeric() is None and len(h.dims) == 2
            and (h.dims[1] in (5, 7) or h.dims[0] in (5, 7)) and min(h.dims) > 1]
    if len(mats) == 1:
        data = _load(path, {mats[0].name})[1][mats[0].name]
        src = signal_source(path, "mat-v5", matrix_signals(mats[0].name, data), mapping, block_rows, required)
        src.positional = not mapping
        return src
    return None


def open_mat5(path: str, mapping: Mapping[str, str], block_rows: int,
              required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of a MATLAB v5 log (read whole, handed on in blocks of ``block_rows`` samples): one
    vector per column, else a ControlDesk / Simulink struct or one N x 5 / N x 7 matrix."""
    wanted = {mapping.get(c, c) for c in ALL_COLUMNS}
    heads: dict[str, _MatrixHeader] = {}
    found, data = _load(path, wanted, heads)
    try:
        idx = resolve_columns(found, mapping, path, required)
    except LogError:
        src = _lab_source(path, heads, mapping, block_rows, required)
        if src is None:
            raise
        return src
    for name, value in data.items():
        if isinstance(value, str):
            raise LogError(f"{path}: variable {name!r} is not a real numeric vector ({value})")
    vecs = {c: _as_vector(data[found[i]], found[i], path) for c, i in idx.items()}
    return ArraySource(path, "mat-v5", vecs, {c: found[i] for c, i in idx.items()}, block_rows)
