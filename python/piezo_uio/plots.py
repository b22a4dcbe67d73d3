"""Plots (PNG, matplotlib with the Agg backend: no screen needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from piezo_uio.files.atomic import AtomicWriter  # noqa: E402

__all__ = ["save_step_responses", "save_hysteresis_loops", "save_force_estimates", "save_estimate_plot"]

_AXES = ("y", "z")

#: a time series longer than twice this is drawn as its envelope: per bin of consecutive samples, the
#: samples at its minimum and its maximum (in time order). 1000 bins are about two per pixel column of a
#: panel at the figures' 110 dpi, so the line looks the same (every peak kept); drawing, the legend's
#: placement and the layout then cost what they cost for a short series.
ENVELOPE_BINS = 1000


def envelope(x, y, bins: int = ENVELOPE_BINS) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of a curve against a monotone x (time), thinned for drawing (:data:`ENVELOPE_BINS`).
    NaN samples are kept where a bin holds nothing else (a gap stays a gap)."""
    x = np.asarray(x)
    y = np.asarray(y)
    n = y.shape[0]
    if bins < 1 or n <= 2 * bins:
        return x, y
    b = -(-n // bins)  # samples per bin
    m = n // b
    yy = y[: m * b].reshape(m, b).astype(float, copy=False)
    nan = np.isnan(yy)
    lo = np.where(nan, np.inf, yy).argmin(axis=1)
    hi = np.where(nan, -np.inf, yy).argmax(axis=1)
    base = np.arange(m) * b
    idx = np.column_stack([np.minimum(lo, hi), np.maximum(lo, hi)]) + base[:, None]
    idx = np.concatenate([idx.ravel(), np.arange(m * b, n)])
    return x[idx], y[idx]


def _line(ax, x, y, **kw):
    """ax.plot of a time series through :func:`envelope`."""
    return ax.plot(*envelope(x, y), **kw)


def _save(fig, path: str, layout: bool = True) -> str:
    """Write ``fig`` atomically in the format of the extension: .pdf, .svg, else PNG."""
    import os

    ext = os.path.splitext(str(path))[1].lower()
    fmt = {".pdf": "pdf", ".svg": "svg"}.get(ext, "png")
    if layout:
        fig.tight_layout()
    try:
        with AtomicWriter(path, "wb") as f:
            fig.savefig(f, format=fmt, dpi=110)
    finally:
        plt.close(fig)
    return path


def save_compliance_fit(path: str, pushes: dict[str, tuple[np.ndarray, np.ndarray]], compliance: np.ndarray,
                        offsets: np.ndarray) -> str:
    """The push logs against the fitted compliance: ``pushes['y']`` is (Fy (N,) [mN], delta (N, 2) [um])
    of the push in y, likewise 'z'; ``compliance`` s (2, 2) [um/mN]; ``offsets`` (2, 2) [um], the
    displacement at zero force of each push log and output."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for li, ax in enumerate("yz"):
        F, delta = pushes[ax]
        for i, out in enumerate("yz"):
            a = axes[li, i]
            a.plot(F, delta[:, i] - offsets[li, i], color="0.6", lw=0.8, label="measured")
            # the fit as the straight line it is (delta = -s F over the pushed range), not a curve drawn
            # from the noisy measured forces
            f_line = np.array([np.min(F), np.max(F)])
            a.plot(f_line, -compliance[i, li] * f_line, color="C2", lw=1.2,
                   label=f"fit: s_{out}{'yz'[li]} = {compliance[i, li]:.4g} um/mN")
            a.set_xlabel(f"F{ax} [mN], force sensor (reference)")
            a.set_ylabel(f"{out} [um]")
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8)
    fig.suptitle("Compliance from the push logs")
    return _save(fig, path)


def save_step_responses(path: str, t: np.ndarray, responses: dict[str, np.ndarray], amplitude: float,
                        measured: dict[str, np.ndarray] | None = None, title: str = "",
                        zoom_s: float | None = None, reference_gains: dict[str, float] | None = None,
                        note: str = "") -> str:
    """Fig. 2 style: ``responses['Uy']`` is delta (N, 2) for a step of ``amplitude`` V on Uy (Uz = 0),
    likewise 'Uz'. ``measured`` (same layout) is drawn as grey dots under the model's line when given.

    ``zoom_s``: the panels show the first ``zoom_s`` seconds (where the ringing can be seen) and a
    smaller panel under each the whole response with its settled value (its own axes, with units: clear
    of the data and of the frame). ``reference_gains`` {'yUy': um/V, ...}: a dashed line at gain x
    amplitude (e.g. Eq. 5's DC gain), labelled. ``note``: a line of text under the figure."""
    whole = zoom_s is not None
    rows = 4 if whole else 2
    fig, axes = plt.subplots(rows, 2, figsize=(10, (8.6 if whole else 6.5) + (0.3 if note else 0.0)),
                             squeeze=False, gridspec_kw={"height_ratios": [3, 1.3] * 2 if whole else [1, 1]})
    for row, inp in enumerate(("Uy", "Uz")):
        for col, out in enumerate(_AXES):
            ax = axes[row * (2 if whole else 1), col]
            sel = slice(None) if zoom_s is None else (t <= zoom_s)
            tt = t[sel] * 1e3
            y = responses[inp][:, col]
            if measured is not None and inp in measured:
                _dots(ax, tt, measured[inp][sel, col], label="measured")
            _line(ax, tt, y[sel], color="C0", lw=1.2, label="model", zorder=3)
            final = float(np.mean(y[-max(1, len(y) // 10):]))
            ax.axhline(final, color="C0", lw=0.7, ls=":", label="settled value (mean of the last 10 %)")
            gain = (reference_gains or {}).get(out + inp)
            values = f"settles at {final:.3g} um"
            if gain is not None:
                ax.axhline(gain * amplitude, color="C3", lw=0.8, ls="--", label=f"Eq. 5 DC gain x {amplitude:g} V")
                values += f", Eq. 5: {gain * amplitude:.3g} um"
            # the figures in the title and one legend for the figure: nothing drawn over the data
            ax.set_title(f"{out} after a {amplitude:g} V step on {inp}: {values}", fontsize=9)
            ax.set_ylabel(f"{out} [um]")
            ax.set_xlabel("time [ms]" + (f" (the first {zoom_s * 1e3:g} ms)" if whole else ""))
            ax.grid(True, alpha=0.3)
            if whole:
                axw = axes[row * 2 + 1, col]
                if measured is not None and inp in measured:
                    _dots(axw, t * 1e3, measured[inp][:, col])
                _line(axw, t * 1e3, y, color="C0", lw=0.8, zorder=3)
                axw.axhline(final, color="C0", lw=0.7, ls=":")
                axw.axvspan(0, zoom_s * 1e3, color="0.9", zorder=0)
                axw.set_xlim(0, t[-1] * 1e3)
                axw.set_ylabel(f"{out} [um]", fontsize=8)
                axw.set_xlabel(f"time [ms]: the whole {t[-1] * 1e3:.0f} ms (shaded: above)", fontsize=8)
                axw.tick_params(labelsize=7)
                axw.grid(True, alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", fontsize=7.5, ncol=len(labels), markerscale=3,
               bbox_to_anchor=(0.99, 0.965), frameon=False)
    if title:
        fig.suptitle(title, x=0.01, ha="left")
    top = 0.95
    if note:
        fig.text(0.01, 0.005, note, fontsize=7.5, wrap=True, va="bottom")
    fig.tight_layout(rect=(0, 0.06 if note else 0, 1, top))
    return _save(fig, path, layout=False)


#: points of a measured series drawn as dots (every k-th sample): enough to see the band, light to draw
DOT_POINTS = 4000


def _dots(ax, x, y, label=None, **kw):
    """A measured series as small grey dots under the model's line (every k-th sample)."""
    x = np.asarray(x)
    k = max(1, x.shape[0] // DOT_POINTS)
    style = {"color": "0.55", "ls": "none", "marker": ".", "ms": 2.0, "zorder": 1, **kw}
    return ax.plot(x[::k], np.asarray(y)[::k], label=label, **style)


def save_hysteresis_loops(path: str, U: dict[str, np.ndarray], delta: dict[str, np.ndarray],
                          measured: dict[str, np.ndarray] | None = None, title: str = "",
                          residuals: bool = False) -> str:
    """Fig. 3 style: ``U['Uy']`` (N,) and ``delta['Uy']`` (N, 2) for a sine on Uy (Uz = 0), likewise 'Uz'.
    ``measured`` (same layout): grey dots under the model's line; with ``residuals`` a panel under each
    loop shows measured - model [um] against the voltage, its RMS in the title."""
    res = residuals and measured is not None
    fig, axes = plt.subplots(4 if res else 2, 2, figsize=(10, 10.5 if res else 7.5), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 1.2] * 2 if res else [1, 1]})
    for row, inp in enumerate(("Uy", "Uz")):
        for col, out in enumerate(_AXES):
            ax = axes[row * (2 if res else 1), col]
            if measured is not None and inp in measured:
                _dots(ax, U[inp], measured[inp][:, col], label="measured")
            ax.plot(U[inp], delta[inp][:, col], color="C1", lw=1.0, label="model", zorder=3)
            ax.set_xlabel(f"{inp} [V]")
            ax.set_ylabel(f"{out} [um]")
            ax.set_title(f"{out} against {inp}")
            ax.grid(True, alpha=0.3)
            if measured is not None:
                ax.legend(loc="best", fontsize=8, markerscale=4)
            if res:
                r = measured[inp][:, col] - delta[inp][:, col]
                rms = float(np.sqrt(np.nanmean(r ** 2)))
                axr = axes[row * 2 + 1, col]
                _dots(axr, U[inp], r)
                axr.axhline(0.0, color="C1", lw=0.8)
                axr.set_title(f"residual measured - model: RMS {rms:.3g} um", fontsize=8)
                axr.set_xlabel(f"{inp} [V]", fontsize=8)
                axr.set_ylabel("[um]", fontsize=8)
                axr.tick_params(labelsize=7)
                axr.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _merge_coinciding(estimates: dict[str, np.ndarray], tol: float) -> list[tuple[str, np.ndarray]]:
    """Estimates that are the same curve (max |difference| <= tol mN on both axes) drawn once, named
    together: [("uio = inverse (identical estimates)", F_hat), ("kalman", F_hat)]."""
    groups: list[tuple[list[str], np.ndarray]] = []
    for name, Fh in estimates.items():
        for names, ref in groups:
            if ref.shape == Fh.shape and float(np.max(np.abs(ref - Fh), initial=0.0)) <= tol:
                names.append(name)
                break
        else:
            groups.append(([name], Fh))
    return [(" = ".join(n) + (" (identical estimates)" if len(n) > 1 else ""), Fh) for n, Fh in groups]


def save_force_estimates(path: str, t: np.ndarray, F: np.ndarray, estimates: dict[str, np.ndarray],
                         title: str = "", marks: np.ndarray | None = None, U: np.ndarray | None = None,
                         reference_label: str = "force sensor (reference)", coincide_mN: float = 1e-6) -> str:
    """Fig. 5 / 6 style: reference force F (N, 2) and each method's F_hat (N, 2), one column per axis,
    the estimation error below and, with ``U`` (N, 2) [V], the voltages at the bottom.

    Methods whose estimates coincide (within ``coincide_mN``) are one line, named together; a reference
    that is zero on an axis is drawn as the zero line without a legend entry (the panel title says so);
    the legend lists only lines that can be seen. ``marks``: times of the voltage steps (thin lines)."""
    if U is not None and not np.any(np.nan_to_num(U)):
        U = None  # zero voltage throughout: a row of flat lines would say nothing (the title says it)
    # the error row only where it differs from the estimate row (a reference that is not zero)
    with_error = not bool(np.all(F == 0))
    rows = 1 + int(with_error) + int(U is not None)
    ratios = ([2] + [1] * (rows - 1))
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.2 + 2.0 * rows), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": ratios})
    merged = _merge_coinciding(estimates, coincide_mN)
    for col, out in enumerate(_AXES):
        ax = axes[0, col]
        axe = axes[1, col] if with_error else None
        zero_ref = bool(np.all(F[:, col] == 0))
        if zero_ref:
            ax.axhline(0.0, color="k", lw=0.8, zorder=1)
        else:
            # the reference (a sensor's noise included) in grey under the estimates, which are drawn over it
            _line(ax, t, F[:, col], color="0.6", lw=1.0, label=reference_label, zorder=2)
        for i, (name, Fh) in reversed(list(enumerate(merged))):
            style = {"color": f"C{i}", "ls": "-" if i == 0 else (0, (4, 3)), "zorder": 3 + len(merged) - i}
            _line(ax, t, Fh[:, col], lw=1.1, label=name, **style)
            if axe is not None:
                _line(axe, t, Fh[:, col] - F[:, col], lw=0.6, **style)
        for a in axes[:, col]:
            for m in (marks if marks is not None else []):
                a.axvline(m, color="0.8", lw=0.6, zorder=0)
        ax.set_title(f"force F{out}" + (f" ({reference_label}: zero throughout)" if zero_ref else ""))
        ax.set_ylabel(f"F{out} [mN]")
        ax.grid(True, alpha=0.3)
        if axe is not None:
            axe.set_ylabel("estimate - reference [mN]", fontsize=8)
            axe.grid(True, alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        order = sorted(range(len(labels)), key=lambda k: labels[k] != reference_label)
        ax.legend([handles[k] for k in order], [labels[k] for k in order], loc="best", fontsize=8)
        if U is not None:
            axu = axes[-1, col]
            for j, name in enumerate(("Uy", "Uz")):
                _line(axu, t, U[:, j], lw=0.9, color=("C4", "C5")[j], label=name)
            axu.set_ylabel("voltage [V]")
            axu.legend(loc="best", fontsize=8)
            axu.grid(True, alpha=0.3)
        axes[-1, col].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def save_estimate_plot(path: str, t: np.ndarray, F_hat: np.ndarray, delta: np.ndarray,
                       delta_hat: np.ndarray, F: np.ndarray | None = None, title: str = "") -> str:
    """The ``estimate --plot`` figure: estimated (and reference) forces, measured and estimated
    displacements."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for col, out in enumerate(_AXES):
        ax = axes[0, col]
        if F is not None:
            _line(ax, t, F[:, col], color="0.6", lw=1.0, label="force sensor (reference)", zorder=2)
        _line(ax, t, F_hat[:, col], color="C0", lw=1.0, label="estimate (drawn over the reference)", zorder=3)
        ax.set_ylabel(f"F{out} [mN]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
        axd = axes[1, col]
        _line(axd, t, delta[:, col], color="0.6", lw=1.0, label="measured", zorder=2)
        _line(axd, t, delta_hat[:, col], color="C1", lw=0.8, label="estimate", zorder=3)
        axd.set_ylabel(f"{out} [um]")
        axd.set_xlabel("time [s]")
        axd.legend(loc="best", fontsize=8)
        axd.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)
