"""Choice of the D(s) order and estimator in ``identify``: invertible in discrete time, then best fit.

The inverse-dynamics observers (``design --method uio | inverse``) need every invariant zero of the
*sampled* 2x2 force path (Ad, BF, C) inside the unit circle. A constraint in s does not give that: a
left-half-plane zero at |s| Ts > ~3.6 samples to a zero outside z = -1 (an output-error fit with its
zeros bounded at 4 / Ts can give a model with a zero at z = -1.12). So the zeros are judged where they
act, in discrete time, on the model that will be written:

1. candidates: every order of ``orders`` (default 3, 4; order 5 doubles the time and is not
   invertible on the lab logs measured; ``--order 5`` still fits it) x every estimator -- ``armax``
   (all four transfers), ``oe`` (all four) and ``mixed`` (per transfer the better simulation fit of
   the two) -- each fitted once per transfer and order (:func:`piezo_uio.identification.steps.fit_step`);
2. each candidate is assembled with the compliance of the push logs and discretised exactly as
   ``design`` does (:func:`piezo_uio.model.realization.discretize`); its invariant zeros are computed with
   :func:`piezo_uio.observer.design.invariant_zeros` (the function ``design`` checks);
3. a candidate is *invertible* when max |zero| <= 1 - ``margin``, by default the margin of a decay
   time constant of :data:`ZERO_TAU_MAX` = 0.1 s (``margin = 1 - exp(-Ts / 0.1 s)``, 5e-4 at 50 us:
   |z| <= 0.9995). The margin cannot be large: the physical force path has lightly damped zeros near
   the ~505 Hz resonances (|z| = 0.9984-0.9988, decay 30-40 ms, on the paper model and the lab plant
   alike) which every model of this cantilever carries and every inverse-dynamics observer handles;
4. among the invertible ones the best mean simulation fit (% over the four step responses) is kept; a
   lower order within ``PARSIMONY_PCT`` of it is preferred (fewer parameters for the same fit);
5. when no unconstrained candidate is invertible, the left-half-plane fallback is tried at the lowest order
   (output-error zeros held in the left half-plane, |s| <= 4 / Ts: the direct transfers, then all four)
   and judged the same way;
6. when nothing is invertible, the best fit is written with a warning that names what to do (the
   Kalman design, checked on that model, or other identify options).

Every fit that sits on a bound of its parametrisation (a constrained zero at 4 / Ts or at the lower
bound, a damping ratio at the 0.999 clip) is flagged: it means the model class misses something (e.g.
a lag of the displacement sensor) and the fit is not a free optimum.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from piezo_uio.errors import DesignError
from piezo_uio.identification.steps import ZERO_MAX_TS, ZERO_MIN, check_method, fit_step
from piezo_uio.model.model import TRANSFERS, Model
from piezo_uio.model.realization import discretize
from piezo_uio.observer.design import design_observer, invariant_zeros

__all__ = ["SELECT_ORDERS", "ZERO_TAU_MAX", "zero_margin", "PARSIMONY_PCT", "ESTIMATORS", "BASELINE_SAMPLES",
           "select_dynamics", "sampled_force_zeros", "bound_flags", "format_selection"]

SELECT_ORDERS = (3, 4)  #: orders tried when ``--order`` is not given (the LHP fallback: the first)
ZERO_TAU_MAX = 0.1  #: [s] invertible: every invariant-zero mode decays at least this fast
PARSIMONY_PCT = 0.05  #: a lower order within this many fit-% points of the best is preferred
ESTIMATORS = ("mixed", "armax", "oe")  #: candidate estimators (``mixed``: per transfer the better fit)
BASELINE_SAMPLES = 400  #: at most this many samples before each step enter its fit (the baseline)


def zero_margin(Ts: float, tau_max: float = ZERO_TAU_MAX) -> float:
    """Default margin: 1 - exp(-Ts / tau_max) (a zero mode of |z| = 1 - margin decays with tau_max)."""
    return 1.0 - math.exp(-Ts / tau_max)


def sampled_force_zeros(Ts: float, dyn: Mapping[str, tuple], compliance) -> np.ndarray:
    """Invariant zeros of the sampled force path (Ad, BF, C) of the model with dynamics ``dyn``
    ({key: (num, den)}) and ``compliance`` (2, 2), discretised as ``design`` does."""
    trial = Model.build(Ts, dyn, np.asarray(compliance, float), {k: ([0.0], [1.0]) for k in TRANSFERS})
    pl = discretize(trial)
    return invariant_zeros(pl.Ad, pl.BF, pl.C)


def bound_flags(tf, Ts: float) -> list[str]:
    """Bounds of the parametrisation that the fit ``tf`` (a TransferFit) sits on (empty: none)."""
    flags = []
    if tf is None or tf.den is None:
        return flags
    if tf.method == "oe" and tf.info.get("minimum_phase"):
        for z in tf.zeros:
            if abs(z) >= 0.98 * ZERO_MAX_TS / Ts:
                flags.append(f"zero {z.real:.4g} rad/s at the {ZERO_MAX_TS:g}/Ts bound ({abs(z) * Ts:.3f}/Ts)")
            elif abs(z) <= 1.02 * ZERO_MIN:
                flags.append(f"zero {z.real:.4g} rad/s at the {ZERO_MIN:g} rad/s bound")
    if tf.method == "oe":
        for wn_hz, zeta in tf.resonances:
            if zeta >= 0.998:
                flags.append(f"damping ratio of the {wn_hz:.0f} Hz pair at the 0.999 clip")
    return flags


def _pick(res: dict, est: str):
    """The fit of estimator ``est`` from a fit_step result (None when it has no continuous form)."""
    ar, oe = res["armax"], res["oe"]
    if est == "armax":
        return ar if ar.den is not None else None
    if est == "oe":
        return oe
    cands = [f for f in (ar if ar.den is not None else None, oe) if f is not None]
    return max(cands, key=lambda f: f.fit_pct) if cands else None


def _evaluate(fits: dict, est: str, order: int, Ts: float, S, margin: float, constrained=()) -> dict:
    """One candidate: its fits, mean fit %, zeros, invertibility and bound flags."""
    chosen = {k: _pick(fits[k], est) for k in TRANSFERS}
    cand: dict[str, Any] = {"order": int(order), "method": est, "constrained": list(constrained),
                            "fit_pct": None, "fit_pct_min": None, "max_zero_abs": None,
                            "worst_zero": None, "invertible": False, "on_bound": [], "note": ""}
    missing = [k for k, f in chosen.items() if f is None]
    if missing:
        cand["note"] = (f"no usable {est} fit for {', '.join(missing)} (no continuous-time equivalent "
                        "or the fit failed)")
        return cand
    fp = [chosen[k].fit_pct for k in TRANSFERS]
    cand["fit_pct"] = float(np.mean(fp))
    cand["fit_pct_min"] = float(np.min(fp))
    cand["fit_pct_per_transfer"] = {k: float(chosen[k].fit_pct) for k in TRANSFERS}
    cand["estimator_per_transfer"] = {k: chosen[k].method for k in TRANSFERS}
    for k in TRANSFERS:
        cand["on_bound"] += [f"{k}: {f}" for f in dict.fromkeys(bound_flags(chosen[k], Ts))]
    dyn = {k: (chosen[k].num, chosen[k].den) for k in TRANSFERS}
    try:
        z = sampled_force_zeros(Ts, dyn, S)
    except Exception as exc:  # noqa: BLE001 - a model the realisation refuses is simply not usable
        cand["note"] = f"not realisable ({str(exc).splitlines()[0][:120]})"
        return cand
    i = int(np.argmax(np.abs(z))) if z.size else None
    cand["max_zero_abs"] = float(np.abs(z[i])) if i is not None else 0.0
    cand["worst_zero"] = [float(z[i].real), float(z[i].imag)] if i is not None else None
    cand["invertible"] = bool(cand["max_zero_abs"] <= 1.0 - margin)
    cand["_dyn"] = dyn
    cand["_chosen"] = chosen
    return cand


def _best(cands: list[dict]) -> dict | None:
    ok = [c for c in cands if c["invertible"]]
    if not ok:
        return None
    top = max(c["fit_pct"] for c in ok)
    near = [c for c in ok if c["fit_pct"] >= top - PARSIMONY_PCT]
    return min(near, key=lambda c: (c["order"], -c["fit_pct"]))


def _fit_step_job(args) -> dict:
    """One transfer's step fit (:func:`fit_step`), in a worker process or here: args = (y, k0, Ts,
    order, n_pre, minimum_phase)."""
    y, k0, Ts, n, n_pre, minimum_phase = args
    return fit_step(y, k0, Ts, n, "auto", n_pre=n_pre, minimum_phase=minimum_phase)


def select_dynamics(chunks, checks, Ts: float, S, order: int | None = None, method: str = "auto",
                    margin: float | None = None, pool=None) -> tuple[dict, dict, dict]:
    """Fit, judge and choose D(s) (module doc). ``chunks`` / ``checks``: the step logs and their
    check results (``k0``) as in :func:`piezo_uio.identification.identify.identify_from_chunks`; ``S``: the compliance
    of the push logs; ``order``: one order, or None for :data:`SELECT_ORDERS`; ``method``: "auto"
    (all estimators), "armax" or "oe" (that one only).

    Returns (dyn {key: (num, den)}, fits {key: fit_step-like dict with "chosen"}, selection) where
    selection (JSON-ready) has "candidates" (every candidate: order, method, fit_pct (mean over the
    four transfers), fit_pct_min, max_zero_abs, worst_zero, invertible, on_bound, constrained, note),
    "chosen" (its index), "reason", "margin", "warnings" (the model is not invertible: what to do) and
    "notes" (the chosen fit sits on a bound). ``pool``: a concurrent.futures executor for the step fits
    (independent per transfer and order: the same results as without).
    """
    check_method(method)
    margin = zero_margin(Ts) if margin is None else float(margin)
    if not (0.0 <= margin < 1.0):
        raise ValueError(f"margin must be in [0, 1), got {margin!r}")
    orders = SELECT_ORDERS if order is None else (int(order),)
    ests = ESTIMATORS if method == "auto" else (method,)

    def fit_orders(ns, constrained=(), reuse=None) -> dict:
        """{n: {key: fit_step result}} for each order of ns: the transfers not in ``reuse`` fitted, in
        ``pool`` when given (each fit is independent)."""
        jobs, out = [], {n: {} for n in ns}
        for n in ns:
            for ax in "yz":
                ch, k0 = chunks[f"step_{ax}"], checks[f"step_{ax}"]["k0"]
                for i, o in enumerate("yz"):
                    key = o + ax
                    if reuse is not None and key in reuse:  # the same fit (same constraint) already done
                        out[n][key] = reuse[key]
                    else:
                        jobs.append((n, key, (ch.delta[:, i], k0, Ts, n, min(k0, BASELINE_SAMPLES),
                                              key in constrained)))
        args = [job[2] for job in jobs]
        results = pool.map(_fit_step_job, args) if pool is not None and len(jobs) > 1 else map(_fit_step_job, args)
        for (n, key, _), res in zip(jobs, results):
            out[n][key] = res
        order_ = [o + ax for ax in "yz" for o in "yz"]  # (the loop's order: yy, zy, yz, zz)
        return {n: {key: out[n][key] for key in order_} for n in ns}

    cands, fits_by = [], {}
    fitted = fit_orders(orders)
    for n in orders:
        fits_by[(n, ())] = fitted[n]
        for est in ests:
            cands.append(_evaluate(fits_by[(n, ())], est, n, Ts, S, margin))
    best = _best(cands)
    if best is None:  # the left-half-plane fallback of the output-error fit, judged in discrete time
        prev = {n: () for n in orders}
        for constrained in (("yy", "zz"), TRANSFERS):
            for n in orders[:1] if order is None else orders:  # (the fallback at the lowest order only)
                base = fits_by[(n, prev[n])]
                same = {k: base[k] for k in TRANSFERS if (k in constrained) == (k in prev[n])}
                fits_by[(n, constrained)] = fit_orders((n,), constrained, reuse=same)[n]
                prev[n] = constrained
                for est in ests:
                    if est == "armax":
                        continue  # ARMAX has no constraint: identical to the unconstrained candidate
                    cands.append(_evaluate(fits_by[(n, constrained)], est, n, Ts, S, margin, constrained))
            best = _best(cands)
            if best is not None:
                break
    warnings, notes = [], []
    usable = [c for c in cands if c["fit_pct"] is not None and c["max_zero_abs"] is not None]
    if best is not None:
        chosen = best
        others = [c for c in usable if not c["invertible"] and c["fit_pct"] > best["fit_pct"]]
        reason = (f"order {best['order']}, {best['method']}: the best mean step fit "
                  f"({best['fit_pct']:.3f} %) among the {sum(c['invertible'] for c in cands)} invertible "
                  f"candidates (max |invariant zero| of the sampled force path {best['max_zero_abs']:.4f} "
                  f"<= {1 - margin:.6g})")
        if best["constrained"]:
            reason += f", with the zeros of {', '.join(best['constrained'])} held in the left half-plane"
        if others:
            reason += ("; better fits refused as not invertible: " + ", ".join(
                f"order {c['order']} {c['method']} ({c['fit_pct']:.3f} %, |z| {c['max_zero_abs']:.4f})"
                for c in sorted(others, key=lambda c: -c["fit_pct"])[:3]))
        lower = [c for c in usable if c["invertible"] and c["order"] < best["order"]]
        if lower and best["order"] > min(orders):
            lb = max(lower, key=lambda c: c["fit_pct"])
            reason += (f"; the best lower-order one (order {lb['order']} {lb['method']}, {lb['fit_pct']:.3f} %) "
                       f"fits {best['fit_pct'] - lb['fit_pct']:.3f} points worse (more than {PARSIMONY_PCT:g})")
    else:
        if not usable:
            raise ValueError("no candidate D(s) could be fitted and realised: "
                             + "; ".join(f"order {c['order']} {c['method']}: {c['note']}" for c in cands))
        # nothing invertible: the Kalman filter (which does not need it) is what will run on the model, so
        # the best fit is written -- the first, best fit first, on which a Kalman design works
        ranked = sorted(usable, key=lambda c: -c["fit_pct"])
        chosen, hint = ranked[0], None
        for c in ranked[:4]:
            h = _kalman_hint(c, Ts, S)
            if h.startswith("`design --method kalman` works"):
                chosen, hint = c, h
                break
        z = chosen["worst_zero"]
        reason = (f"order {chosen['order']}, {chosen['method']}: no candidate is invertible; the best fit "
                  f"({chosen['fit_pct']:.3f} %) " + ("on which a Kalman design works " if hint else "")
                  + f"is written (max |invariant zero| {chosen['max_zero_abs']:.4f})")
        warnings.append(
            f"the identified model is not strongly detectable: its sampled force path has an invariant zero at "
            f"z = {z[0]:.4g}{z[1]:+.4g}j (|z| = {chosen['max_zero_abs']:.4f} > {1 - margin:.6g}) with every order "
            f"({', '.join(map(str, orders))}) and estimator tried: `design --method uio` and `--method inverse` "
            f"will refuse it, `design` with its default `--method auto` uses the Kalman filter; "
            f"{hint or _kalman_hint(chosen, Ts, S)}"
            + ("" if order is None else "; try without --order (orders 3, 4 are then compared)")
            + ("" if method == "auto" else "; try --method auto"))
    if chosen["on_bound"]:
        higher = [c for c in usable if c["order"] > chosen["order"]]
        if higher and not any(c["invertible"] for c in higher):
            hint = (f"the higher orders tried ({', '.join(sorted({str(c['order']) for c in higher}))}) "
                    "are not invertible (table)")
        else:
            hint = "a higher --order may absorb it"
        notes.append(f"the chosen fit sits on a bound of its parametrisation ({'; '.join(chosen['on_bound'])}): "
                     f"the model class misses a dynamic (e.g. the displacement sensor's lag); {hint}")
    fits = {}
    for k in TRANSFERS:
        res = fits_by[(chosen["order"], tuple(chosen["constrained"]))][k]
        tf = chosen["_chosen"][k]
        oe_txt = f"{res['oe'].fit_pct:.3f} %" if res["oe"] is not None else "failed"
        fits[k] = {"armax": res["armax"], "oe": res["oe"], "chosen": tf,
                   "reason": f"{tf.method}: fit {tf.fit_pct:.3f} % (armax {res['armax'].fit_pct:.3f} %, "
                             f"oe {oe_txt}); candidate order {chosen['order']} {chosen['method']}"}
    dyn = chosen["_dyn"]
    idx = cands.index(chosen)
    public = [{k: v for k, v in c.items() if not k.startswith("_")} for c in cands]
    selection = {"candidates": public, "chosen": idx, "reason": reason, "margin": margin,
                 "orders": list(orders), "estimators": list(ests), "warnings": warnings, "notes": notes}
    return dyn, fits, selection


def _kalman_hint(cand, Ts, S) -> str:
    """"`design --method kalman` works on this model (checked)" or why not."""
    try:
        m = Model.build(Ts, cand["_dyn"], np.asarray(S, float), {k: ([0.0], [1.0]) for k in TRANSFERS})
        design_observer(m, method="kalman")
    except (DesignError, ValueError, np.linalg.LinAlgError) as exc:
        return f"`design --method kalman` does not work on it either ({str(exc).split(';')[0]})"
    return "`design --method kalman` works on it (checked: detectable augmented pair, stable filter)"


def format_selection(sel: Mapping[str, Any]) -> list[str]:
    """Lines of the candidate table for the identification report."""
    lines = [f"D(s) order / estimator candidates (fit: mean simulation fit % of the four steps; |z|: largest "
             f"invariant zero of the sampled force path, invertible <= {1 - sel['margin']:.6g}):",
             "      order  method  constrained  fit %      min fit %  max |z|   invertible  on a bound"]
    footnotes: list[str] = []
    for i, c in enumerate(sel["candidates"]):
        mark = "  ->" if i == sel["chosen"] else "    "
        fp = "-" if c["fit_pct"] is None else f"{c['fit_pct']:.4f}"
        fm = "-" if c["fit_pct_min"] is None else f"{c['fit_pct_min']:.4f}"
        mz = "-" if c["max_zero_abs"] is None else f"{c['max_zero_abs']:.4f}"
        cons = ",".join(c["constrained"]) or "-"
        if c["on_bound"]:
            ob = "yes"
        elif c["note"]:  # (a note in full under the table, never a cut cell)
            if c["note"] not in footnotes:
                footnotes.append(c["note"])
            ob = f"[{footnotes.index(c['note']) + 1}]"
        else:
            ob = "-"
        lines.append(f"{mark}  {c['order']:5d}  {c['method']:6s}  {cons:11s}  {fp:9s}  {fm:9s}  {mz:8s}  "
                     f"{'yes' if c['invertible'] else 'NO':10s}  {ob}")
    lines += [f"  [{k + 1}] {n}" for k, n in enumerate(footnotes)]
    lines.append(f"  chosen: {sel['reason']}")
    lines += [f"  note: {n}; does it matter: it limits the fast part of a force estimate (the step fits, "
              "above); the quasi-static errors of the verdict already include it" for n in sel.get("notes", ())]
    return lines
