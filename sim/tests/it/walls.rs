//! Walls and corners never trap a cow: one TA started in every corner, along every wall
//! and near every corner on a wall, herded by one AA and by two, under both profiles.

use corral_sim::{Controller, HerderSetup, Heuristic, Outcome, PolicyKind, Profile, TrialSetup, World};
use glam::DVec2;

/// Every corner, every wall's middle, and points on each wall 3 m from a corner.
fn wall_spots() -> Vec<DVec2> {
    let (hx, hy) = (60.0, 45.0);
    let mut v = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            v.push(DVec2::new(sx * hx, sy * hy));
            v.push(DVec2::new(sx * hx, sy * (hy - 3.0)));
            v.push(DVec2::new(sx * (hx - 3.0), sy * hy));
        }
        v.push(DVec2::new(sx * hx, 0.0));
    }
    for sy in [-1.0, 1.0] {
        v.push(DVec2::new(0.0, sy * hy));
        v.push(DVec2::new(30.0, sy * hy));
    }
    v
}

fn run(profile: Profile, ta: DVec2, herders: &[DVec2]) -> (Outcome, f64, DVec2) {
    let model = profile.params();
    let setups = herders
        .iter()
        .map(|&pos| HerderSetup {
            pos,
            heading: 0.0,
            controller: Controller::Artificial {
                dpmp: model.dpmp.clone(),
                selection: model.selection.clone(),
                selector: Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)),
            },
        })
        .collect();
    let mut w = World::new(TrialSetup { herders: setups, targets: vec![ta], time_limit_s: 300.0, seed: 0 }, model.world.clone());
    let outcome = loop {
        if let Some(o) = w.step() {
            break o;
        }
    };
    (outcome, w.time(), w.targets()[0].pos)
}

#[test]
fn no_cow_stays_against_a_wall_or_in_a_corner() {
    let mut slowest = (0.0, DVec2::ZERO);
    for profile in Profile::ALL {
        for ta in wall_spots() {
            for herders in [vec![DVec2::new(0.0, 10.0)], vec![DVec2::new(-20.0, 10.0), DVec2::new(20.0, -10.0)]] {
                let (outcome, t, at) = run(profile, ta, &herders);
                assert_eq!(
                    outcome,
                    Outcome::Contained,
                    "{profile}: a TA from {ta:?} with {} herder(s) still at {at:?} after 300 s",
                    herders.len()
                );
                // The furthest spot is 75 m from the CZ; a free cow comes in well within 2 minutes.
                assert!(t < 120.0, "{profile}: a TA from {ta:?} with {} herder(s) took {t:.1} s", herders.len());
                if t > slowest.0 {
                    slowest = (t, ta);
                }
            }
        }
    }
    eprintln!("slowest wall start: {:.1} s from {:?}", slowest.0, slowest.1);
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { (v[n / 2 - 1] + v[n / 2]) / 2.0 }
}

/// Fresh random conditions (the sets of docs/model.md: `corral conditions --n 100 --seed 1
/// --herders 1` and `--seed 2 --herders 2`, 1-5 TAs): every trial contained within 300 s
/// and the slowest within 2.5x the set's median, under both profiles.
#[test]
fn random_conditions_are_all_contained_and_the_tail_is_short() {
    use corral_sim::conditions::{RandomSpec, random_rows};
    use corral_sim::headless::{artificial_world, run_trial};
    for (seed, herders) in [(1, 1), (2, 2)] {
        let set = random_rows(&RandomSpec { n: 100, seed, herders: (herders, herders), targets: (1, 5), trial_length_s: 300.0 });
        for profile in Profile::ALL {
            let model = profile.params();
            let runs: Vec<_> = set
                .trials
                .iter()
                .map(|c| {
                    let sel = (0..c.herders.len())
                        .map(|_| {
                            Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn corral_sim::TargetSelector>
                        })
                        .collect();
                    run_trial(c.trial_id, artificial_world(c, sel, &model, 300.0, 0), |_| {})
                })
                .collect();
            let stuck: Vec<u32> = runs.iter().filter(|r| r.outcome != Outcome::Contained).map(|r| r.trial_id).collect();
            assert!(stuck.is_empty(), "{profile}, {herders} herder(s): trials {stuck:?} not contained within 300 s");
            let d: Vec<f64> = runs.iter().map(|r| r.duration_s).collect();
            let (m, max) = (median(d.clone()), d.iter().copied().fold(0.0, f64::max));
            eprintln!("{profile}, {herders} herder(s): median {m:.1} s, max {max:.1} s ({:.2}x)", max / m);
            assert!(max <= 2.5 * m, "{profile}, {herders} herder(s): slowest {max:.1} s > 2.5 x median {m:.1} s");
        }
    }
}
