//! Seed 002's finger goals ("Goals"): each finger's preshape ends where its tip meets the
//! object's local contact plane, fitted ([`contact_line`]) to the object's descriptors in the
//! finger's frame — origin at the finger's base, z normal to the palm, y along the finger
//! extended into the palm's plane. The paper turns the hand so that the contact plane contains
//! that z; the plane is then the line y = p̃_y + tan φ · x, and "the desired Y position of the
//! fingertip" becomes a joint angle by inverse kinematics, here a search over the aperture.

use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::LearnError;
use crate::fields::{ContactLine, Ecvd, contact_line};
use crate::reach::HandKinematics;

/// The parameters the paper leaves open (the values: `kinds::reactive::tuned_finger_goal`, chosen
/// on the tuning seeds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactGoal {
    /// σ_x, σ_y, σ_z of the descriptors' weights about the finger's base (m): thin across the
    /// finger's width (x) and sideways (y), so that the side of the object facing the finger
    /// counts and the far side does not; long along the approach (z), the finger's length.
    pub sigma: Vector3<f64>,
    /// How far outside the contact line the fingertip ends (m): the descriptors' noise, the
    /// fingertip's radius, and the finger's own bulk, which a line through the tip alone
    /// ignores.
    pub clearance: f64,
    /// The narrowest preshape goal (an aperture, rad): a finger does not curl in past it to
    /// meet a plane behind its base.
    pub narrowest: f64,
}

impl ContactGoal {
    pub fn check(&self) -> Result<(), LearnError> {
        if !(self.sigma.iter().all(|s| s.is_finite() && *s > 0.0)
            && self.clearance.is_finite()
            && self.narrowest.is_finite())
        {
            return Err(LearnError::InvalidParameter {
                name: "contact goal",
                reason: "σ must be finite and > 0, the clearance and narrowest aperture finite",
            });
        }
        Ok(())
    }
}

/// Apertures searched for the goal, from the widest down.
const SEARCH_STEPS: usize = 240;

/// Finger `f`'s contact-plane frame with the palm at `palm` (see the module comment). The
/// flexion axis is found from the tip's motion, so any [`HandKinematics`] will do.
pub fn palm_plane_frame(
    hand: &dyn HandKinematics,
    f: usize,
    palm: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    let (lo, hi) = hand.aperture_range();
    let base = hand.finger_frame(f, palm, hi).translation.vector;
    let open = hand.tip(f, palm, hi) - base;
    let half = hand.tip(f, palm, 0.5 * (lo + hi)) - base;
    let normal = palm.rotation * Vector3::x();
    let axis = open.cross(&half);
    let mut x = axis - normal * normal.dot(&axis);
    if x.norm() < 1e-9 {
        return None;
    }
    x.normalize_mut();
    let mut y = normal.cross(&x);
    if y.dot(&open) < 0.0 {
        (x, y) = (-x, -y);
    }
    let rotation = Rotation3::from_basis_unchecked(&[x, y, normal]);
    Some(Isometry3::from_parts(
        base.into(),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// A finger sees the object when some descriptor's weight exp(−Σ v²/σ²) reaches this (the
/// line's fit rescales the weights, so that it alone cannot tell near from far).
pub const NEAR_WEIGHT: f64 = 1e-3;

/// Finger `f`'s contact-plane frame and the contact line fitted in it to `object` (world
/// coordinates); `None` when no descriptor is near the finger ([`NEAR_WEIGHT`]).
pub fn finger_contact_line(
    hand: &dyn HandKinematics,
    f: usize,
    palm: &Isometry3<f64>,
    object: &[Ecvd],
    goal: &ContactGoal,
) -> Option<(Isometry3<f64>, ContactLine)> {
    let frame = palm_plane_frame(hand, f, palm)?;
    let to_finger = frame.inverse();
    let local: Vec<Ecvd> = object.iter().map(|e| e.transformed(&to_finger)).collect();
    let nearest = local
        .iter()
        .map(|e| e.position.component_div(&goal.sigma).norm_squared())
        .fold(f64::INFINITY, f64::min);
    if (-nearest).exp() < NEAR_WEIGHT {
        return None;
    }
    Some((frame, contact_line(&local, &goal.sigma)?))
}

/// Finger `f`'s preshape goal with the palm at `palm`: the narrowest aperture, searched from the
/// widest down, at which the tip is still [`ContactGoal::clearance`] outside the contact line
/// fitted to `object` (world coordinates), measured along the frame's y (a slanted line at φ is
/// then c · cos φ away at right angles; φ ≈ 0 on the sides the trials grasp). The widest when
/// even that does not clear; `None` without a contact line (no descriptors near the finger, or
/// none with a direction across it).
pub fn goal_aperture(
    hand: &dyn HandKinematics,
    f: usize,
    palm: &Isometry3<f64>,
    object: &[Ecvd],
    goal: &ContactGoal,
) -> Option<f64> {
    let (frame, line) = finger_contact_line(hand, f, palm, object, goal)?;
    let to_finger = frame.inverse();
    let slope = line.angle.tan();
    // How far the tip is outside the line (positive: clear of it) at aperture a.
    let outside = |a: f64| {
        let tip = to_finger.transform_point(&hand.tip(f, palm, a).into());
        tip.y - line.offset - slope * tip.x - goal.clearance
    };
    let (lo, hi) = hand.aperture_range();
    let floor = goal.narrowest.clamp(lo, hi);
    let (mut a, mut r) = (hi, outside(hi));
    if r < 0.0 {
        return Some(hi);
    }
    for k in 1..=SEARCH_STEPS {
        let next = hi - (hi - floor) * k as f64 / SEARCH_STEPS as f64;
        let rn = outside(next);
        if rn < 0.0 {
            // The crossing, linearly between the last aperture that clears and this one.
            return Some(a - (a - next) * r / (r - rn));
        }
        (a, r) = (next, rn);
    }
    Some(floor)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_hand::ToyHand;

    const GOAL: ContactGoal = ContactGoal {
        sigma: Vector3::new(0.05, 0.05, 0.2),
        clearance: 0.01,
        narrowest: 0.0,
    };

    /// Edges running along the line y = `offset` + tan(`slope`) · x of [`ToyHand`]'s finger 0's
    /// contact-plane frame (its base at the world's y = 0.04; the frame's x is the world's −z,
    /// its y the world's y, its z the world's x), 2 to 10 cm in front of the palm.
    fn wall(offset: f64, slope: f64) -> Vec<Ecvd> {
        let mut edges = Vec::new();
        for i in 0..9 {
            let forward = 0.02 + 0.01 * i as f64;
            for k in -2..=2 {
                // Frame coordinates (x, y) on the line y = y0 + tan φ · x, edge along it.
                let x = 0.01 * k as f64;
                let y = offset + slope.tan() * x;
                edges.push(Ecvd {
                    // World: x = forward, y = base's 0.04 + frame y, z = −frame x.
                    position: Vector3::new(forward, 0.04 + y, -x),
                    direction: Vector3::new(0.0, slope.sin(), -slope.cos()),
                });
            }
        }
        edges
    }

    /// Finger 0's tip is 0.1 sin a out from its base, so it clears a line at offset p̃ by the
    /// clearance at a = asin((p̃ + 0.01) / 0.1).
    #[test]
    fn the_goal_puts_the_tip_its_clearance_outside_flat_and_slanted_planes() {
        let palm = Isometry3::identity();
        for (offset, slope) in [(0.03, 0.0), (0.02, 0.0), (0.03, 0.5), (0.05, -0.4)] {
            let a = goal_aperture(&ToyHand, 0, &palm, &wall(offset, slope), &GOAL).unwrap();
            // The tip lies at the frame's x = 0, where the line's y is its offset.
            let expected = ((offset + GOAL.clearance) / 0.1).asin();
            assert!(
                (a - expected).abs() < 1e-4,
                "offset {offset}, slope {slope}: {a} against {expected}"
            );
        }
    }

    #[test]
    fn goals_stay_within_the_narrowest_and_the_widest_aperture() {
        let palm = Isometry3::identity();
        // A plane behind the base: the finger does not curl in past the narrowest.
        let behind = goal_aperture(&ToyHand, 0, &palm, &wall(-0.04, 0.0), &GOAL).unwrap();
        assert_eq!(behind, GOAL.narrowest);
        // A plane farther out than the tip reaches: as wide as the finger opens.
        let far = goal_aperture(&ToyHand, 0, &palm, &wall(0.12, 0.0), &GOAL).unwrap();
        assert_eq!(far, ToyHand.aperture_range().1);
        // No descriptors, or only edges along the finger's own frame z: no plane.
        assert!(goal_aperture(&ToyHand, 0, &palm, &[], &GOAL).is_none());
        let along_z = [Ecvd {
            position: Vector3::new(0.05, 0.07, 0.0),
            direction: Vector3::x(),
        }];
        assert!(goal_aperture(&ToyHand, 0, &palm, &along_z, &GOAL).is_none());
        // Edges far from the finger (50 cm sideways): none near it, so no plane, however
        // the fit would weigh them among themselves.
        let far: Vec<Ecvd> = wall(0.5, 0.0);
        assert!(goal_aperture(&ToyHand, 0, &palm, &far, &GOAL).is_none());
    }

    /// The frame turns with the palm: the same wall, turned and moved with the palm, gives the
    /// same goal; and finger 1 (the mirror image) sees its own side.
    #[test]
    fn goals_follow_the_palm_and_each_finger_sees_its_own_side() {
        let turned = Isometry3::new(Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.4, -1.1, 0.7));
        let moved: Vec<Ecvd> = wall(0.03, 0.3)
            .iter()
            .map(|e| e.transformed(&turned))
            .collect();
        let a = goal_aperture(&ToyHand, 0, &turned, &moved, &GOAL).unwrap();
        let b = goal_aperture(&ToyHand, 0, &Isometry3::identity(), &wall(0.03, 0.3), &GOAL);
        assert!((a - b.unwrap()).abs() < 1e-9);
        let mirrored: Vec<Ecvd> = wall(0.03, 0.0)
            .iter()
            .map(|e| Ecvd {
                position: Vector3::new(e.position.x, -e.position.y, e.position.z),
                direction: e.direction,
            })
            .collect();
        let f1 = goal_aperture(&ToyHand, 1, &Isometry3::identity(), &mirrored, &GOAL).unwrap();
        assert!((f1 - 0.4f64.asin()).abs() < 1e-4, "{f1}");
    }
}
