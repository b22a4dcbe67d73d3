"""What every operator of :mod:`piezo_uio.hysteresis` shares: the input check, the hold of the last
finite input, the operator base class and scipy's lfilter (imported on first use)."""

from __future__ import annotations

from typing import Any

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.model.hysteresis_params import hysteresis_to_dict

__all__ = ["OperatorBase", "as_input", "held_input", "lfilter"]


def lfilter(*args, **kw):
    """scipy.signal.lfilter, imported when first needed (scipy.signal takes ~1 s to import: every
    command that reads a model would pay it)."""
    import scipy.signal

    return scipy.signal.lfilter(*args, **kw)


def as_input(u, what="u") -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 1:
        raise ModelError(f"{what}: expected a 1-D array of voltages, got shape {u.shape}")
    return u


def held_input(u: np.ndarray, before: float) -> np.ndarray:
    """u with every non-finite sample replaced by the last finite one (``before`` ahead of the first)."""
    fin = np.isfinite(u)
    idx = np.maximum.accumulate(np.where(fin, np.arange(u.size), -1))
    return np.where(idx >= 0, u[np.maximum(idx, 0)], before)


class OperatorBase:
    """An operator: ``run(u (N,)) -> g (N,)`` with the state kept between calls, ``reset()`` to rest,
    ``to_dict()`` the model-file entry of its parameters."""

    params: Any

    def _linear(self, u):
        """a_1 u with the last finite u held over non-finite samples (self.last_u carries over)."""
        a1 = getattr(self.params, "linear", 0.0)
        if a1 == 0.0 or u.size == 0:
            return 0.0
        uf = held_input(u, self.last_u)
        self.last_u = float(uf[-1])
        return a1 * uf

    def to_dict(self) -> dict:
        return hysteresis_to_dict(self.params)

    def __call__(self, u) -> np.ndarray:
        return self.run(u)
