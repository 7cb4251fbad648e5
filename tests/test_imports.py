"""The import graph: the benchmark never imports the models, the models use harness's public
API alone, and no two modules import each other, directly or around a loop.

Every import counts, those inside functions too: a lazy import is still a dependency."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("harness", "policies")


def _module(f: Path) -> str:
    parts = list(f.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(f: Path) -> list[tuple[str, int]]:
    """(module named, line) for every import in ``f``, relative ones resolved."""
    me = _module(f).split(".")
    pkg = me if f.name == "__init__.py" else me[:-1]
    out = []
    for node in ast.walk(ast.parse(f.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            for a in node.names:  # a submodule, or a name of the module ``base``
                out.append((f"{base}.{a.name}" if _is_module(f"{base}.{a.name}") else base, node.lineno))
    return out


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_harness_never_imports_policies():
    bad = [(str(f.relative_to(ROOT)), line, name) for f in _files("harness") for name, line in _imports(f)
           if name.split(".")[0] == "policies"]
    assert not bad, bad


def test_only_the_warp_backend_imports_warp():
    """The CPU path never imports Warp: ``harness.warp.sim.load`` is the one place that does."""
    bad = [(str(f.relative_to(ROOT)), line, name) for pkg in PACKAGES for f in _files(pkg)
           for name, line in _imports(f) if name.split(".")[0] in ("warp", "mujoco_warp")
           and f != ROOT / "harness" / "warp" / "sim.py"]
    assert not bad, bad


def test_policies_and_the_example_plugin_use_only_the_public_api():
    bad = [(str(f.relative_to(ROOT)), line, name) for pkg in ("policies", "examples") for f in _files(pkg)
           for name, line in _imports(f)
           if name.split(".")[0] == "harness" and name not in ("harness", "harness.api")
           and not name.startswith("harness.api.")]
    assert not bad, bad


def _closure(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += graph.get(m, ())
    return seen


def test_sampling_and_planning_import_no_training_code():
    graph = _graph()
    training = {"policies.grasp.train", "policies.arm.train", "policies.common.train_loop"}
    for user in ("policies.shipped", "policies.grasp.generate", "policies.arm.plan"):
        reached = _closure(graph, user)
        assert "policies.common.checkpoint" in reached and not reached & training, (user, reached & training)
    assert training <= _closure(graph, "policies.grasp.train") | _closure(graph, "policies.arm.train")


def _graph() -> dict[str, set[str]]:
    files = {_module(f): f for p in PACKAGES for f in _files(p)}
    return {m: {name for name, _ in _imports(f) if name in files and name != m} for m, f in files.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while comp[-1:] != [v]:
                comp.append(stack.pop())
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_loop():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    assert "harness.registry" in graph["harness.cli"] and "policies.common.checkpoint" in graph["policies.shipped"]
    assert _cycles(graph) == []
