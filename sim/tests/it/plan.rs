//! The planning co-herder `plan`: beside SCA on iniExperimentC it contains every TA and
//! finishes at least 10 % sooner than an SCA pair, under the thesis' rules and under the
//! `improved` ones (the learned models' rules, where the issue asks for a median of at most
//! 54 s: measured 53.47 s against 59.62 s), deterministically; its rollouts go on as the
//! world does.

use corral_sim::headless::{TrialSummary, artificial_world, run_trial};
use corral_sim::plan::{PlanParams, Planner};
use corral_sim::{Heuristic, Outcome, PolicyKind, Profile, TargetSelector, parse_conditions};

fn run(profile: Profile, plan_slot: Option<usize>) -> Vec<TrialSummary> {
    run_with(profile, plan_slot, &PlanParams::default())
}

fn run_with(profile: Profile, plan_slot: Option<usize>, params: &PlanParams) -> Vec<TrialSummary> {
    run_on(profile, plan_slot, params, None)
}

/// The rows of iniExperimentC, or with `random = Some((n, seed))` fresh random starts
/// (`random_two_herder_rows`, as training and validation use).
fn run_on(profile: Profile, plan_slot: Option<usize>, params: &PlanParams, random: Option<(usize, u64)>) -> Vec<TrialSummary> {
    let model = profile.params();
    let set = match random {
        Some((n, seed)) => corral_sim::conditions::random_two_herder_rows(n, seed, 300.0),
        None => {
            let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
            parse_conditions("iniExperimentC.csv", text, &model.world).unwrap()
        }
    };
    set.trials
        .iter()
        .map(|c| {
            let sel: Vec<Box<dyn TargetSelector>> = (0..2)
                .map(|i| {
                    if Some(i) == plan_slot {
                        Box::new(Planner::new(model.clone(), params.clone())) as Box<dyn TargetSelector>
                    } else {
                        Box::new(Heuristic::new(PolicyKind::Sca, &model.selection))
                    }
                })
                .collect();
            run_trial(c.trial_id, artificial_world(c, sel, &model, 300.0, 0), |_| {})
        })
        .collect()
}

fn median(runs: &[TrialSummary]) -> f64 {
    let mut v: Vec<f64> = runs.iter().map(|r| r.duration_s).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

#[test]
fn plan_beside_sca_beats_an_sca_pair() {
    let sca = median(&run(Profile::Thesis, None));
    let mut with_plan = run(Profile::Thesis, Some(0));
    with_plan.extend(run(Profile::Thesis, Some(1)));
    assert!(with_plan.iter().all(|r| r.outcome == Outcome::Contained), "plan + SCA left TAs out");
    assert!(with_plan.iter().any(|r| r.policies.contains(&"plan".to_string())));
    let m = median(&with_plan);
    eprintln!("iniExperimentC (thesis): SCA + SCA median {sca:.2} s, plan + SCA {m:.2} s");
    assert!(m <= 0.9 * sca, "plan + SCA median {m:.2} s is not 10 % under SCA + SCA {sca:.2} s");
    // Same setup, same bits.
    let again = run(Profile::Thesis, Some(0));
    assert_eq!(again, with_plan[..24].to_vec());
}

#[test]
fn plan_beside_sca_under_the_improved_rules() {
    let p = PlanParams::default();
    let sca = median(&run(Profile::Improved, None));
    let mut with_plan = run_with(Profile::Improved, Some(0), &p);
    with_plan.extend(run_with(Profile::Improved, Some(1), &p));
    let contained = with_plan.iter().filter(|r| r.outcome == Outcome::Contained).count();
    let m = median(&with_plan);
    eprintln!("iniExperimentC (improved): SCA + SCA median {sca:.2} s; plan + SCA {contained}/48 contained, median {m:.2} s");
    assert_eq!(contained, 48, "plan + SCA left TAs out");
    assert!(m <= 54.0, "plan + SCA median {m:.2} s is over 54 s");
    assert!(m <= 0.9 * sca, "plan + SCA median {m:.2} s is not 10 % under SCA + SCA {sca:.2} s");
}

/// Measurement, not a check: `plan` beside SCA on iniExperimentC under the settings in
/// `CORRAL_PLAN` (JSON, `PlanParams`' fields, defaults for the rest) and the profile in
/// `CORRAL_PROFILE` (default `improved`, the learned models' rules), on iniExperimentC or,
/// with `CORRAL_CONDITIONS=random:N:SEED`, on N random starts (to choose settings on
/// starts that are not the evaluation file):
/// `CORRAL_PLAN='{"depth":2}' cargo test --release -p corral-sim --test plan settings -- --ignored --nocapture`.
#[test]
#[ignore]
fn settings() {
    let params: PlanParams = serde_json::from_str(&std::env::var("CORRAL_PLAN").unwrap_or_else(|_| "{}".into())).unwrap();
    let profile: Profile = std::env::var("CORRAL_PROFILE").unwrap_or_else(|_| "improved".into()).parse().unwrap();
    let random = std::env::var("CORRAL_CONDITIONS").ok().map(|spec| {
        let parts: Vec<&str> = spec.split(':').collect();
        assert!(parts.len() == 3 && parts[0] == "random", "CORRAL_CONDITIONS: expected random:N:SEED, got `{spec}`");
        (parts[1].parse().expect("N"), parts[2].parse().expect("SEED"))
    });
    let sca = median(&run_on(profile, None, &params, random));
    let mut with_plan = run_on(profile, Some(0), &params, random);
    with_plan.extend(run_on(profile, Some(1), &params, random));
    if std::env::var_os("CORRAL_VERBOSE").is_some() {
        let pair = run_on(profile, None, &params, random);
        for (i, r) in with_plan.iter().enumerate() {
            let p = &pair[i % pair.len()];
            eprintln!(
                "row {:2} plan in slot {}: {:6.2} s (SCA + SCA {:6.2} s)",
                i % pair.len(),
                i / pair.len(),
                r.duration_s,
                p.duration_s
            );
        }
    }
    let contained = with_plan.iter().filter(|r| r.outcome == Outcome::Contained).count();
    let mean = with_plan.iter().map(|r| r.duration_s).sum::<f64>() / with_plan.len() as f64;
    eprintln!(
        "{} {} {params:?}: SCA + SCA median {sca:.2} s; plan + SCA {contained}/{} contained, median {:.2} s, mean {mean:.2} s",
        profile.as_str(),
        random.map_or("iniExperimentC".to_string(), |(n, seed)| format!("random:{n}:{seed}")),
        with_plan.len(),
        median(&with_plan)
    );
}

/// Where a fork leaves its result: ticks it ran, and its TAs at the end.
type ForkResult = std::sync::Arc<std::sync::Mutex<Option<(u64, Vec<corral_sim::TargetAgent>)>>>;

/// SCA that, at its `at`-th decision, also forks the world from the scene it is shown
/// (`World::resume_from`, SCA for every herder) and runs the fork to the end.
struct Forking {
    sca: Heuristic,
    model: corral_sim::ModelParams,
    decisions: usize,
    at: usize,
    fork: ForkResult,
}

impl TargetSelector for Forking {
    fn name(&self) -> String {
        "sca".into()
    }
    fn choose(&mut self, scene: &corral_sim::Scene, current: Option<usize>) -> Option<usize> {
        self.decisions += 1;
        if self.decisions == self.at {
            assert_eq!(scene.controllers.len(), scene.herders.len(), "the world's scene carries its controllers");
            let herders = scene
                .herders
                .iter()
                .map(|h| corral_sim::HerderSetup {
                    pos: h.pos,
                    heading: h.heading,
                    controller: corral_sim::Controller::Artificial {
                        dpmp: self.model.dpmp.clone(),
                        selection: self.model.selection.clone(),
                        selector: Box::new(Heuristic::new(PolicyKind::Sca, &self.model.selection)),
                    },
                })
                .collect();
            let setup = corral_sim::TrialSetup {
                herders,
                targets: scene.targets.iter().map(|t| t.pos).collect(),
                time_limit_s: 300.0,
                seed: 0,
            };
            let mut w = corral_sim::World::new(setup, self.model.world.clone());
            w.resume_from(scene);
            while w.step().is_none() {}
            *self.fork.lock().unwrap() = Some((w.tick() - scene.tick, w.targets().to_vec()));
        }
        self.sca.choose(scene, current)
    }
}

/// A world resumed from a scene (its controllers included) goes on exactly as the world
/// it came from: `plan`'s rollouts predict what SCA herders will do, tick for tick.
#[test]
fn a_world_resumed_from_a_scene_goes_on_as_the_original() {
    for profile in [Profile::Improved, Profile::Thesis] {
        let model = profile.params();
        let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
        let set = parse_conditions("iniExperimentC.csv", text, &model.world).unwrap();
        for (row, at, slot) in [(0, 40, 0), (5, 97, 1), (11, 150, 0), (20, 13, 1)] {
            let fork = std::sync::Arc::new(std::sync::Mutex::new(None));
            let sel: Vec<Box<dyn TargetSelector>> = (0..2)
                .map(|i| {
                    let sca = Heuristic::new(PolicyKind::Sca, &model.selection);
                    if i == slot {
                        Box::new(Forking { sca, model: model.clone(), decisions: 0, at, fork: fork.clone() })
                            as Box<dyn TargetSelector>
                    } else {
                        Box::new(sca)
                    }
                })
                .collect();
            let mut w = artificial_world(&set.trials[row], sel, &model, 300.0, 0);
            let mut fork_tick = None;
            while w.step().is_none() {
                if fork_tick.is_none() && fork.lock().unwrap().is_some() {
                    fork_tick = Some(w.tick() - 1);
                }
            }
            let (ticks, targets) = fork.lock().unwrap().clone().expect("the fork ran");
            let from = fork_tick.expect("forked before the end");
            assert_eq!(from + ticks, w.tick(), "{profile:?} row {row}: the fork ended on another tick");
            assert_eq!(targets, w.targets().to_vec(), "{profile:?} row {row}: the fork's TAs ended elsewhere");
        }
    }
}

/// Noisy rollouts (`samples`, `rollout_noise`) stay deterministic — the same trial twice
/// gives the same ticks — and change what `plan` sees (judged over several nearby
/// futures, it does not play the exact-future plan's trial); a misspelt setting is
/// refused rather than ignored.
#[test]
fn noisy_rollouts_are_deterministic_and_settings_are_checked() {
    let noisy = PlanParams { samples: 3, rollout_noise: 0.05, ..PlanParams::default() };
    let rows = |p: &PlanParams| run_on(Profile::Improved, Some(0), p, Some((4, 77)));
    let a = rows(&noisy);
    let b = rows(&noisy);
    assert_eq!(a.iter().map(|r| r.duration_s).collect::<Vec<_>>(), b.iter().map(|r| r.duration_s).collect::<Vec<_>>());
    let exact = rows(&PlanParams::default());
    assert_ne!(a.iter().map(|r| r.duration_s).collect::<Vec<_>>(), exact.iter().map(|r| r.duration_s).collect::<Vec<_>>());
    let e = serde_json::from_str::<PlanParams>(r#"{"sample": 3}"#).unwrap_err().to_string();
    assert!(e.contains("unknown field `sample`"), "{e}");
    let p: PlanParams = serde_json::from_str(r#"{"samples": 3}"#).unwrap();
    assert_eq!(p, PlanParams { samples: 3, ..PlanParams::default() });
}
