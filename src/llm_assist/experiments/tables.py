"""The paper's tables from result rows, with bootstrap confidence intervals.

Each cell is the nuPlan aggregate: the plain mean over scenarios of a per-scenario value, x100
(a scenario run with several seeds contributes the mean over its seeds). Failed runs (error,
timeout, crash) count as 0 in every column, so a planner cannot gain by crashing; the ``Failed``
column says how many there were.

Confidence intervals are percentile bootstraps that resample scenarios and, independently,
seeds (a two-way bootstrap), with a fixed generator seed so reports reproduce. Differences to a
baseline are *paired*: per scenario (and per seed where both planners ran the same seeds) the
difference is taken first, then resampled, which is what makes half-point differences
measurable at all on a few hundred scenarios.
"""

from __future__ import annotations

import html
import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from llm_assist.experiments.config import MODES
from llm_assist.experiments.rows import PAPER_COLUMNS

__all__ = [
    "CHALLENGE_NAMES",
    "Cell",
    "ResultTable",
    "TableRow",
    "bootstrap_mean_ci",
    "build_table",
    "per_type_scores",
    "runtime_table",
    "scenario_matrix",
]

FloatArray = npt.NDArray[np.float64]

CHALLENGE_NAMES = {"nonreactive": "Closed-Loop Non-Reactive", "reactive": "Closed-Loop Reactive"}
_DANGER_COLUMNS = ("no_ego_at_fault_collisions", "time_to_collision_within_bound",
                   "drivable_area_compliance", "ego_is_comfortable", "driving_direction_compliance")
"""A *dangerous driving event* (the paper's Sec. 5.3): any of these below 1 in a scenario."""


@dataclass(frozen=True, slots=True)
class Cell:
    """One table value x100 with its 95 % interval (``None`` when not computable)."""

    mean: float
    lo: float | None = None
    hi: float | None = None

    def text(self, *, ci: bool = False, digits: int = 2) -> str:
        """``92.51`` or ``92.51 [91.80, 93.20]``."""
        if math.isnan(self.mean):
            return "–"
        s = f"{self.mean:.{digits}f}"
        if ci and self.lo is not None and self.hi is not None:
            s += f" [{self.lo:.{digits}f}, {self.hi:.{digits}f}]"
        return s

    def signed(self, digits: int = 2) -> str:
        """``+0.54 [+0.12, +0.96]``."""
        if math.isnan(self.mean):
            return "–"
        s = f"{self.mean:+.{digits}f}"
        if self.lo is not None and self.hi is not None:
            s += f" [{self.lo:+.{digits}f}, {self.hi:+.{digits}f}]"
        return s

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies strictly on one side of 0."""
        return self.lo is not None and self.hi is not None and (self.lo > 0 or self.hi < 0)


@dataclass(frozen=True, slots=True)
class TableRow:
    """One row: a planner in one challenge.

    Attributes:
        label: Planner label.
        mode: ``nonreactive`` / ``reactive``.
        cells: Column key -> value (keys of ``rows.PAPER_COLUMNS``).
        n_scenarios: Scenarios in the row.
        n_seeds: Seeds per scenario.
        n_failed: Failed runs (counted as 0).
        dangerous: Scenarios with a dangerous driving event (mean over seeds).
        delta: Paired score difference to the baseline x100, or ``None``.
        scenarios: The ``(set, token)`` keys of its scenarios (rows are only compared, and the
            best bolded, where they cover the same scenarios).
    """

    label: str
    mode: str
    cells: Mapping[str, Cell]
    n_scenarios: int
    n_seeds: int
    n_failed: int
    dangerous: float
    delta: Cell | None = None
    scenarios: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True, slots=True)
class ResultTable:
    """A table in the paper's format: groups of rows (one group per challenge).

    Attributes:
        title: Caption.
        row_header: First column's header.
        columns: ``(header, key)`` pairs (the paper's 8 columns).
        rows: The rows, grouped by mode in :data:`MODES` order.
        baseline: Label of the baseline of ``delta`` (``None``: no delta column).
        plain: Only the paper's columns (no Dangerous / N / Failed), for reference numbers.
        notes: Extra footnotes.
    """

    title: str
    row_header: str
    columns: tuple[tuple[str, str], ...]
    rows: tuple[TableRow, ...]
    baseline: str | None = None
    plain: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def modes(self) -> list[str]:
        """Modes present, in order."""
        return [m for m in MODES if any(r.mode == m for r in self.rows)]

    def group(self, mode: str) -> list[TableRow]:
        """Rows of one challenge."""
        return [r for r in self.rows if r.mode == mode]

    def paired(self, mode: str) -> bool:
        """Whether the rows of one challenge cover the same scenarios (and are several)."""
        group = self.group(mode)
        return len(group) > 1 and len({r.scenarios for r in group}) == 1

    def _best(self, mode: str) -> dict[str, float]:
        """Best value per column, only where the rows are paired (else nothing is bolded)."""
        best: dict[str, float] = {}
        if not self.paired(mode):
            return best
        for _, key in self.columns:
            vals = [r.cells[key].mean for r in self.group(mode) if not math.isnan(r.cells[key].mean)]
            if vals:
                best[key] = round(max(vals), 2)
        return best

    def _header(self, *, ci: bool) -> list[str]:
        head = ["Challenge", self.row_header] + [
            f"{h} [95% CI]" if ci and key == "score" else h for h, key in self.columns]
        if self.baseline is not None:
            head.append(f"Δ Score vs {self.baseline}" + (" [95% CI]" if ci else ""))
        if not self.plain:
            head += ["Dangerous", "N", "Failed"]
        return head

    def _cells(self, r: TableRow, best: Mapping[str, float], *, ci: bool, bold: tuple[str, str]
               ) -> list[str]:
        out = []
        for _, key in self.columns:
            c = r.cells[key]
            t = c.text(ci=ci and key == "score")  # intervals on the score only: stays readable
            if not math.isnan(c.mean) and round(c.mean, 2) == best.get(key):
                t = f"{bold[0]}{t}{bold[1]}"
            out.append(t)
        if self.baseline is not None:
            out.append("" if r.delta is None else r.delta.signed())
        if not self.plain:
            seeds = f"×{r.n_seeds}" if r.n_seeds > 1 else ""
            out += [f"{r.dangerous:.1f}", f"{r.n_scenarios}{seeds}", str(r.n_failed)]
        return out

    def to_markdown(self, *, ci: bool = True) -> str:
        """GitHub Markdown: best value per column in bold, as in the paper."""
        head = self._header(ci=ci)
        lines = [f"**{self.title}**", ""] if self.title else []
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for mode in self.modes:
            best = self._best(mode)
            for i, r in enumerate(self.group(mode)):
                challenge = CHALLENGE_NAMES.get(mode, mode) if i == 0 else ""
                cells = self._cells(r, best, ci=ci, bold=("**", "**"))
                lines.append("| " + " | ".join([challenge, r.label, *cells]) + " |")
        if not self.plain:
            lines += ["", *(n + "  " for n in self.footnotes(ci=ci))]
        return "\n".join(lines).rstrip() + "\n"

    def footnotes(self, *, ci: bool) -> list[str]:
        """How to read the table, one sentence each."""
        notes = ["Values x100: mean over scenarios (over seeds first); failed runs count as 0."]
        if ci:
            notes.append("Brackets: 95% bootstrap interval of the score over scenarios and seeds.")
        if self.baseline is not None:
            notes.append(f"Δ: paired difference of the score to {self.baseline} (same scenarios).")
        notes.append("Dangerous: scenarios with a collision, TTC, drivable, comfort or direction "
                     "failure (the paper's dangerous driving events).")
        unpaired = [CHALLENGE_NAMES.get(m, m) for m in self.modes
                    if len(self.group(m)) > 1 and not self.paired(m)]
        if unpaired:
            notes.append("No best value marked in " + ", ".join(unpaired)
                         + ": its rows cover different scenarios.")
        return notes + list(self.notes)

    def to_html(self, *, ci: bool = True) -> str:
        """An HTML ``<table>`` (no styles of its own; the report adds CSS)."""
        head = self._header(ci=ci)
        out = [f"<table class='results'><caption>{html.escape(self.title)}</caption>",
               "<thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead>",
               "<tbody>"]
        for mode in self.modes:
            best = self._best(mode)
            group = self.group(mode)
            for i, r in enumerate(group):
                cells = self._cells(r, best, ci=ci, bold=("\x00", "\x01"))
                tds = []
                if i == 0:
                    tds.append(f"<th rowspan='{len(group)}'>"
                               f"{html.escape(CHALLENGE_NAMES.get(mode, mode))}</th>")
                tds.append(f"<th>{html.escape(r.label)}</th>")
                for c in cells:
                    esc = html.escape(c).replace("\x00", "<b>").replace("\x01", "</b>")
                    tds.append(f"<td>{esc}</td>")
                out.append("<tr>" + "".join(tds) + "</tr>")
        out.append("</tbody></table>")
        return "\n".join(out)

    def to_latex(self) -> str:
        """A LaTeX ``tabular`` body shaped like the paper's tables (best in bold)."""
        ncol = len(self.columns)
        lines = [r"\begin{tabular}{cl" + "c" * ncol + "}", r"\toprule",
                 "Challenge & " + self.row_header + " & "
                 + " & ".join(rf"\textbf{{{h}}}" for h, _ in self.columns) + r" \\", r"\midrule"]
        for j, mode in enumerate(self.modes):
            best = self._best(mode)
            group = self.group(mode)
            for i, r in enumerate(group):
                first = (rf"\multirow{{{len(group)}}}{{*}}{{{CHALLENGE_NAMES.get(mode, mode)}}}"
                         if i == 0 else "")
                vals = []
                for _, key in self.columns:
                    c = r.cells[key]
                    t = c.text()
                    if not math.isnan(c.mean) and round(c.mean, 2) == best.get(key):
                        t = rf"\textbf{{{t}}}"
                    vals.append(t)
                lines.append(f"{first} & {r.label} & " + " & ".join(vals) + r" \\")
            if j < len(self.modes) - 1:
                lines.append(r"\midrule")
        lines += [r"\bottomrule", r"\end{tabular}"]
        return "\n".join(lines) + "\n"

    def to_rich(self, *, ci: bool = False) -> Any:
        """A ``rich.table.Table`` for the console."""
        from rich.table import Table

        t = Table(title=self.title or None, show_lines=False)
        for h in self._header(ci=ci):
            t.add_column(h, justify="left" if h in ("Challenge", self.row_header) else "right")
        for mode in self.modes:
            best = self._best(mode)
            for i, r in enumerate(self.group(mode)):
                challenge = CHALLENGE_NAMES.get(mode, mode) if i == 0 else ""
                t.add_row(challenge, r.label, *self._cells(r, best, ci=ci, bold=("[bold]", "[/]")),
                          end_section=i == len(self.group(mode)) - 1)
        return t


# ------------------------------------------------------------------------------------ numbers
def bootstrap_mean_ci(matrix: FloatArray, *, n_boot: int = 2000, seed: int = 0,
                      level: float = 0.95) -> tuple[float, float | None, float | None]:
    """Mean of a ``(scenarios, seeds)`` matrix and a two-way percentile bootstrap interval.

    NaN entries (a seed missing for a scenario) are ignored. Returns ``(mean, lo, hi)``; the
    interval is ``None`` for fewer than 2 scenarios.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.ndim == 1:
        m = m[:, None]
    s, k = m.shape
    if s == 0:
        return float("nan"), None, None
    mean = float(np.nanmean(np.nanmean(m, axis=1)))
    if s < 2:
        return mean, None, None
    rng = np.random.default_rng(seed)
    idx_s = rng.integers(0, s, size=(n_boot, s))
    idx_k = rng.integers(0, k, size=(n_boot, k)) if k > 1 else np.zeros((n_boot, 1), np.int64)
    sample = m[idx_s[:, :, None], idx_k[:, None, :]]  # (B, S, K)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices: a seed never ran
        per_scenario = np.nanmean(sample, axis=2)
        boots = np.nanmean(per_scenario, axis=1)
    boots = boots[np.isfinite(boots)]
    if len(boots) == 0:
        return mean, None, None
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
    return mean, float(lo), float(hi)


def _value(rec: Mapping[str, Any], key: str) -> float:
    """A row's value of one column in [0, 1]; failed runs are 0."""
    if rec.get("status") != "ok":
        return 0.0
    v = rec.get(key)
    return float(v) if v is not None else float("nan")


def _dangerous(rec: Mapping[str, Any]) -> float:
    if rec.get("status") != "ok":
        return 1.0
    return float(any((rec.get(k) is not None and float(rec[k]) < 1.0) for k in _DANGER_COLUMNS))


def scenario_matrix(records: Iterable[Mapping[str, Any]], key: str
                    ) -> tuple[list[tuple[str, str]], list[Any], FloatArray]:
    """Values of one column as a ``(scenarios, seeds)`` matrix (NaN where missing).

    Returns:
        ``(scenarios, seeds, matrix)``: scenario keys ``(set, token)`` sorted, seeds sorted
        (``None`` for deterministic planners).
    """
    recs = list(records)
    scen = sorted({(r["scenario_set"], r["scenario_token"]) for r in recs})
    seeds = sorted({r["seed"] for r in recs}, key=lambda x: (x is not None, x if x is not None else 0))
    si = {s: i for i, s in enumerate(scen)}
    ki = {s: i for i, s in enumerate(seeds)}
    m = np.full((len(scen), len(seeds)), np.nan)
    fn = _dangerous if key == "__dangerous__" else (lambda r: _value(r, key))
    for r in recs:
        m[si[(r["scenario_set"], r["scenario_token"])], ki[r["seed"]]] = fn(r)
    return scen, seeds, m


def _paired_delta(cand: Sequence[Mapping[str, Any]], base: Sequence[Mapping[str, Any]],
                  key: str, n_boot: int) -> Cell | None:
    sc, kc, mc = scenario_matrix(cand, key)
    sb, kb, mb = scenario_matrix(base, key)
    common = sorted(set(sc) & set(sb))
    if not common:
        return None
    ic = [sc.index(s) for s in common]
    ib = [sb.index(s) for s in common]
    mc, mb = mc[ic], mb[ib]
    if kc == kb:
        diff = mc - mb
    else:
        diff = mc - np.nanmean(mb, axis=1, keepdims=True)
    mean, lo, hi = bootstrap_mean_ci(diff, n_boot=n_boot)
    return Cell(100 * mean, None if lo is None else 100 * lo, None if hi is None else 100 * hi)


def build_table(records: Iterable[Mapping[str, Any]], *, title: str = "",
                row_header: str = "Method", order: Sequence[str] = (),
                baseline: str | None = None, modes: Sequence[str] = MODES,
                columns: Sequence[tuple[str, str]] = PAPER_COLUMNS, n_boot: int = 2000,
                ci: bool = True, plain: bool = False) -> ResultTable:
    """The paper-style table of result records (``ResultsStore.read_table().to_pylist()``).

    Args:
        records: Result rows as dicts.
        title: Caption.
        row_header: First column's header.
        order: Row order by planner label (others follow in order of appearance).
        baseline: Planner label for the paired Δ column.
        modes: Challenges to show (those with rows).
        columns: ``(header, key)`` pairs.
        n_boot: Bootstrap replicates (0: no intervals).
        ci: Compute intervals.
        plain: Only the paper's columns (reference numbers).
    """
    recs = list(records)
    labels = list(dict.fromkeys([*order, *(r["planner"] for r in recs)]))
    rows = []
    for mode in modes:
        by_label = {lab: [r for r in recs if r["planner"] == lab and r["mode"] == mode]
                    for lab in labels}
        for lab in labels:
            group = by_label[lab]
            if not group:
                continue
            cells = {}
            for _, key in columns:
                _, seeds, m = scenario_matrix(group, key)
                mean, lo, hi = (bootstrap_mean_ci(m, n_boot=n_boot) if ci and n_boot
                                else (float(np.nanmean(np.nanmean(m, axis=1))), None, None))
                cells[key] = Cell(100 * mean, None if lo is None else 100 * lo,
                                  None if hi is None else 100 * hi)
            scen, seeds, dm = scenario_matrix(group, "__dangerous__")
            delta = None
            if baseline is not None and lab != baseline and by_label.get(baseline):
                delta = _paired_delta(group, by_label[baseline], "score", n_boot if ci else 0)
            rows.append(TableRow(
                label=lab, mode=mode, cells=cells, n_scenarios=len(scen), n_seeds=len(seeds),
                n_failed=sum(r["status"] != "ok" for r in group),
                dangerous=float(np.nansum(np.nanmean(dm, axis=1))), delta=delta,
                scenarios=frozenset(scen)))
    return ResultTable(title, row_header, tuple(columns), tuple(rows), baseline, plain)


def per_type_scores(records: Iterable[Mapping[str, Any]]
                    ) -> dict[tuple[str, str], dict[str, float]]:
    """Mean score x100 per scenario type: ``{(planner, mode): {type: score}}``."""
    out: dict[tuple[str, str], dict[str, list[float]]] = {}
    for r in records:
        per = out.setdefault((r["planner"], r["mode"]), {})
        per.setdefault(r["scenario_type"], []).append(_value(r, "score"))
    return {k: {t: 100 * float(np.nanmean(v)) for t, v in sorted(d.items())}
            for k, d in out.items()}


def runtime_table(records: Iterable[Mapping[str, Any]], order: Sequence[str] = ()
                  ) -> list[dict[str, Any]]:
    """Runtime accounting per (planner, mode): planner time, LLM call rate, latency, tokens.

    Rows are sorted by mode, then by ``order`` (planner labels), then by appearance.
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["planner"], r["mode"]), []).append(r)
    labels = list(dict.fromkeys([*order, *(p for p, _ in groups)]))
    rank = {(p, m): (mi, labels.index(p)) for p, m in groups
            for mi in [MODES.index(m) if m in MODES else len(MODES)]}
    out = []
    for (planner, mode), rs in sorted(groups.items(), key=lambda kv: rank[kv[0]]):
        steps = sum(int(r["num_steps"] or 0) for r in rs)
        requests = sum(int(r["llm_requests"] or 0) for r in rs)
        llm_steps = sum(int(r["llm_steps"] or 0) for r in rs)
        tokens = sum(int(r["prompt_tokens"] or 0) + int(r["completion_tokens"] or 0) for r in rs)
        p95 = [float(r["planner_time_p95_s"]) for r in rs if r["num_steps"]]
        lat = [float(r["llm_latency_p50_s"]) for r in rs if r["llm_requests"]]
        lat95 = [float(r["llm_latency_p95_s"]) for r in rs if r["llm_requests"]]
        out.append({
            "planner": planner, "mode": mode, "runs": len(rs), "steps": steps,
            "planner_ms_per_step": 1000 * sum(float(r["planner_time_total_s"] or 0) for r in rs)
            / steps if steps else float("nan"),
            "planner_p95_ms": 1000 * float(np.median(p95)) if p95 else float("nan"),
            "llm_call_rate": llm_steps / steps if steps else 0.0,
            "queries_per_call": requests / llm_steps if llm_steps else 0.0,
            "llm_ms_per_step": 1000 * sum(float(r["llm_time_s"] or 0) for r in rs) / steps
            if steps else 0.0,
            "llm_latency_p50_s": float(np.median(lat)) if lat else float("nan"),
            "llm_latency_p95_s": float(np.median(lat95)) if lat95 else float("nan"),
            "tokens_per_request": tokens / requests if requests else 0.0,
            "llm_failure_rate": sum(int(r["llm_failures"] or 0) for r in rs) / requests
            if requests else 0.0,
            "scenario_wall_s": float(np.mean([float(r["wall_time_s"] or 0) for r in rs])),
        })
    return out
