"""How far each labeller's answers can be trusted: accuracy on gold pairs (a comparison whose
answer an oracle fixed, `Comparison.gold`) with a Wilson interval, agreement with the other
labellers on the pairs they share (Cohen's kappa), the response-time distribution and the shares of
skips and equals. Computed from label rows (`storage.labels.label_rows`), so the stats API, the
exports and the trainer's labeller filter read the same numbers."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Optional

import numpy as np

from storage.labels import LabelRow, choice_to_label

Z95 = 1.959963984540054  # the normal quantile of a two-sided 95 % interval
ANSWERS = ("left", "equal", "right")  # the choices that are a preference (a skip is not)


def wilson_interval(hits: int, n: int, z: float = Z95) -> tuple[Optional[float], Optional[float]]:
    """The Wilson score interval of a proportion hits/n (None, None for n = 0). Unlike the normal
    approximation it stays inside [0, 1] and is sensible at 0 or n hits and for small n."""
    if n == 0:
        return None, None
    p = hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def gold_accuracy(rows: Sequence[LabelRow]) -> dict[str, Optional[float]]:
    """Labeller name -> share of their answered (not skipped) gold pairs answered as known; None
    for a labeller who answered no gold pair."""
    hits: dict[str, int] = {}
    n: dict[str, int] = {}
    for r in rows:
        n.setdefault(r.labeller, 0)
        hits.setdefault(r.labeller, 0)
        if r.gold is not None and r.choice != "skip":
            n[r.labeller] += 1
            hits[r.labeller] += r.choice == r.gold
    return {who: hits[who] / n[who] if n[who] else None for who in n}


AGGREGATION_RULE = ("majority of the left / right / equal answers of a pair; skips are not counted; "
                    "a tie for the most answers (say one left, one right) is equal; a pair with skips "
                    "only has no label")


def aggregate(rows: Sequence[LabelRow]) -> list[dict[str, Any]]:
    """One entry per comparison of `rows`, in their order: its answers counted by choice, the
    aggregated `choice` by `AGGREGATION_RULE` (skip: no label) and its `label` (P[segment 2])."""
    by_pair: dict[int, dict[str, Any]] = {}
    for r in rows:
        e = by_pair.setdefault(r.comparison_id, {"comparison_id": r.comparison_id, "batch": r.batch_name,
                                                 "seg_1": r.seg_1, "seg_2": r.seg_2,
                                                 "votes": {"left": 0, "right": 0, "equal": 0, "skip": 0}})
        e["votes"][r.choice] += 1
    for e in by_pair.values():
        counted = {c: e["votes"][c] for c in ANSWERS}
        most = max(counted.values())
        top = [c for c, n in counted.items() if n == most]
        e["choice"] = "skip" if most == 0 else top[0] if len(top) == 1 else "equal"
        e["label"] = choice_to_label(e["choice"])
    return list(by_pair.values())


def labeller_filter(rows: Sequence[LabelRow], min_gold_accuracy: float) -> tuple[list[LabelRow], dict[str, Any]]:
    """The rows of labellers whose gold accuracy (over these rows' gold pairs) is at least
    `min_gold_accuracy`, and the record of the choice: kept and dropped labellers with their
    accuracy. A labeller who answered no gold pair has no measured accuracy and is dropped."""
    acc = gold_accuracy(rows)
    kept = {who: a for who, a in acc.items() if a is not None and a >= min_gold_accuracy}
    dropped = {who: a for who, a in acc.items() if who not in kept}
    record = {"min_gold_accuracy": min_gold_accuracy, "kept": dict(sorted(kept.items())),
              "dropped": dict(sorted(dropped.items())),
              "labels_kept": sum(r.labeller in kept for r in rows), "labels_dropped": sum(r.labeller not in kept for r in rows)}
    return [r for r in rows if r.labeller in kept], record


def _kappa(a: list[str], b: list[str]) -> Optional[float]:
    from sklearn.metrics import cohen_kappa_score  # imported here: scikit-learn takes seconds to load

    if not a:
        return None
    if len(set(a) | set(b)) == 1:
        return 1.0  # both always gave the one same answer: kappa is 0/0, the agreement is complete
    return float(cohen_kappa_score(a, b, labels=list(ANSWERS)))


def labeller_quality(rows: Sequence[LabelRow]) -> list[dict[str, Any]]:
    """One entry per labeller of `rows` (one batch's, usually), sorted by name: answers, labels
    (the answers that are not skips, as `storage.runs.label_counts` counts them) and skips, gold
    answered / correct / accuracy with its 95 % Wilson interval, Cohen's kappa with the other
    labellers over the pairs both answered (each pair and other labeller is one rating pair; skips
    left out), response-time quantiles (ms) and the shares of skips and equals."""
    by_pair: dict[int, dict[str, str]] = {}
    for r in rows:
        by_pair.setdefault(r.comparison_id, {})[r.labeller] = r.choice
    out = []
    for who in sorted({r.labeller for r in rows}):
        mine = [r for r in rows if r.labeller == who]
        gold = [r for r in mine if r.gold is not None and r.choice != "skip"]
        correct = sum(r.choice == r.gold for r in gold)
        low, high = wilson_interval(correct, len(gold))
        a: list[str] = []
        b: list[str] = []
        for r in mine:
            if r.choice == "skip":
                continue
            for other, choice in by_pair[r.comparison_id].items():
                if other != who and choice != "skip":
                    a.append(r.choice)
                    b.append(choice)
        skips = sum(r.choice == "skip" for r in mine)
        ms = np.array([r.response_ms for r in mine if r.response_ms is not None], dtype=float)
        p10, p50, p90 = (float(v) for v in np.quantile(ms, [0.1, 0.5, 0.9])) if len(ms) else (None, None, None)
        out.append({
            "name": who, "kind": mine[0].labeller_kind, "answers": len(mine), "labels": len(mine) - skips,
            "skips": skips,
            "gold_answered": len(gold), "gold_correct": correct,
            "gold_accuracy": correct / len(gold) if gold else None, "gold_ci": [low, high],
            "kappa": _kappa(a, b), "kappa_pairs": len(a),
            "response_ms": {"p10": p10, "p50": p50, "p90": p90, "n": int(len(ms))},
            "skip_share": skips / len(mine),
            "equal_share": sum(r.choice == "equal" for r in mine) / len(mine),
        })
    return out
