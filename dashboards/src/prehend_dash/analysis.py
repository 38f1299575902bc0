"""Pure helpers shared by the live dashboard and the static snapshot."""

from __future__ import annotations

from collections import Counter
from typing import Any, Dict, Iterable, List, Sequence, Tuple

Points = Sequence[Tuple[float, float]]


def metrics(series_names: Iterable[str]) -> List[str]:
    """The metrics of a set of series (``score/box`` → ``score``), ``score`` first."""
    ms = sorted({s.split("/", 1)[0] for s in series_names})
    if "score" in ms:
        ms.remove("score")
        ms.insert(0, "score")
    return ms


def series_of(curves: Dict[str, Points], metric: str) -> List[str]:
    """The series of one metric: the overall one (``score``) first, then per object."""
    names = [s for s in curves if s == metric or s.startswith(metric + "/")]
    return sorted(names, key=lambda s: (s != metric, s))


def label(series: str, metric: str) -> str:
    return "all" if series == metric else series[len(metric) + 1 :]


def window_for(n: int) -> int:
    """A moving-average window that smooths without flattening: ~n/10, between 1 and 50."""
    return max(1, min(50, n // 10 or 1))


def decimate(xs: Sequence[float], ys: Sequence[float], limit: int) -> Tuple[List[float], List[float]]:
    """At most ``limit`` evenly spaced points (always keeping the last), for drawing."""
    n = len(xs)
    if n <= limit:
        return list(xs), list(ys)
    step = n / float(limit)
    idx = sorted({int(i * step) for i in range(limit)} | {n - 1})
    return [xs[i] for i in idx], [ys[i] for i in idx]


def moving_average(points: Points, window: int) -> Tuple[List[float], List[float]]:
    """Trailing moving average of y over the last ``window`` points (sorted by x)."""
    pts = sorted(points)
    xs, ys, acc = [], [], 0.0
    for i, (x, y) in enumerate(pts):
        acc += y
        if i >= window:
            acc -= pts[i - window][1]
        xs.append(x)
        ys.append(acc / min(i + 1, window))
    return xs, ys


def outcome_category(item: Dict[str, Any]) -> str:
    """A short category for one result, for the distribution of trial outcomes; prefixed by
    the phase for multi-phase kinds (phases other than ``trials``)."""
    phase = item.get("phase")
    cat = _category(item)
    return f"{phase}: {cat}" if phase and phase != "trials" else cat


def _category(item: Dict[str, Any]) -> str:
    state = item.get("state", "?")
    if state != "done":
        return state  # pending / failed
    # The coordinator names each outcome's category (its kind decides, in Rust:
    # `TrialOutcome::category`); nothing about kinds is derived again here.
    category = item.get("category")
    return category if isinstance(category, str) and category else "done"


def outcome_counts(results: Iterable[Dict[str, Any]]) -> Dict[str, int]:
    return dict(sorted(Counter(outcome_category(r) for r in results).items()))
