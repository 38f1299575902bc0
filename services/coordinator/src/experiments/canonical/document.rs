//! The `canonical` report: the selections with their grasp success, each selected cluster, and
//! figures of the clusters on the object, their orientations and the ICL by candidate.

use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector4};
use prehend_learn::canonical::SELECTIONS;
use prehend_learn::kinds::canonical as canonical_job;
use prehend_protocol::kinds::canonical::WireComponent;
use prehend_protocol::report::{Block, Document, Figure, Panel, Series, Style, Table};

use super::grasps::{Group, MixtureKey, Tally};
use super::{Canonical, Chosen};

fn dash() -> String {
    "–".into()
}

/// The palm's normal (its z axis) of orientation `q` (i, j, k, w), object frame.
fn palm_normal(q: &Vector4<f64>) -> Vector3<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)) * Vector3::z()
}

/// (azimuth, elevation) of a unit vector, degrees.
fn az_el(v: &Vector3<f64>) -> [f64; 2] {
    [
        v.y.atan2(v.x).to_degrees(),
        v.z.clamp(-1.0, 1.0).asin().to_degrees(),
    ]
}

fn describe(c: &WireComponent) -> &'static str {
    if c.girdle { "girdle" } else { "Watson" }
}

impl Canonical {
    fn paper(&self, object: usize) -> Option<&Chosen> {
        self.selections
            .get(object)
            .and_then(|c| c.first())
            .and_then(|c| c.as_ref())
    }

    pub(super) fn success_of(&self, object: usize, c: &Chosen) -> Tally {
        self.grasps.mixture_tally(object, MixtureKey::of(c))
    }

    fn figure(&self, object: usize) -> Option<Figure> {
        let chosen = self.paper(object)?;
        let data = self.datasets[object].as_ref()?;
        let mixture = canonical_job::from_wire(&chosen.components).ok()?;
        let v2 = canonical_job::grasp_data(data, 2, chosen.fingers);
        let labels = mixture.labels(&v2).ok()?;
        let name = self.set_name(object);
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        for (j, c) in chosen.components.iter().enumerate() {
            let colour = j as u8;
            let label = format!("cluster {j} ({}, w = {:.2})", describe(c), c.weight);
            let members: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == j).collect();
            positions.push(Series {
                label: label.clone(),
                colour,
                style: Style::Points,
                width: 2,
                points: members
                    .iter()
                    .map(|&i| [100.0 * v2.positions[i].x, 100.0 * v2.positions[i].z])
                    .collect(),
            });
            positions.push(Series {
                label: String::new(),
                colour,
                style: Style::Points,
                width: 7,
                points: vec![[100.0 * c.position_mean[0], 100.0 * c.position_mean[2]]],
            });
            normals.push(Series {
                label,
                colour,
                style: Style::Points,
                width: 2,
                points: members
                    .iter()
                    .map(|&i| az_el(&palm_normal(&v2.orientations[i])))
                    .collect(),
            });
            // The mean orientation: a point for a Watson, the whole circle for a girdle.
            let trace: Vec<[f64; 2]> = match c.axes.as_slice() {
                [u1, u2] => (0..90)
                    .map(|k| {
                        let t = std::f64::consts::PI * k as f64 / 90.0;
                        let q = Vector4::from(*u1) * t.cos() + Vector4::from(*u2) * t.sin();
                        az_el(&palm_normal(&q))
                    })
                    .collect(),
                [u] => vec![az_el(&palm_normal(&Vector4::from(*u)))],
                _ => Vec::new(),
            };
            normals.push(Series {
                label: String::new(),
                colour,
                style: Style::Points,
                width: if c.girdle { 3 } else { 7 },
                points: trace,
            });
        }
        let icl = self.icl_series(object);
        Some(Figure {
            file: format!("canonical-{}.png", name.replace(['/', '.'], "-")),
            caption: format!(
                "{name}: the paper's selection ({} clusters, {} girdles). Left: grasp-centre positions (3.5 cm in front of the palm) of validation set 2 by assigned cluster, and the cluster means (large). Middle: palm normals (the palm's z axis) by cluster; a Watson mean is a large dot, a girdle's circle of orientations a trace. Right: each cluster count's best ICL on validation set 1 (lower is better); without the finger model the samples have no eigengrasp coordinates, so that curve is on another scale.",
                chosen.clusters, chosen.girdles
            ),
            columns: 3,
            panel_width: 520,
            panel_height: 420,
            panels: vec![
                Panel {
                    title: format!("{name}: grasp centres"),
                    x_label: "x (cm, along the rail or handle)".into(),
                    y_label: "z (cm, up)".into(),
                    x_range: None,
                    y_range: None,
                    series: positions,
                },
                Panel {
                    title: format!("{name}: palm normals"),
                    x_label: "azimuth (deg)".into(),
                    y_label: "elevation (deg)".into(),
                    x_range: Some([-180.0, 180.0]),
                    y_range: Some([-90.0, 90.0]),
                    series: normals,
                },
                Panel {
                    title: format!("{name}: ICL by candidate"),
                    x_label: "clusters M".into(),
                    y_label: "best ICL, validation set 1".into(),
                    x_range: None,
                    y_range: None,
                    series: icl,
                },
            ],
        })
    }

    /// Per cluster count, the best validation-1 ICL over all girdle counts, over Watson-only
    /// and over girdle-only candidates (with the finger model), and over all without it.
    fn icl_series(&self, object: usize) -> Vec<Series> {
        let best = |fingers: bool, keep: fn(usize, usize) -> bool| -> Vec<[f64; 2]> {
            (1..=self.table.max_clusters as usize)
                .filter_map(|m| {
                    self.best
                        .iter()
                        .filter(|((o, f, bic, c), _)| {
                            *o == object
                                && *f == fingers
                                && !*bic
                                && c.clusters == m
                                && keep(c.clusters, c.girdles)
                        })
                        .map(|(_, k)| k.score.validation1)
                        .min_by(f64::total_cmp)
                        .map(|v| [m as f64, v])
                })
                .collect()
        };
        let line = |label: &str, colour: u8, style: Style, points| Series {
            label: label.into(),
            colour,
            style,
            width: 2,
            points,
        };
        vec![
            line("any girdles", 0, Style::Line, best(true, |_, _| true)),
            line("Watson only", 1, Style::Dashed, best(true, |_, g| g == 0)),
            line("girdle only", 2, Style::Dashed, best(true, |m, g| g == m)),
            line("no finger model", 7, Style::Line, best(false, |_, _| true)),
        ]
    }

    fn rules_table(&self, object: usize) -> Table {
        let name = self.set_name(object);
        let chosen = self.selections.get(object);
        let rows = SELECTIONS
            .iter()
            .enumerate()
            .map(|(r, s)| match chosen.and_then(|c| c[r].as_ref()) {
                Some(c) => vec![
                    s.name.to_string(),
                    c.clusters.to_string(),
                    c.girdles.to_string(),
                    format!("{:.3}", c.ari),
                    format!(
                        "{:.3}",
                        c.weights.iter().copied().fold(f64::INFINITY, f64::min)
                    ),
                    self.success_of(object, c).cell(),
                ],
                None => vec![s.name.to_string(), dash(), dash(), dash(), dash(), dash()],
            })
            .chain(std::iter::once(vec![
                "random grasps (baseline)".into(),
                dash(),
                dash(),
                dash(),
                dash(),
                self.grasps.random_tally(object).cell(),
            ]))
            .collect();
        Table {
            caption: Some(format!(
                "{name}: the selected mixture under each rule (M ≤ {}, Q = {}, λ = {}); ARI against the scripted families on validation set 2; lift-and-shake success of reach-and-grasp trials from its cluster means ({} per cluster, on the same seeds as the random grasps), with 95% Wilson intervals.",
                self.table.max_clusters,
                self.table.restarts,
                self.table.lambda,
                self.table.grasp_trials
            )),
            header: [
                "selection",
                "clusters",
                "girdles",
                "ARI",
                "smallest weight",
                "grasp success",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        }
    }

    fn clusters_table(&self, object: usize) -> Option<Table> {
        let c = self.paper(object)?;
        let key = MixtureKey::of(c);
        let rows = c
            .components
            .iter()
            .enumerate()
            .map(|(j, w)| {
                let p = w.position_mean;
                let tally = self.grasps.tally(&Group::Cluster {
                    object,
                    mixture: key,
                    component: j,
                });
                vec![
                    j.to_string(),
                    describe(w).into(),
                    format!("{:.3}", w.weight),
                    format!(
                        "{:.1}, {:.1}, {:.1}",
                        100.0 * p[0],
                        100.0 * p[1],
                        100.0 * p[2]
                    ),
                    format!("{:.0}", w.kappa),
                    tally.cell(),
                ]
            })
            .collect();
        Some(Table {
            caption: Some(format!(
                "{}: the clusters of the paper's selection, and the success of reach-and-grasp trials from each cluster's mean.",
                self.set_name(object)
            )),
            header: [
                "cluster",
                "orientation",
                "weight",
                "mean position (cm)",
                "κ",
                "grasp success",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        })
    }
}

pub(super) fn document(exp: &Canonical) -> Document {
    let summary = Table {
        caption: Some(
            "The paper's selection (ICL + weight filter) on each object, its reach-and-grasp success, and random grasps'."
                .into(),
        ),
        header: [
            "object",
            "clusters",
            "girdles",
            "ARI",
            "grasp success",
            "random grasps",
        ]
        .map(String::from)
        .to_vec(),
        rows: (0..exp.objects())
            .map(|i| {
                let name = exp.set_name(i);
                let random = exp.grasps.random_tally(i).cell();
                match exp.paper(i) {
                    Some(c) => vec![
                        name,
                        c.clusters.to_string(),
                        c.girdles.to_string(),
                        format!("{:.3}", c.ari),
                        exp.success_of(i, c).cell(),
                        random,
                    ],
                    None => vec![name, dash(), dash(), dash(), dash(), random],
                }
            })
            .collect(),
    };
    let sweep = exp.sets.len() > exp.table.objects.len();
    let finished = exp.grasps.built && exp.grasps.absorbed == exp.grasps.groups.len();
    let mut blocks = if sweep {
        super::sweep::blocks(exp)
    } else {
        Vec::new()
    };
    for i in 0..exp.objects() {
        blocks.push(Block::Heading {
            level: 2,
            text: exp.set_name(i),
        });
        blocks.push(Block::Table(exp.rules_table(i)));
        // A sweep shows each difficulty's first replicate in full; the rest by their tables.
        if sweep && exp.sets[i].replicate > 0 {
            continue;
        }
        if let Some(t) = exp.clusters_table(i) {
            blocks.push(Block::Table(t));
        }
        if let Some(f) = exp.figure(i) {
            blocks.push(Block::Figure(f));
        }
    }
    if finished {
        blocks.push(Block::Text(
            "The demonstrations and their splits were drawn from the coordinator's secret (not shown: it guards every experiment on this store) and the experiment's seed. A coordinator started with the same `--secret` (or `PREHEND_SECRET`) on a fresh store repeats them.".into(),
        ));
    }
    Document {
        title: "Canonical grasps: position × orientation × eigengrasp mixtures, selected by ICL"
            .into(),
        summary: Some(summary),
        blocks,
    }
}
