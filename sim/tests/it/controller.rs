//! The artificial herder's controller (`corral_sim::controller`) as `World` runs it.
//!
//! - A fingerprint of every bit of AA-only trials (herder poses, TA states, events) over
//!   the shipped condition files under both profiles, pinned when the controller moved out
//!   of `World` (issue 10): the move changed no bit. A deliberate change of the model's
//!   rules changes it; update the number then, saying why in the commit.
//! - A lone `AaController`, fed the world's public state, steers exactly as the world's
//!   own AA does (the controller is the whole of the AA: nothing else in `World` moves it).

use corral_sim::headless::artificial_world;
use corral_sim::{Event, Heuristic, PolicyKind, Profile, TargetSelector, World, parse_conditions};

/// FNV-1a over 64-bit words.
struct Fnv(u64);

impl Fnv {
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x100_0000_01b3);
        }
    }
}

fn fingerprint_world(w: &mut World, f: &mut Fnv) {
    while w.outcome().is_none() {
        w.step();
        for h in w.herders() {
            f.word(h.pos.x.to_bits());
            f.word(h.pos.y.to_bits());
            f.word(h.heading.to_bits());
            f.word(h.vel.x.to_bits());
            f.word(h.vel.y.to_bits());
        }
        for t in w.targets() {
            f.word(t.pos.x.to_bits());
            f.word(t.pos.y.to_bits());
            f.word(t.vel.x.to_bits());
            f.word(t.vel.y.to_bits());
            f.word(u64::from(t.contained) | u64::from(t.settling) << 1);
        }
        let events: Vec<_> = w.drain_events().collect();
        for e in events {
            f.word(e.tick);
            let code = match e.event {
                Event::TargetChanged { herder, from, to } => {
                    1 | (herder as u64) << 8 | from.map_or(0xff, |t| t as u64) << 16 | to.map_or(0xff, |t| t as u64) << 24
                }
                Event::Contained { target } => 2 | (target as u64) << 8,
                Event::Escaped { target } => 3 | (target as u64) << 8,
                Event::EngagementStarted { herder, target } => 4 | (herder as u64) << 8 | (target as u64) << 16,
                Event::EngagementEnded { herder, target } => 5 | (herder as u64) << 8 | (target as u64) << 16,
                Event::SelectorFailed { herder } => 6 | (herder as u64) << 8,
                Event::TrialEnded { .. } => 7,
                Event::FallbackStarted { herder } => 8 | (herder as u64) << 8,
                Event::FallbackEnded { herder } => 9 | (herder as u64) << 8,
            };
            f.word(code);
        }
    }
    f.word(w.tick());
}

/// Every trial of `files` (at most `per_file` of each), SCA in every slot, 120 s limit.
fn fingerprint(profile: Profile, files: &[&str], per_file: usize) -> u64 {
    let model = profile.params();
    let mut f = Fnv(0xcbf2_9ce4_8422_2325);
    for name in files {
        let path = format!("{}/../reference-data/conditions/{name}", env!("CARGO_MANIFEST_DIR"));
        let set = parse_conditions(name, &std::fs::read_to_string(path).unwrap(), &model.world).unwrap();
        for c in set.trials.iter().take(per_file) {
            let selectors = (0..c.herders.len())
                .map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn TargetSelector>)
                .collect();
            let mut w = artificial_world(c, selectors, &model, 120.0, 7);
            fingerprint_world(&mut w, &mut f);
        }
    }
    f.0
}

const FILES: [&str; 3] = ["iniExperimentA.csv", "iniExperimentB.csv", "iniExperimentC.csv"];

#[test]
fn aa_trajectories_are_bit_for_bit_those_of_before_the_controller_moved() {
    let thesis = fingerprint(Profile::Thesis, &FILES, usize::MAX);
    let improved = fingerprint(Profile::Improved, &FILES, usize::MAX);
    eprintln!("thesis {thesis:#018x} improved {improved:#018x}");
    assert_eq!(thesis, 0x2733_7d6c_0bd3_ccc0, "thesis profile");
    // (Stall relief, `dpmp.stall_relief_s`, changes only trials stalled for 40 s with the
    // target near the zone: none of these, so neither number moved with it.)
    assert_eq!(improved, 0x4382_b21f_dc38_8ad4, "improved profile");
}

#[test]
fn a_lone_controller_fed_the_worlds_state_steers_as_the_worlds_aa() {
    use corral_sim::{AaController, HerderKind};
    for profile in Profile::ALL {
        let model = profile.params();
        let name = "iniExperimentC.csv";
        let path = format!("{}/../reference-data/conditions/{name}", env!("CARGO_MANIFEST_DIR"));
        let set = parse_conditions(name, &std::fs::read_to_string(path).unwrap(), &model.world).unwrap();
        let mut walked = 0;
        for c in set.trials.iter().take(6) {
            let selectors = (0..c.herders.len())
                .map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn TargetSelector>)
                .collect();
            let mut w = artificial_world(c, selectors, &model, 120.0, 0);
            let mut lone: Vec<AaController> = (0..c.herders.len())
                .map(|_| AaController::new(model.dpmp_for(c.dpmp.as_ref()), &model.selection, model.world.dt))
                .collect();
            while w.outcome().is_none() {
                let before: Vec<_> = w.herders().iter().map(|h| (h.pos, h.heading)).collect();
                let positions: Vec<_> = before.iter().map(|b| b.0).collect();
                let tick = w.tick();
                // The world's AA moves after the TAs and before containment is updated:
                // the TAs where they are after the step, contained as they were before it.
                let contained: Vec<bool> = w.targets().iter().map(|t| t.contained).collect();
                w.step();
                let relieved = w.stall_relief();
                let seen: Vec<_> =
                    w.targets().iter().zip(&contained).map(|(t, &c)| corral_sim::TargetAgent { contained: c, ..*t }).collect();
                for (h, ctl) in lone.iter_mut().enumerate() {
                    assert_eq!(w.herders()[h].kind, HerderKind::Artificial);
                    // The target it moved towards this tick is the one it holds after it.
                    ctl.decided(tick, w.current_target(h));
                    ctl.set_relieved(relieved);
                    let s = ctl.step(h, before[h].1, &positions, &seen, w.params());
                    let got = w.herders()[h];
                    assert_eq!(
                        s.heading.to_bits(),
                        got.heading.to_bits(),
                        "{profile} trial {} tick {tick} herder {h}",
                        c.trial_id
                    );
                    let moved = got.pos != before[h].0;
                    assert!(!moved || s.walking, "{profile} trial {} tick {tick} herder {h}", c.trial_id);
                    if !s.walking {
                        assert_eq!(got.vel, glam::DVec2::ZERO);
                    }
                    walked += usize::from(s.walking);
                }
            }
        }
        assert!(walked > 1000, "{profile}: the AAs walked ({walked} herder-ticks)");
    }
}

/// Steps `w` to its end: the outcome, the simulated seconds and the ticks stall relief held.
fn play_out(mut w: World) -> (corral_sim::Outcome, f64, u64) {
    let mut relieved_ticks = 0u64;
    while w.step().is_none() {
        relieved_ticks += u64::from(w.stall_relief());
    }
    (w.outcome().unwrap(), w.tick() as f64 * w.params().dt, relieved_ticks)
}

/// The stall of issue 30 (200 fresh conditions, seed 912731, trial 137, at 60 s): four TAs
/// contained near the centre, the last resting 4.65 m out, just outside the zone, two SCA
/// herders 15–26 m away. Without stall relief they orbit until the time limit, their
/// repellers from the contained TAs adding up to five times the CZ's own; with it (after
/// 40 s without progress) they push the last TA in.
#[test]
fn stall_relief_ends_the_orbit_around_a_ta_resting_just_outside_the_zone() {
    use corral_sim::{Controller, HerderSetup, Outcome, TrialSetup};
    use glam::DVec2;
    let run = |relief: bool| {
        let mut model = Profile::Improved.params();
        if !relief {
            model.dpmp.stall_relief_s = 0.0;
        }
        let yaw = |deg: f64| (90.0 - deg).to_radians();
        let herders = [(-10.6582, 10.8528, 30.86), (-23.5917, -8.1334, 3.26)]
            .iter()
            .map(|&(x, y, a)| HerderSetup {
                pos: DVec2::new(x, y),
                heading: yaw(a),
                controller: Controller::Artificial {
                    dpmp: model.dpmp.clone(),
                    selection: model.selection.clone(),
                    selector: Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)),
                },
            })
            .collect();
        let targets = [(-0.2394, 2.2331), (-4.5296, -1.0616), (-2.0704, 1.4042), (-2.0358, 0.5027), (-2.1866, 0.6562)]
            .iter()
            .map(|&(x, y)| DVec2::new(x, y))
            .collect();
        play_out(World::new(TrialSetup { herders, targets, time_limit_s: 300.0, seed: 1 }, model.world.clone()))
    };
    let (outcome, at, _) = run(false);
    assert_eq!(outcome, Outcome::Timeout, "the stall, without relief (ended at {at} s)");
    let (outcome, at, relieved) = run(true);
    assert_eq!(outcome, Outcome::Contained, "with relief: {outcome:?} at {at} s");
    assert!(at < 60.0 && relieved > 0, "contained at {at} s after {relieved} relieved ticks");
}

/// A selector that chases `first` until it is contained, then chooses as SCA.
struct FirstThenSca {
    first: Option<usize>,
    sca: Heuristic,
}

impl TargetSelector for FirstThenSca {
    fn name(&self) -> String {
        "first-then-sca".into()
    }
    fn choose(&mut self, scene: &corral_sim::Scene, current: Option<usize>) -> Option<usize> {
        match self.first {
            Some(f) if !scene.targets[f].contained => Some(f),
            _ => {
                self.first = None;
                self.sca.choose(scene, current)
            }
        }
    }
}

/// The deadlock of issue 30's 1,000 fresh conditions (seed 424242, trial 178, HS-DRL + SCA,
/// at 20 s): both herders against the north wall, 7 m apart, each chasing a TA on the
/// other's side. Each is the other's obstacle (eq. 6.2), so each turns into the wall and
/// creeps along it at 0.07 m/s until the time limit. Stall relief (after 40 s without
/// progress) lets them pass each other: the other herders are no obstacles while it holds.
#[test]
fn stall_relief_lets_two_herders_blocking_each_other_at_a_wall_pass() {
    use corral_sim::{Controller, HerderSetup, Outcome, TrialSetup};
    use glam::DVec2;
    let run = |relief: bool| {
        let mut model = Profile::Improved.params();
        if !relief {
            model.dpmp.stall_relief_s = 0.0;
        }
        // The state at 20 s: both facing the wall (4.58 and 4.89 degrees from north).
        let herders = [(-30.2792, 44.5, 4.58f64.to_radians(), 3), (-23.2360, 44.5, 4.89f64.to_radians(), 1)]
            .iter()
            .map(|&(x, y, heading, first)| HerderSetup {
                pos: DVec2::new(x, y),
                heading,
                controller: Controller::Artificial {
                    dpmp: model.dpmp.clone(),
                    selection: model.selection.clone(),
                    selector: Box::new(FirstThenSca {
                        first: Some(first),
                        sca: Heuristic::new(PolicyKind::Sca, &model.selection),
                    }),
                },
            })
            .collect();
        let targets = [(-52.7633, 39.4453), (-40.1469, 28.9471), (-20.1175, 5.7111), (33.9764, 29.6352)]
            .iter()
            .map(|&(x, y)| DVec2::new(x, y));
        let mut w =
            World::new(TrialSetup { herders, targets: targets.collect(), time_limit_s: 300.0, seed: 1 }, model.world.clone());
        w.place_target(0, DVec2::new(-52.7633, 39.4453), DVec2::new(0.5549, -0.1926));
        play_out(w)
    };
    let (outcome, at, _) = run(false);
    assert_eq!(outcome, Outcome::Timeout, "the deadlock, without relief (ended at {at} s)");
    let (outcome, at, relieved) = run(true);
    assert_eq!(outcome, Outcome::Contained, "with relief: {outcome:?} at {at} s");
    assert!(relieved > 0, "contained at {at} s after {relieved} relieved ticks");
}

/// A lone herder frozen at a wall (300 fresh conditions, seed 8807, trial 51, SCA, both
/// profiles, from 62 s): at the north wall, its target 28 m east beyond two resting TAs
/// that are its obstacles, it faces the wall and stands still until the time limit. Stall
/// relief leaves the uncontained TAs out of its obstacles too, and it walks through.
#[test]
fn stall_relief_frees_a_lone_herder_held_at_a_wall_by_resting_tas() {
    use corral_sim::{Controller, HerderSetup, Outcome, TrialSetup};
    use glam::DVec2;
    for profile in Profile::ALL {
        let run = |relief: bool| {
            let mut model = profile.params();
            if !relief {
                model.dpmp.stall_relief_s = 0.0;
            }
            let herders = vec![HerderSetup {
                pos: DVec2::new(14.4009, 44.5),
                heading: 0.04f64.to_radians(),
                controller: Controller::Artificial {
                    dpmp: model.dpmp.clone(),
                    selection: model.selection.clone(),
                    selector: Box::new(FirstThenSca { first: Some(3), sca: Heuristic::new(PolicyKind::Sca, &model.selection) }),
                },
            }];
            let targets = [(23.3161, 30.3530), (-2.2597, -0.7664), (21.9734, 36.8788), (40.5890, 34.1006), (-1.0317, 1.9292)];
            let targets = targets.iter().map(|&(x, y)| DVec2::new(x, y)).collect();
            play_out(World::new(TrialSetup { herders, targets, time_limit_s: 300.0, seed: 1 }, model.world.clone()))
        };
        let (outcome, at, _) = run(false);
        assert_eq!(outcome, Outcome::Timeout, "{profile}: the freeze, without relief (ended at {at} s)");
        let (outcome, at, relieved) = run(true);
        assert_eq!(outcome, Outcome::Contained, "{profile}: with relief: {outcome:?} at {at} s");
        assert!(relieved > 0, "{profile}: contained at {at} s after {relieved} relieved ticks");
    }
}
