//! The `reach` policy: plans a reach with the stored motor primitives and fields for a client's
//! start, goal, approach and descriptors (`prehend/policies/<id>/reach`, JSON).

use nalgebra::Vector3;
use prehend_learn::fields::Ecvd;
use prehend_learn::kinds::reactive::{StoredReach, TabulatedHand};
use prehend_learn::reach::{FieldSwitches, ReachRequest};
use prehend_protocol::ErrorReply;
use prehend_protocol::experiment::excerpt;
use prehend_protocol::kinds::reactive::{
    EcvdJson, MAX_QUERY_ECVDS, MAX_QUERY_WORK, MAX_REACH_M, MIN_REACH_M, REACH_TAUS, ReachQuery,
    ReachReply,
};

use super::{MODEL, model_ref};

const EXAMPLE: &str = r#"{"start": [-0.35, 0, 0.2], "goal": [-0.08, 0, 0.15], "approach": [1, 0, -0.2], "obstacles": [{"position": [-0.2, 0.1, 0.1], "direction": [0, 0, 1]}], "object": []}"#;

fn bad(message: String) -> ErrorReply {
    ErrorReply::bad_request(format!(
        "reach query: {message}; expected JSON like {EXAMPLE}"
    ))
}

fn vector(name: &str, v: [f64; 3]) -> Result<Vector3<f64>, ErrorReply> {
    if v.iter().all(|c| c.is_finite() && c.abs() <= 100.0) {
        Ok(Vector3::from(v))
    } else {
        Err(bad(format!(
            "{name} must be finite, within 100 m of the origin"
        )))
    }
}

fn ecvds(name: &str, given: &[EcvdJson]) -> Result<Vec<Ecvd>, ErrorReply> {
    if given.len() > MAX_QUERY_ECVDS {
        return Err(bad(format!(
            "{} {name} descriptors, at most {MAX_QUERY_ECVDS}",
            given.len()
        )));
    }
    given
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let position = vector(&format!("{name}[{i}].position"), e.position)?;
            let direction = vector(&format!("{name}[{i}].direction"), e.direction)?;
            let length = direction.norm();
            if length < 1e-9 {
                return Err(bad(format!("{name}[{i}].direction has zero length")));
            }
            Ok(Ecvd {
                position,
                direction: direction / length,
            })
        })
        .collect()
}

/// The model a `name` query plans with, or why there is none.
pub(super) fn model_for<'a>(
    stored: Option<&'a StoredReach>,
    name: &str,
) -> Result<&'a StoredReach, ErrorReply> {
    if name != MODEL {
        return Err(ErrorReply::not_found(format!(
            "this experiment serves the policy '{MODEL}', not '{}'",
            excerpt(name)
        )));
    }
    stored.ok_or_else(|| {
        ErrorReply::new(
            "unavailable",
            "no reach model yet: the demonstration trial has not been absorbed",
        )
    })
}

pub(super) fn policy(stored: &StoredReach, query: &[u8]) -> Result<Vec<u8>, ErrorReply> {
    let q: ReachQuery =
        crate::experiments::policy_query("reach", query, &format!("like {EXAMPLE}"))?;
    let start = vector("start", q.start)?;
    let goal = vector("goal", q.goal)?;
    let approach = vector("approach", q.approach)?;
    if approach.norm() < 1e-9 {
        return Err(bad("approach has zero length".into()));
    }
    let reach = (goal - start).norm();
    if reach > MAX_REACH_M {
        return Err(bad(format!(
            "the goal is out of reach: {reach:.3} m from the start, at most {MAX_REACH_M} m"
        )));
    }
    if reach < MIN_REACH_M {
        return Err(bad(format!(
            "the goal is {reach:.4} m from the start; a reach needs at least {MIN_REACH_M} m"
        )));
    }
    let eta = q.eta.unwrap_or(1.0);
    if !(0.0..=1.0).contains(&eta) {
        return Err(bad(format!("eta = {eta} must be in [0, 1]")));
    }
    let dt = q.dt.unwrap_or(0.01);
    if !(0.001..=0.05).contains(&dt) {
        return Err(bad(format!("dt = {dt} must be in [0.001, 0.05] s")));
    }
    let obstacles = ecvds("obstacles", &q.obstacles)?;
    let object = ecvds("object", &q.object)?;
    let model = &stored.model;
    let fingers = model.preshape.dims();
    // Planning costs set-points × descriptors near every finger and the hand; refuse what
    // would hold the coordinator up.
    let steps = REACH_TAUS * model.transport.tau / dt;
    // The reaching field acts on the palm and three points per finger (`contact_points`).
    let hand_points = 1 + 3 * fingers;
    let work = steps * (hand_points * obstacles.len() + fingers * object.len()) as f64;
    if work > MAX_QUERY_WORK {
        return Err(bad(format!(
            "{} obstacle and {} object descriptors at dt = {dt} s are too much work for one query ({work:.0} > {MAX_QUERY_WORK:.0} set-point × descriptor evaluations); send fewer descriptors or a larger dt",
            obstacles.len(),
            object.len()
        )));
    }
    let request = ReachRequest {
        start,
        goal,
        approach,
        fingers_start: &model.preshape.demo_start,
        fingers_goal: None,
        static_preshape: false,
        obstacles: &obstacles,
        object: &object,
        eta,
        switches: FieldSwitches {
            reach: true,
            fingers: true,
        },
        dt,
        duration_taus: REACH_TAUS,
        record_pushes: false,
    };
    debug_assert_eq!(request.fingers_start.len(), fingers);
    let plan = model
        .plan(&TabulatedHand(&stored.hand), &request)
        .map_err(|e| bad(e.to_string()))?;
    let note = (!plan.fields_active).then(|| {
        "no descriptors were given for either field, so no field acts: the reach is the motor \
         primitives alone"
            .to_string()
    });
    let reply = ReachReply {
        model: model_ref(),
        fields: if plan.fields_active { "active" } else { "none" }.into(),
        note,
        t: plan.t,
        phase: plan.phase,
        palm_position: plan
            .palm
            .iter()
            .map(|p| p.translation.vector.into())
            .collect(),
        palm_rotation: plan
            .palm
            .iter()
            .map(|p| [p.rotation.i, p.rotation.j, p.rotation.k, p.rotation.w])
            .collect(),
        apertures: plan.apertures,
        finger_goals: plan.finger_goals,
        finger_goal_sources: plan
            .contact_goals
            .iter()
            .map(|c| if *c { "contact-plane" } else { "demonstration" }.into())
            .collect(),
    };
    crate::experiments::policy_answer(&reply)
}
