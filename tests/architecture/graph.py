"""Static import and private-name graph of the package (``ast`` only, nothing is imported)."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "llm_assist"
MODULES_ROOT = SRC

LAYERS: dict[str, int] = {
    "core": 0,
    "world": 1,
    "scenarios": 2, "sim": 2, "llm": 2,
    "planners": 3, "metrics": 3,
    "experiments": 4, "viz": 4, "distill": 4,
    "cli": 5,
}
"""Layer of each top-level package: a module may import its own layer and the ones below."""


@dataclass(frozen=True)
class Module:
    """One source file: its dotted name, top-level package and parsed tree."""

    name: str
    package: str
    path: Path
    tree: ast.Module


def modules() -> list[Module]:
    """Every module of the package (the package's own ``__init__`` has package ``""``)."""
    out = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        name = ".".join(["llm_assist", *parts])
        package = parts[0] if parts else ""
        out.append(Module(name, package, path, ast.parse(path.read_text(), str(path))))
    return out


def imports(mod: Module) -> Iterator[tuple[int, str, tuple[str, ...]]]:
    """``(line, imported module, imported names)`` for every import, also inside functions."""
    for node in ast.walk(mod.tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, ()
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module, tuple(a.name for a in node.names)


def top_package(dotted: str) -> str | None:
    """``llm_assist.sim.history`` -> ``sim``; None outside the package."""
    parts = dotted.split(".")
    if parts[0] != "llm_assist":
        return None
    return parts[1] if len(parts) > 1 else ""


SPLIT_PACKAGES = ("planners", "scenarios")
"""Top-level packages whose subpackages (``planners.pdm``, ``planners.assist``, ...) own their
private names separately: LLM-Assist must use PDM's public interface, not its internals."""


def unit(dotted: str) -> str:
    """The owner of a module's private names: its top-level package, or subpackage in
    ``SPLIT_PACKAGES`` (``llm_assist.planners.pdm.kernels.rollout`` -> ``planners.pdm``)."""
    parts = dotted.split(".")[1:]
    if len(parts) >= 3 and parts[0] in SPLIT_PACKAGES:
        return ".".join(parts[:2])
    return parts[0] if parts else ""


def private_names_defined(mods: list[Module]) -> set[str]:
    """``_names`` a set of modules defines: functions, classes, module and ``self`` attributes."""
    names: set[str] = set()
    for mod in mods:
        for node in ast.walk(mod.tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names.add(node.target.id)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def private_accesses(mod: Module) -> Iterator[tuple[int, str]]:
    """``(line, attr)`` of every ``obj._attr`` read where ``obj`` is not ``self`` / ``cls``."""
    for node in ast.walk(mod.tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
            yield node.lineno, node.attr
