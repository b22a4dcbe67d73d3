"""The installed package serves a C++ controller build and a C firmware build: the wheel ships the
headers, the C API's sources and the CMake package (``piezo_uio::piezo_uio``, ``piezo_uio_add_c_api``),
``piezo_uio.get_include()`` / ``get_cmake_dir()`` / ``get_c_api_dir()`` point at them, and outside CMake
projects build against the pip-installed package only, Eigen included (cmeel-eigen when the system has
none): examples/consumer (the README's C++ example) and a C program on the C API, each with a header
exported from ``paper`` and from a model of the shape identify writes by default (everett+creep on every
transfer). Skipped, with the reason, where cmake or a C++ compiler is missing."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import piezo_uio
from piezo_uio.cli import main
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model
from piezo_uio.observer.design import design_observer
from piezo_uio.runtime.plant import Estimator

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_front_end_core import everett_creep_model  # noqa: E402  (identify's default class, built here)

CMAKE = shutil.which("cmake")
CXX = shutil.which(os.environ.get("CXX", "c++")) or shutil.which("g++") or shutil.which("clang++")


def _installed_dirs():
    try:
        return piezo_uio.get_include(), piezo_uio.get_cmake_dir()
    except FileNotFoundError as exc:
        pytest.skip(f"piezo_uio is not an installed wheel here ({exc})")


def test_get_include_and_get_cmake_dir():
    inc, cmake_dir = _installed_dirs()
    assert os.path.isfile(os.path.join(inc, "piezo_uio", "piezo_uio.hpp"))
    assert os.path.isfile(os.path.join(cmake_dir, "piezo_uioConfig.cmake"))
    assert os.path.isfile(os.path.join(cmake_dir, "piezo_uioTargets.cmake"))
    assert os.path.isfile(os.path.join(cmake_dir, "piezo_uioCApi.cmake"))
    c_api = piezo_uio.get_c_api_dir()
    assert sorted(os.listdir(c_api)) == ["piezo_uio_c.cpp", "piezo_uio_c.h", "piezo_uio_fmi2.c"]
    assert os.path.commonpath([c_api, inc]) == os.path.dirname(inc)  # the package's, not a checkout's
    if (ROOT / "cpp" / "src").is_dir():
        for name in ("piezo_uio_c.cpp", "piezo_uio_c.h", "piezo_uio_fmi2.c"):
            assert (Path(c_api) / name).read_bytes() == (ROOT / "cpp" / "src" / name).read_bytes()
    # every header of the source tree is shipped (the wheel must not lag behind the core)
    src = sorted(p.relative_to(ROOT / "cpp" / "include").as_posix()
                 for p in (ROOT / "cpp" / "include").rglob("*.hpp"))
    shipped = sorted(p.relative_to(inc).as_posix() for p in Path(inc).rglob("*.hpp"))
    if src:  # the test runs from a checkout
        assert shipped == src


def test_get_eigen_include():
    eig = piezo_uio.get_eigen_include()
    assert os.path.isfile(os.path.join(eig, "Eigen", "Core"))


needs_build = [pytest.mark.skipif(CMAKE is None, reason="needs cmake on PATH (pip install '.[test]' brings it)"),
               pytest.mark.skipif(CXX is None, reason="needs a C++17 compiler (c++, g++ or clang++ on PATH)")]
#: the sample of the README's example, held for 2000 steps: U = (5, 0) V, delta = (27.6, -0.36) um
SAMPLE_U, SAMPLE_DELTA, STEPS = (5.0, 0.0), (27.6, -0.36), 2000


@pytest.fixture(scope="module")
def observer_sources(tmp_path_factory):
    """{"paper": "paper", "everett+creep": a model file}: the two sources of export-header the builds use."""
    d = tmp_path_factory.mktemp("models")
    model = load_model("paper")
    ev = Model.from_dict({**model.to_dict(), "version": 2, "hysteresis": everett_creep_model()})
    ev.save(d / "everett_creep.json")
    return {"paper": "paper", "everett+creep": str(d / "everett_creep.json")}


def _export(source: str, folder: Path, scalar: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "observer_params.hpp"
    assert main(["export-header", source, "-o", str(out), "--scalar", scalar, "-q"]) == 0
    return out


def _expected_force(source: str) -> np.ndarray:
    """The Python Estimator's F_hat after STEPS samples of the example (double, the observer export-header
    designs from the same source)."""
    est = Estimator(design_observer(load_model(source)))
    run = est.run(np.tile(SAMPLE_U, (STEPS, 1)), np.tile(SAMPLE_DELTA, (STEPS, 1)), with_state=False)
    return run.F_hat[-1]


def _cmake_build(src: Path, build: Path, cmake_dir: str, *defs: str) -> None:
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    cfg = subprocess.run([CMAKE, "-S", str(src), "-B", str(build), *gen, f"-DCMAKE_PREFIX_PATH={cmake_dir}", *defs],
                         capture_output=True, text=True)  # (no build type: -O0, the quickest compile)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    # the package's own headers, not the source tree's
    cache = (build / "CMakeCache.txt").read_text()
    assert f"piezo_uio_DIR:PATH={cmake_dir}" in cache or f"piezo_uio_DIR:PATH={os.path.realpath(cmake_dir)}" in cache
    b = subprocess.run([CMAKE, "--build", str(build)], capture_output=True, text=True)
    assert b.returncode == 0, b.stdout + b.stderr


@pytest.mark.parametrize("source", ["paper", "everett+creep"])
@needs_build[0]
@needs_build[1]
def test_consumer_builds_against_the_pip_installed_package(tmp_path, observer_sources, source):
    """examples/consumer (the README's C++ example, test_readme.py checks that it is the same text) with the
    README's export-header command, unchanged for the paper's PI model and for an everett+creep model:
    configured, built and run as the README says, and its F_hat is the Python Estimator's on the same
    samples."""
    _, cmake_dir = _installed_dirs()
    params = _export(observer_sources[source], tmp_path / "params", "double")
    build = tmp_path / "build"
    _cmake_build(ROOT / "examples" / "consumer", build, cmake_dir, f"-DPIEZO_UIO_PARAMS_DIR={params.parent}")
    r = subprocess.run([str(build / "consumer")], capture_output=True, text=True)
    assert r.returncode == 0 and "status" not in r.stdout, r.stdout + r.stderr
    m = re.fullmatch(r"F_hat = (\S+), (\S+) mN\n", r.stdout)
    assert m, r.stdout
    # printed with 3 decimals: within 0.5e-3 mN of the double estimate (+ 1e-9 for the sum's order)
    np.testing.assert_allclose([float(m[1]), float(m[2])], _expected_force(observer_sources[source]),
                               rtol=0, atol=0.5e-3 + 1e-9)


C_APP_CMAKE = """cmake_minimum_required(VERSION 3.18)
project(c_app LANGUAGES C CXX)
find_package(piezo_uio 0.1 REQUIRED)
piezo_uio_add_c_api(observer_c HEADER "${PARAMS}")
add_executable(c_app main.c)
target_link_libraries(c_app PRIVATE observer_c)
"""
C_APP_MAIN = """#include <stdio.h>
#include "piezo_uio_c.h"
int main(void) {
  piezo_uio_ctx* obs = 0;
  piezo_uio_real fy = 0, fz = 0;
  int k, st = 0;
  if (piezo_uio_init(&obs) != PIEZO_UIO_OK) return 1;
  for (k = 0; k < %d; ++k) st |= piezo_uio_step(obs, 5.0, 0.0, 27.6, -0.36, &fy, &fz);
  printf("%%d %%.17g %%.17g %%d\\n", st, (double)fy, (double)fz, (int)sizeof(piezo_uio_real));
  piezo_uio_release(obs);
  return 0;
}
""" % STEPS


@pytest.mark.parametrize("source,scalar", [("everett+creep", "double"), ("paper", "float")])
@needs_build[0]
@needs_build[1]
def test_c_api_builds_from_the_pip_installed_package(tmp_path, observer_sources, source, scalar):
    """A C program on the C API, built with piezo_uio_add_c_api from the installed package (no checkout:
    the sources are the package's): the scalar is read from the header (a double header gives a double
    piezo_uio_real), and the force is the Estimator's: within 1e-9 mN in double (the sums' order), 1e-3
    mN in float (the embedded contract)."""
    _, cmake_dir = _installed_dirs()
    params = _export(observer_sources[source], tmp_path / "params", scalar)
    src = tmp_path / "src"
    src.mkdir()
    (src / "CMakeLists.txt").write_text(C_APP_CMAKE)
    (src / "main.c").write_text(C_APP_MAIN)
    build = tmp_path / "build"
    _cmake_build(src, build, cmake_dir, f"-DPARAMS={params}")
    r = subprocess.run([str(build / "c_app")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    st, fy, fz, size = r.stdout.split()
    assert int(st) == 0 and int(size) == (8 if scalar == "double" else 4), r.stdout
    tol = 1e-9 if scalar == "double" else 1e-3
    np.testing.assert_allclose([float(fy), float(fz)], _expected_force(observer_sources[source]), rtol=0, atol=tol)
