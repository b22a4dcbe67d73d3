"""export_header (piezo-uio export-header): the header compiles with the host g++, and a host program
using the C API (cpp/src) reproduces piezo_uio.Estimator's double output on the paper observer:
within 1e-9 mN for the double export, within 1e-3 mN for the float export (max abs over 4000 samples
of voltage steps, a push and 5 nm noise). Skipped when g++ or the Eigen headers are missing."""

from __future__ import annotations

import dataclasses
import glob
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from piezo_uio.errors import PiezoUIOError
from piezo_uio.export.header import export_header, render_header

ROOT = Path(__file__).resolve().parents[1]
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
def paper_observer():
    from piezo_uio.model.loader import load_model
    from piezo_uio.observer.design import design_observer

    model = load_model("paper")
    return model, design_observer(model, method="uio")


@pytest.fixture(scope="module")
def short_log(paper_observer):
    from piezo_uio.runtime.plant import Estimator, Plant
    from piezo_uio.sim import scenarios

    model, obs = paper_observer
    n = 4000
    t = np.arange(n) * model.sample_time
    U = np.zeros((n, 2))
    U[t >= 0.02, 0] = 5.0
    U[t >= 0.05, 1] = -4.0
    U[t >= 0.12, 0] = -3.0
    F = np.c_[scenarios._smooth_push(t, 0.06, 0.05, 0.05, 10.0), np.zeros(n)]
    delta = Plant(model).simulate(U, F) + 0.005 * np.random.default_rng(3).standard_normal((n, 2))
    ref = Estimator(obs).run(U, delta, with_state=False).F_hat
    return U, delta, ref


def _build_replay(tmp_path: Path, header: Path, scalar: str, dense: bool = False) -> Path:
    exe = tmp_path / f"replay_{scalar}{'_dense' if dense else ''}"
    cmd = [GXX, "-std=c++17", "-O2", "-Wall", "-Wextra", "-Werror", "-fno-exceptions", "-fno-rtti",
           f'-DPIEZO_UIO_PARAMS_HEADER="{header.name}"', f"-I{header.parent}", f"-I{ROOT / 'cpp' / 'include'}",
           f"-I{ROOT / 'cpp' / 'src'}", f"-isystem{EIGEN}",
           str(ROOT / "cpp" / "src" / "piezo_uio_c.cpp"), str(ROOT / "cpp" / "src" / "replay.cpp"), "-o", str(exe)]
    if scalar == "double":
        cmd.insert(2, "-DPIEZO_UIO_DOUBLE")
    if dense:  # the dense step instead of the sparse one (SparseFlashObserver, the default)
        cmd.insert(2, "-DPIEZO_UIO_DENSE_STEP")
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, f"compile failed:\n{' '.join(cmd)}\n{res.stderr[-4000:]}"
    return exe


@needs_compiler
# the quick run builds one of the four (double / float x sparse / dense step; a build takes ~6 s): float
# with the default sparse step, the firmware's; test_export_front_end.py builds double with either step.
# pytest --full builds all four in both
@pytest.mark.parametrize("scalar,tol,dense", [
    pytest.param("double", TOL_DOUBLE_MN, False, id="double-1e-09-sparse", marks=pytest.mark.slow),
    pytest.param("double", TOL_DOUBLE_MN, True, id="double-1e-09-dense", marks=pytest.mark.slow),
    pytest.param("float", TOL_FLOAT_MN, False, id="float-0.001-sparse"),
    pytest.param("float", TOL_FLOAT_MN, True, id="float-0.001-dense", marks=pytest.mark.slow),
])
def test_exported_header_c_api_matches_estimator(tmp_path, paper_observer, short_log, scalar, tol, dense):
    _, obs = paper_observer
    U, delta, ref = short_log
    header = tmp_path / f"observer_params_{scalar}.hpp"
    export_header(obs, header, scalar=scalar)
    exe = _build_replay(tmp_path, header, scalar, dense=dense)
    log = tmp_path / "log.bin"
    np.column_stack([U, delta]).astype("<f8").tofile(log)
    out = tmp_path / "out.bin"
    subprocess.run([str(exe), str(log), str(out)], check=True, capture_output=True)
    est = np.fromfile(out, "<f8").reshape(-1, 3)
    assert est.shape[0] == U.shape[0]
    assert np.all(est[:, 2] == 0)  # status: every sample valid
    err = float(np.max(np.abs(est[:, :2] - ref)))
    assert err <= tol, f"{scalar}: max |C API - Estimator| = {err:.3g} mN > {tol:g} mN"


@needs_compiler
@pytest.mark.slow  # (one more C API build, ~6 s: pytest --full)
def test_schur_basis_gives_the_same_estimate(tmp_path, paper_observer, short_log):
    _, obs = paper_observer
    U, delta, ref = short_log
    header = tmp_path / "observer_params.hpp"
    export_header(obs, header, scalar="double", basis="schur")
    exe = _build_replay(tmp_path, header, "double")
    log = tmp_path / "log.bin"
    np.column_stack([U, delta]).astype("<f8").tofile(log)
    subprocess.run([str(exe), str(log), str(tmp_path / "o.bin")], check=True, capture_output=True)
    est = np.fromfile(tmp_path / "o.bin", "<f8").reshape(-1, 3)
    assert float(np.max(np.abs(est[:, :2] - ref))) <= 1e-7


def test_header_content(paper_observer):
    _, obs = paper_observer
    text = render_header(obs, scalar="float")
    assert "using Scalar = float;" in text
    assert f"inline constexpr int kNw = {obs.nw};" in text
    assert 'kMethod[] = "uio"' in text
    assert "//   H1 (2, 2):" in text  # the named gains, as comments
    for name in ("kAo", "kBo", "kCo", "kDo", "kCp", "kDp", "kPiThresholds", "kPiWeights", "kPiCount", "kTs"):
        assert f" {name}" in text
    d = render_header(obs, scalar="double")
    assert repr(float(obs.Ao.reshape(-1)[np.flatnonzero(obs.Ao)[0]])) in d  # full precision


def test_header_sparsity_structure(paper_observer):
    """The CSR kSp* of the header is exactly the stacked [Ao Bo; Co(0:4) Do(0:4)] without its zeros."""
    import re

    _, obs = paper_observer
    text = render_header(obs, scalar="double")
    assert "#define PIEZO_UIO_PARAMS_HAS_SPARSE 1" in text

    def values(name):
        m = re.search(rf"{name}\[[^\]]*\] = \{{(.*?)\}};", text, re.S)
        assert m, name
        return [float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()]

    nnz = int(re.search(r"kSpNnz = (\d+);", text).group(1))
    start = [int(v) for v in values("kSpRowStart")]
    cols = [int(v) for v in values("kSpColIndex")]
    vals = values("kSpValue")
    S = np.block([[obs.Ao, obs.Bo], [obs.Co[:4], obs.Do[:4]]])
    assert nnz == np.count_nonzero(S) == len(cols) == len(vals) < S.size // 2  # the paper design: ~30 %
    R = np.zeros_like(S)
    for i in range(S.shape[0]):
        for k in range(start[i], start[i + 1]):
            R[i, cols[k]] = vals[k]
    assert np.array_equal(R, S)


def test_errors_and_atomic_write(tmp_path, paper_observer):
    _, obs = paper_observer
    with pytest.raises(PiezoUIOError, match="scalar"):
        export_header(obs, tmp_path / "a.hpp", scalar="half")
    with pytest.raises(PiezoUIOError, match="does not exist"):
        export_header(obs, tmp_path / "missing" / "a.hpp")
    with pytest.raises(PiezoUIOError, match="expected a piezo_uio.observer.file.Observer"):
        export_header(42, tmp_path / "a.hpp")
    bad = dataclasses.replace(obs, Ao=np.where(np.eye(obs.nw) > 0, np.nan, obs.Ao))
    with pytest.raises(PiezoUIOError, match="Ao contains non-finite"):
        export_header(bad, tmp_path / "a.hpp")
    bad = dataclasses.replace(obs, Bo=obs.Bo[:, :5])
    with pytest.raises(PiezoUIOError, match="Bo has shape"):
        export_header(bad, tmp_path / "a.hpp")
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    path = tmp_path / "obs.json"
    obs.save(path)
    out = export_header(str(path), tmp_path / "p.hpp", scalar="double")  # from an observer file
    assert Path(out).read_text().startswith("// Generated by piezo_uio.export.header")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obs.json", "p.hpp"]
