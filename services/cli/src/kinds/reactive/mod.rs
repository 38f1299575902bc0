//! `prehend trial show` for a reactive reach: re-runs the trial from its spec and the served
//! reach model, draws it (`reach.png`), writes its timeline (`timeline.json`, documented in
//! docs/reactive.md, "Recordings") and, with `--rrd FILE`, a rerun recording made by
//! `dashboards/src/prehend_dash/reach_rrd.py` (embedded here; it needs `pip install rerun-sdk`).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use prehend_learn::kinds::reactive::StoredReach;
use prehend_protocol::kinds::reactive::{OBJECT_RADIUS_M, ReactiveOutcome, ReactiveSpec};
use prehend_protocol::report::{Figure, Panel, Series, Style, circle, palette};
use prehend_sim::kinds::reactive::reach_timeline::Timeline;

const REACH_RRD_PY: &str = include_str!("../../../../../dashboards/src/prehend_dash/reach_rrd.py");

fn line(label: &str, colour: u8, style: Style, points: Vec<[f64; 2]>) -> Series {
    Series {
        label: label.into(),
        colour,
        style,
        width: 2,
        points,
    }
}

/// From above: the planned and the followed palm path, the clutter, the object and the
/// hand–clutter contacts; over time: the set-point apertures and the fields' pushes.
fn figure(t: &Timeline, o: &ReactiveOutcome, spec: &ReactiveSpec) -> Figure {
    let cm = |p: &[f64; 3]| [p[0] * 100.0, p[1] * 100.0];
    let mut top: Vec<Series> = o
        .clutter
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let label = if i == 0 { "clutter" } else { "" };
            line(
                label,
                palette::GREY,
                Style::Line,
                circle(c[0] * 100.0, c[1] * 100.0, c[2] * 100.0),
            )
        })
        .collect();
    top.push(line(
        "object",
        palette::BLACK,
        Style::Line,
        circle(0.0, 0.0, OBJECT_RADIUS_M * 100.0),
    ));
    let reach: Vec<_> = t.frames.iter().filter(|f| f.setpoint.is_some()).collect();
    top.push(line(
        "planned palm",
        palette::GREEN,
        Style::Dashed,
        reach
            .iter()
            .map(|f| cm(&f.setpoint.as_ref().unwrap().palm.position))
            .collect(),
    ));
    top.push(line(
        "palm",
        palette::BLUE,
        Style::Line,
        t.frames.iter().map(|f| cm(&f.palm.position)).collect(),
    ));
    let contacts: Vec<[f64; 2]> = t
        .frames
        .iter()
        .flat_map(|f| f.contacts.iter().map(|c| cm(&c.point)))
        .collect();
    if !contacts.is_empty() {
        top.push(Series {
            label: "hand–clutter contact".into(),
            colour: palette::PINK,
            style: Style::Points,
            width: 3,
            points: contacts,
        });
    }
    let time = |f: &&prehend_sim::kinds::reactive::reach_timeline::Frame| f.t;
    let fingers = reach
        .first()
        .map_or(0, |f| f.setpoint.as_ref().unwrap().apertures.len());
    let mut open = Vec::new();
    let mut push = vec![line(
        "reaching push |−u| (m/s²)",
        palette::ORANGE,
        Style::Line,
        reach
            .iter()
            .map(|f| {
                let u = f.setpoint.as_ref().unwrap().reach_push;
                [time(f), (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt()]
            })
            .collect(),
    )];
    for k in 0..fingers {
        let label = format!("finger {k}");
        open.push(line(
            &label,
            k as u8,
            Style::Line,
            reach
                .iter()
                .map(|f| [time(f), f.setpoint.as_ref().unwrap().apertures[k]])
                .collect(),
        ));
        push.push(line(
            &format!("finger {k} opening push"),
            k as u8,
            Style::Dashed,
            reach
                .iter()
                .map(|f| [time(f), f.setpoint.as_ref().unwrap().finger_push[k]])
                .collect(),
        ));
    }
    Figure {
        file: "reach.png".into(),
        caption: String::new(),
        columns: 3,
        panel_width: 520,
        panel_height: 440,
        panels: vec![
            Panel {
                title: format!(
                    "seed {}, {}: clutter contact {}",
                    spec.seed,
                    spec.condition.name(),
                    format!("{:?}", o.clutter_contact).to_lowercase()
                ),
                x_label: "x (cm)".into(),
                y_label: "y (cm)".into(),
                x_range: None,
                y_range: None,
                series: top,
            },
            Panel {
                title: "the fingers' set-points".into(),
                x_label: "time (s)".into(),
                y_label: "aperture (rad)".into(),
                x_range: None,
                y_range: None,
                series: open,
            },
            Panel {
                title: "the fields' pushes".into(),
                x_label: "time (s)".into(),
                y_label: "push".into(),
                x_range: None,
                y_range: None,
                series: push,
            },
        ],
    }
}

pub fn write_reach(
    spec: &ReactiveSpec,
    logged: &ReactiveOutcome,
    stored: &StoredReach,
    out_dir: &Path,
    rrd: Option<&Path>,
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("creating output directory {}", out_dir.display()))?;
    let (outcome, timeline) =
        prehend_sim::kinds::reactive::record(spec, stored).context("re-running the reach")?;
    if &outcome != logged {
        eprintln!(
            "warning: the re-run reach differs from the logged outcome (a worker of another build?); drawing the re-run"
        );
    }
    let mut written = Vec::new();
    let png = out_dir.join("reach.png");
    crate::render::figure_png(&figure(&timeline, &outcome, spec), &png)?;
    written.push(png);
    let json = out_dir.join("timeline.json");
    std::fs::write(&json, serde_json::to_vec(&timeline)?)
        .with_context(|| format!("writing {}", json.display()))?;
    written.push(json.clone());
    if let Some(rrd) = rrd {
        write_rrd(&json, rrd)?;
        written.push(rrd.to_path_buf());
    }
    Ok(written)
}

/// Runs the embedded `reach_rrd.py` with `python3` (or `$PYTHON`).
fn write_rrd(timeline: &Path, rrd: &Path) -> anyhow::Result<()> {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let mut child = std::process::Command::new(&python)
        .arg("-")
        .arg(timeline)
        .arg(rrd)
        .stdin(std::process::Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {python} for the rerun recording (--rrd)"))?;
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().context("python's stdin")?;
        stdin.write_all(REACH_RRD_PY.as_bytes())?;
    }
    let status = child.wait()?;
    if !status.success() {
        bail!(
            "{python} could not write the rerun recording {} ({status}); it needs `pip install rerun-sdk` (see dashboards/README.md)",
            rrd.display()
        );
    }
    Ok(())
}
