//! The difficulty sweep's part of the report: per object, difficulty and selection rule, the
//! recovery over the replicates (ARI, counts, types), the paper's rule against the others paired
//! by replicate, and the grasp success of the paper's mixtures against random grasps.

use prehend_learn::canonical::SELECTIONS;
use prehend_protocol::kinds::canonical::DemoObject;
use prehend_protocol::report::{Block, Figure, Panel, Series, Style, Table};

use super::grasps::Tally;
use super::{Canonical, Chosen};

/// Whether a selection recovered the object's families: ARI ≥ 0.9 (on the family samples, so
/// clusters of transitions alone do not count against it) and five clusters of the paper's
/// type.
pub fn recovered(object: DemoObject, c: &Chosen) -> bool {
    let of_type = match object {
        DemoObject::Rail => c.clusters - c.girdles,
        DemoObject::Hammer => c.girdles,
    };
    c.ari >= 0.9 && of_type >= 5
}

impl Canonical {
    /// The data sets of one object at difficulty point `point`, one per replicate.
    fn replicates_of(&self, object: DemoObject, point: u32) -> Vec<usize> {
        (0..self.sets.len())
            .filter(|&i| self.sets[i].object == object && self.sets[i].point == point)
            .collect()
    }

    /// What rule `r` chose on each of `sets` (`None`: no selection).
    fn rule_on<'a>(&'a self, r: usize, sets: &[usize]) -> Vec<Option<&'a Chosen>> {
        sets.iter()
            .map(|&i| self.selections.get(i).and_then(|s| s[r].as_ref()))
            .collect()
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// "mean (min–max)" of the ARIs, with the recovered count.
fn recovery_cell(object: DemoObject, chosen: &[Option<&Chosen>]) -> String {
    let aris: Vec<f64> = chosen.iter().flatten().map(|c| c.ari).collect();
    let Some(m) = mean(&aris) else {
        return "–".into();
    };
    let lo = aris.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = aris.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ok = chosen
        .iter()
        .flatten()
        .filter(|c| recovered(object, c))
        .count();
    let shapes: Vec<String> = chosen
        .iter()
        .map(|c| c.map_or("–".into(), |c| format!("{}/{}", c.clusters, c.girdles)))
        .collect();
    format!(
        "{m:.2} ({lo:.2}–{hi:.2}); {ok}/{} recovered; M/G {}",
        chosen.len(),
        shapes.join(" ")
    )
}

/// The paper's rule against `other`, paired by replicate: mean ARI difference and
/// wins/ties/losses (a tie: within 0.01).
fn paired_cell(paper: &[Option<&Chosen>], other: &[Option<&Chosen>]) -> String {
    let diffs: Vec<f64> = paper
        .iter()
        .zip(other)
        .filter_map(|(a, b)| Some(a.as_ref()?.ari - b.as_ref()?.ari))
        .collect();
    let Some(m) = mean(&diffs) else {
        return "–".into();
    };
    let wins = diffs.iter().filter(|d| **d > 0.01).count();
    let losses = diffs.iter().filter(|d| **d < -0.01).count();
    format!("{m:+.2} ({wins}/{}/{losses})", diffs.len() - wins - losses)
}

pub(super) fn blocks(exp: &Canonical) -> Vec<Block> {
    let t = &exp.table;
    let mut blocks = vec![Block::Heading {
        level: 2,
        text: "Difficulty sweep".into(),
    }];
    let mut rows = Vec::new();
    let mut paired = Vec::new();
    let mut success = Vec::new();
    for &object in &t.objects {
        for (point, &difficulty) in t.difficulties.iter().enumerate() {
            let sets = exp.replicates_of(object, point as u32);
            let label = vec![object.name().to_string(), format!("{difficulty}")];
            let mut row = label.clone();
            for r in 0..SELECTIONS.len() {
                row.push(recovery_cell(object, &exp.rule_on(r, &sets)));
            }
            rows.push(row);
            let paper = exp.rule_on(0, &sets);
            let mut prow = label.clone();
            for r in 1..SELECTIONS.len() {
                prow.push(paired_cell(&paper, &exp.rule_on(r, &sets)));
            }
            paired.push(prow);
            let (mut mixture, mut random) = (Tally::default(), Tally::default());
            for (&i, c) in sets.iter().zip(&paper) {
                if let Some(c) = c {
                    mixture.add(exp.success_of(i, c));
                }
                random.add(exp.grasps.random_tally(i));
            }
            let mut srow = label;
            srow.push(mixture.cell());
            srow.push(random.cell());
            success.push(srow);
        }
    }
    let rules = || SELECTIONS.iter().map(|s| s.name.to_string());
    blocks.push(Block::Table(Table {
        caption: Some(format!(
            "Recovery by difficulty ({} replicates each, every replicate its own demonstration): per rule the mean ARI against the scripted families on validation set 2 (min–max), how many replicates recovered the families (ARI ≥ 0.9 and 5 clusters of the paper's type; clusters of transitions may come on top), and each replicate's clusters/girdles. M ≤ {}, Q = {}, λ = {}, {} samples per family on average.",
            t.replicates, t.max_clusters, t.restarts, t.lambda, t.samples_per_family
        )),
        header: ["object", "difficulty"]
            .map(String::from)
            .into_iter()
            .chain(rules())
            .collect(),
        rows,
    }));
    blocks.push(Block::Table(Table {
        caption: Some(
            "The paper's rule (ICL + weight filter) against each other rule, paired by replicate: mean ARI difference (paper − other) and wins/ties/losses (a tie within 0.01)."
                .into(),
        ),
        header: ["object", "difficulty"]
            .map(String::from)
            .into_iter()
            .chain(rules().skip(1).map(|r| format!("paper − {r}")))
            .collect(),
        rows: paired,
    }));
    blocks.push(Block::Table(Table {
        caption: Some(format!(
            "Reach-and-grasp success of the paper's mixtures ({} trials per cluster), pooled over the replicates, against random grasps on the same seeds; 95% Wilson intervals.",
            t.grasp_trials
        )),
        header: ["object", "difficulty", "paper's clusters", "random grasps"]
            .map(String::from)
            .to_vec(),
        rows: success,
    }));
    blocks.push(Block::Figure(figure(exp)));
    blocks
}

fn figure(exp: &Canonical) -> Figure {
    let t = &exp.table;
    let panels = t
        .objects
        .iter()
        .map(|&object| Panel {
            title: format!("{}: mean ARI by difficulty", object.name()),
            x_label: "difficulty (0 clean script, 1 paper-like)".into(),
            y_label: "ARI on validation set 2".into(),
            x_range: None,
            y_range: Some([-0.05, 1.05]),
            series: SELECTIONS
                .iter()
                .enumerate()
                .map(|(r, s)| Series {
                    label: s.name.into(),
                    colour: r as u8,
                    style: if r == 0 { Style::Line } else { Style::Dashed },
                    width: if r == 0 { 3 } else { 2 },
                    points: t
                        .difficulties
                        .iter()
                        .enumerate()
                        .filter_map(|(p, &d)| {
                            let sets = exp.replicates_of(object, p as u32);
                            let aris: Vec<f64> = exp
                                .rule_on(r, &sets)
                                .iter()
                                .flatten()
                                .map(|c| c.ari)
                                .collect();
                            Some([d, mean(&aris)?])
                        })
                        .collect(),
                })
                .collect(),
        })
        .collect();
    Figure {
        file: "canonical-sweep.png".into(),
        caption: format!(
            "Mean ARI over {} replicates per difficulty, one line per selection rule (the paper's solid).",
            t.replicates
        ),
        columns: 2,
        panel_width: 560,
        panel_height: 420,
        panels,
    }
}
