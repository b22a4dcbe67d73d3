"""Creep (docs/hysteresis.md, "creep"): first-order modes after a hysteresis operator, run by
scipy.signal.lfilter."""

from __future__ import annotations

import math

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.base import OperatorBase, lfilter
from piezo_uio.model.hysteresis_params import CreepParams

__all__ = ["CreepOperator"]


class CreepOperator(OperatorBase):
    """h = hysteresis(u); z_m[k] = a_m z_m[k-1] + (1 - a_m) h[k]; g = h + sum c_m z_m."""

    def __init__(self, inner: OperatorBase, creep: CreepParams, sample_time: float):
        ts = float(sample_time)
        if not (ts > 0 and math.isfinite(ts)):
            raise ModelError(f"creep: sample_time must be > 0, got {sample_time!r}")
        self.inner = inner
        self.creep = creep
        self.sample_time = ts
        self.a = np.exp(-ts / creep.time_constants)
        self.reset()

    @property
    def params(self):
        return self.inner.params

    def reset(self) -> None:
        self.inner.reset()
        self.z = np.zeros(self.a.size)

    def run(self, u) -> np.ndarray:
        h = self.inner.run(u)
        g = h.copy()
        for m, (a, c) in enumerate(zip(self.a, self.creep.gains)):
            zm, zf = lfilter([1.0 - a], [1.0, -a], h, zi=[a * self.z[m]])
            if zm.size:
                self.z[m] = zm[-1]
            g += c * zm
        return g
