"""The advice of a refused design: what works on the model instead.

Another method (tried with the design entry point, passed in as ``design``), or the identify options of
the candidates that the model's own identification report (``metadata.identification.selection``,
written by :mod:`piezo_uio.identification.selection`) lists as invertible.
"""

from __future__ import annotations

from piezo_uio.errors import DesignError

__all__ = ["what_works", "kalman_alternative"]


def _selection(model) -> dict | None:
    """The candidate table of the model's identification report, or None."""
    meta = model.metadata if isinstance(model.metadata, dict) else {}
    ident = meta.get("identification")
    sel = ident.get("selection") if isinstance(ident, dict) else None
    return sel if isinstance(sel, dict) else None


def _identify_alternatives(model) -> str:
    """Identification candidates of ``model``'s own identify report that are invertible (from
    ``metadata.identification.selection``), as identify options; "" when there are none."""
    sel = _selection(model)
    if not isinstance(sel, dict):
        return ""
    ok = [c for c in sel.get("candidates", []) if isinstance(c, dict) and c.get("invertible")]
    ok.sort(key=lambda c: -(c.get("fit_pct") or -1e9))
    if not ok:
        return ""
    opts = [f"`identify --order {c['order']} --method {c['method']}` (max |zero| "
            f"{c['max_zero_abs']:.4f}, fit {c['fit_pct']:.2f} %)" for c in ok[:3]]
    return "re-identifying with " + " or ".join(opts) + " gives an invertible model (identify's report)"


def what_works(model, noise_rms, method, design) -> str:
    """The sentence of a refusal of ``method`` that names what works: ``--method kalman`` when a
    Kalman design on this model succeeds (it is tried with ``design``, the design entry point), and the
    identify options of the model's own identification report that give an invertible model."""
    parts = []
    if method != "kalman":
        try:
            design(model, method="kalman", noise_rms=noise_rms)
            parts.append("`design --method kalman` works on this model (checked: detectable augmented pair, "
                         "stabilising Riccati solution, stable observer)")
        except DesignError as exc:
            parts.append(f"`--method kalman` does not work either ({str(exc).split(';')[0]})")
    alt = _identify_alternatives(model)
    tried = _selection(model) is not None
    if alt:
        parts.append(alt)
    elif tried:
        parts.append("identify found no invertible order / estimator on its calibration logs (the candidate "
                     "table of the model's identification report)")
    elif method != "kalman":
        parts.append("re-identifying with another `--order` (e.g. 4) or `--method armax` may give an "
                     "invertible model")
    return "; ".join(parts)


def kalman_alternative(model, noise_rms, bad_zeros, design) -> str:
    """"; `--method uio` works ..." after a Kalman refusal, when it does (tried with ``design``)."""
    if bad_zeros:
        return "; the inverse-dynamics methods cannot be used either (not strongly detectable)"
    try:
        design(model, method="uio", noise_rms=noise_rms)
    except DesignError:
        return "; `--method uio` does not work either"
    return "; `design --method uio` works on this model (checked)"
