"""The ASAM MDF log reader (``.mf4``, ``.mdf``, ``.dat`` from ControlDesk, CANape, INCA), with asammdf.

MDF4 and MDF3 (3.x, e.g. the 3.30 asammdf writes). Every channel that is not a master (time) channel is a
signal named as the file names it (ControlDesk writes paths: ``Model Root/Plant IO/Uy``, matched by the
last component), with its unit (the channel's, else its conversion's: MDF3 keeps it there); its time base
is the master channel of its channel group. The signals a log uses must share one group's time base;
a log that spreads them over several groups is refused naming the groups (export them onto one raster).
A group's records are read once, in fragments of 8 MB, and each channel's samples taken out of them
(asammdf ``get(data=fragment)``), so memory stays at a few blocks.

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


def _unit(ch: Any) -> str | None:
    """A channel's unit: its own (MDF4), else its conversion's (where MDF3 keeps it, and MDF4 may)."""
    conv = getattr(ch, "conversion", None)
    return getattr(ch, "unit", "") or (getattr(conv, "unit", "") if conv is not None else "") or None


def _frozen(frag: Any) -> Any:
    """A fragment whose record bytes stay as they are: asammdf may hand out a bytearray that it fills
    again when it reads the next fragment (seen with one data block larger than a fragment), while the
    channels still to read this fragment's samples hold it; such bytes are copied once (shared by the
    channels; which fragments asammdf refills is its own business, so every bytearray is copied)."""
    data = getattr(frag, "data", None)
    if isinstance(data, (bytearray, memoryview)):
        frag.data = bytes(data)
    return frag


def _clean(samples: Any, invalid: Any) -> Any:
    """Invalid samples (MDF4 invalidation bits) as NaN."""
    if invalid is not None and np.any(invalid):
        return np.where(invalid, np.nan, np.asarray(samples, dtype=np.float64))
    return samples


class _Group:
    """One channel group's records, read once fragment by fragment and shared by its channels: each
    channel takes its samples out of the fragments in turn, and a fragment is dropped when every channel
    being read has taken its samples (the channels of a log are read in step, block by block). Where
    asammdf has no fragment reader (``_load_data``) each channel iterates the records itself
    (``iter_get``: the same numbers, one pass over the records per channel)."""

    def __init__(self, mdf: Any, g: int):
        self.mdf, self.g = mdf, g
        inner = getattr(mdf, "_mdf", None)
        self.load = getattr(inner, "_load_data", None)
        self.it: Iterator[Any] | None = None
        self.fragments: list[Any] = []  # fragments still needed by some channel
        self.first = 0  # index of self.fragments[0]
        self.pos: dict[int, int] = {}  # channel to be read -> index of its next fragment
        self.record = 0  # bytes per record (set by _plain)

    def want(self, i: int) -> None:
        """Channel ``i`` will be read (fragments are kept until every such channel has read them)."""
        self.pos[i] = 0

    def samples(self, i: int) -> Iterator[Any]:
        if self.load is None or i not in self.pos:
            for samples, invalid in self.mdf.iter_get(group=self.g, index=i, samples_only=True, raw=False):
                yield _clean(samples, invalid)
            return
        while True:
            k = self.pos[i]
            while k - self.first >= len(self.fragments):
                if self.it is None:
                    self.it = iter(self.load(self.mdf.groups[self.g]))
                try:
                    self.fragments.append(_frozen(next(self.it)))
                except StopIteration:
                    return
            frag = self.fragments[k - self.first]
            self.pos[i] = k + 1
            low = min(self.pos.values())
            while self.first < low:  # every channel has taken this fragment's samples
                self.fragments.pop(0)
                self.first += 1
            offset = self._plain(i)
            data, count = self._records(frag)
            if offset is not None and data is not None and count >= 0 and len(data) == count * self.record:
                # a little-endian float64 at a fixed place in each record, no conversion, no invalidation
                # bits: a strided view of the records (what asammdf's get would copy out, byte for byte)
                yield np.ndarray((count,), dtype="<f8", buffer=data, offset=offset, strides=(self.record,))
                continue
            samples, invalid = self.mdf.get(group=self.g, index=i, data=frag, samples_only=True, raw=False,
                                            ignore_invalidation_bits=True)
            yield _clean(samples, invalid)

    def _records(self, frag: Any) -> tuple[Any, int]:
        """(the record bytes, the record count) of a fragment asammdf read: an MDF4 fragment object, or
        an MDF3 tuple (bytes, offset, ...) of whole records; (None, -1) when it is neither."""
        if isinstance(frag, tuple) and frag and isinstance(frag[0], (bytes, bytearray, memoryview)):
            n = len(frag[0])
            return (frag[0], n // self.record) if self.record and n % self.record == 0 else (None, -1)
        return getattr(frag, "data", None), getattr(frag, "record_count", -1)

    def _plain3(self, i: int) -> int | None:
        """As :meth:`_plain` for MDF3: a little-endian file's float64 (data type 3, 64 bits at a whole
        byte, no conversion or the 1:1 one) in a sorted group without record ids."""
        group = self.mdf.groups[self.g]
        ch = group.channels[i]
        inner = getattr(self.mdf, "_mdf", self.mdf)
        if getattr(group.data_group, "record_id_len", 1) or not getattr(group, "sorted", False):
            return None
        if getattr(getattr(inner, "identification", None), "byte_order", 1) != 0:
            return None
        conv = ch.conversion
        if conv is not None and getattr(conv, "conversion_type", None) != 65535:  # (65535: 1:1)
            return None
        if ch.data_type != 3 or ch.bit_count != 64 or ch.start_offset % 8:
            return None
        self.record = int(group.channel_group.samples_byte_nr)
        offset = int(ch.start_offset) // 8 + int(ch.additional_byte_offset)
        return offset if offset + 8 <= self.record else None

    def _plain(self, i: int) -> int | None:
        """The byte offset of channel ``i`` in a record when it is a plain little-endian float64 (MDF4 data
        type 4, 64 bits at bit 0, no conversion; a fixed-length or master channel) in a group without
        invalidation bytes; else None (asammdf decodes it). MDF3: :meth:`_plain3`."""
        group = self.mdf.groups[self.g]
        ch = group.channels[i]
        cg = group.channel_group
        version = str(getattr(self.mdf, "version", ""))
        if version.startswith("3"):
            return self._plain3(i)
        if not version.startswith("4") or getattr(cg, "invalidation_bytes_nr", 1):
            return None
        if (ch.data_type, ch.bit_count, ch.bit_offset, ch.conversion, ch.channel_type) not in \
                ((4, 64, 0, None, 0), (4, 64, 0, None, 2)):
            return None
        self.record = int(cg.samples_byte_nr)
        return int(ch.byte_offset) if ch.byte_offset + 8 <= self.record else None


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
        keys: dict[int, tuple[_Group, int]] = {}  # id of a signal's vector -> its group reader and channel
        for g, group in enumerate(mdf.groups):
            n = int(group.channel_group.cycles_nr)
            master = mdf.masters_db.get(g)
            if master is None or n == 0:
                continue
            base = _group_name(mdf, g)
            reader = _Group(mdf, g)

            def chunks(i: int = master, reader: _Group = reader) -> Any:
                return reader.samples(i)

            tch = group.channels[master]
            times[base] = Signal(tch.name, ChunkedVector(chunks, n, f"{path}: {base} time"), _unit(tch), base)
            keys[id(times[base].data)] = (reader, master)
            for i, ch in enumerate(group.channels):
                if i == master or not ch.name:
                    continue

                def chunks_i(i: int = i, reader: _Group = reader) -> Any:
                    return reader.samples(i)

                signals.append(Signal(ch.name, ChunkedVector(chunks_i, n, f"{path}: signal {ch.name}"),
                                      _unit(ch), base))
                keys[id(signals[-1].data)] = (reader, i)
        src = signal_source(path, "mdf", signals, mapping, block_rows, required, times=times, closer=close)
        for vec in src.vectors.values():  # the channels the log reads share their groups' fragments
            reader, i = keys[id(vec)]
            reader.want(i)
        return src
    except LogError:
        close()
        raise
    except Exception as exc:  # a corrupt file: one line naming it
        close()
        raise LogError(f"{path}: not a readable MDF log ({type(exc).__name__}: {shorten(str(exc), 80)})") from None
