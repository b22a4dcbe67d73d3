"""Plots (PNG, matplotlib with the Agg backend: no screen needed)."""

from __future__ import annotations


import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .atomic import AtomicWriter  # noqa: E402

__all__ = ["save_step_responses", "save_hysteresis_loops", "save_force_estimates", "save_estimate_plot"]

_AXES = ("y", "z")


def _save(fig, path: str) -> str:
    """Write ``fig`` atomically in the format of the extension: .pdf, .svg, else PNG."""
    import os

    ext = os.path.splitext(str(path))[1].lower()
    fmt = {".pdf": "pdf", ".svg": "svg"}.get(ext, "png")
    fig.tight_layout()
    try:
        with AtomicWriter(path, "wb") as f:
            fig.savefig(f, format=fmt, dpi=110)
    finally:
        plt.close(fig)
    return path


def save_step_responses(path: str, t: np.ndarray, responses: dict[str, np.ndarray], amplitude: float,
                        measured: dict[str, np.ndarray] | None = None, title: str = "") -> str:
    """Fig. 2 style: ``responses['Uy']`` is delta (N, 2) for a step of ``amplitude`` V on Uy (Uz = 0),
    likewise 'Uz'. ``measured`` (same layout) is drawn behind the model when given."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for row, inp in enumerate(("Uy", "Uz")):
        for col, out in enumerate(_AXES):
            ax = axes[row, col]
            if measured is not None and inp in measured:
                ax.plot(t * 1e3, measured[inp][:, col], color="0.6", lw=1.0, label="measured")
            ax.plot(t * 1e3, responses[inp][:, col], color="C0", lw=1.0, label="model")
            ax.set_title(f"{out} after a {amplitude:g} V step on {inp}")
            ax.set_ylabel(f"{out} [um]")
            ax.grid(True, alpha=0.3)
            if row == 1:
                ax.set_xlabel("time [ms]")
            if measured is not None:
                ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def save_hysteresis_loops(path: str, U: dict[str, np.ndarray], delta: dict[str, np.ndarray],
                          measured: dict[str, np.ndarray] | None = None, title: str = "") -> str:
    """Fig. 3 style: ``U['Uy']`` (N,) and ``delta['Uy']`` (N, 2) for a sine on Uy (Uz = 0), likewise 'Uz'."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    for row, inp in enumerate(("Uy", "Uz")):
        for col, out in enumerate(_AXES):
            ax = axes[row, col]
            if measured is not None and inp in measured:
                ax.plot(U[inp], measured[inp][:, col], color="0.6", lw=1.0, label="measured")
            ax.plot(U[inp], delta[inp][:, col], color="C1", lw=1.0, label="model")
            ax.set_xlabel(f"{inp} [V]")
            ax.set_ylabel(f"{out} [um]")
            ax.set_title(f"{out} against {inp}")
            ax.grid(True, alpha=0.3)
            if measured is not None:
                ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def save_force_estimates(path: str, t: np.ndarray, F: np.ndarray, estimates: dict[str, np.ndarray],
                         title: str = "", marks: np.ndarray | None = None) -> str:
    """Fig. 5 / 6 style: reference force F (N, 2) and each method's F_hat (N, 2), one panel per axis,
    plus the estimation error below."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for col, out in enumerate(_AXES):
        ax, axe = axes[0, col], axes[1, col]
        ax.plot(t, F[:, col], color="k", lw=1.5, label="applied force")
        items = list(enumerate(estimates.items()))
        # the first method on top (drawn last); later ones dashed, so that coinciding curves stay visible
        for i, (name, Fh) in reversed(items):
            style = {"color": f"C{i}", "ls": "-" if i == 0 else (0, (4, 3)), "zorder": 3 + len(items) - i}
            ax.plot(t, Fh[:, col], lw=0.8, label=name, **style)
            axe.plot(t, Fh[:, col] - F[:, col], lw=0.6, label=name, **style)
        if marks is not None:
            for m in marks:
                ax.axvline(m, color="0.8", lw=0.6, zorder=0)
        ax.set_title(f"F{out}")
        ax.set_ylabel(f"F{out} [mN]")
        axe.set_ylabel("error [mN]")
        axe.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        axe.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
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
            ax.plot(t, F[:, col], color="k", lw=1.2, label="reference")
        ax.plot(t, F_hat[:, col], color="C0", lw=0.8, label="estimate")
        ax.set_ylabel(f"F{out} [mN]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
        axd = axes[1, col]
        axd.plot(t, delta[:, col], color="0.5", lw=0.8, label="measured")
        axd.plot(t, delta_hat[:, col], color="C1", lw=0.8, label="estimate")
        axd.set_ylabel(f"{out} [um]")
        axd.set_xlabel("time [s]")
        axd.legend(loc="best", fontsize=8)
        axd.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)
