//! An experiment's report as data: a [`Document`] of headings, Markdown text, tables and figures.
//!
//! Each experiment kind builds its document (everything kind-specific: which numbers, which
//! curves, which words); `prehend report` renders any document the same way: a `report.md`
//! with the blocks in order and one PNG per [`Figure`], and [`Document::summary`] as an aligned
//! table on the terminal (`prehend up`'s closing summary).
//!
//! The types are plain serde data (externally tagged enums, every field always present), so a
//! document travels as JSON (`prehend/experiments/<id>/report`) or postcard alike. JSON cannot
//! carry NaN or ±∞ (serde_json writes `null`, which does not decode back into a number):
//! builders should leave non-finite points out. The renderer skips any it meets.
//!
//! ```json
//! {"title": "Haptic experiment report",
//!  "summary": {"caption": null, "header": ["object", "n"], "rows": [["all", "1500"]]},
//!  "blocks": [{"heading": {"level": 2, "text": "Test phase"}},
//!             {"text": "`learned` pools every run's greedy policy."},
//!             {"table": {"caption": null, "header": ["arm", "n"], "rows": [["learned", "1500"]]}},
//!             {"figure": {"file": "learning_curves.png", "caption": "Learning curves.",
//!                         "columns": 2, "panel_width": 600, "panel_height": 450,
//!                         "panels": [{"title": "score", "x_label": "trial", "y_label": "score",
//!                                     "x_range": [0.0, 1600.0], "y_range": null,
//!                                     "series": [{"label": "median", "colour": 0, "style": "line",
//!                                                 "width": 2, "points": [[10.0, 0.5]]}]}]}}]}
//! ```

use serde::{Deserialize, Serialize};

use crate::ProtocolError;

/// A whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Document {
    /// The report's title (the Markdown file's level-1 heading).
    pub title: String,
    /// The short table `prehend up` prints on the terminal when the experiment ends.
    pub summary: Option<Table>,
    pub blocks: Vec<Block>,
}

/// One block of the report, in reading order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Block {
    /// A section heading; `level` 1–6 (the title is level 1, so sections start at 2).
    Heading {
        level: u8,
        text: String,
    },
    /// A Markdown paragraph (or several, or a list), written as is.
    Text(String),
    Table(Table),
    Figure(Figure),
}

/// A table of preformatted cells. In Markdown and on the terminal the first column is
/// left-aligned and the others right-aligned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// A line written above the table.
    pub caption: Option<String>,
    /// Column names; not empty.
    pub header: Vec<String>,
    /// Every row has exactly one cell per column.
    pub rows: Vec<Vec<String>>,
}

/// One PNG image: `panels` charts in a grid of `columns` columns (rows as needed), each
/// `panel_width` × `panel_height` pixels, and below them one legend strip for the whole figure
/// (every labelled series, once).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// The PNG's file name, next to `report.md`: `[a-z0-9_-]+\.png`, unique in the document.
    pub file: String,
    /// Written under the image in Markdown.
    pub caption: String,
    /// 1–16.
    pub columns: u32,
    /// 100–4000 pixels each.
    pub panel_width: u32,
    pub panel_height: u32,
    /// 1–64 panels.
    pub panels: Vec<Panel>,
}

/// One chart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// `[lo, hi]` with lo < hi; `None`: fitted to the finite data. Anything outside is clipped.
    pub x_range: Option<[f64; 2]>,
    pub y_range: Option<[f64; 2]>,
    /// Bands are drawn first, then the other series in order (later ones on top).
    pub series: Vec<Series>,
}

/// One data series of a panel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Series {
    /// The legend entry; empty: not in the legend (e.g. the 2nd..nth trace of one group).
    /// Series with the same label, colour, style kind and width share one legend entry.
    pub label: String,
    /// An index into [`palette::RGB`] (taken modulo its length).
    pub colour: u8,
    pub style: Style,
    /// Line width (`Line`, `Dashed`) or marker radius (`Points`) in pixels, 1–8 (0 counts as
    /// 1, more as 8); bands ignore it.
    pub width: u32,
    /// (x, y) points in drawing order; for a `Band`, (x, lower bound).
    pub points: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Style {
    /// A solid polyline through the points.
    Line,
    /// A dashed polyline (reference levels, model predictions).
    Dashed,
    /// A filled circle per point.
    Points,
    /// A translucent area between `points[i].y` (lower) and `upper[i]` at `points[i].x`;
    /// `upper` has one value per point.
    Band { upper: Vec<f64> },
}

/// The colours a [`Series`] can name (the "tab10" palette, then black).
pub mod palette {
    pub const BLUE: u8 = 0;
    pub const ORANGE: u8 = 1;
    pub const GREEN: u8 = 2;
    pub const RED: u8 = 3;
    pub const PURPLE: u8 = 4;
    pub const BROWN: u8 = 5;
    pub const PINK: u8 = 6;
    pub const GREY: u8 = 7;
    pub const OLIVE: u8 = 8;
    pub const CYAN: u8 = 9;
    pub const BLACK: u8 = 10;

    /// RGB of each index above.
    pub const RGB: [[u8; 3]; 11] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
        [0, 0, 0],
    ];

    /// The RGB of a palette index (modulo the palette's length).
    pub fn rgb(colour: u8) -> [u8; 3] {
        RGB[colour as usize % RGB.len()]
    }
}

/// A circle of radius `r` round (x, y) as a closed polyline, for footprints in figures.
pub fn circle(x: f64, y: f64, r: f64) -> Vec<[f64; 2]> {
    (0..=32)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 32.0;
            [x + r * a.cos(), y + r * a.sin()]
        })
        .collect()
}

/// Limits [`Document::validate`] enforces on figures.
pub const MAX_COLUMNS: u32 = 16;
pub const MAX_PANELS: usize = 64;
pub const PANEL_PIXELS: std::ops::RangeInclusive<u32> = 100..=4000;

impl Document {
    /// Checks what a renderer relies on: figure file names (`[a-z0-9_-]+\.png`, unique), grid
    /// sizes, heading levels, table shapes, band lengths and axis ranges. Non-finite points are
    /// allowed (they are not drawn).
    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |m: String| Err(ProtocolError::Invalid(m));
        if let Some(t) = &self.summary {
            t.validate("summary")?;
        }
        let mut files: Vec<&str> = Vec::new();
        for (i, b) in self.blocks.iter().enumerate() {
            match b {
                Block::Heading { level, .. } if !(1..=6).contains(level) => {
                    return bad(format!("block {i}: heading level {level} is not 1–6"));
                }
                Block::Heading { .. } | Block::Text(_) => {}
                Block::Table(t) => t.validate(&format!("block {i}"))?,
                Block::Figure(f) => {
                    f.validate()?;
                    if files.contains(&f.file.as_str()) {
                        return bad(format!("two figures write {}", f.file));
                    }
                    files.push(&f.file);
                }
            }
        }
        Ok(())
    }

    /// The document's figures, in order.
    pub fn figures(&self) -> impl Iterator<Item = &Figure> {
        self.blocks.iter().filter_map(|b| match b {
            Block::Figure(f) => Some(f),
            _ => None,
        })
    }
}

impl Table {
    fn validate(&self, what: &str) -> Result<(), ProtocolError> {
        if self.header.is_empty() {
            return Err(ProtocolError::Invalid(format!(
                "{what}: a table needs at least one column"
            )));
        }
        for (r, row) in self.rows.iter().enumerate() {
            if row.len() != self.header.len() {
                return Err(ProtocolError::Invalid(format!(
                    "{what}: table row {r} has {} cells for {} columns",
                    row.len(),
                    self.header.len()
                )));
            }
        }
        Ok(())
    }
}

/// `[a-z0-9_-]+\.png`.
pub fn valid_figure_file(name: &str) -> bool {
    name.strip_suffix(".png").is_some_and(|stem| {
        !stem.is_empty()
            && stem
                .bytes()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || matches!(c, b'_' | b'-'))
    })
}

impl Figure {
    /// Rows of the panel grid.
    pub fn rows(&self) -> u32 {
        (self.panels.len() as u32).div_ceil(self.columns.max(1))
    }

    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |m: String| {
            Err(ProtocolError::Invalid(format!(
                "figure {:?}: {m}",
                self.file
            )))
        };
        if !valid_figure_file(&self.file) {
            return bad("the file name must match [a-z0-9_-]+\\.png".into());
        }
        if !(1..=MAX_COLUMNS).contains(&self.columns) {
            return bad(format!("{} columns (1–{MAX_COLUMNS})", self.columns));
        }
        if self.panels.is_empty() || self.panels.len() > MAX_PANELS {
            return bad(format!("{} panels (1–{MAX_PANELS})", self.panels.len()));
        }
        for (w, what) in [(self.panel_width, "width"), (self.panel_height, "height")] {
            if !PANEL_PIXELS.contains(&w) {
                return bad(format!(
                    "panel {what} {w} px ({}–{})",
                    PANEL_PIXELS.start(),
                    PANEL_PIXELS.end()
                ));
            }
        }
        for (p, panel) in self.panels.iter().enumerate() {
            for (range, axis) in [(panel.x_range, "x"), (panel.y_range, "y")] {
                if let Some([lo, hi]) = range
                    && !(lo.is_finite() && hi.is_finite() && lo < hi)
                {
                    return bad(format!("panel {p}: {axis} range [{lo}, {hi}]"));
                }
            }
            for (s, series) in panel.series.iter().enumerate() {
                if let Style::Band { upper } = &series.style
                    && upper.len() != series.points.len()
                {
                    return bad(format!(
                        "panel {p}, series {s}: a band has {} upper bounds for {} points",
                        upper.len(),
                        series.points.len()
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Document {
        Document {
            title: "t".into(),
            summary: Some(Table {
                caption: None,
                header: vec!["a".into(), "b".into()],
                rows: vec![vec!["x".into(), "1".into()]],
            }),
            blocks: vec![
                Block::Heading {
                    level: 2,
                    text: "h".into(),
                },
                Block::Text("*t*".into()),
                Block::Figure(Figure {
                    file: "fig_1-a.png".into(),
                    caption: "c".into(),
                    columns: 1,
                    panel_width: 400,
                    panel_height: 300,
                    panels: vec![Panel {
                        title: "p".into(),
                        x_label: "x".into(),
                        y_label: "y".into(),
                        x_range: Some([0.0, 1.0]),
                        y_range: None,
                        series: vec![Series {
                            label: "band".into(),
                            colour: palette::BLUE,
                            style: Style::Band {
                                upper: vec![1.0, f64::NAN],
                            },
                            width: 1,
                            points: vec![[0.0, 0.0], [1.0, 0.5]],
                        }],
                    }],
                }),
            ],
        }
    }

    #[test]
    fn round_trips_and_validates() {
        let mut d = sample();
        d.validate().unwrap();
        let bytes = postcard::to_stdvec(&d).unwrap();
        let back: Document = postcard::from_bytes(&bytes).unwrap();
        // NaN != NaN: compare the encodings.
        assert_eq!(postcard::to_stdvec(&back).unwrap(), bytes);
        // JSON without the NaN.
        figure(&mut d).panels[0].series[0].style = Style::Band {
            upper: vec![1.0, 2.0],
        };
        let json = serde_json::to_string(&d).unwrap();
        assert!(
            json.contains(r#"{"heading":{"level":2,"text":"h"}}"#),
            "{json}"
        );
        assert!(
            json.contains(r#""style":{"band":{"upper":[1.0,2.0]}}"#),
            "{json}"
        );
        assert_eq!(serde_json::from_str::<Document>(&json).unwrap(), d);
    }

    fn figure(d: &mut Document) -> &mut Figure {
        match &mut d.blocks[2] {
            Block::Figure(f) => f,
            _ => unreachable!(),
        }
    }

    type Edit = fn(&mut Document);

    #[test]
    fn rejects_what_a_renderer_cannot_use() {
        assert!(valid_figure_file("learning_curves.png"));
        for f in [
            ".png",
            "a.PNG",
            "A.png",
            "../a.png",
            "a/b.png",
            "a.png.png",
            "a b.png",
            "a",
        ] {
            assert!(!valid_figure_file(f), "{f}");
        }
        let cases: [(Edit, &str); 8] = [
            (|d| figure(d).file = "../x.png".into(), "file name"),
            (
                |d| {
                    let f = figure(d).clone();
                    d.blocks.push(Block::Figure(f));
                },
                "two figures",
            ),
            (
                |d| {
                    d.blocks[0] = Block::Heading {
                        level: 7,
                        text: "h".into(),
                    }
                },
                "heading level",
            ),
            (
                |d| d.summary.as_mut().unwrap().rows[0].truncate(1),
                "1 cells for 2 columns",
            ),
            (
                |d| figure(d).panels[0].series[0].style = Style::Band { upper: vec![] },
                "0 upper bounds",
            ),
            (
                |d| figure(d).panels[0].y_range = Some([1.0, 1.0]),
                "y range",
            ),
            (|d| figure(d).columns = 0, "columns"),
            (|d| figure(d).panel_width = 100_000, "panel width"),
        ];
        for (edit, needle) in cases {
            let mut d = sample();
            edit(&mut d);
            let e = d.validate().unwrap_err().to_string();
            assert!(e.contains(needle), "{e} does not mention {needle}");
        }
    }
}
