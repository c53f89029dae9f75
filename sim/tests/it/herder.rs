//! The artificial herder: DPMP term signs (eq. 6.1), stopping, target selection
//! (table 6.1), decision timing, and determinism.

use corral_sim::dpmp::{heading_terms, predicted_rest_point, zeta};
use corral_sim::selection::Scene;
use corral_sim::world::HerderKind;
use corral_sim::{
    Controller, DpmpParams, Event, Herder, HerderSetup, Heuristic, PolicyKind, SelectionParams, TargetAgent, TargetSelector,
    TrialSetup, World, WorldParams,
};
use glam::DVec2;
use std::sync::{Arc, Mutex};

const P: fn() -> DpmpParams = DpmpParams::default;
const W: fn() -> WorldParams = WorldParams::default;

fn deg(d: f64) -> f64 {
    d.to_radians()
}

#[test]
fn goal_term_turns_towards_the_goal_point() {
    // Herder at (40, 30) facing +y; TA straight to its right: goal point is right, further out.
    let pos = DVec2::new(40.0, 30.0);
    let t = heading_terms(pos, 0.0, 0.0, DVec2::new(50.0, 30.0), std::iter::empty(), &P(), &W());
    assert!(t.goal > 0.0, "clockwise towards +x: {t:?}");
    let t = heading_terms(pos, deg(180.0), 0.0, DVec2::new(50.0, 30.0), std::iter::empty(), &P(), &W());
    assert!(t.goal < 0.0, "facing -y the goal (+x) is counter-clockwise: {t:?}");
}

#[test]
fn damping_opposes_the_turn_rate() {
    let t = heading_terms(DVec2::new(40.0, 30.0), 0.0, 1.0, DVec2::new(50.0, 30.0), std::iter::empty(), &P(), &W());
    assert_eq!(t.damping, -3.5);
}

#[test]
fn target_repels_from_the_wrong_side_and_fades_from_behind() {
    // Herder on the far side of the CZ from its TA: zeta ~ 1, and a heading 10 deg
    // short of the TA's bearing is pushed further off.
    let herder = DVec2::new(0.0, 30.0);
    let ta = DVec2::new(0.0, -10.0);
    assert!(zeta(ta, herder, &P()) > 0.99);
    let t = heading_terms(herder, deg(170.0), 0.0, ta, std::iter::empty(), &P(), &W());
    assert!(t.target < 0.0, "{t:?}");
    let t = heading_terms(herder, deg(-170.0), 0.0, ta, std::iter::empty(), &P(), &W());
    assert!(t.target > 0.0, "{t:?}");
    // Behind the TA on its CZ ray: zeta ~ 0, the TA no longer repels.
    let behind = DVec2::new(0.0, -20.0);
    assert!(zeta(ta, behind, &P()) < 0.01);
    let t = heading_terms(behind, deg(10.0), 0.0, ta, std::iter::empty(), &P(), &W());
    assert!(t.target.abs() < 0.01 * 176.4 * deg(10.0), "{t:?}");
}

#[test]
fn obstacles_repel_the_heading() {
    let pos = DVec2::new(40.0, 30.0);
    let ta = DVec2::new(50.0, 30.0);
    let base = heading_terms(pos, 0.0, 0.0, ta, std::iter::empty(), &P(), &W()).obstacles;
    let right = heading_terms(pos, 0.0, 0.0, ta, std::iter::once(DVec2::new(41.0, 35.0)), &P(), &W()).obstacles;
    let left = heading_terms(pos, 0.0, 0.0, ta, std::iter::once(DVec2::new(39.0, 35.0)), &P(), &W()).obstacles;
    assert!(right - base < 0.0, "obstacle ahead-right turns the herder left");
    assert!(left - base > 0.0, "obstacle ahead-left turns the herder right");
    // Nearer obstacles weigh more.
    let near = heading_terms(pos, 0.0, 0.0, ta, std::iter::once(DVec2::new(40.2, 31.0)), &P(), &W()).obstacles;
    assert!((near - base).abs() > (right - base).abs());
}

#[test]
fn rest_point_prediction() {
    // No herder in reach: the closed form x + v / beta.
    let rest = predicted_rest_point(DVec2::new(10.0, 0.0), DVec2::new(-1.0, 0.0), &[DVec2::new(40.0, 0.0)], &W());
    assert!((rest - DVec2::new(5.0, 0.0)).length() < 1e-12);
    // A herder right behind pushes it further.
    let pushed = predicted_rest_point(DVec2::new(10.0, 0.0), DVec2::new(-1.0, 0.0), &[DVec2::new(13.0, 0.0)], &W());
    assert!(pushed.x < 4.0, "{pushed:?}");
}

fn aa(pos: DVec2, heading: f64, selector: Box<dyn TargetSelector>, selection: SelectionParams) -> HerderSetup {
    HerderSetup { pos, heading, controller: Controller::Artificial { dpmp: P(), selection, selector } }
}

#[test]
fn an_aa_pushes_a_single_ta_in_and_stops() {
    let sel = SelectionParams::default();
    let mut w = World::new(
        TrialSetup {
            herders: vec![aa(DVec2::new(-10.0, -30.0), 0.0, Box::new(Heuristic::new(PolicyKind::Sca, &sel)), sel)],
            targets: vec![DVec2::new(20.0, 15.0)],
            time_limit_s: 300.0,
            seed: 0,
        },
        W(),
    );
    while w.step().is_none() {}
    assert_eq!(w.outcome(), Some(corral_sim::Outcome::Contained));
    assert!(w.time() < 60.0, "took {} s", w.time());
    assert!(w.targets()[0].pos.length() <= 4.0);
}

#[test]
fn tas_against_walls_and_in_corners_are_brought_in() {
    let sel = SelectionParams::default();
    for (start, ta) in [
        (DVec2::new(0.0, -30.0), DVec2::new(60.0, -45.0)),
        (DVec2::new(0.0, 30.0), DVec2::new(-60.0, 45.0)),
        (DVec2::new(20.0, 0.0), DVec2::new(60.0, 0.0)),
        (DVec2::new(-20.0, -10.0), DVec2::new(-10.0, -45.0)),
    ] {
        let mut w = World::new(
            TrialSetup {
                herders: vec![aa(start, 0.0, Box::new(Heuristic::new(PolicyKind::Sca, &sel)), sel.clone())],
                targets: vec![ta],
                time_limit_s: 300.0,
                seed: 0,
            },
            W(),
        );
        while w.step().is_none() {}
        assert_eq!(w.outcome(), Some(corral_sim::Outcome::Contained), "TA at {ta:?} stuck at {:?}", w.targets()[0].pos);
    }
}

fn herder(pos: DVec2) -> Herder {
    Herder { kind: HerderKind::Artificial, pos, heading: 0.0, vel: DVec2::ZERO }
}
fn ta(x: f64, y: f64) -> TargetAgent {
    TargetAgent { pos: DVec2::new(x, y), vel: DVec2::ZERO, contained: false, settling: false }
}
fn pick(kind: PolicyKind, herders: &[Herder], targets: &[TargetAgent], current: Option<usize>) -> Option<usize> {
    let scene = Scene { herders, targets, me: 0, tick: 0, cz_radius: 4.0, chasing: &[], controllers: &[] };
    Heuristic::new(kind, &SelectionParams::default()).choose(&scene, current)
}

#[test]
fn angle_versus_distance() {
    // A: same bearing as the herder, 20 m away. B: 60 deg round, 18.4 m away.
    let me = [herder(DVec2::new(0.0, -20.0))];
    let tas = [ta(0.0, -40.0), ta(-14.0, -8.0)];
    assert_eq!(pick(PolicyKind::Sca, &me, &tas, None), Some(0));
    assert_eq!(pick(PolicyKind::Sa, &me, &tas, None), Some(0));
    assert_eq!(pick(PolicyKind::Scd, &me, &tas, None), Some(1));
    assert_eq!(pick(PolicyKind::Sd, &me, &tas, None), Some(1));
}

#[test]
fn collinear_pair_goes_far_one_first() {
    // A is closest in angle; B lies 5 deg from A, further out: collinear.
    let me = [herder(DVec2::new(30.0, 0.0))];
    let tas = [ta(15.0, 2.0), ta(35.0, 8.0), ta(-20.0, -20.0)];
    assert_eq!(pick(PolicyKind::Sa, &me, &tas, None), Some(0));
    assert_eq!(pick(PolicyKind::Sca, &me, &tas, None), Some(1));
    assert_eq!(pick(PolicyKind::Scd, &me, &tas, None), Some(1));
    // The rule also switches a herder already chasing the near one.
    assert_eq!(pick(PolicyKind::Sca, &me, &tas, Some(0)), Some(1));
    // Without the rule the current target is kept.
    assert_eq!(pick(PolicyKind::Sa, &me, &tas, Some(2)), Some(2));
    // 25 deg apart is not collinear.
    let far = [ta(15.0, 2.0), ta(30.0 * 50f64.to_radians().sin(), 30.0 * 50f64.to_radians().cos())];
    assert_eq!(pick(PolicyKind::Sca, &me, &far, None), Some(0));
}

#[test]
fn other_herder_rule() {
    // A is closest in angle but nearer the other herder; B is this herder's.
    let hs = [herder(DVec2::new(30.0, 0.0)), herder(DVec2::new(0.0, 30.0))];
    let tas = [ta(10.0, 25.0), ta(10.0, -30.0)];
    assert_eq!(pick(PolicyKind::Sca, &hs[..1], &tas, None), Some(0), "alone it takes A");
    for k in PolicyKind::ALL {
        assert_eq!(pick(k, &hs, &tas, None), Some(1), "{k} skips the other herder's TA");
    }
}

#[test]
fn all_closer_to_the_other_herder() {
    let hs = [herder(DVec2::new(40.0, 0.0)), herder(DVec2::new(0.0, 10.0))];
    let tas = [ta(5.0, 15.0), ta(-10.0, 5.0)];
    for k in PolicyKind::ALL {
        assert_eq!(pick(k, &hs, &tas, None), Some(1), "{k}: furthest from the other herder");
    }
}

#[test]
fn dcz_goes_furthest_first_and_contained_tas_are_skipped() {
    let me = [herder(DVec2::new(30.0, 0.0))];
    let mut tas = [ta(25.0, 0.0), ta(-40.0, 20.0), ta(0.0, -10.0)];
    assert_eq!(pick(PolicyKind::Dcz, &me, &tas, None), Some(1));
    tas[1].contained = true;
    assert_eq!(pick(PolicyKind::Dcz, &me, &tas, None), Some(0));
    for t in &mut tas {
        t.contained = true;
    }
    for k in PolicyKind::ALL {
        assert_eq!(pick(k, &me, &tas, None), None);
    }
}

#[test]
fn settling_tas_count_as_done_only_when_configured() {
    let me = [herder(DVec2::new(30.0, 0.0))];
    let mut tas = [ta(1.0, 0.0), ta(-30.0, 0.0)];
    tas[0].settling = true;
    let scene = Scene { herders: &me, targets: &tas, me: 0, tick: 0, cz_radius: 4.0, chasing: &[], controllers: &[] };
    // The thesis' rule (the default): a settling TA is not yet done.
    assert_eq!(pick(PolicyKind::Sca, &me, &tas, None), Some(0));
    let improved = corral_sim::Profile::Improved.params().selection;
    assert_eq!(Heuristic::new(PolicyKind::Sca, &improved).choose(&scene, None), Some(1));
}

#[test]
fn policy_names_parse() {
    for k in PolicyKind::ALL {
        assert_eq!(k.as_str().parse::<PolicyKind>().unwrap(), k);
    }
    assert!("SCA".parse::<PolicyKind>().is_ok());
    let e = "xyz".parse::<PolicyKind>().unwrap_err().to_string();
    assert!(e.contains("xyz") && e.contains("sca"), "{e}");
}

/// Records the tick of every decision and always picks the first open TA.
struct Spy(Arc<Mutex<Vec<u64>>>);
impl TargetSelector for Spy {
    fn name(&self) -> String {
        "spy".into()
    }
    fn choose(&mut self, scene: &Scene, _current: Option<usize>) -> Option<usize> {
        self.0.lock().unwrap().push(scene.tick);
        scene.uncontained().next()
    }
}

#[test]
fn decisions_every_quarter_second_and_a_one_second_pause_after_containment() {
    let ticks = Arc::new(Mutex::new(Vec::new()));
    let sel = SelectionParams { release_settling: false, ..SelectionParams::default() };
    let mut w = World::new(
        TrialSetup {
            herders: vec![aa(DVec2::new(40.0, 30.0), 0.0, Box::new(Spy(ticks.clone())), sel)],
            // TA 0 sits at rest inside the CZ: contained after the first tick.
            targets: vec![DVec2::new(1.0, 0.0), DVec2::new(-30.0, -20.0)],
            time_limit_s: 2.0,
            seed: 0,
        },
        W(),
    );
    let mut changes = Vec::new();
    while w.step().is_none() {
        for e in w.drain_events() {
            if let Event::TargetChanged { from, to, .. } = e.event {
                changes.push((e.tick, from, to));
            }
        }
    }
    // Tick 0: picks TA 0. Tick 1: it is contained -> dropped, decisions resume at 51,
    // then every 12.5 ticks (51, 64, 76, 89).
    assert_eq!(changes, vec![(1, None, Some(0)), (2, Some(0), None), (52, None, Some(1))]);
    assert_eq!(*ticks.lock().unwrap(), vec![0, 51, 64, 76, 89]);
    assert_eq!(w.selector_name(0).as_deref(), Some("spy"));
}

#[test]
fn same_setup_same_bits() {
    let c = corral_sim::parse_conditions(
        "iniExperimentC.csv",
        corral_sim::shipped::condition_text("iniExperimentC").unwrap().1,
        &W(),
    )
    .unwrap();
    let run = || {
        let sel = SelectionParams::default();
        let cond = c.trial(3).unwrap();
        let selectors: Vec<Box<dyn TargetSelector>> =
            (0..2).map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &sel)) as Box<dyn TargetSelector>).collect();
        let mut w = corral_sim::headless::artificial_world(cond, selectors, &corral_sim::ModelParams::default(), 300.0, 9);
        let mut trace = Vec::new();
        while w.step().is_none() {
            for h in w.herders() {
                trace.push((h.pos.x.to_bits(), h.pos.y.to_bits(), h.heading.to_bits()));
            }
            for t in w.targets() {
                trace.push((t.pos.x.to_bits(), t.pos.y.to_bits(), t.vel.x.to_bits()));
            }
        }
        trace
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 1000);
    assert!(a == b, "two runs of the same setup diverged");
}
