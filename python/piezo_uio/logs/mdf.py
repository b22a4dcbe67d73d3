"""The ASAM MDF log reader (``.mf4``, ``.mdf``, ``.dat`` from ControlDesk, CANape, INCA), with asammdf.

Every channel that is not a master (time) channel is a signal named as the file names it (ControlDesk
writes paths: ``Model Root/Plant IO/Uy``, matched by the last component), with its unit; its time base
is the master channel of its channel group. The signals a log uses must share one group's time base;
a log that spreads them over several groups is refused naming the groups (export them onto one raster).
Each channel is read in the chunks asammdf hands out (``iter_get``), so memory stays at a few blocks.

asammdf is an optional dependency: ``pip install 'piezo_uio[lab]'``.
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, os_error, shorten
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import ChunkedVector, Signal, signal_source

__all__ = ["open_mdf"]

_FRAGMENT_BYTES = 8 << 20  # asammdf reads a group's records in fragments of this size (memory per signal)


def _import_asammdf(path: str) -> Any:
    try:
        import asammdf
    except ImportError:
        raise LogError(f"{path}: reading MDF files needs asammdf: pip install 'piezo_uio[lab]'") from None
    return asammdf


def _group_name(mdf: Any, g: int) -> str:
    """How a channel group is named in messages: its acquisition name, else "group N" (0-based)."""
    cg = mdf.groups[g].channel_group
    name = getattr(cg, "acq_name", "") or ""
    return f"group {g} ({name})" if name else f"group {g}"


def _samples(mdf: Any, g: int, i: int) -> Iterator[Any]:
    """The samples of channel ``i`` of group ``g`` in asammdf's chunks (conversions applied); invalid
    samples (MDF4 invalidation bits) are NaN."""
    for samples, invalid in mdf.iter_get(group=g, index=i, samples_only=True, raw=False):
        if invalid is not None and np.any(invalid):
            samples = np.where(invalid, np.nan, np.asarray(samples, dtype=np.float64))
        yield samples


def open_mdf(path: str, mapping: Mapping[str, str], block_rows: int,
             required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of an MDF log (blocks of ``block_rows`` samples)."""
    asammdf = _import_asammdf(path)
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise os_error(path, "open", exc) from None
    try:
        # from an open file, not a path: asammdf then reads the records it needs instead of memory-mapping
        # the whole file (whose pages would all become resident as the log is read)
        mdf = asammdf.MDF(stream)
    except Exception as exc:
        stream.close()
        raise LogError(f"{path}: not a readable MDF file ({shorten(str(exc) or type(exc).__name__, 80)})") from None

    def close() -> None:
        try:
            mdf.close()
        finally:
            stream.close()

    try:
        mdf.configure(read_fragment_size=_FRAGMENT_BYTES)
        signals: list[Signal] = []
        times: dict[str, Signal] = {}
        for g, group in enumerate(mdf.groups):
            n = int(group.channel_group.cycles_nr)
            master = mdf.masters_db.get(g)
            if master is None or n == 0:
                continue
            base = _group_name(mdf, g)

            def chunks(g: int = g, i: int = master) -> Any:
                return _samples(mdf, g, i)

            tch = group.channels[master]
            times[base] = Signal(tch.name, ChunkedVector(chunks, n, f"{path}: {base} time"), tch.unit or None, base)
            for i, ch in enumerate(group.channels):
                if i == master or not ch.name:
                    continue

                def chunks_i(g: int = g, i: int = i) -> Any:
                    return _samples(mdf, g, i)

                signals.append(Signal(ch.name, ChunkedVector(chunks_i, n, f"{path}: signal {ch.name}"),
                                      ch.unit or None, base))
        return signal_source(path, "mdf", signals, mapping, block_rows, required, times=times, closer=close)
    except LogError:
        close()
        raise
    except Exception as exc:  # a corrupt file: one line naming it
        close()
        raise LogError(f"{path}: not a readable MDF log ({type(exc).__name__}: {shorten(str(exc), 80)})") from None
