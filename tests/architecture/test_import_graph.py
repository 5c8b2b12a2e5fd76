"""Dependencies point one way and packages use each other's public names only.

Layers (see docs/architecture.md): core -> world -> scenarios / sim / llm -> planners / metrics
-> experiments / viz -> cli. A module may import its own layer and the layers below, never a
higher one (also not lazily inside a function); two packages of one layer may not import each
other both ways; and no package imports or reads another package's ``_private`` names.
"""

from __future__ import annotations

from tests.architecture.graph import (
    LAYERS,
    Module,
    imports,
    modules,
    private_accesses,
    private_names_defined,
    top_package,
    unit,
)

MODULES = modules()

KNOWN_PRIVATE_ACCESS: frozenset[tuple[str, str]] = frozenset()
"""``(module, attribute)`` pairs still to be removed (none left)."""


def _layer(mod: Module) -> int:
    assert mod.package in LAYERS or mod.name == "llm_assist", f"{mod.name}: add it to LAYERS"
    return LAYERS.get(mod.package, 0)


def test_every_package_has_a_layer() -> None:
    assert {m.package for m in MODULES if m.package} <= set(LAYERS)


def test_no_import_from_a_lower_layer_into_a_higher_one() -> None:
    bad = []
    for mod in MODULES:
        for line, target, _ in imports(mod):
            pkg = top_package(target)
            if pkg and pkg != mod.package and LAYERS.get(pkg, 0) > _layer(mod):
                bad.append(f"{mod.name}:{line} imports {target}")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_two_packages_of_a_layer_import_each_other() -> None:
    edges = {(mod.package, top_package(t)) for mod in MODULES for _, t, _ in imports(mod)}
    mutual = sorted({tuple(sorted((a, b))) for a, b in edges
                     if a and b and a != b and (b, a) in edges})
    assert not mutual, f"package cycles: {mutual}"


def test_no_private_names_of_another_package() -> None:
    owned: dict[str, list[Module]] = {}
    for mod in MODULES:
        owned.setdefault(unit(mod.name), []).append(mod)
    defined = {u: private_names_defined(ms) for u, ms in owned.items()}
    everywhere = set().union(*defined.values())
    bad = []
    for mod in MODULES:
        own = defined[unit(mod.name)]
        for line, target, names in imports(mod):
            if target.startswith("llm_assist") and unit(target + ".x") != unit(mod.name):
                bad += [f"{mod.name}:{line} imports {target}.{n}" for n in names
                        if n.startswith("_") and not n.startswith("__")]
        for line, attr in private_accesses(mod):
            if (attr in everywhere and attr not in own
                    and (mod.name, attr) not in KNOWN_PRIVATE_ACCESS):
                bad.append(f"{mod.name}:{line} reads .{attr}")
    assert not bad, "private names used across packages:\n" + "\n".join(bad)
