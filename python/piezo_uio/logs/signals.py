"""Named signals: the channels of a lab file (MDF, TDMS, HDF5, Parquet, ControlDesk and Simulink .mat)
matched to the canonical columns, with their units and time bases.

A format's reader lists its signals (:class:`Signal`: the name as the file writes it, the samples as a
sliceable 1-D array, the unit, the time base and other names it answers to); :func:`signal_source`
picks one per canonical column and returns the :class:`~piezo_uio.logs.blocks.ArraySource` that streams
them. The rules, for every such format:

* a canonical column ``c`` (or the name ``--columns c=NAME`` gives) matches a signal whose full name is
  NAME, or one of its other names (a struct field path ``rec.Y(3)``, a matrix column ``data:3``), else
  whose *last path component* is NAME case-insensitively, quotes stripped (ControlDesk
  ``"Model Root"/"Plant IO"/"Uy"``, Simulink ``model/Plant/Uy``, HDF5 ``/rig/y``); ``t`` also matches
  ``time``. Two candidates are refused, listing them.
* the time: a signal ``t`` / ``time`` when the format has no time base of its own, else the time base
  of the chosen signals; signals on different time bases are refused, naming them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource
from piezo_uio.logs.columns import leaf
from piezo_uio.logs.schema import ALL_COLUMNS, REQUIRED
from piezo_uio.logs.units import unit_factor

__all__ = ["Signal", "signal_source", "match", "matrix_signals", "ChunkedVector", "Ramp", "ramp"]

_TIME_NAMES = ("t", "time")


@dataclass
class Signal:
    """One channel of a file: ``name`` as the file writes it, ``data`` a 1-D array-like (``shape`` and
    slicing by ``[start:stop]``), ``unit`` (None: not given), ``timebase`` (the name of the time base it
    is sampled on; None when the file's time is an ordinary signal), ``aliases`` (other full names)."""

    name: str
    data: Any
    unit: str | None = None
    timebase: str | None = None
    aliases: tuple[str, ...] = field(default_factory=tuple)


def match(signals: Sequence[Signal], wanted: str, canon: str, where: str) -> Signal | None:
    """The signal named ``wanted``: by full name or alias, else by last path component (``t`` also as
    ``time``); None when there is none; LogError listing the candidates when there are several."""
    exact = [s for s in signals if wanted == s.name or wanted in s.aliases]
    if len(exact) == 1:
        return exact[0]
    if not exact:
        keys = [leaf(wanted)]
        if canon == "t" and wanted == "t":
            keys = list(_TIME_NAMES)
        for key in keys:
            exact = [s for s in signals if leaf(s.name) == key]
            if exact:
                break
    if len(exact) > 1:
        shown = ", ".join(repr(s.name) for s in exact[:10]) + (", ..." if len(exact) > 10 else "")
        raise LogError(f"{where}: {wanted!r} (for {canon}) matches {len(exact)} signals: {shown}; "
                       f"choose one with --columns {canon}=FULL_NAME")
    return exact[0] if exact else None


def signal_source(path: str, fmt: str, signals: Sequence[Signal], mapping: Mapping[str, str], block_rows: int,
                  required: Sequence[str] = REQUIRED, times: Mapping[str, Signal] | None = None,
                  closer: Any = None) -> ArraySource:
    """The source streaming the canonical columns of ``signals``.

    ``times``: time base name -> its time signal, for formats whose signals carry a time base (MDF
    groups, TDMS waveforms, ControlDesk X, Simulink ``time``); without it ``t`` is a signal.
    """
    times = dict(times or {})
    chosen: dict[str, Signal] = {}
    missing = []
    for canon in ALL_COLUMNS:
        if canon == "t" and times and "t" not in mapping:
            continue
        wanted = mapping.get(canon, canon)
        pool = list(signals) + (list(times.values()) if canon == "t" else [])
        sig = match(pool, wanted, canon, path)
        if sig is not None:
            chosen[canon] = sig
        elif canon in required or canon in mapping:
            missing.append(wanted if wanted == canon else f"{wanted} (for {canon})")
    if missing:
        names = [s.name for s in signals]
        shown = ", ".join(repr(c) for c in names[:30]) + (", ..." if len(names) > 30 else "")
        raise LogError(f"{path}: missing signal(s) {', '.join(missing)}; signals found: {shown or 'none'}")
    roles: dict[int, str] = {}
    for canon, sig in chosen.items():
        if id(sig) in roles:
            raise LogError(f"{path}: signal {sig.name!r} would be read as both {roles[id(sig)]} and {canon}; "
                           f"map one of them to another signal with --columns")
        roles[id(sig)] = canon
    if times and "t" not in chosen:
        bases = sorted({s.timebase for s in chosen.values() if s.timebase is not None})
        if len(bases) > 1:
            used = "; ".join(f"{b}: " + ", ".join(c for c, s in chosen.items() if s.timebase == b) for b in bases)
            raise LogError(f"{path}: the signals are on {len(bases)} time bases ({used}); a log needs one "
                           "(resample them onto one raster when recording or exporting)")
        if not bases:
            raise LogError(f"{path}: no time base for the signals")
        chosen = {"t": times[bases[0]], **chosen}
    factors = {c: unit_factor(s.unit, c, f"{path}: signal {s.name}") for c, s in chosen.items()}
    src = ArraySource(path, fmt, {c: s.data for c, s in chosen.items()}, {c: s.name for c, s in chosen.items()},
                      block_rows, closer=closer)
    src.factors = factors
    src.units = {c: s.unit for c, s in chosen.items() if s.unit}
    return src


class ChunkedVector:
    """A 1-D signal of ``n`` samples that a library hands out in consecutive chunks (an iterable of
    arrays, e.g. asammdf's ``iter_get``, pyarrow's ``iter_batches``, or a callable returning one, called
    when the signal is first read; ``name``: the file and signal for messages), as a sliceable vector for
    :class:`~piezo_uio.logs.blocks.ArraySource`: slices must come in order (as the source asks for them);
    only the chunks that cover the slice are held."""

    def __init__(self, chunks: Any, n: int, name: str):
        self._chunks = chunks  # an iterable of arrays, or a callable returning one (opened when first read)
        self._it: Any = None
        self.shape = (int(n),)
        self._name = name
        self._buf = np.empty(0)
        self._buf_start = 0  # sample index of self._buf[0]

    def __getitem__(self, sl: slice) -> np.ndarray:
        start, stop, _ = sl.indices(self.shape[0])
        if start < self._buf_start:
            raise LogError(f"{self._name}: read out of order")  # pragma: no cover - internal
        if self._it is None:
            self._it = iter(self._chunks() if callable(self._chunks) else self._chunks)
        parts = [self._buf[start - self._buf_start:]]
        have = self._buf_start + self._buf.shape[0]
        while have < stop:
            try:
                piece = np.asarray(next(self._it), dtype=np.float64).reshape(-1)
            except StopIteration:
                raise LogError(f"{self._name}: ends at sample {have} of {self.shape[0]}") from None
            parts.append(piece)
            have += piece.shape[0]
        buf = parts[0] if len(parts) == 1 else np.concatenate(parts)
        self._buf_start = start
        self._buf = buf
        return buf[: stop - start]


def ramp(t0: float, dt: float, n: int) -> "Ramp":
    """The time vector ``t0 + k * dt`` (k = 0 .. n-1), computed block by block (TDMS waveforms)."""
    return Ramp(float(t0), float(dt), int(n))


class Ramp:
    """``t0 + k * dt`` for k in 0 .. n-1 as a sliceable vector, nothing stored."""

    def __init__(self, t0: float, dt: float, n: int):
        self.t0, self.dt, self.shape = t0, dt, (n,)

    def __getitem__(self, sl: slice) -> np.ndarray:
        start, stop, _ = sl.indices(self.shape[0])
        return self.t0 + np.arange(start, stop, dtype=np.float64) * self.dt


def matrix_signals(var: str, arr: Any) -> list[Signal]:
    """The columns of an N x 5 / N x 7 matrix ``var`` (a .mat variable; ``data`` for a .npy array) as
    signals ``var:1`` .. ``var:k``, answering by default to the canonical names in the documented order
    t, Uy, Uz, y, z[, Fy, Fz]."""
    if arr.ndim == 2 and arr.shape[1] not in (5, 7) and arr.shape[0] in (5, 7):
        arr = arr.T  # a k x N matrix (one row per signal)
    return [Signal(f"{var}:{j + 1}", arr[:, j], aliases=(ALL_COLUMNS[j],)) for j in range(arr.shape[1])]
