//! Canonical-grasp work as the service runs it: a teleoperation record becomes a split grasp
//! data set with eigengrasp coordinates (the coordinator), and one (candidate, restart) fit
//! item runs on it (a worker). Conversions between the wire types and `canonical`'s.

use nalgebra::{DMatrix, DVector, Matrix3, Quaternion, UnitQuaternion, Vector3, Vector4};
use prehend_protocol::kinds::canonical::{
    CanonicalFitOutcome, CanonicalFitSpec, GraspDataset, TeleopOutcome, WireComponent,
};

use crate::LearnError;
use crate::axial::{Girdle, Watson};
use crate::canonical::{
    self, Candidate, Component, EmSettings, GraspData, GraspMixture, Orientation, RestartOutcome,
};
use crate::eigengrasp::Eigengrasps;

/// The palm's position for a grasp centre `centre` and a hand orientation `rotation` (object
/// frame): the palm is `GRASP_DEPTH` behind the centre along its normal (its z axis).
pub fn palm_position(centre: &Vector3<f64>, rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    centre + rotation * Vector3::z() * prehend_protocol::kinds::canonical::GRASP_DEPTH
}

/// The grasp centre of a palm pose: the inverse of [`palm_position`].
pub fn grasp_centre(palm: &Vector3<f64>, rotation: &UnitQuaternion<f64>) -> Vector3<f64> {
    palm - rotation * Vector3::z() * prehend_protocol::kinds::canonical::GRASP_DEPTH
}

/// Share of the joint variance the eigengrasps keep (seed 004).
pub const MIN_EXPLAINED: f64 = 0.98;

/// The split of `n` samples: a seeded random 60% train, 20% validation set 1, 20% validation
/// set 2 (the counts rounded down, the rest to training). The record is in time order, so the
/// split is drawn, not cut.
pub fn random_split(n: usize, seed: u64) -> Vec<u8> {
    use rand::Rng;
    use rand_chacha::rand_core::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let mut split = vec![0u8; n];
    for (rank, &i) in order.iter().enumerate() {
        split[i] = match rank {
            r if r < n / 5 => 1,
            r if r < 2 * (n / 5) => 2,
            _ => 0,
        };
    }
    split
}

/// The data set of a teleoperation record: its split (drawn with `split_seed`), and eigengrasp
/// coordinates of every posture from the principal components of the training postures.
pub fn dataset(record: &TeleopOutcome, split_seed: u64) -> Result<GraspDataset, LearnError> {
    let n = record.labels.len();
    let d = record.dofs as usize;
    let split = random_split(n, split_seed);
    let train: Vec<usize> = (0..n).filter(|&i| split[i] == 0).collect();
    let postures = DMatrix::from_fn(train.len(), d, |r, c| record.joints[train[r] * d + c]);
    let eigen = Eigengrasps::fit(&postures, MIN_EXPLAINED)?;
    let mut fingers = Vec::with_capacity(n * eigen.k());
    for i in 0..n {
        let p = DVector::from_column_slice(&record.joints[i * d..(i + 1) * d]);
        fingers.extend(eigen.project(&p).iter());
    }
    Ok(GraspDataset {
        positions: record.positions.clone(),
        orientations: record.orientations.clone(),
        finger_dim: eigen.k() as u32,
        fingers,
        split,
        labels: record.labels.clone(),
        posture_mean: eigen.mean.iter().copied().collect(),
        eigengrasps: eigen.basis.transpose().iter().copied().collect(),
    })
}

/// The joint angles p̄ + V̂â of eigengrasp coordinates `a` (a cluster's preshape); `None` when
/// `a` does not have the data set's eigengrasp dimension.
pub fn preshape(data: &GraspDataset, a: &[f64]) -> Option<Vec<f64>> {
    let k = data.finger_dim as usize;
    let d = data.posture_mean.len();
    if a.len() != k || data.eigengrasps.len() != d * k {
        return None;
    }
    Some(
        (0..d)
            .map(|j| {
                data.posture_mean[j]
                    + (0..k)
                        .map(|c| data.eigengrasps[j * k + c] * a[c])
                        .sum::<f64>()
            })
            .collect(),
    )
}

/// The samples of one split, with or without the eigengrasp coordinates.
pub fn grasp_data(data: &GraspDataset, split: u8, fingers: bool) -> GraspData {
    let idx: Vec<usize> = (0..data.split.len())
        .filter(|&i| data.split[i] == split)
        .collect();
    let k = data.finger_dim as usize;
    GraspData {
        positions: idx
            .iter()
            .map(|&i| Vector3::from(data.positions[i]))
            .collect(),
        orientations: idx
            .iter()
            .map(|&i| Vector4::from(data.orientations[i]))
            .collect(),
        fingers: (fingers && k > 0)
            .then(|| DMatrix::from_fn(idx.len(), k, |r, c| data.fingers[idx[r] * k + c])),
    }
}

/// The scripted labels of one split (−1: a transition sample).
pub fn labels(data: &GraspDataset, split: u8) -> Vec<i32> {
    (0..data.split.len())
        .filter(|&i| data.split[i] == split)
        .map(|i| data.labels[i])
        .collect()
}

/// The adjusted Rand index of `mixture`'s clusters against the scripted families on validation
/// set 2, transition samples left out.
pub fn ari_against_script(
    mixture: &GraspMixture,
    data: &GraspDataset,
    fingers: bool,
) -> Result<f64, LearnError> {
    let predicted = mixture.labels(&grasp_data(data, 2, fingers))?;
    let truth = labels(data, 2);
    let keep: Vec<usize> = (0..truth.len()).filter(|&i| truth[i] >= 0).collect();
    Ok(canonical::adjusted_rand_index(
        &keep.iter().map(|&i| predicted[i]).collect::<Vec<_>>(),
        &keep.iter().map(|&i| truth[i] as usize).collect::<Vec<_>>(),
    ))
}

/// The training split alone: what workers get. They never see the validation sets, and the
/// scripted labels stay with the coordinator (EM does not read them, and a worker has no use
/// for the answer key).
pub fn training_only(data: &GraspDataset) -> GraspDataset {
    let keep: Vec<usize> = (0..data.split.len())
        .filter(|&i| data.split[i] == 0)
        .collect();
    let k = data.finger_dim as usize;
    GraspDataset {
        positions: keep.iter().map(|&i| data.positions[i]).collect(),
        orientations: keep.iter().map(|&i| data.orientations[i]).collect(),
        finger_dim: data.finger_dim,
        fingers: keep
            .iter()
            .flat_map(|&i| data.fingers[i * k..(i + 1) * k].iter().copied())
            .collect(),
        split: vec![0; keep.len()],
        labels: Vec::new(),
        posture_mean: data.posture_mean.clone(),
        eigengrasps: data.eigengrasps.clone(),
    }
}

impl crate::fit_job::RunFit for CanonicalFitSpec {
    type Data = GraspDataset;
    /// Runs one fit item on the training split (a worker).
    fn run(&self, data: &GraspDataset) -> Result<CanonicalFitOutcome, LearnError> {
        run(self, data)
    }
}

/// Runs one fit item on the training split.
pub fn run(
    spec: &CanonicalFitSpec,
    data: &GraspDataset,
) -> Result<CanonicalFitOutcome, LearnError> {
    let train = grasp_data(data, 0, spec.fingers);
    let settings = EmSettings {
        max_iter: spec.max_iter as usize,
        tol: spec.tol,
        ..EmSettings::default()
    };
    let candidate = Candidate {
        clusters: spec.clusters as usize,
        girdles: spec.girdles as usize,
    };
    let fit = canonical::fit_restart(&train, candidate, spec.restart, spec.seed, &settings)?;
    Ok(CanonicalFitOutcome {
        clusters: spec.clusters,
        girdles: spec.girdles,
        restart: spec.restart,
        fingers: spec.fingers,
        log_likelihood: fit.ln_likelihood,
        iterations: fit.iterations as u32,
        converged: fit.converged,
        components: to_wire(&fit.mixture),
    })
}

/// A reported fit as the coordinator scores it on the validation splits of the whole data
/// set: the same numbers `canonical::run_restart` gives in one process.
pub fn score(
    outcome: &CanonicalFitOutcome,
    data: &GraspDataset,
    lambda: f64,
) -> Result<RestartOutcome, LearnError> {
    let fit = canonical::CanonicalFit {
        mixture: from_wire(&outcome.components)?,
        ln_likelihood: outcome.log_likelihood,
        iterations: outcome.iterations as usize,
        converged: outcome.converged,
    };
    let candidate = Candidate {
        clusters: outcome.clusters as usize,
        girdles: outcome.girdles as usize,
    };
    let v = |s: u8| grasp_data(data, s, outcome.fingers);
    Ok(RestartOutcome::scored(
        candidate,
        outcome.restart,
        fit,
        [&v(1), &v(2)],
        lambda,
    ))
}

pub fn to_wire(m: &GraspMixture) -> Vec<WireComponent> {
    m.components
        .iter()
        .map(|c| {
            let (girdle, axes, kappa) = match &c.orientation {
                Orientation::Watson(w) => (false, vec![w.u.into()], w.kappa),
                Orientation::Girdle(g) => (true, vec![g.u1.into(), g.u2.into()], g.kappa),
            };
            WireComponent {
                weight: c.weight,
                position_mean: c.position_mean.into(),
                position_cov: c
                    .position_cov
                    .transpose()
                    .as_slice()
                    .try_into()
                    .unwrap_or([0.0; 9]),
                girdle,
                axes,
                kappa,
                finger_mean: c.finger_mean.iter().copied().collect(),
                finger_cov: c.finger_cov.transpose().iter().copied().collect(),
            }
        })
        .collect()
}

/// The mixture of wire components; `Err` if they do not make one (a lying or broken report).
pub fn from_wire(components: &[WireComponent]) -> Result<GraspMixture, LearnError> {
    let bad = |reason| LearnError::InvalidParameter {
        name: "canonical mixture",
        reason,
    };
    let components = components
        .iter()
        .map(|w| {
            let k = w.finger_mean.len();
            if w.finger_cov.len() != k * k {
                return Err(bad("finger covariance of the wrong size"));
            }
            let orientation = match (w.girdle, w.axes.as_slice()) {
                (false, [u]) => Orientation::Watson(Watson {
                    u: Vector4::from(*u),
                    kappa: w.kappa,
                }),
                (true, [u1, u2]) => Orientation::Girdle(Girdle {
                    u1: Vector4::from(*u1),
                    u2: Vector4::from(*u2),
                    kappa: w.kappa,
                }),
                _ => return Err(bad("wrong number of axes")),
            };
            Ok(Component {
                weight: w.weight,
                position_mean: Vector3::from(w.position_mean),
                position_cov: Matrix3::from_row_slice(&w.position_cov),
                orientation,
                finger_mean: DVector::from_vec(w.finger_mean.clone()),
                finger_cov: DMatrix::from_row_slice(k, k, &w.finger_cov),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let m = GraspMixture { components };
    // Every density must evaluate: positive-definite covariances, finite numbers.
    let probe = GraspData {
        positions: vec![
            m.components
                .first()
                .map_or(Vector3::zeros(), |c| c.position_mean),
        ],
        orientations: vec![Vector4::new(0.0, 0.0, 0.0, 1.0)],
        fingers: m.components.first().and_then(|c| {
            (!c.finger_mean.is_empty())
                .then(|| DMatrix::from_row_slice(1, c.finger_mean.len(), c.finger_mean.as_slice()))
        }),
    };
    m.responsibilities(&probe)?;
    Ok(m)
}

/// The orientation (object frame) a hand reaches for in a component with orientation `axes`
/// (quaternions i, j, k, w): the Watson axis, or the point of the girdle's circle nearest
/// `current`, the hand's own orientation in the object frame (seed 004: "the nearest point on
/// the circle").
pub fn target_orientation(axes: &[[f64; 4]], current: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let unit =
        |q: Vector4<f64>| UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z));
    match axes {
        [u1, u2] => {
            let girdle = Girdle {
                u1: Vector4::from(*u1),
                u2: Vector4::from(*u2),
                kappa: 0.0,
            };
            let c = current.coords;
            unit(girdle.nearest(&Vector4::new(c.x, c.y, c.z, c.w)))
        }
        [u, ..] => unit(Vector4::from(*u)),
        [] => *current,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_is_60_20_20_drawn_from_its_seed() {
        let split = random_split(1000, 7);
        let count = |k: u8| split.iter().filter(|s| **s == k).count();
        assert_eq!((count(0), count(1), count(2)), (600, 200, 200));
        assert_eq!(split, random_split(1000, 7));
        assert_ne!(split, random_split(1000, 8));
        // Drawn, not cut: each fifth of the record holds every set.
        for fifth in split.chunks(200) {
            for k in 0..3 {
                assert!(fifth.contains(&k), "{k}");
            }
        }
        let odd = random_split(11, 1);
        assert_eq!(odd.iter().filter(|s| **s == 0).count(), 7);
    }

    #[test]
    fn palm_and_grasp_centre_are_inverse() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let c = Vector3::new(0.1, -0.02, 0.03);
        let palm = palm_position(&c, &r);
        let depth = prehend_protocol::kinds::canonical::GRASP_DEPTH;
        assert!(((palm - c).norm() - depth).abs() < 1e-12);
        assert!(((palm - c).normalize() - r * Vector3::z()).norm() < 1e-12);
        assert!((grasp_centre(&palm, &r) - c).norm() < 1e-12);
    }
}
