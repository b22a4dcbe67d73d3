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
    _, cmake_dir = _installed_dirs()
    build = tmp_path / "build"
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    cfg = subprocess.run([CMAKE, "-S", str(ROOT / "examples" / "consumer"), "-B", str(build), *gen,
                          f"-DCMAKE_PREFIX_PATH={cmake_dir}"],  # no build type: -O0, the quickest compile
                         capture_output=True, text=True)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    # the package's own headers, not the source tree's
    cache = (build / "CMakeCache.txt").read_text()
    assert f"piezo_uio_DIR:PATH={cmake_dir}" in cache or f"piezo_uio_DIR:PATH={os.path.realpath(cmake_dir)}" in cache
    b = subprocess.run([CMAKE, "--build", str(build)], capture_output=True, text=True)
    assert b.returncode == 0, b.stdout + b.stderr
    exe = build / "consumer"
    r = subprocess.run([str(exe)], capture_output=True, text=True)
    # the consumer's scalar observer settles to F_hat = 4 (examples/consumer/main.cpp), within 1e-9
    assert r.returncode == 0 and "Fy_hat = 4 " in r.stdout, r.stdout + r.stderr
