"""The package's layout rules (docs/ARCHITECTURE.md), measured on the import graph by tools/import_graph.py:
no import circles (imports inside functions count), no production import of the test oracles
(``piezo_uio.reference``), no module over 600 lines, the biggest module under 8 % of the package."""

from __future__ import annotations

import importlib.util
import pathlib
import tempfile

import pytest

TOOL = pathlib.Path(__file__).resolve().parents[1] / "tools" / "import_graph.py"


@pytest.fixture(scope="module")
def graph_tool():
    spec = importlib.util.spec_from_file_location("import_graph", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def figures(graph_tool):
    return graph_tool.figures(max_lines=600)


def test_no_import_circles(figures):
    assert figures["circles"] == []


def test_production_never_imports_the_oracles(figures):
    assert figures["production_imports_reference"] == []


def test_module_sizes(figures):
    assert figures["over_max_lines"] == [], {m: figures["lines_by_module"][m] for m in figures["over_max_lines"]}
    assert figures["biggest"]["share"] < 0.08, figures["biggest"]


def test_the_tool_sees_a_circle_hidden_in_a_function(graph_tool, tmp_path):
    # a circle through an import inside a function, as Python would never report it at import time
    pkg = tmp_path / "piezo_uio"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from piezo_uio.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from piezo_uio import a\n    return a\n")
    (pkg / "c.py").write_text("from .sub.b import f\nimport piezo_uio.reference.x\n")
    (pkg / "reference").mkdir()
    (pkg / "reference" / "__init__.py").write_text("")
    (pkg / "reference" / "x.py").write_text("")
    fig = graph_tool.figures(tmp_path, max_lines=600)
    assert fig["circles"] == [["piezo_uio.a", "piezo_uio.sub.b"]]
    assert fig["production_imports_reference"] == ["piezo_uio.c"]


def test_an_observer_file_reaches_the_runtime_without_going_back_up():
    # tools/call_path.py: the calls that go from a module into one that imports it, or back into a module
    # further down the stack, traced while an observer file is loaded and a log estimated (piezo-uio
    # estimate OBS LOG); the layout's target is at most one of the first kind
    spec = importlib.util.spec_from_file_location("call_path", TOOL.with_name("call_path.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with tempfile.TemporaryDirectory() as d:
        calls = mod.trace(mod.observer_path(d))
    assert len([c for c in calls if c[0] == "up"]) <= 1, calls
    assert calls == [], calls  # none of either kind on this path today
