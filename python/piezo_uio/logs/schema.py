"""The log schema: the canonical columns, their units, and the types a reader hands on.

Log contents (DESIGN.md section 4), units s, V, um, mN:

    t            time (s), finite and strictly increasing, uniform sample time
    Uy, Uz       actuator voltages (V)                       -> ``LogChunk.U``     (n, 2)
    y, z         tip displacements (um)                      -> ``LogChunk.delta`` (n, 2)
    Fy, Fz       reference force sensor (mN), optional       -> ``LogChunk.F``     (n, 2) or None

NaN, inf or empty cells in U, y, z, F are not errors: they are *invalid samples* (``LogChunk.valid`` is
False where U or delta is not finite; the observer holds there) and are counted in :class:`LogStats`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["REQUIRED", "OPTIONAL", "ALL_COLUMNS", "NPY_COLUMNS", "VOLTAGE_LIMIT", "LogChunk", "LogInfo",
           "LogStats"]

REQUIRED: tuple[str, ...] = ("t", "Uy", "Uz", "y", "z")
OPTIONAL: tuple[str, ...] = ("Fy", "Fz")
ALL_COLUMNS: tuple[str, ...] = REQUIRED + OPTIONAL
#: Column order of the binary .npy format (2-D float64 array, 5 or 7 columns).
NPY_COLUMNS: tuple[str, ...] = ALL_COLUMNS

VOLTAGE_LIMIT = 10.0  #: |U| beyond this (V) is reported as a warning


@dataclass
class LogChunk:
    """A block of consecutive samples (float64 arrays).

    t (n,) s; U (n, 2) [Uy, Uz] V; delta (n, 2) [y, z] um; F (n, 2) [Fy, Fz] mN or None when the log has no
    force column (a missing one of the two is NaN); first_row: 0-based index of the first sample in the log
    (after resampling, in the resampled sequence); lines (n,) int64 1-based source line numbers for CSV
    (None for other formats and after resampling).
    """

    t: np.ndarray
    U: np.ndarray
    delta: np.ndarray
    F: np.ndarray | None
    first_row: int
    lines: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """(n,) bool: True where U and delta are all finite (the observer's input is usable)."""
        return np.isfinite(self.U).all(axis=1) & np.isfinite(self.delta).all(axis=1)


@dataclass
class LogInfo:
    """What is known about a log after :func:`open_log` (before the data are streamed).

    format: "csv", "mat-v5", "mat-v7.3", "npy", "mdf", "tdms", "hdf5", "parquet" or "feather"; n_samples: exact count, or None for CSV before the end
    (``n_samples_estimate`` is then from the file size); sample_time: of the data as yielded (the expected
    one when resampled); raw_sample_time: estimated from the file; columns: canonical name -> name in the
    file for every column found; has_force: whether Fy or Fz exists; units: canonical name -> the unit
    the file gives for it (the values are converted to s, V, um, mN).
    """

    path: str
    format: str
    n_samples: int | None
    n_samples_estimate: int
    sample_time: float
    raw_sample_time: float
    t_start: float
    has_force: bool
    columns: dict[str, str]
    resampled: bool = False
    units: dict[str, str] = field(default_factory=dict)  #: canonical -> unit given by the file (converted)


@dataclass
class LogStats:
    """Counts over the samples yielded so far (complete once the reader is exhausted)."""

    n_samples: int = 0
    n_invalid: int = 0  #: samples where U or delta is not finite (valid == 0)
    non_finite: dict[str, int] = field(default_factory=dict)  #: column -> count of NaN/inf values
    over_voltage: dict[str, int] = field(default_factory=dict)  #: Uy/Uz -> count of |U| > 10 V
    max_abs_voltage: dict[str, float] = field(default_factory=dict)
    duration: float = 0.0  #: t_last - t_first (s)
