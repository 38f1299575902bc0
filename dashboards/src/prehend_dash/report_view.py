"""`prehend-dash report`: an experiment's report figures (for `adaptation`, its rounds:
ranges of motion, force-closure time and contact error by round, and a mixture's components)
and its tables, as a PNG drawn with matplotlib from the report document the coordinator
serves on ``<prefix>/experiments/<id>/report``. Works for every kind: it draws whatever panels
the document declares."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, List

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from prehend_client import Client  # noqa: E402

# The report palette (protocol/src/report.rs, `palette::RGB`).
PALETTE = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (0, 0, 0),
]


def _colour(i: int) -> tuple:
    r, g, b = PALETTE[i % len(PALETTE)]
    return (r / 255, g / 255, b / 255)


def figures(doc: Dict[str, Any]) -> List[Dict[str, Any]]:
    return [b["figure"] for b in doc.get("blocks", []) if isinstance(b, dict) and "figure" in b]


def tables(doc: Dict[str, Any]) -> List[Dict[str, Any]]:
    return [b["table"] for b in doc.get("blocks", []) if isinstance(b, dict) and "table" in b]


def draw_panel(ax: Any, panel: Dict[str, Any]) -> None:
    for s in panel["series"]:
        xs = [p[0] for p in s["points"]]
        ys = [p[1] for p in s["points"]]
        c = _colour(s["colour"])
        label = s["label"] or None
        style = s["style"]
        if style == "points":
            ax.scatter(xs, ys, s=8, color=c, label=label)
        elif isinstance(style, dict) and "band" in style:
            ax.fill_between(xs, ys, style["band"]["upper"], color=c, alpha=0.2, label=label)
        else:
            ax.plot(xs, ys, color=c, lw=max(1, s["width"]) * 0.9, ls="--" if style == "dashed" else "-", label=label)
    ax.set_title(panel["title"], fontsize=11)
    ax.set_xlabel(panel["x_label"], fontsize=9)
    ax.set_ylabel(panel["y_label"], fontsize=9)
    if panel.get("x_range"):
        ax.set_xlim(*panel["x_range"])
    if panel.get("y_range"):
        ax.set_ylim(*panel["y_range"])
    ax.grid(alpha=0.3)
    if any(s["label"] for s in panel["series"]):
        ax.legend(fontsize=7, loc="best")


def render(doc: Dict[str, Any], out: Path) -> Path:
    """Every figure's panels, then the first table, on one page."""
    panels = [p for f in figures(doc) for p in f["panels"]]
    cols = 2
    rows = max(1, (len(panels) + cols - 1) // cols) + 1
    fig = plt.figure(figsize=(13, 4.4 * rows))
    fig.suptitle(doc.get("title", "report"), fontsize=14)
    for i, p in enumerate(panels):
        draw_panel(fig.add_subplot(rows, cols, i + 1), p)
    ts = tables(doc)
    ax = fig.add_subplot(rows, 1, rows)
    ax.set_axis_off()
    if ts:
        t = ts[0]
        tab = ax.table(cellText=t["rows"], colLabels=t["header"], loc="center", cellLoc="center")
        tab.auto_set_font_size(False)
        tab.set_fontsize(7)
        tab.scale(1, 1.3)
        if t.get("caption"):
            ax.set_title(t["caption"], fontsize=8, wrap=True)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def report_png(client: Client, id: str, out: Path) -> Path:
    return render(client.report(id), out)
