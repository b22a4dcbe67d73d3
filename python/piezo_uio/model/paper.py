"""The built-in model "paper": Rakotondrabe et al.'s 2-DoF piezo cantilever, with documented choices.

What comes from where
---------------------
**D(s), Eq. 5 - a reconstruction.** The printed coefficients of Eq. 5 are not available to this
project. ``EQ5_AS_PRINTED`` is a reconstruction, made to match every figure quoted from Eq. 5 in
DESIGN.md: DC gains 5.52, -0.325, -0.0713, 4.98 um/V; y resonance ~505 Hz, z ~445 Hz, damping
0.005-0.01; one real pole per transfer in 52-470 Hz; D_zy has the right-half-plane zero +3082 rad/s;
coefficients up to ~1.6e11; relative degree one with C B_F,d about 5e-3 um/mN at Ts = 50 us. Each is
DC * (s - z1)(s - z2) den(0) / (z1 z2) / ((s + p)(s^2 + 2 zeta wn s + wn^2)), rounded to 4 significant
digits "as printed" (i.e. *not* normalised, like the paper's):

    ====  =========  =====  ==========  =======================
    key   resonance  zeta   real pole   zeros [rad/s]
    ====  =========  =====  ==========  =======================
    yy    505 Hz     0.006  470 Hz      -4000, -60000
    yz    498 Hz     0.008   52 Hz      -5000, -40000
    zy    512 Hz     0.010  150 Hz      +3082, -30000
    zz    445 Hz     0.005  300 Hz      -3000, -45000
    ====  =========  =====  ==========  =======================

The model is marked ``metadata = {"source": ..., "eq5_reconstructed": True}``. It is loaded through
the same code path as a model file (``Model.from_dict``), so D is normalised on load and the DC gains
(``metadata["normalisation"]``) are folded into the PI weights, as the paper's text prescribes.

**Compliance s_p (not published).** Beam theory for the PZT bimorph, 22 mm long (L), 1 mm (y) by
0.9 mm (z) cross-section, E about 60 GPa, as a clamped-free cantilever, tip stiffness k = 3 E I / L^3:
bending in y, I = 0.9 * 1^3 / 12 = 0.075 mm^4, k = 1.27 N/mm, compliance 0.79 um/mN; bending in z,
I = 1 * 0.9^3 / 12 = 0.0608 mm^4, k = 1.03 N/mm, compliance 0.97 um/mN. Rounded:
s_yy = 0.80, s_zz = 1.00 um/mN. The cross terms (axis misalignment of the electrodes and the
principal axes, and the piezo coupling) are taken at a few per cent of the direct ones:
s_yz = 0.03, s_zy = 0.02 um/mN. In Eq. 1 s_ij multiplies D_ij (each s_ij is a coefficient of its own
transfer), so the matrix need not be symmetric.

**PI operators (not published).** 15 hysterons per transfer (as in the paper), thresholds
r_k = 10 V * k / 15, k = 0..14 (r_0 = 0 is the linear term, r_14 = 9.33 V < 10 V, so the whole operator
is exercised by the +-10 V range). Shape of the weights: a linear term plus geometrically decaying
hysterons, w_0 = 1, w_k = c q^(k-1) (k = 1..14), q = 0.845. For that shape the hysteresis (loop width
at U = 0 divided by the peak-to-peak output, on the periodic loop of a sine; the PI is rate independent
so the 0.1 Hz of the paper's Fig. 3 only matters for the dynamics) is

    H(A) = sum_k w_k min(r_k, (A - r_k)+) / sum_k w_k (A - r_k)+,

and q = 0.845 makes H nearly the same at A = 5 V and A = 10 V. c = 0.180 gives about 15 % for the
direct transfers (yy, zz); c = 0.015 gives about 2 % for the cross transfers (yz, zy: "almost
linear" in the paper). The weights are then scaled so that the slope of the line through the two
turning points of the periodic +-10 V loop is 1. From rest, the turning points 0 -> +A -> -A -> +A
(by rate independence exactly what a sampled sine gives at its peaks) leave every play at
s_k = +-(A - r_k)+, so the slope is sum_k w_k (A - r_k)+ / A: after the fold
of the DC gain at load time that slope equals the DC gain of Eq. 5 (5.52, -0.325, -0.0713, 4.98 um/V),
and the cross transfers' weights carry the negative sign of their static gain (a PI negative as a
whole, see ``piezo_uio.model.model``).
"""

from __future__ import annotations

import numpy as np

from piezo_uio.model.conventions import TRANSFERS, UNITS
from piezo_uio.model.model import FORMAT, VERSION, Model

__all__ = [
    "EQ5_AS_PRINTED",
    "COMPLIANCE",
    "SAMPLE_TIME",
    "N_HYSTERONS",
    "THRESHOLDS",
    "PI_SHAPE",
    "paper_dict",
    "paper_model",
]

SAMPLE_TIME = 5e-05  # [s], the paper's Ts = 50 us

#: Eq. 5 (reconstruction, see the module docstring), "as printed": not DC-normalised.
EQ5_AS_PRINTED = {
    "yy": ([683.8, 4.377e7, 1.641e11], [1.0, 2991.0, 1.018e7, 2.973e10]),
    "yz": ([-5.198, -2.339e5, -1.040e9], [1.0, 376.8, 9.807e6, 3.199e9]),
    "zy": ([7.522, 2.025e5, -6.954e8], [1.0, 1007.0, 1.041e7, 9.754e9]),
    "zz": ([543.6, 2.609e7, 7.339e10], [1.0, 1913.0, 7.870e6, 1.474e10]),
}

#: s_p [um/mN], [[s_yy, s_yz], [s_zy, s_zz]] (beam theory, see the module docstring).
COMPLIANCE = [[0.80, 0.03], [0.02, 1.00]]

N_HYSTERONS = 15
MAX_VOLTAGE = 10.0  # [V]
THRESHOLDS = [MAX_VOLTAGE * k / N_HYSTERONS for k in range(N_HYSTERONS)]

#: weight shape w_0 = 1, w_k = c q^(k-1): (c, q) per transfer.
PI_SHAPE = {"yy": (0.180, 0.845), "yz": (0.015, 0.845), "zy": (0.015, 0.845), "zz": (0.180, 0.845)}

SOURCE = (
    "Rakotondrabe et al., 2-DoF piezoelectric cantilever: Eq. 5 reconstruction (the printed "
    "coefficients were not available; rebuilt to match the DC gains, resonances, damping, real poles "
    "and the D_zy right-half-plane zero quoted from it), compliance from beam theory, 15-hysteron PI "
    "weights chosen for ~15 % (direct) / ~2 % (cross) hysteresis; see piezo_uio.model.paper"
)


def _major_loop_slope(thresholds, weights, amplitude: float = MAX_VOLTAGE) -> float:
    """Slope of the line through the turning points of the periodic +-A loop of a classical PI.

    From rest, the turning points +A, -A, +A leave play k at (A - r_k)+, -(A - r_k)+, (A - r_k)+, so
    the two turning points are -G and +G with G = sum_k w_k (A - r_k)+ (summed in hysteron order, as
    the PI's output is) and the slope is G / A.
    """
    total = 0.0
    for r, w in zip(np.asarray(thresholds, dtype=np.float64).tolist(), np.asarray(weights, dtype=np.float64).tolist()):
        total += w * max(amplitude - r, 0.0)
    return total / amplitude


def _unit_pi(key: str):
    c, q = PI_SHAPE[key]
    w = np.concatenate([[1.0], c * q ** np.arange(N_HYSTERONS - 1)])
    w = w / _major_loop_slope(THRESHOLDS, w)
    return list(THRESHOLDS), w.tolist()


def paper_dict() -> dict:
    """The model-file dictionary of the paper model, D as printed (not normalised), PI of unit slope."""
    hyst = {}
    for key in TRANSFERS:
        r, w = _unit_pi(key)
        hyst[key] = {"thresholds": r, "weights": w}
    return {
        "format": FORMAT,
        "version": VERSION,
        "sample_time": SAMPLE_TIME,
        "units": dict(UNITS),
        "dynamics": {k: {"num": list(n), "den": list(d)} for k, (n, d) in EQ5_AS_PRINTED.items()},
        "compliance": [list(row) for row in COMPLIANCE],
        "hysteresis": hyst,
        "source": SOURCE,
        "eq5_reconstructed": True,
    }


def paper_model() -> Model:
    """The built-in model "paper" (normalised on load; ``metadata["normalisation"]`` holds the DC gains)."""
    return Model.from_dict(paper_dict(), source="paper", name="paper")
