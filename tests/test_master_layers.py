"""The master's procedure stands on its context, not on the master (issue 9: the master's import cycle)."""

from __future__ import annotations

import ast
from pathlib import Path

import toecan.master

MASTER = Path(toecan.master.__file__).resolve().parent


def _tree(module: str) -> ast.Module:
    return ast.parse((MASTER / f"{module}.py").read_text(encoding="utf-8"))


def _imports(tree: ast.Module) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_neither_the_procedure_nor_its_context_imports_the_master() -> None:
    for module in ("procedure", "context"):
        imports = _imports(_tree(module))
        assert not {".core", "toecan.master.core", "toecan.master"} & imports, (module, sorted(imports))


def test_the_procedure_touches_no_private_attribute_of_another_object() -> None:
    foreign = []
    for node in ast.walk(_tree("procedure")):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            own = isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
            if not own:
                foreign.append(f"line {node.lineno}: {ast.unparse(node)}")
    assert foreign == []
