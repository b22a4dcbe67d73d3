"""Documented bounds on inputs (docs/robustness.md): what a file or a sample may be before it is refused or
treated as invalid. One place, so that the readers, the observers and the documentation agree."""

from __future__ import annotations

__all__ = ["INPUT_LIMIT", "MODEL_OUTPUT_LIMIT", "MODEL_VOLTAGE_LIMIT", "MAX_LINE_BYTES", "MAT5_MAX_BYTES",
           "JSON_MAX_BYTES"]

#: |U| [V] or |y|, |z| [um] beyond this is not a measurement of a piezo actuator (stroke +-50 um, drive
#: +-10 V to a few 100 V): the observers (C++ ``piezo_uio::kInputLimit``, the C API, the Python
#: references) treat such a finite sample like a NaN one: voltage held, displacement predicted.
INPUT_LIMIT = 1e6

#: A model's hysteresis Gamma_ij may reach at most this [um] for any voltage |U| <= INPUT_LIMIT (creep
#: included): beyond it the products the plant and the observers form (the state, the gains times the
#: state, the squares of the error sums) can overflow. No piezo model comes near it (a PI of 10 um/V gives
#: 1e7 um at 1e6 V); the bound only keeps numbers that would end in inf or NaN rows out at load.
MODEL_OUTPUT_LIMIT = 1e100

#: Thresholds and edges of a hysteresis operator [V] lie within +-this; Everett cells are at least
#: 1e-12 of this wide relative to their edges (see ``model.hysteresis_params.check_params``).
MODEL_VOLTAGE_LIMIT = 1e12

#: A CSV log line (header, comment or row) longer than this many bytes (without its line break) is an
#: error naming the line: a log row is under 200 bytes, so a longer "line" is a file without line
#: breaks (a NUL-filled tail of a crashed, preallocated log, CR-only line ends, a binary file,
#: /dev/zero). Reading stops there: time and memory stay linear in the file size whatever the content.
#: (The one exception: a longer line that is nonetheless a valid data row, e.g. a number padded with a
#: megabyte of spaces, may be accepted by the fast parsers; it costs linear time too.)
MAX_LINE_BYTES = 1 << 20

#: MATLAB v5 logs are read whole: the numeric variables wanted (t, U, y, z, F) may hold at most this
#: many bytes as float64 (512 MiB: 13 M samples of 5 columns); their sizes are checked from the headers
#: before anything is decompressed, and a compressed element is never inflated beyond its declared size.
#: Longer logs: MATLAB v7.3 (HDF5), CSV or .npy, which are streamed.
MAT5_MAX_BYTES = 512 << 20

#: Model and observer files (JSON) larger than this are refused before parsing (64 MiB; a paper-size
#: observer file is about 40 kB).
JSON_MAX_BYTES = 64 << 20
