//! The shared condition files, run to the end with SCA AAs in every slot, under both
//! profiles (issue 2's bar for the improved rules: all contained within 300 s; medians no
//! slower than 40 s, 90 s and 65 s; the thesis' rules: all contained, and the medians
//! measured when the profile was introduced plus 5 %).

use corral_sim::headless::{TrialSummary, artificial_world, run_trial};
use corral_sim::{Heuristic, Outcome, PolicyKind, Profile, TargetSelector, parse_conditions};

fn run_file(name: &str, kind: PolicyKind, profile: Profile) -> Vec<TrialSummary> {
    let model = profile.params();
    let path = format!("{}/../reference-data/conditions/{name}", env!("CARGO_MANIFEST_DIR"));
    let set = parse_conditions(name, &std::fs::read_to_string(path).unwrap(), &model.world).unwrap();
    let sel = model.selection.clone();
    set.trials
        .iter()
        .map(|c| {
            let selectors =
                (0..c.herders.len()).map(|_| Box::new(Heuristic::new(kind, &sel)) as Box<dyn TargetSelector>).collect();
            let w = artificial_world(c, selectors, &model, 300.0, 0);
            run_trial(c.trial_id, w, |_| {})
        })
        .collect()
}

// Thesis-profile medians (s) as measured when the profile was introduced, + 5 %.
const THESIS_A: f64 = 35.0;
const THESIS_B: f64 = 90.0;
const THESIS_C: f64 = 75.0;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

fn check(name: &str, trials: usize, bound_s: f64, profile: Profile) {
    let runs = run_file(name, PolicyKind::Sca, profile);
    assert_eq!(runs.len(), trials);
    let failed: Vec<u32> = runs.iter().filter(|r| r.outcome != Outcome::Contained).map(|r| r.trial_id).collect();
    assert!(failed.is_empty(), "{name} ({profile}): trials {failed:?} not contained within 300 s");
    let m = median(runs.iter().map(|r| r.duration_s).collect());
    eprintln!("{name} ({profile}): median {m:.2} s");
    assert!(m <= bound_s, "{name} ({profile}): median completion {m:.2} s > {bound_s} s");
    for r in &runs {
        // Every TA was engaged by somebody, and selection orders hold valid indices.
        let mut seen: Vec<usize> = r.selection_order.iter().flatten().copied().collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen, (0..r.n_targets).collect::<Vec<_>>(), "{name} trial {}", r.trial_id);
    }
}

#[test]
fn experiment_a_one_aa_one_target() {
    check("iniExperimentA.csv", 20, 40.0, Profile::Improved);
    check("iniExperimentA.csv", 20, THESIS_A, Profile::Thesis);
}

#[test]
fn experiment_b_one_aa_three_targets() {
    check("iniExperimentB.csv", 24, 90.0, Profile::Improved);
    check("iniExperimentB.csv", 24, THESIS_B, Profile::Thesis);
}

#[test]
fn experiment_c_two_aas_three_to_five_targets() {
    check("iniExperimentC.csv", 24, 65.0, Profile::Improved);
    check("iniExperimentC.csv", 24, THESIS_C, Profile::Thesis);
}

#[test]
fn every_policy_finishes_experiment_c() {
    for profile in Profile::ALL {
        for kind in PolicyKind::ALL {
            let runs = run_file("iniExperimentC.csv", kind, profile);
            let contained = runs.iter().filter(|r| r.outcome == Outcome::Contained).count();
            assert_eq!(contained, 24, "{kind} ({profile}): only {contained}/24 contained within 300 s");
        }
    }
}
