//! The 36 offline policies (SPEC §5.2): hand-built records where the families disagree, the
//! co-herder rule, the collinear rule, and the ranked scoring of table 5.1.

use corral_sim::offline::{
    OfflineParams, OfflinePolicy, ScoredTrial, TrialRecord, dtw, matches, predict, score, score_predictions,
};
use glam::DVec2;

fn v(x: f64, y: f64) -> DVec2 {
    DVec2::new(x, y)
}

fn p(name: &str) -> OfflinePolicy {
    name.parse().unwrap()
}

/// One herder; ticks of (herder, [targets], [contained]).
fn record(ticks: &[(DVec2, Vec<DVec2>, Vec<bool>)]) -> TrialRecord {
    let n_t = ticks[0].1.len();
    let herders = ticks.iter().map(|t| t.0).collect();
    let targets = ticks.iter().flat_map(|t| t.1.clone()).collect();
    let contained = ticks.iter().flat_map(|t| t.2.clone()).collect();
    TrialRecord::new(1, n_t, herders, targets, contained).unwrap()
}

#[test]
fn initial_policies_order_by_the_start_state() {
    let r = record(&[(v(0.0, 30.0), vec![v(0.0, 20.0), v(30.0, 0.0), v(-40.0, -30.0)], vec![false; 3])]);
    let params = OfflineParams::default();
    assert_eq!(predict(p("initial-closest-distance"), &r, 0, &params), vec![0, 1, 2]);
    assert_eq!(predict(p("initial-furthest-distance"), &r, 0, &params), vec![2, 1, 0]);
    assert_eq!(predict(p("initial-closest-cz"), &r, 0, &params), vec![0, 1, 2]);
    assert_eq!(predict(p("initial-furthest-cz"), &r, 0, &params), vec![2, 1, 0]);
    // Angular distance from the herder at (0, 30): 0 deg, 90 deg, ~127 deg.
    assert_eq!(predict(p("initial-closest-angle"), &r, 0, &params), vec![0, 1, 2]);
    assert_eq!(predict(p("initial-furthest-angle"), &r, 0, &params), vec![2, 1, 0]);
}

#[test]
fn the_collinear_rule_takes_the_far_one_of_a_group_first() {
    // Two TAs on the +y ray; the herder is closer to the near one.
    let r = record(&[(v(25.0, 10.0), vec![v(0.0, 15.0), v(0.0, 35.0), v(-30.0, -30.0)], vec![false; 3])]);
    let params = OfflineParams::default();
    assert_eq!(predict(p("initial-closest-distance"), &r, 0, &params), vec![0, 1, 2]);
    assert_eq!(predict(p("initial-collinear-closest-distance"), &r, 0, &params), vec![1, 0, 2]);
    // Outside the threshold the rule does nothing: 18.9 deg is narrower than 25 deg.
    let wide = record(&[(
        v(25.0, 10.0),
        vec![v(0.0, 15.0), v(35.0 * 25f64.to_radians().sin(), 35.0 * 25f64.to_radians().cos()), v(-30.0, -30.0)],
        vec![false; 3],
    )]);
    assert_eq!(predict(p("initial-collinear-closest-cz"), &wide, 0, &params), vec![0, 1, 2]);
    let wider = OfflineParams { collinear_deg: 30.0, ..params };
    assert_eq!(predict(p("initial-collinear-closest-cz"), &wide, 0, &wider), vec![1, 0, 2]);
}

/// The herder starts near A and B is closer than C; by the time it engages A it has moved
/// so that C is closer; by the time A is contained B is closer again.
fn moving_record() -> TrialRecord {
    let ts = vec![v(0.0, 30.0), v(30.0, -10.0), v(-30.0, -12.0)];
    record(&[
        (v(5.0, 40.0), ts.clone(), vec![false, false, false]),
        (v(-5.0, 38.0), ts.clone(), vec![false, false, false]), // engages A (9.4 m)
        (v(20.0, 0.0), ts.clone(), vec![true, false, false]),   // A contained
        (v(-28.0, -8.0), ts.clone(), vec![true, false, false]), // engages C
        (v(28.0, -5.0), ts.clone(), vec![true, false, false]),  // engages B
    ])
}

#[test]
fn initial_successive_and_dynamic_decide_at_different_ticks() {
    let r = moving_record();
    let params = OfflineParams::default();
    assert_eq!(r.engagement_order(0, 10.0), vec![0, 2, 1]);
    assert_eq!(r.first_contained(), vec![Some(2), None, None]);
    assert_eq!(predict(p("initial-closest-distance"), &r, 0, &params), vec![0, 1, 2]);
    assert_eq!(predict(p("successive-closest-distance"), &r, 0, &params), vec![0, 2, 1]);
    assert_eq!(predict(p("dynamic-closest-distance"), &r, 0, &params), vec![0, 1, 2]);
    let observed = r.engagement_order(0, 10.0);
    let hits: Vec<String> =
        OfflinePolicy::all().into_iter().filter(|&q| matches(&predict(q, &r, 0, &params), &observed)).map(|q| q.name()).collect();
    assert!(hits.contains(&"successive-closest-distance".to_string()), "{hits:?}");
    assert!(!hits.contains(&"initial-closest-distance".to_string()), "{hits:?}");
}

#[test]
fn the_co_herder_rule_leaves_the_other_herders_targets() {
    // Herder 0 in the north, herder 1 in the south, a TA beside each.
    let herders = vec![v(0.0, 40.0), v(0.0, -40.0)];
    let targets = vec![v(0.0, 30.0), v(0.0, -30.0)];
    let r = TrialRecord::new(2, 2, herders, targets, vec![]).unwrap();
    let params = OfflineParams::default();
    // Without the rule "furthest" would take the southern TA first.
    assert_eq!(predict(p("initial-furthest-distance"), &r, 0, &params), vec![0, 1]);
    assert_eq!(predict(p("initial-furthest-distance"), &r, 1, &params), vec![1, 0]);
    // Only the other herder's TAs left: the one furthest from it.
    let r3 = TrialRecord::new(2, 2, vec![v(0.0, 40.0), v(0.0, -40.0)], vec![v(0.0, -30.0), v(10.0, -20.0)], vec![]).unwrap();
    assert_eq!(predict(p("initial-closest-distance"), &r3, 0, &params), vec![1, 0]);
}

#[test]
fn scores_rank_non_exclusive_counts_and_credit_each_trial_once() {
    let r = moving_record();
    let params = OfflineParams::default();
    let policies = OfflinePolicy::all();
    let trials = vec![
        ScoredTrial { record: &r, herder: 0, observed: None }, // [0, 2, 1]
        ScoredTrial { record: &r, herder: 0, observed: Some(vec![0, 1, 2]) },
        ScoredTrial { record: &r, herder: 0, observed: Some(vec![2, 1, 0]) }, // hardly anyone
        ScoredTrial { record: &r, herder: 0, observed: Some(vec![]) },        // not scored
    ];
    let s = score(&policies, &trials, &params);
    assert_eq!(s.trials, 3);
    let total: usize = s.policies.iter().map(|p| p.exclusive).sum::<usize>() + s.other;
    assert_eq!(total, 3, "each scored trial is credited once");
    for w in s.policies.windows(2) {
        assert!(w[0].non_exclusive >= w[1].non_exclusive, "ranked");
    }
    let sd = s.policies.iter().find(|q| q.policy.name() == "successive-closest-distance").unwrap();
    assert!(sd.non_exclusive >= 1);

    // By hand: two policies, three trials.
    let two = [p("initial-closest-distance"), p("successive-closest-distance")];
    let preds = vec![vec![vec![0, 1], vec![1, 0]], vec![vec![0, 1], vec![0, 1]], vec![vec![1, 0], vec![1, 0]]];
    let obs = vec![vec![1, 0], vec![0, 1], vec![0]];
    let s = score_predictions(&two, &preds, &obs);
    assert_eq!(s.policies[0].policy, two[1], "successive predicts two trials, initial one");
    assert_eq!((s.policies[0].non_exclusive, s.policies[0].exclusive), (2, 2));
    assert_eq!((s.policies[1].non_exclusive, s.policies[1].exclusive), (1, 0));
    assert_eq!(s.other, 1);
}

#[test]
fn dtw_prefers_the_diagonal_and_warps_repeats() {
    let a: Vec<DVec2> = (0..50).map(|i| v(i as f64, 0.0)).collect();
    // b repeats every point twice: warping aligns them at no cost.
    let b: Vec<DVec2> = a.iter().flat_map(|q| [*q, *q]).collect();
    assert!(dtw(&a, &b).abs() < 1e-12);
    let c: Vec<DVec2> = a.iter().map(|q| *q + v(0.0, 2.0)).collect();
    assert!((dtw(&a, &c) - 100.0).abs() < 1e-9);
}
