"""The paper's force-estimation experiments in simulation (Figs. 5 and 6), the mismatched plant, metrics.

* :func:`fig5_null_force` -- null force, voltage steps of +-5 V levels on both axes at different times;
* :func:`fig6_pushes` -- zero voltage, smooth pushes of about 10 mN (raised-cosine rise in 0.3 s, held,
  released) on y then z;
* :func:`mismatched_model` -- the "lab" plant: every resonance 1 % higher, its damping 30 % higher;
* :func:`simulate_lab` -- measured displacements (true plant + white sensor noise) and the g = Gamma(U)
  the observer computes from the voltages with *its* model;
* :func:`metrics` / :func:`evaluate` -- the error figures of the targets (null-force max error with and
  without the 30 ms after each step, tracking RMS and max, per axis).

Every scenario is a dict: ``t`` (N,) [s], ``U`` (N, 2) [V], ``F`` (N, 2) [mN], ``step_times`` [s],
``name``. Sample k holds U[k], F[k] over [t_k, t_k + Ts) (zero-order hold), as the plant expects.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from piezo_uio.hysteresis.front_end import front_end
from piezo_uio.model.realization import TRANSFERS
from piezo_uio.runtime.plant import Estimator, Plant

__all__ = [
    "fig5_null_force",
    "fig6_pushes",
    "mismatched_model",
    "simulate_lab",
    "metrics",
    "evaluate",
    "evaluate_targets",
    "TARGETS",
    "format_targets",
]

#: Targets [mN], per axis: (exact plant, mismatched plant) (README "What it achieves").
TARGETS = {"null_force_max": (0.05, 0.15), "tracking_rms": (0.15, 0.2)}


def _time(Ts, duration):
    n = int(round(duration / Ts))
    return np.arange(n) * Ts


def fig5_null_force(Ts, duration=1.7, step_period=0.2, level=5.0, first_step=0.1, offset=0.1,
                    levels_y=(1, -1, 0, 1, 0, -1, 1, 0), levels_z=(-1, 1, 0, -1, 1, 0, -1, 0)):
    """Null force under voltage steps (Fig. 5): Uy changes at first_step + i step_period, Uz
    ``offset`` later, to ``level`` times the next entry of levels_y / levels_z [V].

    Returns dict(name, t, U, F (zeros), step_times (sorted, both axes)).
    """
    t = _time(Ts, duration)
    U = np.zeros((t.size, 2))
    steps = []
    for axis, (levels, t0) in enumerate(((levels_y, first_step), (levels_z, first_step + offset))):
        for i, lv in enumerate(levels):
            ts = t0 + i * step_period
            if ts >= t[-1]:
                break
            U[t >= ts - 0.5 * Ts, axis] = level * lv
            steps.append(ts)
    return {"name": "null_force", "t": t, "U": U, "F": np.zeros_like(U), "step_times": sorted(steps)}


def _smooth_push(t, start, rise, hold, amplitude):
    """Raised-cosine rise over ``rise`` s from ``start``, held ``hold`` s, raised-cosine release."""
    f = np.zeros_like(t)
    a = (t - start) / rise
    up = (a >= 0) & (a < 1)
    f[up] = 0.5 * (1 - np.cos(math.pi * a[up]))
    t_hold = start + rise
    f[(t >= t_hold) & (t < t_hold + hold)] = 1.0
    b = (t - t_hold - hold) / rise
    down = (b >= 0) & (b < 1)
    f[down] = 0.5 * (1 + np.cos(math.pi * b[down]))
    return amplitude * f


def fig6_pushes(Ts, duration=2.2, amplitude=(10.0, 10.0), rise=0.3, hold=0.4, starts=(0.1, 0.9)):
    """Zero voltage and smooth pushes (Fig. 6): Fy from starts[0], Fz from starts[1] [s].

    Returns dict(name, t, U (zeros), F, step_times (empty: no voltage step)).
    """
    t = _time(Ts, duration)
    F = np.zeros((t.size, 2))
    for axis in range(2):
        F[:, axis] = _smooth_push(t, starts[axis], rise, hold, amplitude[axis])
    return {"name": "tracking", "t": t, "U": np.zeros_like(F), "F": F, "step_times": []}


def mismatched_model(model, freq_scale=1.01, damping_scale=1.30):
    """The model with every complex pole pair of every D_ij at wn * freq_scale, zeta * damping_scale.

    Real poles and all zeros unchanged, DC gain kept at 1 (numerator rescaled), PI and compliance
    unchanged. Works on ``piezo_uio.model.model.Model`` (dataclasses.replace, so it is validated again).
    """
    dyn = {}
    for key in TRANSFERS:
        tr = model.dynamics[key]
        num = np.asarray(tr.num, float)
        den = np.asarray(tr.den, float)
        poles = np.roots(den)
        new = []
        for p in poles:
            if abs(p.imag) > 1e-9 * abs(p):
                wn = abs(p)
                zeta = -p.real / wn
                wn2, z2 = wn * freq_scale, min(zeta * damping_scale, 1.0)
                new.append(complex(-z2 * wn2, math.copysign(wn2 * math.sqrt(1 - z2 * z2), p.imag)))
            else:
                new.append(p)
        den2 = np.real(np.poly(new)) * den[0]
        num2 = num * (den2[-1] / den[-1])  # keeps num(0)/den(0)
        dyn[key] = type(tr)(num=num2, den=den2)
    meta = dict(getattr(model, "metadata", {}) or {})
    meta.pop("normalisation", None)
    meta["mismatch"] = {"freq_scale": freq_scale, "damping_scale": damping_scale}
    return dataclasses.replace(model, dynamics=dyn, metadata=meta)


def _gamma(model, U):
    """g = Gamma(U) (N, 4) with the numpy operators of ``piezo_uio.hysteresis``, evaluated once per run of
    constant U.

    Exact: a play operator fed the same input twice in a row returns the same output, so the PI
    only needs the samples where U changes (the scenarios hold U piecewise constant).
    """
    U = np.asarray(U, dtype=float)
    if any(model.hysteresis[k].creep is not None for k in model.hysteresis):
        return front_end(model).run(U)  # creep moves under a held U: every sample
    change = np.ones(U.shape[0], dtype=bool)
    change[1:] = np.any(U[1:] != U[:-1], axis=1)
    idx = np.nonzero(change)[0]
    g_runs = front_end(model).run(U[idx])
    return g_runs[np.cumsum(change) - 1]


def simulate_lab(model_true, scenario, noise_rms=0.005, seed=0, observer_model=None):
    """Measured displacements of the true plant with white sensor noise.

    The plant is the compiled plant of Eq. 1 (:class:`piezo_uio.runtime.plant.Plant`, checked step for
    step against the independent reference in the tests), delta[k] = C x[k],
    x[k+1] = Ad x[k] + Bd (g[k] + E F[k]). Returns dict(delta (N, 2) noisy [um], delta_clean,
    g (N, 4) = Gamma(U) of ``observer_model`` (default ``model_true``), noise (N, 2)).
    """
    U, F = np.asarray(scenario["U"], float), np.asarray(scenario["F"], float)
    delta_clean = Plant(model_true).simulate(U, F)
    rng = np.random.default_rng(seed)
    noise = noise_rms * rng.standard_normal(delta_clean.shape)
    g = _gamma(model_true if observer_model is None else observer_model, U)
    return {"delta": delta_clean + noise, "delta_clean": delta_clean, "g": g, "noise": noise}


def metrics(t, F, F_hat, step_times=(), exclude=0.030):
    """Per-axis error figures [mN]: max |e|, max |e| outside [ts, ts + exclude) of every step, RMS."""
    t = np.asarray(t)
    e = np.asarray(F_hat) - np.asarray(F)
    keep = np.ones(t.size, dtype=bool)
    for ts in step_times:
        keep &= ~((t >= ts - 1e-12) & (t < ts + exclude))
    return {
        "max": np.max(np.abs(e), axis=0).tolist(),
        "max_excluding": np.max(np.abs(e[keep]), axis=0).tolist(),
        "rms": np.sqrt(np.mean(e ** 2, axis=0)).tolist(),
        "exclude_s": exclude,
    }


def evaluate(model, observer, true_model=None, noise_rms=0.005, seed=0, run=None, scenarios=None):
    """Run ``observer`` (designed on ``model``) on both experiments with ``true_model`` as the plant.

    ``run(observer, delta, g) -> dict(F_hat, ...)`` runs the observer from the Gamma outputs g of
    ``model``; by default the compiled runtime (:class:`piezo_uio.runtime.plant.Estimator`) runs it from the
    scenario's voltages U, through its own front end (the same Gamma of ``model``).
    Returns {"null_force": metrics, "tracking": metrics} (plus the signals under "signals").
    """
    true_model = model if true_model is None else true_model
    Ts = float(model.sample_time)
    scenarios = scenarios or (fig5_null_force(Ts), fig6_pushes(Ts))
    out = {"signals": {}}
    for i, sc in enumerate(scenarios):
        lab = simulate_lab(true_model, sc, noise_rms=noise_rms, seed=seed + i, observer_model=model)
        if run is None:
            F_hat = Estimator(observer, model).run(sc["U"], lab["delta"]).F_hat
        else:
            F_hat = run(observer, lab["delta"], lab["g"])["F_hat"]
        out[sc["name"]] = metrics(sc["t"], sc["F"], F_hat, sc["step_times"])
        out["signals"][sc["name"]] = {"scenario": sc, "lab": lab, "F_hat": F_hat}
    return out


def evaluate_targets(model, observer, noise_rms=0.005, seed=0, run=None, scenarios=None):
    """Both plants (exact and mismatched); returns {"exact": ..., "mismatched": ..., "pass": bool}."""
    res = {}
    for label, true in (("exact", model), ("mismatched", mismatched_model(model))):
        r = evaluate(model, observer, true_model=true, noise_rms=noise_rms, seed=seed, run=run,
                     scenarios=scenarios)
        r.pop("signals")
        res[label] = r
    ok = True
    for j, label in enumerate(("exact", "mismatched")):
        ok &= max(res[label]["null_force"]["max"]) <= TARGETS["null_force_max"][j]
        ok &= max(res[label]["tracking"]["rms"]) <= TARGETS["tracking_rms"][j]
    res["pass"] = bool(ok)
    return res


def format_targets(res, label=""):
    """One text block of evaluate_targets' figures against the targets."""
    lines = [f"{label}  (mN, per axis y / z; target in brackets)"]
    for j, plant in enumerate(("exact", "mismatched")):
        nf = res[plant]["null_force"]
        tr = res[plant]["tracking"]
        lines.append(
            f"  {plant:10s} null-force max {nf['max'][0]:.4f} / {nf['max'][1]:.4f} "
            f"[{TARGETS['null_force_max'][j]}]  excl. 30 ms {nf['max_excluding'][0]:.4f} / "
            f"{nf['max_excluding'][1]:.4f}   tracking rms {tr['rms'][0]:.4f} / {tr['rms'][1]:.4f} "
            f"[{TARGETS['tracking_rms'][j]}]  max {tr['max'][0]:.4f} / {tr['max'][1]:.4f}"
        )
    return "\n".join(lines)


def main(argv=None):
    """``python -m piezo_uio.sim.scenarios [--method M] [design options]``: the target table.

    Designs on the built-in paper model (or ``--model FILE``) and prints the design summary and the
    target figures for the exact and the mismatched plant. Without --method: every method's
    default design, plus the paper's literal first-order filter with tau_f = Ts.
    """
    import argparse
    import ast

    from piezo_uio.model.loader import load_model
    from piezo_uio.observer.design import METHODS, design_observer

    p = argparse.ArgumentParser(prog="python -m piezo_uio.sim.scenarios", description=main.__doc__)
    p.add_argument("--model", default="paper")
    p.add_argument("--method", choices=METHODS)
    p.add_argument("--noise-rms", type=float, default=0.005, help="sensor noise [um RMS]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="design_observer keyword, e.g. --set bandwidth=60 --set filter_order=2")
    a = p.parse_args(argv)
    model = load_model(a.model)
    kw = {}
    for item in a.set:
        k, _, v = item.partition("=")
        try:
            kw[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            kw[k] = v
    if a.method:
        runs = [dict(method=a.method, **kw)]
    else:
        runs = [dict(method=m, **kw) for m in METHODS] + [dict(method="uio", tau_f=model.sample_time)]
    for run in runs:
        obs = design_observer(model, noise_rms=a.noise_rms, allow_unstable=True, **run)
        rep = obs.report
        label = ", ".join(f"{k}={v}" for k, v in run.items())
        if not rep["stable"]:
            print(f"{label}: UNSTABLE (spectral radius {rep['spectral_radius']:.6g})\n")
            continue
        res = evaluate_targets(model, obs, noise_rms=a.noise_rms, seed=a.seed)
        print(format_targets(res, label))
        print(f"  design: {rep.get('filter') or rep.get('structure')}; nw = {obs.nw}; "
              f"bandwidth {rep['force_bandwidth_hz'][0]:.1f} / {rep['force_bandwidth_hz'][1]:.1f} Hz; "
              f"force noise {rep['expected_force_noise_rms_mN'][0]:.2g} / "
              f"{rep['expected_force_noise_rms_mN'][1]:.2g} mN RMS; targets {'met' if res['pass'] else 'NOT met'}\n")


if __name__ == "__main__":
    main()
