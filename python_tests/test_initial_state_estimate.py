"""The estimate from a remanent start: Estimator.start finds the hysteresis memory state from the log's
first samples at rest and the observer starts from it."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.errors import PiezoUIOError
from piezo_uio.model.paper import paper_model
from piezo_uio.observer.design import design_observer
from piezo_uio.runtime.initial_state import excursion_input, find_initial_state
from piezo_uio.runtime.plant import Estimator, Plant


@pytest.fixture(scope="module")
def paper():
    m = paper_model()
    return m, design_observer(m)


def _remanent_log(model, v=(4.0, -3.0), seconds=0.6):
    """A null-force log (rest, then a 3 V step on Uy at 0.1 s) of the paper plant after an earlier
    excursion v the log does not contain."""
    Ts = model.sample_time
    n = int(round(seconds / Ts))
    U = np.zeros((n, 2))
    U[int(0.1 / Ts):, 0] = 3.0
    H = excursion_input(v, Ts, model.hysteresis)
    plant = Plant(model)
    d = plant.simulate(np.r_[H, U])[H.shape[0]:]
    return U, d


def test_the_remanent_state_is_found_and_the_null_force_is_unbiased(paper):
    model, obs = paper
    U, d = _remanent_log(model)
    assert np.all(np.abs(d[:100].mean(axis=0)) > 0.5)  # a remanence worth finding [um]
    zero = Estimator(obs, model)
    assert zero.start(U, d, "demagnetised") is None
    F0 = zero.run(U, d).F_hat
    est = Estimator(obs, model)
    st = est.start(U, d)
    F1 = est.run(U, d).F_hat
    assert st.explained and st.warning is None
    # the remanence explained within the grid's resolution (201 voltages over the range: ~0.1 V, so
    # ~1 % of the remanence) and the bias gone: |F| after the first 30 ms <= 0.1 mN where the
    # demagnetised start is biased by the remanence over the compliance (> 0.5 mN)
    np.testing.assert_allclose(st.remanent, st.measured, atol=0.05)
    late = slice(int(0.03 / model.sample_time), None)
    assert np.max(np.abs(F0[late])) > 0.5
    assert np.max(np.abs(F1[late])) <= 0.1, np.max(np.abs(F1[late]), axis=0)


def test_a_start_in_motion_or_in_contact_gives_a_one_line_warning(paper):
    model, obs = paper
    U, d = _remanent_log(model)
    st = find_initial_state(model.hysteresis, model.sample_time, U, d + np.linspace(0, 2, d.shape[0])[:, None] * 50)
    assert not st.explained and "in motion" in st.warning and "\n" not in st.warning
    st = find_initial_state(model.hysteresis, model.sample_time, U, d + 500.0)
    assert not st.explained and "not a remanent state" in st.warning
    moving = U.copy()
    moving[:, 1] = 1.0
    st = find_initial_state(model.hysteresis, model.sample_time, moving, d)
    assert not st.explained and st.warning is None and "does not start at rest" in st.note
    assert not np.any(st.excursion)
    with pytest.raises(PiezoUIOError, match="initial_state"):
        Estimator(obs, model).start(U, d, "zero")


def test_estimate_logs_starts_from_the_found_state_by_default(tmp_path, capsys):
    import json

    from piezo_uio.logs import LogChunk, write_log_csv
    from piezo_uio.observer.design import design_observer as design
    from piezo_uio.pipeline.estimate import estimate_logs

    model = paper_model()
    U, d = _remanent_log(model)
    t = np.arange(U.shape[0]) * model.sample_time
    log = tmp_path / "remanent.csv"
    write_log_csv(log, LogChunk(t=t, U=U, delta=d, F=np.zeros_like(U), first_row=0))
    for start, bound in (("estimate", 0.1), ("demagnetised", None)):
        s = tmp_path / f"{start}.json"
        estimate_logs(design(model), [str(log)], output=str(tmp_path / f"{start}.csv"), summary=str(s), quiet=True,
                      initial_state=start)
        res = json.loads(s.read_text())
        err = max(res["errors"][k]["max_error_mN"] for k in ("Fy", "Fz"))
        if bound is not None:
            st = res["initial_state"]
            assert st["explained"] and st["assumption"] == "the log starts at rest with no contact"
            np.testing.assert_allclose(st["remanent_um"], d[:100].mean(axis=0), atol=0.05)
            # (the max includes the first 30 ms after the step at 0.1 s: the paper observer's transient)
            assert res["warnings"] == []
            est_err = err
        else:
            assert "initial_state" not in res
            assert err > 5 * est_err  # from zero: biased by the remanence over the compliance
    capsys.readouterr()
