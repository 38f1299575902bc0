//! The `vision` report: coverage and errors modulo symmetry per object and method beside the
//! paper's, the paired t-tests, the error histograms (Fig. 7a), and the first learned
//! constellations drawn on the edgels of the images they came from (Fig. 1).

use prehend_protocol::report::{Block, Document, Figure, Panel, Series, Style, Table, palette};

use super::{METHODS, Vision, mean_sd};

const BIN_DEG: f64 = 10.0;

fn histogram(errors: &[f64]) -> Vec<[f64; 2]> {
    let bins = (180.0 / BIN_DEG) as usize;
    let mut counts = vec![0usize; bins];
    for e in errors {
        counts[((e / BIN_DEG) as usize).min(bins - 1)] += 1;
    }
    let n = errors.len().max(1) as f64;
    counts
        .iter()
        .enumerate()
        .map(|(b, c)| [(b as f64 + 0.5) * BIN_DEG, *c as f64 / n])
        .collect()
}

fn colour(method: &str) -> u8 {
    match method {
        "filtered" => palette::BLUE,
        "unfiltered" => palette::ORANGE,
        _ => palette::GREY,
    }
}

pub fn document(v: &Vision) -> Document {
    let t = v.table();
    if let (true, Some(g)) = (t.objects.is_empty(), v.grasp()) {
        // Part (a) alone: its scores table is the summary.
        let blocks = g.blocks();
        let summary = blocks.iter().find_map(|b| match b {
            Block::Table(t) => Some(t.clone()),
            _ => None,
        });
        return Document {
            title: "Vision: grasp choice from an image (seed 000)".into(),
            summary,
            blocks,
        };
    }
    let mut rows = Vec::new();
    let mut tests = Vec::new();
    for (object, r) in t.objects.iter().zip(v.results()) {
        for method in METHODS {
            let (errors, n) = r.covered_errors(method);
            let cell = match mean_sd(&errors) {
                Some((m, sd)) => format!("{m:.1} ± {sd:.1}"),
                None => "–".into(),
            };
            let constellations = match method {
                "random" => "–".into(),
                _ => {
                    let per: Vec<f64> = r
                        .splits
                        .iter()
                        .map(|s| {
                            f64::from(if method == "filtered" {
                                s.filtered.constellations
                            } else {
                                s.unfiltered.constellations
                            })
                        })
                        .collect();
                    mean_sd(&per).map_or("–".into(), |(m, _)| format!("{m:.0}"))
                }
            };
            rows.push(vec![
                object.name().into(),
                method.into(),
                format!("{}/{n}", errors.len()),
                cell,
                constellations,
            ]);
        }
        let (test, pairs) = r.paired_test();
        tests.push(vec![
            object.name().into(),
            pairs.to_string(),
            test.map_or("–".into(), |t| format!("{:+.2}", t.mean_difference)),
            test.map_or("–".into(), |t| format!("{:.2}", t.t)),
            test.map_or("–".into(), |t| format!("{:.2e}", t.p)),
        ]);
    }
    let summary = Table {
        caption: Some(format!(
            "Aspect error modulo symmetry (degrees, mean ± SD over the covered test images of {} splits × {} test images; {} images per object)",
            t.splits, t.test_images, t.images
        )),
        header: vec![
            "object".into(),
            "method".into(),
            "covered".into(),
            "error (°)".into(),
            "constellations".into(),
        ],
        rows,
    };
    let t_table = Table {
        caption: Some(
            "Filtered against unfiltered: paired two-tailed t-test over the test images both cover (difference = filtered − unfiltered, degrees)"
                .into(),
        ),
        header: vec![
            "object".into(),
            "pairs".into(),
            "mean difference".into(),
            "t".into(),
            "p".into(),
        ],
        rows: tests,
    };
    let mut blocks = vec![
        Block::Text(
            "Seed 004, part A. The paper: filtered and unfiltered both cover 3,556 of 4,000 test images; errors filtered < unfiltered < random, with the largest gain on the complex objects and the spray bottle worst; paired t-tests block p < 0.05, cup p < 10⁻³, mug p < 10⁻⁴. docs/vision.md lists every departure and parameter.".into(),
        ),
        Block::Table(summary.clone()),
        Block::Table(t_table),
    ];
    let pooled = |method: &str| -> Vec<f64> {
        v.results()
            .iter()
            .flat_map(|r| r.covered_errors(method).0)
            .collect()
    };
    let hist_panel = |title: String, errors: &dyn Fn(&str) -> Vec<f64>| Panel {
        title,
        x_label: "error modulo symmetry (°)".into(),
        y_label: "fraction of covered test images".into(),
        x_range: Some([0.0, 180.0]),
        y_range: None,
        series: METHODS
            .iter()
            .map(|m| Series {
                label: (*m).into(),
                colour: colour(m),
                style: Style::Line,
                width: 2,
                points: histogram(&errors(m)),
            })
            .collect(),
    };
    let mut panels = vec![hist_panel("all objects".into(), &pooled)];
    for (object, r) in t.objects.iter().zip(v.results()) {
        panels.push(hist_panel(object.name().into(), &|m: &str| {
            r.covered_errors(m).0
        }));
    }
    blocks.push(Block::Figure(Figure {
        file: "aspect_errors.png".into(),
        caption: format!(
            "Error histograms ({BIN_DEG}° bins) per method, pooled over the objects and per object (the paper's Fig. 7a)."
        ),
        columns: 3.min(panels.len() as u32),
        panel_width: 520,
        panel_height: 380,
        panels,
    }));
    let mut drawings = Vec::new();
    for (object, r) in t.objects.iter().zip(v.results()) {
        for d in r.drawings.iter().take(4) {
            let size = f64::from(d.size);
            let series = drawn_constellation(
                d.size,
                &d.edgels,
                &d.elements,
                ["edgels of the source image", "constellation's edgels"],
            );
            drawings.push(Panel {
                title: format!(
                    "{} #{} (image {}, aspect {:.2}, {:.2}, {:.2})",
                    object.name(),
                    d.chain,
                    d.source,
                    d.aspect[0],
                    d.aspect[1],
                    d.aspect[2]
                ),
                x_label: "x (px)".into(),
                y_label: "y (px, up)".into(),
                x_range: Some([0.0, size]),
                y_range: Some([0.0, size]),
                series,
            });
        }
    }
    if !drawings.is_empty() {
        blocks.push(Block::Figure(Figure {
            file: "constellations.png".into(),
            caption: "The first constellations of each object's model on the edgels of the image each was sampled from (dashed: offsets from the first element, which fix the constellation's rotation)."
                .into(),
            columns: 4.min(drawings.len() as u32),
            panel_width: 400,
            panel_height: 400,
            panels: drawings,
        }));
    }
    if let Some(g) = v.grasp() {
        blocks.extend(g.blocks());
    }
    Document {
        title: "Vision: aspect recognition (seed 004, part A) and grasp choice (seed 000)".into(),
        summary: Some(summary),
        blocks,
    }
}

/// A constellation drawn on its image: the image's edgels (grey), dashed offsets from the
/// first element to the others (which fix its rotation), and its elements (red). Pixels have
/// y down; the panel has y up.
pub(super) fn drawn_constellation(
    size: u32,
    edgels: &[[u16; 2]],
    elements: &[[u16; 2]],
    [edgel_label, element_label]: [&str; 2],
) -> Vec<Series> {
    let flip = |p: &[u16; 2]| flipped(size, [f64::from(p[0]), f64::from(p[1])]);
    let mut series = vec![Series {
        label: edgel_label.into(),
        colour: palette::GREY,
        style: Style::Points,
        width: 1,
        points: edgels.iter().map(flip).collect(),
    }];
    if let Some(first) = elements.first() {
        for e in &elements[1..] {
            series.push(Series {
                label: String::new(),
                colour: palette::RED,
                style: Style::Dashed,
                width: 1,
                points: vec![flip(first), flip(e)],
            });
        }
    }
    series.push(Series {
        label: element_label.into(),
        colour: palette::RED,
        style: Style::Points,
        width: 4,
        points: elements.iter().map(flip).collect(),
    });
    series
}

/// A pixel (x right, y down) in a panel's frame (y up).
pub(super) fn flipped(size: u32, [x, y]: [f64; 2]) -> [f64; 2] {
    [x, f64::from(size) - y]
}
