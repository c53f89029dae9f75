//! The progress watchdog (`SelectionParams::watchdog_s`): a guarded (learned or planning)
//! selector that makes no progress gives way to SCA, and takes over again at the next.

use corral_sim::{
    Controller, DpmpParams, Event, HerderSetup, Outcome, Scene, SelectionParams, TargetSelector, TrialSetup, World, WorldParams,
};
use glam::DVec2;

/// A guarded selector that leaves the last TA alone (as the stalled learned models did:
/// the cow rests just outside the zone while the AA goes elsewhere).
struct Shy {
    guarded: bool,
}

impl TargetSelector for Shy {
    fn guarded(&self) -> bool {
        self.guarded
    }
    fn name(&self) -> String {
        "shy".into()
    }
    fn choose(&mut self, _: &Scene, _: Option<usize>) -> Option<usize> {
        None
    }
}

fn world(guarded: bool, watchdog_s: f64) -> World {
    let selection = SelectionParams { watchdog_s, ..SelectionParams::default() };
    let aa = HerderSetup {
        pos: DVec2::new(-30.0, -30.0),
        heading: 0.0,
        controller: Controller::Artificial { dpmp: DpmpParams::default(), selection, selector: Box::new(Shy { guarded }) },
    };
    World::new(
        TrialSetup { herders: vec![aa], targets: vec![DVec2::new(12.0, 8.0)], time_limit_s: 120.0, seed: 1 },
        WorldParams::default(),
    )
}

fn run(mut w: World) -> (Outcome, Vec<(u64, Event)>) {
    let mut events = Vec::new();
    let outcome = loop {
        let o = w.step();
        events.extend(
            w.drain_events()
                .filter(|e| matches!(e.event, Event::FallbackStarted { .. } | Event::FallbackEnded { .. }))
                .map(|e| (e.tick, e.event)),
        );
        if let Some(o) = o {
            break o;
        }
    };
    (outcome, events)
}

#[test]
fn a_guarded_selector_without_progress_gives_way_to_sca_until_progress_resumes() {
    let (outcome, events) = run(world(true, 20.0));
    assert_eq!(outcome, Outcome::Contained, "SCA herds the cow the selector left alone");
    let (at, first) = events[0];
    assert_eq!(first, Event::FallbackStarted { herder: 0 });
    // 20 s without progress (the AA stood still from the start): the 1001st tick.
    assert_eq!(at, 1001);
    // The cow coming closer is progress: the AA's own selector again (which leaves it, and
    // 20 s later SCA takes over once more, until the cow is in).
    assert_eq!(events.get(1).map(|e| e.1), Some(Event::FallbackEnded { herder: 0 }));
    assert!(events.iter().all(|e| matches!(e.1, Event::FallbackStarted { herder: 0 } | Event::FallbackEnded { herder: 0 })));
}

#[test]
fn an_unguarded_selector_or_a_watchdog_set_to_0_is_left_alone() {
    for w in [world(false, 20.0), world(true, 0.0)] {
        let (outcome, events) = run(w);
        assert_eq!(outcome, Outcome::Timeout, "nobody herds the cow");
        assert!(events.is_empty(), "{events:?}");
    }
}

/// A guarded selector that walks to TA 0 until it is `stop_m` from it, then leaves every
/// TA alone (a long walk, then a stall).
struct WalkThenStand {
    stop_m: f64,
}

impl TargetSelector for WalkThenStand {
    fn guarded(&self) -> bool {
        true
    }
    fn name(&self) -> String {
        "walk-then-stand".into()
    }
    fn choose(&mut self, scene: &Scene, _: Option<usize>) -> Option<usize> {
        let d = (scene.herders[scene.me].pos - scene.targets[0].pos).length();
        (d > self.stop_m).then_some(0)
    }
}

/// A guarded selector that turns from one TA to the other at every decision.
struct Dither {
    next: usize,
}

impl TargetSelector for Dither {
    fn guarded(&self) -> bool {
        true
    }
    fn name(&self) -> String {
        "dither".into()
    }
    fn choose(&mut self, _: &Scene, _: Option<usize>) -> Option<usize> {
        self.next = 1 - self.next;
        Some(self.next)
    }
}

fn guarded_world(selector: Box<dyn TargetSelector>, watchdog_s: f64, targets: Vec<DVec2>) -> World {
    let selection = SelectionParams { watchdog_s, ..SelectionParams::default() };
    let aa = HerderSetup {
        pos: DVec2::new(-50.0, -35.0),
        heading: 0.0,
        controller: Controller::Artificial { dpmp: DpmpParams::default(), selection, selector },
    };
    World::new(TrialSetup { herders: vec![aa], targets, time_limit_s: 120.0, seed: 1 }, WorldParams::default())
}

#[test]
fn a_walk_to_a_far_ta_is_not_a_stall_but_standing_after_it_is() {
    // A 2 s watchdog: the walk to the TA (~60 m) takes longer than that, with no TA any
    // closer to the zone meanwhile.
    let mut w = guarded_world(Box::new(WalkThenStand { stop_m: 15.0 }), 2.0, vec![DVec2::new(10.0, 5.0)]);
    let mut arrived = None;
    let mut first = None;
    while w.tick() < 3000 && first.is_none() {
        w.step();
        if arrived.is_none() && (w.herders()[0].pos - w.targets()[0].pos).length() <= 16.0 {
            arrived = Some(w.tick());
        }
        first = w.drain_events().find(|e| matches!(e.event, Event::FallbackStarted { herder: 0 })).map(|e| e.tick);
    }
    let (arrived, first) = (arrived.expect("the AA walks to the TA"), first.expect("the stall after the walk is caught"));
    assert!(arrived > 200, "the walk takes more than the watchdog's 2 s: {arrived} ticks");
    // Not during the walk; 2 s after it stopped coming closer (it stopped ~1 m short of
    // the 16 m mark at the latest).
    assert!(first > arrived, "the watchdog spoke at tick {first}, during the walk (until {arrived})");
    assert!(first <= arrived + 100 + 25, "the stall after the walk is caught 2 s on: tick {first}, arrived {arrived}");
}

#[test]
fn turning_back_and_forth_between_two_tas_is_a_stall() {
    // TA 0 and 1 on either side of the AA: each turn away undoes the last approach, so it
    // soon comes no closer to either than it has been.
    let (_, events) =
        run(guarded_world(Box::new(Dither { next: 1 }), 20.0, vec![DVec2::new(-50.0, 35.0), DVec2::new(50.0, -35.0)]));
    let first = events.iter().find(|e| e.1 == Event::FallbackStarted { herder: 0 }).map(|e| e.0);
    assert!(first.is_some_and(|t| t <= 60 * 50), "the dithering AA is handed over within a minute: {events:?}");
    assert!(
        events.iter().any(|e| e.1 == Event::FallbackEnded { herder: 0 }),
        "SCA's herding is progress, and hands the choice back"
    );
}

#[test]
fn a_hand_over_counts_the_targets_its_sca_changed() {
    // The shy selector holds no target; SCA chases the cow at its first decision: a change.
    let mut w = world(true, 20.0);
    while w.step().is_none() {}
    assert!(w.fallback_changes(0) >= 1, "SCA's choice of the cow is a change");
    // Unguarded: nothing to count.
    let mut w = world(false, 20.0);
    while w.step().is_none() {}
    assert_eq!(w.fallback_changes(0), 0);
}
