"""export_header with a model file version 2 front end (Preisach, everett, asymmetric PI, creep;
docs/hysteresis.md): the header carries it, compiles with the host g++ into the C API replay
(cpp/src), and reproduces piezo_uio.Estimator (general front end, double): within 1e-9 mN for the
double export, 1e-3 mN for float (the embedded contract), over 6000 samples of voltage steps, sines and
a push with 5 nm noise. Compile tests are skipped when g++ or the Eigen headers are missing."""

from __future__ import annotations

import glob
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from piezo_uio.errors import ModelError
from piezo_uio.export.header import export_header, render_header
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model
from piezo_uio.observer.design import design_observer
from piezo_uio.observer.file import load_observer, observer_from_dict
from piezo_uio.runtime.plant import Estimator, Plant

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_front_end_core import everett_model, v2_model  # noqa: E402  (the hand-written v2 test models)

TOL_DOUBLE_MN = 1e-9
TOL_FLOAT_MN = 1e-3


def _eigen_include():
    cands = [os.environ.get("EIGEN_INC", ""), "/usr/include/eigen3"]
    cands += glob.glob(os.path.join(sys.prefix, "lib", "python*", "site-packages", "cmeel.prefix", "include", "eigen3"))
    for c in cands:
        if c and os.path.exists(os.path.join(c, "Eigen", "Core")):
            return c
    return None


GXX = shutil.which(os.environ.get("CXX", "g++"))
EIGEN = _eigen_include()
needs_compiler = pytest.mark.skipif(GXX is None or EIGEN is None,
                                    reason="needs a host g++ and the Eigen 3.4 headers (libeigen3-dev or cmeel-eigen)")


@pytest.fixture(scope="module")
def v2_observer(tmp_path_factory):
    """The paper's uio design with the v2 front end in its model (as a v2 model's design will carry it),
    through an observer file (save / load)."""
    model = load_model("paper")
    obs = design_observer(model, method="uio")
    obs.model = Model.from_dict({**obs.model.to_dict(), "version": 2, "hysteresis": v2_model()})
    path = tmp_path_factory.mktemp("obs") / "observer_v2.json"
    obs.save(path)
    return model, load_observer(path), path


@pytest.fixture(scope="module")
def log(v2_observer):
    model, obs, _ = v2_observer
    n = 6000
    t = np.arange(n) * model.sample_time
    U = np.zeros((n, 2))
    U[t >= 0.02, 0] = 5.0
    U[t >= 0.05, 1] = -4.0
    U[t >= 0.12, 0] = -3.0
    U[:, 0] += 2 * np.sin(2 * np.pi * 20 * t)
    U[:, 1] += 3 * np.sin(2 * np.pi * 13 * t)
    F = np.c_[5 * np.clip(np.sin(2 * np.pi * 4 * t), 0, None), np.zeros(n)]
    delta = Plant(model, front_end=v2_model()).simulate(U, F) + 0.005 * np.random.default_rng(3).standard_normal((n, 2))
    est = Estimator(obs)  # the observer file's model: the v2 front end
    assert est._core.__class__.__name__ == "ObserverGeneral"
    return U, delta, est.run(U, delta, with_state=False).F_hat


def _replay(tmp_path: Path, header: Path, scalar: str, dense: bool, U, delta) -> np.ndarray:
    exe = tmp_path / f"replay_{scalar}{'_dense' if dense else ''}"
    cmd = [GXX, "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", "-fno-exceptions", "-fno-rtti",
           f'-DPIEZO_UIO_PARAMS_HEADER="{header.name}"', f"-I{header.parent}", f"-I{ROOT / 'cpp' / 'include'}",
           f"-I{ROOT / 'cpp' / 'src'}", f"-isystem{EIGEN}",
           str(ROOT / "cpp" / "src" / "piezo_uio_c.cpp"), str(ROOT / "cpp" / "src" / "replay.cpp"), "-o", str(exe)]
    if scalar == "double":
        cmd.insert(2, "-DPIEZO_UIO_DOUBLE")
    if dense:
        cmd.insert(2, "-DPIEZO_UIO_DENSE_STEP")
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"compile failed:\n{' '.join(cmd)}\n{res.stderr[-4000:]}"
    inp = tmp_path / "log.bin"
    np.column_stack([U, delta]).astype("<f8").tofile(inp)
    out = tmp_path / "out.bin"
    subprocess.run([str(exe), str(inp), str(out)], check=True, capture_output=True)
    return np.fromfile(out, "<f8").reshape(-1, 3)


@needs_compiler
# the quick run builds one of the four (double / float x sparse / dense step; a build takes ~6 s): double
# with the dense step (the everett test below builds double with the sparse one, test_export.py float
# with the sparse one); pytest --full builds all four in both
@pytest.mark.parametrize("scalar,tol,dense", [
    pytest.param("double", TOL_DOUBLE_MN, False, id="double-1e-09-sparse", marks=pytest.mark.slow),
    pytest.param("double", TOL_DOUBLE_MN, True, id="double-1e-09-dense"),
    pytest.param("float", TOL_FLOAT_MN, False, id="float-0.001-sparse", marks=pytest.mark.slow),
    pytest.param("float", TOL_FLOAT_MN, True, id="float-0.001-dense", marks=pytest.mark.slow),
])
def test_v2_header_c_api_matches_estimator(tmp_path, v2_observer, log, scalar, tol, dense):
    model, obs, path = v2_observer
    U, delta, ref = log
    header = tmp_path / f"observer_params_{scalar}.hpp"
    export_header(path, header, scalar=scalar)  # from the observer file, as the CLI does
    est = _replay(tmp_path, header, scalar, dense, U, delta)
    assert est.shape[0] == U.shape[0] and np.all(est[:, 2] == 0)
    err = float(np.max(np.abs(est[:, :2] - ref)))
    assert err <= tol, f"{scalar}: max |C API - Estimator| = {err:.3g} mN > {tol:g} mN"
    # and the comparison can fail: the paper's PI front end gives an estimate far outside the tolerance
    # (the C API built with that front end: the next test, pytest --full)
    pi = {k: dict(v, kind="pi") for k, v in model.to_dict()["hysteresis"].items()}
    wrong = Estimator(obs, front_end=pi).run(U, delta, with_state=False).F_hat
    assert float(np.max(np.abs(est[:, :2] - wrong))) > 1.0


@needs_compiler
@pytest.mark.slow  # (one more C API build, ~6 s: pytest --full)
def test_v2_header_with_the_wrong_front_end_is_seen(tmp_path, v2_observer, log):
    """The comparison above can fail: the paper's PI front end exported instead gives another estimate."""
    model, obs, _ = v2_observer
    U, delta, ref = log
    header = tmp_path / "observer_params.hpp"
    export_header(obs, header, scalar="double", front_end=model.to_dict()["hysteresis"])
    est = _replay(tmp_path, header, "double", False, U, delta)
    assert float(np.max(np.abs(est[:, :2] - ref))) > 1.0


def test_v2_header_content(v2_observer):
    model, obs, _ = v2_observer
    text = render_header(obs, scalar="double")
    assert "#define PIEZO_UIO_PARAMS_HAS_FRONT_END 1" in text
    assert re.search(r"kFeKind\[4\] = \{3, 1, 2, 3\}", text)
    assert "inline constexpr int kNp = 24;" in text and "inline constexpr int kNc = 3;" in text
    assert re.search(r"kPiCount\[4\] = \{0, 8, 15, 0\}", text)
    assert re.search(r"kCreepCount\[4\] = \{3, 0, 1, 2\}", text)
    # only numbers and fixed identifiers between the braces of the front-end arrays
    fe = text[text.index("PIEZO_UIO_PARAMS_HAS_FRONT_END 1"):]
    for body in re.findall(r"=\s*\{([^}]*)\}", fe):
        assert re.fullmatch(r"[\s0-9eE+\-.,]*", body), body[:200]
    # the rates are 1 - exp(-Ts / tau) in double
    rates = re.search(r"kCreepRate\[[^\]]*\] = \{([^}]*)\}", text).group(1)
    first = float(rates.split(",")[0])
    assert first == pytest.approx(-np.expm1(-obs.Ts / 0.01), rel=1e-15)
    # the paper's header is unchanged by the v2 support: no front-end section
    paper_text = render_header(design_observer(model, method="uio"), scalar="float")
    assert "HAS_FRONT_END" not in paper_text and "kFeKind" not in paper_text


def test_v2_header_refuses_a_bad_front_end(v2_observer):
    _, obs, _ = v2_observer
    bad = v2_model()
    bad["zz"]["weights"] = bad["zz"]["weights"][:-1]
    with pytest.raises(ModelError, match=r"front_end\.zz\.weights"):
        render_header(obs, front_end=bad)
    broken = obs.to_dict()  # (an observer holds a validated Model: a bad model is refused on load)
    broken["model"]["hysteresis"]["yy"]["creep"]["time_constants"][1] = -1.0
    with pytest.raises(ModelError, match=r"observer: model: hysteresis\.yy\.creep\.time_constants\[1\]"):
        observer_from_dict(broken)


@needs_compiler
@pytest.mark.slow  # (two more C API builds, ~6 s each: pytest --full)
@pytest.mark.parametrize("variant", ["preisach_only", "api_only_no_creep"])
def test_v2_header_without_some_kinds(tmp_path, v2_observer, variant):
    """Headers where a kind has size 0 (kNh = 0: no PI storage; kNp = kNc = 0: no Preisach, no creep)
    compile and match the Estimator (double)."""
    model, obs, _ = v2_observer
    base = v2_model()
    if variant == "preisach_only":
        fe = {k: base["yy"] if k in ("yy", "zy") else base["zz"] for k in ("yy", "yz", "zy", "zz")}
    else:
        api = {k: v for k, v in base["zy"].items() if k != "creep"}
        fe = {k: api for k in ("yy", "yz", "zy", "zz")}
    n = 3000
    t = np.arange(n) * model.sample_time
    U = np.c_[6 * np.sin(2 * np.pi * 15 * t), 5 * np.cos(2 * np.pi * 11 * t)]
    delta = Plant(model, front_end=fe).simulate(U) + 0.005 * np.random.default_rng(4).standard_normal((n, 2))
    ref = Estimator(obs, front_end=fe).run(U, delta, with_state=False).F_hat
    header = tmp_path / "observer_params.hpp"
    export_header(obs, header, scalar="double", front_end=fe)
    text = header.read_text()
    assert ("inline constexpr int kNh = 0;" in text) == (variant == "preisach_only")
    assert ("inline constexpr int kNp = 0;" in text) == (variant != "preisach_only")
    est = _replay(tmp_path, header, "double", False, U, delta)
    assert float(np.max(np.abs(est[:, :2] - ref))) <= TOL_DOUBLE_MN


# ------------------------------------------------------------------------------------------------
# everett (continuous Preisach): Everett-function tables built by the compiler into flash
# ------------------------------------------------------------------------------------------------
def _mixed_everett_front_end() -> dict:
    """yy everett 20 cells + creep + linear, yz pi, zy api + creep, zz preisach 24 cells + creep: both
    cell kinds in one header (kNp and kNe, their tables in separate slots)."""
    return dict(everett_model(), zz=v2_model()["zz"])


def _everett_log(model, fe, n=6000):
    t = np.arange(n) * model.sample_time
    U = np.zeros((n, 2))
    U[t >= 0.02, 0] = 5.0  # steps past older turning points
    U[t >= 0.05, 1] = -4.0
    U[t >= 0.12, 0] = -3.0
    U[:, 0] += 2 * np.sin(2 * np.pi * 20 * t)
    U[:, 1] += 3 * np.sin(2 * np.pi * 13 * t)
    U[::997, 0] = np.nan  # held voltage
    F = np.c_[5 * np.clip(np.sin(2 * np.pi * 4 * t), 0, None), np.zeros(n)]
    delta = Plant(model, front_end=fe).simulate(np.nan_to_num(U), F)
    return U, delta + 0.005 * np.random.default_rng(5).standard_normal((n, 2))


@needs_compiler
@pytest.mark.parametrize("variant,scalar,tol", [
    ("mixed", "double", TOL_DOUBLE_MN),
    pytest.param("everett_only", "float", TOL_FLOAT_MN, marks=pytest.mark.slow),  # (a ~6 s build: pytest --full)
])
def test_everett_header_c_api_matches_estimator(tmp_path, v2_observer, variant, scalar, tol):
    model, obs, _ = v2_observer
    fe = _mixed_everett_front_end() if variant == "mixed" else everett_model()
    U, delta = _everett_log(model, fe)
    ref = Estimator(obs, front_end=fe).run(U, delta, with_state=False).F_hat
    header = tmp_path / f"observer_params_{variant}.hpp"
    export_header(obs, header, scalar=scalar, front_end=fe)
    text = header.read_text()
    assert "#define PIEZO_UIO_PARAMS_HAS_EVERETT 1" in text
    assert f"inline constexpr int kNe = {24 if variant == 'everett_only' else 20};" in text
    assert ("inline constexpr int kNp = 0;" in text) == (variant == "everett_only")
    est = _replay(tmp_path, header, scalar, False, U, delta)
    assert est.shape[0] == U.shape[0]
    err = float(np.max(np.abs(est[:, :2] - ref)))
    assert err <= tol, f"{variant} {scalar}: max |C API - Estimator| = {err:.3g} mN > {tol:g} mN"
    # and the comparison can fail: the same weights as preisach give another estimate
    if variant == "mixed":
        wrong = Estimator(obs, front_end=dict(fe, yy=dict(fe["yy"], kind="preisach"))).run(U, delta, with_state=False).F_hat
        assert float(np.max(np.abs(est[:, :2] - wrong))) > 100 * tol


def test_everett_header_content(v2_observer):
    _, obs, _ = v2_observer
    text = render_header(obs, scalar="double", front_end=_mixed_everett_front_end())
    assert re.search(r"kFeKind\[4\] = \{4, 1, 2, 3\}", text)
    assert "inline constexpr int kNp = 24;" in text and "inline constexpr int kNe = 20;" in text
    assert re.search(r"kEverettCells\[4\] = \{20, 0, 0, 0\}", text)
    assert re.search(r"kPreisachCells\[4\] = \{0, 0, 0, 24\}", text)
    assert re.search(r"kPiCount\[4\] = \{0, 8, 15, 0\}", text)
    lin = re.search(r"kEverettLinear\[4\] = \{([^}]*)\}", text).group(1)
    assert float(lin.split(",")[0]) == 3.0
    fe = text[text.index("PIEZO_UIO_PARAMS_HAS_EVERETT 1"):]
    for body in re.findall(r"=\s*\{([^}]*)\}", fe):
        assert re.fullmatch(r"[\s0-9eE+\-.,]*", body), body[:200]
    # a header without everett transfers has no everett section (earlier headers are unchanged)
    assert "EVERETT" not in render_header(obs, scalar="double") and "kNe" not in render_header(obs, scalar="double")
