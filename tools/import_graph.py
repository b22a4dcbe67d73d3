#!/usr/bin/env python3
"""The package's import graph and size figures: the layout checks of docs/ARCHITECTURE.md.

Every ``import`` counts, at module level or inside a function (an import inside a function hides a
circle from Python, not from this tool). Prints the modules by subpackage with their line counts and the
edges between subpackages, then the checks:

* import circles (strongly connected components of the module graph): none allowed;
* production modules that import ``piezo_uio.reference`` (the test oracles): none allowed;
* modules over ``--max-lines`` lines, and the biggest module's share of the package.

Exit code 1 when a check fails. ``python tools/import_graph.py`` (``--json`` for the figures as JSON).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "python"
PACKAGE = "piezo_uio"
ORACLES = "piezo_uio.reference"


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(node: ast.ImportFrom, here: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = here.split(".")
    if not is_package:
        base.pop()
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(path: Path, name: str, modules: set[str]) -> set[str]:
    """The package modules that ``path`` imports (a ``from X import y`` of a submodule y counts as X.y)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: set[str] = set()
    is_package = path.name == "__init__.py"
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(node, name, is_package)
            for a in node.names:
                sub = f"{base}.{a.name}"
                targets.append(sub if sub in modules else base)
        for t in targets:
            while t and t not in modules:  # an attribute path: its longest module prefix
                t = t.rpartition(".")[0]
            if t and t.startswith(PACKAGE) and t != name:
                found.add(t)
    return found


def graph(root: Path = ROOT) -> tuple[dict[str, set[str]], dict[str, int]]:
    files = {module_name(p, root): p for p in sorted((root / PACKAGE).rglob("*.py"))}
    mods = set(files)
    edges = {m: imports_of(p, m, mods) for m, p in files.items()}
    lines = {m: len(p.read_text(encoding="utf-8").splitlines()) for m, p in files.items()}
    return edges, lines


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def _group(m: str) -> str:
    parts = m.split(".")
    return ".".join(parts[:2])


def figures(root: Path = ROOT, max_lines: int = 600) -> dict:
    edges, lines = graph(root)
    total = sum(lines.values())
    biggest = max(lines, key=lines.get)
    oracle_users = sorted(m for m, e in edges.items()
                          if not (m == ORACLES or m.startswith(ORACLES + "."))
                          and any(t == ORACLES or t.startswith(ORACLES + ".") for t in e))
    return {
        "modules": len(lines),
        "lines": total,
        "biggest": {"module": biggest, "lines": lines[biggest], "share": lines[biggest] / total},
        "over_max_lines": sorted(m for m, n in lines.items() if n > max_lines),
        "max_lines": max_lines,
        "circles": circles(edges),
        "production_imports_reference": oracle_users,
        "group_edges": sorted({(_group(a), _group(b)) for a, e in edges.items() for b in e
                               if _group(a) != _group(b)}),
        "lines_by_module": dict(sorted(lines.items())),
    }


def check(fig: dict, max_share: float = 0.08) -> list[str]:
    problems = []
    for c in fig["circles"]:
        problems.append("import circle: " + " <-> ".join(c))
    for m in fig["production_imports_reference"]:
        problems.append(f"{m} imports {ORACLES} (the test oracles)")
    for m in fig["over_max_lines"]:
        problems.append(f"{m}: {fig['lines_by_module'][m]} lines (over {fig['max_lines']})")
    if fig["biggest"]["share"] > max_share:
        b = fig["biggest"]
        problems.append(f"{b['module']}: {b['share']:.1%} of the package (over {max_share:.0%})")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-lines", type=int, default=600, help="longest module allowed (default: 600)")
    ap.add_argument("--max-share", type=float, default=0.08,
                    help="biggest module's largest share of the package's lines (default: 0.08)")
    ap.add_argument("--json", action="store_true", help="the figures as JSON")
    a = ap.parse_args(argv)
    fig = figures(max_lines=a.max_lines)
    problems = check(fig, a.max_share)
    if a.json:
        print(json.dumps(fig | {"problems": problems}, indent=1))
        return 1 if problems else 0
    groups: dict[str, list[str]] = {}
    for m, n in fig["lines_by_module"].items():
        groups.setdefault(_group(m), []).append(f"{m.rpartition('.')[2]} {n}")
    for g, items in groups.items():
        print(f"{g}: {', '.join(items)}")
    print("\nsubpackage edges:")
    for a_, b_ in fig["group_edges"]:
        print(f"  {a_} -> {b_}")
    b = fig["biggest"]
    print(f"\n{fig['modules']} modules, {fig['lines']} lines; biggest {b['module']} {b['lines']} lines "
          f"({b['share']:.1%}); {len(fig['circles'])} import circle(s); "
          f"{len(fig['production_imports_reference'])} production module(s) importing {ORACLES}")
    for p in problems:
        print("FAIL:", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
