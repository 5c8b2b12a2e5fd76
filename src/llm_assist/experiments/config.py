"""Experiment configuration: planners x modes x scenario sets x seeds, as validated frozen records.

An :class:`ExperimentConfig` says *what* to run (its identity: planners, modes, scenario sets,
seeds, LLM backend) and *how* (workers, backend, timeout). Only the identity enters the results
store's fingerprint, so the same experiment can be resumed with more workers or on Ray.

Files are a thin layer over the records: :func:`load_config` reads TOML (or YAML when PyYAML is
installed), every unknown key is an error naming its place, and ``base = "<preset>"`` starts
from a named preset (:mod:`llm_assist.experiments.presets`) and overrides its fields::

    name = "par-vs-pdm"
    modes = ["nonreactive"]
    seeds = [0, 1, 2]

    [llm]
    preset = "scripted"

    [[planners]]
    name = "pdm_closed"
    label = "PDM-Closed"

    [[planners]]
    name = "llm_assist_par"
    label = "PAR"
    params = { max_queries = 4 }

    [[scenarios]]
    kind = "builtin"
    per_type = 5
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeAlias, cast

from llm_assist.core.jsonio import canonical_json, dumps, strict_json_data, to_json_data

__all__ = [
    "BACKENDS",
    "MODES",
    "ConfigError",
    "ExperimentConfig",
    "LLMSpec",
    "Mode",
    "PlannerSpec",
    "ScenarioSetSpec",
    "TableSpec",
    "canonical_json",
    "config_from_dict",
    "load_config",
]

Mode: TypeAlias = Literal["nonreactive", "reactive"]
MODES: tuple[Mode, ...] = ("nonreactive", "reactive")
Backend: TypeAlias = Literal["local", "ray"]
BACKENDS: tuple[Backend, ...] = ("local", "ray")
Subset: TypeAlias = Literal["default", "hard", "all"]
SUBSETS: tuple[Subset, ...] = ("default", "hard", "all")
BUILTIN_SUITES: tuple[str, ...] = ("easy", "val14", "interplan")
"""The built-in suites (``scenarios.builtin.suite.SUITES``; repeated here so configs validate
without importing the generators)."""

class ConfigError(ValueError):
    """An invalid experiment configuration; the message names the offending field."""


def _json_safe(value: Any, where: str) -> Any:
    """A deep copy of ``value`` with tuples as lists; rejects what JSON cannot hold exactly."""
    try:
        return strict_json_data(value, where)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


# ------------------------------------------------------------------------------------ records
@dataclass(frozen=True, slots=True)
class PlannerSpec:
    """One planner of an experiment.

    Attributes:
        name: Registry name (``pdm_closed``, ``llm_assist_par``, ...) or an import path
            ``package.module:factory`` for a planner of your own.
        label: Row label in tables and results (unique per experiment); default: the name.
        params: Keyword arguments for the planner factory (JSON values only).
        llm: LLM preset for this planner only (the architecture ablation); ``None``: the
            experiment's LLM.
        seeded: Whether results depend on the run seed; ``None``: what the planner registry
            says (:class:`~llm_assist.planners.registry.PlannerNeeds`: the rule-based
            baselines and PDM-Closed run once per scenario, the LLM-Assist planners once per
            seed); a planner that declares nothing (a plugin, an import path) runs once per
            seed, and gets the seed as a ``seed`` keyword only when this is ``true``.
    """

    name: str
    label: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)
    llm: str | None = None
    seeded: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError("planners[].name must be a non-empty string")
        if not isinstance(self.params, Mapping):
            raise ConfigError(f"planner {self.name!r}: params must be a table/mapping")
        object.__setattr__(self, "params", _json_safe(dict(self.params), f"{self.name}.params"))
        if not self.label:
            object.__setattr__(self, "label", self.name)
        if self.llm is not None and (not isinstance(self.llm, str) or not self.llm):
            raise ConfigError(f"planner {self.label!r}: llm must be an LLM preset name")

    @property
    def is_seeded(self) -> bool:
        """Whether the planner runs once per seed."""
        if self.seeded is not None:
            return self.seeded
        from llm_assist.planners.registry import planner_needs

        needs = planner_needs(self.name)
        return needs is None or needs.seeded

    def identity(self) -> dict[str, Any]:
        """What makes two planner specs produce the same results (not the label)."""
        return {"name": self.name, "params": self.params, "llm": self.llm}


@dataclass(frozen=True, slots=True)
class ScenarioSetSpec:
    """A set of scenarios: (a subset of) the built-in suite, or a folder of scenario files.

    Attributes:
        kind: ``"builtin"`` (generated on the fly, cached) or ``"folder"``.
        name: Id of the set in results; default ``builtin`` / the folder's name.
        path: Folder (or single file) of ``*.scn.npz`` scenario files (``kind="folder"``); in
            a config file, relative to the file.
        types: Keep only these scenario types (empty: all).
        per_type: Built-in: scenarios per type (``None``: the suite's default); folder: keep the
            first ``per_type`` scenarios of each type (by token).
        subset: Built-in: ``"default"`` (the standard types), ``"hard"`` (the long-tail set) or
            ``"all"``.
        seed: Built-in: generator seed.
        limit: Keep at most this many scenarios in total (after the other filters).
        suite: Built-in: ``easy`` (the original generator), ``val14`` (calibrated to nuPlan's
            Val14) or ``interplan`` (the interPlan-style long tail; ``subset`` does not apply).
        suite_version: Built-in: the suite's generator version to reproduce, one of
            ``scenarios.builtin.suite.REPRODUCIBLE_VERSIONS[suite]`` (checked with the types,
            by ``validate_experiment``); ``None``: the current version. A results folder
            records the version of each built-in set and refuses to resume with another.
    """

    kind: Literal["builtin", "folder"] = "builtin"
    name: str = ""
    path: str | None = None
    types: tuple[str, ...] = ()
    per_type: int | None = None
    subset: Subset = "default"
    seed: int = 0
    limit: int | None = None
    suite: str = "easy"
    suite_version: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("builtin", "folder"):
            raise ConfigError(f"scenarios[].kind must be 'builtin' or 'folder', got {self.kind!r}")
        if self.kind == "folder":
            if not self.path:
                raise ConfigError("scenarios[]: kind='folder' needs a path")
            object.__setattr__(self, "path", str(Path(self.path).expanduser().resolve()))
        elif self.path is not None:
            raise ConfigError("scenarios[]: path only applies to kind='folder'")
        if isinstance(self.types, str) or not all(isinstance(t, str) for t in self.types):
            raise ConfigError("scenarios[].types must be a list of type names")
        object.__setattr__(self, "types", tuple(self.types))
        if self.subset not in SUBSETS:
            raise ConfigError(f"scenarios[].subset must be one of {SUBSETS}, got {self.subset!r}")
        for key in ("per_type", "limit"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ConfigError(f"scenarios[].{key} must be a positive integer, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ConfigError("scenarios[].seed must be an integer")
        if self.suite not in BUILTIN_SUITES:
            raise ConfigError(f"scenarios[].suite must be one of {BUILTIN_SUITES}, "
                              f"got {self.suite!r}")
        if self.suite != "easy" and self.kind != "builtin":
            raise ConfigError("scenarios[]: suite only applies to kind='builtin'")
        if self.suite_version is not None:
            if not isinstance(self.suite_version, str) or not self.suite_version:
                raise ConfigError("scenarios[].suite_version must be a version name such as "
                                  f"'val14-3', got {self.suite_version!r}")
            if self.kind != "builtin":
                raise ConfigError("scenarios[]: suite_version only applies to kind='builtin'")
        if not self.name:
            default = "builtin" if self.kind == "builtin" else Path(str(self.path)).name
            if self.kind == "builtin" and self.suite != "easy":
                default = f"builtin-{self.suite}"
            if self.kind == "builtin" and self.subset != "default":
                default = f"{default}-{self.subset}"
            object.__setattr__(self, "name", default)

    def identity(self) -> dict[str, Any]:
        """The fields that select scenarios (everything; the name labels results). The
        ``easy`` suite is left out, so results stored before suites existed keep their ids;
        so is ``suite_version``: the results folder records the version a set resolves to and
        checks it on resume (``ResultsStore``), so a folder made before the suite's upgrade
        resumes by pinning the version it was made with, under the same fingerprint."""
        out = {k: (list(v) if isinstance(v, tuple) else v)
               for k, v in dataclasses.asdict(self).items()}
        del out["suite_version"]
        if out["suite"] == "easy":
            del out["suite"]
        return out


@dataclass(frozen=True, slots=True)
class LLMSpec:
    """Which LLM backend the LLM planners use (an :class:`llm_assist.llm.LLMConfig` preset).

    Attributes:
        preset: ``embedded`` (SmolLM2 in-process), ``scripted``, ``openai``, ``vllm``, ...
        overrides: ``LLMConfig`` fields to change (``model``, ``base_url``, ...).
        cache_mode: Record/replay cache mode: ``record``, ``replay`` or ``off``.
        cache_path: SQLite file of the cache; ``None``: ``llm_cache.sqlite`` in the results
            folder. Shared by every worker (and every Ray node, when on a shared file system).
    """

    preset: str = "embedded"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    cache_mode: Literal["record", "replay", "off"] = "record"
    cache_path: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.preset, str) or not self.preset:
            raise ConfigError("llm.preset must be a preset name")
        object.__setattr__(self, "overrides", _json_safe(dict(self.overrides), "llm.overrides"))
        for k in ("cache_mode", "cache_path"):
            if k in self.overrides:
                raise ConfigError(f"llm.overrides: set {k} as llm.{k}")
        if self.cache_mode not in ("record", "replay", "off"):
            raise ConfigError(f"llm.cache_mode must be record, replay or off, got {self.cache_mode!r}")
        if self.cache_path is not None:
            object.__setattr__(self, "cache_path", str(Path(self.cache_path).expanduser().resolve()))

    def identity(self, preset: str | None = None) -> dict[str, Any]:
        """What changes LLM replies: the preset and the overrides (not the cache location)."""
        return {"preset": preset or self.preset, "overrides": self.overrides}


@dataclass(frozen=True, slots=True)
class TableSpec:
    """How a preset lays out its table.

    Attributes:
        title: Caption.
        row_header: Header of the first column (``Method``, ``Queries``, ``Temp``, ...).
        baseline: Label of the planner the paired differences and CIs compare against.
        rows: Row order (planner labels); default: the config's planner order.
    """

    title: str = ""
    row_header: str = "Method"
    baseline: str | None = None
    rows: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ExperimentConfig:
    """A whole experiment.

    Attributes:
        name: Experiment name (results and reports show it).
        planners: The planners to compare.
        modes: ``nonreactive`` and/or ``reactive`` (the two closed-loop challenges).
        scenarios: Scenario sets.
        seeds: Run seeds (LLM sampling, search schedules); deterministic planners run once.
        timeout_s: Wall-clock limit per scenario [s]; a scenario over it is an error row.
        workers: Parallel workers (``None``: the CPU count).
        backend: ``local`` (process pool) or ``ray``.
        ray_address: Address of an existing Ray cluster (``None``: start a local one).
        llm: The LLM backend of the LLM planners.
        save_histories: Keep every simulation history in the results folder (for animations).
        description: Free text.
        table: Table layout (presets set it).
    """

    name: str
    planners: tuple[PlannerSpec, ...]
    modes: tuple[Mode, ...] = MODES
    scenarios: tuple[ScenarioSetSpec, ...] = (ScenarioSetSpec(),)
    seeds: tuple[int, ...] = (0,)
    timeout_s: float = 1800.0
    workers: int | None = None
    backend: Backend = "local"
    ray_address: str | None = None
    llm: LLMSpec = LLMSpec()
    save_histories: bool = False
    description: str = ""
    table: TableSpec = TableSpec()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError("name must be a non-empty string")
        for attr in ("planners", "modes", "scenarios", "seeds"):
            v = getattr(self, attr)
            if isinstance(v, str) or not isinstance(v, Sequence):
                raise ConfigError(f"{attr} must be a list")
            object.__setattr__(self, attr, tuple(v))
        if not self.planners:
            raise ConfigError("planners must not be empty")
        if not all(isinstance(p, PlannerSpec) for p in self.planners):
            raise ConfigError("planners must be PlannerSpec records")
        labels = [p.label for p in self.planners]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ConfigError(f"planner labels must be unique; repeated: {dup} (set label=...)")
        if not self.modes or any(m not in MODES for m in self.modes):
            raise ConfigError(f"modes must be a non-empty subset of {MODES}, got {self.modes!r}")
        if len(set(self.modes)) != len(self.modes):
            raise ConfigError("modes must not repeat")
        if not self.scenarios or not all(isinstance(s, ScenarioSetSpec) for s in self.scenarios):
            raise ConfigError("scenarios must be a non-empty list of scenario sets")
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ConfigError(f"scenario set names must be unique, got {names} (set name=...)")
        if not self.seeds or any(isinstance(s, bool) or not isinstance(s, int) for s in self.seeds):
            raise ConfigError("seeds must be a non-empty list of integers")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError("seeds must not repeat")
        if isinstance(self.timeout_s, bool) or not isinstance(self.timeout_s, int | float) or not (
            0 < self.timeout_s < math.inf
        ):
            raise ConfigError(f"timeout_s must be a positive number, got {self.timeout_s!r}")
        object.__setattr__(self, "timeout_s", float(self.timeout_s))
        if self.workers is not None and (
            isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1
        ):
            raise ConfigError(f"workers must be a positive integer, got {self.workers!r}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.ray_address is not None and self.backend != "ray":
            raise ConfigError("ray_address needs backend='ray'")
        if not isinstance(self.llm, LLMSpec):
            raise ConfigError("llm must be an LLMSpec")
        if self.table.baseline is not None and self.table.baseline not in labels:
            raise ConfigError(f"table.baseline {self.table.baseline!r} is not a planner label {labels}")
        unknown_rows = [r for r in self.table.rows if r not in labels]
        if unknown_rows:
            raise ConfigError(f"table.rows name unknown planner labels {unknown_rows}")

    # ---------------------------------------------------------------------------------- views
    @property
    def num_workers(self) -> int:
        """Workers to use (the CPU count when unset)."""
        return self.workers or max(1, os.cpu_count() or 1)

    def planner(self, label: str) -> PlannerSpec:
        """The planner with this label."""
        for p in self.planners:
            if p.label == label:
                return p
        raise KeyError(label)

    def identity(self) -> dict[str, Any]:
        """What determines the results (not how they are computed)."""
        return {
            "planners": [p.identity() | {"label": p.label} for p in self.planners],
            "modes": list(self.modes),
            "scenarios": [s.identity() for s in self.scenarios],
            "seeds": list(self.seeds),
            "llm": self.llm.identity(),
        }

    def fingerprint(self) -> str:
        """sha256 (16 hex digits) of :meth:`identity`."""
        return hashlib.sha256(canonical_json(self.identity()).encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> ExperimentConfig:
        """A copy with fields replaced (validated again)."""
        try:
            return dataclasses.replace(self, **changes)
        except TypeError as exc:
            raise ConfigError(str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict that :func:`config_from_dict` reads back to an equal config."""
        d = dataclasses.asdict(self)
        return cast(dict[str, Any], json.loads(dumps(to_json_data(d))))


# ------------------------------------------------------------------------------------ loading
def _check_keys(data: Mapping[str, Any], cls: type, where: str, extra: Sequence[str] = ()) -> None:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a table/mapping, got {type(data).__name__}")
    allowed = {f.name for f in dataclasses.fields(cls)} | set(extra)
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def _build(cls: type, data: Mapping[str, Any], where: str) -> Any:
    _check_keys(data, cls, where)
    kwargs = dict(data)
    for key in ("types", "rows"):
        if key in kwargs and isinstance(kwargs[key], list):
            kwargs[key] = tuple(kwargs[key])
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def config_from_dict(data: Mapping[str, Any]) -> ExperimentConfig:
    """Build a config from plain data (a parsed file); unknown keys are errors.

    ``base`` names a preset to start from; the other keys replace its fields.
    """
    _check_keys(data, ExperimentConfig, "config", extra=("base",))
    data = dict(data)
    base_name = data.pop("base", None)
    fields: dict[str, Any] = {}
    if "planners" in data:
        if not isinstance(data["planners"], list):
            raise ConfigError("planners must be a list of tables")
        fields["planners"] = tuple(
            _build(PlannerSpec, p, f"planners[{i}]") for i, p in enumerate(data.pop("planners"))
        )
    if "scenarios" in data:
        sets = data.pop("scenarios")
        if isinstance(sets, Mapping):
            sets = [sets]
        if not isinstance(sets, list):
            raise ConfigError("scenarios must be a list of tables")
        fields["scenarios"] = tuple(
            _build(ScenarioSetSpec, s, f"scenarios[{i}]") for i, s in enumerate(sets)
        )
    if "llm" in data:
        fields["llm"] = _build(LLMSpec, data.pop("llm"), "llm")
    if "table" in data:
        fields["table"] = _build(TableSpec, data.pop("table"), "table")
    for key in ("modes", "seeds"):
        if key in data:
            v = data.pop(key)
            fields[key] = tuple(v) if isinstance(v, list) else v
    fields.update(data)
    if base_name is not None:
        from llm_assist.experiments.presets import get_preset

        try:
            base = get_preset(str(base_name)).config
        except KeyError as exc:
            raise ConfigError(str(exc.args[0])) from None
        return base.replace(**fields)
    if "name" not in fields or "planners" not in fields:
        raise ConfigError("a config needs 'name' and 'planners' (or 'base' = a preset name)")
    try:
        return ExperimentConfig(**fields)
    except TypeError as exc:
        raise ConfigError(str(exc)) from None


def load_config(path: str | os.PathLike[str]) -> ExperimentConfig:
    """Read an experiment config from a ``.toml`` (or ``.yaml``/``.yml``/``.json``) file.

    Raises:
        ConfigError: Unreadable file, syntax error, unknown key or invalid value (the message
            names the file and the field).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    suffix = p.suffix.lower()
    try:
        if suffix == ".toml":
            import tomllib

            data: Any = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ModuleNotFoundError:
                raise ConfigError(f"{p}: YAML configs need PyYAML (pip install pyyaml)") from None
            data = yaml.safe_load(text)
        elif suffix == ".json":
            data = json.loads(text)
        else:
            raise ConfigError(f"{p}: unknown config format {suffix!r} (use .toml, .yaml or .json)")
    except ConfigError:
        raise
    except Exception as exc:  # tomllib / yaml / json syntax errors
        raise ConfigError(f"{p}: syntax error: {exc}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{p}: expected a table of settings at the top level")
    data = _relative_to(dict(data), p.parent)
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def _relative_to(data: dict[str, Any], base: Path) -> dict[str, Any]:
    """Resolve the relative paths of a config file against the file's folder."""
    def fix(value: Any) -> Any:
        if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
            return str(base / value)
        return value

    sets = data.get("scenarios")
    if isinstance(sets, Mapping):
        sets = [sets]
    if isinstance(sets, list):
        data["scenarios"] = [dict(s, path=fix(s["path"])) if isinstance(s, Mapping) and "path"
                             in s else s for s in sets]
    llm = data.get("llm")
    if isinstance(llm, Mapping) and "cache_path" in llm:
        data["llm"] = dict(llm, cache_path=fix(llm["cache_path"]))
    return data
