"""piezo_uio compiled core (bindings/): PI / Preisach / everett / creep front end, 2-DoF plant, observer
runtime (bindings/estimation.cpp), and the log kernels (bindings/log_kernels.cpp).

Shapes are given in the docstrings: (N, 2) means N rows of two columns. Array arguments are converted
to float64 (uint8 for flags) when they are not already; the batch calls release the GIL. The classes
of one kind (PlantPaper, PlantPaperFloat, ...) share their methods: the private bases below exist in
this stub only.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]
_U8 = npt.NDArray[np.uint8]
_ArrayLike = npt.ArrayLike
_PIParams = Sequence[tuple[_ArrayLike, _ArrayLike]]  # 4 (thresholds [V], weights [um/V]): yy, yz, zy, zz
_Transfers = Sequence[dict[str, Any]]  # 4 transfer dicts (yy, yz, zy, zz) of docs/hysteresis.md

__version__: str
PAPER_STATES: int  # 12: 4 transfers of order 3
PAPER_HYSTERONS: int  # 15 per PI
PAPER_OBSERVER_STATES: int  # 20 internal observer states (designs are zero-padded)
INPUT_LIMIT: float  # |U| [V], |y|, |z| [um] beyond it: treated as not finite
GENERAL_PREISACH_CELLS: int  # 32
GENERAL_EVERETT_CELLS: int  # 32
MAX_CREEP_MODES: int  # 4

# ---- estimation ------------------------------------------------------------------------------------

class PrandtlIshlinskii:
    """Classical Prandtl-Ishlinskii operator (Eq. 7): Gamma(u)[k] = sum_i w_i play(u; r_i)[k],
    play: s[k] = max(u[k] - r, min(u[k] + r, s[k-1])), s[-1] = 0."""

    def __init__(self, thresholds: _ArrayLike, weights: _ArrayLike) -> None:
        """thresholds (n,) [V], weights (n,) [output unit / V]."""
    def step(self, u: float) -> float:
        """One sample (a non-finite u holds the state)."""
    def run(self, u: _ArrayLike) -> _F64:
        """Batch over a 1-D array u (N,) -> (N,) (loop in C++); state carries over."""
    def reset(self) -> None: ...
    def inverse(self) -> PrandtlIshlinskii:
        """The exact inverse operator (a classical PI), zero initial states."""
    def set_state(self, state: _ArrayLike) -> None:
        """Play states (n,), finite."""
    @property
    def thresholds(self) -> _F64: ...
    @property
    def weights(self) -> _F64: ...
    @property
    def state(self) -> _F64: ...
    @property
    def output(self) -> float: ...
    def __len__(self) -> int: ...

def play_outputs(u: _ArrayLike, thresholds: _ArrayLike, initial: _ArrayLike) -> _F64:
    """Play outputs (N, n) of Eq. 6 from the states ``initial``; a non-finite u[k] holds every play
    (bit for bit the numpy scan of piezo_uio.hysteresis.play)."""

def everett_moving_columns(a: _ArrayLike, b: _ArrayLike, sign: _ArrayLike, edges: _ArrayLike, filter_b: _ArrayLike,
                           filter_a: _ArrayLike, rows: _ArrayLike, level: _ArrayLike | None = None,
                           frozen: _ArrayLike | None = None, input: _ArrayLike | None = None) -> _F64:
    """The everett fit's columns (len(rows), N (N + 1) / 2): sign times the cell fractions of E(a, b),
    plus frozen[level] when given (the frozen part per cell), each through the filter (b, a) from rest,
    at the rows (lfilter's numbers to rounding); with ``input``, one more column: the input through the
    filter at the rows."""

def pi_columns(u: _ArrayLike, thresholds: _ArrayLike, initial: _ArrayLike, filter_b: _ArrayLike,
               filter_a: _ArrayLike, rows: _ArrayLike) -> _F64:
    """The PI fit's columns (len(rows), n): the play outputs of Eq. 6 from the states ``initial`` (a
    non-finite u[k] holds every play), each through the filter (b, a) from rest, at the rows."""

def poly_columns(u: _ArrayLike, powers: _ArrayLike, filter_b: _ArrayLike, filter_a: _ArrayLike,
                 rows: _ArrayLike) -> _F64:
    """The asymmetric PI's polynomial columns (len(rows), len(powers)): u^p through the filter (b, a)
    from rest, at the rows."""

def play_sum(u: _ArrayLike, thresholds: _ArrayLike, weights: _ArrayLike, initial: _ArrayLike) -> tuple[_F64, _F64]:
    """(g (N,), final states (n,)): the PI output of the plays from the states ``initial`` (a non-finite
    u[k] holds every play), without the (N, n) play outputs."""

def play_forget_sample(u: _ArrayLike, thresholds: _ArrayLike) -> int:
    """The first sample of u from which the plays no longer depend on their initial state, or len(u)."""

def InversePrandtlIshlinskii(thresholds: _ArrayLike, weights: _ArrayLike) -> PrandtlIshlinskii:
    """The inverse (a PrandtlIshlinskii) of the PI with these thresholds and weights, for feedforward
    compensation."""

class Hysteresis:
    """The front end g = Gamma(U) of model file version 2 (docs/hysteresis.md): per transfer (yy, yz, zy,
    zz; each driven by U_j) a pi / api / preisach / everett operator and optional creep."""

    def __init__(self, transfers: _Transfers, Ts: float) -> None:
        """The four transfer dicts in that order and the sample time Ts [s]."""
    def step(self, Uy: float, Uz: float) -> _F64:
        """One sample: U [V] -> g (4,) [um] (a non-finite U_j holds its transfers)."""
    def run(self, U: _ArrayLike) -> _F64:
        """Batch: U (N, 2) [V] -> g (N, 4) [um] (yy, yz, zy, zz); state carries over between calls."""
    def reset(self) -> None: ...
    @property
    def output(self) -> _F64:
        """g (4,) [um] of the last sample."""
    @property
    def kinds(self) -> list[str]:
        """The four kinds: 'pi', 'api', 'preisach' or 'everett'."""
    @property
    def creep_modes(self) -> list[int]: ...

class HysteresisTransfer:
    """One transfer's operator of the front end (Hysteresis): a pi / api / preisach / everett operator and
    optional creep, from one transfer dict and Ts [s]; start(prefix) leads it into the state of an
    earlier excursion (piezo_uio.hysteresis.initial_state)."""

    def __init__(self, transfer: dict[str, Any], Ts: float) -> None:
        """One transfer dict of docs/hysteresis.md and the sample time Ts [s]."""
    def start(self, prefix: _ArrayLike) -> None:
        """Reset, run the prefix (N,) [V], then the creep modes at their fixed point (settle); an empty
        prefix: reset."""
    def step(self, u: float) -> float:
        """One sample: u [V] -> g [um] (a non-finite u holds the hysteresis, the creep runs on)."""
    def run(self, u: _ArrayLike) -> _F64:
        """Batch: u (N,) [V] -> g (N,) [um]; state carries over."""
    def run_rows(self, u: _ArrayLike, filter_b: _ArrayLike, filter_a: _ArrayLike, rows: _ArrayLike) -> _F64:
        """Batch: u (N,) [V] -> D[g] at rows (len(rows),) [um], D = (b, a) at rest on g[0] before the
        first sample (g[0] + lfilter(b, a, g - g[0])); state carries over."""
    def reset(self) -> None: ...
    @property
    def output(self) -> float:
        """g [um] of the last sample."""
    @property
    def kind(self) -> str:
        """'pi', 'api', 'preisach' or 'everett'."""
    @property
    def creep_state(self) -> _F64:
        """The creep modes z_m [um] (empty without creep)."""

class _Plant:
    """2-DoF plant of Eq. 1 (discrete, exact ZOH): see piezo_uio.Plant."""

    def step(self, Uy: float, Uz: float, Fy: float = 0.0, Fz: float = 0.0) -> tuple[float, float, int]:
        """One sample: returns (y, z, status) [um]."""
    def simulate(self, U: _ArrayLike, F: _ArrayLike | None = None) -> tuple[_F64, _U8]:
        """Batch: U (N, 2) [V], F (N, 2) [mN] or None -> (delta (N, 2) [um], status (N,) uint8)."""
    def reset(self) -> None: ...
    @property
    def state(self) -> _F64:
        """x[k+1] (padded size)."""
    @property
    def gamma(self) -> _F64:
        """g[k] (4,) [um]."""
    @property
    def order(self) -> int: ...

class _ClassicalPlant(_Plant):
    def __init__(self, Ad: _ArrayLike, Bd: _ArrayLike, C: _ArrayLike, E: _ArrayLike, hysteresis: _PIParams) -> None:
        """Ad (n, n), Bd (n, 4), C (2, n), E (4, 2); hysteresis: 4 (thresholds, weights) pairs."""

class _GeneralPlant(_Plant):
    def __init__(self, Ad: _ArrayLike, Bd: _ArrayLike, C: _ArrayLike, E: _ArrayLike, hysteresis: _Transfers,
                 Ts: float) -> None:
        """Ad (n, n), Bd (n, 4), C (2, n), E (4, 2); hysteresis: 4 transfer dicts; Ts [s]."""

class PlantPaper(_ClassicalPlant): ...  # double, 12 states, 15 hysterons
class PlantPaperFloat(_ClassicalPlant): ...  # float, 12 states, 15 hysterons
class PlantDynamic(_ClassicalPlant): ...  # double, any sizes
class PlantGeneral(_GeneralPlant): ...  # double, any sizes
class PlantGeneralFloat(_GeneralPlant): ...  # float, 12 states, 15 hysterons, 32 cells, 4 creep modes

class _Observer:
    """Observer runtime (see piezo_uio.Estimator)."""

    def step(self, Uy: float, Uz: float, y: float, z: float) -> int:
        """One sample; returns the status flags."""
    def run(self, U: _ArrayLike, delta: _ArrayLike, with_state: bool = True) -> tuple[_F64, _F64, _F64, _U8]:
        """Batch: U (N, 2) [V], delta (N, 2) [um] -> (F_hat (N, 2), delta_hat (N, 2), x_hat (N, nx), status
        (N,) uint8). State carries over between calls (chunked logs)."""
    def run_rows(self, t: _ArrayLike, U: _ArrayLike, delta: _ArrayLike, with_state: bool = True,
                 out: _F64 | None = None, status: _U8 | None = None, F: _ArrayLike | None = None,
                 errors: _F64 | None = None) -> tuple[_F64, _U8]:
        """As run, into the rows of the estimate output: t (N,), U (N, 2), delta (N, 2) (any strides) ->
        (rows (N, 6 + nx) = [t, F_hat, delta_hat, x_hat, valid (1.0 / 0.0)], status (N,) uint8). out /
        status: C-contiguous float64 (M >= N, 6 + nx) / uint8 (M >= N,) buffers to fill; F (N, 2) with
        errors (6,) float64: [count y, count z, sum sq y, sum sq z, max y, max z] accumulated."""
    def reset(self) -> None: ...
    def start_at_rest(self, vy: float, vz: float, settle_samples: int, y_rest: float = ...,
                      z_rest: float = ...) -> None:
        """Reset into the remanent state of an earlier excursion (vy, vz) [V] at rest, then settle_samples
        samples at U = 0 on the displacement at rest (y_rest, z_rest) [um] (NaN: the state's own remanent
        displacement). ValueError (the core's StartStatus) when refused."""
    def find_rest_excursion(self, y: float, z: float, lo: tuple[float, float],
                            hi: tuple[float, float]) -> tuple[tuple[float, float], tuple[float, float]]:
        """The earlier excursion (vy, vz) [V] in [lo, hi] whose remanent displacement explains (y, z) [um]
        at rest -> ((vy, vz), (rem_y, rem_z)); the observer is left reset."""
    @property
    def force(self) -> _F64:
        """F_hat[k] (2,) [mN]."""
    @property
    def displacement(self) -> _F64:
        """delta_hat[k] (2,) [um]."""
    @property
    def state(self) -> _F64:
        """x_hat[k] (nx,)."""
    @property
    def internal_state(self) -> _F64:
        """w[k+1] (padded size)."""
    @property
    def internal_size(self) -> int: ...
    @property
    def model_order(self) -> int: ...

class _ClassicalObserver(_Observer):
    def __init__(self, Ao: _ArrayLike, Bo: _ArrayLike, Co: _ArrayLike, Do: _ArrayLike, Cp: _ArrayLike,
                 Dp: _ArrayLike, hysteresis: _PIParams) -> None:
        """Ao (nw, nw), Bo (nw, 6), Co (4 + nx, nw), Do (4 + nx, 6), Cp (2, nw), Dp (2, 4); hysteresis: 4
        (thresholds, weights) pairs."""

class _GeneralObserver(_Observer):
    def __init__(self, Ao: _ArrayLike, Bo: _ArrayLike, Co: _ArrayLike, Do: _ArrayLike, Cp: _ArrayLike,
                 Dp: _ArrayLike, hysteresis: _Transfers, Ts: float) -> None:
        """The matrices as for ObserverPaper; hysteresis: 4 transfer dicts; Ts [s]."""

class ObserverPaper(_ClassicalObserver): ...  # double, nw <= 20, nx <= 12, 15 hysterons
class ObserverPaperFloat(_ClassicalObserver): ...  # float, the same sizes
class ObserverDynamic(_ClassicalObserver): ...  # double, any sizes
class ObserverGeneral(_GeneralObserver): ...  # double, any sizes
class ObserverGeneralFloat(_GeneralObserver): ...  # float, paper sizes, 32 cells, 4 creep modes

# ---- log kernels -----------------------------------------------------------------------------------

def block_summary(t: _ArrayLike, U: _ArrayLike, delta: _ArrayLike,
                  F: _ArrayLike | None) -> tuple[float, float, bool, bool, bool, float, float]:
    """One pass over a log block, t (N,), U, delta, F (N, 2) of any strides: (min and max sample interval
    (NaN if one is not a number), U all finite, delta all finite, F all finite (True when F is None), min
    U, max U)."""

def error_sums(F: _ArrayLike, F_hat: _ArrayLike,
               valid: _ArrayLike) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Per-axis (count, sum of squares, max |F_hat - F|) over rows with valid != 0 and a finite error;
    F, F_hat (N, 2) of any strides, valid (N,)."""

def format_estimate_csv(t: _ArrayLike, blocks: Sequence[_ArrayLike], valid: _ArrayLike, t_digits: int = 12,
                        digits: int = 9, threads: int = 2) -> list[bytes]:
    """CSV rows 't,<block columns>,valid' (t (N,), blocks (N,) or (N, k), valid (N,)) as bytes to be
    concatenated."""

def format_estimate_rows(rows: _ArrayLike, t_digits: int = 12, digits: int = 9, threads: int = 2,
                         out: Any = None) -> list[bytes] | list[tuple[int, int]]:
    """CSV of the rows [t, values..., valid] of an (N, k) array: bytes to be concatenated, or with out (a
    writeable byte buffer of estimate_rows_capacity(N, k, threads) bytes) its (offset, length) parts."""

def estimate_rows_capacity(n: int, k: int, threads: int = 2) -> int:
    """Bytes format_estimate_rows needs in its out buffer for n rows of k columns."""

def parse_csv_block(buf: Any, lo: int, end: int, col_index: Sequence[int], n_fields: int, delimiter: str,
                    threads: int = 2, out: _F64 | None = None) -> _F64 | None:
    """The data rows of buf[lo:end] as a float64 array (n_rows, 7) [t, Uy, Uz, y, z, Fy, Fz], or None
    unless every line is a plain data row (the caller then falls back to the slower parsers)."""
