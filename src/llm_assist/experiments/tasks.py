"""Tasks: one scenario with one planner in one mode and seed — the unit the runners distribute.

A task is small and picklable: it names its scenario by file path (plus the file's digest), so
a worker (a local process or a Ray node) loads only what it runs. Its id is a content address:
the planner's identity (name, parameters, LLM if it uses one), the mode, the scenario file's
digest and the seed. The same experiment therefore always yields the same ids, which is what
makes resuming exact.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import zipfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from llm_assist.core.digest import file_sha256
from llm_assist.experiments.config import (
    ConfigError,
    ExperimentConfig,
    Mode,
    PlannerSpec,
    ScenarioSetSpec,
    canonical_json,
)

__all__ = [
    "ScenarioRef",
    "Task",
    "expand_tasks",
    "file_digest",
    "read_scenario_header",
    "resolve_scenario_set",
    "scenario_generator",
    "suite_versions",
]

@dataclass(frozen=True, slots=True)
class ScenarioRef:
    """A scenario on disk.

    Attributes:
        set_name: Name of the scenario set it belongs to.
        token: Scenario token.
        scenario_type: Scenario type.
        path: Absolute path of its ``*.scn.npz`` file.
        digest: sha256 (16 hex digits) of the file's bytes.
    """

    set_name: str
    token: str
    scenario_type: str
    path: str
    digest: str


@dataclass(frozen=True, slots=True)
class Task:
    """One unit of work.

    Attributes:
        experiment: Experiment name.
        planner: The planner spec.
        mode: ``nonreactive`` or ``reactive``.
        scenario: The scenario.
        seed: Run seed; ``None`` for deterministic planners.
        llm: The LLM config (an :class:`llm_assist.llm.LLMConfig`) the planner gets, or ``None``.
        timeout_s: Wall-clock limit [s].
        history_path: Where to save the simulation history (``None``: not saved).
        log_path: Where to write the JSONL log of LLM calls (``None``: not written).
    """

    experiment: str
    planner: PlannerSpec
    mode: Mode
    scenario: ScenarioRef
    seed: int | None
    llm: Any = None
    timeout_s: float = 1800.0
    history_path: str | None = None
    log_path: str | None = None

    @property
    def task_id(self) -> str:
        """Content id (24 hex digits)."""
        return task_id(self.planner, self.mode, self.scenario, self.seed, self.llm)

    def describe(self) -> str:
        """Short human-readable name."""
        seed = "" if self.seed is None else f" seed={self.seed}"
        return f"{self.planner.label} {self.mode} {self.scenario.token}{seed}"


def uses_llm(planner: PlannerSpec) -> bool:
    """Whether the planner's results depend on the LLM backend: the registry says it queries
    one, its spec names an LLM preset, or it declares nothing (a plugin or import path: the
    safe assumption keys its results by the backend)."""
    from llm_assist.planners.registry import planner_needs

    needs = planner_needs(planner.name)
    return planner.llm is not None or needs is None or needs.llm


def llm_identity(llm: Any) -> dict[str, Any] | None:
    """The fields of an ``LLMConfig`` that change replies (not caches, threads or retries)."""
    if llm is None:
        return None
    keep = ("backend", "model", "model_path", "base_url", "server_kind", "n_ctx")
    return {k: getattr(llm, k, None) for k in keep}


def task_id(planner: PlannerSpec, mode: str, scenario: ScenarioRef, seed: int | None,
            llm: Any) -> str:
    """The content id of a task."""
    payload = {
        "planner": planner.identity(),
        "mode": mode,
        "scenario": scenario.digest,
        "token": scenario.token,
        "seed": seed,
        "llm": llm_identity(llm) if uses_llm(planner) else None,
    }
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()[:24]


# ------------------------------------------------------------------------------------ scenarios
def file_digest(path: str | Path) -> str:
    """sha256 (16 hex digits) of a file's bytes."""
    return file_sha256(path)[:16]


def _header(path: str | Path) -> dict[str, Any]:
    import json

    try:
        with zipfile.ZipFile(path) as zf:
            header = json.loads(zf.read("scenario.json"))
        if not isinstance(header, dict):
            raise ValueError("scenario.json is not an object")
        return header
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise ConfigError(f"{path}: not a readable scenario file ({exc})") from None


def read_scenario_header(path: str | Path) -> tuple[str, str]:
    """``(token, scenario_type)`` from a scenario file's header, without loading its arrays.

    Raises:
        ConfigError: The file is not a readable scenario file.
    """
    header = _header(path)
    try:
        return str(header["token"]), str(header["scenario_type"])
    except KeyError as exc:
        raise ConfigError(f"{path}: not a readable scenario file ({exc})") from None


def scenario_generator(path: str | Path) -> str | None:
    """The generator version a built-in scenario file names (``metadata["generator"]``), or
    ``None`` for a file that is missing, unreadable or names none."""
    try:
        generator = _header(path).get("metadata", {}).get("generator")
    except (ConfigError, AttributeError):
        return None
    return generator if isinstance(generator, str) else None


def suite_versions(config: ExperimentConfig) -> dict[str, str]:
    """The generator version of each built-in scenario set, by set name (folder sets have none).

    Raises:
        ConfigError: A version the set's suite cannot reproduce.
    """
    from llm_assist.experiments import adapters

    return {s.name: adapters.builtin_version(s) for s in config.scenarios if s.kind == "builtin"}


T = TypeVar("T")
_SUITE_PER_TYPE = 20  # the built-in suite's scenarios per type when a set does not say


def spread_over_types(items: Sequence[T], kind: Callable[[T], str], limit: int | None
                      ) -> list[T]:
    """At most ``limit`` items taken round-robin over their kinds (scenario types), kinds in
    first-seen order: a limit of 5 samples five types rather than five scenarios of the first."""
    if limit is None or limit >= len(items):
        return list(items)
    by_kind: dict[str, list[T]] = {}
    for item in items:
        by_kind.setdefault(kind(item), []).append(item)
    rounds = itertools.zip_longest(*by_kind.values())
    return [x for row in rounds for x in row if x is not None][:limit]


def resolve_scenario_set(spec: ScenarioSetSpec, cache_dir: str | Path | None = None
                         ) -> list[ScenarioRef]:
    """The scenario files of a set, filtered and sorted by (type, token).

    Built-in sets are generated once into the suite cache (see ``adapters``) and then read
    like any folder.

    Raises:
        ConfigError: A missing folder, no matching scenarios, or unknown built-in types.
    """
    from llm_assist.experiments import adapters
    from llm_assist.world.files import scenario_files

    if spec.kind == "builtin":
        built = spec
        if spec.limit is not None:  # build only about what runs: the first types, few each
            types = adapters.builtin_types(spec)[:spec.limit]
            per_type = -(-spec.limit // len(types))
            cap = spec.per_type if spec.per_type is not None else _SUITE_PER_TYPE
            built = dataclasses.replace(spec, types=tuple(types), per_type=min(per_type, cap))
        files = adapters.builtin_scenario_files(built, cache_dir)
    else:
        assert spec.path is not None
        if not Path(spec.path).exists():
            raise ConfigError(f"scenario set {spec.name!r}: {spec.path} does not exist")
        files = scenario_files(spec.path)
    refs = []
    for f in files:
        token, stype = read_scenario_header(f)
        if spec.types and stype not in spec.types:
            continue
        refs.append(ScenarioRef(spec.name, token, stype, str(Path(f).resolve()), file_digest(f)))
    refs.sort(key=lambda r: (r.scenario_type, r.token))
    files_of: dict[str, list[str]] = {}
    for r in refs:
        files_of.setdefault(r.token, []).append(r.path)
    dup = {t: fs for t, fs in files_of.items() if len(fs) > 1}
    if dup:
        detail = "; ".join(f"{t!r} in {', '.join(fs)}" for t, fs in sorted(dup.items())[:5])
        raise ConfigError(f"scenario set {spec.name!r}: files share scenario tokens: {detail}")
    if spec.kind == "folder" and spec.per_type is not None:
        seen: dict[str, int] = {}
        kept = []
        for r in refs:
            seen[r.scenario_type] = seen.get(r.scenario_type, 0) + 1
            if seen[r.scenario_type] <= spec.per_type:
                kept.append(r)
        refs = kept
    refs = spread_over_types(refs, lambda r: r.scenario_type, spec.limit)
    if not refs:
        what = f" of types {list(spec.types)}" if spec.types else ""
        raise ConfigError(f"scenario set {spec.name!r}: no scenarios{what}")
    return refs


def expand_tasks(config: ExperimentConfig, scenarios: Iterable[ScenarioRef], *,
                 llm_configs: dict[str | None, Any] | None = None,
                 history_dir: str | Path | None = None,
                 log_dir: str | Path | None = None) -> list[Task]:
    """Every task of an experiment, in a stable order: scenario, mode, planner, seed.

    Scenario-major order keeps the planners of a scenario together, so a partial run already
    holds complete paired comparisons and the ETA mixes slow and fast planners.

    Args:
        config: The experiment.
        scenarios: The resolved scenarios of all its sets.
        llm_configs: LLM config per planner ``llm`` preset (``None`` key: the experiment's).
        history_dir: Folder for histories (when ``config.save_histories``).
        log_dir: Folder for the per-task JSONL logs.
    """
    refs = list(scenarios)
    llm_configs = llm_configs or {}
    tasks = []
    for ref in refs:
        for mode in config.modes:
            for planner in config.planners:
                llm = llm_configs.get(planner.llm) if uses_llm(planner) else None
                seeds: tuple[int | None, ...] = config.seeds if planner.is_seeded else (None,)
                for seed in seeds:
                    t = Task(config.name, planner, mode, ref, seed, llm, config.timeout_s)
                    tid = t.task_id
                    hist = (str(Path(history_dir) / f"{tid}.hist.npz")
                            if history_dir is not None and config.save_histories else None)
                    log = str(Path(log_dir) / f"{tid}.jsonl") if log_dir is not None else None
                    tasks.append(Task(config.name, planner, mode, ref, seed, llm,
                                      config.timeout_s, hist, log))
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise ConfigError("two planners have the same identity (name, params, llm); "
                          "they would produce identical rows")
    return tasks
