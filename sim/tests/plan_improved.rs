//! `plan` beside SCA on iniExperimentC under the `improved` profile (the learned models'
//! rules), every row in each slot. The issue asks for 48/48 contained and a median of at
//! most 54 s, 10 % under SCA + SCA (measured: 53.47 s against 59.62 s). Prints the figures
//! (`--nocapture`).

use corral_sim::headless::{TrialSummary, artificial_world, run_trial};
use corral_sim::plan::{PlanParams, Planner};
use corral_sim::{Heuristic, Outcome, PolicyKind, Profile, TargetSelector, parse_conditions};

fn run(params: &PlanParams, plan_slot: Option<usize>) -> Vec<TrialSummary> {
    let model = Profile::Improved.params();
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
    let mut v: Vec<f64> = runs.iter().map(|r| if r.outcome == Outcome::Contained { r.duration_s } else { 300.0 }).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

#[test]
fn plan_beside_sca_under_the_improved_rules() {
    let p = PlanParams::default();
    let sca = median(&run(&p, None));
    let mut with_plan = run(&p, Some(0));
    with_plan.extend(run(&p, Some(1)));
    let contained = with_plan.iter().filter(|r| r.outcome == Outcome::Contained).count();
    let m = median(&with_plan);
    eprintln!("iniExperimentC (improved): SCA + SCA median {sca:.2} s; plan + SCA {contained}/48 contained, median {m:.2} s");
    assert_eq!(contained, 48, "plan + SCA left TAs out");
    assert!(m <= 54.0, "plan + SCA median {m:.2} s is over 54 s");
    assert!(m <= 0.9 * sca, "plan + SCA median {m:.2} s is not 10 % under SCA + SCA {sca:.2} s");
}
