//! The premise of the vision issue (docs/notes/two-finger-premise.md): on rectangular and
//! triangular prisms, per controller, the grasp-demo score under seed 000's free-force μ₀ and
//! under the unit-force reading (`quality::mu0_loaded`), the lift/shake result and the phase in
//! which a failed shake lost the object, and for two-finger grasps the distance of the line
//! between the contacts from the centre of mass.
//!
//!   cargo run --release -p prehend-sim --example two_finger_premise -- [seeds]

use nalgebra::Vector3;
use prehend_learn::Contact;
use prehend_learn::quality::{mu0_loaded, score};
use prehend_protocol::grasp::{ContactSubset, GraspSpec, ObjectFamily};
use prehend_sim::grasp::run;
use prehend_sim::physical::{HOLD_S, LIFT_S, SHAKE_CYCLES, SHAKE_HZ, SQUEEZE_S, YAW_HZ};

/// The shake phase a time falls in.
fn phase(t: f64) -> usize {
    let lifted = SQUEEZE_S + LIFT_S + HOLD_S;
    let shaken = lifted + 3.0 * SHAKE_CYCLES / SHAKE_HZ;
    let yawed = shaken + SHAKE_CYCLES / YAW_HZ;
    [SQUEEZE_S, lifted, shaken, yawed]
        .iter()
        .position(|&end| t < end)
        .unwrap_or(4)
}

const PHASES: [&str; 5] = ["squeeze", "lift", "shake", "yaw", "end"];

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("a number of seeds"))
        .unwrap_or(30);
    println!(
        "family      ctl  score(μ₀)  score(loaded)  shake held  lost in [squeeze lift shake yaw end]  line–CoM (mm)"
    );
    for family in [ObjectFamily::RectPrism, ObjectFamily::TriPrism] {
        for c in ContactSubset::ALL {
            let (mut free, mut loaded, mut held, mut lost, mut offsets) =
                (0.0, 0.0, 0, [0u32; 5], Vec::new());
            for seed in 0..seeds {
                let mut s = GraspSpec::seed000(seed, family, c);
                s.physical_test = true;
                let o = run(&s).expect("seed-000 trial");
                free += score(o.mu0.unwrap_or(f64::INFINITY));
                let contacts: Vec<Contact> = o
                    .contacts
                    .iter()
                    .filter_map(|g| {
                        Contact::new(Vector3::from(g.position), Vector3::from(g.normal)).ok()
                    })
                    .collect();
                // The seed-000 families have their frame's origin at the centre of mass.
                let m = mu0_loaded(&contacts, &Vector3::zeros()).unwrap_or(f64::NAN);
                loaded += score(m);
                match o.shake {
                    Some(r) if r.success => held += 1,
                    Some(r) => lost[phase(r.failed_at_s.unwrap_or(f64::INFINITY))] += 1,
                    None => {}
                }
                if let [a, b] = contacts.as_slice() {
                    let d = (b.position - a.position).normalize();
                    let to_com = -a.position;
                    offsets.push(1000.0 * (to_com - d * to_com.dot(&d)).norm());
                }
            }
            offsets.sort_by(f64::total_cmp);
            let median = offsets
                .get(offsets.len() / 2)
                .map_or("–".to_string(), |m| format!("{m:.1}"));
            let n = seeds as f64;
            println!(
                "{:10} {:4} {:10.3} {:14.3} {:>8}/{seeds}  {:?}  {median}",
                family.as_str(),
                c.as_str(),
                free / n,
                loaded / n,
                held,
                lost
            );
        }
    }
    println!("(lost-in columns: {})", PHASES.join(", "));
}
