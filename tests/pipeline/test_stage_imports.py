"""The stages import in pipeline order only (capture → estimation → database → synthesis → robot).

Every module's imports are read from its source (ast), the ones inside functions included, and
checked against the rule (README, docs/conventions.md): a stage imports itself and the stages
before it; no stage imports datasets, the generator, which may import every stage; the shared
modules in ``synergrasp/`` import no stage; the edges (the command line, benchmarks, experiments,
the demo, ``generate``, rerun recordings) may import anything, and nothing but an edge imports them.
"""

import ast
import importlib.util
from pathlib import Path

ORDER = ["capture", "estimation", "database", "synthesis", "robot"]
STAGES = ORDER + ["datasets"]
EDGES = ["__main__", "bench", "cli", "demo", "experiments", "generate", "viz"]


def _package_dir(name: str) -> Path:
    return Path(importlib.util.find_spec(name).submodule_search_locations[0])


def _modules() -> dict[str, Path]:
    """Every module of the project by dotted name: synergrasp's own folder, then each stage's."""
    out = {}
    for package in ["synergrasp"] + [f"synergrasp.{s}" for s in STAGES]:
        root = _package_dir(package)
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package] + parts)] = path
    return out


def _imports(name: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) of every import in the file, at any depth; relative ones resolved."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.append((".".join(base + ([node.module] if node.module else [])), node.lineno))
            else:
                found.append((node.module, node.lineno))
    return [(m, line) for m, line in found if m == "synergrasp" or m.startswith("synergrasp.")]


def _kind(module: str) -> tuple[str, str]:
    """('stage', name), ('edge', name) or ('shared', name) of a synergrasp module."""
    parts = module.split(".")
    if len(parts) < 2:
        return "shared", "synergrasp"
    if parts[1] in STAGES:
        return "stage", parts[1]
    if parts[1] in EDGES:
        return "edge", parts[1]
    return "shared", parts[1]


def _violation(importer: str, imported: str) -> str | None:
    kind, name = _kind(importer)
    target_kind, target = _kind(imported)
    if kind == "edge":
        return None
    if target_kind == "edge":
        return "imports an edge (command line, bench, experiments, demo, generate, viz)"
    if target_kind != "stage":
        return None
    if kind == "shared":
        return "a shared module imports a stage"
    if name == "datasets":
        return None
    if target == "datasets":
        return "a stage imports datasets (the generator)"
    if ORDER.index(target) > ORDER.index(name):
        return f"{name} imports a later stage"
    return None


def test_the_checker_knows_the_rule(tmp_path):
    assert _violation("synergrasp.database.pca", "synergrasp.synthesis.objects") == "database imports a later stage"
    assert _violation("synergrasp.robot.execute", "synergrasp.synthesis.plan") is None
    assert _violation("synergrasp.estimation.tracker", "synergrasp.datasets.grasptypes") == "a stage imports datasets (the generator)"
    assert _violation("synergrasp.datasets.generator", "synergrasp.robot.mjcf") is None
    assert _violation("synergrasp.hardware", "synergrasp.synthesis.objects") == "a shared module imports a stage"
    assert _violation("synergrasp.robot_hand.model", "synergrasp.hardware") is None
    assert _violation("synergrasp.cli.robot", "synergrasp.robot.execute") is None
    assert _violation("synergrasp.database.ingest", "synergrasp.bench.ingest") is not None
    probe = tmp_path / "pca.py"
    probe.write_text("import numpy\n\n\ndef f():\n    from ..synthesis import objects\n")
    assert _imports("synergrasp.database.pca", probe) == [("synergrasp.synthesis", 5)]


def test_the_stages_import_in_pipeline_order_only():
    modules = _modules()
    assert {"synergrasp.capture.session", "synergrasp.robot.execute", "synergrasp.hardware",
            "synergrasp.datasets.generator"} <= set(modules)
    bad = [f"{name}:{line} imports {imported}: {why}"
           for name, path in modules.items() for imported, line in _imports(name, path)
           if (why := _violation(name, imported))]
    assert not bad, "\n".join(bad)
