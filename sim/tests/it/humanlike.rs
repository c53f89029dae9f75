//! The human-like herder (`corral_sim::humanlike`): table 5.1's choice mix, a reaction
//! delay, heading noise; reproducible from its seed.

use corral_sim::conditions::random_two_herder_rows;
use corral_sim::headless::{Slot, humanlike_slot, run_trial, world_of_slots};
use corral_sim::humanlike::{HumanLike, HumanLikeParams, Rule, TABLE_5_1, selector_seed};
use corral_sim::{
    Controller, DpmpParams, Event, HerderSetup, Heuristic, Outcome, PolicyKind, Profile, SelectionParams, TargetSelector,
    TrialSetup, World, WorldParams, shipped,
};
use glam::DVec2;
use std::collections::BTreeMap;

fn sca(model: &corral_sim::ModelParams) -> Slot {
    Slot::from(Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn TargetSelector>)
}

/// Every herder's position at every tick, and the summary.
fn play(slots: Vec<Slot>, row: usize, model: &corral_sim::ModelParams, seed: u64) -> (Vec<Vec<DVec2>>, Outcome, f64) {
    let c = shipped::conditions("iniExperimentC", &model.world).unwrap();
    let cond = &c.trials[row];
    let w = world_of_slots(cond, slots, model, 300.0, seed);
    let mut paths = Vec::new();
    let s = run_trial(cond.trial_id, w, |w| paths.push(w.herders().iter().map(|h| h.pos).collect()));
    (paths, s.outcome, s.duration_s)
}

#[test]
fn each_trial_draws_its_rule_with_table_5_1_s_shares() {
    let params = HumanLikeParams::default();
    let sel = SelectionParams::default();
    let n = 20_000;
    let mut counts: BTreeMap<String, u32> = BTreeMap::new();
    for i in 0..n {
        let h = HumanLike::new(&params, &sel, 0.02, selector_seed(7, i, (i % 2) as usize)).unwrap();
        *counts.entry(h.rule().name()).or_default() += 1;
    }
    let total: u32 = TABLE_5_1.iter().map(|r| r.1).sum();
    assert_eq!(total, 378, "21 participants x 18 trials");
    for (name, k) in TABLE_5_1 {
        let want = k as f64 / total as f64;
        let got = *counts.get(name).unwrap_or(&0) as f64 / n as f64;
        // Binomial SE at n = 20,000 is at most 0.0035: 4 SE.
        assert!((got - want).abs() < 0.015, "{name}: drawn {got:.4}, table 5.1 {want:.4}");
    }
    assert_eq!(counts.len(), TABLE_5_1.len(), "only table 5.1's rules: {counts:?}");
}

#[test]
fn the_same_seed_plays_the_same_trial_and_another_seed_another_path() {
    let model = Profile::Improved.params();
    let p = HumanLikeParams::default();
    let c = shipped::conditions("iniExperimentC", &model.world).unwrap();
    let slots = |seed| vec![humanlike_slot(&p, &c.trials[10], 0, &model, seed).unwrap(), sca(&model)];
    let (a, oa, da) = play(slots(3), 10, &model, 3);
    let (b, ob, db) = play(slots(3), 10, &model, 3);
    assert_eq!((oa, da), (ob, db));
    assert!(a.iter().zip(&b).all(|(x, y)| x == y), "bit for bit");
    let (c2, _, _) = play(slots(4), 10, &model, 4);
    let n = a.len().min(c2.len());
    let apart = (0..n).map(|t| (a[t][0] - c2[t][0]).length()).fold(0.0, f64::max);
    assert!(apart > 1.0, "another seed, another path: at most {apart:.3} m apart");
}

/// A human-like herder with SCA's rule, no reaction delay and no noise is the SCA AA, bit
/// for bit, under either profile; the delay and the noise are what make it human-like.
#[test]
fn without_delay_and_noise_the_sca_rule_is_the_heuristic() {
    for profile in Profile::ALL {
        let model = profile.params();
        let c = shipped::conditions("iniExperimentC", &model.world).unwrap();
        let quiet = HumanLikeParams { reaction_s: 0.0, heading_noise: 0.0, ..HumanLikeParams::default() }
            .with_rule("sca".parse().unwrap());
        let mut moved = 0.0f64;
        for row in 0..c.trials.len() {
            let (h, oh, dh) =
                play(vec![humanlike_slot(&quiet, &c.trials[row], 0, &model, 1).unwrap(), sca(&model)], row, &model, 1);
            let (s, os, ds) = play(vec![sca(&model), sca(&model)], row, &model, 1);
            assert_eq!((oh, dh), (os, ds), "{profile}: row {row}");
            assert!(h == s, "{profile}: row {row} walks another path");
            // With the human traits it does not.
            let human = HumanLikeParams::default().with_rule("sca".parse().unwrap());
            let (n, _, _) =
                play(vec![humanlike_slot(&human, &c.trials[row], 0, &model, 1).unwrap(), sca(&model)], row, &model, 1);
            moved = moved.max((0..n.len().min(s.len())).map(|t| (n[t][0] - s[t][0]).length()).fold(0.0, f64::max));
        }
        assert!(moved > 1.0, "{profile}: the delay and the noise move it {moved:.3} m at most");
    }
}

/// The reaction delay: a choice is acted on `reaction_s` after the decisions first want it.
#[test]
fn the_first_target_is_taken_after_the_reaction_delay() {
    let model = Profile::Thesis.params();
    for (reaction_s, first) in [(0.0, 1), (0.25, 14), (0.5, 26)] {
        let p = HumanLikeParams { reaction_s, heading_noise: 0.0, ..HumanLikeParams::default() }.with_rule(Rule::Other);
        let sel = HumanLike::new(&p, &model.selection, 0.02, 1).unwrap();
        let aa = HerderSetup {
            pos: DVec2::new(-30.0, -20.0),
            heading: 0.0,
            controller: Controller::Artificial {
                dpmp: DpmpParams::default(),
                selection: model.selection.clone(),
                selector: Box::new(sel),
            },
        };
        let mut w = World::new(
            TrialSetup { herders: vec![aa], targets: vec![DVec2::new(20.0, 10.0)], time_limit_s: 10.0, seed: 1 },
            WorldParams::default(),
        );
        let mut at = None;
        while at.is_none() && w.step().is_none() {
            at = w.drain_events().find(|e| matches!(e.event, Event::TargetChanged { to: Some(0), .. })).map(|e| e.tick);
        }
        // Decisions at ticks 0, 13, 25, 38, ...: the first at or after the delay (the
        // event is stamped with the tick count after the step).
        assert_eq!(at, Some(first), "reaction {reaction_s} s");
    }
}

/// It herds: beside SCA on fresh two-herder starts every trial is contained, under both
/// profiles, and it is slower than SCA beside SCA but not by much.
#[test]
fn beside_sca_it_contains_fresh_starts_under_both_profiles() {
    let p = HumanLikeParams::default();
    let rows = random_two_herder_rows(40, 90_210, 300.0);
    for profile in Profile::ALL {
        let model = profile.params();
        let (mut human, mut pair) = (Vec::new(), Vec::new());
        for cond in &rows.trials {
            for slot in 0..2 {
                let mut slots: Vec<Slot> = vec![sca(&model), sca(&model)];
                slots[slot] = humanlike_slot(&p, cond, slot, &model, 5).unwrap();
                let s = run_trial(cond.trial_id, world_of_slots(cond, slots, &model, 300.0, 5), |_| {});
                assert_eq!(s.outcome, Outcome::Contained, "{profile}: row {} slot {slot} ({:?})", cond.trial_id, s.policies);
                assert!(s.policies[slot].starts_with("humanlike:"), "{:?}", s.policies);
                human.push(s.duration_s);
            }
            let s = run_trial(cond.trial_id, world_of_slots(cond, vec![sca(&model), sca(&model)], &model, 300.0, 5), |_| {});
            pair.push(s.duration_s);
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (h, s) = (med(&mut human), med(&mut pair));
        assert!(h > s * 0.95 && h < s * 1.5, "{profile}: median beside SCA {h:.1} s, SCA pair {s:.1} s");
    }
}

#[test]
fn bad_settings_are_refused_with_a_reason() {
    let sel = SelectionParams::default();
    let bad = |p: HumanLikeParams| HumanLike::new(&p, &sel, 0.02, 1).unwrap_err();
    assert!(bad(HumanLikeParams { rules: vec![], ..Default::default() }).contains("at least one rule"));
    assert!(
        bad(HumanLikeParams { rules: vec![("nope".into(), 1.0)], ..Default::default() })
            .contains("unknown human-like rule `nope`")
    );
    assert!(bad(HumanLikeParams { rules: vec![("sca".into(), f64::NAN)], ..Default::default() }).contains("weight"));
    assert!(bad(HumanLikeParams { rules: vec![("sca".into(), 0.0)], ..Default::default() }).contains("sum to 0"));
    assert!(bad(HumanLikeParams { reaction_s: -1.0, ..Default::default() }).contains("reaction_s"));
    assert!(bad(HumanLikeParams { heading_noise: f64::INFINITY, ..Default::default() }).contains("heading_noise"));
    assert_eq!("sca".parse::<Rule>().unwrap().name(), "successive-collinear-closest-angle");
    assert_eq!("other".parse::<Rule>().unwrap(), Rule::Other);
}
