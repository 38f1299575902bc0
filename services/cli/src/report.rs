//! `prehend report ID --out DIR`: the haptic experiment's report — a Markdown file with the
//! result table (overall and per object, spread across runs), the comparison with the paper,
//! and PNG figures (learning curves, phase portraits with the fitted models).
//!
//! Everything comes from the coordinator's `report` model (`prehend/models/<id>/report`) and the
//! experiment's status; nothing is recomputed from the trial log here.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use plotters::prelude::*;
use prehend_coordinator::experiments::haptic::{
    CURVE_WINDOW, CurveEntry, Report, ReportRow, Stats,
};
use prehend_protocol::Keys;
use prehend_protocol::grasp::{ContactSubset, ObjectFamily};
use prehend_protocol::net;
use prehend_protocol::public::{ModelSnapshot, Status};

use crate::NetArgs;

const TIMEOUT: Duration = Duration::from_secs(30);

pub async fn run(net: &NetArgs, id: &str, out: &Path) -> anyhow::Result<i32> {
    let (session, keys) = crate::client::open(net).await?;
    let (path, _) = fetch_and_write(&session, &keys, id, out).await?;
    println!("{}", path.display());
    Ok(0)
}

/// Fetches the report model and the status of `id` and writes the report into `out`; returns
/// the Markdown file's path and the console summary ([`summary`]). Usable by `prehend up` at the
/// end of a run.
pub async fn fetch_and_write(
    session: &zenoh::Session,
    keys: &Keys,
    id: &str,
    out: &Path,
) -> anyhow::Result<(PathBuf, String)> {
    let bytes = net::query(session, &keys.model(id, "report"), None, TIMEOUT)
        .await
        .with_context(|| format!("asking for the report model of '{id}'"))?;
    let snap: ModelSnapshot =
        serde_json::from_slice(&bytes).context("undecodable model snapshot")?;
    let report: Report = serde_json::from_str(&snap.body).context("undecodable report model")?;
    let status_bytes = net::query(session, &keys.experiment(id), None, TIMEOUT).await?;
    let status: Status = serde_json::from_slice(&status_bytes).context("undecodable status")?;
    Ok((write(&report, &status, out)?, summary(&report)))
}

/// The result table for a terminal: the learned policy, the random native controller and the
/// oracle, overall and per object.
pub fn summary(report: &Report) -> String {
    let mut s = format!(
        "{:<11} {:<14} {:>5} {:>7} {:>6} {:>7} {:>11}\n",
        "object", "arm", "n", "> 0.7", "mean", "probes", "lift/shake"
    );
    for family in ["all", "cylinder", "rect-prism", "tri-prism"] {
        for r in report.rows.iter().filter(|r| {
            r.family == family && matches!(r.arm.as_str(), "learned" | "native-random" | "oracle")
        }) {
            let st = &r.stats;
            let _ = writeln!(
                s,
                "{:<11} {:<14} {:>5} {:>7} {:>6.3} {:>7.1} {:>11}",
                family,
                r.arm,
                st.n,
                pct(st.above_07),
                st.mean,
                st.median_probes,
                pct(st.shake_success)
            );
        }
    }
    s
}

/// Writes `report.md`, `learning_curves.png`, `probe_curves.png` and `phase_portraits.png` into
/// `out`.
pub fn write(report: &Report, status: &Status, out: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let curves = out.join("learning_curves.png");
    draw_curves(report, Metric::Score, &curves)
        .with_context(|| format!("drawing {}", curves.display()))?;
    let probe_curves = out.join("probe_curves.png");
    draw_curves(report, Metric::Probes, &probe_curves)
        .with_context(|| format!("drawing {}", probe_curves.display()))?;
    let portraits = out.join("phase_portraits.png");
    draw_portraits(report, &portraits)
        .with_context(|| format!("drawing {}", portraits.display()))?;
    let md = markdown(report, status);
    let path = out.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn pct(x: f64) -> String {
    format!("{:.0}%", 100.0 * x)
}

fn spread(runs: &[Stats], f: impl Fn(&Stats) -> f64, fmt: impl Fn(f64) -> String) -> String {
    let v: Vec<f64> = runs.iter().filter(|s| s.n > 0).map(f).collect();
    if v.is_empty() {
        return "–".into();
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{}–{}", fmt(lo), fmt(hi))
}

/// The result table's rows for one family (`all` or a family name).
fn table(report: &Report, family: &str) -> String {
    let mut s = String::new();
    s.push_str("| arm | n | 1−μ₀ > 0.7 | mean score | variance | median probes | lift/shake | spread across runs (> 0.7; median probes) |\n");
    s.push_str("|---|---:|---:|---:|---:|---:|---:|---|\n");
    for r in report.rows.iter().filter(|r| r.family == family) {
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
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:.4} | {:.1} | {} | {} |",
            r.arm,
            st.n,
            pct(st.above_07),
            st.mean,
            st.variance,
            st.median_probes,
            pct(st.shake_success),
            spread_txt
        );
    }
    s
}

fn row<'a>(report: &'a Report, arm: &str, family: &str) -> Option<&'a ReportRow> {
    report
        .rows
        .iter()
        .find(|r| r.arm == arm && r.family == family)
}

/// "decade", or "1/n decade" for `n` bands per decade.
fn band_name(per_decade: u32) -> String {
    if per_decade == 1 {
        "decade".to_string()
    } else {
        format!("1/{per_decade} decade")
    }
}

fn markdown(report: &Report, status: &Status) -> String {
    let p = &report.params;
    let mut s = String::new();
    let _ = writeln!(s, "# Haptic experiment report: `{}`\n", status.id);
    let _ = writeln!(
        s,
        "State **{}** (phase {}), {}/{} trials, {} failed; **wall time {:.1} s** ({:.1} min).\n",
        status.state.as_str(),
        report.phase,
        status.done,
        status.total,
        status.failed,
        status.elapsed_s,
        status.elapsed_s / 60.0
    );
    let _ = writeln!(
        s,
        "Configuration: seed {}, models phase {} trials × 4 controllers × 3 families, learning {} runs × {} trials ({} in flight per run), test {} objects per arm, {}-probe timeout, δ = {}, merge δ = {}.\n",
        report.seed,
        p.model_trials,
        p.runs,
        p.learning_trials,
        p.in_flight,
        p.test_trials,
        p.max_probes,
        p.convergence_delta,
        p.merge_delta
    );
    let _ = writeln!(
        s,
        "Learning: decisions {}{}; state = (controller, membership pattern{}); γ = {} per decision, γ_probe = {} per probe, Q-init {}, α ≥ {}; {}.\n",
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
    );
    s.push_str("## Models phase\n\n");
    let _ = writeln!(
        s,
        "{} controller runs fitted, **{} dynamic models kept** after merging (the paper kept 61 from 420 data sets).\n",
        report.model_runs, report.models_kept
    );
    let oracle: Vec<String> = report
        .oracle
        .iter()
        .map(|(f, c)| format!("{f} → {c}"))
        .collect();
    let _ = writeln!(
        s,
        "Oracle (best mean score in the models phase, ties by fewer probes): {}.\n",
        oracle.join(", ")
    );
    s.push_str("| controller | family | n | > 0.7 | mean score | median probes |\n|---|---|---:|---:|---:|---:|\n");
    for r in &report.models_phase {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.3} | {:.1} |",
            r.arm,
            r.family,
            r.stats.n,
            pct(r.stats.above_07),
            r.stats.mean,
            r.stats.median_probes
        );
    }
    s.push_str("\n## Test phase\n\n");
    s.push_str("`learned` pools every run's greedy policy; the spread column gives the range over runs. `native-random` runs one random controller per object; the oracle knows the object's family (not its pose) and runs that family's best controller.\n\n");
    for family in ["all", "cylinder", "rect-prism", "tri-prism"] {
        let _ = writeln!(s, "### {family}\n\n{}", table(report, family));
    }
    s.push_str("## Against the paper\n\n");
    let get = |arm: &str, fam: &str| row(report, arm, fam).map(|r| r.stats);
    if let (Some(l), Some(n)) = (get("learned", "all"), get("native-random", "all")) {
        let _ = writeln!(
            s,
            "* Grasps with 1 − μ₀ > 0.7: learned **{}** (paper 93%), native **{}** (paper 56%).",
            pct(l.above_07),
            pct(n.above_07)
        );
        let _ = writeln!(
            s,
            "* Score variance: learned {:.4}, native {:.4} (paper: substantially smaller with the policy){}.",
            l.variance,
            n.variance,
            if l.variance < n.variance {
                ""
            } else {
                " — **not reproduced**"
            }
        );
        let _ = writeln!(
            s,
            "* Median probes: learned **{:.1}** (paper 4).",
            l.median_probes
        );
    }
    for fam in ["cylinder", "rect-prism", "tri-prism"] {
        if let (Some(l), Some(o)) = (get("learned", fam), get("oracle", fam)) {
            let paper = if fam == "cylinder" { 20 } else { 30 };
            let _ = writeln!(
                s,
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
            );
        }
    }
    s.push_str("\nThe simulation differs from the paper's (see docs/haptic.md): our oracle needs far fewer probes than the paper's ≈ 20–30, because our controllers converge in a handful of probes, and the 3-finger controller reaches low-μ₀ grasps on every family.\n\n");
    s.push_str("## Figures\n\n");
    let _ = writeln!(
        s,
        "![learning curves](learning_curves.png)\n\nLearning curves: the {CURVE_WINDOW}-trial moving average of the score per run; the line is the median across runs, the band the inter-quartile range.\n"
    );
    let _ = writeln!(
        s,
        "![probe curves](probe_curves.png)\n\nThe same for the probes per learning trial (red line: the paper's learned median, 4 probes).\n"
    );
    s.push_str("![phase portraits](phase_portraits.png)\n\nPhase portraits: models-phase (ε, ε̇) traces per controller (colour = object family), with every kept model's line ε̇ = −K(ε − ε₀) over its domain (black).\n");
    s
}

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

/// Per run, the moving average of `metric` (all, or one family) indexed by the run's episode.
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

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let pos = q * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// Median and quartiles across runs on a common x grid (each run's last value up to x).
fn bands(runs: &[Vec<(f64, f64)>], xmax: f64) -> Vec<(f64, f64, f64, f64)> {
    let steps = 200usize;
    let mut out = Vec::new();
    for k in 0..=steps {
        let x = xmax * k as f64 / steps as f64;
        let mut ys: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.iter().take_while(|(rx, _)| *rx <= x).last().map(|p| p.1))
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

type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

fn draw_curves(report: &Report, metric: Metric, path: &Path) -> anyhow::Result<()> {
    draw_curves_inner(report, metric, path).map_err(|e| anyhow::anyhow!("{e}"))
}

fn draw_curves_inner(report: &Report, metric: Metric, path: &Path) -> DrawResult {
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((2, 2));
    let xmax = f64::from(report.params.learning_trials).max(1.0);
    let series: [(Option<ObjectFamily>, &str); 4] = [
        (None, "all objects"),
        (Some(ObjectFamily::Cylinder), "cylinder"),
        (Some(ObjectFamily::RectPrism), "rect-prism"),
        (Some(ObjectFamily::TriPrism), "tri-prism"),
    ];
    for (panel, (family, title)) in panels.iter().zip(series) {
        let runs = moving_average(report, family, metric);
        let b = bands(&runs, xmax);
        let (name, y_desc, y_range, reference) = match metric {
            Metric::Score => ("score", "score 1 − μ₀", -1.0..1.0, 0.7),
            Metric::Probes => (
                "probes",
                "probes per trial",
                0.0..f64::from(report.params.max_probes),
                4.0,
            ),
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{name}, {CURVE_WINDOW}-trial moving average: {title}"),
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..xmax, y_range)?;
        chart
            .configure_mesh()
            .x_desc("trial of the run")
            .y_desc(y_desc)
            .draw()?;
        if !b.is_empty() {
            let mut poly: Vec<(f64, f64)> = b.iter().map(|p| (p.0, p.3)).collect();
            poly.extend(b.iter().rev().map(|p| (p.0, p.1)));
            chart.draw_series(std::iter::once(Polygon::new(poly, BLUE.mix(0.2).filled())))?;
            chart.draw_series(LineSeries::new(
                b.iter().map(|p| (p.0, p.2)),
                BLUE.stroke_width(2),
            ))?;
        }
        chart.draw_series(LineSeries::new(
            [(0.0, reference), (xmax, reference)],
            RED.mix(0.6),
        ))?;
    }
    root.present()?;
    Ok(())
}

fn draw_portraits(report: &Report, path: &Path) -> anyhow::Result<()> {
    draw_portraits_inner(report, path).map_err(|e| anyhow::anyhow!("{e}"))
}

fn family_colour(f: ObjectFamily) -> RGBColor {
    match f {
        ObjectFamily::Cylinder => RGBColor(31, 119, 180),
        ObjectFamily::RectPrism => RGBColor(255, 127, 14),
        ObjectFamily::TriPrism => RGBColor(44, 160, 44),
        _ => RGBColor(120, 120, 120),
    }
}

fn draw_portraits_inner(report: &Report, path: &Path) -> DrawResult {
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((2, 2));
    for (panel, c) in panels.iter().zip(ContactSubset::ALL) {
        let traces: Vec<_> = report
            .portraits
            .iter()
            .filter(|t| t.controller == c)
            .collect();
        let models: Vec<_> = report.library.set(c).collect();
        let (mut emax, mut dmin, mut dmax) = (0.1f64, -0.1f64, 0.05f64);
        for t in &traces {
            for p in &t.points {
                emax = emax.max(p[0]);
                dmin = dmin.min(p[1]);
                dmax = dmax.max(p[1]);
            }
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "controller {}: {} models (blue cyl., orange rect., green tri.)",
                    c.as_str(),
                    models.len()
                ),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..emax * 1.05, dmin * 1.05..dmax * 1.05)?;
        chart
            .configure_mesh()
            .x_desc("ε")
            .y_desc("dε/dt (Δε per probe)")
            .draw()?;
        for t in &traces {
            let col = family_colour(t.family);
            chart.draw_series(LineSeries::new(
                t.points.iter().map(|p| (p[0], p[1])),
                col.mix(0.7),
            ))?;
            chart.draw_series(
                t.points
                    .iter()
                    .map(|p| Circle::new((p[0], p[1]), 2, col.filled())),
            )?;
        }
        for m in &models {
            let lo = m.domain.eps_lo.max(0.0);
            let hi = m.domain.eps_hi.min(emax * 1.05);
            if hi <= lo {
                continue;
            }
            let f = |e: f64| -m.theta.k * (e - m.theta.eps0);
            chart.draw_series(LineSeries::new([(lo, f(lo)), (hi, f(hi))], BLACK.mix(0.5)))?;
        }
    }
    root.present()?;
    Ok(())
}
