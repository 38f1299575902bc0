//! Statistics, the report model and the headline scores.

use std::collections::BTreeMap;

use prehend_protocol::grasp::ObjectFamily;
use prehend_protocol::kinds::haptic::{CurveEntry, HapticReport, ReportRow, Stats};

use super::{Arm, Haptic, PHASES, TrialResult, fam_name};

pub fn stats<'a>(results: impl IntoIterator<Item = &'a TrialResult>) -> Stats {
    let v: Vec<&TrialResult> = results.into_iter().collect();
    if v.is_empty() {
        return Stats::default();
    }
    let n = v.len() as f64;
    let mean = v.iter().map(|r| r.score).sum::<f64>() / n;
    let variance = v.iter().map(|r| (r.score - mean).powi(2)).sum::<f64>() / n;
    let mut probes: Vec<f64> = v.iter().map(|r| f64::from(r.probes)).collect();
    let shaken: Vec<bool> = v.iter().filter_map(|r| r.shake).collect();
    Stats {
        n: v.len() as u64,
        above_07: v.iter().filter(|r| r.score > 0.7).count() as f64 / n,
        mean,
        variance,
        median_probes: median(&mut probes),
        shake_success: if shaken.is_empty() {
            0.0
        } else {
            shaken.iter().filter(|s| **s).count() as f64 / shaken.len() as f64
        },
    }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

impl Haptic {
    /// The learned arm pooled over runs.
    fn learned(&self) -> Vec<TrialResult> {
        self.test
            .iter()
            .filter(|(a, _)| matches!(a, Arm::Learned(_)))
            .flat_map(|(_, v)| v.iter().copied())
            .collect()
    }

    /// The report data served as the `report` model.
    pub fn report(&self) -> HapticReport {
        let mut rows = Vec::new();
        let mut arms: Vec<(String, Vec<TrialResult>, Vec<Vec<TrialResult>>)> = Vec::new();
        let per_run: Vec<Vec<TrialResult>> = (0..self.params.runs)
            .map(|r| self.test.get(&Arm::Learned(r)).cloned().unwrap_or_default())
            .collect();
        arms.push(("learned".into(), self.learned(), per_run));
        for (a, v) in &self.test {
            if !matches!(a, Arm::Learned(_)) {
                arms.push((a.label(), v.clone(), Vec::new()));
            }
        }
        for (label, all, runs) in &arms {
            for family in [
                None,
                Some(ObjectFamily::Cylinder),
                Some(ObjectFamily::RectPrism),
                Some(ObjectFamily::TriPrism),
            ] {
                let keep = |r: &&TrialResult| family.is_none_or(|f| r.family == f);
                let s = stats(all.iter().filter(keep));
                let per: Vec<Stats> = runs.iter().map(|v| stats(v.iter().filter(keep))).collect();
                rows.push(ReportRow {
                    arm: label.clone(),
                    family: family.map_or("all", |f| f.as_str()).to_string(),
                    stats: s,
                    runs: per,
                });
            }
        }
        HapticReport {
            params: self.params.clone(),
            seed: self.seed,
            phase: PHASES[self.phase.min(2) as usize].to_string(),
            complete: self.phase >= 3,
            models_kept: self.library.models.len() as u64,
            model_runs: self.library.runs_absorbed,
            oracle: self
                .oracle
                .iter()
                .map(|(f, c)| (fam_name(*f).to_string(), c.as_str().to_string()))
                .collect(),
            thresholds: self
                .thresholds
                .iter()
                .map(|(f, t)| (fam_name(*f).to_string(), *t))
                .collect(),
            models_phase: self
                .model_results
                .iter()
                .map(|((f, c), v)| ReportRow {
                    arm: format!("native-{}", c.as_str()),
                    family: fam_name(*f).to_string(),
                    stats: stats(v),
                    runs: Vec::new(),
                })
                .collect(),
            rows,
            curves: self
                .runs
                .iter()
                .map(|r| {
                    r.curve
                        .iter()
                        .map(|(f, s, p)| CurveEntry {
                            family: *f,
                            score: *s,
                            probes: *p,
                        })
                        .collect()
                })
                .collect(),
            portraits: self.portraits.clone(),
            failed: self.failed,
        }
    }

    pub(super) fn score_table(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        out.insert("models_kept".into(), self.library.models.len() as f64);
        if !self.runs.is_empty() && self.phase >= 1 {
            let recent: Vec<f64> = self
                .runs
                .iter()
                .flat_map(|r| r.curve.iter().rev().take(50).map(|(_, s, _)| *s))
                .collect();
            if !recent.is_empty() {
                out.insert(
                    "learning_recent_mean_score".into(),
                    recent.iter().sum::<f64>() / recent.len() as f64,
                );
            }
        }
        let learned = self.learned();
        if !learned.is_empty() {
            let s = stats(&learned);
            out.insert("learned_above_0.7".into(), s.above_07);
            out.insert("learned_mean_score".into(), s.mean);
            out.insert("learned_median_probes".into(), s.median_probes);
            out.insert("learned_shake_success".into(), s.shake_success);
        }
        let summary_arms = [
            (Arm::Native, "native"),
            (Arm::Oracle, "oracle"),
            (Arm::Threshold, "threshold"),
        ];
        for (arm, key) in summary_arms {
            if let Some(v) = self.test.get(&arm) {
                let s = stats(v);
                out.insert(format!("{key}_above_0.7"), s.above_07);
                out.insert(format!("{key}_mean_score"), s.mean);
                out.insert(format!("{key}_median_probes"), s.median_probes);
                out.insert(format!("{key}_shake_success"), s.shake_success);
            }
        }
        // Per arm and family (`metric/arm/family`: a table on the terminal, and what a
        // replicate summary gives intervals for).
        let per_arm = std::iter::once(("learned", learned.as_slice())).chain(
            summary_arms
                .iter()
                .filter_map(|(a, k)| self.test.get(a).map(|v| (*k, v.as_slice()))),
        );
        for (key, v) in per_arm {
            for family in ObjectFamily::SEED000 {
                let s = stats(v.iter().filter(|r| r.family == family));
                if s.n > 0 {
                    let f = family.as_str();
                    out.insert(format!("above_0.7/{key}/{f}"), s.above_07);
                    out.insert(format!("mean_score/{key}/{f}"), s.mean);
                    out.insert(format!("median_probes/{key}/{f}"), s.median_probes);
                }
            }
        }
        for (f, t) in &self.thresholds {
            out.insert(format!("epsilon_threshold/tau/{}", fam_name(*f)), t.tau);
        }
        out
    }
}
