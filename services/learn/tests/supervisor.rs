//! The supervisor's rules hold for every context, and exploration never picks a forbidden
//! action (property tests).

use prehend_learn::membership::Pattern;
use prehend_learn::qlearning::{Explorer, HapticState, QConfig, QTable, Transition};
use prehend_learn::supervisor::{Action, ActionMask, Context, Rule, Supervisor, finger_bits};
use prehend_protocol::grasp::ContactSubset;
use proptest::prelude::*;

fn arb_controller() -> impl Strategy<Value = Option<ContactSubset>> {
    prop_oneof![
        Just(None),
        (0usize..4).prop_map(|i| Some(ContactSubset::ALL[i]))
    ]
}

prop_compose! {
    fn arb_context()(
        controller in arb_controller(),
        touching in 0u8..8,
        available in 0u8..8,
        probes_used in 0u32..70,
        probe_budget in 0u32..60,
        converged in any::<bool>(),
    ) -> Context {
        Context { controller, touching, available, probes_used, probe_budget, converged }
    }
}

fn arb_rules() -> impl Strategy<Value = Vec<Rule>> {
    proptest::collection::vec(
        prop_oneof![
            Just(Rule::BudgetExhaustedTerminates),
            (0u8..4).prop_map(Rule::MinContactsToTerminate),
            Just(Rule::NoTerminateAtStart),
            Just(Rule::FingersAvailable),
            Just(Rule::TerminateOnlyWhenConverged),
            Just(Rule::SwitchOnlyWhenConverged),
        ],
        0..6,
    )
}

/// A table with arbitrary values at the state, by feeding terminal transitions.
fn table_with(values: &[f64; 5], state: &HapticState) -> QTable {
    let mut t = QTable::new(QConfig::default()).unwrap();
    for (i, v) in values.iter().enumerate() {
        t.update(&Transition {
            state: state.clone(),
            action: Action::ALL[i],
            reward: *v,
            probes: 0,
            next: None,
            next_allowed: ActionMask::NONE,
        })
        .unwrap();
    }
    t
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, .. ProptestConfig::default() })]

    #[test]
    fn exploration_never_breaks_a_rule(
        ctx in arb_context(),
        rules in arb_rules(),
        values in proptest::array::uniform5(-5.0f64..5.0),
        tau in prop_oneof![Just(1e-6), 0.001f64..10.0],
        seed in any::<u64>(),
        pattern in proptest::collection::vec(0u32..20, 0..4),
    ) {
        let sup = Supervisor { rules: rules.clone() };
        let allowed = sup.allowed(&ctx);
        prop_assert!(!allowed.is_empty());
        let state = HapticState { controller: ctx.controller, pattern: Pattern::from_ids(pattern), band: None };
        let table = table_with(&values, &state);
        let mut ex = Explorer::new(seed);
        for _ in 0..16 {
            let a = ex.choose_at(&table, &state, allowed, tau).unwrap();
            prop_assert!(allowed.contains(a), "{a:?} not in {allowed:?}");
            prop_assert!(sup.permits(&ctx, a));
        }
        let g = table.greedy(&state, allowed).unwrap();
        prop_assert!(allowed.contains(g));
        let p = table.boltzmann(&state, allowed, tau);
        for a in Action::ALL {
            if !allowed.contains(a) {
                prop_assert_eq!(p[a.index()], 0.0);
            }
        }
        prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);

        // Each declared rule holds (unless the documented fallback / budget override applies).
        let budget_over = rules.contains(&Rule::BudgetExhaustedTerminates) && ctx.probes_used >= ctx.probe_budget;
        if budget_over {
            prop_assert_eq!(allowed, ActionMask::only(Action::Terminate));
        } else if allowed != ActionMask::only(Action::Terminate) {
            for r in &rules {
                match *r {
                    Rule::MinContactsToTerminate(n) if ctx.touching.count_ones() < u32::from(n) =>
                        prop_assert!(!allowed.contains(Action::Terminate)),
                    Rule::NoTerminateAtStart if ctx.controller.is_none() =>
                        prop_assert!(!allowed.contains(Action::Terminate)),
                    Rule::TerminateOnlyWhenConverged if !ctx.converged =>
                        prop_assert!(!allowed.contains(Action::Terminate)),
                    Rule::SwitchOnlyWhenConverged => {
                        if let (Some(running), false) = (ctx.controller, ctx.converged) {
                            for c in ContactSubset::ALL {
                                if c != running {
                                    prop_assert!(!allowed.contains(Action::run(c)));
                                }
                            }
                        }
                    }
                    Rule::FingersAvailable => {
                        for c in ContactSubset::ALL {
                            if ctx.available & finger_bits(c) != finger_bits(c) {
                                prop_assert!(!allowed.contains(Action::run(c)));
                            }
                        }
                    }
                    _ => {}
                }
            }
        }
    }
}

#[test]
fn seed000_rules_by_hand() {
    let sup = Supervisor::seed000();
    let mut ctx = Context {
        controller: None,
        touching: 0,
        available: 0b111,
        probes_used: 0,
        probe_budget: 50,
        converged: false,
    };
    // At the start: any controller, no terminate.
    assert_eq!(sup.allowed(&ctx), ActionMask(0b0_1111));
    // Running (T,1) with one finger touching: still no terminate.
    ctx.controller = Some(ContactSubset::T1);
    ctx.touching = 0b001;
    assert!(!sup.permits(&ctx, Action::Terminate));
    // Two fingers touching: terminate allowed.
    ctx.touching = 0b011;
    assert_eq!(sup.allowed(&ctx), ActionMask::ALL);
    // Finger 2 broken: no controller that needs it.
    ctx.available = 0b011;
    assert_eq!(
        sup.allowed(&ctx).iter().collect::<Vec<_>>(),
        vec![Action::T1, Action::Terminate]
    );
    // Budget spent: only terminate, whatever else holds.
    ctx.probes_used = 50;
    ctx.touching = 0;
    assert_eq!(sup.allowed(&ctx), ActionMask::only(Action::Terminate));
    // No hand at all before the start: the fallback still lets the trial end.
    ctx.probes_used = 0;
    ctx.available = 0;
    ctx.controller = None;
    assert_eq!(sup.allowed(&ctx), ActionMask::only(Action::Terminate));
    // Rules serialise (postcard and JSON).
    let b = postcard::to_stdvec(&sup).unwrap();
    assert_eq!(postcard::from_bytes::<Supervisor>(&b).unwrap(), sup);
    let j = serde_json::to_string(&sup).unwrap();
    assert_eq!(serde_json::from_str::<Supervisor>(&j).unwrap(), sup);
}
