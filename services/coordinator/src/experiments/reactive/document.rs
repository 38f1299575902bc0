//! The `reactive` report: every arm's rates with 95% intervals beside the paper's, and the palm
//! paths of the first seeds with and without fields, from above, beside the clutter.

use prehend_learn::interval::wilson95;
use prehend_protocol::kinds::reactive::ReactiveTable;
use prehend_protocol::kinds::reactive::{OBJECT_RADIUS_M, ReachCondition};
use prehend_protocol::report::{
    Block, Document, Figure, Panel, Series, Style, Table, circle, palette,
};

use prehend_learn::mcnemar::exact_p;

use super::{ArmStats, EXAMPLES, Learned, Moments, Reactive};

fn rate(k: u64, n: u64) -> String {
    match wilson95(k, n) {
        Some((lo, hi)) => format!(
            "{:.0}% [{:.0}, {:.0}]",
            100.0 * k as f64 / n as f64,
            100.0 * lo,
            100.0 * hi
        ),
        None => "–".into(),
    }
}

fn mean(m: &Moments, scale: f64) -> String {
    match (m.mean(), m.half_width()) {
        (Some(v), Some(h)) => format!("{:.1} ± {:.1}", v * scale, h * scale),
        (Some(v), None) => format!("{:.1}", v * scale),
        _ => "–".into(),
    }
}

/// A mean impulse over every reach (0 where nothing was touched), to three decimals.
fn impulse(m: &Moments) -> String {
    match (m.mean(), m.half_width()) {
        (Some(v), Some(h)) => format!("{v:.3} ± {h:.3}"),
        (Some(v), None) => format!("{v:.3}"),
        _ => "–".into(),
    }
}

fn colour(condition: ReachCondition) -> u8 {
    match condition {
        ReachCondition::Fields => palette::BLUE,
        ReachCondition::ReachField => palette::GREEN,
        ReachCondition::FingerField => palette::PURPLE,
        ReachCondition::NoFields => palette::ORANGE,
        ReachCondition::StaticPreshape => palette::RED,
        ReachCondition::FieldsStaticPreshape => palette::CYAN,
        ReachCondition::StaticFinalPreshape => palette::BROWN,
    }
}

/// A square view (cm) round everything drawn, with a margin.
fn square(points: impl Iterator<Item = [f64; 2]>) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let half = (0..2).map(|k| hi[k] - lo[k]).fold(0.0, f64::max) / 2.0 + 3.0;
    let centre = |k: usize| (lo[k] + hi[k]) / 2.0;
    (
        [centre(0) - half, centre(0) + half],
        [centre(1) - half, centre(1) + half],
    )
}

fn paths(table: &ReactiveTable, arms: &[ArmStats]) -> Option<Figure> {
    let mut panels = Vec::new();
    for s in 0..EXAMPLES {
        let (mut top, mut open) = (Vec::new(), Vec::new());
        for (arm, stats) in table.arms.iter().zip(arms) {
            // One path per condition: the arm at the default η and view count.
            if arm.eta != 1.0 || arm.views != 1 {
                continue;
            }
            let Some((_, o)) = stats.examples.iter().find(|(k, _)| *k == s) else {
                continue;
            };
            if top.is_empty() {
                for (i, c) in o.clutter.iter().enumerate() {
                    top.push(Series {
                        label: if i == 0 {
                            "clutter".into()
                        } else {
                            String::new()
                        },
                        colour: palette::GREY,
                        style: Style::Line,
                        width: 2,
                        points: circle(c[0] * 100.0, c[1] * 100.0, c[2] * 100.0),
                    });
                }
                top.push(Series {
                    label: "object".into(),
                    colour: palette::BLACK,
                    style: Style::Line,
                    width: 2,
                    points: circle(0.0, 0.0, OBJECT_RADIUS_M * 100.0),
                });
            }
            let style = if arm.condition == ReachCondition::StaticPreshape {
                Style::Dashed
            } else {
                Style::Line
            };
            let last = o.aperture_path.len().saturating_sub(1).max(1) as f64;
            top.push(Series {
                label: arm.name(),
                colour: colour(arm.condition),
                style: style.clone(),
                width: 2,
                points: o
                    .palm_path
                    .iter()
                    .map(|p| [p[0] * 100.0, p[1] * 100.0])
                    .collect(),
            });
            open.push(Series {
                label: arm.name(),
                colour: colour(arm.condition),
                style,
                width: 2,
                points: o
                    .aperture_path
                    .iter()
                    .enumerate()
                    .map(|(k, a)| [100.0 * k as f64 / last, *a])
                    .collect(),
            });
        }
        if top.is_empty() {
            continue;
        }
        let (x, y) = square(top.iter().flat_map(|s| s.points.iter().copied()));
        panels.push(Panel {
            title: format!("seed {}: the palm's path from above", table.first_seed + s),
            x_label: "x (cm)".into(),
            y_label: "y (cm)".into(),
            x_range: Some(x),
            y_range: Some(y),
            series: top,
        });
        panels.push(Panel {
            title: format!("seed {}: the fingers' opening", table.first_seed + s),
            x_label: "time (% of the reach)".into(),
            y_label: "mean aperture (rad)".into(),
            x_range: Some([0.0, 100.0]),
            y_range: None,
            series: open,
        });
    }
    (!panels.is_empty()).then(|| Figure {
        file: "reactive-paths.png".into(),
        caption: "The first seeds, every reach condition on the same seed (the same approach, reach and clutter). Left: the palm's planned path from above, with the clutter's footprints (grey circles round each item) and the object (black). Right: the fingers' mean aperture over the reach; the static preshape holds the fingers wide throughout (dashed), the motor primitives open them late, as the demonstration does, and where the finger field acts it opens them further near the object's edges (docs/reactive.md: in this scene it seldom does).".into(),
        columns: 2,
        panel_width: 480,
        panel_height: 400,
        panels,
    })
}

/// The reference arm against every other on the main seeds: McNemar's exact test on the
/// seeds where only one of the two touched clutter.
fn paired(table: &ReactiveTable, learned: &Learned) -> Option<Table> {
    let reference = Reactive::reference_arm(table);
    let name = table.arms.get(reference)?.name();
    let rows: Vec<Vec<String>> = table
        .arms
        .iter()
        .zip(&learned.pairs)
        .enumerate()
        .filter(|(a, (_, p))| *a != reference && p.seeds > 0)
        .map(|(_, (arm, p))| {
            vec![
                arm.name(),
                p.seeds.to_string(),
                p.only_reference.to_string(),
                p.only_other.to_string(),
                format!("{:.2e}", exact_p(p.only_reference, p.only_other)),
            ]
        })
        .collect();
    (!rows.is_empty()).then(|| Table {
        caption: Some(format!(
            "Paired on the main seeds: {name} against each arm. Clutter contact in only one of the two, and McNemar's exact two-sided p (binomial on the discordant seeds; seeds where either reach failed are left out)."
        )),
        header: [
            "other arm",
            "seeds both ran",
            &format!("only {name} touched"),
            "only the other touched",
            "McNemar p",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    })
}

/// Contact rate against clutter density, every arm: the sweep's densities and the main one.
fn sweep(table: &ReactiveTable, learned: &Learned) -> Option<Figure> {
    if table.sweep.is_empty() {
        return None;
    }
    let series = table
        .arms
        .iter()
        .enumerate()
        .filter_map(|(a, arm)| {
            let mut points: Vec<[f64; 2]> = table
                .sweep
                .iter()
                .zip(&learned.sweep)
                .filter(|(_, t)| t[a].n > 0)
                .map(|(d, t)| [f64::from(*d), 100.0 * t[a].contact as f64 / t[a].n as f64])
                .collect();
            let main = &learned.arms[a];
            if main.n > 0 && !table.sweep.contains(&table.clutter) {
                let k = main.glancing + main.hard;
                points.push([f64::from(table.clutter), 100.0 * k as f64 / main.n as f64]);
            }
            points.sort_by(|p, q| p[0].total_cmp(&q[0]));
            (!points.is_empty()).then(|| Series {
                label: arm.name(),
                colour: colour(arm.condition),
                style: if arm.eta != 1.0 || arm.views != 1 {
                    Style::Dashed
                } else {
                    Style::Line
                },
                width: 2,
                points,
            })
        })
        .collect::<Vec<_>>();
    (!series.is_empty()).then(|| Figure {
        file: "reactive-sweep.png".into(),
        caption: format!(
            "Where each arm breaks: the share of reaches that touched clutter against the number of clutter items on the ring, {} seeds per density after the main ones (at {} items: the main seeds).{}",
            table.sweep_seeds,
            table.clutter,
            match learned.sweep.iter().flatten().map(|t| t.failed).sum::<u64>() {
                0 => String::new(),
                k => format!(" {k} sweep reaches failed and are left out."),
            }
        ),
        columns: 1,
        panel_width: 640,
        panel_height: 420,
        panels: vec![Panel {
            title: "clutter contact against clutter density".into(),
            x_label: "clutter items".into(),
            y_label: "reaches touching clutter (%)".into(),
            x_range: None,
            y_range: Some([0.0, 100.0]),
            series,
        }],
    })
}

pub(super) fn document(table: &ReactiveTable, learned: &Learned) -> Document {
    let (arms, fitted) = (&learned.arms[..], learned.stored.is_some());
    let header: Vec<String> = [
        "arm",
        "reaches",
        "clutter contact [95% CI]",
        "glancing",
        "hard",
        "knocked over",
        "lifted [95% CI]",
        "fingertip gap (mm)",
        "first-contact spread (ms)",
        "contact impulse (N·s)",
    ]
    .map(String::from)
    .to_vec();
    let mut rows: Vec<Vec<String>> = table
        .arms
        .iter()
        .zip(arms)
        .map(|(arm, s)| {
            vec![
                arm.name(),
                format!(
                    "{}{}",
                    s.n,
                    if s.failed > 0 {
                        format!(" ({} failed)", s.failed)
                    } else {
                        String::new()
                    }
                ),
                rate(s.glancing + s.hard, s.n),
                rate(s.glancing, s.n),
                rate(s.hard, s.n),
                rate(s.knocked, s.n),
                rate(s.lifted, s.n),
                mean(&s.gap, 1e3),
                mean(&s.spread, 1e3),
                impulse(&s.impulse),
            ]
        })
        .collect();
    let summary = Table {
        caption: Some(
            "Per arm on the same seeds: rates with Wilson 95% intervals, means ± the normal 95% half-width.".into(),
        ),
        header: header.clone(),
        rows: rows.clone(),
    };
    rows.push(vec![
        "paper: fields (seed 002)".into(),
        "50".into(),
        "8% (all glancing)".into(),
        "8%".into(),
        "0%".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
    ]);
    rows.push(vec![
        "paper: static preshape".into(),
        "50".into(),
        "86%".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
        "–".into(),
    ]);
    let mut blocks = vec![
        Block::Text(format!(
            "Seed 002's reactive reaching in rapier: the motor primitives {} from one synthetic demonstration, reaching an upright cylinder between {} clutter items on seeds {}..{} (the same seeds for every arm). See docs/reactive.md for the scene, every parameter and the departures from the paper.",
            if fitted { "fitted" } else { "not yet fitted" },
            table.clutter,
            table.first_seed,
            table.first_seed + u64::from(table.seeds) - 1
        )),
        Block::Table(Table {
            caption: Some("Ours against the paper's headline.".into()),
            header,
            rows,
        }),
    ];
    if let Some(t) = paired(table, learned) {
        blocks.push(Block::Table(t));
    }
    if let Some(f) = sweep(table, learned) {
        blocks.push(Block::Figure(f));
    }
    if let Some(f) = paths(table, arms) {
        blocks.push(Block::Figure(f));
    }
    Document {
        title: "Reactive reaching through clutter".into(),
        summary: Some(summary),
        blocks,
    }
}
