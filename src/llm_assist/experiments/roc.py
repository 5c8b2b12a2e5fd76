"""The paper's Fig. 2: can PDM-Closed's own predicted score tell when it will score poorly?

For each scenario the predictor is the *minimum* over its steps of PDM's best predicted
proposal score (the step where the LLM would be invoked); the label is whether the scenario's
actual nuPlan score is below a threshold. A low predicted minimum should flag a bad scenario, so
the classifier is ``flag if min_predicted <= c`` and the ROC sweeps ``c``.

:func:`propose_thresholds` turns a curve into invocation thresholds for LLM-Assist: the cut
that maximises Youden's J (TPR - FPR) and the loosest cuts reaching target true-positive rates,
each with the share of scenarios that would invoke the LLM and, from the per-step scores, the
share of steps (the LLM call rate).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "DEFAULT_SCORE_THRESHOLDS",
    "RocCurve",
    "ThresholdProposal",
    "plot_roc",
    "plot_scatter",
    "propose_thresholds",
    "roc_curve",
    "roc_curves",
    "roc_inputs",
]

FloatArray = npt.NDArray[np.float64]

DEFAULT_SCORE_THRESHOLDS = (0.3, 0.5, 0.7, 0.9)
"""Actual-score thresholds of the curves ("scenario score below t" is a positive)."""


@dataclass(frozen=True, slots=True)
class RocCurve:
    """One ROC curve.

    Attributes:
        threshold: Actual-score threshold defining a positive (score < threshold).
        fpr: ``(M,)`` false-positive rates, from 0 to 1.
        tpr: ``(M,)`` true-positive rates.
        cuts: ``(M,)`` predicted-score cuts (flag if ``min_predicted <= cut``); the first is
            ``-inf`` (nothing flagged).
        auc: Area under the curve (the probability a bad scenario has a lower predicted
            minimum than a good one, ties counting half).
        positives: Scenarios below the threshold.
        negatives: Scenarios at or above it.
    """

    threshold: float
    fpr: FloatArray
    tpr: FloatArray
    cuts: FloatArray
    auc: float
    positives: int
    negatives: int


def roc_curve(predicted: npt.ArrayLike, actual: npt.ArrayLike, threshold: float) -> RocCurve | None:
    """The ROC of ``predicted`` (low = bad) for the label ``actual < threshold``.

    Returns:
        The curve, or ``None`` when one class is empty.
    """
    x = np.asarray(predicted, dtype=np.float64)
    y = np.asarray(actual, dtype=np.float64) < threshold
    ok = np.isfinite(x)
    x, y = x[ok], y[ok]
    pos, neg = int(y.sum()), int((~y).sum())
    if pos == 0 or neg == 0:
        return None
    order = np.argsort(x, kind="mergesort")
    xs, ys = x[order], y[order]
    # One point per distinct predicted value (ties move together).
    last_of_run = np.r_[np.flatnonzero(np.diff(xs) != 0), len(xs) - 1]
    tp = np.cumsum(ys)[last_of_run]
    fp = np.cumsum(~ys)[last_of_run]
    tpr = np.r_[0.0, tp / pos]
    fpr = np.r_[0.0, fp / neg]
    cuts = np.r_[-np.inf, xs[last_of_run]]
    auc = float(np.trapezoid(tpr, fpr))
    return RocCurve(threshold, fpr, tpr, cuts, auc, pos, neg)


def roc_inputs(records: Iterable[Mapping[str, Any]], *, planner: str | None = None,
               mode: str | None = None) -> tuple[FloatArray, FloatArray, list[list[float]]]:
    """``(min_predicted, actual_score, per_step_scores)`` of the evaluated rows that carry PDM
    predicted scores, optionally of one planner label and mode."""
    mins, actual, steps = [], [], []
    for r in records:
        if r.get("status") != "ok" or r.get("min_predicted_score") is None or r.get("score") is None:
            continue
        if planner is not None and r["planner"] != planner:
            continue
        if mode is not None and r["mode"] != mode:
            continue
        mins.append(float(r["min_predicted_score"]))
        actual.append(float(r["score"]))
        steps.append([float(v) for v in (r.get("predicted_scores") or [])])
    return np.asarray(mins), np.asarray(actual), steps


def roc_curves(predicted: npt.ArrayLike, actual: npt.ArrayLike,
               thresholds: Sequence[float] = DEFAULT_SCORE_THRESHOLDS) -> list[RocCurve]:
    """One curve per threshold (thresholds with an empty class are left out)."""
    out = []
    for t in thresholds:
        c = roc_curve(predicted, actual, t)
        if c is not None:
            out.append(c)
    return out


@dataclass(frozen=True, slots=True)
class ThresholdProposal:
    """An invocation threshold: call the LLM when PDM's best predicted score is below it.

    Attributes:
        rule: Why this cut (``"youden"`` or ``"tpr>=0.90"``).
        invoke_below: The threshold on PDM's best predicted score.
        tpr: Share of bad scenarios that would invoke the LLM at least once.
        fpr: Share of good scenarios that would.
        scenario_rate: Share of all scenarios that would.
        step_rate: Share of all steps below the threshold (the LLM call rate), or NaN.
    """

    rule: str
    invoke_below: float
    tpr: float
    fpr: float
    scenario_rate: float
    step_rate: float


def _invoke_below(curve: RocCurve, i: int) -> float:
    """A threshold ``tau`` with ``x < tau`` exactly when ``x <= cuts[i]``: the midpoint to the
    next distinct predicted value."""
    c = curve.cuts[i]
    if not np.isfinite(c):
        return float(curve.cuts[1]) if len(curve.cuts) > 1 else 0.0
    nxt = curve.cuts[i + 1] if i + 1 < len(curve.cuts) else c + 1e-3
    return float((c + nxt) / 2.0)


def propose_thresholds(curve: RocCurve, predicted: npt.ArrayLike,
                       step_scores: Sequence[Sequence[float]] = (),
                       target_tprs: Sequence[float] = (0.8, 0.9, 0.95)) -> list[ThresholdProposal]:
    """Invocation thresholds from one ROC curve (Youden's J, then each target TPR)."""
    x = np.asarray(predicted, dtype=np.float64)
    flat = np.concatenate([np.asarray(s, dtype=np.float64) for s in step_scores if len(s)]) \
        if any(len(s) for s in step_scores) else np.zeros(0)

    def make(rule: str, i: int) -> ThresholdProposal:
        tau = _invoke_below(curve, i)
        return ThresholdProposal(
            rule=rule, invoke_below=tau, tpr=float(curve.tpr[i]), fpr=float(curve.fpr[i]),
            scenario_rate=float(np.mean(x < tau)) if len(x) else float("nan"),
            step_rate=float(np.mean(flat < tau)) if len(flat) else float("nan"))

    out = [make("youden", int(np.argmax(curve.tpr - curve.fpr)))]
    for target in target_tprs:
        hits = np.flatnonzero(curve.tpr >= target - 1e-12)
        if len(hits):
            out.append(make(f"tpr>={target:.2f}", int(hits[0])))
    return out


def plot_roc(curves: Sequence[RocCurve], path: str | Path, *, title: str = "") -> Path:
    """Write the ROC curves as a PNG (one line per actual-score threshold, AUC in the legend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.6, 4.2), dpi=120)
    ax.plot([0, 1], [0, 1], ls="--", lw=0.8, color="0.6")
    for c in curves:
        ax.plot(c.fpr, c.tpr, lw=1.6,
                label=f"score < {c.threshold:g}  (AUC {c.auc:.2f}, {c.positives}/"
                      f"{c.positives + c.negatives})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.set_xlabel("False positive rate")
    ax.set_ylabel("True positive rate")
    ax.set_title(title or "PDM predicted score as a failure detector", fontsize=10)
    ax.legend(loc="lower right", fontsize=7, frameon=False)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p


def plot_scatter(predicted: npt.ArrayLike, actual: npt.ArrayLike, path: str | Path, *,
                 title: str = "") -> Path:
    """Write a PNG of actual scenario score against PDM's minimum predicted score."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.6, 4.2), dpi=120)
    ax.scatter(np.asarray(predicted), np.asarray(actual), s=10, alpha=0.6, lw=0)
    ax.set_xlabel("Minimum PDM predicted score over the scenario")
    ax.set_ylabel("Actual scenario score")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title or "Predicted vs actual", fontsize=10)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p
