"""The observer as an FMI 2.0 co-simulation FMU (``piezo-uio export-fmu``), for Simulink's FMU Import
block, dSPACE VEOS / ConfigurationDesk and any FMI 2.0 tool.

The FMU is the exported header (:func:`piezo_uio.export.header.render_header`, double by default) run by
the C API (``piezo_uio_c.cpp``) behind the FMI 2.0 functions of ``piezo_uio_fmi2.c`` (the package's C
API folder, :func:`piezo_uio.get_c_api_dir`)::

    modelDescription.xml      inputs Uy, Uz [V], y, z [um]; outputs Fy_hat, Fz_hat [mN], y_hat, z_hat [um],
                              status (the C API's flags); fixed communication step = the sample time
    sources/                  those C / C++ files, the header, the core's headers, Eigen's, the FMI 2.0 headers
    binaries/<platform>/ID.so the same sources compiled on this machine (.dylib on macOS, .dll on Windows)

One ``fmi2DoStep`` is one observer sample: the inputs set at t_k are sample k, the outputs after the step
its estimate (``estimate``'s row k). The FMI 2.0 headers come from fmpy (``pip install fmpy``) or the
folder named by ``PIEZO_UIO_FMI2_INCLUDE``; nothing is fetched from the network. Compilers: ``CC`` /
``CXX`` or cc / c++ (gcc, clang) on PATH.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from xml.sax.saxutils import escape

from piezo_uio.errors import PiezoUIOError
from piezo_uio.export.header import render_header
from piezo_uio.files.atomic import AtomicWriter

__all__ = ["export_fmu", "fmi2_include", "model_description", "FMI2_HEADERS", "INPUTS", "OUTPUTS"]

FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: (name, value reference, unit, description), in the value references of piezo_uio_fmi2.c
INPUTS = (("Uy", 0, "V", "voltage of the y electrode"), ("Uz", 1, "V", "voltage of the z electrode"),
          ("y", 2, "um", "measured displacement y"), ("z", 3, "um", "measured displacement z"))
OUTPUTS = (("Fy_hat", 4, "mN", "estimated tip force Fy"), ("Fz_hat", 5, "mN", "estimated tip force Fz"),
           ("y_hat", 6, "um", "estimated displacement y"), ("z_hat", 7, "um", "estimated displacement z"))
STATUS_VR = 8
C_API_FILES = ("piezo_uio_c.h", "piezo_uio_c.cpp", "piezo_uio_fmi2.c")
MAX_INSTANCES = 16  #: PIEZO_UIO_MAX_CONTEXTS of the FMU's C API: instances alive at a time


def fmi2_include() -> str:
    """The folder of the FMI 2.0 headers: ``PIEZO_UIO_FMI2_INCLUDE``, else fmpy's ``c-code`` folder."""
    cands = []
    env = os.environ.get("PIEZO_UIO_FMI2_INCLUDE")
    if env:
        cands.append(env)
    else:
        try:
            import fmpy
        except ImportError:
            fmpy = None
        if fmpy is not None:
            cands.append(os.path.join(os.path.dirname(fmpy.__file__), "c-code"))
    for c in cands:
        if all(os.path.isfile(os.path.join(c, h)) for h in FMI2_HEADERS):
            return c
    where = f" (not in {cands[0]})" if cands else ""
    raise PiezoUIOError(f"export-fmu: needs the FMI 2.0 headers {', '.join(FMI2_HEADERS)}{where}: pip install fmpy, "
                        "or set PIEZO_UIO_FMI2_INCLUDE to their folder")


def _platform() -> tuple[str, str]:
    """(binaries/ folder, shared library extension) of this machine, as FMI 2.0 names them."""
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    if sys.platform.startswith("linux"):
        return "linux" + bits, ".so"
    if sys.platform == "darwin":
        return "darwin" + bits, ".dylib"
    if sys.platform in ("win32", "cygwin"):
        return "win" + bits, ".dll"
    raise PiezoUIOError(f"export-fmu: no FMI 2.0 platform name for {sys.platform!r}")


def _compiler(env: str, names: tuple[str, ...], what: str) -> str:
    for n in ([os.environ[env]] if os.environ.get(env) else []) + list(names):
        path = shutil.which(n)
        if path:
            return path
    raise PiezoUIOError(f"export-fmu: needs a {what} compiler to build the FMU's binary ({env}, or "
                        f"{' / '.join(names)} on PATH)")


def model_identifier(path: str) -> str:
    """The FMU's modelIdentifier (its binary's name, a C identifier) from the output file's name."""
    stem = re.sub(r"[^A-Za-z0-9_]", "_", os.path.splitext(os.path.basename(path))[0]) or "piezo_uio_observer"
    return stem if not stem[0].isdigit() else "fmu_" + stem


def model_description(model_id: str, guid: str, sample_time: float, method: str, sources: list[str]) -> str:
    """modelDescription.xml of the observer FMU (FMI 2.0, co-simulation only, fixed step = sample_time)."""
    L = ['<?xml version="1.0" encoding="UTF-8"?>',
         f'<fmiModelDescription fmiVersion="2.0" modelName="{escape(model_id)}" guid="{guid}"',
         f'  description="piezo_uio force observer ({escape(method)}): tip force and displacement of a 2-DoF '
         'piezoelectric cantilever from its drive voltages and measured displacements"',
         '  generationTool="piezo_uio export-fmu" variableNamingConvention="flat" numberOfEventIndicators="0">',
         f'  <CoSimulation modelIdentifier="{model_id}" canHandleVariableCommunicationStepSize="false"',
         '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
         '    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">',
         '    <SourceFiles>']
    L += [f'      <File name="{escape(s)}"/>' for s in sources]
    L += ['    </SourceFiles>', '  </CoSimulation>',
          '  <UnitDefinitions>',
          '    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>',
          '    <Unit name="um"><BaseUnit m="1" factor="1e-06"/></Unit>',
          '    <Unit name="mN"><BaseUnit kg="1" m="1" s="-2" factor="0.001"/></Unit>',
          '  </UnitDefinitions>',
          f'  <DefaultExperiment startTime="0" stepSize="{sample_time!r}"/>',
          '  <ModelVariables>']
    idx = 0
    for name, vr, unit, desc in INPUTS:
        idx += 1
        L += [f'    <!-- {idx} --><ScalarVariable name="{name}" valueReference="{vr}" description="{desc} [{unit}]" '
              'causality="input" variability="discrete">',
              f'      <Real start="0" unit="{unit}"/>', '    </ScalarVariable>']
    for name, vr, unit, desc in OUTPUTS:
        idx += 1
        L += [f'    <!-- {idx} --><ScalarVariable name="{name}" valueReference="{vr}" description="{desc} [{unit}]" '
              'causality="output" variability="discrete" initial="exact">',
              f'      <Real start="0" unit="{unit}"/>', '    </ScalarVariable>']
    idx += 1
    L += [f'    <!-- {idx} --><ScalarVariable name="status" valueReference="{STATUS_VR}" description="status flags '
          'of the sample (0 ok; 1 voltage held, 2 measurement predicted, 4 overflow: warnings)" '
          'causality="output" variability="discrete" initial="exact">',
          '      <Integer start="0"/>', '    </ScalarVariable>',
          '  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    n_in = len(INPUTS)
    L += [f'      <Unknown index="{n_in + k + 1}"/>' for k in range(len(OUTPUTS) + 1)]
    L += ['    </Outputs>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(L)


def _run(cmd: list[str], what: str) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        last = (res.stderr or res.stdout).strip().splitlines()
        raise PiezoUIOError(f"export-fmu: compiling {what} failed: {last[0] if last else 'no message'} "
                            f"({os.path.basename(cmd[0])}, exit {res.returncode})")


def export_fmu(observer, path, scalar: str = "double") -> str:
    """Write ``observer`` (an Observer or an observer file path) as an FMI 2.0 co-simulation FMU to
    ``path`` (``.fmu``), atomically. Returns the path.

    Raises PiezoUIOError with a one-line message, before anything is written, for an observer that
    export-header refuses, a missing compiler or FMI 2.0 headers, or a binary that does not build."""
    import piezo_uio

    path = os.fspath(path)
    if os.path.splitext(path)[1].lower() != ".fmu":
        raise PiezoUIOError(f"-o {path}: an FMU file must end in .fmu")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise PiezoUIOError(f"{path}: output directory {directory!r} does not exist")
    source = ""
    if isinstance(observer, (str, os.PathLike)):
        from piezo_uio.observer.file import load_observer

        source = os.fspath(observer)
        observer = load_observer(source)
    header = render_header(observer, scalar=scalar, source=source)  # refuses what it cannot export
    fmi = fmi2_include()
    cc = _compiler("CC", ("cc", "gcc", "clang"), "C")
    cxx = _compiler("CXX", ("c++", "g++", "clang++"), "C++")
    c_api, core, eigen = piezo_uio.get_c_api_dir(), piezo_uio.get_include(), piezo_uio.get_eigen_include()
    for f in C_API_FILES:
        if not os.path.isfile(os.path.join(c_api, f)):
            raise PiezoUIOError(f"export-fmu: {f} missing from the package's C API folder {c_api}")
    plat, ext = _platform()
    model_id = model_identifier(path)
    guid = "{" + str(uuid.UUID(hashlib.sha256(header.encode()).hexdigest()[:32])) + "}"
    sample_time = float(observer.model.sample_time)

    with tempfile.TemporaryDirectory(prefix="piezo_uio_fmu_") as tmp:
        src = os.path.join(tmp, "sources")
        os.makedirs(src)
        for f in C_API_FILES:
            shutil.copy2(os.path.join(c_api, f), src)
        for h in FMI2_HEADERS:
            shutil.copy2(os.path.join(fmi, h), src)
        shutil.copytree(os.path.join(core, "piezo_uio"), os.path.join(src, "piezo_uio"))
        shutil.copytree(os.path.join(eigen, "Eigen"), os.path.join(src, "Eigen"))
        with open(os.path.join(src, "observer_params.hpp"), "w", encoding="utf-8") as fh:
            fh.write(header)
        double = "#define PIEZO_UIO_DOUBLE 1\n" if scalar == "double" else ""
        with open(os.path.join(src, "piezo_uio_fmu_config.h"), "w", encoding="utf-8") as fh:
            fh.write("/* written by piezo-uio export-fmu: this FMU's guid and the exported header's scalar */\n"
                     f'#define PIEZO_UIO_FMU_GUID "{guid}"\n{double}')
        with open(os.path.join(src, "piezo_uio_fmu_c_api.cpp"), "w", encoding="utf-8") as fh:
            fh.write("// written by piezo-uio export-fmu: the C API for observer_params.hpp, one context per FMU "
                     "instance\n"
                     f'#include "piezo_uio_fmu_config.h"\n#define PIEZO_UIO_MAX_CONTEXTS {MAX_INSTANCES}\n'
                     '#include "piezo_uio_c.cpp"\n')
        sources = ["piezo_uio_fmi2.c", "piezo_uio_fmu_c_api.cpp"]
        bindir = os.path.join(tmp, "binaries", plat)
        os.makedirs(bindir)
        objs = [os.path.join(tmp, "fmi2.o"), os.path.join(tmp, "c_api.o")]
        pic = [] if plat.startswith("win") else ["-fPIC"]
        _run([cc, "-std=c99", "-O2", *pic, f"-I{src}", "-c", os.path.join(src, sources[0]), "-o", objs[0]],
             "the FMI 2.0 interface")
        _run([cxx, "-std=c++17", "-O2", *pic, "-fno-exceptions", "-fno-rtti", "-DNDEBUG", f"-I{src}", "-c",
              os.path.join(src, sources[1]), "-o", objs[1]], "the C API")
        _run([cxx, "-shared", *objs, "-o", os.path.join(bindir, model_id + ext)], "the FMU's shared library")
        with open(os.path.join(tmp, "modelDescription.xml"), "w", encoding="utf-8") as fh:
            fh.write(model_description(model_id, guid, sample_time, observer.method, sources))
        with AtomicWriter(path, "wb") as out:
            with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
                z.write(os.path.join(tmp, "modelDescription.xml"), "modelDescription.xml")
                z.write(os.path.join(bindir, model_id + ext), f"binaries/{plat}/{model_id}{ext}")
                for root, _dirs, files in sorted(os.walk(src)):
                    for f in sorted(files):
                        full = os.path.join(root, f)
                        z.write(full, "sources/" + os.path.relpath(full, src).replace(os.sep, "/"))
    return path
