//! Exploration: part (a)'s data and learner on a few prisms.
use prehend_protocol::kinds::vision::*;
use prehend_sim::kinds::vision::view_grasps::*;
use std::time::Instant;

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10);
    let yaws = 24;
    let mut views = Vec::new();
    let mut scores_rows: Vec<[Vec<f64>; 2]> = Vec::new();
    let t = Instant::now();
    // CACHE=path: the data phase is read from (or written to) this JSON file.
    let cache = std::env::var("CACHE").ok();
    if let Some(text) = cache.as_ref().and_then(|c| std::fs::read_to_string(c).ok()) {
        (views, scores_rows) = serde_json::from_str(&text).unwrap();
    }
    for i in 0..if views.is_empty() { n } else { 0 } {
        for family in FAMILIES {
            let spec = ViewGraspsSpec {
                family,
                seed: 1000 + i,
                yaws,
            };
            let o = run_view_grasps(&spec).unwrap();
            let score = |m: Option<f64>| prehend_learn::quality::score(m.unwrap_or(f64::NAN));
            let mut hand = [0.0; 2];
            let mut mu0 = [Vec::new(), Vec::new()];
            let mut means = [0.0; 2];
            for g in GraspType::ALL {
                let row = &o.grasps[g.index()];
                let w: i64 = std::env::var("W")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(1);
                let n = row.len() as i64;
                let smooth = |k: i64| {
                    (-w..=w)
                        .map(|d| score(row[((k + d).rem_euclid(n)) as usize].mu0_unit))
                        .sum::<f64>()
                };
                let k = (0..n)
                    .max_by(|a, b| smooth(*a).total_cmp(&smooth(*b)))
                    .unwrap() as usize;
                let best = row[k];
                hand[g.index()] = k as f64 * std::f64::consts::TAU / yaws as f64;
                let _ = best;
                mu0[g.index()] = row
                    .iter()
                    .map(|y| y.mu0_unit.unwrap_or(2.0).min(2.0))
                    .collect();
                means[g.index()] =
                    row.iter().map(|y| score(y.mu0_unit)).sum::<f64>() / row.len() as f64;
            }
            let row: Vec<String> = o.grasps[0]
                .iter()
                .map(|y| format!("{:.2}", score(y.mu0_unit)))
                .collect();
            if std::env::var("Q").is_err() {
                println!(
                    "{family:?} yaw {:.2} mean2 {:.2} mean3 {:.2} best {hand:?} mu0 {mu0:?} T1: {}",
                    o.pose.yaw,
                    means[0],
                    means[1],
                    row.join(" ")
                );
            }
            scores_rows
                .push([0, 1].map(|g| o.grasps[g].iter().map(|y| score(y.mu0_unit)).collect()));
            views.push(TrainView {
                view: PrismView {
                    family,
                    params: o.params,
                    yaw: o.pose.yaw,
                    seed: prehend_protocol::kinds::vision::image_seed(1000 + i),
                },
                hand,
                mu0,
            });
        }
    }
    println!("data: {:.1} s", t.elapsed().as_secs_f64());
    if let Some(c) = &cache {
        std::fs::write(c, serde_json::to_string(&(&views, &scores_rows)).unwrap()).unwrap();
    }
    let rows = scores_rows;
    // TRAIN=k: the first k prisms of each family train, the rest test (default: half).
    let half = std::env::var("TRAIN")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .map_or(views.len() / 2, |k| 2 * k);
    let spec = OrientationLearnSpec {
        fold: Some(0),
        size: 64,
        train: views[..half].to_vec(),
        test: views[half..].iter().map(|v| v.view.clone()).collect(),
        learn: {
            // EXT=px: the longest link a constellation may grow by (tuning the type choice).
            let mut l = OrientationSettings::default();
            if let Some(v) = std::env::var("EXT").ok().and_then(|v| v.parse().ok()) {
                l.extend_max = v;
            }
            l
        },
        seed: 3,
    };
    let t = Instant::now();
    let o = run_orientation_learn(&spec).unwrap();
    println!(
        "learn: {:.1} s, features {:?} steps {:?}",
        t.elapsed().as_secs_f64(),
        o.features,
        o.steps
    );
    for (v, r) in views[half..].iter().zip(&o.recommended) {
        let errs: Vec<String> = GraspType::ALL
            .iter()
            .map(|g| match r[g.index()] {
                Some(rec) => format!(
                    "{:.0}° (exp μ0 {:?})",
                    prehend_learn::orientation_learning::error_modulo(
                        rec.yaw,
                        v.hand[g.index()],
                        g.symmetry(v.view.family)
                    )
                    .to_degrees(),
                    rec.expected_mu0.map(|m| (m * 100.0).round() / 100.0)
                ),
                None => "-".into(),
            })
            .collect();
        println!("{:?}: {}", v.view.family, errs.join(" | "));
    }
    let mut tot = [[0.0; 4]; 2];
    let mut cnt = [0.0; 2];
    for ((v, r), row) in views[half..].iter().zip(&o.recommended).zip(&rows[half..]) {
        let fam = (v.view.family == prehend_protocol::grasp::ObjectFamily::TriPrism) as usize;
        cnt[fam] += 1.0;
        for g in 0..2 {
            let mean = row[g].iter().sum::<f64>() / row[g].len() as f64;
            tot[fam][2 * g] += mean;
            if let Some(rec) = r[g] {
                tot[fam][2 * g + 1] +=
                    prehend_learn::orientation_learning::utility_at(&row[g], rec.yaw);
            } else {
                tot[fam][2 * g + 1] += mean;
            }
        }
    }
    // The type choice: how often the chosen type's recommended yaw scores at least as well
    // as the other type's.
    let mut chose3 = [0.0; 2];
    let mut chosen_score = [0.0; 2];
    for ((v, r), row) in views[half..].iter().zip(&o.recommended).zip(&rows[half..]) {
        let fam = (v.view.family == prehend_protocol::grasp::ObjectFamily::TriPrism) as usize;
        let pick = {
            let e = |g: usize| r[g].map(|x| x.expected_mu0.unwrap_or(2.0));
            match (e(0), e(1)) {
                (Some(a), Some(b)) if a < b => 0,
                (_, Some(_)) => 1,
                (Some(_), None) => 0,
                _ => 1,
            }
        };
        chose3[fam] += pick as f64;
        chosen_score[fam] += r[pick]
            .map(|rec| prehend_learn::orientation_learning::utility_at(&row[pick], rec.yaw))
            .unwrap_or(row[pick].iter().sum::<f64>() / row[pick].len() as f64);
    }
    for f in 0..2 {
        println!(
            "family {f}: chose 3f {:.2}, chosen score {:.3}",
            chose3[f] / cnt[f],
            chosen_score[f] / cnt[f]
        );
    }
    for f in 0..2 {
        println!(
            "family {f}: native2 {:.3} vision2 {:.3} native3 {:.3} vision3 {:.3}",
            tot[f][0] / cnt[f],
            tot[f][1] / cnt[f],
            tot[f][2] / cnt[f],
            tot[f][3] / cnt[f]
        );
    }
}
