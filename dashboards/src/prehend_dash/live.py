"""`prehend-dash live`: a Dash page that updates itself once a second from a Monitor."""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import dash
from dash import Input, Output, dcc, html

from .analysis import metrics
from .figures import curves_figure, outcomes_figure, throughput_figure
from .monitor import Monitor

STATE_COLORS = {
    "queued": "#888",
    "running": "#1f77b4",
    "done": "#2ca02c",
    "failed": "#d62728",
    "cancelled": "#ff7f0e",
}

CARD = {
    "background": "white",
    "borderRadius": "8px",
    "padding": "12px 16px",
    "boxShadow": "0 1px 3px rgba(0,0,0,0.12)",
    "marginBottom": "14px",
}


def build_app(monitor: Monitor, endpoints: List[str], interval_ms: int = 1000) -> dash.Dash:
    app = dash.Dash(__name__, title="Prehend live", update_title=None)
    app.layout = html.Div(
        style={
            "fontFamily": "system-ui, -apple-system, Segoe UI, sans-serif",
            "background": "#f3f4f6",
            "padding": "16px 24px",
            "minHeight": "100vh",
        },
        children=[
            html.Div(
                style={"display": "flex", "alignItems": "baseline", "gap": "18px"},
                children=[
                    html.H2("Prehend live", style={"margin": "0 0 10px 0"}),
                    html.Span(f"connected to {', '.join(endpoints)}", style={"color": "#555"}),
                    html.Span(id="conn", style={"color": "#555"}),
                ],
            ),
            dcc.Interval(id="tick", interval=interval_ms),
            html.Div(
                style={"display": "grid", "gridTemplateColumns": "2fr 1fr", "gap": "14px"},
                children=[
                    html.Div(
                        style=CARD,
                        children=[html.H4("Experiments", style={"margin": "0 0 8px 0"}), html.Div(id="experiments")],
                    ),
                    html.Div(
                        style=CARD,
                        children=[html.H4(id="workers-title", style={"margin": "0 0 8px 0"}), html.Div(id="workers")],
                    ),
                ],
            ),
            html.Div(
                style=CARD,
                children=[
                    html.Div(
                        style={"display": "flex", "gap": "12px", "alignItems": "center"},
                        children=[
                            html.B("Experiment"),
                            dcc.Dropdown(
                                id="experiment",
                                placeholder="latest running (automatic)",
                                style={"width": "320px"},
                            ),
                            html.B("Curve"),
                            dcc.Dropdown(id="metric", placeholder="automatic (score first)", style={"width": "260px"}),
                            html.B("Smoothing"),
                            dcc.Dropdown(
                                id="window",
                                placeholder="automatic",
                                options=[{"label": "none (as published)", "value": 1}]
                                + [{"label": f"moving average of {k}", "value": k} for k in (5, 10, 25, 50, 100, 250)],
                                style={"width": "240px"},
                            ),
                        ],
                    ),
                    html.Div(id="progress", style={"marginTop": "10px"}),
                    dcc.Graph(id="curve-graph", config={"displaylogo": False}),
                ],
            ),
            html.Div(
                style={"display": "grid", "gridTemplateColumns": "1fr 1fr", "gap": "14px"},
                children=[
                    html.Div(style=CARD, children=[dcc.Graph(id="throughput-graph", config={"displayModeBar": False})]),
                    html.Div(style=CARD, children=[dcc.Graph(id="outcome-graph", config={"displayModeBar": False})]),
                ],
            ),
        ],
    )

    @app.callback(
        Output("conn", "children"),
        Output("experiments", "children"),
        Output("workers-title", "children"),
        Output("workers", "children"),
        Output("experiment", "options"),
        Output("metric", "options"),
        Output("progress", "children"),
        Output("curve-graph", "figure"),
        Output("throughput-graph", "figure"),
        Output("outcome-graph", "figure"),
        Input("tick", "n_intervals"),
        Input("experiment", "value"),
        Input("metric", "value"),
        Input("window", "value"),
    )
    def update(_n: Any, chosen: Optional[str], metric: Optional[str], window: Optional[int]):
        monitor.watched = chosen
        id = chosen or monitor.default_experiment()
        snap = monitor.snapshot(id)
        conn = (
            f"· {snap['events']} progress events"
            if not snap["error"]
            else f"· {snap['error']}"
        )
        return (
            conn,
            _experiments_table(snap["experiments"], id),
            f"Workers alive: {len(snap['workers'])}",
            html.Ul([html.Li(w) for w in snap["workers"]], style={"margin": 0, "paddingLeft": "18px"})
            if snap["workers"]
            else html.I("no live worker tokens"),
            [{"label": f"{e['id']} ({e.get('state', '?')})", "value": e["id"]} for e in snap["experiments"]],
            [{"label": m, "value": m} for m in metrics(snap["curves"])],
            _progress(snap["experiment"]),
            curves_figure(snap["curves"], metric, window),
            throughput_figure(snap["stats"]),
            outcomes_figure(snap["outcomes"]),
        )

    return app


def _experiments_table(exps: List[Dict[str, Any]], selected: Optional[str]):
    if not exps:
        return html.I("no experiments yet: submit one with `prehend submit smoke`")
    head = ["id", "name", "kind", "state", "phase", "done / total", "failed", "elapsed"]
    rows = []
    for e in exps[:12]:
        state = e.get("state", "?")
        rows.append(
            html.Tr(
                style={"background": "#eef4fb" if e["id"] == selected else "transparent"},
                children=[
                    html.Td(e["id"], className="exp-id"),
                    html.Td(e.get("name", "")),
                    html.Td(e.get("kind", "")),
                    html.Td(
                        state,
                        className="exp-state",
                        style={"color": STATE_COLORS.get(state, "#333"), "fontWeight": 600},
                    ),
                    html.Td(e.get("phase", "")),
                    html.Td(f"{e.get('done', 0)} / {e.get('total', 0)}"),
                    html.Td(str(e.get("failed", 0))),
                    html.Td(f"{e.get('elapsed_s', 0.0):.1f} s"),
                ],
            )
        )
    cell = {"textAlign": "left", "padding": "3px 12px 3px 0", "borderBottom": "1px solid #ddd"}
    return html.Table(
        style={"borderCollapse": "collapse", "width": "100%", "fontSize": "14px"},
        children=[html.Thead(html.Tr([html.Th(h, style=cell) for h in head])), html.Tbody(rows)],
    )


def _progress(e: Optional[Dict[str, Any]]):
    if not e:
        return html.I("no experiment selected")
    done, total = e.get("done", 0), max(1, e.get("total", 0))
    pct = 100.0 * done / total
    state = e.get("state", "?")
    scores = e.get("scores") or {}
    return html.Div(
        [
            html.Div(
                [
                    html.B(e["id"], id="selected-id"),
                    html.Span(f"  {state}", style={"color": STATE_COLORS.get(state, "#333"), "fontWeight": 600}),
                    html.Span(f"  phase {e.get('phase', '')}  ·  {done} / {e.get('total', 0)} trials  ·  "
                              f"{e.get('failed', 0)} failed  ·  {e.get('elapsed_s', 0.0):.1f} s"),
                ]
            ),
            html.Div(
                style={"background": "#e5e7eb", "borderRadius": "4px", "height": "12px", "margin": "6px 0"},
                children=html.Div(
                    id="progress-bar",
                    style={
                        "width": f"{pct:.1f}%",
                        "height": "12px",
                        "borderRadius": "4px",
                        "background": STATE_COLORS.get(state, "#1f77b4"),
                    },
                ),
            ),
            html.Div(
                "  ·  ".join(f"{k} = {v:.3g}" for k, v in scores.items()),
                style={"color": "#444", "fontSize": "13px"},
            ),
            html.Div(f"error: {e['error']}", style={"color": STATE_COLORS["failed"]}) if e.get("error") else None,
        ]
    )
