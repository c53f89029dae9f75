//! Target-agent physics (eq. 3.1), human herders, walls, trial rules.

use corral_sim::world::keys;
use corral_sim::{Controller, Event, HerderSetup, HumanInput, Outcome, TrialSetup, World, WorldParams};
use glam::DVec2;

fn human_at(pos: DVec2) -> HerderSetup {
    HerderSetup { pos, heading: 0.0, controller: Controller::Human }
}

fn world(herders: Vec<HerderSetup>, targets: Vec<DVec2>, params: WorldParams) -> World {
    World::new(TrialSetup { herders, targets, time_limit_s: 1.0e6, seed: 7 }, params)
}

/// A herder far from everything, so it exerts no force.
fn bystander() -> HerderSetup {
    human_at(DVec2::new(-55.0, -40.0))
}

#[test]
fn pure_drag_coasting_matches_the_closed_form_and_converges_with_dt() {
    let (x0, v0) = (DVec2::new(-20.0, 10.0), DVec2::new(2.0, -1.0));
    let err_for = |dt: f64| {
        let params = WorldParams { dt, ..WorldParams::default() };
        let beta = params.ta_drag;
        let mut w = world(vec![bystander()], vec![x0], params);
        w.place_target(0, x0, v0);
        let mut worst: f64 = 0.0;
        for _ in 0..(10.0 / dt).round() as usize {
            w.step();
            let t = w.time();
            let expected = x0 + v0 / beta * (1.0 - (-beta * t).exp());
            worst = worst.max((w.targets()[0].pos - expected).length());
        }
        let t = w.time();
        assert!((w.targets()[0].vel - v0 * (-beta * t).exp()).length() < 0.01);
        worst
    };
    let coarse = err_for(0.02);
    let fine = err_for(0.002);
    // Total travel is ~9.7 m: first-order Euler is within 0.5 % and 10x better at dt/10.
    assert!(coarse < 0.05, "coasting error {coarse} m at dt = 0.02");
    assert!(fine < coarse / 8.0, "error does not shrink with dt: {coarse} -> {fine}");
}

#[test]
fn repulsion_is_clamped_at_30() {
    // 0.5 m away: 20 / 0.5 = 40 m/s^2 unclamped.
    let p = WorldParams::default();
    let dt = p.dt;
    let mut w = world(vec![human_at(DVec2::new(10.0, 9.5))], vec![DVec2::new(10.0, 10.0)], p);
    w.step();
    let v = w.targets()[0].vel;
    assert!((v.length() - 30.0 * dt).abs() < 1e-12, "speed after one tick {}", v.length());
    assert!(v.y > 0.0 && v.x.abs() < 1e-12, "pushed away from the herder");

    // Two herders each 0.8 m away on the same side: the *sum* is clamped.
    let mut w = world(
        vec![human_at(DVec2::new(9.2, 10.0)), human_at(DVec2::new(9.2, 10.0))],
        vec![DVec2::new(10.0, 10.0)],
        WorldParams::default(),
    );
    w.step();
    assert!((w.targets()[0].vel.length() - 30.0 * dt).abs() < 1e-12);
}

#[test]
fn repulsion_adds_below_the_clamp_and_follows_eq_3_1() {
    let p = WorldParams::default();
    let dt = p.dt;
    let mut w = world(vec![human_at(DVec2::new(10.0, 5.0))], vec![DVec2::new(10.0, 10.0)], p.clone());
    w.step();
    // |a| = alpha_r |x - y| / |x - y|^2 = 20 / 5.
    assert!((w.targets()[0].vel.y - 20.0 / 5.0 * dt).abs() < 1e-12);
    let mut w2 = world(vec![human_at(DVec2::new(10.0, 5.0)), human_at(DVec2::new(15.0, 10.0))], vec![DVec2::new(10.0, 10.0)], p);
    w2.step();
    let v = w2.targets()[0].vel;
    assert!((v.y - 4.0 * dt).abs() < 1e-12 && (v.x + 4.0 * dt).abs() < 1e-12, "{v:?}");
}

#[test]
fn no_force_beyond_the_influence_radius() {
    let at = |d: f64| {
        let mut w = world(vec![human_at(DVec2::new(0.0, 20.0 - d))], vec![DVec2::new(0.0, 20.0)], WorldParams::default());
        w.step();
        w.targets()[0].vel.length()
    };
    assert_eq!(at(10.01), 0.0);
    assert!((at(9.99) - 20.0 / 9.99 * 0.02).abs() < 1e-9);
}

#[test]
fn walls_push_inward_and_cannot_be_passed() {
    let mut w = world(vec![bystander()], vec![DVec2::new(59.98, 0.0)], WorldParams::default());
    w.place_target(0, DVec2::new(59.98, 0.0), DVec2::new(3.0, 0.0));
    w.step();
    let t = w.targets()[0];
    assert_eq!(t.pos.x, 60.0, "the centre stops at the wall");
    assert!(t.vel.x <= 0.0, "outward velocity cancelled");
    for _ in 0..50 {
        w.step();
    }
    assert!(w.targets()[0].pos.x < 59.5, "the wall push moves it off the wall");

    // A herder pressing a TA into the bottom wall: it never goes through.
    let mut w = world(vec![human_at(DVec2::new(0.0, -40.0))], vec![DVec2::new(0.0, -43.0)], WorldParams::default());
    w.set_input(0, HumanInput { keys: keys::S, yaw: 0.0 });
    for _ in 0..500 {
        w.step();
        assert!(w.targets()[0].pos.y >= -45.0);
        assert!(w.herders()[0].pos.y >= -44.5);
    }
}

#[test]
fn an_amended_step_is_the_step_the_late_input_would_have_taken() {
    let late = HumanInput { keys: keys::W | keys::D, yaw: 0.3 };
    let repeated = HumanInput { keys: keys::W, yaw: 0.25 };
    let run = |amend: bool| {
        let mut w = world(vec![human_at(DVec2::ZERO)], vec![DVec2::new(40.0, 40.0)], WorldParams::default());
        w.set_input(0, repeated);
        w.step();
        // The tick that should have had `late` was stepped with `repeated`, then amended.
        w.set_input(0, if amend { repeated } else { late });
        w.step();
        if amend {
            w.amend_human_step(0, repeated, late);
        }
        w.set_input(0, repeated);
        w.step();
        (w.herders()[0].pos, w.path_lengths()[0])
    };
    let ((a, la), (b, lb)) = (run(true), run(false));
    assert!((a - b).length() < 1e-12, "{a:?} against {b:?}");
    assert!((la - lb).abs() < 1e-12);
    // At a wall the amended step stays inside the field.
    let mut w = world(vec![human_at(DVec2::new(0.0, 44.45))], vec![DVec2::new(40.0, 0.0)], WorldParams::default());
    w.set_input(0, HumanInput { keys: 0, yaw: 0.0 });
    w.step();
    w.amend_human_step(0, HumanInput { keys: 0, yaw: 0.0 }, HumanInput { keys: keys::W, yaw: 0.0 });
    assert_eq!(w.herders()[0].pos.y, 44.5);
}

#[test]
fn human_moves_at_5_along_yaw_and_diagonals_are_not_faster() {
    let mut w = world(vec![human_at(DVec2::ZERO)], vec![DVec2::new(40.0, 40.0)], WorldParams::default());
    w.set_input(0, HumanInput { keys: keys::W, yaw: 90f64.to_radians() });
    for _ in 0..50 {
        w.step();
    }
    let h = w.herders()[0];
    assert!((h.pos - DVec2::new(5.0, 0.0)).length() < 1e-9, "1 s forward facing +x: {:?}", h.pos);
    w.set_input(0, HumanInput { keys: keys::W | keys::A, yaw: 0.0 });
    w.step();
    let v = w.herders()[0].vel;
    assert!((v.length() - 5.0).abs() < 1e-12);
    assert!(v.x < 0.0 && v.y > 0.0, "forward-left: {v:?}");
    w.set_input(0, HumanInput { keys: keys::W | keys::S, yaw: 0.0 });
    w.step();
    assert_eq!(w.herders()[0].vel, DVec2::ZERO, "opposite keys cancel");
    assert!((w.path_lengths()[0] - 5.1).abs() < 1e-9);
}

#[test]
fn containment_escape_and_trial_end() {
    let mut w = world(vec![bystander()], vec![DVec2::new(1.0, 0.0), DVec2::new(2.0, 0.0)], WorldParams::default());
    // Moving too fast to count as contained.
    w.place_target(1, DVec2::new(2.0, 0.0), DVec2::new(0.8, 0.0));
    w.step();
    assert!(w.targets()[0].contained && !w.targets()[1].contained);
    assert_eq!(w.outcome(), None);
    let events: Vec<Event> = w.drain_events().map(|e| e.event).collect();
    assert!(events.contains(&Event::Contained { target: 0 }));
    // TA 1 coasts to rest at 2 + 0.8/0.2 = 6 m, at 0.4 m/s past the edge: never contained.
    let mut ended = None;
    for _ in 0..2000 {
        if let Some(o) = w.step() {
            ended = Some(o);
            break;
        }
    }
    assert_eq!(ended, None);
    assert!(w.targets()[1].pos.x > 4.0);
    // Push TA 0 out: it escapes.
    w.place_target(0, DVec2::new(4.5, 0.0), DVec2::new(0.5, 0.0));
    w.step();
    assert!(!w.targets()[0].contained);
    assert!(w.drain_events().any(|e| e.event == Event::Escaped { target: 0 }));
    // Both at rest inside: the trial ends as contained at that tick.
    w.place_target(0, DVec2::new(-1.0, 0.0), DVec2::ZERO);
    w.place_target(1, DVec2::new(0.0, 1.0), DVec2::ZERO);
    assert_eq!(w.step(), Some(Outcome::Contained));
    let tick = w.tick();
    assert_eq!(w.step(), Some(Outcome::Contained), "a finished world does not step");
    assert_eq!(w.tick(), tick);
}

#[test]
fn time_limit_gives_timeout() {
    let mut w = World::new(
        TrialSetup { herders: vec![bystander()], targets: vec![DVec2::new(30.0, 0.0)], time_limit_s: 1.0, seed: 1 },
        WorldParams::default(),
    );
    let mut n = 0;
    while w.step().is_none() {
        n += 1;
    }
    assert_eq!(n + 1, 50);
    assert_eq!(w.outcome(), Some(Outcome::Timeout));
    assert!(w.events().iter().any(|e| e.event == Event::TrialEnded { outcome: Outcome::Timeout } && e.tick == 50));
}

#[test]
fn engagement_events_at_10_m() {
    let mut w = world(vec![human_at(DVec2::new(0.0, 20.0))], vec![DVec2::new(0.0, 31.05)], WorldParams::default());
    w.set_input(0, HumanInput { keys: keys::W, yaw: 0.0 });
    let mut started = None;
    for _ in 0..20 {
        w.step();
        if w.events().iter().any(|e| matches!(e.event, Event::EngagementStarted { herder: 0, target: 0 })) {
            started = Some(w.tick());
            break;
        }
    }
    // 1.05 m to close at 0.1 m per tick (the TA does not move before contact).
    assert_eq!(started, Some(11));
    assert!(w.engaged(0, 0));
}

#[test]
fn noise_is_seeded_and_off_by_default() {
    let run = |seed: u64, noise: f64| {
        let params = WorldParams { ta_noise: noise, ..WorldParams::default() };
        let mut w = World::new(
            TrialSetup { herders: vec![bystander()], targets: vec![DVec2::new(20.0, 0.0)], time_limit_s: 10.0, seed },
            params,
        );
        while w.step().is_none() {}
        w.targets()[0].pos
    };
    assert_eq!(run(1, 0.0), DVec2::new(20.0, 0.0));
    assert_eq!(run(3, 0.5), run(3, 0.5));
    assert_ne!(run(3, 0.5), run(4, 0.5));
}
