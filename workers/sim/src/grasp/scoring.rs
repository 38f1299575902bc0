//! Grasp scoring: the final contacts' quality metrics (μ₀ and the Ferrari–Canny metric over a
//! pyramidal friction cone) that a finished trial reports, and the virtual-finger grouping of an
//! outcome's contacts (seed 001 Eq. 4–5).

use nalgebra::Vector3;
use prehend_learn::Contact;
use prehend_learn::{control, quality};
use prehend_protocol::grasp::GraspContact;

use super::CONE_EDGES;

/// μ₀ and the Ferrari–Canny metric of `contacts` (units of the wrench residual, centre of mass
/// at the origin) under friction coefficient `friction`: `(None, 0.0)` for fewer than two
/// contacts; a non-finite μ₀ is `None` and a non-finite Ferrari–Canny value is 0.
pub(super) fn quality_metrics(contacts: &[Contact], friction: f64) -> (Option<f64>, f64) {
    if contacts.len() >= 2 {
        let m = quality::mu0(contacts, &Vector3::zeros());
        let fc = quality::ferrari_canny(contacts, &Vector3::zeros(), friction, CONE_EDGES);
        (
            m.is_finite().then_some(m),
            if fc.is_finite() { fc } else { 0.0 },
        )
    } else {
        (None, 0.0)
    }
}

/// Seed 001 Eq. 4–5: the outcome's contacts grouped into virtual fingers (each group of finger
/// indices acts as one frictionless contact at the mean position with the normalised mean
/// normal), object frame. Groups with no sensed contact are skipped; a group whose normals
/// cancel gives a NaN normal (see `prehend_learn::control::virtual_finger`).
pub fn virtual_fingers(contacts: &[GraspContact], groups: &[&[u8]]) -> Vec<Contact> {
    groups
        .iter()
        .filter_map(|g| {
            let members: Vec<Contact> = contacts
                .iter()
                .filter(|c| g.contains(&c.finger))
                .map(|c| Contact {
                    position: Vector3::from(c.position),
                    normal: Vector3::from(c.normal),
                })
                .collect();
            (!members.is_empty()).then(|| control::virtual_finger(&members))
        })
        .collect()
}
