"""The compiled front end of model file version 2 (pi, api, preisach, everett, creep; docs/hysteresis.md)
against an independent plain-Python implementation of docs/hysteresis.md written here from the spec
(relay by relay, play by play, mode by mode; no code shared with the C++ or piezo_uio): 1e-10 over 1e5
samples of random walk + sine + steps with non-finite samples, and the general observer / plant runtime
built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_uio import _core
from piezo_uio.errors import ModelError
from piezo_uio.model.hysteresis_params import parse_hysteresis
from piezo_uio.model.loader import load_model
from piezo_uio.observer.design import design_observer
from piezo_uio.reference.observer import ReferenceObserver
from piezo_uio.runtime.front_end import core_front_end, front_end_spec, is_classical_pi, model_front_end
from piezo_uio.runtime.plant import STATUS_VOLTAGE_HELD, Estimator, Plant
from sizes import n_samples

N = n_samples()  # issue 12: C++ against the reference within 1e-10 over 1e5 samples (pytest --full; 1e4 quick)
TS = 5e-5
KEYS = ("yy", "yz", "zy", "zz")


# ------------------------------------------------------------------------------------------------
# The reference: docs/hysteresis.md, literally (a loop over samples; numpy only for the relay / play
# arrays of one sample).
# ------------------------------------------------------------------------------------------------
class SpecEverett:
    """docs/hysteresis.md, "everett", literally: E(a, b) from its defining sums over the cells, the
    turning points m_0..m_n and partial sums C_k as Python lists, rules 1-4, capacity M = N + 34, the
    demagnetising staircase. Returns F (g = a_1 u + F - F_0 is formed by the caller)."""

    def __init__(self, edges):
        self.e = np.asarray(edges, float)
        self.h = np.diff(self.e)
        self.n = self.e.size - 1
        self.M = self.n + 34

    def set_weights(self, weights):
        n = self.n
        mu = np.zeros((n, n))
        k = 0
        for i in range(n):
            for j in range(i + 1):
                mu[i, j] = weights[k]
                k += 1
        self.off = np.tril(mu, -1)  # i > j
        self.diag = np.diag(mu).copy()

    def E(self, a, b):
        s = np.minimum(np.maximum((a - self.e[:-1]) / self.h, 0.0), 1.0)  # s_i(a)
        r = np.minimum(np.maximum((self.e[1:] - b) / self.h, 0.0), 1.0)  # r_j(b)
        t = np.maximum(s - (1.0 - r), 0.0)
        return float(s @ self.off @ r + self.diag @ (t * t))

    def T(self, q):
        m = self.m
        return self.E(m[q], m[q - 1]) if q % 2 == 1 else -self.E(m[q - 1], m[q])

    def state(self):
        n = len(self.m) - 1
        return 0.0 if n == 0 else self.C[n - 1] + self.T(n)

    def F(self):
        return self.Fk  # the state after the last update (computed once per update)

    def update(self, x):
        x = min(max(x, self.e[0]), self.e[-1])
        m, C = self.m, self.C
        n = len(m) - 1
        rising = n % 2 == 1
        if x == m[n]:
            return
        self.Fk = self._update(x, m, C, n, rising)

    def _update(self, x, m, C, n, rising):
        if (rising and x < m[n]) or (not rising and x > m[n]):  # reversal
            C.append(self.F())  # C_n (C has entries C_0..C_{n-1})
            if n + 2 > self.M:  # full: remove the last two frozen points m_{n-1}, m_n
                del m[n - 1:], C[n - 1:]
            m.append(x)
            rising = not rising
        else:
            m[n] = x
        while len(m) - 1 >= 3 and (x >= m[-3] if rising else x <= m[-3]):
            del m[-3:-1], C[-2:]  # m_{n-2}, m_{n-1} and their C_{n-2}, C_{n-1}
        return self.state()

    def reset(self):
        self.m, self.C = [self.e[0]], []  # C[k] = C_k for the frozen points k < n
        self.Fk = 0.0
        n, e = self.n, self.e
        for k in range(n):
            if not e[n - k] > 0:
                break
            self.update(e[n - k])
            if not e[k + 1] < 0:
                break
            self.update(e[k + 1])
        self.update(0.0)
        return self.F()


def spec_transfer(entry: dict, Ts: float, u: np.ndarray) -> np.ndarray:
    kind = entry.get("kind", "pi")
    g = np.empty(len(u))
    if kind == "everett":
        ev = SpecEverett(entry["edges"])
        ev.set_weights(entry["weights"])
        F0 = ev.reset()
        a1 = float(entry.get("linear", 0.0))
    elif kind in ("pi", "api"):
        r = np.asarray(entry["thresholds"], float)
        w = np.asarray(entry["weights"], float)
        poly = list(entry.get("poly", [])) if kind == "api" else []
        s = np.zeros(r.size)  # s_i[-1] = 0
    else:
        e = np.asarray(entry["edges"], float)
        n = e.size - 1
        c = (e[:-1] + e[1:]) / 2  # cell centres
        pairs = [(i, j) for i in range(n) for j in range(i + 1)]  # weights order: i = 0..N-1, j = 0..i
        alpha = np.array([c[i] for i, _ in pairs])
        beta = np.array([c[j] for _, j in pairs])
        mu = np.asarray(entry["weights"], float)
        R0 = (alpha + beta < 0).astype(float)  # demagnetised: R_ij[-1] = 1 if c_i + c_j < 0
        R = R0.copy()
    creep = entry.get("creep")
    if creep:
        a = np.exp(-Ts / np.asarray(creep["time_constants"], float))
        cg = np.asarray(creep["gains"], float)
        z = np.zeros(a.size)
    h = 0.0
    for k in range(len(u)):
        x = float(u[k])
        if math.isfinite(x):  # a non-finite u holds the operator (h); creep keeps running on it
            if kind == "everett":
                ev.update(x)
                h = a1 * x + ev.F() - F0
            elif kind in ("pi", "api"):
                s = np.maximum(x - r, np.minimum(x + r, s))
                h = float(np.dot(w, s))
                for p, ap in enumerate(poly, start=2):
                    h += ap * x ** p
            else:
                R = np.where(x >= alpha, 1.0, np.where(x <= beta, 0.0, R))
                h = float(np.dot(mu, R - R0))
        if creep:
            z = a * z + (1 - a) * h
            g[k] = h + float(np.dot(cg, z))
        else:
            g[k] = h
    return g


def spec_front_end(hyst: dict, Ts: float, U: np.ndarray) -> np.ndarray:
    return np.column_stack([spec_transfer(hyst[k], Ts, U[:, j]) for k, j in zip(KEYS, (0, 1, 0, 1))])


# ------------------------------------------------------------------------------------------------
# Test models (hand-written: model file version 2 entries) and inputs
# ------------------------------------------------------------------------------------------------
def preisach_entry(n: int, lo: float, hi: float, seed: int, scale: float = 1.0, uniform: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    edges = np.linspace(lo, hi, n + 1)
    if not uniform:
        edges[1:-1] += rng.uniform(-0.3, 0.3, n - 1) * (hi - lo) / n
    # a Preisach density: positive, concentrated near the diagonal (narrow loops), as identified ones
    w = []
    for i in range(n):
        for j in range(i + 1):
            w.append(scale * (hi - lo) / n * (0.6 if i == j else 0.15 * math.exp(-(i - j) / 3.0)) * rng.uniform(0.5, 1.5))
    return {"kind": "preisach", "edges": edges.tolist(), "weights": w}


def v2_model() -> dict:
    r = [10.0 * k / 15 for k in range(15)]
    w = [4.0 if k == 0 else 0.6 * 0.8 ** k for k in range(15)]
    yy = preisach_entry(20, -10, 10, 1)
    yy["creep"] = {"time_constants": [0.01, 0.1, 1.0], "gains": [0.02, 0.03, 0.01]}
    yz = {"kind": "pi", "thresholds": r[:8], "weights": [-0.02 * x for x in w[:8]]}
    zy = {"kind": "api", "thresholds": r, "weights": [0.01 * x for x in w], "poly": [0.004, -3e-4, 2e-5],
          "creep": {"time_constants": [0.05], "gains": [0.04]}}
    zz = preisach_entry(24, -11, 9, 2, scale=0.9, uniform=False)
    zz["creep"] = {"time_constants": [0.02, 0.5], "gains": [0.05, -0.01]}
    return {"yy": yy, "yz": yz, "zy": zy, "zz": zz}


def hard_input(n: int, seed: int) -> np.ndarray:
    """Random walk + sine + steps on both inputs, beyond the grids at times, some values exactly on cell
    centres and edges, and a few non-finite samples."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    walk = np.cumsum(rng.normal(0, 0.05, (n, 2)), axis=0)
    walk = 9.0 * np.tanh(walk / 9.0)
    sine = np.column_stack([6 * np.sin(2 * np.pi * 0.7 * t) * np.exp(-t / 3), 7 * np.sin(2 * np.pi * 1.3 * t + 1)])
    steps = np.repeat(rng.uniform(-5, 5, (n // 2500 + 1, 2)), 2500, axis=0)[:n]
    U = np.where((np.arange(n) // (n // 5) % 2 == 0)[:, None], walk + 0.5 * steps, sine + steps)
    U[::97] = np.round(U[::97])  # integers: edges / centres of the uniform grids
    U[::89, 1] = np.round(U[::89, 1] * 2) / 2
    k = 2 * n // 5
    U[k:k + 500, 0] = 14.0  # beyond every grid
    k += n // 100
    U[k:k + 500, 1] = -13.0
    U[rng.integers(0, n, 30), 0] = np.nan
    U[rng.integers(0, n, 30), 1] = np.inf
    U[rng.integers(0, n, 10), 1] = -np.inf
    return U


@pytest.fixture(scope="module")
def hyst():
    return v2_model()


@pytest.fixture(scope="module")
def U():
    return hard_input(N, 12)


@pytest.fixture(scope="module")
def g_ref(hyst, U):
    return spec_front_end(hyst, TS, U)


# ------------------------------------------------------------------------------------------------
def test_cpp_front_end_matches_spec_1e5_samples(hyst, U, g_ref):
    fe = core_front_end(hyst, TS)
    assert fe.kinds == ["preisach", "pi", "api", "preisach"]
    assert fe.creep_modes == [3, 0, 1, 2]
    g = fe.run(U)
    assert g.shape == (N, 4) and np.all(np.isfinite(g))
    # issue 12: within 1e-10 [um] (outputs up to ~40 um: the same sums in another order, ~1e-14)
    assert np.max(np.abs(g - g_ref)) <= 1e-10
    # the loops are not trivial: hysteresis, saturation and creep all show in the reference
    assert np.ptp(g_ref[:, 0]) > 10 and np.ptp(g_ref[:, 3]) > 10


def test_cpp_front_end_chunked_and_reset(hyst, U, g_ref):
    fe = core_front_end(hyst, TS)
    m = min(30000, N)
    parts = [fe.run(U[s:min(s + 7919, m)]) for s in range(0, m, 7919)]
    assert np.max(np.abs(np.vstack(parts) - g_ref[:m])) <= 1e-10
    fe.reset()
    assert np.all(fe.output == 0)
    g1 = np.array([fe.step(*U[k]) for k in range(200)])
    assert np.max(np.abs(g1 - g_ref[:200])) <= 1e-10


@pytest.mark.parametrize("kind", ["pi", "api", "preisach", "everett"])
def test_each_kind_alone_with_and_without_creep(kind, U):
    base = v2_model()
    entry = {"pi": base["yz"], "api": {k: v for k, v in base["zy"].items() if k != "creep"},
             "preisach": {k: v for k, v in base["yy"].items() if k != "creep"},
             "everett": dict({k: v for k, v in base["yy"].items() if k != "creep"}, kind="everett", linear=2.5)}[kind]
    for creep in (None, {"time_constants": [0.003, 0.03, 0.3, 3.0], "gains": [0.01, 0.02, -0.005, 0.03]}):
        e = dict(entry, **({"creep": creep} if creep else {}))
        hyst = {k: e for k in KEYS}
        # (the everett reference loop is the slow one; 2e4 / 6000 under pytest --full)
        u = U[:n_samples(20_000, 10_000)] if kind != "everett" else U[:n_samples(6_000, 3_000)]
        assert np.max(np.abs(core_front_end(hyst, TS).run(u) - spec_front_end(hyst, TS, u))) <= 1e-10


def test_version1_entries_and_classical_detection():
    v1 = {k: {"thresholds": [0.0, 1.0], "weights": [1.0, 0.5]} for k in KEYS}
    spec = front_end_spec(v1)
    assert is_classical_pi(spec)
    assert not is_classical_pi(front_end_spec(v2_model()))
    withcreep = dict(v1, zz={"thresholds": [0.0], "weights": [1.0], "creep": {"time_constants": [0.1], "gains": [0.1]}})
    assert not is_classical_pi(front_end_spec(withcreep))
    u = np.column_stack([np.linspace(-5, 5, 300), np.linspace(3, -3, 300)])
    assert np.max(np.abs(core_front_end(v1, TS).run(u) - spec_front_end(v1, TS, u))) <= 1e-12


@pytest.mark.parametrize("entry, where", [
    ({"kind": "preisach", "edges": [0, 1, 1, 2], "weights": [1] * 6}, "hysteresis.yy.edges[2]"),
    ({"kind": "preisach", "edges": [0, 1, 2], "weights": [1] * 4}, "hysteresis.yy.weights"),
    ({"kind": "preisach", "edges": [0, 1, 2], "weights": [1, float("nan"), 1]}, "hysteresis.yy.weights[1]"),
    ({"kind": "pi", "thresholds": [0, 1], "weights": [1, -1]}, "hysteresis.yy.weights[1]"),
    ({"kind": "pi", "thresholds": [-1, 1], "weights": [1, 1]}, "hysteresis.yy.thresholds[0]"),
    ({"kind": "api", "thresholds": [0], "weights": [1], "poly": [1, 2, 3, 4]}, "hysteresis.yy.poly"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "creep": {"time_constants": [0.1, 0], "gains": [1, 1]}},
     "hysteresis.yy.creep.time_constants[1]"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "creep": {"time_constants": [1] * 5, "gains": [1] * 5}},
     "hysteresis.yy.creep.time_constants"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "creep": {"time_constants": [1], "gains": [1, 2]}},
     "hysteresis.yy.creep"),
    ({"kind": "maxwell", "thresholds": [0], "weights": [1]}, "hysteresis.yy.kind"),
    ({"kind": "preisach", "weights": [1]}, "hysteresis.yy.edges"),
    ({"kind": "everett", "edges": [0, 1, 2], "weights": [1] * 4}, "hysteresis.yy.weights"),
    ({"kind": "everett", "edges": [0, 2, 1], "weights": [1] * 3}, "hysteresis.yy.edges[2]"),
    ({"kind": "everett", "edges": [0, 1], "weights": [1], "linear": float("inf")}, "hysteresis.yy.linear"),
    ({"kind": "pi", "thresholds": "0 1", "weights": [1, 1]}, "hysteresis.yy.thresholds"),
])
def test_bad_entries_name_the_parameter(entry, where):
    with pytest.raises(ModelError) as exc:
        parse_hysteresis(entry, "model.json", "hysteresis.yy")
    assert str(exc.value).startswith(f"model.json: {where}:")


def test_core_refuses_bad_dicts_with_the_transfer_named():
    good = {"thresholds": [0.0], "weights": [1.0]}
    with pytest.raises(ValueError, match=r"hysteresis\.zy \(preisach\): .*strictly increasing"):
        _core.Hysteresis([good, good, {"kind": "preisach", "edges": [1.0, 0.0], "weights": [1.0]}, good], TS)
    with pytest.raises(ValueError, match=r"hysteresis\.yz \(everett\): .*strictly increasing"):
        _core.Hysteresis([good, {"kind": "everett", "edges": [0.0, 0.0], "weights": [1.0]}, good, good], TS)
    with pytest.raises(ValueError, match=r"hysteresis\.yz\.kind"):
        _core.Hysteresis([good, {"kind": "bouc-wen"}, good, good], TS)
    with pytest.raises(ValueError, match=r"hysteresis: expected 4"):
        _core.Hysteresis([good], TS)
    with pytest.raises(ValueError, match=r"hysteresis\.yy\.creep: .*> 0"):
        _core.Hysteresis([dict(good, creep={"time_constants": [1.0], "gains": [1.0]})] + [good] * 3, 0.0)
    with pytest.raises(ModelError, match="sample_time"):
        core_front_end({k: good for k in KEYS}, float("nan"))


def test_model_front_end_applies_the_dc_normalisation():
    d = load_model("paper").to_dict()
    d["dynamics"] = {k: dict(v) for k, v in d["dynamics"].items()}
    d["dynamics"]["yy"]["num"] = [2.0 * x for x in d["dynamics"]["yy"]["num"]]  # D_yy(0) = 2
    d["hysteresis"] = v2_model()
    d["version"] = 2  # (kinds and creep: a version 2 file)
    spec = model_front_end(d)
    base = front_end_spec(v2_model())
    assert np.allclose(spec["yy"].weights, 2.0 * base["yy"].weights, rtol=1e-15)
    assert spec["yy"].creep.gains.tolist() == base["yy"].creep.gains.tolist()  # relative: unscaled
    assert np.array_equal(spec["zz"].weights, base["zz"].weights)
    assert np.array_equal(spec["zy"].poly, base["zy"].poly)


# ------------------------------------------------------------------------------------------------
# The general runtime: observer and plant on the v2 front end
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


@pytest.mark.parametrize("method", ["uio", "kalman"])
def test_general_observer_matches_reference_observer_on_spec_g(paper, hyst, U, g_ref, method):
    """ObserverGeneral = the spec's g (computed here) through the independent numpy observer."""
    obs = design_observer(paper, method=method)
    n = n_samples(30_000, 8_000)  # (<= N)
    Uf = np.nan_to_num(U[:n], nan=0.0, posinf=0.0, neginf=0.0)  # (the observer holds both U on a non-finite one)
    g = spec_front_end(hyst, TS, Uf)
    rng = np.random.default_rng(5)
    delta = 0.3 * g[:, :2] + 0.01 * rng.standard_normal((n, 2))
    est = Estimator(obs, front_end=hyst)
    assert est._core.__class__.__name__ == "ObserverGeneral"
    cpp = est.run(Uf, delta)
    ref = ReferenceObserver(obs).run(delta, g)
    rel = np.max(np.abs(cpp.F_hat - ref["F_hat"])) / np.max(np.abs(ref["F_hat"]))
    assert rel <= 1e-10  # as the paper runtime against the same reference (test_observer_runtime)
    assert np.max(np.abs(cpp.delta_hat - ref["delta_hat"])) / np.max(np.abs(ref["delta_hat"])) <= 1e-10


def test_observer_with_the_plants_front_end_recovers_the_force(paper, hyst):
    """Plant and observer both on the Preisach + creep front end: g enters the plant and the observer
    the same way, so it cancels and the force error is the one of the paper's PI plant and observer on
    the same force (a function of F alone), sample for sample; with the wrong front end it is not."""
    n = 40000
    t = np.arange(n) * TS
    U = np.column_stack([5 * np.sin(2 * np.pi * 2 * t) + np.where(t > 1.0, 3.0, 0.0),
                         4 * np.sin(2 * np.pi * 1.5 * t + 1)])
    F = np.column_stack([3 * np.clip(np.sin(2 * np.pi * 0.9 * t), 0, None), 2 * np.clip(np.cos(2 * np.pi * 0.7 * t), 0, None)])
    plant = Plant(paper, front_end=hyst)
    assert plant._core.__class__.__name__ == "PlantGeneral"
    delta = plant.simulate(U, F)
    obs = design_observer(paper, method="uio")
    good = Estimator(obs, front_end=hyst).run(U, delta).F_hat
    wrong = Estimator(obs).run(U, delta).F_hat  # the paper's PI instead of the plant's front end
    paper_pi = Estimator(obs).run(U, Plant(paper).simulate(U, F)).F_hat  # PI plant, PI observer
    # the same error sample for sample: 1e-8 mN allows the rounding of two ~40 um displacement paths
    # through the 200 mN/um inverse dynamics (about 1e-14 um * 2e2 * 1e3 samples of memory)
    assert np.max(np.abs(good - paper_pi)) <= 1e-8
    sl = slice(4000, None)  # after 0.2 s (the slowest observer error modes: 30-60 ms)
    err_good = np.max(np.abs(good[sl] - F[sl]))
    assert err_good < 0.2  # mN (0.093: the kinks of the clipped force)
    assert np.max(np.abs(wrong[sl] - F[sl])) > 100 * err_good  # a wrong front end is seen


def test_general_plant_holds_voltage_and_runs_creep(paper, hyst):
    plant = Plant(paper, front_end=hyst)
    for _ in range(200):
        plant.step(2.0, 1.0)
    y0, z0, st = plant.step(float("nan"), 1.0)
    assert st & STATUS_VOLTAGE_HELD
    g_before = np.array(plant._core.gamma)
    for _ in range(2000):
        plant.step(float("nan"), 1.0)
    g_after = np.array(plant._core.gamma)
    # creep (tau 10 ms .. 1 s) keeps moving the held g toward (1 + sum c) h
    assert abs(g_after[0] - g_before[0]) > 1e-4


def test_float_general_runtime_within_embedded_tolerance(paper, hyst, U):
    obs = design_observer(paper, method="uio")
    n = n_samples(40_000, 10_000)
    Uf = np.nan_to_num(U[:n], nan=0.0, posinf=0.0, neginf=0.0)
    delta = Plant(paper, front_end=hyst).simulate(Uf) + 0.005 * np.random.default_rng(2).standard_normal((n, 2))
    dbl = Estimator(obs, front_end=hyst).run(Uf, delta).F_hat
    est_f = Estimator(obs, front_end=hyst, scalar="float")
    assert est_f._core.__class__.__name__ == "ObserverGeneralFloat"
    flt = est_f.run(Uf, delta).F_hat
    # the firmware contract (tools/firmware_check.sh): float within 1e-3 mN of double
    assert np.max(np.abs(flt - dbl)) <= 1e-3


# ------------------------------------------------------------------------------------------------
# everett (continuous Preisach, docs/hysteresis.md) against SpecEverett above
# ------------------------------------------------------------------------------------------------
def everett_entry(n: int, lo: float, hi: float, seed: int, scale: float = 1.0, uniform: bool = True,
                  linear: float = 0.0) -> dict:
    return dict(preisach_entry(n, lo, hi, seed, scale, uniform), kind="everett", linear=linear)


def everett_model() -> dict:
    base = v2_model()
    yy = everett_entry(20, -10, 10, 1, linear=3.0)
    yy["creep"] = {"time_constants": [0.01, 0.1, 1.0], "gains": [0.02, 0.03, 0.01]}
    zz = everett_entry(24, -11, 9, 2, scale=0.9, uniform=False)  # non-uniform edges
    zz["creep"] = {"time_constants": [0.02, 0.5], "gains": [0.05, -0.01]}
    return {"yy": yy, "yz": base["yz"], "zy": base["zy"], "zz": zz}


def everett_creep_model() -> dict:
    """The shape of the model identify writes by default (everett+creep on every transfer): 24 cells on
    the direct transfers yy, zz, 16 on the cross ones, creep on identify's three time constants."""
    taus = [0.01, 0.1, 1.0]
    yy = everett_entry(24, -10, 10, 5, linear=2.0)
    yz = everett_entry(16, -10, 10, 6, scale=-0.02, linear=-0.01)
    zy = everett_entry(16, -10, 10, 7, scale=0.03, linear=0.02)
    zz = everett_entry(24, -11, 9, 8, scale=0.9, uniform=False, linear=1.5)
    for entry, gains in ((yy, [0.02, 0.03, 0.01]), (yz, [0.01, 0.0, 0.02]), (zy, [0.0, 0.01, 0.01]),
                         (zz, [0.05, 0.02, 0.01])):
        entry["creep"] = {"time_constants": taus, "gains": gains}
    return {"yy": yy, "yz": yz, "zy": zy, "zz": zz}


@pytest.fixture(scope="module")
def hyst_ev():
    return everett_model()


@pytest.fixture(scope="module")
def g_ref_ev(hyst_ev, U):
    return spec_front_end(hyst_ev, TS, U)


def test_cpp_everett_matches_spec_1e5_samples(hyst_ev, U, g_ref_ev):
    """1e5 samples of random walk, sines, held voltage steps that jump past older turning points (every
    2500 samples), values on edges and beyond the grids, NaN / +-inf samples."""
    fe = core_front_end(hyst_ev, TS)
    assert fe.kinds == ["everett", "pi", "api", "everett"]
    g = fe.run(U)
    assert g.shape == (N, 4) and np.all(np.isfinite(g))
    # issue 12: within 1e-10 [um] (outputs up to ~40 um; the C++ E is the bilinear form of prefix sums,
    # the reference the defining sums: the same numbers to ~1e-14)
    assert np.max(np.abs(g - g_ref_ev)) <= 1e-10
    assert np.ptp(g_ref_ev[:, 0]) > 10 and np.ptp(g_ref_ev[:, 3]) > 10
    # continuous in u, unlike preisach: a 1 mV step moves g by ~ the local slope only (< 0.1 um)
    u = np.column_stack([np.arange(0, 2000) * 1e-3, np.zeros(2000)])
    assert np.max(np.abs(np.diff(core_front_end(hyst_ev, TS).run(u)[:, 0]))) < 0.1


def test_everett_spec_can_fail(hyst_ev, U, g_ref_ev):
    """The comparison sees a wrong memory rule: the reference without wiping-out right after a reversal
    (a voltage step past older turning points) departs from the compiled operator."""
    class NoWipeAfterReversal(SpecEverett):
        def update(self, x):
            x = min(max(x, self.e[0]), self.e[-1])
            n = len(self.m) - 1
            rising = n % 2 == 1
            if x != self.m[n] and ((rising and x < self.m[n]) or (not rising and x > self.m[n])):
                self.C.append(self.F())
                self.m.append(x)  # no wiping-out here
                self.Fk = self.state()
            else:
                super().update(x)

    entry = {k: v for k, v in hyst_ev["yy"].items() if k != "creep"}
    u = np.array([0.0, 6.0, -3.0, 2.0, -1.0, 8.0, 7.0])  # 8 V jumps past the maxima 2 and 6
    ev = NoWipeAfterReversal(entry["edges"])
    ev.set_weights(entry["weights"])
    F0 = ev.reset()
    bad = []
    for x in u:
        ev.update(x)
        bad.append(entry["linear"] * x + ev.F() - F0)
    g = core_front_end({k: entry for k in KEYS}, TS).run(np.column_stack([u, u]))[:, 0]
    assert np.max(np.abs(g - spec_transfer(entry, TS, u))) <= 1e-12
    assert abs(g[-1] - bad[-1]) > 0.1


def test_everett_memory_overflow_matches_spec():
    """A slowly decaying alternation nests 150 loops, far beyond the 16 the memory keeps beyond the
    staircase (M = N + 34): both forget the innermost loop the same way, then a large swing wipes all."""
    entry = everett_entry(12, -6, 6, 4, linear=0.8)
    k = np.arange(300)
    u = (5.5 - 5.0 * k / 300) * np.where(k % 2 == 0, 1.0, -1.0)
    u = np.concatenate([u, [7.0, -7.0, 1.5, np.nan, -0.5, np.inf, 0.25]])
    ev = SpecEverett(entry["edges"])
    ev.set_weights(entry["weights"])
    ev.reset()
    most = 0
    for x in u[:300]:
        ev.update(x)
        most = max(most, len(ev.m))
    assert most == ev.M == 12 + 34  # the memory was full
    hyst = {key: entry for key in KEYS}
    g = core_front_end(hyst, TS).run(np.column_stack([u, -u]))
    ref = spec_front_end(hyst, TS, np.column_stack([u, -u]))
    assert np.max(np.abs(g - ref)) <= 1e-10  # ~1e-14: the same rules, sums in another order
    assert np.ptp(ref[:, 0]) > 5


def test_everett_unipolar_grid_starts_at_negative_saturation():
    """Every edge >= 0 (a unipolar drive): the staircase stops after e_N, 0 clips to e_0; inputs below
    the grid (and below 0) saturate."""
    entry = everett_entry(10, 0.0, 10.0, 5, uniform=False, linear=0.5)
    rng = np.random.default_rng(6)
    n = 6000
    u = np.clip(np.cumsum(rng.normal(0, 0.15, n)), -2, 12)
    u[::300] = rng.uniform(-2, 12, n // 300)  # steps
    hyst = {key: entry for key in KEYS}
    U2 = np.column_stack([u, 10 - u])
    g = core_front_end(hyst, TS).run(U2)
    ref = spec_front_end(hyst, TS, U2)
    assert np.max(np.abs(g - ref)) <= 1e-10
    # at rest in negative saturation: inputs at or below e_0 = 0 change only the linear term
    assert core_front_end(hyst, TS).run(np.array([[-2.0, 0.0], [0.0, -1.0]]))[:, 0].tolist() == [-1.0, 0.0]
    ev = SpecEverett(entry["edges"])
    ev.set_weights(entry["weights"])
    assert ev.reset() == 0.0 and ev.m == [0.0, 10.0, 0.0]  # m_0 = e_0, the maximum e_N, then 0 = e_0
    assert np.ptp(ref[:, 0]) > 5


def test_general_observer_with_everett_matches_reference_observer(paper, hyst_ev, U):
    """ObserverGeneral on an everett front end = the spec's g (SpecEverett) through the numpy observer."""
    obs = design_observer(paper, method="uio")
    n = n_samples(10_000, 5_000)
    Uf = np.nan_to_num(U[:n], nan=0.0, posinf=0.0, neginf=0.0)
    g = spec_front_end(hyst_ev, TS, Uf)
    delta = 0.3 * g[:, :2] + 0.01 * np.random.default_rng(8).standard_normal((n, 2))
    est = Estimator(obs, front_end=hyst_ev)
    assert est._core.__class__.__name__ == "ObserverGeneral"
    cpp = est.run(Uf, delta)
    ref = ReferenceObserver(obs).run(delta, g)
    assert np.max(np.abs(cpp.F_hat - ref["F_hat"])) / np.max(np.abs(ref["F_hat"])) <= 1e-10
    # and the plant: Plant on the everett front end, the observer recovers the force as with the PI
    t = np.arange(n) * TS
    F = np.column_stack([3 * np.clip(np.sin(2 * np.pi * 0.9 * t), 0, None), np.zeros(n)])
    Ud = np.column_stack([5 * np.sin(2 * np.pi * 2 * t), 4 * np.sin(2 * np.pi * 1.5 * t + 1)])
    plant = Plant(paper, front_end=hyst_ev)
    assert plant._core.__class__.__name__ == "PlantGeneral"
    good = Estimator(obs, front_end=hyst_ev).run(Ud, plant.simulate(Ud, F)).F_hat
    paper_pi = Estimator(obs).run(Ud, Plant(paper).simulate(Ud, F)).F_hat
    assert np.max(np.abs(good - paper_pi)) <= 1e-8  # g cancels: as for preisach above


def test_float_general_runtime_with_everett(paper, hyst_ev, U):
    obs = design_observer(paper, method="uio")
    n = n_samples(20_000, 10_000)  # (<= N)
    Uf = np.nan_to_num(U[:n], nan=0.0, posinf=0.0, neginf=0.0)
    delta = Plant(paper, front_end=hyst_ev).simulate(Uf) + 0.005 * np.random.default_rng(2).standard_normal((n, 2))
    dbl = Estimator(obs, front_end=hyst_ev).run(Uf, delta).F_hat
    est_f = Estimator(obs, front_end=hyst_ev, scalar="float")
    assert est_f._core.__class__.__name__ == "ObserverGeneralFloat"
    assert np.max(np.abs(est_f.run(Uf, delta).F_hat - dbl)) <= 1e-3  # the firmware contract, mN
