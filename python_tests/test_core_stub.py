"""python/piezo_uio/_core.pyi describes the compiled module: every public name of piezo_uio._core is in
the stub and every public name of the stub is in the module, class members included, with the same
parameter names as the bindings declare (pybind11's signature line of each docstring)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from piezo_uio import _core

STUB = Path(__file__).resolve().parents[1] / "python" / "piezo_uio" / "_core.pyi"
#: dunder methods the stub names where the bindings define them
DUNDERS = {"__init__", "__len__"}


def _public(name: str) -> bool:
    return not name.startswith("_") or name in DUNDERS


@pytest.fixture(scope="module")
def stub():
    return ast.parse(STUB.read_text(encoding="utf-8"))


def _top_level(tree) -> dict[str, ast.AST]:
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
        elif isinstance(node, ast.Assign):
            out.update({t.id: node for t in node.targets if isinstance(t, ast.Name)})
    return out


def _members(cls: ast.ClassDef, names: dict[str, ast.AST]) -> dict[str, ast.FunctionDef]:
    """The methods and properties of a stub class, its stub bases' included (theirs first)."""
    out = {}
    for base in cls.bases:
        if isinstance(base, ast.Name) and isinstance(names.get(base.id), ast.ClassDef):
            out.update(_members(names[base.id], names))
    out.update({n.name: n for n in cls.body if isinstance(n, ast.FunctionDef)})
    return out


def _stub_params(fn: ast.FunctionDef) -> list[str]:
    return [a.arg for a in fn.args.args if a.arg != "self"]


def _split_top(text: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return parts + [cur] if cur.strip() else parts


def _bound_params(obj, name: str) -> list[str]:
    """Parameter names from pybind11's first docstring line 'name(a: T, b: T = x) -> R'."""
    line = (obj.__doc__ or "").strip().splitlines()[0]
    m = re.match(rf"{re.escape(name)}\((.*)\)\s*->", line)
    assert m, f"{name}: no pybind11 signature in {line!r}"
    return [p.split(":")[0].strip() for p in _split_top(m.group(1)) if p.split(":")[0].strip() != "self"]


def test_every_public_name_of_core_is_in_the_stub_and_back(stub):
    names = _top_level(stub)
    in_stub = {n for n in names if not n.startswith("_")} | ({"__version__"} & set(names))
    in_core = {n for n in dir(_core) if not n.startswith("_")} | {"__version__"}
    assert in_stub == in_core, (sorted(in_core - in_stub), sorted(in_stub - in_core))


def test_every_class_member_is_in_the_stub_and_back(stub):
    names = _top_level(stub)
    for name, node in names.items():
        if name.startswith("_") or not isinstance(node, ast.ClassDef):
            continue
        cls = getattr(_core, name)
        members = _members(node, names)
        runtime = {m for m in vars(cls) if _public(m)}
        stubbed = {m for m in members if _public(m)}
        assert stubbed == runtime, (name, sorted(runtime - stubbed), sorted(stubbed - runtime))


def test_signatures_match_the_bindings(stub):
    names = _top_level(stub)
    for name, node in names.items():
        if name.startswith("_"):
            continue
        if isinstance(node, ast.FunctionDef):
            assert _stub_params(node) == _bound_params(getattr(_core, name), name), name
        elif isinstance(node, ast.ClassDef):
            cls = getattr(_core, name)
            for m, fn in _members(node, names).items():
                attr = vars(cls)[m]
                if isinstance(attr, property) or m == "__len__":
                    continue
                assert _stub_params(fn) == _bound_params(attr, m), f"{name}.{m}"


def test_the_wheel_ships_the_stub():
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8")
    assert 'wheel.packages = ["python/piezo_uio"]' in text  # the package directory, the stub with it
