"""The built-in procedural scenario suite: public API.

``generate_scenario(type, index, seed, suite)`` is a pure function: its numpy Generator is
seeded from ``(seed, crc32(type), index, attempt)`` (never the global RNG; other suites than
``easy`` hash ``"suite/type"`` instead), and a plan the checks reject (collision, off-road,
situation missing) is redrawn with the next ``attempt``. The same seed therefore gives the same
scenarios, and byte-identical files, on every run and with any number of worker processes.

Suites (``SUITES``): ``easy`` is the original generator, kept unchanged so existing results stay
reproducible; ``val14`` is the same 14 types with the calibrated behaviours of
``builtin.calibrated`` (human-like experts, cut-ins, hard braking, jaywalkers, ...);
``interplan`` is the interPlan-style long tail of ``builtin.calibrated.interplan``.
A suite's earlier generator versions that are still reproducible are listed in
``REPRODUCIBLE_VERSIONS`` and selected with ``version=`` (``generate_scenario``,
``generate_suite``, ``write_suite``, ``builtin_suite_dir``; ``resolve_version`` checks one).
"""

from __future__ import annotations

import hashlib
import os
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path as FsPath

import numpy as np

from llm_assist.scenarios.builtin import types as _types
from llm_assist.scenarios.builtin.calibrated import interplan as _interplan
from llm_assist.scenarios.builtin.calibrated import val14 as _val14
from llm_assist.scenarios.builtin.compose import PlanRejected, realise
from llm_assist.world.files import SUFFIX, save_scenario, scenario_files
from llm_assist.world.scenario import Scenario

GENERATOR_VERSION = "builtin-1"
"""Bumped whenever generated scenarios change for the same seed."""

SCENARIO_TYPES: tuple[str, ...] = (
    "starting_left_turn",
    "starting_right_turn",
    "starting_straight_traffic_light_intersection_traversal",
    "stopping_with_lead",
    "high_lateral_acceleration",
    "high_magnitude_speed",
    "low_magnitude_speed",
    "traversing_pickup_dropoff",
    "waiting_for_pedestrian_to_cross",
    "behind_long_vehicle",
    "stationary_in_traffic",
    "near_multiple_vehicles",
    "changing_lane",
    "following_lane_with_lead",
)
"""The 14 scenario types of nuPlan's Val14 split, under their nuPlan names."""

HARD_TYPES: tuple[str, ...] = (
    "hard_cones_intruding_lane",
    "hard_cross_traffic_running_red",
    "hard_lane_end_early_merge",
    "hard_sharp_turn_too_fast",
    "hard_stopped_vehicle_blocking_lane",
    "hard_pedestrian_stepping_out",
)
"""The long-tail set modelled on the LLM-Assist paper's qualitative cases."""

ALL_TYPES: tuple[str, ...] = SCENARIO_TYPES + HARD_TYPES

INTERPLAN_TYPES: tuple[str, ...] = tuple(_interplan.GENERATORS)
"""The interPlan-style long-tail families (suite ``interplan``)."""

SUITES: tuple[str, ...] = ("easy", "val14", "interplan")
"""Built-in suites: the original generator, the Val14-calibrated one, the interPlan long tail."""

DEFAULT_SUITE = "easy"

SUITE_VERSIONS = {"easy": GENERATOR_VERSION, "val14": _val14.VERSIONS[-1], "interplan": "interplan-2"}
"""Generator version per suite (bumped whenever its scenarios change for the same seed)."""

REPRODUCIBLE_VERSIONS: dict[str, tuple[str, ...]] = {
    "easy": (GENERATOR_VERSION,), "val14": _val14.VERSIONS, "interplan": ("interplan-2",)}
"""Every version of each suite that ``generate_scenario(..., version=)`` still produces (the
last one is the current version)."""


def suite_types(suite: str = DEFAULT_SUITE) -> tuple[str, ...]:
    """Every type a suite can generate (``easy``: the Val14 types and the hard set)."""
    _check_suite(suite)
    return {"easy": ALL_TYPES, "val14": SCENARIO_TYPES, "interplan": INTERPLAN_TYPES}[suite]


def _check_suite(suite: str) -> None:
    if suite not in SUITES:
        raise ValueError(f"unknown built-in suite {suite!r}; choose from {', '.join(SUITES)}")


def resolve_version(suite: str, version: str | None = None) -> str:
    """The version of ``suite`` to generate: ``version``, or the current one for ``None``.

    Raises:
        ValueError: Unknown suite, or a version it cannot reproduce (the message lists those
            it can).
    """
    _check_suite(suite)
    known = REPRODUCIBLE_VERSIONS[suite]
    if version is None:
        return SUITE_VERSIONS[suite]
    if version not in known:
        raise ValueError(f"suite {suite!r} cannot reproduce version {version!r}; choose from "
                         f"{', '.join(known)}")
    return version


def suite_generators(suite: str, version: str | None = None) -> Mapping[str, _types.Generator]:
    """The generators of one built-in suite (``easy``, ``val14`` or ``interplan``) by type, at
    ``version`` (default: the current one; see ``REPRODUCIBLE_VERSIONS``)."""
    version = resolve_version(suite, version)
    if suite == "val14":
        return _val14.GENERATORS_BY_VERSION[version]
    if suite == "interplan":
        return _interplan.GENERATORS
    return _types.GENERATORS


MAX_ATTEMPTS = 12
"""Plans drawn per scenario before giving up."""


class GenerationError(RuntimeError):
    """No valid scenario could be drawn (a bug in a generator, not bad luck)."""


def scenario_token(scenario_type: str, seed: int, index: int, suite: str = DEFAULT_SUITE
                   ) -> str:
    """Stable unique token ``f"{type}-{seed}-{index:03d}"`` (other suites than ``easy``:
    prefixed with ``f"{suite}-"``)."""
    token = f"{scenario_type}-{seed}-{index:03d}"
    return token if suite == DEFAULT_SUITE else f"{suite}-{token}"


def _rng(scenario_type: str, index: int, seed: int, attempt: int, suite: str = DEFAULT_SUITE
         ) -> np.random.Generator:
    name = scenario_type if suite == DEFAULT_SUITE else f"{suite}/{scenario_type}"
    key = zlib.crc32(name.encode())
    return np.random.default_rng(np.random.SeedSequence([seed, key, index, attempt]))


def generate_scenario(scenario_type: str, index: int = 0, seed: int = 0,
                      suite: str = DEFAULT_SUITE, version: str | None = None) -> Scenario:
    """Generate one built-in scenario (deterministic in ``(scenario_type, index, seed, suite)``).

    Args:
        scenario_type: One of ``suite_types(suite)``.
        index: Index within the type (any non-negative integer).
        seed: Suite seed.
        suite: One of ``SUITES``.
        version: An earlier version of the suite's generator to reproduce (one of
            ``REPRODUCIBLE_VERSIONS[suite]``; default: the current ``SUITE_VERSIONS[suite]``).
            Tokens do not name the version; ``metadata["generator"]`` does.

    Raises:
        ValueError: Unknown suite, version or type, or negative index / seed.
        GenerationError: Every attempt was rejected.
    """
    version = resolve_version(suite, version)
    generators = suite_generators(suite, version)
    if scenario_type not in generators:
        raise ValueError(f"unknown built-in scenario type {scenario_type!r} in suite {suite!r}; "
                         f"choose from {', '.join(suite_types(suite))}")
    if index < 0 or seed < 0:
        raise ValueError("index and seed must be non-negative")
    gen = generators[scenario_type]
    reasons: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        spec = gen(_rng(scenario_type, index, seed, attempt, suite))
        metadata: dict[str, object] = {
            "seed": seed,
            "index": index,
            "attempt": attempt,
            "generator": version,
            "hard": scenario_type in HARD_TYPES or suite == "interplan",
        }
        if suite != DEFAULT_SUITE:
            metadata["suite"] = suite
        try:
            return realise(spec, token=scenario_token(scenario_type, seed, index, suite),
                           scenario_type=scenario_type, metadata=metadata).scenario
        except PlanRejected as exc:
            reasons.append(str(exc))
    raise GenerationError(
        f"{scenario_type} #{index} (seed {seed}, suite {suite}): no valid plan in "
        f"{MAX_ATTEMPTS} attempts: " + "; ".join(sorted(set(reasons)))
    )


def suite_plan(
    per_type: int = 20, types: Iterable[str] | None = None, hard: bool = True,
    hard_per_type: int | None = None, suite: str = DEFAULT_SUITE,
) -> list[tuple[str, int]]:
    """The ``(type, index)`` pairs a suite holds, in a fixed order (``hard`` and
    ``hard_per_type`` only apply to the ``easy`` suite's hard set)."""
    if per_type < 0:
        raise ValueError("per_type must be >= 0")
    known = suite_types(suite)
    if types is None:
        if suite == DEFAULT_SUITE:
            chosen = list(SCENARIO_TYPES) + (list(HARD_TYPES) if hard else [])
        else:
            chosen = list(known)
    else:
        chosen = list(dict.fromkeys(types))
        unknown = [t for t in chosen if t not in known]
        if unknown:
            raise ValueError(f"unknown scenario type(s) {', '.join(unknown)} in suite {suite!r}; "
                             f"choose from {', '.join(known)}")
    n_hard = per_type if hard_per_type is None else hard_per_type
    return [(t, i) for t in chosen
            for i in range(n_hard if t in HARD_TYPES else per_type)]


def _generate_one(job: tuple[str, int, int, str, str]) -> Scenario:
    return generate_scenario(job[0], job[1], job[2], job[3], job[4])


def _save_one(job: tuple[str, int, int, str, str, str]) -> str:
    scenario = generate_scenario(job[0], job[1], job[2], job[3], job[4])
    return str(save_scenario(scenario, FsPath(job[5]) / f"{scenario.token}{SUFFIX}"))


def generate_suite(
    per_type: int = 20,
    seed: int = 0,
    types: Iterable[str] | None = None,
    hard: bool = True,
    hard_per_type: int | None = None,
    workers: int = 1,
    suite: str = DEFAULT_SUITE,
    version: str | None = None,
) -> list[Scenario]:
    """Generate a suite in memory (ordered by type, then index).

    Args:
        per_type: Scenarios per Val14 type (and per hard type unless ``hard_per_type``).
        seed: Suite seed.
        types: Restrict to these types (default: the 14 Val14 types, plus the hard set if
            ``hard``).
        hard: Include the hard set when ``types`` is None.
        hard_per_type: Scenarios per hard type (default ``per_type``).
        workers: Worker processes (1: in this process).
        suite: One of ``SUITES``.
        version: The suite's generator version (``None``: the current one; see
            ``REPRODUCIBLE_VERSIONS``).
    """
    version = resolve_version(suite, version)
    jobs = [(t, i, seed, suite, version)
            for t, i in suite_plan(per_type, types, hard, hard_per_type, suite)]
    if workers <= 1 or len(jobs) < 2:
        return [_generate_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_generate_one, jobs, chunksize=max(1, len(jobs) // (8 * workers))))


def write_suite(
    out_dir: str | os.PathLike[str],
    per_type: int = 20,
    seed: int = 0,
    types: Iterable[str] | None = None,
    hard: bool = True,
    hard_per_type: int | None = None,
    workers: int = 1,
    suite: str = DEFAULT_SUITE,
    on_written: Callable[[FsPath], None] | None = None,
    version: str | None = None,
) -> list[FsPath]:
    """Generate a suite straight into ``out_dir`` as ``<token>.scn.npz`` files.

    ``on_written`` is called with each file as it is written (in plan order), for progress;
    ``version`` as in ``generate_suite``.
    """
    version = resolve_version(suite, version)
    out = FsPath(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(t, i, seed, suite, version, str(out))
            for t, i in suite_plan(per_type, types, hard, hard_per_type, suite)]
    written: list[FsPath] = []

    def record(path: str) -> None:
        written.append(FsPath(path))
        if on_written is not None:
            on_written(written[-1])

    if workers <= 1 or len(jobs) < 2:
        for j in jobs:
            record(_save_one(j))
        return written
    with ProcessPoolExecutor(max_workers=workers) as pool:
        chunk = max(1, min(8, len(jobs) // (8 * workers)))  # small chunks: steady progress
        for path in pool.map(_save_one, jobs, chunksize=chunk):
            record(path)
    return written


def default_cache_root() -> FsPath:
    """Where ``builtin_suite_dir`` caches suites: ``$LLM_ASSIST_CACHE`` or
    ``~/.cache/llm-assist``."""
    env = os.environ.get("LLM_ASSIST_CACHE")
    return FsPath(env) if env else FsPath.home() / ".cache" / "llm-assist"


def builtin_suite_dir(
    per_type: int = 20,
    seed: int = 0,
    types: Sequence[str] | None = None,
    hard: bool = True,
    hard_per_type: int | None = None,
    workers: int = 1,
    cache_root: str | os.PathLike[str] | None = None,
    suite: str = DEFAULT_SUITE,
    version: str | None = None,
) -> FsPath:
    """A folder holding the requested suite, generated on first use and reused afterwards.

    The folder name encodes the generator version (``version``, default the current one) and
    the arguments; a complete folder is marked by a ``COMPLETE`` file listing the tokens, so an
    interrupted generation is redone.
    """
    plan = suite_plan(per_type, types, hard, hard_per_type, suite)
    version = resolve_version(suite, version)
    key = hashlib.sha1(repr((version, seed, plan)).encode()).hexdigest()[:12]
    root = FsPath(cache_root) if cache_root is not None else default_cache_root()
    folder = root / "builtin" / f"{version}-seed{seed}-n{len(plan)}-{key}"
    marker = folder / "COMPLETE"
    expected = sorted(f"{scenario_token(t, seed, i, suite)}{SUFFIX}" for t, i in plan)
    if marker.exists():
        present = sorted(p.name for p in scenario_files(folder))
        if present == expected:
            return folder
    write_suite(folder, per_type, seed, types, hard, hard_per_type, workers, suite,
                version=version)
    marker.write_text("\n".join(expected) + "\n")
    return folder
