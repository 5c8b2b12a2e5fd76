"""One definition each: angle wrapping, box corners, IDM acceleration and the JSON encoding of
non-finite numbers.

The numba kernels (``planners/pdm/kernels``, ``sim/agents/idm_kernel``) are exempt: compiled
code cannot call the numpy helpers, so they restate the formulas next to a compiled-vs-numpy
test.
"""

from __future__ import annotations

import ast
import re

from tests.architecture.graph import MODULES_ROOT, modules

EXEMPT = ("llm_assist.planners.pdm.kernels", "llm_assist.sim.agents.idm_kernel")
MODULES = [m for m in modules() if not m.name.startswith(EXEMPT)]

ANGLE_WRAP = re.compile(r"arctan2\(\s*np\.sin|atan2\(\s*math\.sin|%\s*_?TWO_PI|"
                        r"np\.mod\([^,]*\+\s*(np|math)\.pi")


def _code_lines(mod_path: str, text: str) -> list[tuple[int, str]]:
    tree = ast.parse(text)
    doc_lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, str):
            doc_lines.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    return [(n, line) for n, line in enumerate(text.splitlines(), 1)
            if n not in doc_lines and not line.lstrip().startswith("#")]


def test_angle_wrapping_lives_in_core_geometry() -> None:
    bad = [f"{m.name}:{n}" for m in MODULES if m.name != "llm_assist.core.geometry"
           for n, line in _code_lines(str(m.path), m.path.read_text()) if ANGLE_WRAP.search(line)]
    assert not bad, f"use core.geometry.wrap_angle / principal_angle: {bad}"


IDM_DESIRED_GAP = re.compile(r"\(\s*2(\.0)?\s*\*\s*(np|math)\.sqrt\(|sqrt_ab|root_ab")


def test_idm_acceleration_lives_in_core_idm() -> None:
    bad = [f"{m.name}:{n}" for m in MODULES if m.name != "llm_assist.core.idm"
           for n, line in _code_lines(str(m.path), m.path.read_text())
           if IDM_DESIRED_GAP.search(line)]
    assert not bad, f"use core.idm (idm_acceleration / idm_interaction_term): {bad}"


def test_box_corners_live_in_core_geometry() -> None:
    bad = []
    for m in MODULES:
        if m.name == "llm_assist.core.geometry":
            continue
        for node in ast.walk(m.tree):
            if isinstance(node, ast.FunctionDef) and (node.name.endswith("corners")
                                                      or "corners_from" in node.name):
                trig = {n.attr for n in ast.walk(node)
                        if isinstance(n, ast.Attribute) and n.attr in ("cos", "sin")}
                calls_core = any(isinstance(n, ast.Name) and n.id == "box_corners"
                                 for n in ast.walk(node))
                if trig and not calls_core:
                    bad.append(f"{m.name}:{node.lineno} {node.name}")
    assert not bad, f"compute box corners with core.geometry.box_corners: {bad}"


def test_non_finite_json_numbers_are_encoded_in_one_place() -> None:
    bad = []
    for m in MODULES:
        if m.name == "llm_assist.core.jsonio":
            continue
        for n, line in _code_lines(str(m.path), m.path.read_text()):
            if re.search(r"""(?<!float\()["'](-inf|nan|inf)["']""", line) or re.search(
                    r"isfinite\([^)]*\)\s*else\s*str\(", line):
                bad.append(f"{m.name}:{n}: {line.strip()}")
    assert not bad, f"use core.jsonio (json_number / to_json_data / finite_or_none): {bad}"


def test_the_helpers_exist_once() -> None:
    defs: dict[str, list[str]] = {}
    for m in MODULES:
        for node in ast.walk(m.tree):
            if isinstance(node, ast.FunctionDef) and node.name in (
                    "wrap_angle", "principal_angle", "box_corners", "json_number",
                    "finite_or_none", "safe_file_name", "to_json_data", "idm_acceleration",
                    "idm_desired_gap", "check_range"):
                defs.setdefault(node.name, []).append(m.name)
    assert all(len(v) == 1 for v in defs.values()), defs
    assert MODULES_ROOT.is_dir()


def test_no_docstring_cites_a_spec_outside_the_repository() -> None:
    """``spec §N`` pointed at files that are not part of the repository: explain in place, name
    the reference source file, or point at ``docs/``. (Issue 14 removes the last two in
    ``sim/agents/idm.py``, which it owns.)"""
    allowed = {"llm_assist.sim.agents.idm": 2}
    found = {m.name: len(re.findall(r"§\s*\d", m.path.read_text())) for m in modules()}
    bad = {k: v for k, v in found.items() if v > allowed.get(k, 0)}
    assert not bad, bad
