"""The code's layers: no import circles, and no import from a lower layer to a higher one.

The graph is read from the source (``ast``), every ``import`` counted, those inside
functions too, so a lazy import cannot hide a circle. The stages of ``kp_warp`` import
only from the ones before them (kp_warp/__init__.py):

    kp_warp.kernels, kp_warp.geometry, kp_warp.io, kp_warp.viz  <  kp_warp.sim  <  kp_warp.simplify
    <  kp_warp.tasks  <  kp_warp.planners  <  kp_warp.pipeline  <  kp_warp.robot  <  kp_warp.experiments

The repository keeps ``kernels/`` and ``experiments/`` at its root; they install as
``kp_warp.kernels`` and ``kp_warp.experiments`` (pyproject.toml), the names used here. An
import of the bare ``kernels`` or ``experiments`` from the package would fail in a wheel.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"kernels": "kp_warp.kernels", "kp_warp": "kp_warp", "experiments": "kp_warp.experiments"}
"""Folder in the repository -> the package it installs as."""
LAYERS = [
    ("kp_warp.kernels", "kp_warp.geometry", "kp_warp.io", "kp_warp.viz"),
    ("kp_warp.sim",),
    ("kp_warp.simplify",),
    ("kp_warp.tasks",),
    ("kp_warp.planners",),
    ("kp_warp.pipeline",),
    ("kp_warp.robot",),
    ("kp_warp.experiments",),
]
"""Lowest first. ``kp_warp`` itself (its ``__init__``) imports nothing."""


def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every .py under the packages."""
    out = {}
    for folder, pkg in packages.items():
        for p in sorted((root / folder).rglob("*.py")):
            parts = [pkg] + list(p.relative_to(root / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """Module -> the project modules it imports (``from pkg import sub`` counts as ``pkg.sub``
    when ``sub`` is a module, else as ``pkg``)."""
    mods = modules(root, packages)

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for m, path in mods.items():
        out = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out |= {r for a in node.names if (r := resolve(a.name))}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = m if path.name == "__init__.py" else m.rpartition(".")[0]
                    for _ in range(node.level - 1):
                        pkg = pkg.rpartition(".")[0]
                    base = pkg + ("." + node.module if node.module else "")
                for a in node.names:
                    full = f"{base}.{a.name}"
                    r = full if full in mods else resolve(base)
                    if r:
                        out.add(r)
        out.discard(m)
        graph[m] = out
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def layer_of(module: str) -> int | None:
    for rank, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    return None


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(importer, imported) pairs where the imported module's layer is above the importer's."""
    bad = []
    for m, deps in graph.items():
        lm = layer_of(m)
        for d in deps:
            ld = layer_of(d)
            if lm is not None and ld is not None and ld > lm:
                bad.append((m, d))
    return sorted(bad)


def test_every_module_has_a_layer():
    assert [m for m in modules(ROOT) if m != "kp_warp" and layer_of(m) is None] == []


def test_no_import_circles():
    assert circles(import_graph(ROOT)) == []


def test_no_import_from_a_lower_layer_to_a_higher_one():
    assert upward_imports(import_graph(ROOT)) == []


def bare_imports(root: Path, packages=PACKAGES) -> list[str]:
    """``file:line`` of every absolute import of a repository folder by its folder name
    (``kernels``, ``experiments``) from inside the package, where only its installed name
    or a relative import works."""
    bare = {f for f, pkg in packages.items() if f != pkg}
    found = []
    for m, path in modules(root, packages).items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            if any(n.split(".")[0] in bare for n in names):
                found.append(f"{path.relative_to(root)}:{node.lineno}")
    return found


def test_no_module_imports_a_folder_by_its_repository_name():
    assert bare_imports(ROOT) == []


def test_the_package_root_imports_nothing():
    assert import_graph(ROOT)["kp_warp"] == set()


@pytest.fixture()
def toy(tmp_path):
    """A made-up tree with a circle through a lazy import and an upward import."""
    (tmp_path / "kp_warp" / "sim").mkdir(parents=True)
    (tmp_path / "kp_warp" / "tasks").mkdir()
    (tmp_path / "experiments").mkdir()
    (tmp_path / "kernels").mkdir()
    for d in ("kp_warp", "kp_warp/sim", "kp_warp/tasks", "experiments", "kernels"):
        (tmp_path / d / "__init__.py").write_text("")
    (tmp_path / "kp_warp/sim/fidelity.py").write_text("def f():\n    from kp_warp.tasks.goals import g\n")
    (tmp_path / "kp_warp/tasks/goals.py").write_text("g = 1\n")
    (tmp_path / "experiments/a.py").write_text("from . import b\n")
    (tmp_path / "experiments/b.py").write_text("def f():\n    from .a import x\n")
    (tmp_path / "kp_warp/sim/solver.py").write_text("from kernels import springs\nfrom kp_warp.kernels import contact\n")
    return tmp_path


def test_the_checks_find_a_lazy_circle_an_upward_import_and_a_bare_one(toy):
    graph = import_graph(toy)
    a, b = "kp_warp.experiments.a", "kp_warp.experiments.b"
    assert graph[a] == {b} and graph[b] == {a}
    assert circles(graph) == [[a, b]]
    assert upward_imports(graph) == [("kp_warp.sim.fidelity", "kp_warp.tasks.goals")]
    assert bare_imports(toy) == ["kp_warp/sim/solver.py:1"]
