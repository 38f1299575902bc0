//! The haptic experiment's report as a [`Document`]: the result tables (overall and per object,
//! with the spread across runs), the comparison with the paper, the parameters, the
//! models-phase table, the learning and probe curves (moving average per run; median and
//! inter-quartile band across runs) and the phase portraits with the fitted models. `summary`
//! is the short table `prehend up` prints at the end.
//!
//! Status facts (state, trials done, wall time) are not here: the renderer's caller adds them.
//! Everything comes from the [`Report`]; the CLI only renders.

use prehend_protocol::grasp::{ContactSubset, ObjectFamily};
use prehend_protocol::report::{Block, Document, Figure, Panel, Series, Style, Table, palette};

use prehend_learn::dynamic_model::ModelLibrary;
use prehend_learn::interval::wilson95;
use prehend_protocol::kinds::haptic::{
    CurveEntry, HapticReport as Report, PortraitTrace, ReportRow, Stats,
};

use super::CURVE_WINDOW;

/// `all`, then each object family of the experiment.
fn families() -> impl Iterator<Item = (Option<ObjectFamily>, &'static str)> {
    std::iter::once((None, "all")).chain(ObjectFamily::SEED000.map(|f| (Some(f), f.as_str())))
}

/// The arms of the terminal summary.
const SUMMARY_ARMS: [&str; 4] = ["learned", "native-random", "oracle", "epsilon-threshold"];

/// Points on the x grid of the curve bands (at most one per trial).
const BAND_STEPS: usize = 200;

/// Figure geometry: two columns of 600 × 450 panels.
const COLUMNS: u32 = 2;
const PANEL_W: u32 = 600;
const PANEL_H: u32 = 450;

pub fn document(report: &Report, library: &ModelLibrary) -> Document {
    let mut blocks = Vec::new();
    let text = |s: String| Block::Text(s);
    let heading = |level: u8, s: &str| Block::Heading {
        level,
        text: s.to_string(),
    };
    blocks.push(text(configuration(report)));
    blocks.push(text(learning(report)));

    blocks.push(heading(2, "Models phase"));
    blocks.push(text(format!(
        "{} controller runs fitted, **{} dynamic models kept** after merging (the paper kept 61 from 420 data sets).",
        report.model_runs, report.models_kept
    )));
    let oracle: Vec<String> = report
        .oracle
        .iter()
        .map(|(f, c)| format!("{f} → {c}"))
        .collect();
    blocks.push(text(format!(
        "Oracle (best mean score in the models phase, ties by fewer probes): {}.",
        oracle.join(", ")
    )));
    blocks.push(Block::Table(models_phase_table(report)));
    blocks.push(text(thresholds(report)));

    blocks.push(heading(2, "Test phase"));
    blocks.push(text("`learned` pools every run's greedy policy; the spread column gives the range over runs. `native-random` runs one random controller per object; the oracle knows the object's family (not its pose) and runs that family's best controller; `epsilon-threshold` runs the oracle's controller and stops it at the first probe where every finger touches and ε is below the family's threshold (chosen on the models phase, above). The `> 0.7` column gives a 95% Wilson interval over the arm's trials.".into()));
    for (_, family) in families() {
        blocks.push(heading(3, family));
        blocks.push(Block::Table(test_table(report, family)));
    }

    blocks.push(heading(2, "Against the paper"));
    blocks.push(text(against_the_paper(report)));
    blocks.push(text("The simulation differs from the paper's (see docs/haptic.md): our oracle needs far fewer probes than the paper's ≈ 20–30, because our controllers converge in a handful of probes, and the 3-finger controller reaches low-μ₀ grasps on every family.".into()));

    blocks.push(heading(2, "Figures"));
    blocks.push(Block::Figure(curves_figure(report, Metric::Score)));
    blocks.push(Block::Figure(curves_figure(report, Metric::Probes)));
    blocks.push(Block::Figure(portraits_figure(report, library)));

    Document {
        title: "Haptic experiment report".into(),
        summary: Some(summary(report)),
        blocks,
    }
}

// ---------------------------------------------------------------------------------------------
// Tables and text

fn pct(x: f64) -> String {
    format!("{:.0}%", 100.0 * x)
}

/// The ε-threshold arm's thresholds and their models-phase values.
fn thresholds(report: &Report) -> String {
    if report.thresholds.is_empty() {
        return "ε thresholds: chosen when the models phase ends.".into();
    }
    let parts: Vec<String> = report
        .thresholds
        .iter()
        .map(|(f, t)| {
            format!(
                "{f}: τ = {} (over its {} models-phase grasps: discounted score {:.3} at a median of {:.1} probes, against {:.3} at {:.1} run to convergence)",
                t.tau, t.trials, t.value, t.median_probes, t.value_converged, t.median_probes_converged
            )
        })
        .collect();
    format!(
        "ε thresholds of the `epsilon-threshold` arm: of 0 (never stop early) and {:?}, the one with the best mean γ_probe^probes × score (γ_probe = {}) of the oracle controller's models-phase grasps stopped at the first probe where every finger touches and ε < τ: {}.",
        prehend_protocol::kinds::haptic::STOP_GRID,
        report.params.gamma_probe,
        parts.join("; ")
    )
}

fn row<'a>(report: &'a Report, arm: &str, family: &str) -> Option<&'a ReportRow> {
    report
        .rows
        .iter()
        .find(|r| r.arm == arm && r.family == family)
}

/// The result table for a terminal: the learned policy, the random native controller and the
/// oracle, overall and per object.
fn summary(report: &Report) -> Table {
    let mut rows = Vec::new();
    for (_, family) in families() {
        for r in report
            .rows
            .iter()
            .filter(|r| r.family == family && SUMMARY_ARMS.contains(&r.arm.as_str()))
        {
            let st = &r.stats;
            rows.push(vec![
                family.to_string(),
                r.arm.clone(),
                st.n.to_string(),
                pct(st.above_07),
                format!("{:.3}", st.mean),
                format!("{:.1}", st.median_probes),
                pct(st.shake_success),
            ]);
        }
    }
    Table {
        caption: None,
        header: [
            "object",
            "arm",
            "n",
            "> 0.7",
            "mean",
            "probes",
            "lift/shake",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

/// "lo–hi" of `f` over the runs that ran anything.
fn spread(runs: &[Stats], f: impl Fn(&Stats) -> f64, fmt: impl Fn(f64) -> String) -> String {
    let v: Vec<f64> = runs.iter().filter(|s| s.n > 0).map(f).collect();
    if v.is_empty() {
        return "–".into();
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{}–{}", fmt(lo), fmt(hi))
}

/// The test-phase rows of one family (`all` or a family name).
fn test_table(report: &Report, family: &str) -> Table {
    let rows = report
        .rows
        .iter()
        .filter(|r| r.family == family)
        .map(|r| {
            let st = &r.stats;
            let spread_txt = if r.runs.is_empty() {
                String::new()
            } else {
                format!(
                    "{}; {}",
                    spread(&r.runs, |s| s.above_07, pct),
                    spread(&r.runs, |s| s.median_probes, |x| format!("{x:.0}"))
                )
            };
            let above = (st.above_07 * st.n as f64).round() as u64;
            let (lo, hi) = wilson95(above, st.n).unwrap_or((0.0, 1.0));
            vec![
                r.arm.clone(),
                st.n.to_string(),
                format!(
                    "{} ({:.0}–{:.0}%)",
                    pct(st.above_07),
                    100.0 * lo,
                    100.0 * hi
                ),
                format!("{:.3}", st.mean),
                format!("{:.4}", st.variance),
                format!("{:.1}", st.median_probes),
                pct(st.shake_success),
                spread_txt,
            ]
        })
        .collect();
    Table {
        caption: None,
        header: [
            "arm",
            "n",
            "1−μ₀ > 0.7 (95% CI)",
            "mean score",
            "variance",
            "median probes",
            "lift/shake",
            "spread across runs (> 0.7; median probes)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

fn models_phase_table(report: &Report) -> Table {
    Table {
        caption: None,
        header: [
            "controller",
            "family",
            "n",
            "> 0.7",
            "mean score",
            "median probes",
        ]
        .map(String::from)
        .to_vec(),
        rows: report
            .models_phase
            .iter()
            .map(|r| {
                vec![
                    r.arm.clone(),
                    r.family.clone(),
                    r.stats.n.to_string(),
                    pct(r.stats.above_07),
                    format!("{:.3}", r.stats.mean),
                    format!("{:.1}", r.stats.median_probes),
                ]
            })
            .collect(),
    }
}

fn configuration(report: &Report) -> String {
    let p = &report.params;
    format!(
        "Configuration: seed {}, models phase {} trials × 4 controllers × 3 families, learning {} runs × {} trials ({} in flight per run), test {} objects per arm, {}-probe timeout, δ = {}, merge δ = {}.",
        report.seed,
        p.model_trials,
        p.runs,
        p.learning_trials,
        p.in_flight,
        p.test_trials,
        p.max_probes,
        p.convergence_delta,
        p.merge_delta
    )
}

/// "decade", or "1/n decade" for `n` bands per decade.
fn band_name(per_decade: u32) -> String {
    if per_decade == 1 {
        "decade".to_string()
    } else {
        format!("1/{per_decade} decade")
    }
}

fn learning(report: &Report) -> String {
    let p = &report.params;
    format!(
        "Learning: decisions {}{}; state = (controller, membership pattern{}); γ = {} per decision, γ_probe = {} per probe, Q-init {}, α ≥ {}; {}.",
        if p.switch_mid_run {
            "at every membership-pattern change"
        } else {
            "at equilibria only"
        },
        match (p.switch_mid_run, p.terminate_early, p.switch_early) {
            (false, ..) => "",
            (true, true, false) => " (mid-run: continue or stop; controllers switch at equilibria)",
            (true, true, true) => " (mid-run: any action)",
            (true, false, false) => " (mid-run: continue only)",
            (true, false, true) => " (mid-run: continue or switch; stop at equilibria)",
        },
        if p.state_bands == 0 {
            String::new()
        } else {
            format!(
                ", {} of the latest ε: a band change is a decision point too",
                band_name(p.state_bands)
            )
        },
        p.gamma,
        p.gamma_probe,
        p.q_init,
        p.alpha_min,
        if p.bands_per_decade == 0 {
            "one dynamic model per controller run".to_string()
        } else {
            format!(
                "dynamic models per {} of ε along each run",
                band_name(p.bands_per_decade)
            )
        }
    )
}

/// The bullet list comparing the test phase with the paper's numbers.
fn against_the_paper(report: &Report) -> String {
    let mut lines = Vec::new();
    let get = |arm: &str, fam: &str| row(report, arm, fam).map(|r| r.stats);
    if let (Some(l), Some(n)) = (get("learned", "all"), get("native-random", "all")) {
        lines.push(format!(
            "* Grasps with 1 − μ₀ > 0.7: learned **{}** (paper 93%), native **{}** (paper 56%).",
            pct(l.above_07),
            pct(n.above_07)
        ));
        lines.push(format!(
            "* Score variance: learned {:.4}, native {:.4} (paper: substantially smaller with the policy){}.",
            l.variance,
            n.variance,
            if l.variance < n.variance {
                ""
            } else {
                " — **not reproduced**"
            }
        ));
        lines.push(format!(
            "* Median probes: learned **{:.1}** (paper 4).",
            l.median_probes
        ));
    }
    for (family, fam) in families() {
        let Some(family) = family else { continue };
        if let (Some(l), Some(o)) = (get("learned", fam), get("oracle", fam)) {
            let paper = if family == ObjectFamily::Cylinder {
                20
            } else {
                30
            };
            lines.push(format!(
                "* {fam}: learned {} > 0.7 with median {:.1} probes; oracle {} with median {:.1} probes (paper's oracle ≈ {paper}). Goal (≥ 93%, ≤ 4 probes): **{}**; beats the oracle's median probes: **{}**.",
                pct(l.above_07),
                l.median_probes,
                pct(o.above_07),
                o.median_probes,
                if l.above_07 >= 0.93 && l.median_probes <= 4.0 {
                    "met"
                } else {
                    "not met"
                },
                if l.median_probes < o.median_probes {
                    "yes"
                } else {
                    "no"
                }
            ));
        }
    }
    if lines.is_empty() {
        lines.push("No test results yet.".into());
    }
    lines.join("\n")
}

// ---------------------------------------------------------------------------------------------
// Learning curves

/// What a learning-curve figure plots per episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Metric {
    Score,
    Probes,
}

impl Metric {
    fn of(self, e: &CurveEntry) -> f64 {
        match self {
            Metric::Score => e.score,
            Metric::Probes => f64::from(e.probes),
        }
    }
}

/// Per run, the `CURVE_WINDOW`-episode moving average of `metric` (all episodes, or one
/// family's) at each episode index of the run (1-based) once the window is full.
fn moving_average(
    report: &Report,
    family: Option<ObjectFamily>,
    metric: Metric,
) -> Vec<Vec<(f64, f64)>> {
    report
        .curves
        .iter()
        .map(|c| {
            let mut window: std::collections::VecDeque<f64> = Default::default();
            let mut out = Vec::new();
            for (i, e) in c.iter().enumerate() {
                if family.is_some_and(|f| f != e.family) {
                    continue;
                }
                window.push_back(metric.of(e));
                if window.len() > CURVE_WINDOW {
                    window.pop_front();
                }
                if window.len() == CURVE_WINDOW {
                    out.push((
                        i as f64 + 1.0,
                        window.iter().sum::<f64>() / CURVE_WINDOW as f64,
                    ));
                }
            }
            out
        })
        .collect()
}

/// The `q` quantile (linear interpolation); NaN for no values.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// One point of a band: x, first quartile, median, third quartile.
type BandPoint = (f64, f64, f64, f64);

/// Median and quartiles across runs on a common x grid over [0, xmax] (each run's latest value
/// at or before x; grid points no run has reached yet are left out).
fn bands(runs: &[Vec<(f64, f64)>], xmax: f64) -> Vec<BandPoint> {
    let steps = BAND_STEPS.min(xmax.max(1.0) as usize);
    let mut out = Vec::new();
    for k in 0..=steps {
        let x = xmax * k as f64 / steps as f64;
        let mut ys: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.iter().take_while(|(rx, _)| *rx <= x).last().map(|p| p.1))
            .filter(|y| y.is_finite())
            .collect();
        if ys.is_empty() {
            continue;
        }
        let (q1, q2, q3) = (
            quantile(&mut ys, 0.25),
            quantile(&mut ys, 0.5),
            quantile(&mut ys, 0.75),
        );
        out.push((x, q1, q2, q3));
    }
    out
}

fn curves_figure(report: &Report, metric: Metric) -> Figure {
    let xmax = f64::from(report.params.learning_trials).max(1.0);
    let per_panel: Vec<(&str, Vec<BandPoint>)> = families()
        .map(|(family, name)| {
            let title = if family.is_none() {
                "all objects"
            } else {
                name
            };
            (title, bands(&moving_average(report, family, metric), xmax))
        })
        .collect();
    let (name, y_label, reference, reference_label, file, caption) = match metric {
        Metric::Score => (
            "score",
            "score 1 − μ₀",
            0.7,
            "score 0.7 (the paper's success threshold)",
            "learning_curves.png",
            format!(
                "Learning curves: the {CURVE_WINDOW}-trial moving average of the score per run; the line is the median across runs, the band the inter-quartile range (dashed red: the 0.7 threshold)."
            ),
        ),
        Metric::Probes => (
            "probes",
            "probes per trial",
            4.0,
            "4 probes (the paper's learned median)",
            "probe_curves.png",
            "The same for the probes per learning trial (dashed red: the paper's learned median, 4 probes).".to_string(),
        ),
    };
    // Scores live in [−1, 1]; probes share one range over the panels, up to the highest band.
    let y_range = match metric {
        Metric::Score => [-1.0, 1.0],
        Metric::Probes => {
            let top = per_panel
                .iter()
                .flat_map(|(_, b)| b.iter().map(|p| p.3))
                .fold(reference, f64::max);
            [0.0, (top * 1.15).ceil()]
        }
    };
    let panels = per_panel
        .into_iter()
        .map(|(title, b)| {
            let mut series = Vec::new();
            if !b.is_empty() {
                series.push(Series {
                    label: "inter-quartile range across runs".into(),
                    colour: palette::BLUE,
                    style: Style::Band {
                        upper: b.iter().map(|p| p.3).collect(),
                    },
                    width: 1,
                    points: b.iter().map(|p| [p.0, p.1]).collect(),
                });
                series.push(Series {
                    label: "median across runs".into(),
                    colour: palette::BLUE,
                    style: Style::Line,
                    width: 2,
                    points: b.iter().map(|p| [p.0, p.2]).collect(),
                });
            }
            series.push(Series {
                label: reference_label.into(),
                colour: palette::RED,
                style: Style::Dashed,
                width: 1,
                points: vec![[0.0, reference], [xmax, reference]],
            });
            Panel {
                title: format!("{name}, {CURVE_WINDOW}-trial moving average: {title}"),
                x_label: "trial of the run".into(),
                y_label: y_label.into(),
                x_range: Some([0.0, xmax]),
                y_range: Some(y_range),
                series,
            }
        })
        .collect();
    Figure {
        file: file.into(),
        caption,
        columns: COLUMNS,
        panel_width: PANEL_W,
        panel_height: PANEL_H,
        panels,
    }
}

// ---------------------------------------------------------------------------------------------
// Phase portraits

fn family_colour(f: ObjectFamily) -> u8 {
    match f {
        ObjectFamily::Cylinder => palette::BLUE,
        ObjectFamily::RectPrism => palette::ORANGE,
        ObjectFamily::TriPrism => palette::GREEN,
        _ => palette::PURPLE,
    }
}

/// A trace as a thin line and its probes as dots; the dots carry the family's legend entry.
fn trace_series(t: &PortraitTrace) -> [Series; 2] {
    let colour = family_colour(t.family);
    let points: Vec<[f64; 2]> = t
        .points
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    [
        Series {
            label: String::new(),
            colour,
            style: Style::Line,
            width: 1,
            points: points.clone(),
        },
        Series {
            label: t.family.as_str().into(),
            colour,
            style: Style::Points,
            width: 2,
            points,
        },
    ]
}

fn portraits_figure(report: &Report, library: &ModelLibrary) -> Figure {
    let panels = ContactSubset::ALL
        .iter()
        .map(|&c| {
            let traces: Vec<&PortraitTrace> = report
                .portraits
                .iter()
                .filter(|t| t.controller == c)
                .collect();
            let models: Vec<_> = library.set(c).collect();
            let (mut emax, mut dmin, mut dmax) = (0.1f64, -0.1f64, 0.05f64);
            for p in traces.iter().flat_map(|t| &t.points) {
                if p[0].is_finite() && p[1].is_finite() {
                    emax = emax.max(p[0]);
                    dmin = dmin.min(p[1]);
                    dmax = dmax.max(p[1]);
                }
            }
            let xhi = emax * 1.05;
            let mut series: Vec<Series> = traces.iter().flat_map(|t| trace_series(t)).collect();
            let mut first_model = true;
            for m in &models {
                let lo = m.domain.eps_lo.max(0.0);
                let hi = m.domain.eps_hi.min(xhi);
                let f = |e: f64| -m.theta.k * (e - m.theta.eps0);
                let pts = [[lo, f(lo)], [hi, f(hi)]];
                if hi <= lo || !pts.iter().flatten().all(|v| v.is_finite()) {
                    continue;
                }
                series.push(Series {
                    label: if first_model {
                        "fitted model dε/dt = −K(ε − ε₀) on its domain".into()
                    } else {
                        String::new()
                    },
                    colour: palette::GREY,
                    style: Style::Line,
                    width: 1,
                    points: pts.to_vec(),
                });
                first_model = false;
            }
            Panel {
                title: format!("controller {}: {} models", c.as_str(), models.len()),
                x_label: "ε".into(),
                y_label: "dε/dt (Δε per probe)".into(),
                x_range: Some([0.0, xhi]),
                y_range: Some([dmin * 1.05, dmax * 1.05]),
                series,
            }
        })
        .collect();
    Figure {
        file: "phase_portraits.png".into(),
        caption: "Phase portraits: models-phase (ε, ε̇) traces per controller (colour = object family), with every kept model's line ε̇ = −K(ε − ε₀) over its domain (grey).".into(),
        columns: COLUMNS,
        panel_width: PANEL_W,
        panel_height: PANEL_H,
        panels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::haptic::tests::run_all;

    #[test]
    fn haptic_document_of_a_small_run() {
        let (exp, _, _) = run_all();
        let report = exp.report();
        let doc = document(&report, exp.library());
        doc.validate().unwrap();
        // JSON carries it exactly (no non-finite numbers anywhere).
        let json = serde_json::to_string(&doc).unwrap();
        assert_eq!(serde_json::from_str::<Document>(&json).unwrap(), doc);

        let summary = doc.summary.as_ref().unwrap();
        assert_eq!(summary.header[0], "object");
        // learned, native-random, oracle and epsilon-threshold, overall and per family.
        assert_eq!(summary.rows.len(), 16, "{:?}", summary.rows);
        let learned_all = &summary.rows[0];
        assert_eq!(&learned_all[..3], ["all", "learned", "6"]);

        let headings: Vec<&str> = doc
            .blocks
            .iter()
            .filter_map(|b| match b {
                Block::Heading { text, .. } => Some(text.as_str()),
                _ => None,
            })
            .collect();
        assert_eq!(
            headings,
            [
                "Models phase",
                "Test phase",
                "all",
                "cylinder",
                "rect-prism",
                "tri-prism",
                "Against the paper",
                "Figures"
            ]
        );
        let tables: Vec<&Table> = doc
            .blocks
            .iter()
            .filter_map(|b| match b {
                Block::Table(t) => Some(t),
                _ => None,
            })
            .collect();
        // Models phase (4 controllers × 3 families), then 4 test tables.
        assert_eq!(tables.len(), 5);
        assert_eq!(tables[0].rows.len(), 12);
        let learned = &tables[1].rows[0];
        assert_eq!(learned[0], "learned");
        assert!(
            learned[7].contains('–') && learned[7].contains(';'),
            "{learned:?}"
        );

        let figures: Vec<&Figure> = doc.figures().collect();
        let files: Vec<&str> = figures.iter().map(|f| f.file.as_str()).collect();
        assert_eq!(
            files,
            [
                "learning_curves.png",
                "probe_curves.png",
                "phase_portraits.png"
            ]
        );
        for f in &figures {
            assert_eq!(f.panels.len(), 4);
        }
        // The all-objects learning curve: a band and a median over the runs, and the threshold.
        let all = &figures[0].panels[0];
        assert!(matches!(all.series[0].style, Style::Band { .. }));
        assert!(all.series[1].points.len() > 2, "{:?}", all.series[1].points);
        assert_eq!(all.series[2].points, vec![[0.0, 0.7], [12.0, 0.7]]);
        // The portraits have their traces and models.
        let t12 = &figures[2].panels[3];
        assert!(t12.title.starts_with("controller T12"));
        assert!(
            t12.series
                .iter()
                .any(|s| s.label.starts_with("fitted model"))
        );
        assert!(t12.series.iter().any(|s| s.style == Style::Points));

        if let Some(path) = std::env::var_os("PREHEND_WRITE_DOCUMENT") {
            std::fs::write(&path, &json).unwrap();
        }
    }

    #[test]
    fn bands_take_quartiles_across_runs() {
        let runs = vec![
            vec![(1.0, 0.0), (2.0, 1.0)],
            vec![(1.0, 1.0), (2.0, 2.0)],
            vec![(2.0, 3.0)],
        ];
        let b = bands(&runs, 2.0);
        // x = 0: no run yet; x = 1: two runs; x = 2: three.
        assert_eq!(b, vec![(1.0, 0.25, 0.5, 0.75), (2.0, 1.5, 2.0, 2.5)]);
    }
}
