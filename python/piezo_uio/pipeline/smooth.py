"""Offline, non-causal force and state estimates for logs: a fixed-interval Rauch-Tung-Striebel smoother.

``piezo-uio estimate --smooth``. The causal observers estimate F[k] from the samples up to k: they lag
(the inverse dynamics by one sample plus its force filter, the Kalman filter by its bandwidth). Offline,
the whole log is known and the force at k can use the samples after k too. The model is the one of the
``kalman`` method (:mod:`piezo_uio.observer.design`), the plant state augmented with the force as an integrated
random walk (x, F, dF/dt), with its steady-state predicted covariance P (discrete Riccati equation) and
the Kalman gain L::

    forward  (the steady-state Kalman predictor, run in C++ by the observer runtime, as ``estimate``):
        nu[k]   = delta[k] - Ca xp[k]                                 (innovation; 0 where skipped)
        xp[k+1] = Aa xp[k] + Ba g[k] + Aa L nu[k]                     (xp[k] = xa[k|k-1])
    backward (the Bryson-Frazier form of the RTS smoother, steady state, also run in C++):
        lambda[N] = 0,  lambda[k] = Ca^T S^-1 nu[k] + (Aa (I - L Ca))^T lambda[k+1],  S = Ca P Ca^T + R
        xs[k] = xp[k] + P lambda[k]

equal to the RTS form xs[k] = xf[k] + J (xs[k+1] - xp[k+1]) (J = Pf Aa^T P^-1) with the same
steady-state covariances; the backward pass is a 16-state linear system driven by the 2-D innovation,
so it runs on the same compiled runtime as the observers, from the end of the log.

Invalid samples (a non-finite displacement) skip the update, exactly as the causal observer does (the
runtime replaces the measurement by its prediction, so the innovation is zero and carries nothing
backward). With the steady-state covariances and gains this is exact for a log without invalid samples
and an approximation around them (the covariance growth over a gap, and the backward transition
Aa^T instead of (Aa (I - L Ca))^T at a skipped sample, are not followed).

Memory: bounded whatever the log's length. The forward pass streams the log in chunks and writes, per
sample, t, the status, the reference force and the displacements, xp[k] and nu[k] (6 + na + 2 float64
values, 192 bytes at na = 16) to a temporary file next to the output; the backward pass runs over that
file from its end in blocks (pread / pwrite, no mapping of the whole file), overwriting xp by xs; a last forward pass writes the output
in the format of ``estimate`` (t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid) through the same atomic
writer. The temporary file is removed in every case.

The smoothed estimate has no lag: a force step is placed at its sample (its 50 % crossing within a
sample or two, against the causal filter's milliseconds) and the noise is lower than the causal filter's
for the same bandwidth (it is averaged over both sides).
"""

from __future__ import annotations

import os
import tempfile
from typing import Callable

import numpy as np

from piezo_uio.errors import PiezoUIOError
from piezo_uio.files.atomic import output_kind, write_target
from piezo_uio.logs import EstimateWriter, open_log, progress
from piezo_uio.observer.smoother import SmootherModel
from piezo_uio.pipeline.summary import LogTally, new_outputs, reader_options
from piezo_uio.runtime.plant import Estimator

__all__ = ["smooth_arrays", "smooth_log"]

BLOCK = 65_536  #: samples per block of the backward and output passes


LEAD = 6  #: leading columns of the temporary store: t, status, Fy, Fz, y, z (then xp, nu)


class _ArrayStore:
    """The per-sample store in memory (``smooth_arrays``)."""

    def __init__(self, a: np.ndarray):
        self.a = a
        self.shape = a.shape

    def read(self, start: int, end: int) -> np.ndarray:
        return np.array(self.a[start:end])

    def write(self, start: int, blk: np.ndarray) -> None:
        self.a[start:start + blk.shape[0]] = blk


class _FileStore:
    """The per-sample store in a file, read and written by blocks with pread / pwrite (no mapping of the
    whole file: the process's memory stays at a few blocks whatever the log's length)."""

    def __init__(self, fd: int, n: int, width: int):
        self.fd, self.shape, self.width = fd, (n, width), width

    def read(self, start: int, end: int) -> np.ndarray:
        want = (end - start) * self.width * 8
        parts, got = [], 0
        while got < want:
            b = os.pread(self.fd, want - got, start * self.width * 8 + got)
            if not b:
                raise PiezoUIOError("estimate --smooth: the temporary store is shorter than written")
            parts.append(b)
            got += len(b)
        return np.frombuffer(b"".join(parts), dtype=np.float64).reshape(end - start, self.width).copy()

    def write(self, start: int, blk: np.ndarray) -> None:
        data = memoryview(np.ascontiguousarray(blk, dtype=np.float64)).cast("B")
        off, done = start * self.width * 8, 0
        while done < len(data):
            done += os.pwrite(self.fd, data[done:], off + done)


def _backward(sm: SmootherModel, store, echo_bar=None) -> None:
    """Backward pass in place over ``store`` (N, LEAD + na + 2) = [t, status, Fy, Fz, y, z, xp, nu]:
    xp -> xs = xp + P lambda, from the end of the log in blocks (the compiled runtime keeps lambda)."""
    na = sm.na
    N = store.shape[0]
    back = Estimator(sm.backward, sm.model)
    xp = slice(LEAD, LEAD + na)
    nu = slice(LEAD + na, LEAD + na + 2)
    end = N
    while end > 0:
        start = max(0, end - BLOCK)
        blk = store.read(start, end)
        ch = back.run(np.zeros((end - start, 2)), np.ascontiguousarray(blk[::-1, nu]))
        P_lam = np.concatenate([ch.F_hat, ch.delta_hat, ch.x_hat], axis=1)[::-1]
        blk[:, xp] += P_lam
        store.write(start, blk)
        if echo_bar is not None:
            echo_bar.update(end - start)
        end = start


def smooth_arrays(observer, U, delta, model=None, initial_state="estimate", initial_force=None) -> dict:
    """The smoother on arrays in memory (tests, benchmarks): U, delta (N, 2) -> dict(F_hat (N, 2),
    delta_hat (N, 2), x_hat (N, n), valid (N,), F_filtered (N, 2): the forward Kalman filter's,
    initial_state: the :class:`~piezo_uio.runtime.initial_state.InitialState` the forward pass started
    from, or None). ``initial_state`` / ``initial_force`` as :meth:`Estimator.start`."""
    sm = observer if isinstance(observer, SmootherModel) else SmootherModel(observer, model)
    est = Estimator(sm.forward, sm.model)
    found = est.start(U, delta, initial_state, initial_force=initial_force)
    ch = est.run(U, delta)
    store = np.zeros((ch.F_hat.shape[0], LEAD + sm.na + 2))
    store[:, 1] = ch.status
    store[:, LEAD:] = ch.x_hat
    _backward(sm, _ArrayStore(store))
    xs = store[:, LEAD:LEAD + sm.na]
    return {"F_hat": xs[:, sm.force_index].copy(), "delta_hat": xs[:, :sm.n] @ sm.C.T,
            "x_hat": xs[:, :sm.n].copy(), "valid": ch.valid, "F_filtered": ch.F_hat, "initial_state": found}


def smooth_log(observer, log_path: str, output: str, summary: str | None = None, columns: str | None = None,
               quiet: bool = False, resample: bool = False, chunk_size: int = 65_536,
               echo: Callable[[str], None] | None = None, states: bool = True, plot: str | None = None,
               initial_state: str = "estimate", initial_force=None) -> dict:
    """``estimate --smooth`` of one log: the smoothed estimate written to ``output`` (CSV, or .npy), in
    the format of ``estimate``; returns (and writes to ``summary``) the summary of ``estimate_log``
    (:mod:`piezo_uio.pipeline.summary`: the same checks and figures) with ``"smoothed": True``. The
    forward pass starts from ``initial_state`` (with ``initial_force``) as ``estimate_log`` does, and
    the summary reports it the same way."""

    if os.path.exists(output) and os.path.exists(log_path) and os.path.samefile(output, log_path):
        raise PiezoUIOError(f"{output}: the output is the input log {log_path}; refusing to overwrite it")
    sm = SmootherModel(observer)
    fresh = new_outputs(output, plot, summary)
    est = Estimator(sm.forward, sm.model)
    width = LEAD + sm.na + 2
    sfd = None
    # next to the file the output replaces (the same file system as the result); a special output
    # (standard output, a device, a FIFO) or a folder that takes no new file: the temporary folder
    out_dir = None
    if output_kind(output) == "atomic":
        out_dir = os.path.dirname(write_target(output))
    try:
        fd, tmp = tempfile.mkstemp(prefix=".piezo_uio_smooth_", suffix=".tmp", dir=out_dir)
    except OSError:
        if out_dir is None:
            raise PiezoUIOError(f"{output}: cannot create the smoother's temporary file in "
                                f"{tempfile.gettempdir()!r}") from None
        fd, tmp = tempfile.mkstemp(prefix=".piezo_uio_smooth_", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh, open_log(log_path, columns=columns, expected_ts=sm.Ts,
                                                 resample=resample, chunk_size=chunk_size,
                                                 **reader_options(sm.model)) as reader:
            info = reader.info
            has_force = info.has_force
            tally = LogTally(sm.model, has_force, bool(plot))
            n = 0
            found = None
            with progress(info.n_samples or info.n_samples_estimate,
                          os.path.basename(log_path) + " (forward)", quiet) as bar:
                for chunk in reader.iter_chunks():
                    if n == 0:
                        found = est.start(chunk.U, chunk.delta, initial_state, initial_force=initial_force)
                    ch = est.run(chunk.U, chunk.delta)
                    tally.add(chunk.U, ch.status)
                    blk = np.zeros((len(chunk), width))
                    blk[:, 0] = chunk.t
                    blk[:, 1] = ch.status
                    if chunk.F is not None:
                        blk[:, 2:4] = chunk.F
                    blk[:, 4:6] = chunk.delta
                    blk[:, LEAD:] = ch.x_hat
                    fh.write(blk.tobytes())
                    n += len(chunk)
                    bar.update(len(chunk))
            stats, warnings, sample_time = reader.stats, list(reader.warnings), float(info.sample_time)
        if n == 0:
            raise PiezoUIOError(f"{log_path}: no samples to smooth")
        sfd = os.open(tmp, os.O_RDWR)
        store = _FileStore(sfd, n, width)
        with progress(n, os.path.basename(log_path) + " (backward)", quiet) as bar:
            _backward(sm, store, bar)
        # output pass (forward order); reference forces read again for the error figures
        tally.plot_over(n)
        acc, buf = tally.errors, tally.plot
        nx = sm.n
        with EstimateWriter(output, nx if states else 0) as writer:
            for k in range(0, n, BLOCK):
                blk = store.read(k, min(n, k + BLOCK))
                F_s, d_s, x_s = _rows(sm, blk)
                valid = blk[:, 1] == 0
                writer.write(blk[:, 0], F_s, d_s, x_s if states else None, valid)
                if acc is not None:
                    acc.add(np.ascontiguousarray(blk[:, 2:4]), F_s, valid)
                if buf is not None:
                    buf.add(blk[:, 0], F_s, blk[:, 4:6], d_s, blk[:, 2:4] if has_force else None)
    except OSError as exc:  # the temporary store (the log and the output name themselves): a full disk
        raise PiezoUIOError(f"{output}: cannot smooth: the temporary file in "
                            f"{os.path.dirname(tmp)!r}: {exc.strerror or exc}") from None
    finally:
        if sfd is not None:
            os.close(sfd)
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
    if found is not None and found.warning:
        warnings.append(found.warning)
    result = tally.summary(log_path, output, observer.method, stats, sample_time, warnings,
                           extra={"smoothed": True, "smoother": "fixed-interval RTS on the Kalman model (x, F, dF/dt)"})
    if found is not None:
        result["initial_state"] = found.summary()
    tally.finish(result, log_path, output, summary, plot, "smoothed", echo, quiet, note="smoothed", fresh=fresh)
    return result


def _rows(sm: SmootherModel, blk: np.ndarray):
    xs = blk[:, LEAD:LEAD + sm.na]
    x = np.ascontiguousarray(xs[:, :sm.n])
    return np.ascontiguousarray(xs[:, sm.force_index]), x @ sm.C.T, x

