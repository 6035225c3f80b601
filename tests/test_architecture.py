"""The declared layer order (docs/architecture.md) holds for every import in the package."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import flatlands

PACKAGE = Path(flatlands.__file__).parent
DOC = Path(__file__).parents[1] / "docs" / "architecture.md"


def declared_order() -> list[str]:
    """The units of the ``layers`` block of docs/architecture.md, bottom first."""
    block = re.search(r"```layers\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert block, f"{DOC} has no ```layers block"
    units: list[str] = []
    for line in block.group(1).splitlines():
        names = line.split("#")[0].split(":")[-1]
        units += [name.strip() for name in names.split(",") if name.strip()]
    return units


def unit_of(module: str) -> str:
    """``flatlands.io.release`` -> ``io``; the package itself is ``flatlands``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "flatlands"


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """``(line, module)`` of every ``flatlands`` import in ``source`` (the text of
    ``module``), at any depth (also inside functions), relative imports resolved."""
    package = module.split(".") if is_package else module.split(".")[:-1]
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            found.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
    return [(line, target) for line, target in found if target.split(".")[0] == "flatlands"]


def violations(modules: dict[str, tuple[str, bool]], order: list[str]) -> list[str]:
    """Imports against ``order``: a unit may import itself and the units before it."""
    rank = {unit: index for index, unit in enumerate(order)}
    wrong = []
    for module, (source, is_package) in sorted(modules.items()):
        unit = unit_of(module)
        for line, target in imported_modules(source, module, is_package):
            if target != "flatlands" and unit_of(target) != unit and (
                    rank[unit_of(target)] >= rank[unit]):
                wrong.append(f"{module}:{line} {unit} -> {unit_of(target)}")
    return wrong


def package_modules() -> dict[str, tuple[str, bool]]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        modules[".".join(parts[:-1] if is_package else parts)] = (
            path.read_text(encoding="utf-8"), is_package)
    return modules


def test_every_unit_is_declared_once() -> None:
    order = declared_order()
    assert len(order) == len(set(order)), "a unit is declared twice"
    present = {unit_of(module) for module in package_modules()}
    assert present - set(order) == set(), "undeclared units: add them to docs/architecture.md"


def test_no_import_points_up_or_sideways() -> None:
    wrong = violations(package_modules(), declared_order())
    assert wrong == [], "imports against docs/architecture.md:\n" + "\n".join(wrong)


def test_the_checker_catches_upward_imports_at_any_depth() -> None:
    order = declared_order()
    modules = {
        "flatlands.metrics": ("import numpy\n\ndef f():\n    from flatlands.report import x\n",
                              False),
        "flatlands.io.release": ("from ..evaluation.runner import evaluate\n", False),
        "flatlands.io": ("from .release import Release\nimport flatlands.methods\n", True),
        "flatlands.methods.base": ("from flatlands.grid import GRID_SIZE\n"
                                   "from . import registry\n", False),
    }
    assert violations(modules, order) == [
        "flatlands.io:2 io -> methods",
        "flatlands.io.release:1 io -> evaluation",
        "flatlands.metrics:4 metrics -> report",
    ]
