"""Imports between the project's packages point one way, read from the source (nothing is imported).

``protocol`` is the contract every process shares, so it imports none of the
others; the torch code (``nets``) and the process plumbing (``plumbing``) sit
on it; the processes sit on those; the spectral worker also reads the room's
exact graph from ``actors.fourrooms``. ``bench`` and ``tests`` may use every
package but not each other, so neither can break the other.
``pytest -s tests/test_imports.py`` prints the graph.
"""

import ast
import functools
import graphlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ("protocol", "nets", "plumbing", "actors", "learner", "spectral_worker", "deploy")
PACKAGES = (*RUNTIME, "bench", "tests")

ALLOWED = {
    "protocol": set(),
    "nets": {"protocol"},
    "plumbing": {"protocol"},
    "actors": {"protocol", "nets", "plumbing"},
    "learner": {"protocol", "nets", "plumbing", "actors"},
    "spectral_worker": {"protocol", "nets", "plumbing", "actors"},
    "deploy": {"protocol", "plumbing"},
    "bench": set(RUNTIME),
    "tests": set(RUNTIME),
}


def imported_tops(source: str) -> set[str]:
    """Top-level names of every absolute import in ``source``, at any depth (function bodies too).

    Relative imports stay inside their own package, so they never make an edge."""
    tops = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            tops.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
    return tops


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    """package -> the other first-party packages its modules import."""
    graph = {}
    for package in packages:
        files = [f for f in (root / package).rglob("*.py") if "__pycache__" not in f.parts]
        assert files, f"no modules under {package}/"
        tops = set().union(*(imported_tops(f.read_text()) for f in files))
        graph[package] = tops & set(packages) - {package}
    return graph


@functools.cache
def project_graph() -> dict[str, set[str]]:
    return import_graph()


def describe(graph: dict[str, set[str]]) -> str:
    order = list(graphlib.TopologicalSorter(graph).static_order())
    lines = ["packages (each after what it imports): " + ", ".join(order), "edges (importer -> imported):"]
    lines += [f"  {p} -> {', '.join(sorted(graph[p], key=order.index)) or '(nothing)'}" for p in order]
    return "\n".join(lines)


def test_the_walker_sees_function_level_imports_and_skips_relative_ones(tmp_path):
    for name, body in {"a": "import b.x\ndef f():\n    from c import y\nfrom . import z\n", "b": "", "c": ""}.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(body)
    assert import_graph(tmp_path, ("a", "b", "c")) == {"a": {"b", "c"}, "b": set(), "c": set()}


def test_packages_import_each_other_one_way_only():
    graph = project_graph()
    print("\n" + describe(graph))  # raises graphlib.CycleError, naming the cycle, if there is one
    assert graph["learner"] >= {"actors", "nets", "protocol"}  # the walk saw the edges it should


def test_protocol_imports_no_other_package_of_the_project():
    assert project_graph()["protocol"] == set()


def test_every_edge_is_an_allowed_one():
    graph = project_graph()
    extra = {p: sorted(deps - ALLOWED[p]) for p, deps in graph.items() if deps - ALLOWED[p]}
    assert not extra, f"imports outside the allowed graph: {extra}"


def test_every_package_of_the_project_is_walked():
    found = {p.parent.name for p in ROOT.glob("*/__init__.py")} | {"tests"}
    assert found <= set(PACKAGES), f"packages the import check does not know: {sorted(found - set(PACKAGES))}"
