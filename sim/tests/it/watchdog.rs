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
