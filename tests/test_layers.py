"""Imports point one way (docs/design.md, "Layers"): the pipeline rooms of nerve_cad import no
converters and no CAD kernel; only the CLI and its commands meet converters, and only the
synthetic corpus (nerve_cad/data/synth.py) models parts with cadquery and OCP."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "nerve_cad"

#: Top-level packages the pipeline rooms must not import.
FOREIGN = ("converters", "cadquery", "OCP")
#: Modules (relative to nerve_cad/) allowed some of them, and which.
ALLOWED = {
    "cli.py": {"converters"},  # cli.check_converters (the NERVE_CAD marker)
    "commands": {"converters"},  # commands hand converters' values to the pipeline
    "data/synth.py": {"cadquery", "OCP"},  # the synthetic corpus models parts
}


def _imported_tops(path: Path) -> set[str]:
    """Top-level package names a module imports absolutely, anywhere in its body."""
    tops = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            tops.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
    return tops


def _allowed(rel: Path) -> set[str]:
    key = rel.as_posix()
    return ALLOWED.get(key) or ALLOWED.get(rel.parts[0], set())


def test_pipeline_imports_no_converters_or_cad_kernel():
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 40  # the walk found the rooms
    bad = []
    for path in modules:
        rel = path.relative_to(PACKAGE)
        foreign = (_imported_tops(path) & set(FOREIGN)) - _allowed(rel)
        if foreign:
            bad.append(f"{rel}: {sorted(foreign)}")
    assert not bad, bad


def test_allowed_modules_exist():
    # A moved or renamed module must move its exception here too.
    for rel in ALLOWED:
        assert (PACKAGE / rel).exists(), rel
