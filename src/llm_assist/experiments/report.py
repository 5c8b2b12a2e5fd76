"""``llm-assist report RESULTS --out DIR``: Markdown and a self-contained HTML page.

The page has the experiment's table in the paper's format (with bootstrap intervals and paired
differences), the paper's own numbers for the same table, runtime accounting (planner time per
step, LLM call rate, latency, tokens), per-type score bars, the ROC of PDM's predicted score
(the paper's Fig. 2) with proposed invocation thresholds, the scenarios where the LLM planner
most helped and most hurt against its baseline (with their animations when the viz package can
render them, and the LLM's reasoning at the steps it was called), and every failed run.

The HTML needs no server and no network: CSS is inline and images are embedded as base64.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from llm_assist.core.jsonio import dumps, to_json_data
from llm_assist.experiments import roc as roc_mod
from llm_assist.experiments import tables
from llm_assist.experiments.config import MODES, ExperimentConfig
from llm_assist.experiments.rows import PAPER_COLUMNS
from llm_assist.experiments.store import ResultsStore

__all__ = ["Comparison", "ReportFiles", "pick_comparison", "scenario_deltas", "write_report"]

_log = logging.getLogger(__name__)

_CSS = """
body{font:14px/1.45 system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1d232b;
background:#fafbfc}
main{max-width:1400px;margin:0 auto;padding:24px 28px 60px}
h1{font-size:24px;margin:0 0 4px}h2{font-size:19px;margin:34px 0 10px;border-bottom:1px solid
#dde2e8;padding-bottom:4px}h3{font-size:15px;margin:20px 0 8px}
.meta{color:#5a6675;font-size:12.5px}.note{color:#5a6675;font-size:12.5px;margin:6px 0}
table{border-collapse:collapse;margin:8px 0 6px;background:#fff;font-variant-numeric:tabular-nums}
caption{caption-side:top;text-align:left;font-weight:600;padding:4px 0}
th,td{border:1px solid #dde2e8;padding:4px 8px;text-align:right;white-space:nowrap}
th{background:#f1f4f7;text-align:left}td:first-child{text-align:left}
table.results tbody th{background:#f7f9fb}
.grid{display:flex;flex-wrap:wrap;gap:14px}.grid figure{margin:0;background:#fff;border:1px solid
#dde2e8;padding:8px;max-width:calc(50% - 26px)}.wide{overflow-x:auto}figcaption{font-size:12px;color:#5a6675;margin-top:4px}
img{max-width:100%;height:auto}.case{background:#fff;border:1px solid #dde2e8;padding:10px 14px;
margin:12px 0}.pos{color:#0a7a34}.neg{color:#b3261e}
blockquote{margin:6px 0;padding:4px 10px;border-left:3px solid #9db4cf;background:#f5f8fb;
font-size:13px}code{font-size:12.5px}nav a{margin-right:12px}
"""


@dataclass(frozen=True, slots=True)
class ReportFiles:
    """What :func:`write_report` wrote.

    Attributes:
        markdown: ``report.md``.
        html: ``report.html`` (self-contained).
        images: PNG / GIF files beside them (the Markdown links them).
    """

    markdown: Path
    html: Path
    images: tuple[Path, ...] = ()


@dataclass(frozen=True, slots=True)
class Comparison:
    """A candidate planner against a baseline, per scenario.

    Attributes:
        candidate: Label of the candidate (an LLM planner).
        baseline: Label of the baseline (PDM-Closed).
    """

    candidate: str
    baseline: str


@dataclass
class _Doc:
    """Markdown and HTML built side by side."""

    md: list[str] = field(default_factory=list)
    html: list[str] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)

    def heading(self, text: str, level: int = 2, anchor: str = "") -> None:
        self.md += ["", "#" * level + " " + text, ""]
        a = f" id='{anchor}'" if anchor else ""
        self.html.append(f"<h{level}{a}>{html.escape(text)}</h{level}>")

    def para(self, text: str, *, cls: str = "") -> None:
        self.md += [text, ""]
        c = f" class='{cls}'" if cls else ""
        self.html.append(f"<p{c}>{html.escape(text)}</p>")

    def table(self, head: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = "") -> None:
        if caption:
            self.md += [f"**{caption}**", ""]
        self.md.append("| " + " | ".join(head) + " |")
        self.md.append("|" + "---|" * len(head))
        for r in rows:
            self.md.append("| " + " | ".join(_fmt(v) for v in r) + " |")
        self.md.append("")
        cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
        body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in r) + "</tr>"
                       for r in rows)
        self.html.append(f"<div class='wide'><table>{cap}<thead><tr>"
                         + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                         + f"</tr></thead><tbody>{body}</tbody></table></div>")

    def image(self, path: Path, caption: str) -> None:
        self.images.append(path)
        self.md += [f"![{caption}]({path.name})", ""]
        mime = "image/gif" if path.suffix == ".gif" else "image/png"
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        self.html.append(f"<figure><img alt='{html.escape(caption)}' "
                         f"src='data:{mime};base64,{data}'><figcaption>{html.escape(caption)}"
                         "</figcaption></figure>")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.3g}" if abs(v) < 1e-2 and v != 0 else f"{v:.2f}"
    return str(v)


# ------------------------------------------------------------------------------------ analysis
def pick_comparison(config: ExperimentConfig, records: Sequence[Mapping[str, Any]], *,
                    candidate: str | None = None, baseline: str | None = None
                    ) -> Comparison | None:
    """The candidate and the baseline to compare.

    Defaults come from the planner registry (``PlannerNeeds.candidate_rank`` / ``baseline``):
    the candidate is the last present planner of the best-ranked kind (LLM-Assist PAR, then
    UNC, search-assist, LLM-only), the baseline the table's, else the first PDM-Closed.
    """
    from llm_assist.planners.registry import PlannerNeeds, planner_needs

    declared = {p.name: planner_needs(p.name) or PlannerNeeds() for p in config.planners}
    labels = [p.label for p in config.planners]
    present = {r["planner"] for r in records}
    if candidate is None:
        ranked = [(rank, i, p.label) for i, p in enumerate(config.planners)
                  if p.label in present
                  and (rank := declared[p.name].candidate_rank) is not None]
        if ranked:
            best = min(r for r, _, _ in ranked)
            candidate = [label for r, _, label in ranked if r == best][-1]
    if baseline is None:
        baseline = config.table.baseline
        if baseline is None or baseline == candidate:
            found = [p.label for p in config.planners if declared[p.name].baseline]
            baseline = found[0] if found else None
    if candidate is None or baseline is None or candidate == baseline:
        return None
    if candidate not in labels or baseline not in labels:
        return None
    return Comparison(candidate, baseline)


def scenario_deltas(records: Sequence[Mapping[str, Any]], cmp: Comparison
                    ) -> list[dict[str, Any]]:
    """Per (mode, scenario): the candidate's and baseline's score (mean over seeds) and the
    difference, sorted by difference (most helped first)."""
    def means(label: str) -> dict[tuple[str, str, str], tuple[float, Mapping[str, Any]]]:
        acc: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
        for r in records:
            if r["planner"] == label:
                acc.setdefault((r["mode"], r["scenario_set"], r["scenario_token"]), []).append(r)
        return {k: (float(np.mean([float(x["score"] or 0.0) if x["status"] == "ok" else 0.0
                                   for x in v])), sorted(v, key=lambda x: x["seed"] or 0)[0])
                for k, v in acc.items()}

    cand, base = means(cmp.candidate), means(cmp.baseline)
    out = []
    for key in sorted(set(cand) & set(base)):
        (cs, crow), (bs, brow) = cand[key], base[key]
        out.append({"mode": key[0], "scenario_set": key[1], "scenario_token": key[2],
                    "scenario_type": crow["scenario_type"], "candidate_score": cs,
                    "baseline_score": bs, "delta": cs - bs, "candidate_row": crow,
                    "baseline_row": brow})
    out.sort(key=lambda d: -d["delta"])
    return out


# ------------------------------------------------------------------------------------ figures
def _per_type_chart(records: Sequence[Mapping[str, Any]], mode: str, order: Sequence[str],
                    path: Path) -> Path | None:
    scores = tables.per_type_scores(r for r in records if r["mode"] == mode)
    labels = [lab for lab in order if (lab, mode) in scores]
    if not labels:
        return None
    types = sorted({t for lab in labels for t in scores[(lab, mode)]})
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = 0.8 / len(labels)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.55 * len(types) * max(1, len(labels)) ** 0.5 + 2),
                                    3.8), dpi=110)
    x = np.arange(len(types))
    for i, lab in enumerate(labels):
        vals = [scores[(lab, mode)].get(t, np.nan) for t in types]
        ax.bar(x + (i - (len(labels) - 1) / 2) * width, vals, width, label=lab)
    ax.set_xticks(x)
    ax.set_xticklabels([t.replace("_", " ") for t in types], rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("Score (x100)")
    ax.set_ylim(0, 105)
    fig.suptitle(f"Score per scenario type — {tables.CHALLENGE_NAMES.get(mode, mode)}",
                 fontsize=10)
    ax.legend(fontsize=7, ncols=min(4, len(labels)), frameon=False, loc="lower center",
              bbox_to_anchor=(0.5, 1.0))
    ax.grid(axis="y", alpha=0.25)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _roc_section(doc: _Doc, config: ExperimentConfig, records: Sequence[Mapping[str, Any]],
                 out: Path) -> None:
    pdm_labels = [p.label for p in config.planners if p.name == "pdm_closed"]
    done = False
    for label in pdm_labels[:1]:
        for mode in MODES:
            pred, actual, steps = roc_mod.roc_inputs(records, planner=label, mode=mode)
            if len(pred) < 4:
                continue
            curves = roc_mod.roc_curves(pred, actual)
            if not curves:
                continue
            if not done:
                doc.heading("PDM's predicted score as a failure detector (Fig. 2)", anchor="roc")
                doc.para("Per scenario: the minimum over its steps of PDM-Closed's best predicted "
                         "proposal score, against whether the actual scenario score is below a "
                         "threshold. A curve far above the diagonal means PDM knows when it is in "
                         "trouble, which is what gating the LLM on PDM's score relies on.",
                         cls="note")
                done = True
            png = roc_mod.plot_roc(curves, out / f"roc_{mode}.png",
                                   title=f"{label}, {tables.CHALLENGE_NAMES[mode]}")
            scatter = roc_mod.plot_scatter(pred, actual, out / f"roc_scatter_{mode}.png",
                                           title=f"{label}, {tables.CHALLENGE_NAMES[mode]}")
            doc.html.append("<div class='grid'>")
            doc.image(png, f"ROC, {tables.CHALLENGE_NAMES[mode]} ({len(pred)} scenarios)")
            doc.image(scatter, f"Minimum predicted vs actual score, {tables.CHALLENGE_NAMES[mode]}")
            doc.html.append("</div>")
            rows = []
            for c in curves:
                merged: dict[float, list[Any]] = {}
                for p in roc_mod.propose_thresholds(c, pred, steps):
                    if p.invoke_below in merged:  # several rules, one cut
                        merged[p.invoke_below][2] += f", {p.rule}"
                        continue
                    merged[p.invoke_below] = [f"< {c.threshold:g}", f"{c.auc:.3f}", p.rule,
                                              f"{p.invoke_below:.3f}", f"{p.tpr:.2f}",
                                              f"{p.fpr:.2f}", f"{p.scenario_rate:.2f}",
                                              _fmt(p.step_rate)]
                rows += list(merged.values())
            doc.table(["Bad = score", "AUC", "Rule", "Invoke LLM when best predicted <", "TPR",
                       "FPR", "Scenarios invoking", "Steps invoking"], rows,
                      caption=f"Proposed invocation thresholds, {tables.CHALLENGE_NAMES[mode]}")


def _reasoning_lines(store: ResultsStore, task_id: str, max_steps: int = 4) -> list[str]:
    """What the LLM said at the first steps it was called: one line per distinct reply."""
    by_step: dict[int, list[dict[str, Any]]] = {}
    for e in store.read_log(task_id):
        by_step.setdefault(int(e.get("step", -1)), []).append(e)
    lines = []
    for step in sorted(by_step)[:max_steps]:
        entries = by_step[step]
        texts: dict[str, list[dict[str, Any]]] = {}
        for e in entries:
            text = str(e.get("reasoning") or (f"(failed: {e['error']})" if e.get("error")
                                              else "(no reasoning given)"))
            texts.setdefault(text, []).append(e)
        for text, group in texts.items():
            times = f" (x{len(group)})" if len(group) > 1 else ""
            scored = [g["score"] for g in group if isinstance(g.get("score"), int | float)]
            score = f"; predicted {max(scored):.2f}" if scored else ""
            chosen = "; chosen" if any(g.get("chosen") for g in group) else ""
            lines.append(f"step {step} [{group[0].get('trigger') or 'trigger ?'}]{times}: "
                         f"{text.rstrip('.')}{score}{chosen}")
    return lines


def _animate_pair(config: ExperimentConfig, store: ResultsStore, rows: Sequence[Mapping[str, Any]],
                  out: Path, stem: str) -> list[Path]:
    """GIFs of the given runs: saved histories if present, else re-simulated (deterministic)."""
    from llm_assist.experiments import adapters
    from llm_assist.experiments.runner import plan_tasks

    gifs = []
    tasks: dict[str, Any] | None = None
    for r in rows:
        gif = out / f"{stem}_{r['task_id'][:10]}.gif"
        try:
            scenario = adapters.load_scenario(r["scenario_path"])
            hist_path = store.history_path(r["task_id"])
            if hist_path is not None:
                history = adapters.load_history(hist_path)
            else:
                if tasks is None:
                    tasks = {t.task_id: t for t in plan_tasks(config, store)}
                task = tasks.get(r["task_id"])
                if task is None:
                    continue
                planner = adapters.build_planner(task.planner, llm=task.llm, seed=task.seed)
                history, _ = adapters.simulate(scenario, planner, task.mode)
            if adapters.animate_history(history, scenario, gif):
                gifs.append(gif)
        except Exception as exc:  # an animation is a nicety; the report must still be written
            _log.warning("no animation for %s: %s: %s", r["task_id"], type(exc).__name__, exc)
            continue
    return gifs


def _cases_section(doc: _Doc, config: ExperimentConfig, store: ResultsStore,
                   records: Sequence[Mapping[str, Any]], cmp: Comparison, out: Path, top_k: int,
                   animations: bool) -> None:
    deltas = scenario_deltas(records, cmp)
    if not deltas:
        return
    doc.heading(f"Where {cmp.candidate} most helped and most hurt vs {cmp.baseline}",
                anchor="cases")
    changed = [d for d in deltas if abs(d["delta"]) > 1e-9]
    doc.para(f"{len(changed)} of {len(deltas)} (mode, scenario) pairs changed score; "
             f"{sum(d['delta'] > 1e-9 for d in deltas)} improved, "
             f"{sum(d['delta'] < -1e-9 for d in deltas)} got worse.", cls="note")
    helped = [d for d in deltas if d["delta"] > 1e-9][:top_k]
    hurt = [d for d in reversed(deltas) if d["delta"] < -1e-9][:top_k]
    for title, group in (("Most helped", helped), ("Most hurt", hurt)):
        if not group:
            continue
        doc.heading(title, level=3)
        for i, d in enumerate(group):
            crow, brow = d["candidate_row"], d["baseline_row"]
            sign = "pos" if d["delta"] > 0 else "neg"
            head = (f"{d['scenario_token']} ({d['scenario_type']}, "
                    f"{tables.CHALLENGE_NAMES.get(d['mode'], d['mode'])}): "
                    f"{cmp.baseline} {100 * d['baseline_score']:.1f} → {cmp.candidate} "
                    f"{100 * d['candidate_score']:.1f} ({100 * d['delta']:+.1f})")
            doc.md += [f"**{head}**", ""]
            doc.html.append(f"<div class='case'><b class='{sign}'>{html.escape(head)}</b>")
            flips = []
            for h, key in PAPER_COLUMNS[1:]:
                a, b = brow.get(key), crow.get(key)
                if a is not None and b is not None and abs(float(a) - float(b)) > 1e-9:
                    flips.append(f"{h} {float(a):.2f}→{float(b):.2f}")
            if flips:
                doc.para("Metric changes: " + ", ".join(flips))
            llm = (f"LLM invoked on {crow.get('llm_steps', 0)} of {crow.get('num_steps', 0)} "
                   f"steps, {crow.get('llm_requests', 0)} requests, "
                   f"{float(crow.get('llm_time_s') or 0):.1f} s LLM time.")
            doc.para(llm, cls="note")
            for line in _reasoning_lines(store, crow["task_id"]):
                doc.md.append(f"> {line}  ")
                doc.html.append(f"<blockquote>{html.escape(line)}</blockquote>")
            doc.md.append("")
            if animations:
                gifs = _animate_pair(config, store, [brow, crow], out,
                                     f"case_{title.split()[1].lower()}_{i}")
                if gifs:
                    doc.html.append("<div class='grid'>")
                    names = [cmp.baseline, cmp.candidate]
                    for g, n in zip(gifs, names, strict=False):
                        doc.image(g, f"{n}: {d['scenario_token']}")
                    doc.html.append("</div>")
            doc.html.append("</div>")


# ------------------------------------------------------------------------------------ report
def write_report(results: str | Path, out: str | Path, *, candidate: str | None = None,
                 baseline: str | None = None, top_k: int = 3, animations: bool = True,
                 n_boot: int = 2000) -> ReportFiles:
    """Write ``report.md`` and ``report.html`` (plus images) for a results folder.

    Args:
        results: A results folder written by ``llm-assist benchmark``.
        out: Output folder.
        candidate: Planner label to analyse per scenario (default: the LLM-Assist planner).
        baseline: Its baseline (default: the table's baseline or PDM-Closed).
        top_k: Scenarios shown per side (most helped, most hurt).
        animations: Render GIFs of those scenarios when the viz package can.
        n_boot: Bootstrap replicates of the intervals.

    Raises:
        StoreError: ``results`` is not a results folder.
    """
    store = ResultsStore.open_existing(results)
    config = store.config()
    meta = store.metadata()
    records = store.read_table().to_pylist()
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    doc = _Doc()
    order = [p.label for p in config.planners]
    n_ok = sum(r["status"] == "ok" for r in records)

    doc.html.append(f"<h1>{html.escape(config.name)}</h1>")
    doc.md += [f"# {config.name}", ""]
    versions = meta.get("versions", {})
    info = (f"{len(records)} runs ({n_ok} evaluated, {len(records) - n_ok} failed) · "
            f"{len(config.planners)} planners × {len(config.modes)} modes × "
            f"{len(config.seeds)} seeds · fingerprint {meta.get('fingerprint')} · "
            f"llm-assist {versions.get('llm_assist', '?')} · generated "
            f"{_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}")
    doc.para(info, cls="meta")
    if config.description:
        doc.para(config.description)
    doc.html.append("<nav><a href='#table'>Table</a><a href='#runtime'>Runtime</a>"
                    "<a href='#types'>Per type</a><a href='#roc'>ROC</a>"
                    "<a href='#cases'>Cases</a><a href='#failures'>Failures</a></nav>")

    # The table.
    table = tables.build_table(records, title=config.table.title or config.name,
                               row_header=config.table.row_header,
                               order=config.table.rows or order,
                               baseline=config.table.baseline, n_boot=n_boot)
    doc.heading("Results", anchor="table")
    doc.md.append(table.to_markdown(ci=True))
    doc.html.append("<div class='wide'>" + table.to_html(ci=True) + "</div>")
    for note in table.footnotes(ci=True):
        doc.html.append(f"<p class='note'>{html.escape(note)}</p>")
    _paper_section(doc, config)

    # Runtime.
    rt = tables.runtime_table(records, order)
    if rt:
        doc.heading("Runtime accounting", anchor="runtime")
        doc.table(["Planner", "Mode", "Runs", "Planner ms/step", "p95 ms", "LLM call rate",
                   "Queries/call", "LLM ms/step", "LLM p50 s", "LLM p95 s", "Tokens/request",
                   "LLM failures", "Scenario wall s"],
                  [[r["planner"], r["mode"], r["runs"], r["planner_ms_per_step"],
                    r["planner_p95_ms"], r["llm_call_rate"], r["queries_per_call"],
                    r["llm_ms_per_step"], r["llm_latency_p50_s"], r["llm_latency_p95_s"],
                    r["tokens_per_request"], r["llm_failure_rate"], r["scenario_wall_s"]]
                   for r in rt])
        doc.para("Planner time includes the planner's LLM calls; LLM call rate is the share of "
                 "steps on which the LLM was invoked.", cls="note")

    # Per-type bars.
    charts = []
    for mode in config.modes:
        p = _per_type_chart(records, mode, order, outp / f"per_type_{mode}.png")
        if p is not None:
            charts.append((mode, p))
    if charts:
        doc.heading("Score per scenario type", anchor="types")
        doc.html.append("<div class='grid'>")
        for mode, p in charts:
            doc.image(p, f"Mean score per scenario type, {tables.CHALLENGE_NAMES.get(mode, mode)}")
        doc.html.append("</div>")

    _roc_section(doc, config, records, outp)
    cmp = pick_comparison(config, records, candidate=candidate, baseline=baseline)
    if cmp is not None:
        _cases_section(doc, config, store, records, cmp, outp, top_k, animations)

    failed = [r for r in records if r["status"] != "ok"]
    doc.heading("Failed runs", anchor="failures")
    if failed:
        doc.table(["Status", "Planner", "Mode", "Scenario", "Seed", "Error"],
                  [[r["status"], r["planner"], r["mode"], r["scenario_token"], r["seed"],
                    (r["error"] or "").strip().splitlines()[0][:160] if r["error"] else ""]
                   for r in failed[:200]])
        if len(failed) > 200:
            doc.para(f"... and {len(failed) - 200} more.", cls="note")
    else:
        doc.para("None.")
    doc.heading("Configuration and versions", level=3)
    cfg_text = dumps(to_json_data(meta.get("config", {})), indent=1, sort_keys=True)
    doc.md += ["```json", cfg_text, "```", "", "```json",
               dumps(to_json_data(versions), indent=1, sort_keys=True), "```"]
    doc.html.append("<details><summary>Configuration</summary><pre><code>"
                    + html.escape(cfg_text) + "</code></pre></details>")
    doc.html.append("<details><summary>Versions</summary><pre><code>"
                    + html.escape(dumps(to_json_data(versions), indent=1, sort_keys=True))
                    + "</code></pre></details>")

    md_path = outp / "report.md"
    md_path.write_text("\n".join(doc.md).rstrip() + "\n", encoding="utf-8")
    page = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{html.escape(config.name)} — llm-assist report</title>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<style>{_CSS}</style></head><body><main>" + "\n".join(doc.html)
            + "</main></body></html>\n")
    html_path = outp / "report.html"
    html_path.write_text(page, encoding="utf-8")
    return ReportFiles(md_path, html_path, tuple(doc.images))


def _paper_section(doc: _Doc, config: ExperimentConfig) -> None:
    """The paper's numbers for the same table, when the experiment is one of the presets."""
    from llm_assist.experiments.presets import PRESETS, reference_records

    preset = PRESETS.get(config.name)
    if preset is None or not preset.reference:
        return
    ref = tables.build_table(reference_records(preset.reference),
                             title=f"{preset.paper_table}, GPT-3/4 on nuPlan",
                             row_header=config.table.row_header, ci=False, n_boot=0,
                             plain=True)
    doc.heading("The paper's numbers", level=3)
    doc.md.append(ref.to_markdown(ci=False))
    doc.html.append("<div class='wide'>" + ref.to_html(ci=False) + "</div>")
    if preset.notes:
        doc.para(preset.notes, cls="note")
