//! The clutter around the reactive kind's object, and the room a grasp needs in it.
//!
//! Items stand on a ring around the object at uniform angles ([`draw_ring`]), drawn before the
//! approach and without reference to it. The approach is then chosen as an experimenter would
//! choose one: a direction from which the hand, at its goal and on its last few centimetres in,
//! fits between the items at all ([`grasp_room`]). The way there is not cleared: the hand
//! starts 20–40 cm back, outside the ring, and the primitive's own path meets whatever stands
//! in it.

use ::nalgebra::{Isometry3, Point3, Vector2, Vector3};
use prehend_learn::reach::HandKinematics;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::reach_kinematics::SimHand;
use crate::scene::Scene;

/// Items' near sides stand this far from the object's surface (m): far enough in that the hand
/// crosses the ring on its way to any grasp, not so close that the closing fingers must hit
/// them.
pub const RING_M: (f64, f64) = (0.08, 0.25);
/// Items are 3–5 cm across; a circle of 0.75 × the size holds a box's footprint.
pub const ITEM_SIZE_M: (f64, f64) = (0.03, 0.05);
/// Clutter heights: tall enough that most items reach the hand at the grasp height.
pub const CLUTTER_HEIGHT_M: (f64, f64) = (0.10, 0.22);
/// The hand's room: clear of every item by this much, at its goal and over its last
/// [`FINAL_APPROACH_M`] in (the fingers close from the static preshape's widest opening to the
/// grasp there).
pub const ROOM_MARGIN_M: f64 = 0.01;
pub const FINAL_APPROACH_M: f64 = 0.04;

/// One clutter item, drawn before it is put in a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Item {
    pub at: Vector2<f64>,
    /// The radius of a circle round its footprint.
    pub radius: f64,
    pub size: f64,
    pub height: f64,
    pub yaw: f64,
    pub cylinder: bool,
}

/// Up to `n` items on the ring around an object of radius `object_radius` at the origin, not
/// overlapping each other (50 tries each; an item that finds no room is left out).
pub fn draw_ring(rng: &mut ChaCha8Rng, n: usize, object_radius: f64) -> Vec<Item> {
    let mut items: Vec<Item> = Vec::new();
    for _ in 0..n {
        for _ in 0..50 {
            let size = rng.random_range(ITEM_SIZE_M.0..ITEM_SIZE_M.1);
            let radius = 0.75 * size;
            let r = object_radius + radius + rng.random_range(RING_M.0..RING_M.1);
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let at = Vector2::new(r * angle.cos(), r * angle.sin());
            if items
                .iter()
                .any(|o| (o.at - at).norm() <= o.radius + radius + 0.005)
            {
                continue;
            }
            items.push(Item {
                at,
                radius,
                size,
                height: rng.random_range(CLUTTER_HEIGHT_M.0..CLUTTER_HEIGHT_M.1),
                yaw: rng.random_range(0.0..std::f64::consts::TAU),
                cylinder: rng.random_bool(0.5),
            });
            break;
        }
    }
    items
}

/// Puts `items` in `scene` and settles them; returns their footprints (x, y, radius).
pub fn insert(scene: &mut Scene, items: &[Item]) -> Vec<[f64; 3]> {
    for i in items {
        scene.insert_clutter_item(i.at.x, i.at.y, i.yaw, i.size, i.height, i.cylinder);
    }
    scene.register_clutter();
    items.iter().map(|i| [i.at.x, i.at.y, i.radius]).collect()
}

/// Points (seen from above) that the hand covers at the planner's palm pose `palm` with the
/// fingers anywhere between `closed` and `widest`, and on its last [`FINAL_APPROACH_M`] in
/// along `approach`: the palm's box and every finger's base–tip chord, 1 cm apart or closer.
pub fn grasp_room(
    hand: &SimHand,
    palm: &Isometry3<f64>,
    approach: &Vector3<f64>,
    (closed, widest): (f64, f64),
) -> Vec<Vector2<f64>> {
    let [hx, hy, hz] = hand.hand.desc.palm_half_extents;
    let mut points = Vec::new();
    for back in [0.0, 0.25, 0.5, 0.75, 1.0] {
        let shift = -approach * (back * FINAL_APPROACH_M);
        let at = Isometry3::translation(shift.x, shift.y, shift.z) * palm;
        let sim_palm = SimHand::palm(&at);
        for (i, j, k) in box_grid(5) {
            let local = Point3::new(hx * i, hy * j, hz * k);
            points.push((sim_palm * local).coords.xy());
        }
        for step in 0..=4 {
            let a = closed + (widest - closed) * step as f64 / 4.0;
            for f in 0..hand.fingers() {
                let base = hand.finger_frame(f, &at, a).translation.vector;
                let tip = hand.tip(f, &at, a);
                for s in 0..=8 {
                    points.push((base + (tip - base) * (s as f64 / 8.0)).xy());
                }
            }
        }
    }
    points
}

/// The grid {−1, −1 + 2/(n−1), …, 1}³ over a box's half extents.
fn box_grid(n: usize) -> impl Iterator<Item = (f64, f64, f64)> {
    let at = move |i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
    (0..n).flat_map(move |i| (0..n).flat_map(move |j| [(at(i), at(j), -1.0), (at(i), at(j), 1.0)]))
}

/// How far the nearest item's edge is from the room's points (m; negative when an item stands
/// in the room; infinite without items).
pub fn clearance(room: &[Vector2<f64>], items: &[Item]) -> f64 {
    items
        .iter()
        .flat_map(|i| room.iter().map(move |p| (p - i.at).norm() - i.radius))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::Hand;
    use prehend_protocol::grasp::HandKind;
    use rand_chacha::rand_core::SeedableRng;

    #[test]
    fn ring_items_stand_on_the_ring_apart_from_each_other() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let items = draw_ring(&mut rng, 24, 0.035);
        assert!(items.len() >= 20, "{} placed", items.len());
        for (k, i) in items.iter().enumerate() {
            let gap = i.at.norm() - 0.035 - i.radius;
            assert!((RING_M.0..RING_M.1).contains(&gap), "item {k}: {gap}");
            for o in &items[..k] {
                assert!((o.at - i.at).norm() > o.radius + i.radius);
            }
        }
        // Uniform angles: every quadrant has some.
        for q in 0..4 {
            let lo = q as f64 * std::f64::consts::FRAC_PI_2 - std::f64::consts::PI;
            let hi = lo + std::f64::consts::FRAC_PI_2;
            assert!(
                items
                    .iter()
                    .any(|i| (lo..hi).contains(&i.at.y.atan2(i.at.x)))
            );
        }
    }

    /// The room covers the palm and the fingers spread wide, and an item in it shows as a
    /// negative clearance: a 1 cm item placed by hand on the palm's centre, and one 50 cm away.
    #[test]
    fn the_room_holds_the_open_hand_and_sees_an_item_in_it() {
        let hand = Hand::builtin(HandKind::Barrett).unwrap();
        let sim = SimHand {
            hand: &hand,
            posture: super::super::power_posture(&hand),
        };
        let approach = Vector3::x();
        let frame = prehend_learn::task_frame::TaskFrame::new(
            Vector3::new(-0.4, 0.04, 0.15),
            Vector3::new(-0.07, 0.0, 0.15),
            approach,
        )
        .unwrap();
        let palm =
            Isometry3::from_parts(Vector3::new(-0.07, 0.0, 0.15).into(), frame.orientation());
        let room = grasp_room(&sim, &palm, &approach, (0.0, 0.98));
        let span = room.iter().map(|p| p.y).fold(0.0f64, |m, y| m.max(y.abs()));
        assert!(span > 0.08 && span < 0.25, "the open hand spans ±{span} m");
        let item = |x: f64, y: f64| Item {
            at: Vector2::new(x, y),
            radius: 0.01,
            size: 0.013,
            height: 0.1,
            yaw: 0.0,
            cylinder: true,
        };
        assert!(clearance(&room, &[item(-0.07, 0.0)]) < 0.0);
        assert!(clearance(&room, &[item(-0.07, 0.5)]) > 0.2);
        assert_eq!(clearance(&room, &[]), f64::INFINITY);
    }
}
