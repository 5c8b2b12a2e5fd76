"""Tables (aggregation, bootstrap intervals, paired deltas, formats) and the ROC."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from llm_assist.experiments import roc, tables
from llm_assist.experiments.rows import METRIC_COLUMNS, PAPER_COLUMNS


def _rec(planner: str, token: str, score: float, *, mode: str = "nonreactive",
         seed: int | None = None, status: str = "ok", coll: float = 1.0, stype: str = "t",
         pred: float | None = None) -> dict[str, Any]:
    r: dict[str, Any] = {"planner": planner, "mode": mode, "scenario_set": "s",
                         "scenario_token": token, "scenario_type": stype, "seed": seed,
                         "status": status, "score": score if status == "ok" else None,
                         "min_predicted_score": pred, "predicted_scores": [] if pred is None
                         else [pred, 1.0]}
    for m in METRIC_COLUMNS:
        r[m] = 1.0
    r["no_ego_at_fault_collisions"] = coll
    return r


def test_columns_match_the_metrics_package() -> None:
    from llm_assist.metrics import CLOSED_LOOP
    from llm_assist.metrics.tables import PAPER_COLUMNS as METRICS_PAPER_COLUMNS

    assert set(METRIC_COLUMNS) == set(CLOSED_LOOP.multipliers) | set(CLOSED_LOOP.weights)
    assert [(h, k if k != "score" else None) for h, k in PAPER_COLUMNS] == list(
        METRICS_PAPER_COLUMNS)


def test_cells_are_plain_means_over_scenarios_and_failures_count_as_zero() -> None:
    recs = [_rec("A", f"s{i}", v) for i, v in enumerate([1.0, 0.5, 0.0, 0.9])]
    recs.append(_rec("A", "s4", 0.0, status="timeout"))
    t = tables.build_table(recs, n_boot=200)
    (row,) = t.rows
    assert row.cells["score"].mean == pytest.approx(100 * (1.0 + 0.5 + 0.0 + 0.9 + 0.0) / 5)
    assert row.cells["no_ego_at_fault_collisions"].mean == pytest.approx(80.0)
    assert row.n_failed == 1 and row.n_scenarios == 5
    assert row.dangerous == 1.0  # the failed run
    lo, hi = row.cells["score"].lo, row.cells["score"].hi
    assert lo is not None and hi is not None and lo <= row.cells["score"].mean <= hi


def test_seeds_average_within_a_scenario_first() -> None:
    recs = [_rec("A", "s0", 1.0, seed=0), _rec("A", "s0", 0.0, seed=1),
            _rec("A", "s1", 1.0, seed=0)]  # s1 missing seed 1: ignored, not zero
    (row,) = tables.build_table(recs, n_boot=100).rows
    assert row.cells["score"].mean == pytest.approx(100 * (0.5 + 1.0) / 2)
    assert row.n_seeds == 2


def test_bootstrap_interval_covers_the_mean_and_shrinks_with_more_scenarios() -> None:
    rng = np.random.default_rng(1)
    small = rng.uniform(0.6, 1.0, (30, 1))
    big = rng.uniform(0.6, 1.0, (600, 1))
    m1, lo1, hi1 = tables.bootstrap_mean_ci(small)
    m2, lo2, hi2 = tables.bootstrap_mean_ci(big)
    assert lo1 is not None and hi1 is not None and lo2 is not None and hi2 is not None
    assert lo1 < m1 < hi1 and lo2 < m2 < hi2
    assert (hi2 - lo2) < (hi1 - lo1) / 3
    assert tables.bootstrap_mean_ci(small) == (m1, lo1, hi1)  # seeded: reproducible
    assert tables.bootstrap_mean_ci(np.ones((1, 1)))[1:] == (None, None)


def test_paired_delta_sees_a_small_consistent_gain_that_unpaired_intervals_miss() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(0.2, 1.0, 300)
    recs = [_rec("Base", f"s{i}", float(b)) for i, b in enumerate(base)]
    recs += [_rec("Cand", f"s{i}", float(min(1.0, b + 0.005 + 0.004 * rng.standard_normal())))
             for i, b in enumerate(base)]
    t = tables.build_table(recs, baseline="Base", n_boot=1000)
    cand = next(r for r in t.rows if r.label == "Cand")
    base_row = next(r for r in t.rows if r.label == "Base")
    assert cand.delta is not None and cand.delta.excludes_zero and cand.delta.mean > 0
    # The two unpaired intervals overlap although the paired difference is clear.
    assert cand.cells["score"].lo < base_row.cells["score"].hi  # type: ignore[operator]


def test_formats_bold_the_best_and_group_by_challenge() -> None:
    recs = [_rec("A", "s0", 0.9), _rec("B", "s0", 0.8), _rec("A", "s0", 0.7, mode="reactive"),
            _rec("B", "s0", 0.95, mode="reactive")]
    t = tables.build_table(recs, title="T", row_header="Method", n_boot=0, ci=False)
    md = t.to_markdown(ci=False)
    assert "| Closed-Loop Non-Reactive | A | **90.00** |" in md
    assert "| Closed-Loop Reactive | A | 70.00 |" in md
    assert "|  | B | **95.00** |" in md
    assert md.splitlines()[2].startswith("| Challenge | Method | Score | Collisions | TTC |")
    html = t.to_html()
    assert "<b>95.00</b>" in html and "rowspan='2'" in html
    assert r"\textbf{95.00}" in t.to_latex()
    from rich.console import Console

    Console(width=200, record=True).print(t.to_rich())


def test_best_is_bolded_only_where_rows_cover_the_same_scenarios() -> None:
    """A planner run on fewer (easier) scenarios must not look best by its mean."""
    recs = [_rec("A", "s0", 0.5), _rec("A", "s1", 0.9), _rec("B", "s1", 0.95)]
    t = tables.build_table(recs, n_boot=0, ci=False)
    assert not t.paired("nonreactive")
    md = t.to_markdown(ci=False)
    assert "95.00" in md and "**95.00**" not in md and "**70.00**" not in md
    assert "rows cover different scenarios" in md
    assert r"\textbf{95.00}" not in t.to_latex() and "<b>" not in t.to_html()
    paired = tables.build_table(recs + [_rec("B", "s0", 0.1)], n_boot=0, ci=False)
    assert paired.paired("nonreactive")
    assert "**70.00**" in paired.to_markdown(ci=False)


def test_per_type_and_runtime_tables() -> None:
    recs = [_rec("A", "s0", 1.0, stype="x"), _rec("A", "s1", 0.5, stype="y"),
            _rec("A", "s2", 0.0, stype="y")]
    for r, (steps, llm_steps, req) in zip(recs, [(100, 10, 20), (100, 0, 0), (50, 5, 5)],
                                          strict=True):
        r.update(num_steps=steps, llm_steps=llm_steps, llm_requests=req, prompt_tokens=10 * req,
                 completion_tokens=req, planner_time_total_s=steps * 0.01,
                 planner_time_p95_s=0.02, llm_time_s=req * 1.0, llm_latency_p50_s=1.0,
                 llm_latency_p95_s=1.5, llm_failures=0, wall_time_s=3.0)
    assert tables.per_type_scores(recs) == {("A", "nonreactive"): {"x": 100.0, "y": 25.0}}
    (rt,) = tables.runtime_table(recs)
    assert rt["llm_call_rate"] == pytest.approx(15 / 250)
    assert rt["queries_per_call"] == pytest.approx(25 / 15)
    assert rt["planner_ms_per_step"] == pytest.approx(10.0)
    assert rt["tokens_per_request"] == pytest.approx(11.0)


# ------------------------------------------------------------------------------------ ROC
def test_roc_auc_known_cases() -> None:
    actual = np.array([0.0, 0.2, 0.9, 1.0, 0.95])
    perfect = roc.roc_curve([0.1, 0.2, 0.8, 0.9, 0.85], actual, 0.5)
    assert perfect is not None and perfect.auc == pytest.approx(1.0)
    assert (perfect.positives, perfect.negatives) == (2, 3)
    reversed_ = roc.roc_curve([0.9, 0.8, 0.1, 0.2, 0.15], actual, 0.5)
    assert reversed_ is not None and reversed_.auc == pytest.approx(0.0)
    ties = roc.roc_curve([0.5] * 5, actual, 0.5)
    assert ties is not None and ties.auc == pytest.approx(0.5)
    assert roc.roc_curve([0.1, 0.2], [1.0, 1.0], 0.5) is None  # no positives


def test_roc_auc_equals_the_rank_statistic() -> None:
    rng = np.random.default_rng(3)
    actual = rng.uniform(0, 1, 200)
    pred = np.round(actual + rng.normal(0, 0.3, 200), 1)  # rounded: many ties
    c = roc.roc_curve(pred, actual, 0.5)
    assert c is not None
    pos, neg = pred[actual < 0.5], pred[actual >= 0.5]
    mw = ((pos[:, None] < neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()) / (
        len(pos) * len(neg))
    assert c.auc == pytest.approx(mw)
    assert np.all(np.diff(c.fpr) >= 0) and np.all(np.diff(c.tpr) >= 0)
    assert (c.fpr[-1], c.tpr[-1]) == (1.0, 1.0)


def test_proposed_thresholds_reach_their_target_rates(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    actual = rng.uniform(0, 1, 300)
    pred = np.clip(actual + rng.normal(0, 0.15, 300), 0, 1)
    steps = [[p, 1.0, 1.0, 1.0] for p in pred]
    c = roc.roc_curve(pred, actual, 0.5)
    assert c is not None
    props = {p.rule: p for p in roc.propose_thresholds(c, pred, steps)}
    assert set(props) == {"youden", "tpr>=0.80", "tpr>=0.90", "tpr>=0.95"}
    bad = actual < 0.5
    for rule, target in (("tpr>=0.80", 0.8), ("tpr>=0.90", 0.9)):
        tau = props[rule].invoke_below
        assert np.mean(pred[bad] < tau) == pytest.approx(props[rule].tpr)
        assert props[rule].tpr >= target
        assert props[rule].step_rate == pytest.approx(np.mean(pred < tau) / 4)
    assert props["tpr>=0.80"].invoke_below <= props["tpr>=0.95"].invoke_below
    png = roc.plot_roc(roc.roc_curves(pred, actual), tmp_path / "roc.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_roc_inputs_select_evaluated_rows_of_one_planner() -> None:
    recs = [_rec("PDM", "a", 0.2, pred=0.1), _rec("PDM", "b", 0.9, pred=0.8),
            _rec("PDM", "c", 0.0, status="error"), _rec("PAR", "a", 0.9, pred=0.5),
            _rec("PDM", "d", 0.9, mode="reactive", pred=0.9)]
    pred, actual, steps = roc.roc_inputs(recs, planner="PDM", mode="nonreactive")
    assert pred.tolist() == [0.1, 0.8] and actual.tolist() == [0.2, 0.9]
    assert steps == [[0.1, 1.0], [0.8, 1.0]]
