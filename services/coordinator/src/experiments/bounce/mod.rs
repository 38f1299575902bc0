//! `bounce`, coordinator side: the example kind of docs/architecture.md, "Adding a kind".
//!
//! It plans one drop per item from a seeded height, fits the rebound ratio c in
//! rebound = c · height by least squares through the origin (c = Σ h·r / Σ h²), serves the
//! fit as the model `restitution` (e = √c) and answers the policy `drop-height`: the height
//! to drop from for a wanted rebound, r / c.

use std::collections::BTreeMap;

use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::ExperimentSpec;
use prehend_protocol::kinds::bounce::{BounceKindParams, BounceParams, DropSpec};
use prehend_protocol::public::CurvePoint;
use serde::{Deserialize, Serialize};

use super::{
    Committed, Effects, Endpoint, Experiment, Kind, Plan, PlanCtx, Planned, Served, mix,
    policy_answer, policy_query,
};

pub const MODEL: &str = "restitution";
pub const POLICY: &str = "drop-height";

impl Kind for BounceKindParams {
    fn create(&self, spec: &ExperimentSpec) -> Result<Box<dyn Experiment>, String> {
        Ok(Box::new(Bounce {
            params: self.bounce.clone(),
            seed: spec.seed,
            planned: 0,
            fit: RatioFit::default(),
        }))
    }
}

pub struct Bounce {
    params: BounceParams,
    seed: u64,
    planned: u64,
    fit: RatioFit,
}

/// The sums of a least-squares line through the origin, so that absorbing is O(1) and a
/// checkpoint is a few numbers whatever the number of drops.
#[derive(Debug, Default, Clone, PartialEq, Serialize, Deserialize)]
struct RatioFit {
    drops: u64,
    failed: u64,
    sum_hh: f64,
    sum_hr: f64,
    sum_rr: f64,
}

impl RatioFit {
    fn add(&mut self, height: f64, rebound: f64) {
        self.drops += 1;
        self.sum_hh += height * height;
        self.sum_hr += height * rebound;
        self.sum_rr += rebound * rebound;
    }

    /// c = Σ h·r / Σ h², once two drops are in.
    fn ratio(&self) -> Option<f64> {
        (self.drops >= 2 && self.sum_hh > 0.0).then(|| self.sum_hr / self.sum_hh)
    }

    /// √(Σ (r − c·h)² / n) = √((Σ r² − c Σ h·r) / n).
    fn residual_rms(&self, c: f64) -> f64 {
        ((self.sum_rr - c * self.sum_hr).max(0.0) / self.drops as f64).sqrt()
    }
}

/// A drop height in `[min, max]` from the item's seed.
fn height(p: &BounceParams, seed: u64) -> f64 {
    let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
    p.min_height + u * (p.max_height - p.min_height)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Query {
    /// The wanted rebound, metres.
    rebound: f64,
}

#[derive(Serialize)]
struct Answer {
    height: f64,
    restitution: f64,
}

impl Experiment for Bounce {
    fn phases(&self) -> Vec<String> {
        vec!["drops".into()]
    }
    fn phase(&self) -> u32 {
        0
    }
    fn total(&self) -> u64 {
        u64::from(self.params.drops)
    }
    fn restore(&mut self, _: u64, _: &Planned) {
        self.planned += 1;
    }
    fn plan(&mut self, ctx: PlanCtx, _: &mut Effects) -> Result<Plan, String> {
        let (p, seed) = (&self.params, self.seed);
        Ok(super::plan_single_phase(
            &mut self.planned,
            u64::from(p.drops),
            ctx,
            |i| {
                DropSpec {
                    height: height(p, mix(seed, i)),
                    restitution: p.restitution,
                }
                .into()
            },
        ))
    }
    fn windowed(&self) -> bool {
        true
    }
    fn checkpoint(&self) -> Option<Vec<u8>> {
        Some(prehend_protocol::codec::to_postcard(&(
            self.planned,
            &self.fit,
        )))
    }
    fn resume(&mut self, bytes: &[u8]) -> Result<(), String> {
        (self.planned, self.fit) =
            prehend_protocol::codec::from_postcard(bytes).map_err(|e| e.to_string())?;
        Ok(())
    }
    fn absorb(&mut self, c: &Committed, out: &mut Effects) {
        let Some((drop, result)) = c.view::<DropSpec>() else {
            return;
        };
        let Ok(o) = result else {
            self.fit.failed += 1;
            return;
        };
        self.fit.add(drop.height, o.rebound);
        out.points.push(CurvePoint {
            series: "rebound_ratio".into(),
            x: c.item as f64,
            y: o.rebound / drop.height,
        });
        if let Some(ratio) = self.fit.ratio() {
            out.points.push(CurvePoint {
                series: "restitution_estimate".into(),
                x: self.fit.drops as f64,
                y: ratio.sqrt(),
            });
        }
    }
    fn scores(&self) -> BTreeMap<String, f64> {
        let mut s = BTreeMap::from([
            ("drops".to_string(), self.fit.drops as f64),
            ("failed".to_string(), self.fit.failed as f64),
        ]);
        if let Some(c) = self.fit.ratio() {
            s.insert("rebound_ratio".into(), c);
            s.insert("restitution".into(), c.sqrt());
            s.insert("residual_rms_m".into(), self.fit.residual_rms(c));
        }
        s
    }
    fn served(&self) -> Vec<Served> {
        vec![
            Served {
                name: MODEL,
                endpoint: Endpoint::Model,
            },
            Served {
                name: POLICY,
                endpoint: Endpoint::Policy,
            },
        ]
    }
    fn model(&self, name: &str) -> Option<(u64, String)> {
        (name == MODEL).then(|| {
            let c = self.fit.ratio();
            let body = serde_json::json!({
                "drops": self.fit.drops,
                "failed": self.fit.failed,
                "rebound_ratio": c,
                "restitution": c.map(f64::sqrt),
                "residual_rms_m": c.map(|c| self.fit.residual_rms(c)),
            });
            (self.fit.drops, body.to_string())
        })
    }
    fn policy(&self, name: &str, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
        if name != POLICY {
            return Err(ErrorReply::not_found(format!(
                "this experiment serves the policy '{POLICY}'"
            )));
        }
        let q: Query = policy_query(POLICY, query, r#"{"rebound": 0.2}"#)?;
        if !(q.rebound.is_finite() && q.rebound > 0.0 && q.rebound <= 5.0) {
            return Err(ErrorReply::bad_request(format!(
                "{POLICY} query: rebound = {} must be in (0, 5] metres",
                q.rebound
            )));
        }
        let c = self
            .fit
            .ratio()
            .ok_or_else(|| ErrorReply::new("unavailable", "fewer than two drops absorbed yet"))?;
        policy_answer(&Answer {
            height: q.rebound / c,
            restitution: c.sqrt(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fit against the closed form of a hand-computed case: heights 1 and 2, rebounds 0.4
    /// and 0.7 give c = (0.4 + 1.4) / (1 + 4) = 0.36 and residuals 0.04 and −0.02.
    #[test]
    fn the_ratio_is_the_least_squares_line_through_the_origin() {
        let mut f = RatioFit::default();
        f.add(1.0, 0.4);
        assert_eq!(f.ratio(), None, "one drop is not a fit");
        f.add(2.0, 0.7);
        let c = f.ratio().unwrap();
        assert!((c - 0.36).abs() < 1e-12, "{c}");
        let rms = ((0.04f64.powi(2) + 0.02f64.powi(2)) / 2.0).sqrt();
        assert!((f.residual_rms(c) - rms).abs() < 1e-12);
    }

    #[test]
    fn heights_stay_in_their_interval() {
        let p = BounceParams::default();
        for i in 0..1000 {
            let h = height(&p, mix(7, i));
            assert!((p.min_height..=p.max_height).contains(&h), "{h}");
        }
    }
}
