"""The conventions every part of piezo_uio shares: transfer keys and their index maps, units, the
runtime input vector, the hysteresis kinds and their size limits (docs/hysteresis.md).

Transfer key ``ij`` is output i (y, z) driven by input j (Uy / Fy, Uz / Fz); the four transfers are
always taken in ``TRANSFERS`` order, so column t of g = Gamma(U) (N, 4) and block t of a realisation
belong to ``TRANSFERS[t]``.
"""

from __future__ import annotations

import numpy as np

from piezo_uio.errors import ModelError

__all__ = [
    "TRANSFERS",
    "UNITS",
    "RUNTIME_INPUTS",
    "KINDS",
    "CELL_KINDS",
    "KIND_CODE",
    "MAX_POLY",
    "MAX_CREEP_MODES",
    "EVERETT_EXTRA_MEMORY",
    "DC_GAIN_TOLERANCE",
    "input_index",
    "output_index",
    "force_input_matrix",
]

TRANSFERS = ("yy", "yz", "zy", "zz")
#: the units of every model and observer file (fixed: piezo_uio works in s, V, um, mN)
UNITS = {"time": "s", "voltage": "V", "displacement": "um", "force": "mN", "compliance": "um/mN"}
#: length of the observer's runtime input u = [y, z, g_yy, g_yz, g_zy, g_zz]
RUNTIME_INPUTS = 2 + len(TRANSFERS)

KINDS = ("pi", "api", "preisach", "everett")
CELL_KINDS = ("preisach", "everett")  #: kinds on a grid of cells (edges, weights mu_ij, linear)
KIND_CODE = {"pi": 1, "api": 2, "preisach": 3, "everett": 4}  #: piezo_uio::HysteresisKind of the C++ core
MAX_POLY = 3  #: api: at most the coefficients a_2 .. a_4
MAX_CREEP_MODES = 4
EVERETT_EXTRA_MEMORY = 34  #: everett memory capacity M = N + 34 turning points

#: relative DC-gain tolerance of "already normalised" (|D_ij(0) - 1| <= this: D_ij is left as it is)
DC_GAIN_TOLERANCE = 1e-9

_AXIS_INDEX = {"y": 0, "z": 1}


def _check_key(key: str) -> None:
    if key not in TRANSFERS:
        raise ModelError(f"unknown transfer key {key!r} (expected one of {', '.join(TRANSFERS)})")


def input_index(key: str) -> int:
    """Input index j of transfer key ij (y -> 0: Uy / Fy, z -> 1: Uz / Fz)."""
    _check_key(key)
    return _AXIS_INDEX[key[1]]


def output_index(key: str) -> int:
    """Output index i of transfer key ij (y -> 0, z -> 1)."""
    _check_key(key)
    return _AXIS_INDEX[key[0]]


def force_input_matrix(compliance) -> np.ndarray:
    """E (4, 2) of the plant input v = g + E F: row t = TRANSFERS[t] = ij holds -s_ij in column j,
    E = [[-s_yy, 0], [0, -s_yz], [-s_zy, 0], [0, -s_zz]] for compliance s [[s_yy, s_yz], [s_zy, s_zz]]."""
    s = np.asarray(compliance, dtype=float)
    e = np.zeros((len(TRANSFERS), 2))
    for t, key in enumerate(TRANSFERS):
        e[t, input_index(key)] = -s[output_index(key), input_index(key)]
    return e
