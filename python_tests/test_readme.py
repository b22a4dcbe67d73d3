"""The README's snippets work as written (issue 14): the Python example runs and estimates the force it
claims; the C++ example is examples/consumer/main.cpp (test_packaging.py builds it against the installed
package with headers exported from paper and from an everett+creep model, and runs it); the C API
example compiles and links with the package's piezo_uio_c.cpp (piezo_uio.get_c_api_dir()). The C++ parts are skipped, with the reason, where no compiler or no Eigen
headers are found."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import piezo_uio
from piezo_uio.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
CXX = shutil.which(os.environ.get("CXX", "g++")) or shutil.which("c++") or shutil.which("clang++")
CC = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc") or shutil.which("clang")
EXPORT_CMD = "piezo-uio export-header paper -o observer_params.hpp --scalar double"


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.S | re.M)


def _eigen():
    try:
        return piezo_uio.get_eigen_include()
    except FileNotFoundError:
        return "/usr/include/eigen3" if os.path.isfile("/usr/include/eigen3/Eigen/Core") else None


def _include():
    try:
        return piezo_uio.get_include()
    except FileNotFoundError:
        return str(ROOT / "cpp" / "include")


needs_cxx = pytest.mark.skipif(CXX is None or _eigen() is None,
                               reason="needs a C++17 compiler (g++, c++ or clang++) and Eigen 3.4 (cmeel-eigen)")


def test_readme_has_the_snippets_and_the_two_commands():
    assert len(_blocks("python")) == 1 and len(_blocks("cpp")) == 1 and len(_blocks("c")) == 1
    assert "    pip install . && piezo-uio demo --out-dir DIR\n" in README
    assert "    pip install '.[test]' && pytest\n" in README
    assert EXPORT_CMD in README


def test_python_snippet_runs_as_written(capsys):
    ns: dict = {}
    exec(compile(_blocks("python")[0], "README.md (python)", "exec"), ns)
    assert "F_hat at 1 s [mN]:" in capsys.readouterr().out
    # the snippet's claim "about [0, 3]": on the exact, noiseless plant the 40 Hz filter has settled
    # 0.5 s after the push; within 0.01 mN
    np.testing.assert_allclose(ns["F_hat"][-1], [0.0, 3.0], atol=0.01)
    assert ns["F_hat"].shape == (20_000, 2)


def _export(tmp_path: Path) -> Path:
    argv = shlex.split(EXPORT_CMD)[1:]
    out = tmp_path / "observer_params.hpp"
    argv[argv.index("-o") + 1] = str(out)
    assert main([*argv, "-q"]) == 0
    return out


def test_cpp_snippet_is_the_consumer_example():
    """The README's C++ example is examples/consumer/main.cpp, word for word: test_packaging.py builds that
    project against the pip-installed package with the README's export-header command, runs it and checks
    its estimate."""
    assert _blocks("cpp")[0] == (ROOT / "examples" / "consumer" / "main.cpp").read_text(encoding="utf-8")


@needs_cxx
@pytest.mark.skipif(CC is None, reason="needs a C compiler (gcc, cc or clang)")
def test_c_api_snippet_compiles_and_links(tmp_path):
    params = _export(tmp_path)
    float_params = tmp_path / "float" / "observer_params.hpp"
    float_params.parent.mkdir()
    assert main(["export-header", "paper", "-o", str(float_params), "--scalar", "float", "-q"]) == 0
    assert params.exists()
    snippet = tmp_path / "snippet.c"
    snippet.write_text(_blocks("c")[0] + "\nint main(void) {\n  float Fy, Fz;\n"
                       "  return run_one_sample(0.0f, 0.0f, 0.0f, 0.0f, &Fy, &Fz) == 0 ? 0 : 1;\n}\n")
    src_dir = Path(piezo_uio.get_c_api_dir())  # (the installed package's; cpp/src from a checkout)
    objs = []
    r = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{src_dir}", "-c", str(snippet),
                        "-o", str(tmp_path / "snippet.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    objs.append(str(tmp_path / "snippet.o"))
    r = subprocess.run([CXX, "-std=c++17", "-O0", "-fno-exceptions", "-fno-rtti", f"-I{_include()}", f"-I{_eigen()}",
                        f"-I{src_dir}", f"-I{float_params.parent}", "-c", str(src_dir / "piezo_uio_c.cpp"),
                        "-o", str(tmp_path / "c_api.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    objs.append(str(tmp_path / "c_api.o"))
    r = subprocess.run([CXX, *objs, "-o", str(tmp_path / "c_app")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(tmp_path / "c_app")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_readme_is_for_users():
    """No development history (issue numbers, CI scripts, the specification), the current option names
    (the old ones only where the README says they are aliases), and what needs a force sensor said in the
    opening."""
    assert not re.search(r"\bissue \d+|\(issue|\.ci/run|specification|pinned", README, flags=re.I)
    for old in ("--sine-y", "--report", "demo --out "):
        for line in README.splitlines():
            if old in line:
                assert "spellings" in line or "for `--" in line, line
    opening = README.split("## Quick start")[0]
    assert "force sensor" in opening and "--compliance" in opening and "push" in opening
