//! Renders any report [`Document`]: `report.md` (the blocks in order) with one PNG per figure,
//! and tables for the terminal. Nothing here knows an experiment kind.
//!
//! Figures: each [`Figure`] is one image of `columns × panel_width` by
//! `rows × panel_height + legend` pixels ([`figure_size`]); the legend strip under the panels
//! lists every labelled series of the figure once. Lines, dashes and points are clipped to the
//! panel's ranges, non-finite points are skipped (a line breaks there), bands are drawn first
//! and translucent.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use prehend_protocol::report::{Block, Document, Figure, Panel, Series, Style, Table, palette};

/// Writes `report.md` and every figure's PNG into `out` (created if needed); returns the
/// Markdown file's path. `report.md` holds the document's title as its level-1 heading, then
/// `header` (Markdown the caller adds, e.g. status facts the document does not carry), then the
/// blocks.
pub fn write(doc: &Document, header: &str, out: &Path) -> anyhow::Result<PathBuf> {
    doc.validate().context("the report document is invalid")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for fig in doc.figures() {
        let path = out.join(&fig.file);
        draw_figure(fig, &path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("drawing {}", path.display()))?;
    }
    let path = out.join("report.md");
    std::fs::write(&path, markdown(doc, header))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Draws one figure into `path` (a PNG), outside a report.
pub fn figure_png(fig: &Figure, path: &Path) -> anyhow::Result<()> {
    fig.validate().context("the figure is invalid")?;
    draw_figure(fig, path)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("drawing {}", path.display()))
}

/// The Markdown text of `report.md`.
pub fn markdown(doc: &Document, header: &str) -> String {
    let mut s = format!("# {}\n\n", one_line(&doc.title));
    if !header.trim().is_empty() {
        let _ = write!(s, "{}\n\n", header.trim());
    }
    for b in &doc.blocks {
        match b {
            Block::Heading { level, text } => {
                let hashes = "#".repeat(usize::from((*level).clamp(1, 6)));
                let _ = write!(s, "{hashes} {}\n\n", one_line(text));
            }
            Block::Text(t) => {
                if !t.trim().is_empty() {
                    let _ = write!(s, "{}\n\n", t.trim_end());
                }
            }
            Block::Table(t) => {
                let _ = writeln!(s, "{}", markdown_table(t));
            }
            Block::Figure(f) => {
                // The alt text names the file; the caption follows as a visible paragraph.
                let alt = f.file.trim_end_matches(".png").replace(['_', '-'], " ");
                let _ = write!(s, "![{alt}]({})\n\n", f.file);
                if !f.caption.trim().is_empty() {
                    let _ = write!(s, "{}\n\n", f.caption.trim_end());
                }
            }
        }
    }
    let trimmed = s.trim_end().len();
    s.truncate(trimmed);
    s.push('\n');
    s
}

fn one_line(s: &str) -> String {
    s.replace(['\r', '\n'], " ")
}

fn md_cell(s: &str) -> String {
    one_line(s).replace('|', "\\|")
}

/// A GitHub-flavoured Markdown table (first column left-aligned, the others right-aligned),
/// its caption as a paragraph above it.
pub fn markdown_table(t: &Table) -> String {
    let mut s = String::new();
    if let Some(c) = t.caption.as_deref().filter(|c| !c.trim().is_empty()) {
        let _ = write!(s, "{}\n\n", c.trim_end());
    }
    let row = |cells: &[String]| {
        let v: Vec<String> = cells.iter().map(|c| md_cell(c)).collect();
        format!("| {} |\n", v.join(" | "))
    };
    s.push_str(&row(&t.header));
    let rule: Vec<&str> = (0..t.header.len())
        .map(|i| if i == 0 { "---" } else { "---:" })
        .collect();
    let _ = writeln!(s, "|{}|", rule.join("|"));
    for r in &t.rows {
        s.push_str(&row(r));
    }
    s
}

/// The table for a terminal: aligned columns two spaces apart (the first left-aligned, the
/// others right-aligned), the caption on a line above. Cells beyond the header are dropped.
pub fn text_table(t: &Table) -> String {
    let n = t.header.len();
    let len = |s: &str| one_line(s).chars().count();
    let mut widths = vec![0usize; n];
    for r in std::iter::once(&t.header).chain(&t.rows) {
        for (w, c) in widths.iter_mut().zip(r) {
            *w = (*w).max(len(c));
        }
    }
    let mut s = String::new();
    if let Some(c) = t.caption.as_deref().filter(|c| !c.trim().is_empty()) {
        let _ = writeln!(s, "{}", one_line(c));
    }
    for r in std::iter::once(&t.header).chain(&t.rows) {
        let mut line = String::new();
        for (i, w) in widths.iter().enumerate() {
            let c = one_line(r.get(i).map_or("", String::as_str));
            if i > 0 {
                line.push_str("  ");
            }
            let pad = " ".repeat(w - c.chars().count());
            if i == 0 {
                line.push_str(&c);
                line.push_str(&pad);
            } else {
                line.push_str(&pad);
                line.push_str(&c);
            }
        }
        let _ = writeln!(s, "{}", line.trim_end());
    }
    s
}

// ---------------------------------------------------------------------------------------------
// Figures

type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

const FONT: &str = "sans-serif";
const TITLE_PT: u32 = 18;
const LABEL_PT: u32 = 13;
const DESC_PT: u32 = 14;
/// The legend strip: entry text size, row height, padding around the rows, swatch width, the
/// gap from swatch to text and the space after an entry.
const LEGEND_PT: u32 = 15;
const LEGEND_ROW: u32 = 26;
const LEGEND_PAD: u32 = 10;
const SWATCH: u32 = 32;
const SWATCH_GAP: u32 = 6;
const ENTRY_GAP: u32 = 28;
/// Opacity of band fills.
const BAND_ALPHA: f64 = 0.2;

fn colour(c: u8) -> RGBColor {
    let [r, g, b] = palette::rgb(c);
    RGBColor(r, g, b)
}

fn width_px(s: &Series) -> u32 {
    s.width.clamp(1, 8)
}

/// What tells legend entries apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Line,
    Dashed,
    Points,
    Band,
}

fn kind(s: &Style) -> Kind {
    match s {
        Style::Line => Kind::Line,
        Style::Dashed => Kind::Dashed,
        Style::Points => Kind::Points,
        Style::Band { .. } => Kind::Band,
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    label: String,
    colour: u8,
    kind: Kind,
    width: u32,
    /// Position in the strip: row and left edge.
    row: u32,
    x: u32,
}

fn text_width(text: &str) -> u32 {
    FontDesc::new(
        FontFamily::Name(FONT),
        f64::from(LEGEND_PT),
        FontStyle::Normal,
    )
    .box_size(text)
    .map(|(w, _)| w)
    .unwrap_or_else(|_| 9 * text.chars().count() as u32)
}

/// The figure's legend entries, laid out left to right in rows of the figure's width.
fn legend(fig: &Figure) -> Vec<Entry> {
    let width = fig.columns * fig.panel_width;
    let mut out: Vec<Entry> = Vec::new();
    let (mut row, mut x) = (0u32, LEGEND_PAD);
    for s in fig.panels.iter().flat_map(|p| &p.series) {
        let label = one_line(s.label.trim());
        if label.is_empty() {
            continue;
        }
        let (k, w) = (kind(&s.style), width_px(s));
        if out
            .iter()
            .any(|e| e.label == label && e.colour == s.colour && e.kind == k && e.width == w)
        {
            continue;
        }
        let ew = SWATCH + SWATCH_GAP + text_width(&label);
        if x > LEGEND_PAD && x + ew > width.saturating_sub(LEGEND_PAD) {
            row += 1;
            x = LEGEND_PAD;
        }
        out.push(Entry {
            label,
            colour: s.colour,
            kind: k,
            width: w,
            row,
            x,
        });
        x += ew + ENTRY_GAP;
    }
    out
}

fn legend_height(entries: &[Entry]) -> u32 {
    match entries.last() {
        None => 0,
        Some(e) => (e.row + 1) * LEGEND_ROW + 2 * LEGEND_PAD,
    }
}

/// The PNG's size in pixels: `columns × panel_width` wide, `rows × panel_height` plus the
/// legend strip (none when no series has a label) high.
pub fn figure_size(fig: &Figure) -> (u32, u32) {
    (
        fig.columns * fig.panel_width,
        fig.rows() * fig.panel_height + legend_height(&legend(fig)),
    )
}

fn draw_figure(fig: &Figure, path: &Path) -> DrawResult {
    let size = figure_size(fig);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let grid_h = fig.rows() * fig.panel_height;
    let (grid, strip) = root.split_vertically(grid_h);
    let cells = grid.split_evenly((fig.rows() as usize, fig.columns as usize));
    for (cell, panel) in cells.iter().zip(&fig.panels) {
        draw_panel(cell, panel)?;
    }
    draw_legend(&strip, &legend(fig))?;
    root.present()?;
    Ok(())
}

fn draw_legend(area: &DrawingArea<BitMapBackend<'_>, Shift>, entries: &[Entry]) -> DrawResult {
    let font = (FONT, LEGEND_PT)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for e in entries {
        let c = colour(e.colour);
        let x = e.x as i32;
        let yc = (LEGEND_PAD + e.row * LEGEND_ROW + LEGEND_ROW / 2) as i32;
        let sw = SWATCH as i32;
        let line = c.stroke_width(e.width);
        match e.kind {
            Kind::Line => area.draw(&PathElement::new(vec![(x, yc), (x + sw, yc)], line))?,
            Kind::Dashed => {
                for (a, b) in [(0, 9), (12, 20), (23, sw)] {
                    area.draw(&PathElement::new(vec![(x + a, yc), (x + b, yc)], line))?;
                }
            }
            Kind::Points => {
                for dx in [sw / 4, 3 * sw / 4] {
                    area.draw(&Circle::new((x + dx, yc), e.width as i32, c.filled()))?;
                }
            }
            Kind::Band => area.draw(&Rectangle::new(
                [(x, yc - 7), (x + sw, yc + 7)],
                c.mix(BAND_ALPHA).filled(),
            ))?,
        }
        area.draw(&Text::new(
            e.label.clone(),
            (x + sw + SWATCH_GAP as i32, yc),
            font.clone(),
        ))?;
    }
    Ok(())
}

/// An axis range: the given one, or the finite values' extent with 5% padding.
fn axis_range(given: Option<[f64; 2]>, values: impl Iterator<Item = f64>) -> (f64, f64) {
    if let Some([lo, hi]) = given {
        return (lo, hi);
    }
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 * lo.abs().max(1.0) {
        let pad = (0.1 * lo.abs()).max(0.5);
        return (lo - pad, hi + pad);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// Tick labels with as many decimals as about ten ticks over `span` need.
fn tick(v: f64, span: f64) -> String {
    let step = span / 10.0;
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10().floor()).clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// The visible box of a chart.
#[derive(Debug, Clone, Copy)]
struct View {
    x: (f64, f64),
    y: (f64, f64),
}

impl View {
    fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x.0 && p[0] <= self.x.1 && p[1] >= self.y.0 && p[1] <= self.y.1
    }

    /// Liang–Barsky: the part of segment a→b inside the box; an unclipped end is returned
    /// exactly.
    fn clip(&self, a: [f64; 2], b: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
        let d = [b[0] - a[0], b[1] - a[1]];
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [
            (-d[0], a[0] - self.x.0),
            (d[0], self.x.1 - a[0]),
            (-d[1], a[1] - self.y.0),
            (d[1], self.y.1 - a[1]),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if t0 > t1 {
            return None;
        }
        let at = |t: f64| [a[0] + t * d[0], a[1] + t * d[1]];
        Some((
            if t0 == 0.0 { a } else { at(t0) },
            if t1 == 1.0 { b } else { at(t1) },
        ))
    }

    /// The polylines through the finite points, clipped to the box (a line breaks at a
    /// non-finite point and where it leaves the box).
    fn polylines(&self, points: &[[f64; 2]]) -> Vec<Vec<(f64, f64)>> {
        let mut out = Vec::new();
        let mut cur: Vec<(f64, f64)> = Vec::new();
        let mut prev: Option<[f64; 2]> = None;
        let flush = |cur: &mut Vec<(f64, f64)>, out: &mut Vec<Vec<(f64, f64)>>| {
            if cur.len() >= 2 {
                out.push(std::mem::take(cur));
            } else {
                cur.clear();
            }
        };
        for &p in points {
            if !(p[0].is_finite() && p[1].is_finite()) {
                flush(&mut cur, &mut out);
                prev = None;
                continue;
            }
            if let Some(q) = prev {
                match self.clip(q, p) {
                    Some((a, b)) => {
                        // The line goes on only if neither this segment's start nor the
                        // previous segment's end was clipped.
                        if a != q || cur.last() != Some(&(q[0], q[1])) {
                            flush(&mut cur, &mut out);
                            cur.push((a[0], a[1]));
                        }
                        cur.push((b[0], b[1]));
                    }
                    None => flush(&mut cur, &mut out),
                }
            }
            prev = Some(p);
        }
        flush(&mut cur, &mut out);
        out
    }

    /// The band's polygons (one per run of finite points), clamped to the box.
    fn band_polygons(&self, points: &[[f64; 2]], upper: &[f64]) -> Vec<Vec<(f64, f64)>> {
        let clamp = |x: f64, y: f64| (x.clamp(self.x.0, self.x.1), y.clamp(self.y.0, self.y.1));
        let mut out = Vec::new();
        let mut run: Vec<(f64, f64, f64)> = Vec::new();
        let mut flush = |run: &mut Vec<(f64, f64, f64)>| {
            if run.len() >= 2 {
                let mut poly: Vec<(f64, f64)> = run.iter().map(|p| clamp(p.0, p.2)).collect();
                poly.extend(run.iter().rev().map(|p| clamp(p.0, p.1)));
                out.push(poly);
            }
            run.clear();
        };
        for (p, u) in points.iter().zip(upper) {
            if p[0].is_finite() && p[1].is_finite() && u.is_finite() {
                run.push((p[0], p[1], *u));
            } else {
                flush(&mut run);
            }
        }
        flush(&mut run);
        out
    }
}

fn draw_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &Panel) -> DrawResult {
    let xs = p.series.iter().flat_map(|s| s.points.iter().map(|q| q[0]));
    let ys = p.series.iter().flat_map(|s| {
        let upper: &[f64] = match &s.style {
            Style::Band { upper } => upper,
            _ => &[],
        };
        s.points.iter().map(|q| q[1]).chain(upper.iter().copied())
    });
    let view = View {
        x: axis_range(p.x_range, xs),
        y: axis_range(p.y_range, ys),
    };
    let mut chart = ChartBuilder::on(area)
        .caption(one_line(&p.title), (FONT, TITLE_PT))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(58)
        .build_cartesian_2d(view.x.0..view.x.1, view.y.0..view.y.1)?;
    let (xspan, yspan) = (view.x.1 - view.x.0, view.y.1 - view.y.0);
    let fx = |v: &f64| tick(*v, xspan);
    let fy = |v: &f64| tick(*v, yspan);
    chart
        .configure_mesh()
        .x_desc(one_line(&p.x_label))
        .y_desc(one_line(&p.y_label))
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style((FONT, LABEL_PT))
        .axis_desc_style((FONT, DESC_PT))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    // Bands underneath, then the rest in order.
    for s in &p.series {
        if let Style::Band { upper } = &s.style {
            let fill = colour(s.colour).mix(BAND_ALPHA).filled();
            for poly in view.band_polygons(&s.points, upper) {
                chart.draw_series(std::iter::once(Polygon::new(poly, fill)))?;
            }
        }
    }
    for s in &p.series {
        let c = colour(s.colour);
        let w = width_px(s);
        match &s.style {
            Style::Band { .. } => {}
            Style::Line => {
                for line in view.polylines(&s.points) {
                    chart.draw_series(LineSeries::new(line, c.stroke_width(w)))?;
                }
            }
            Style::Dashed => {
                for line in view.polylines(&s.points) {
                    let (dash, gap) = (6 + 2 * w as i32, 3 + 2 * w as i32);
                    chart.draw_series(DashedLineSeries::new(line, dash, gap, c.stroke_width(w)))?;
                }
            }
            Style::Points => {
                chart.draw_series(
                    s.points
                        .iter()
                        .filter(|q| view.contains(**q))
                        .map(|q| Circle::new((q[0], q[1]), w as i32, c.filled())),
                )?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use prehend_protocol::report::palette::{BLUE, GREEN, GREY, ORANGE, RED};

    /// Width and height from a PNG's IHDR chunk.
    fn png_size(path: &Path) -> (u32, u32) {
        let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(b.len() > 24, "{}: too short", path.display());
        assert_eq!(
            &b[..8],
            b"\x89PNG\r\n\x1a\n",
            "{}: not a PNG",
            path.display()
        );
        assert_eq!(&b[12..16], b"IHDR");
        let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        (be(16), be(20))
    }

    fn series(label: &str, colour: u8, style: Style, width: u32, pts: &[[f64; 2]]) -> Series {
        Series {
            label: label.into(),
            colour,
            style,
            width,
            points: pts.to_vec(),
        }
    }

    fn table(caption: Option<&str>) -> Table {
        Table {
            caption: caption.map(Into::into),
            header: vec!["object".into(), "n".into(), "mean | score".into()],
            rows: vec![
                vec!["all".into(), "1500".into(), "0.930".into()],
                vec!["tri-prism".into(), "5".into(), "–".into()],
            ],
        }
    }

    fn sample() -> Document {
        let curve: Vec<[f64; 2]> = (0..50)
            .map(|i| [f64::from(i), (f64::from(i) / 8.0).sin()])
            .collect();
        let panel = |title: &str, series: Vec<Series>, x_range, y_range| Panel {
            title: title.into(),
            x_label: "trial of the run".into(),
            y_label: "score 1 − μ₀".into(),
            x_range,
            y_range,
            series,
        };
        Document {
            title: "Sample report".into(),
            summary: Some(table(Some("test phase"))),
            blocks: vec![
                Block::Heading {
                    level: 2,
                    text: "Results".into(),
                },
                Block::Text("Some **bold** text.\n\n* a list".into()),
                Block::Table(table(None)),
                Block::Heading {
                    level: 3,
                    text: "Figures".into(),
                },
                Block::Figure(Figure {
                    file: "every_style.png".into(),
                    caption: "Every style: a band, a line, dashes, points.".into(),
                    columns: 2,
                    panel_width: 420,
                    panel_height: 300,
                    panels: vec![
                        panel(
                            "band and line",
                            vec![
                                series(
                                    "inter-quartile range",
                                    BLUE,
                                    Style::Band {
                                        upper: curve.iter().map(|p| p[1] + 0.3).collect(),
                                    },
                                    1,
                                    &curve.iter().map(|p| [p[0], p[1] - 0.3]).collect::<Vec<_>>(),
                                ),
                                series("median", BLUE, Style::Line, 2, &curve),
                                series(
                                    "threshold",
                                    RED,
                                    Style::Dashed,
                                    1,
                                    &[[0.0, 0.7], [49.0, 0.7]],
                                ),
                            ],
                            Some([0.0, 50.0]),
                            Some([-1.5, 1.5]),
                        ),
                        panel(
                            "points, clipping, NaN",
                            vec![
                                series(
                                    "samples",
                                    ORANGE,
                                    Style::Points,
                                    3,
                                    &[[0.1, 0.2], [0.5, f64::NAN], [0.9, -0.4], [0.3, 0.1]],
                                ),
                                series(
                                    "",
                                    GREY,
                                    Style::Line,
                                    1,
                                    &[[0.0, 0.0], [1e12, -1e12], [f64::INFINITY, 0.0]],
                                ),
                                series("median", BLUE, Style::Line, 2, &[[0.0, 0.0], [1.0, 0.5]]),
                            ],
                            Some([0.0, 1.0]),
                            Some([-1.0, 1.0]),
                        ),
                        panel("empty", vec![], None, Some([0.0, 1.0])),
                    ],
                }),
                Block::Figure(Figure {
                    file: "no-legend.png".into(),
                    caption: String::new(),
                    columns: 1,
                    panel_width: 300,
                    panel_height: 200,
                    panels: vec![panel(
                        "unlabelled",
                        vec![series("", GREEN, Style::Line, 1, &curve)],
                        None,
                        None,
                    )],
                }),
            ],
        }
    }

    /// Where a test writes: a fresh temporary directory, or `$PREHEND_RENDER_OUT/<name>` to
    /// keep the output for a look.
    fn out_dir(name: &str) -> (tempfile::TempDir, PathBuf) {
        let tmp = tempfile::tempdir().unwrap();
        let out = match std::env::var_os("PREHEND_RENDER_OUT") {
            Some(keep) => PathBuf::from(keep).join(name),
            None => tmp.path().to_path_buf(),
        };
        (tmp, out)
    }

    #[test]
    fn writes_markdown_and_every_figure() {
        let (_tmp, dir) = out_dir("sample");
        let doc = sample();
        let path = write(&doc, "Experiment `x`: state **done**.\n", &dir).unwrap();
        assert_eq!(path, dir.join("report.md"));
        let md = std::fs::read_to_string(&path).unwrap();
        let expected = "# Sample report\n\n\
            Experiment `x`: state **done**.\n\n\
            ## Results\n\n\
            Some **bold** text.\n\n* a list\n\n\
            | object | n | mean \\| score |\n\
            |---|---:|---:|\n\
            | all | 1500 | 0.930 |\n\
            | tri-prism | 5 | – |\n\n\
            ### Figures\n\n\
            ![every style](every_style.png)\n\n\
            Every style: a band, a line, dashes, points.\n\n\
            ![no legend](no-legend.png)\n";
        assert_eq!(md, expected);

        let Block::Figure(fig) = &doc.blocks[4] else {
            unreachable!()
        };
        let (w, h) = png_size(&dir.join("every_style.png"));
        assert_eq!((w, h), figure_size(fig));
        // Two panel rows and one legend row of four entries (median counted once).
        assert_eq!(legend(fig).len(), 4);
        assert_eq!((w, h), (840, 600 + LEGEND_ROW + 2 * LEGEND_PAD));
        // Without labels, no legend strip.
        assert_eq!(png_size(&dir.join("no-legend.png")), (300, 200));
    }

    #[test]
    fn a_long_legend_wraps_into_rows() {
        let mut fig = match &sample().blocks[4] {
            Block::Figure(f) => f.clone(),
            _ => unreachable!(),
        };
        fig.columns = 1;
        fig.panels.truncate(1);
        fig.panels[0].series = (0..12)
            .map(|i| {
                series(
                    &format!("a rather long legend label number {i}"),
                    i as u8,
                    Style::Line,
                    1,
                    &[[0.0, 0.0], [1.0, 1.0]],
                )
            })
            .collect();
        let entries = legend(&fig);
        assert_eq!(entries.len(), 12);
        let rows = entries.last().unwrap().row + 1;
        assert!(rows >= 4, "{rows} rows");
        for e in &entries {
            assert!(e.x + SWATCH < fig.panel_width, "{e:?}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("long.png");
        draw_figure(&fig, &path).unwrap();
        assert_eq!(
            png_size(&path),
            (420, 300 + rows * LEGEND_ROW + 2 * LEGEND_PAD)
        );
    }

    #[test]
    fn refuses_an_invalid_document_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let mut doc = sample();
        if let Block::Figure(f) = &mut doc.blocks[4] {
            f.file = "../escape.png".into();
        }
        let e = write(&doc, "", &dir.path().join("out")).unwrap_err();
        assert!(format!("{e:#}").contains("file name"), "{e:#}");
        assert!(!dir.path().join("out").exists());
    }

    #[test]
    fn terminal_tables_align() {
        let t = text_table(&table(Some("test phase")));
        assert_eq!(
            t,
            "test phase\n\
             object        n  mean | score\n\
             all        1500         0.930\n\
             tri-prism     5             –\n"
        );
    }

    #[test]
    fn clipping_and_ticks() {
        let v = View {
            x: (0.0, 1.0),
            y: (0.0, 1.0),
        };
        assert_eq!(
            v.clip([0.5, 0.5], [0.7, 0.2]),
            Some(([0.5, 0.5], [0.7, 0.2]))
        );
        assert_eq!(
            v.clip([-1.0, 0.5], [2.0, 0.5]),
            Some(([0.0, 0.5], [1.0, 0.5]))
        );
        assert_eq!(v.clip([2.0, 2.0], [3.0, 3.0]), None);
        let lines = v.polylines(&[
            [0.1, 0.1],
            [0.2, 0.2],
            [0.3, f64::NAN],
            [0.4, 0.4],
            [0.5, 0.5],
            [5.0, 0.5],
            [0.6, 0.5],
        ]);
        assert_eq!(
            lines,
            vec![
                vec![(0.1, 0.1), (0.2, 0.2)],
                vec![(0.4, 0.4), (0.5, 0.5), (1.0, 0.5)],
                vec![(1.0, 0.5), (0.6, 0.5)],
            ]
        );
        assert_eq!(tick(200.0, 1600.0), "200");
        assert_eq!(tick(-0.8, 2.0), "-0.8");
        assert_eq!(tick(-0.0001, 2.0), "0.0");
        assert_eq!(tick(0.05, 0.2), "0.05");
        assert_eq!(axis_range(None, [f64::NAN].into_iter()), (0.0, 1.0));
        assert_eq!(axis_range(None, [2.0, 2.0].into_iter()), (1.5, 2.5));
    }

    /// A real document (a small in-process run of a learning experiment, written by the
    /// coordinator's document tests with `PREHEND_WRITE_DOCUMENT=FILE`) renders.
    #[test]
    fn renders_the_fixture_document() {
        let json = include_str!("../tests/fixtures/haptic_document.json");
        let doc: Document = serde_json::from_str(json).unwrap();
        let (_tmp, out) = out_dir("fixture");
        let out = out.as_path();
        let md = std::fs::read_to_string(write(&doc, "", out).unwrap()).unwrap();
        let figures: Vec<&Figure> = doc.figures().collect();
        assert!(figures.len() >= 3);
        for f in figures {
            assert_eq!(png_size(&out.join(&f.file)), figure_size(f), "{}", f.file);
            assert!(md.contains(&format!("]({})", f.file)));
        }
        assert!(!text_table(doc.summary.as_ref().unwrap()).is_empty());
    }
}
