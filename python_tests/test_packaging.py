"""The installed package serves a C++ controller build (issue 14): the wheel ships the headers and the
CMake package, ``piezo_uio.get_include()`` / ``get_cmake_dir()`` point at them, and an outside CMake
project (examples/consumer) builds against the pip-installed package, Eigen included (cmeel-eigen when
the system has none). Skipped, with the reason, where cmake or a C++ compiler is missing."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

import piezo_uio

ROOT = Path(__file__).resolve().parents[1]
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
    # every header of the source tree is shipped (the wheel must not lag behind the core)
    src = sorted(p.relative_to(ROOT / "cpp" / "include").as_posix()
                 for p in (ROOT / "cpp" / "include").rglob("*.hpp"))
    shipped = sorted(p.relative_to(inc).as_posix() for p in Path(inc).rglob("*.hpp"))
    if src:  # the test runs from a checkout
        assert shipped == src


def test_get_eigen_include():
    eig = piezo_uio.get_eigen_include()
    assert os.path.isfile(os.path.join(eig, "Eigen", "Core"))


@pytest.mark.skipif(CMAKE is None, reason="needs cmake on PATH (pip install '.[test]' brings it)")
@pytest.mark.skipif(CXX is None, reason="needs a C++17 compiler (c++, g++ or clang++ on PATH)")
def test_consumer_builds_against_the_pip_installed_package(tmp_path):
    """examples/consumer (the README's C++ example, test_readme.py checks that it is the same text) with the
    README's export-header command: configured, built and run as the README says, and its F_hat is the
    Python Estimator's on the same samples."""
    import re

    import numpy as np

    from piezo_uio.cli import main
    from piezo_uio.model.loader import load_model
    from piezo_uio.observer.design import design_observer
    from piezo_uio.runtime.plant import Estimator

    _, cmake_dir = _installed_dirs()
    params = tmp_path / "params"
    params.mkdir()
    assert main(["export-header", "paper", "-o", str(params / "observer_params.hpp"), "--scalar", "double",
                 "-q"]) == 0
    build = tmp_path / "build"
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    cfg = subprocess.run([CMAKE, "-S", str(ROOT / "examples" / "consumer"), "-B", str(build), *gen,
                          f"-DCMAKE_PREFIX_PATH={cmake_dir}", f"-DPIEZO_UIO_PARAMS_DIR={params}"],
                         capture_output=True, text=True)  # (no build type: -O0, the quickest compile)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    # the package's own headers, not the source tree's
    cache = (build / "CMakeCache.txt").read_text()
    assert f"piezo_uio_DIR:PATH={cmake_dir}" in cache or f"piezo_uio_DIR:PATH={os.path.realpath(cmake_dir)}" in cache
    b = subprocess.run([CMAKE, "--build", str(build)], capture_output=True, text=True)
    assert b.returncode == 0, b.stdout + b.stderr
    r = subprocess.run([str(build / "consumer")], capture_output=True, text=True)
    assert r.returncode == 0 and "status" not in r.stdout, r.stdout + r.stderr
    m = re.fullmatch(r"F_hat = (\S+), (\S+) mN\n", r.stdout)
    assert m, r.stdout
    # the example's 2000 samples: U = (5, 0) V, delta = (27.6, -0.36) um
    n = 2000
    est = Estimator(design_observer(load_model("paper"))).run(np.tile([5.0, 0.0], (n, 1)),
                                                                np.tile([27.6, -0.36], (n, 1)), with_state=False)
    # printed with 3 decimals: within 0.5e-3 mN of the double estimate (+ 1e-9 for the sum's order)
    np.testing.assert_allclose([float(m[1]), float(m[2])], est.F_hat[-1], rtol=0, atol=0.5e-3 + 1e-9)
