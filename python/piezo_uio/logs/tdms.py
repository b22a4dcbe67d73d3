"""The LabVIEW TDMS log reader, with npTDMS.

Every channel is a signal named ``group/channel`` (matched by the channel name), with its
``unit_string``. The time of a waveform channel is ``wf_start_offset + k * wf_increment`` (its time base
named by the increment, so channels recorded at different rates are refused); a group without waveform
properties needs a time channel ``t`` or ``time``. The file is opened in streaming mode and each block is
read with ``read_data(offset, length)``: memory stays at a few blocks.

npTDMS is an optional dependency: ``pip install 'piezo_uio[lab]'``.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, shorten
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import Signal, ramp, signal_source

__all__ = ["open_tdms"]


class _TdmsVector:
    """A TDMS channel as a sliceable vector, read by ``read_data(offset, length)``."""

    def __init__(self, channel: Any):
        self.channel = channel
        self.shape = (len(channel),)

    def __getitem__(self, sl: slice) -> np.ndarray:
        start, stop, _ = sl.indices(self.shape[0])
        return np.asarray(self.channel.read_data(start, stop - start), dtype=np.float64)


def open_tdms(path: str, mapping: Mapping[str, str], block_rows: int,
              required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of a TDMS log (blocks of ``block_rows`` samples)."""
    try:
        from nptdms import TdmsFile
    except ImportError:
        raise LogError(f"{path}: reading TDMS files needs npTDMS: pip install 'piezo_uio[lab]'") from None
    try:
        tdms = TdmsFile.open(path)
    except Exception as exc:
        raise LogError(f"{path}: not a readable TDMS file ({shorten(str(exc) or type(exc).__name__, 80)})") from None
    try:
        signals: list[Signal] = []
        times: dict[str, Signal] = {}
        for group in tdms.groups():
            for ch in group.channels():
                if ch.dtype is None or np.dtype(ch.dtype).kind not in "biuf":
                    continue
                props = ch.properties
                unit = props.get("unit_string") or None
                name = f"{group.name}/{ch.name}"
                base = None
                if "wf_increment" in props:
                    dt = float(props["wf_increment"])
                    t0 = float(props.get("wf_start_offset", 0.0))
                    base = f"wf_increment {dt:.9g} s, wf_start_offset {t0:.9g} s, {len(ch)} samples"
                    times.setdefault(base, Signal(f"{name} (waveform time)", ramp(t0, dt, len(ch)), None, base))
                signals.append(Signal(name, _TdmsVector(ch), unit, base))
        if not times:  # no waveform: the time is a channel
            for s in signals:
                s.timebase = None
        return signal_source(path, "tdms", signals, mapping, block_rows, required, times=times or None,
                             closer=tdms.close)
    except LogError:
        tdms.close()
        raise
    except Exception as exc:  # a corrupt file: one line naming it
        tdms.close()
        raise LogError(f"{path}: not a readable TDMS log ({type(exc).__name__}: {shorten(str(exc), 80)})") from None
