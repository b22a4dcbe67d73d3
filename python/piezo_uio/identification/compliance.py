"""The compliance s_p from the push logs (paper Section 3.3).

push-y, push-z: U = 0 and slow pushes on one axis, with the reference force sensor (Fy, Fz). All four
compliances s_ij by least squares on the quasi-static samples (``y = off - s_yy Fy - s_yz Fz``,
``z = off - s_zy Fy - s_zz Fz``, one offset per log and output), with standard errors from the
residuals (computed on samples decimated to be about independent).
"""

from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np

from piezo_uio.errors import PiezoUIOError

__all__ = ["quasi_static", "fit_compliance", "known_compliance"]


def quasi_static(F, Ts, frac=0.02, window_s=0.005):
    """Samples where the force (smoothed over ``window_s``) changes by less than ``frac`` of its range
    per ``window_s``."""
    k = max(1, int(round(window_s / Ts)))
    ker = np.ones(k) / k
    out = np.ones(F.shape[0], bool)
    for j in range(F.shape[1]):
        f = np.convolve(F[:, j], ker, mode="same")
        rate = np.abs(np.gradient(f)) * k
        rng = max(np.ptp(F[:, j]), 1e-12)
        out &= rate < frac * rng
    out[:k] = out[-k:] = False
    return out


def fit_compliance(pushes: Sequence[tuple[np.ndarray, np.ndarray]], Ts: float) -> dict:
    """s_p (2, 2) from push logs [(F (N, 2) [mN], delta (N, 2) [um]), ...] at U = 0.

    Least squares on the quasi-static samples: delta_i = off_(log, i) - s_i0 Fy - s_i1 Fz. Returns
    {"compliance", "stderr" (2, 2), "rms_um" (2,), "n_samples", "offsets"}.
    """
    rows_X, rows_y = [], []
    nlog = len(pushes)
    for li, (F, d) in enumerate(pushes):
        m = quasi_static(F, Ts)
        if m.sum() < 50:
            raise PiezoUIOError("fit_compliance: fewer than 50 quasi-static samples in a push log")
        step = max(1, int(round(1e-3 / Ts)))  # about independent samples (1 ms apart)
        idx = np.flatnonzero(m)[::step]
        oh = np.zeros((idx.size, nlog))
        oh[:, li] = 1.0
        rows_X.append(np.column_stack([-F[idx], oh]))
        rows_y.append(d[idx])
    X = np.vstack(rows_X)
    Y = np.vstack(rows_y)
    S = np.zeros((2, 2))
    SE = np.zeros((2, 2))
    rms = np.zeros(2)
    offsets = np.zeros((nlog, 2))
    for i in range(2):
        th, *_ = np.linalg.lstsq(X, Y[:, i], rcond=None)
        r = Y[:, i] - X @ th
        dof = max(1, X.shape[0] - X.shape[1])
        s2 = float(r @ r) / dof
        cov = s2 * np.linalg.inv(X.T @ X)
        S[i] = th[:2]
        SE[i] = np.sqrt(np.diag(cov)[:2])
        rms[i] = math.sqrt(float(np.mean(r ** 2)))
        offsets[:, i] = th[2:]
    return {"compliance": S, "stderr": SE, "rms_um": rms, "n_samples": int(X.shape[0]), "offsets": offsets}


def known_compliance(spec: str) -> np.ndarray:
    """A known compliance s_p (2, 2) [um/mN] (``identify --compliance``): four numbers ``Cyy,Cyz,Czy,Czz``
    (a datasheet's, a separate calibration's), or the compliance of a model or observer file."""
    if not isinstance(spec, str) or not spec:
        raise PiezoUIOError(f"--compliance: expected four numbers Cyy,Cyz,Czy,Czz [um/mN] or a file, got {spec!r}")
    parts = spec.replace(";", ",").split(",")
    if len(parts) == 4 and not os.path.exists(spec):
        try:
            values = [float(x) for x in parts]
        except ValueError:
            raise PiezoUIOError(f"--compliance {spec}: expected four numbers Cyy,Cyz,Czy,Czz [um/mN] or a model / "
                                "observer file") from None
        S = np.array(values, float).reshape(2, 2)
        if not np.all(np.isfinite(S)):
            raise PiezoUIOError(f"--compliance {spec}: the four numbers must be finite")
        return S
    if len(parts) > 1 and not os.path.exists(spec):
        raise PiezoUIOError(f"--compliance {spec}: expected four numbers Cyy,Cyz,Czy,Czz [um/mN] or a model / "
                            "observer file")
    from piezo_uio.files.jsonfile import load_json
    from piezo_uio.model.loader import load_model
    from piezo_uio.observer.file import FORMAT, load_observer

    if spec != "paper" and os.path.isfile(spec):
        head = load_json(spec, PiezoUIOError, "model or observer file")
        if isinstance(head, dict) and head.get("format") == FORMAT:
            return np.asarray(load_observer(spec).model.compliance, float)
    return np.asarray(load_model(spec).compliance, float)
