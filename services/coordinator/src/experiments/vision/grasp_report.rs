//! Part (a)'s scores and report section: per arm and family the score distribution (mean,
//! share above 0.7 with its Wilson interval), probes per trial (single-probe share, share
//! above 20), and per grasp type the orientation error modulo symmetry against a uniform
//! guess's (90°/n in closed form).

use std::collections::BTreeMap;

use prehend_learn::interval::wilson95;
use prehend_learn::orientation_learning::error_modulo;
use prehend_protocol::grasp::ObjectFamily;
use prehend_protocol::kinds::vision::{FAMILIES, GraspType};
use prehend_protocol::report::{Block, Figure, Panel, Series, Style, Table, palette};

use super::super::Experiment;
use super::document::{drawn_constellation, flipped};
use super::grasp::{ARMS, Graded, GraspPart};

fn family_name(f: ObjectFamily) -> &'static str {
    f.as_str()
}

impl GraspPart {
    /// One arm's graded grasps on one family.
    pub fn arm(&self, arm: &str, family: ObjectFamily) -> Vec<Graded> {
        let prisms = self
            .state
            .prisms
            .iter()
            .enumerate()
            .filter(|(i, _)| self.family_of(*i) == family)
            .filter_map(|(i, p)| Some((i, p.as_ref()?)));
        match arm {
            "native-2f" | "native-3f" => {
                let g = if arm == "native-2f" {
                    GraspType::TwoFinger
                } else {
                    GraspType::ThreeFinger
                };
                prisms
                    .flat_map(|(_, p)| p.grasps[g.index()].iter().copied())
                    .collect()
            }
            "oracle" => prisms
                .map(|(_, p)| {
                    let [a, b] = GraspType::ALL.map(|g| p.best(g).1);
                    if b.score > a.score { b } else { a }
                })
                .collect(),
            _ => {
                let k = super::grasp::VISION_ARMS
                    .iter()
                    .position(|a| *a == arm)
                    .unwrap_or(0);
                prisms
                    .filter_map(|(i, _)| *self.state.tests[i].grasps.get(k)?)
                    .collect()
            }
        }
    }

    /// Per grasp type and family: the errors (degrees) of the recommended yaw against the
    /// training label (`PrismData::label`), modulo the grasp's symmetry, over the prisms with
    /// a recommendation.
    pub fn orientation_errors(&self, g: GraspType, family: ObjectFamily) -> Vec<f64> {
        self.state
            .prisms
            .iter()
            .zip(&self.state.tests)
            .filter_map(|(p, t)| {
                let p = p.as_ref().filter(|p| p.view.family == family)?;
                let r = (*t.recommended.get(g.index())?)?;
                let n = g.symmetry(family);
                Some(error_modulo(r.yaw, p.label(g), n).to_degrees())
            })
            .collect()
    }

    pub fn scores(&self, out: &mut BTreeMap<String, f64>) {
        // The haptic experiment inside: its own test of the learned policies (seed 000's
        // Fig. 9b, on its own objects) beside the arms here.
        for (k, v) in self.haptic.inner.scores() {
            out.insert(format!("haptic/{k}"), v);
        }
        for family in FAMILIES {
            let f = family_name(family);
            for arm in ARMS {
                let graded = self.arm(arm, family);
                if graded.is_empty() {
                    continue;
                }
                let a = ArmSummary::of(&graded);
                out.insert(format!("grasp/mean_score/{arm}/{f}"), a.mean);
                out.insert(format!("grasp/mean_score_free/{arm}/{f}"), a.mean_free);
                out.insert(format!("grasp/above_0.7/{arm}/{f}"), a.above_share());
                out.insert(format!("grasp/single_probe/{arm}/{f}"), a.single_probe);
                out.insert(format!("grasp/over_20_probes/{arm}/{f}"), a.over_20_probes);
            }
            for g in GraspType::ALL {
                let errors = self.orientation_errors(g, family);
                if let Some(m) = mean(&errors) {
                    out.insert(format!("grasp/orientation_error/{}/{f}", g.name()), m);
                }
            }
            let chosen: Vec<GraspType> = self
                .state
                .tests
                .iter()
                .enumerate()
                .filter(|(i, _)| self.family_of(*i) == family)
                .filter_map(|(_, t)| t.chosen)
                .collect();
            if !chosen.is_empty() {
                let three = chosen
                    .iter()
                    .filter(|g| **g == GraspType::ThreeFinger)
                    .count();
                out.insert(
                    format!("grasp/chose_3f/{f}"),
                    three as f64 / chosen.len() as f64,
                );
            }
        }
        if let Some(m) = &self.state.model {
            for (g, features) in GraspType::ALL.iter().zip(&m.features) {
                out.insert(
                    format!("grasp/features/{}", g.name()),
                    features.len() as f64,
                );
            }
        }
        for (phase, n) in ["data", "learn", "test"].iter().zip(self.state.failed) {
            if n > 0 {
                out.insert(format!("grasp/failed/{phase}"), n as f64);
            }
        }
    }

    pub fn blocks(&self) -> Vec<Block> {
        let mut rows = Vec::new();
        for family in FAMILIES {
            for arm in ARMS {
                let graded = self.arm(arm, family);
                if graded.is_empty() {
                    continue;
                }
                let a = ArmSummary::of(&graded);
                let (lo, hi) = wilson95(a.above as u64, a.n as u64).unwrap_or((0.0, 1.0));
                rows.push(vec![
                    family_name(family).into(),
                    arm.into(),
                    a.n.to_string(),
                    format!("{:.2}", a.mean),
                    format!(
                        "{:.0}% [{:.0}, {:.0}]",
                        100.0 * a.above_share(),
                        100.0 * lo,
                        100.0 * hi
                    ),
                    format!("{:.2}", a.mean_free),
                    format!("{:.0}%", 100.0 * a.single_probe),
                    format!("{:.0}%", 100.0 * a.over_20_probes),
                ]);
            }
        }
        let mut errors = Vec::new();
        for family in FAMILIES {
            for g in GraspType::ALL {
                let e = self.orientation_errors(g, family);
                let n = g.symmetry(family);
                errors.push(vec![
                    family_name(family).into(),
                    g.name().into(),
                    n.to_string(),
                    e.len().to_string(),
                    mean(&e).map_or("–".into(), |m| format!("{m:.1}")),
                    format!("{:.1}", 90.0 / f64::from(n)),
                ]);
            }
        }
        let mut learning = Vec::new();
        for (k, l) in self.state.learned.iter().enumerate() {
            let Some(l) = l else { continue };
            for g in GraspType::ALL {
                let i = g.index();
                let (Some(f), Some(s)) = (l.features.get(i), l.steps.get(i)) else {
                    continue;
                };
                learning.push(vec![
                    if k < self.state.learned.len() - 1 {
                        format!("fold {k}")
                    } else {
                        "model (every prism)".into()
                    },
                    g.name().into(),
                    f.to_string(),
                    s[0].to_string(),
                    s[1].to_string(),
                    s[2].to_string(),
                ]);
            }
        }
        let mut blocks = vec![
            Block::Heading {
                level: 2,
                text: "Part (a): hand orientation and grasp type from an image".into(),
            },
            Block::Text(
                "Native arms: the controller from every wrist yaw of the data's grid (a uniformly random yaw). \
                 Vision arms: a real grasp from the learners' recommended yaw, of the grasp type whose feature \
                 expects the lower μ₀ (`vision`), or of a fixed type. Learned arms: a greedy episode of the \
                 haptic experiment run inside this one (its section below; run `i mod runs` on prism `i`), \
                 `learned-blind` from wrist yaw 0 with the policy choosing every controller, `learned-primed` \
                 with vision's grasp type first from vision's yaw, then the policy. Oracle: the best grid grasp \
                 of either type. Score 1 − μ₀ with unit contact forces (the paper's controller); the free-force \
                 reading (the haptic experiment's reward, which its policy learned on) beside it. 2-fold \
                 cross-validation: every prism is tested by the learners trained on the other fold."
                    .into(),
            ),
            Block::Table(Table {
                caption: Some("Scores and probes per trial, per arm (Wilson 95% interval on the share above 0.7)".into()),
                header: [
                    "family",
                    "arm",
                    "grasps",
                    "mean score",
                    "> 0.7",
                    "mean score, free forces",
                    "single probe",
                    "> 20 probes",
                ]
                .map(String::from)
                .to_vec(),
                rows,
            }),
            Block::Table(Table {
                caption: Some("Orientation error modulo symmetry (degrees) against the label (the grid yaw whose neighbourhood of ±1 grid step scores best); a uniform guess averages 90°/n".into()),
                header: ["family", "grasp type", "symmetry n", "prisms", "mean error", "uniform guess"]
                    .map(String::from)
                    .to_vec(),
                rows: errors,
            }),
            Block::Table(Table {
                caption: Some("Learning: features kept, and training cases (× passes) right at once, right after a refit, and adding features".into()),
                header: ["item", "grasp type", "features", "correct", "corrected", "added"]
                    .map(String::from)
                    .to_vec(),
                rows: learning,
            }),
        ];
        if let Some(figure) = self.score_figure() {
            blocks.push(Block::Figure(figure));
        }
        if let Some(figure) = self.feature_figure() {
            blocks.push(Block::Figure(figure));
        }
        blocks.push(Block::Heading {
            level: 2,
            text: "Part (a): the haptic experiment behind the learned arms".into(),
        });
        blocks.push(Block::Text(
            "The blind policy of seed 000 Sec. 5, learned here as the `haptic` kind learns it (`[vision.grasp.haptic]`), \
             tested on its own objects (cylinders and both prisms, free-force reward). Its sections follow, one level down."
                .into(),
        ));
        let inner = self.haptic.inner.document();
        if let Some(summary) = inner.summary {
            blocks.push(Block::Table(summary));
        }
        blocks.extend(inner.blocks.into_iter().map(|b| match b {
            Block::Heading { level, text } => Block::Heading {
                level: (level + 1).min(6),
                text: format!("Haptic: {text}"),
            },
            Block::Figure(mut f) => {
                f.file = format!("haptic_{}", f.file);
                Block::Figure(f)
            }
            other => other,
        }));
        blocks
    }

    /// The served model on sample prisms: per view and grasp type, the feature that made the
    /// recommendation, where it was found, and its orientation θ_f (blue, from the first
    /// element); the recommended yaw is θ_f plus the feature's learned offset.
    fn feature_figure(&self) -> Option<Figure> {
        let panels: Vec<Panel> = self
            .state
            .drawings
            .iter()
            .map(|(family, d)| {
                let mut series = drawn_constellation(
                    d.size,
                    &d.edgels,
                    &d.elements,
                    ["edgels of the image", "feature's elements"],
                );
                let [x, y] = d.elements[0].map(f64::from);
                let r = f64::from(d.size) / 8.0;
                let (dx, dy) = (r * d.theta_f.cos(), r * d.theta_f.sin());
                series.push(Series {
                    label: "θ_f at the first element".into(),
                    colour: palette::BLUE,
                    style: Style::Line,
                    width: 2,
                    points: vec![flipped(d.size, [x, y]), flipped(d.size, [x + dx, y + dy])],
                });
                Panel {
                    title: format!(
                        "{} {}: {}f feature {}, yaw {:.0}°",
                        family.as_str(),
                        d.view,
                        d.grasp.fingers(),
                        d.feature,
                        d.hand.to_degrees()
                    ),
                    x_label: "x (px)".into(),
                    y_label: "y (px, up)".into(),
                    x_range: Some([0.0, f64::from(d.size)]),
                    y_range: Some([0.0, f64::from(d.size)]),
                    series,
                }
            })
            .collect();
        (!panels.is_empty()).then(|| Figure {
            file: "orientation_features.png".into(),
            caption: "Part (a): the served model's recommendations on sample prisms (the first of each family), each with the constellation that made it where it was found, and its orientation θ_f; the recommended wrist yaw is θ_f plus the feature's learned offset (the mode of its von Mises mixture).".into(),
            columns: 4.min(panels.len() as u32),
            panel_width: 360,
            panel_height: 360,
            panels,
        })
    }

    /// Per family, each arm's scores as a cumulative distribution: the share of grasps scoring
    /// at most x (lower and further right is better).
    fn score_figure(&self) -> Option<Figure> {
        let arms = [
            ("native-2f", palette::ORANGE, Style::Line),
            ("native-3f", palette::GREEN, Style::Line),
            ("vision", palette::BLUE, Style::Line),
            ("learned-blind", palette::RED, Style::Line),
            ("learned-primed", palette::RED, Style::Dashed),
            ("oracle", palette::GREY, Style::Dashed),
        ];
        type Reading = (&'static str, fn(&Graded) -> f64);
        let readings: [Reading; 2] = [
            ("unit forces", |g| g.score),
            ("free forces", |g| g.score_free),
        ];
        let panels: Vec<Panel> = readings
            .iter()
            .flat_map(|r| FAMILIES.iter().map(move |f| (r, *f)))
            .map(|((reading, score), family)| Panel {
                title: format!("{}, {reading}", family_name(family)),
                x_label: format!("score 1 − μ₀ ({reading}; −1: no equilibrium)"),
                y_label: "share of grasps scoring ≤ x".into(),
                x_range: Some([-1.0, 1.0]),
                y_range: Some([0.0, 1.0]),
                series: arms
                    .iter()
                    .filter_map(|(arm, colour, style)| {
                        let mut scores: Vec<f64> =
                            self.arm(arm, family).iter().map(score).collect();
                        if scores.is_empty() {
                            return None;
                        }
                        scores.sort_by(f64::total_cmp);
                        let n = scores.len() as f64;
                        let mut points = vec![[-1.0, 0.0]];
                        for (k, x) in scores.iter().enumerate() {
                            points.push([*x, k as f64 / n]);
                            points.push([*x, (k + 1) as f64 / n]);
                        }
                        points.push([1.0, 1.0]);
                        Some(Series {
                            label: (*arm).into(),
                            colour: *colour,
                            style: style.clone(),
                            width: 2,
                            points,
                        })
                    })
                    .collect(),
            })
            .collect();
        panels.iter().any(|p| !p.series.is_empty()).then(|| Figure {
            file: "grasp_scores.png".into(),
            caption: "Part (a): the distribution of grasp scores per arm (native: every grid yaw; vision: the recommended yaw and grasp type; learned: the haptic policy, blind and primed by vision; oracle: the best grid grasp), under the unit-force reading (top) and the free-force one (bottom).".into(),
            columns: 2,
            panel_width: 500,
            panel_height: 360,
            panels,
        })
    }
}

/// One arm's graded grasps summed up: what the scores and the report's table both show.
struct ArmSummary {
    n: usize,
    /// Grasps scoring above 0.7.
    above: usize,
    mean: f64,
    mean_free: f64,
    /// Shares of grasps with at most one probe and with more than 20.
    single_probe: f64,
    over_20_probes: f64,
}

impl ArmSummary {
    /// `graded` is not empty.
    fn of(graded: &[Graded]) -> Self {
        let n = graded.len() as f64;
        let share = |p: &dyn Fn(&Graded) -> bool| graded.iter().filter(|g| p(g)).count() as f64 / n;
        let mean = |v: &dyn Fn(&Graded) -> f64| graded.iter().map(v).sum::<f64>() / n;
        Self {
            n: graded.len(),
            above: graded.iter().filter(|g| g.score > 0.7).count(),
            mean: mean(&|g| g.score),
            mean_free: mean(&|g| g.score_free),
            single_probe: share(&|g| g.probes <= 1),
            over_20_probes: share(&|g| g.probes > 20),
        }
    }

    fn above_share(&self) -> f64 {
        self.above as f64 / self.n as f64
    }
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}
