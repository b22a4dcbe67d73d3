"""The identification figures: measured against identified, for each experiment (``identify --report``).

``identify_steps.png`` (Fig. 2 style: the step responses and the chosen D(s)), ``identify_hysteresis.png``
(Fig. 3 style: the loops of the quasi-static logs and D[Gamma(u)]), ``identify_compliance.png`` (the
push logs and the fitted compliance lines).
"""

from __future__ import annotations

import os

import numpy as np

from piezo_uio.identification.selection import BASELINE_SAMPLES

__all__ = ["write_figures"]

_METHOD_NAMES = {"armax": "ARMAX", "oe": "output error"}


def write_figures(report_dir, chunks, checks, fits, pifits, comp, Ts, classes: str = "",
                  order: int | None = None) -> list[str]:
    """The three PNGs into ``report_dir`` (created); returns their paths. ``fits``: {key: fit_step-like
    dict with "chosen"}; ``pifits``: {key: (HysteresisFit, u, y)}; ``comp``: the
    result of :func:`piezo_uio.identification.compliance.fit_compliance` (None: a known compliance, no
    push figure); ``classes``: the chosen Gamma class(es), for the hysteresis figure's title; ``order``:
    the chosen D(s) order, for the step figure's title (with each transfer's estimator)."""
    from piezo_uio import plots  # (matplotlib: only when figures are asked for)

    os.makedirs(report_dir, exist_ok=True)
    files = []
    # Fig. 2 style: measured step responses and the chosen models
    n = min(len(chunks["step_y"].t) - checks["step_y"]["k0"], len(chunks["step_z"].t) - checks["step_z"]["k0"])
    t = np.arange(n) * Ts
    meas, mod = {}, {}
    for ax in "yz":
        k0 = checks[f"step_{ax}"]["k0"]
        ch = chunks[f"step_{ax}"]
        pre = min(k0, BASELINE_SAMPLES)  # where the step sits in the fit's model_response
        m = np.zeros((n, 2))
        d = np.zeros((n, 2))
        for i, out in enumerate("yz"):
            resp = fits[out + ax]["chosen"].model_response
            d[:, i] = resp[pre:pre + n]
            m[:, i] = ch.delta[k0:k0 + n, i]
        meas["U" + ax], mod["U" + ax] = m, d
    amp = checks["step_y"]["amplitude_V"]
    methods: dict[str, list[str]] = {}
    for key in ("yy", "yz", "zy", "zz"):
        methods.setdefault(_METHOD_NAMES.get(fits[key]["chosen"].method, fits[key]["chosen"].method), []).append(key)
    chosen = ((f"order {order}, " if order is not None else "")
              + ", ".join(f"{m} ({' '.join(keys)})" if len(methods) > 1 else m for m, keys in methods.items()))
    files.append(plots.save_step_responses(os.path.join(report_dir, "identify_steps.png"), t, mod, amp,
                                           measured=meas,
                                           title=f"Step responses: measured and identified D(s), {chosen}",
                                           zoom_s=0.02))
    # Fig. 3 style: loops
    U, meas, mod = {}, {}, {}
    for j, ax in enumerate("yz"):
        ch = chunks[f"sine_{ax}"]
        U["U" + ax] = ch.U[:, j]
        m = np.zeros((ch.U.shape[0], 2))
        d = np.zeros_like(m)
        for i, out in enumerate("yz"):
            pf, u, y = pifits[out + ax]
            m[:, i] = y
            d[:, i] = pf.predict(u)
        meas["U" + ax], mod["U" + ax] = m, d
    files.append(plots.save_hysteresis_loops(os.path.join(report_dir, "identify_hysteresis.png"), U, mod,
                                             measured=meas, title="Hysteresis: measured and identified "
                                                                   + (classes or "Gamma"), residuals=True))
    if comp is None:
        return files
    # pushes
    pushes = {ax: (chunks[f"push_{ax}"].F[:, li], chunks[f"push_{ax}"].delta) for li, ax in enumerate("yz")}
    files.append(plots.save_compliance_fit(os.path.join(report_dir, "identify_compliance.png"), pushes,
                                           comp["compliance"], comp["offsets"]))
    return files
