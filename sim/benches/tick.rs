//! One tick of a two-AA, five-TA world (iniExperimentC trial 3, SCA), a whole trial, and
//! one step of the 20-world training environment.
//!
//! `cargo bench -p corral-sim --bench tick`

use corral_sim::headless::{artificial_world, run_trial};
use corral_sim::{Heuristic, PolicyKind, Profile, TargetSelector, TrialCondition, World, WorldParams, parse_conditions};

fn main() {
    divan::main();
}

fn trial(id: u32) -> TrialCondition {
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    parse_conditions("iniExperimentC.csv", text, &WorldParams::default()).unwrap().trial(id).unwrap().clone()
}

fn world(cond: &TrialCondition) -> World {
    let model = Profile::Thesis.params();
    let selectors: Vec<Box<dyn TargetSelector>> = (0..cond.herders.len())
        .map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn TargetSelector>)
        .collect();
    artificial_world(cond, selectors, &model, 1.0e6, 0)
}

/// One `World::step` from a mid-trial state (herders engaged, TAs moving), at tick 1000.
#[divan::bench]
fn tick_two_aa_five_ta(bencher: divan::Bencher) {
    let cond = trial(3);
    assert_eq!(cond.targets.len(), 5);
    bencher
        .with_inputs(|| {
            let mut w = world(&cond);
            for _ in 0..1000 {
                w.step();
            }
            w.drain_events().for_each(drop);
            w
        })
        .bench_local_refs(|w| {
            w.step();
        });
}

/// A whole trial (iniExperimentC trial 3) from start to containment.
#[divan::bench(sample_count = 20)]
fn whole_trial_c3() -> u64 {
    let cond = trial(3);
    run_trial(3, world(&cond), |_| {}).ticks
}

/// One call of the training environment: 20 worlds (the thesis' 20 parallel
/// environments) each advanced by one 0.25 s decision with SCA's choices, HS mode. One
/// call = 20 environment steps; the thesis ran 20 x 40x real time = 3,200 steps/s.
#[divan::bench]
fn env_step_20_worlds(bencher: divan::Bencher) {
    use corral_sim::env::{EnvConfig, Mode, VecEnv};
    // The training profile (the shipped models were trained under it).
    let model = Profile::Improved.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let conditions = parse_conditions("iniExperimentC.csv", text, &model.world).unwrap().trials;
    let config = EnvConfig {
        mode: Mode::HumanSensitive { partner: PolicyKind::Sca },
        conditions,
        time_limit_s: 300.0,
        seed: 1,
        world: model.world,
        dpmp: model.dpmp,
        selection: model.selection,
        reward: corral_sim::RewardParams::default(),
    };
    let mut env = VecEnv::new(config, 20).unwrap();
    bencher.counter(divan::counter::ItemsCount::new(20usize)).bench_local(|| {
        let a = env.reference_actions();
        env.step(&a).unwrap();
    });
}
