"""Plotly figures of the live page (pure functions of a Monitor snapshot)."""

from __future__ import annotations

import time
from typing import Any, Dict, List, Optional, Sequence, Tuple

import plotly.graph_objects as go

from .analysis import decimate, label, metrics, moving_average, series_of, window_for

# Drawn points per series at most (the moving average is computed over all of them).
MAX_DRAWN = 2000

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]


def _base(title: str, height: int = 340) -> go.Figure:
    fig = go.Figure()
    fig.update_layout(
        title={"text": title, "font": {"size": 15}},
        height=height,
        margin={"l": 55, "r": 20, "t": 45, "b": 45},
        template="plotly_white",
        uirevision="keep",
        legend={"orientation": "h", "y": -0.18},
    )
    return fig


def curves_figure(
    curves: Dict[str, Sequence[Tuple[float, float]]], metric: Optional[str], window: Optional[int] = None
) -> go.Figure:
    """Per-object curves of one metric: raw points as faint dots, and their moving average
    (``window`` points; automatic when None, 1 to draw the series as published)."""
    ms = metrics(curves)
    if not ms:
        fig = _base("Learning curves: no curve points yet")
        fig.update_xaxes(title="trial (log position)")
        return fig
    metric = metric if metric in ms else ms[0]
    names = series_of(curves, metric)
    n = max(len(curves[s]) for s in names)
    w = window if window else window_for(n)
    how = f"moving average over {w} points" if w > 1 else "as published"
    fig = _base(f"{metric}: {how}, per object")
    for i, s in enumerate(names):
        pts = curves[s]
        color = COLORS[i % len(COLORS)]
        rx, ry = decimate([p[0] for p in pts], [p[1] for p in pts], MAX_DRAWN)
        fig.add_trace(
            go.Scatter(
                x=rx,
                y=ry,
                mode="markers",
                marker={"size": 4, "color": color, "opacity": 0.3},
                name=f"{label(s, metric)} trials",
                legendgroup=s,
                showlegend=False,
                hoverinfo="x+y",
            )
        )
        xs, ys = decimate(*moving_average(pts, w), MAX_DRAWN)
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                mode="lines",
                line={"width": 3 if s == metric else 2, "color": color},
                name=f"{label(s, metric)} ({len(pts)})",
                legendgroup=s,
            )
        )
    fig.update_xaxes(title="episode" if metric.startswith("score") else "trial (log position)")
    fig.update_yaxes(title=metric)
    return fig


def throughput_figure(stats: List[Tuple[float, Dict[str, Any]]]) -> go.Figure:
    now = time.time()
    last = stats[-1][1] if stats else None
    title = (
        f"Throughput: {last['trials_per_s']:.1f} trials/s, {last['committed_total']} committed, "
        f"{last['queued']} queued, {last['leased']} leased"
        if last
        else "Throughput: waiting for prehend/stats"
    )
    fig = _base(title, height=280)
    fig.add_trace(
        go.Scatter(
            x=[t - now for t, _ in stats],
            y=[s.get("trials_per_s", 0.0) for _, s in stats],
            mode="lines",
            fill="tozeroy",
            line={"color": "#2ca02c"},
            name="trials/s",
        )
    )
    fig.update_xaxes(title="seconds ago")
    fig.update_yaxes(title="trials / s", rangemode="tozero")
    return fig


def outcomes_figure(counts: Dict[str, int]) -> go.Figure:
    total = sum(counts.values())
    fig = _base(f"Trial outcomes ({total} items)" if total else "Trial outcomes: none yet", height=280)
    fig.add_trace(
        go.Bar(
            x=list(counts.keys()),
            y=list(counts.values()),
            marker={"color": "#9467bd"},
            text=list(counts.values()),
            textposition="auto",
        )
    )
    fig.update_yaxes(title="items")
    return fig
