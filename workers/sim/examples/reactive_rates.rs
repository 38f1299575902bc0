//! Clutter-contact, knock-over and lift rates of the reactive reach against the static
//! preshape on the same seeds: `cargo run --release -p prehend-sim --example reactive_rates
//! [FIRST_SEED] [N] [CLUTTER] [VIEWS] [ETA_PERCENT] [CLEARANCE_MM]`. Prints one line per
//! condition. CLEARANCE_MM overrides the finger goals' tuned clearance, and the environment's
//! `REACH_RHO`, `REACH_SIGMA_D` and `REACH_WIDTH` (m) the reaching field's (for tuning, on tuning
//! seeds only); `ARMS=fields,no-fields` runs those conditions only.

use prehend_protocol::kinds::reactive::{ClutterContact, ReachCondition, ReactiveSpec};
use prehend_sim::kinds::reactive::{demonstrated_model, run};

fn main() {
    let mut args = std::env::args()
        .skip(1)
        .map(|a| a.parse::<u64>().expect("a number"));
    let first = args.next().unwrap_or(1000);
    let n = args.next().unwrap_or(50);
    let clutter = args.next().unwrap_or(8) as u32;
    let views = args.next().unwrap_or(1) as u32;
    let eta = args.next().unwrap_or(100) as f64 / 100.0;
    let mut model = demonstrated_model();
    if let Some(mm) = args.next() {
        model.model.finger_goal.clearance = mm as f64 / 1000.0;
    }
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().expect(k));
    let field = &mut model.model.reach_field;
    field.rho = env("REACH_RHO").unwrap_or(field.rho);
    field.sigma_d = env("REACH_SIGMA_D").unwrap_or(field.sigma_d);
    if let Some(w) = env("REACH_WIDTH") {
        field.widths = nalgebra::Vector3::repeat(w);
    }
    let only = std::env::var("ARMS").ok();
    let conditions = ReachCondition::ALL
        .into_iter()
        .filter(|c| {
            only.as_ref()
                .is_none_or(|o| o.split(',').any(|n| n == c.name()))
        })
        .map(|c| (c.name(), c));
    println!(
        "seeds {first}..{}, {clutter} clutter items, {views} view(s), eta {eta}, finger-goal clearance {} m, reach field {:?}",
        first + n,
        model.model.finger_goal.clearance,
        model.model.reach_field
    );
    for (name, condition) in conditions {
        let (mut glancing, mut hard, mut knocked, mut lifted, mut gap) = (0, 0, 0, 0, 0.0);
        let mut spreads = Vec::new();
        let mut impulses = Vec::new();
        for seed in first..first + n {
            let spec = ReactiveSpec {
                seed,
                condition,
                eta,
                views,
                clutter,
                model: prehend_protocol::work::ModelRef {
                    name: "reach".into(),
                    version: 0,
                },
            };
            let o = run(&spec, &model).expect("trial");
            if std::env::var_os("VERBOSE").is_some() {
                println!("  {name} seed {seed}: {o:?}");
            }
            match o.clutter_contact {
                ClutterContact::None => {}
                ClutterContact::Glancing => glancing += 1,
                ClutterContact::Hard => hard += 1,
            }
            if o.clutter_impulse > 0.0 {
                impulses.push(o.clutter_impulse);
            }
            knocked += usize::from(o.knocked_over);
            lifted += usize::from(o.lifted);
            gap += o.fingertip_gap_m;
            spreads.extend(o.first_contact_spread_s);
        }
        spreads.sort_by(f64::total_cmp);
        let median_spread = spreads.get(spreads.len() / 2).map(|s| 1000.0 * s);
        let pct = |k: usize| 100.0 * k as f64 / n as f64;
        impulses.sort_by(f64::total_cmp);
        let quartiles: Vec<String> = [0.25, 0.5, 0.75]
            .iter()
            .filter(|_| !impulses.is_empty())
            .map(|q| {
                format!(
                    "{:.4}",
                    impulses[((impulses.len() - 1) as f64 * q) as usize]
                )
            })
            .collect();
        println!(
            "{name:>18}: clutter contact {:5.1}% (glancing {:4.1}%, hard {:4.1}%), knocked over {:4.1}%, lifted {:5.1}%, mean fingertip gap {:.1} mm, median first-contact spread {median_spread:.0?} ms, contact impulse quartiles {quartiles:?} N·s",
            pct(glancing + hard),
            pct(glancing),
            pct(hard),
            pct(knocked),
            pct(lifted),
            1000.0 * gap / n as f64
        );
    }
}
