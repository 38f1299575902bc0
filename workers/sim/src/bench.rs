//! `prehend bench sim`: CPU cost of grasp trials against the raw rapier step cost of the same
//! scene, measured in the same run (no timed assertions anywhere; this is a report).

use std::fmt;

use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};

use crate::TrialError;
use crate::grasp::{run, run_full};

/// CPU time of the calling thread, seconds.
pub(crate) fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return std::time::UNIX_EPOCH
            .elapsed()
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

pub(crate) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// The seed-000 mix: every family × controller, seeds from `seed`.
pub fn seed000_mix(n: usize, seed: u64) -> Vec<GraspSpec> {
    (0..n)
        .map(|i| {
            let fam = ObjectFamily::SEED000[i % 3];
            let c = ContactSubset::ALL[(i / 3) % 4];
            GraspSpec::seed000(seed.wrapping_add(i as u64), fam, c)
        })
        .collect()
}

#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    pub trials: usize,
    pub repeats: usize,
    /// Median over repeats of the mean CPU ms per grasp trial (no lift/shake).
    pub ms_per_trial: f64,
    pub trials_per_s_per_core: f64,
    /// Median CPU µs of one rapier step of the same scene (hand + dynamic object + support).
    pub us_per_step: f64,
    /// Trial cost in rapier steps: the overhead of control and sensing.
    pub trial_over_step: f64,
    /// Median CPU ms of the lift/shake test alone.
    pub ms_per_shake: f64,
    /// Mean probes per trial.
    pub mean_probes: f64,
}

impl fmt::Display for BenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "grasp trials: {} seed-000 trials (3 families × 4 controllers, ≤ 50 probes, no lift/shake) × {} repeats",
            self.trials, self.repeats
        )?;
        writeln!(f, "{:.3} ms per trial", self.ms_per_trial)?;
        writeln!(f, "{:.0} grasp trials/s/core", self.trials_per_s_per_core)?;
        writeln!(f, "{:.1} probes per trial (mean)", self.mean_probes)?;
        writeln!(
            f,
            "raw rapier step of the same scene: {:.1} µs; trial / step = {:.1} (control + sensing overhead in steps)",
            self.us_per_step, self.trial_over_step
        )?;
        write!(f, "lift/shake test: {:.2} ms per test", self.ms_per_shake)
    }
}

/// Measures `trials` grasp trials `repeats` times (medians over repeats), the raw step cost and
/// the lift/shake test. Runs on the calling thread.
pub fn bench_sim(trials: usize, repeats: usize) -> Result<BenchReport, TrialError> {
    let trials = trials.max(1);
    let repeats = repeats.max(1);
    let specs = seed000_mix(trials, 1000);
    let mut per_trial = Vec::new();
    let mut probes = 0u64;
    for _ in 0..repeats {
        let t0 = thread_cpu_s();
        for s in &specs {
            probes += run(s)?.probes as u64;
        }
        per_trial.push((thread_cpu_s() - t0) * 1e3 / trials as f64);
    }
    let ms_per_trial = median(&mut per_trial);

    // Raw step: the scene of a finished trial, object dynamic, stepping with no control.
    let mut per_step = Vec::new();
    for _ in 0..repeats {
        let mut r = run_full(&specs[0])?;
        let body = r.scene.object_body;
        r.scene.world.bodies[body].set_body_type(rapier3d::prelude::RigidBodyType::Dynamic, true);
        let steps = 240;
        let t0 = thread_cpu_s();
        for _ in 0..steps {
            r.scene.world.step();
        }
        per_step.push((thread_cpu_s() - t0) * 1e6 / steps as f64);
    }
    let us_per_step = median(&mut per_step);

    let mut per_shake = Vec::new();
    for i in 0..repeats {
        let mut s = specs[i % specs.len()].clone();
        s.physical_test = true;
        let mut r = run_full(&GraspSpec {
            physical_test: false,
            ..s.clone()
        })?;
        let contacts: Vec<_> = s
            .controllers
            .last()
            .map(|c| c.fingers())
            .unwrap_or(&[])
            .iter()
            .filter_map(|f| r.scene.sense_tip(*f))
            .collect();
        let t0 = thread_cpu_s();
        crate::physical::lift_and_shake(&mut r.scene, &contacts, &r.object)?;
        per_shake.push((thread_cpu_s() - t0) * 1e3);
    }
    let ms_per_shake = median(&mut per_shake);

    Ok(BenchReport {
        trials,
        repeats,
        ms_per_trial,
        trials_per_s_per_core: 1e3 / ms_per_trial,
        us_per_step,
        trial_over_step: ms_per_trial * 1e3 / us_per_step,
        ms_per_shake,
        mean_probes: probes as f64 / (trials * repeats) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_and_reports_positive_costs() {
        let r = bench_sim(3, 1).unwrap();
        assert!(r.ms_per_trial > 0.0 && r.us_per_step > 0.0 && r.ms_per_shake > 0.0);
        let text = r.to_string();
        assert!(text.contains(" ms per trial"), "{text}");
    }
}
