//! `prehend trial show EXP ITEM --out DIR`: PNG renders of a grasp trial (start, first contact,
//! final grasp; intensity beside depth) from the simulation's ray-cast camera, and a plot of its
//! (ε, ε̇) trace. The renders re-run the deterministic trial from its spec.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use plotters::prelude::*;
use prehend_protocol::grasp::{GraspSpec, TracePoint};
use prehend_protocol::trial::{TrialOutcome, TrialSpec};
use prehend_sim::camera::{Image, grasp_snapshots};

const W: u32 = 320;
const H: u32 = 240;

/// Writes the PNGs for one trial into `out_dir` (created if missing) and returns their paths.
/// Grasp trials get three renders and a trace plot; haptic episodes get a render of the start
/// and the trace plot of all segments.
pub fn write_trial_pngs(
    spec: &TrialSpec,
    outcome: &TrialOutcome,
    out_dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("creating output directory {}", out_dir.display()))?;
    let mut written = Vec::new();
    let (Some(grasp), Some(trace)) = (spec.grasp(), outcome.trace()) else {
        bail!(
            "trial kind '{}' has no renders (only grasp trials and policy-driven episodes do)",
            spec.kind()
        );
    };
    // A policy chooses an episode's controllers at run time: only its start is re-rendered.
    let all_snapshots = spec.view::<GraspSpec>().is_some();
    let shots = grasp_snapshots(grasp, W, H).context("re-running the trial for its renders")?;
    for (name, img) in shots {
        if !all_snapshots && name != "start" {
            continue;
        }
        let path = out_dir.join(format!("{name}.png"));
        write_image(&img, &path).with_context(|| format!("writing {}", path.display()))?;
        written.push(path);
    }
    let path = out_dir.join("trace.png");
    write_trace(trace, &path).with_context(|| format!("writing {}", path.display()))?;
    written.push(path);
    Ok(written)
}

/// Intensity (grey) on the left, depth (near = warm, far = cool, nothing = black) on the right.
fn write_image(img: &Image, path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (2 * img.width, img.height)).into_drawing_area();
    root.fill(&BLACK)?;
    let finite = img.depth.iter().copied().filter(|d| d.is_finite());
    let (lo, hi) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), d| {
        (a.min(d), b.max(d))
    });
    let span = (hi - lo).max(1e-6);
    for y in 0..img.height {
        for x in 0..img.width {
            let v = (img.intensity_at(x, y) * 255.0) as u8;
            root.draw_pixel((x as i32, y as i32), &RGBColor(v, v, v))?;
            let d = img.depth_at(x, y);
            let c = if d.is_finite() {
                let t = ((d - lo) / span) as f64;
                HSLColor(0.66 * t, 0.9, 0.5).to_rgba()
            } else {
                BLACK.to_rgba()
            };
            root.draw_pixel(((img.width + x) as i32, y as i32), &c)?;
        }
    }
    root.present()?;
    Ok(())
}

/// ε and ε̇ over probes (top) and the phase portrait (ε, ε̇) (bottom), one colour per segment.
fn write_trace(trace: &[TracePoint], path: &Path) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(400);
    let max_probe = trace.iter().map(|p| p.probe).max().unwrap_or(1).max(1) as f64;
    let eps_max = trace
        .iter()
        .map(|p| p.epsilon)
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.05;
    let dot_abs = trace
        .iter()
        .map(|p| p.epsilon_dot.abs())
        .fold(0.0f64, f64::max)
        .max(1e-3)
        * 1.05;
    let segments: Vec<u8> = {
        let mut v: Vec<u8> = trace.iter().map(|p| p.controller).collect();
        v.dedup();
        v
    };

    let mut chart = ChartBuilder::on(&top)
        .caption("ε (line) and dε per probe (dots)", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_probe, -dot_abs.min(eps_max)..eps_max)?;
    chart
        .configure_mesh()
        .x_desc("probe")
        .y_desc("ε, dε")
        .draw()?;
    for (k, seg) in segments.iter().enumerate() {
        let pts: Vec<&TracePoint> = trace.iter().filter(|p| p.controller == *seg).collect();
        let colour = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.probe as f64, p.epsilon)),
                colour.stroke_width(2),
            ))?
            .label(format!("segment {seg}: ε"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        chart.draw_series(
            pts.iter()
                .map(|p| Circle::new((p.probe as f64, p.epsilon_dot), 3, colour.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;

    let mut phase = ChartBuilder::on(&bottom)
        .caption("phase portrait (ε, dε per probe)", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..eps_max, -dot_abs..dot_abs)?;
    phase.configure_mesh().x_desc("ε").y_desc("dε").draw()?;
    for (k, seg) in segments.iter().enumerate() {
        let pts: Vec<&TracePoint> = trace.iter().filter(|p| p.controller == *seg).collect();
        let colour = Palette99::pick(k).to_rgba();
        phase.draw_series(LineSeries::new(
            pts.iter().map(|p| (p.epsilon, p.epsilon_dot)),
            colour.stroke_width(1),
        ))?;
        phase.draw_series(
            pts.iter()
                .map(|p| Circle::new((p.epsilon, p.epsilon_dot), 3, colour.filled())),
        )?;
    }
    root.present()?;
    Ok(())
}
