"""piezo_uio: force and state estimation for 2-DoF piezoelectric cantilevers without a force sensor.

The compiled core (``piezo_uio._core``) and the heavier modules are imported on first use, so that
``import piezo_uio`` stays fast and the pure-Python parts work on their own.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it
_LAZY = {
    "PrandtlIshlinskii": "piezo_uio._core",
    "InversePrandtlIshlinskii": "piezo_uio._core",
    "Model": "piezo_uio.model",
    "Transfer": "piezo_uio.model",
    "PIParams": "piezo_uio.model",
    "load_model": "piezo_uio.model",
    "Plant": "piezo_uio.runtime.plant",
    "Observer": "piezo_uio.observer.file",
    "design_observer": "piezo_uio.observer.design",
    "load_observer": "piezo_uio.observer.file",
    "Estimator": "piezo_uio.runtime.plant",
    "fit_prandtl_ishlinskii": "piezo_uio.identification.pi_fit",
    "fit_hysteresis": "piezo_uio.identification.hysteresis_fit",
}

__all__ = sorted(_LAZY) + ["__version__", "get_include", "get_cmake_dir", "get_eigen_include", "get_c_api_dir"]

_HERE = os.path.dirname(os.path.abspath(__file__))


def _first_existing(candidates: list[str], missing: str) -> str:
    for c in candidates:
        if os.path.isdir(c):
            return c
    raise FileNotFoundError(f"piezo_uio: {missing} (looked in {', '.join(candidates[:3])}"
                            f"{', ...' if len(candidates) > 3 else ''})")


_NOT_INSTALLED = "the C++ headers and the CMake package come with an installed piezo_uio (pip install .)"


def get_include() -> str:
    """Folder of the C++ headers (``#include <piezo_uio/piezo_uio.hpp>`` works with ``-I`` this folder).

    Installed with the wheel (``<site-packages>/piezo_uio/include``); from a source checkout on
    PYTHONPATH, the repository's ``cpp/include``. Eigen 3.4 is a separate include folder: the cmeel-eigen
    dependency's ``<site-packages>/cmeel.prefix/include/eigen3``, see :func:`get_eigen_include`."""
    return _first_existing([os.path.join(_HERE, "include"),
                            os.path.normpath(os.path.join(_HERE, "..", "..", "cpp", "include"))], _NOT_INSTALLED)


def get_cmake_dir() -> str:
    """Folder of the installed CMake package: ``-DCMAKE_PREFIX_PATH=<this>`` (or ``-Dpiezo_uio_DIR``) makes
    ``find_package(piezo_uio)`` find it, target ``piezo_uio::piezo_uio``, Eigen from cmeel-eigen when the
    system has none. Only in an installed piezo_uio (the wheel ships it)."""
    return _first_existing([os.path.join(_HERE, "share", "cmake", "piezo_uio")], _NOT_INSTALLED)


def get_c_api_dir() -> str:
    """Folder of the C API's sources, ``piezo_uio_c.h`` and ``piezo_uio_c.cpp``: compile the .cpp with
    ``-I`` this folder, :func:`get_include`, :func:`get_eigen_include` and the folder of a header from
    ``piezo-uio export-header`` (CMake: ``piezo_uio_add_c_api(target HEADER file)``). Installed with the
    wheel (``<site-packages>/piezo_uio/c_api``); from a source checkout on PYTHONPATH, ``cpp/src``."""
    return _first_existing([os.path.join(_HERE, "c_api"),
                            os.path.normpath(os.path.join(_HERE, "..", "..", "cpp", "src"))], _NOT_INSTALLED)


def get_eigen_include() -> str:
    """Folder of the Eigen 3.4 headers that came with the cmeel-eigen dependency (``-I`` it next to
    :func:`get_include` for a build without CMake)."""
    import sys
    import sysconfig

    roots = [p for p in sys.path if p] + [sysconfig.get_paths()["purelib"]]
    return _first_existing([os.path.join(p, "cmeel.prefix", "include", "eigen3") for p in roots],
                           "no Eigen from cmeel-eigen: pip install 'cmeel-eigen>=3.4,<3.5'")


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'piezo_uio' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
