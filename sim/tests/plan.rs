//! The planning co-herder `plan`: beside SCA on iniExperimentC it contains every TA and
//! finishes at least 10 % sooner than an SCA pair (thesis profile), deterministically.

use corral_sim::headless::{TrialSummary, artificial_world, run_trial};
use corral_sim::plan::{PlanParams, Planner};
use corral_sim::{Heuristic, Outcome, PolicyKind, Profile, TargetSelector, parse_conditions};

fn run(profile: Profile, plan_slot: Option<usize>) -> Vec<TrialSummary> {
    run_with(profile, plan_slot, &PlanParams::default())
}

fn run_with(profile: Profile, plan_slot: Option<usize>, params: &PlanParams) -> Vec<TrialSummary> {
    let model = profile.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let set = parse_conditions("iniExperimentC.csv", text, &model.world).unwrap();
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

/// Measurement, not a check: `plan` beside SCA on iniExperimentC under the settings in
/// `CORRAL_PLAN` (JSON, `PlanParams`' fields, defaults for the rest) and the profile in
/// `CORRAL_PROFILE` (default `improved`, the learned models' rules):
/// `CORRAL_PLAN='{"depth":2}' cargo test --release -p corral-sim --test plan settings -- --ignored --nocapture`.
#[test]
#[ignore]
fn settings() {
    let params: PlanParams = serde_json::from_str(&std::env::var("CORRAL_PLAN").unwrap_or_else(|_| "{}".into())).unwrap();
    let profile: Profile = std::env::var("CORRAL_PROFILE").unwrap_or_else(|_| "improved".into()).parse().unwrap();
    let sca = median(&run(profile, None));
    let mut with_plan = run_with(profile, Some(0), &params);
    with_plan.extend(run_with(profile, Some(1), &params));
    let contained = with_plan.iter().filter(|r| r.outcome == Outcome::Contained).count();
    let mean = with_plan.iter().map(|r| r.duration_s).sum::<f64>() / with_plan.len() as f64;
    eprintln!(
        "{} {params:?}: SCA + SCA median {sca:.2} s; plan + SCA {contained}/{} contained, median {:.2} s, mean {mean:.2} s",
        profile.as_str(),
        with_plan.len(),
        median(&with_plan)
    );
}
