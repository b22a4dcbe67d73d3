"""``piezo-uio export-fmu``: the FMI 2.0 co-simulation FMU of an observer. fmpy validates it, and the FMU
replays a 1 s log (20000 samples of voltage steps, sines, a push and 5 nm noise, non-finite samples) to
the forces and displacements of the Python Estimator (the engine of ``estimate``), for the paper's PI
model and for an everett+creep model (identify's default class): within 1e-9 mN / um in double (the C
API's sums in another order than the Estimator's), its status flags equal; through fmpy's own
co-simulation loop (simulate_fmu) too. Observers export-header refuses, a wrong extension and a wrong
communication step are refused. Skipped where fmpy or a C / C++ compiler is missing."""

from __future__ import annotations

import json
import os
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model
from piezo_uio.observer.design import design_observer
from piezo_uio.runtime.plant import Estimator, Plant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_front_end_core import everett_creep_model  # noqa: E402  (identify's default class, built here)

fmpy = pytest.importorskip("fmpy", reason="needs fmpy (pip install '.[test]')")
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

pytestmark = pytest.mark.skipif(
    (shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")) is None
    or (shutil.which(os.environ.get("CXX", "c++")) or shutil.which("g++")) is None,
    reason="needs a C and a C++ compiler (cc / c++ on PATH)")

TOL = 1e-9  #: [mN], [um]: double FMU against the double Estimator (the same arithmetic, sums reordered)
N = 20_000  #: 1 s at the 50 us sample time


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    ev = Model.from_dict({**load_model("paper").to_dict(), "version": 2, "hysteresis": everett_creep_model()})
    ev.save(d / "everett_creep.json")
    return {"paper": "paper", "everett+creep": str(d / "everett_creep.json")}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, sources):
    d = tmp_path_factory.mktemp("fmu")
    out = {}
    for name, src in sources.items():
        path = d / f"observer_{name.replace('+', '_')}.fmu"
        assert main(["export-fmu", src, "-o", str(path), "-q"]) == 0
        out[name] = path
    return out


def _log(model, n=N, seed=4):
    """Voltage steps and sines on both electrodes, a push on the tip, 5 nm sensor noise, and two
    non-finite samples (a held voltage at 1234, a predicted measurement at n - 1000)."""
    t = np.arange(n) * model.sample_time
    U = np.zeros((n, 2))
    U[t >= 0.05, 0] = 4.0
    U[t >= 0.3, 1] = -3.0
    U[:, 0] += 2 * np.sin(2 * np.pi * 7 * t)
    U[:, 1] += 2.5 * np.sin(2 * np.pi * 11 * t)
    F = np.c_[3 * np.clip(np.sin(2 * np.pi * 2 * t), 0, None), np.zeros(n)]
    delta = Plant(model).simulate(U, F) + 0.005 * np.random.default_rng(seed).standard_normal((n, 2))
    U[1234, 0] = np.nan
    delta[n - 1000, 1] = np.nan
    return U, delta


def _replay(fmu_path, U, delta, step=None):
    """Drive the FMU sample by sample through fmpy's FMI 2.0 wrapper: (F_hat, delta_hat, status)."""
    md = fmpy.read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    h = float(md.defaultExperiment.stepSize) if step is None else step
    unzipped = fmpy.extract(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="observer")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        ins = [vr[k] for k in ("Uy", "Uz", "y", "z")]
        outs = [vr[k] for k in ("Fy_hat", "Fz_hat", "y_hat", "z_hat")]
        res = np.empty((U.shape[0], 4))
        status = np.empty(U.shape[0], dtype=int)
        for k in range(U.shape[0]):
            fmu.setReal(ins, [U[k, 0], U[k, 1], delta[k, 0], delta[k, 1]])
            fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            res[k] = fmu.getReal(outs)
            status[k] = fmu.getInteger([vr["status"]])[0]
        fmu.terminate()
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
    return res[:, :2], res[:, 2:], status


@pytest.mark.parametrize("name", ["paper", "everett+creep"])
def test_fmu_validates_and_replays_a_log_to_the_estimate(fmus, sources, name):
    path = fmus[name]
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    model = load_model(sources[name])
    assert md.fmiVersion == "2.0" and md.coSimulation is not None and md.modelExchange is None
    assert float(md.defaultExperiment.stepSize) == model.sample_time
    assert not md.coSimulation.canHandleVariableCommunicationStepSize
    causality = {v.name: (v.causality, v.type) for v in md.modelVariables}
    assert causality == {**{k: ("input", "Real") for k in ("Uy", "Uz", "y", "z")},
                         **{k: ("output", "Real") for k in ("Fy_hat", "Fz_hat", "y_hat", "z_hat")},
                         "status": ("output", "Integer")}
    names = zipfile.ZipFile(path).namelist()
    assert {"sources/piezo_uio_fmi2.c", "sources/piezo_uio_c.cpp", "sources/piezo_uio_c.h",
            "sources/observer_params.hpp", "sources/piezo_uio/exported_observer.hpp"} <= set(names)
    assert any(n.startswith("binaries/") for n in names)

    U, delta = _log(model)
    ref = Estimator(design_observer(model)).run(U, delta, with_state=False)
    F, d_hat, status = _replay(path, U, delta)
    assert np.all(np.isfinite(F)) and np.ptp(ref.F_hat[:, 0]) > 1.0  # (a log that moves the estimate)
    assert np.max(np.abs(F - ref.F_hat)) <= TOL
    assert np.max(np.abs(d_hat - ref.delta_hat)) <= TOL
    np.testing.assert_array_equal(status, ref.status)
    assert status[1234] == 1 and status[N - 1000] == 2 and np.count_nonzero(status) == 2


def test_fmpy_co_simulation_gives_the_same_forces(fmus, sources):
    """fmpy's own master loop (simulate_fmu, inputs from a table at the sample times): its result at
    t_{k+1} is the estimate of sample k."""
    model = load_model(sources["everett+creep"])
    n = 2000
    U, delta = _log(model, n=n)
    ref = Estimator(design_observer(model)).run(U, delta, with_state=False)
    Ts = model.sample_time
    signals = np.array([(k * Ts, U[k, 0], U[k, 1], delta[k, 0], delta[k, 1]) for k in range(n)],
                       dtype=[("time", "f8"), ("Uy", "f8"), ("Uz", "f8"), ("y", "f8"), ("z", "f8")])
    r = fmpy.simulate_fmu(str(fmus["everett+creep"]), start_time=0.0, stop_time=(n - 1) * Ts, output_interval=Ts,
                          input=signals, output=["Fy_hat", "Fz_hat", "status"])
    assert r.shape[0] == n and abs(r["time"][1] - Ts) <= 1e-15
    F = np.c_[r["Fy_hat"][1:], r["Fz_hat"][1:]]
    # (Uy[1234] is NaN: the table's interpolation between samples is never used, the inputs are held)
    ok = np.ones(n - 1, dtype=bool)
    ok[1230:1240] = False
    assert np.max(np.abs(F[ok] - ref.F_hat[:-1][ok])) <= TOL


def test_wrong_step_size_is_an_fmi_error(fmus):
    U, delta = np.zeros((3, 2)), np.zeros((3, 2))
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        _replay(fmus["paper"], U, delta, step=1e-4)


def test_observer_export_header_refuses_is_refused(tmp_path, capsys):
    obs = design_observer(load_model("paper"))
    obs.save(tmp_path / "obs.json")
    d = json.loads((tmp_path / "obs.json").read_text())
    d["runtime"]["Ao"][0][0] = None  # (null: a non-finite number in the file)
    (tmp_path / "bad.json").write_text(json.dumps(d))
    out = tmp_path / "bad.fmu"
    rc = main(["export-fmu", str(tmp_path / "bad.json"), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists() and list(tmp_path.glob("*.fmu*")) == []
    rc = main(["export-fmu", "paper", "-o", str(tmp_path / "observer.zip")])
    err = capsys.readouterr().err
    assert rc != 0 and ".fmu" in err and err.count("\n") == 1, err
    assert not (tmp_path / "observer.zip").exists()
    # an observer the float header cannot hold: refused with export-header's message, nothing written
    from piezo_uio.errors import PiezoUIOError
    from piezo_uio.export.fmu import export_fmu

    obs.Ao[0, 0] = 1e39
    with pytest.raises(PiezoUIOError, match="overflows single precision"):
        export_fmu(obs, tmp_path / "float.fmu", scalar="float")
    assert list(tmp_path.glob("*.fmu*")) == []
