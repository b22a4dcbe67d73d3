"""Documented bounds on inputs (docs/robustness.md): what a file or a sample may be before it is refused or
treated as invalid. One place, so that the readers, the observers and the documentation agree."""

from __future__ import annotations

__all__ = ["INPUT_LIMIT", "MODEL_OUTPUT_LIMIT", "MODEL_VOLTAGE_LIMIT", "MAX_LINE_BYTES", "MAT5_MAX_BYTES",
           "JSON_MAX_BYTES", "JSON_MAX_CONTAINERS", "JSON_MAX_STRINGS", "MAX_TRANSFER_ORDER", "MAX_HYSTERONS",
           "MAX_CELLS", "HEADER_MAX_BYTES"]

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

#: Model and observer files (JSON) larger than this are refused before parsing (16 MiB; a paper-size
#: observer file is about 40 kB, an identified model about 30 kB, four grids of MAX_CELLS cells about
#: 13 MB). The tool never writes a model or observer file it would refuse to read: beyond this it
#: writes without indentation, and refuses when even that is too large. With the two counts below, a
#: file of this size is parsed within a few hundred MB whatever it holds (tools/bench_hostile.py).
JSON_MAX_BYTES = 16 << 20
#: Arrays and objects of one JSON file at most (each costs about 60 bytes parsed, whatever its text: an
#: observer file holds a few hundred); counted from the brackets before parsing.
JSON_MAX_CONTAINERS = 100_000
#: Strings (keys included) of one JSON file at most (each about 60 bytes parsed; counted from the quotes
#: before parsing).
JSON_MAX_STRINGS = 200_000

#: Degree of a transfer function's denominator D_ij(s) at most (identify fits 3 or 4, at most 8; its
#: poles cost cubic time, the observer's states grow with it).
MAX_TRANSFER_ORDER = 20
#: Hysterons of one PI / asymmetric PI at most (identify: at most 200).
MAX_HYSTERONS = 10_000
#: Cells N of one Preisach / Everett grid at most (N (N + 1) / 2 weights: 125 250; identify fits 16 or 24;
#: the run time per sample grows as N squared).
MAX_CELLS = 500
#: export-header refuses a header larger than this (16 MiB, before writing it; four grids of MAX_CELLS
#: cells in double are about 13 MB).
HEADER_MAX_BYTES = 16 << 20
