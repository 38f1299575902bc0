"""`prehend-dash snapshot`: an experiment's curves and outcomes as a static PNG (matplotlib)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from prehend_client import Client  # noqa: E402

from .analysis import label, metrics, moving_average, outcome_counts, series_of, window_for  # noqa: E402
from .figures import COLORS  # noqa: E402


def render(
    status: Dict[str, Any],
    curves: Dict[str, Sequence[Tuple[float, float]]],
    results: List[Dict[str, Any]],
    out: Path,
    window: Optional[int] = None,
) -> Path:
    ms = metrics(curves)
    rows = max(1, len(ms))
    fig, axes = plt.subplots(
        rows, 2, figsize=(13, 4.2 * rows), squeeze=False, gridspec_kw={"width_ratios": [2.2, 1]}
    )
    fig.suptitle(
        f"{status['id']} ({status.get('kind', '?')}): {status.get('state', '?')}, "
        f"{status.get('done', 0)} / {status.get('total', 0)} trials, {status.get('failed', 0)} failed, "
        f"{status.get('elapsed_s', 0.0):.1f} s",
        fontsize=13,
    )
    for row in range(rows):
        ax = axes[row][0]
        if not ms:
            ax.text(0.5, 0.5, "no curve points", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
            continue
        metric = ms[row]
        names = series_of(curves, metric)
        w = window or window_for(max(len(curves[s]) for s in names))
        for i, s in enumerate(names):
            pts = curves[s]
            c = COLORS[i % len(COLORS)]
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=6, color=c, alpha=0.25)
            xs, ys = moving_average(pts, w)
            ax.plot(xs, ys, color=c, lw=2.5 if s == metric else 1.8, label=f"{label(s, metric)} ({len(pts)})")
        how = f"moving average over {w} points" if w > 1 else "as published"
        ax.set_title(f"{metric}: {how}, per object")
        ax.set_xlabel("episode" if metric.startswith("score") else "trial (log position)")
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=9)
    counts = outcome_counts(results)
    ax = axes[0][1]
    if counts:
        bars = ax.bar(list(counts.keys()), list(counts.values()), color="#9467bd")
        ax.bar_label(bars)
        ax.tick_params(axis="x", labelrotation=35)
    ax.set_title(f"Trial outcomes ({sum(counts.values())} items)")
    ax.set_ylabel("items")
    for row in range(1, rows):
        axes[row][1].set_axis_off()
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def snapshot(client: Client, id: str, out: Path, window: Optional[int] = None, follow: bool = False) -> Path:
    """Writes the figure. ``follow``: first wait for the experiment to end, collecting the
    curve points it publishes meanwhile (the only way to get a learning kind's curves while the
    coordinator serves no curve history)."""
    live: Dict[str, set] = {}
    if follow:
        with client.progress(id) as stream:
            for ev in stream:
                for p in ev.get("points") or []:
                    live.setdefault(p["series"], set()).add((float(p["x"]), float(p["y"])))
    status = client.status(id)
    curves = {s: set(pts) for s, pts in client.curves(id).items()}
    for s, pts in live.items():
        curves.setdefault(s, set()).update(pts)
    merged = {s: sorted(pts) for s, pts in curves.items()}
    if not merged and status.get("done", 0) > 0:
        print(
            f"prehend-dash: no curve points for {id}: the coordinator serves no curve history for "
            f"kind '{status.get('kind')}' (progress events carry only new points); "
            "use --follow while it runs, or the live dashboard",
            file=sys.stderr,
        )
    return render(status, merged, client.results(id), out, window)
