//! The shared condition files, run to the end with SCA AAs in every slot (issue 2's bar:
//! all contained within 300 s; medians no slower than 40 s, 90 s and 65 s).

use corral_sim::headless::{TrialSummary, artificial_world, run_trial};
use corral_sim::{DpmpParams, Heuristic, Outcome, PolicyKind, SelectionParams, TargetSelector, WorldParams, parse_conditions};

fn run_file(name: &str, kind: PolicyKind) -> Vec<TrialSummary> {
    let path = format!("{}/../reference-data/conditions/{name}", env!("CARGO_MANIFEST_DIR"));
    let set = parse_conditions(name, &std::fs::read_to_string(path).unwrap(), &WorldParams::default()).unwrap();
    let sel = SelectionParams::default();
    set.trials
        .iter()
        .map(|c| {
            let selectors = (0..c.herders.len()).map(|_| Box::new(Heuristic::new(kind, &sel)) as Box<dyn TargetSelector>).collect();
            let w = artificial_world(c, selectors, &DpmpParams::default(), &sel, &WorldParams::default(), 300.0, 0);
            run_trial(c.trial_id, w, |_| {})
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

fn check(name: &str, trials: usize, bound_s: f64) {
    let runs = run_file(name, PolicyKind::Sca);
    assert_eq!(runs.len(), trials);
    let failed: Vec<u32> = runs.iter().filter(|r| r.outcome != Outcome::Contained).map(|r| r.trial_id).collect();
    assert!(failed.is_empty(), "{name}: trials {failed:?} not contained within 300 s");
    let m = median(runs.iter().map(|r| r.duration_s).collect());
    assert!(m <= bound_s, "{name}: median completion {m:.2} s > {bound_s} s");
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
    check("iniExperimentA.csv", 20, 40.0);
}

#[test]
fn experiment_b_one_aa_three_targets() {
    check("iniExperimentB.csv", 24, 90.0);
}

#[test]
fn experiment_c_two_aas_three_to_five_targets() {
    check("iniExperimentC.csv", 24, 65.0);
}

#[test]
fn every_policy_finishes_experiment_c() {
    for kind in PolicyKind::ALL {
        let runs = run_file("iniExperimentC.csv", kind);
        let contained = runs.iter().filter(|r| r.outcome == Outcome::Contained).count();
        assert_eq!(contained, 24, "{kind}: only {contained}/24 contained within 300 s");
    }
}
