"""The dependency rule of README's "Architecture" section, checked on the ast import graph.

Every ``import`` and ``from ... import`` counts, those inside functions included. The stages
of probe form layers: a module may import its own stage and the stages the rule lists for it;
``models`` imports nothing of probe, and ``viz`` only ``probe.core``. The graph has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("probe", "models", "viz")

# stage -> the other stages it may import (its own stage is always allowed)
BELOW = {
    "probe.core": set(),
    "probe.stats": {"probe.core"},
    "probe.config": {"probe.core"},
    "probe.envs": {"probe.core", "probe.config"},
    "probe.data": {"probe.core", "probe.config", "probe.envs"},
    "models": set(),
    "probe.training": {"probe.core", "probe.config", "probe.envs", "probe.data", "models"},
}
BELOW["probe.analysis"] = BELOW["probe.training"] | {"probe.training", "probe.stats", "viz"}
BELOW["probe.evaluation"] = BELOW["probe.analysis"]
BELOW["probe.experiments"] = BELOW["probe.analysis"] | {"probe.analysis", "probe.evaluation"}
BELOW["probe.cli"] = BELOW["probe.experiments"] | {"probe.experiments"}
BELOW["probe"] = {"probe.cli"}  # probe/__init__.py and probe/__main__.py
BELOW["viz"] = {"probe.core"}
MAX_TOP_LEVEL = 3  # modules directly in probe/
MAX_PER_PACKAGE = 12


def modules() -> dict[str, Path]:
    """Every module of the three packages by dotted name (a package by its own name)."""
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _resolve(name: str, known: dict) -> str | None:
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports, anywhere in its body."""
    known = modules()
    graph: dict[str, set[str]] = {}
    for name, path in known.items():
        edges = graph.setdefault(name, set())
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                # ``from pkg import mod`` imports pkg.mod; ``from pkg import name`` imports pkg
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
            else:
                continue
            for target in targets:
                found = _resolve(target, known)
                if found and found != name:
                    edges.add(found)
    return graph


def stage(module: str) -> str:
    """The stage a module belongs to: ``probe.<stage>``, or the package for models and viz."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "probe" and len(parts) > 1 and parts[1] in _STAGES else parts[0]


_STAGES = {key.split(".")[1] for key in BELOW if key.startswith("probe.")}


def test_every_stage_is_in_the_rule():
    for name in modules():
        assert stage(name) in BELOW, f"{name} is in no stage of the dependency rule"


def test_no_import_against_the_dependency_rule():
    bad = []
    for module, targets in import_graph().items():
        own = stage(module)
        for target in targets:
            if target == "probe" and module.startswith("probe."):
                continue  # the package root (its version and location), which imports nothing
            other = stage(target)
            if other != own and other not in BELOW[own]:
                bad.append(f"{module} -> {target}")
    assert not bad, "imports against the rule:\n" + "\n".join(sorted(bad))


def test_models_import_nothing_of_probe_and_viz_only_probe_core():
    graph = import_graph()
    for module, targets in graph.items():
        if module.startswith("models"):
            assert not any(t.startswith(("probe", "viz")) for t in targets), (module, targets)
        if module.startswith("viz"):
            assert all(t.startswith(("viz", "probe.core")) for t in targets), (module, targets)


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(path[path.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_package_root_imports_nothing():
    assert not import_graph()["probe"]


def test_the_folders_show_the_stages():
    top = [p for p in (ROOT / "probe").glob("*.py")]
    assert len(top) <= MAX_TOP_LEVEL, sorted(p.name for p in top)
    for folder in [p for p in (ROOT / "probe").rglob("*") if p.is_dir() and (p / "__init__.py").exists()]:
        own = [p for p in folder.glob("*.py") if p.name != "__init__.py"]
        assert len(own) <= MAX_PER_PACKAGE, f"{folder.relative_to(ROOT)} holds {len(own)} modules"
