//! The named profiles, parameter precedence (profile < a file's own columns < explicit
//! overrides), the condition loader's DPMP mapping (the CZ coupling apart from the
//! obstacles) and the original simulator's `sim-parameters` files.

use corral_sim::conditions::{parse_mean_trajectory, trajectory_start};
use corral_sim::{
    Controller, DpmpParams, Event, HerderSetup, ModelParams, Profile, SelectionParams, TrialSetup, World, WorldParams,
    parse_conditions,
};
use glam::DVec2;

fn reference(rel: &str) -> String {
    std::fs::read_to_string(format!("{}/../reference-data/{rel}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

#[test]
fn the_thesis_profile_is_the_default_and_the_improved_one_differs_where_documented() {
    let t = Profile::Thesis.params();
    assert_eq!(t, ModelParams::default());
    assert_eq!(t.world, WorldParams::default());
    assert_eq!(t.dpmp, DpmpParams::default());
    assert_eq!(t.selection, SelectionParams::default());
    assert!(!t.selection.release_settling && !t.world.containment_latches && !t.selection.collinear_own_only);
    assert_eq!(t.dpmp.stop_margin, 1.0);
    let i = Profile::Improved.params();
    assert!(i.selection.release_settling && i.world.containment_latches && i.selection.collinear_own_only);
    assert!(i.selection.yield_shared_target);
    assert_eq!(i.dpmp.stop_margin, 1.5);
    assert_eq!((i.profile, t.profile), (Profile::Improved, Profile::Thesis));
    assert_eq!("Improved".parse::<Profile>().unwrap(), Profile::Improved);
    assert!("fast".parse::<Profile>().unwrap_err().to_string().contains("expected thesis or improved"));
}

#[test]
fn overrides_are_checked_and_a_refused_one_changes_nothing() {
    let mut m = ModelParams::default();
    m.set_str("dpmp.k_g", "10").unwrap();
    m.set_str("selection.release_settling", "true").unwrap();
    assert_eq!(m.dpmp.k_g, 10.0);
    assert!(m.selection.release_settling);
    let before = m.clone();
    for (k, v, want) in [
        ("dpmp.kg", "1", "unknown parameter `kg` in `dpmp`"),
        ("physics.dt", "1", "the group must be world, dpmp or selection"),
        ("k_g", "1", "expected GROUP.NAME"),
        ("dpmp.k_g", "fast", "is not a number or true/false"),
        ("dpmp.k_g", "true", "is not a finite number"),
        ("selection.release_settling", "2", "is not true or false"),
        ("dpmp.k_g", "inf", "is not a number"),
    ] {
        let e = m.set_str(k, v).unwrap_err().to_string();
        assert!(e.contains(want), "{k}={v}: {e}");
        assert_eq!(m, before, "{k}={v} changed something");
    }
    // The same key twice: the last value, listed once.
    m.set_str("dpmp.k_g", "12").unwrap();
    assert_eq!(m.overrides.iter().filter(|(k, _)| k == "dpmp.k_g").count(), 1);
    assert_eq!(m.dpmp.k_g, 12.0);
}

#[test]
fn file_columns_win_over_the_profile_and_overrides_win_over_file_columns() {
    let text = reference("conditions/iniExperimentC-HumanAA-HumanPlayer1.csv");
    let set = parse_conditions("p1.csv", &text, &WorldParams::default()).unwrap();
    let mut row = set.trials[0].dpmp.clone().unwrap();
    row.k_g = 33.0; // as if the file said so
    let mut m = Profile::Improved.params();
    let d = m.dpmp_for(Some(&row));
    assert_eq!(d.k_g, 33.0, "the row's column");
    assert_eq!(d.stop_margin, 1.5, "rules the files do not carry follow the profile");
    m.set_str("dpmp.k_g", "10").unwrap();
    m.set_str("dpmp.c6_cz", "0.3").unwrap();
    let d = m.dpmp_for(Some(&row));
    assert_eq!((d.k_g, d.c6_cz), (10.0, 0.3), "explicit overrides win");
    assert_eq!(m.dpmp_for(None).k_g, 10.0);
}

#[test]
fn the_unity_columns_land_where_the_unity_code_used_them() {
    // HumanAA files: CZ coupling (k_czone, c6, c7) = (176.4, 0.64, 0.15) = eq. 4.6's k_o, c5, c6.
    let text = reference("conditions/iniExperimentC-HumanAA-HumanPlayer1.csv");
    let d = parse_conditions("p1.csv", &text, &WorldParams::default()).unwrap().trials[0].dpmp.clone().unwrap();
    assert_eq!((d.k_cz, d.c5_cz, d.c6_cz), (176.4, 0.64, 0.15));
    assert_eq!((d.k_o, d.c5, d.c6), (176.4, 0.64, 0.15));
    assert_eq!((d.k_t, d.c3, d.c4, d.k_g, d.offset, d.b), (176.4, 1.25, 0.05, 43.4, 8.5, 3.5));
    // The original simulator's file A: its own CZ coupling (50, 1.25, 0.05), obstacles (198, 0.2, 0.05).
    let text = reference("sim-parameters/iniSimExperimentA.csv");
    let set = parse_conditions("iniSimExperimentA.csv", &text, &WorldParams::default()).unwrap();
    assert_eq!(set.trials.len(), 20);
    let t = &set.trials[0];
    assert_eq!(t.herders.len(), 1);
    assert!(!t.herders[0].player, "h1 is an artificial herder slot");
    assert!((t.herders[0].pos - DVec2::new(7.427021387, 13.58599213)).length() < 1e-9);
    assert!((t.herders[0].heading.to_degrees() - 165.1071677).abs() < 1e-6);
    let d = t.dpmp.clone().unwrap();
    assert_eq!((d.k_cz, d.c5_cz, d.c6_cz), (50.0, 1.25, 0.05));
    assert_eq!((d.k_o, d.c5, d.c6), (198.0, 0.2, 0.05));
    assert_eq!((d.k_g, d.c2, d.k_t), (43.3789, 0.3911, 176.3562));
    let text = reference("sim-parameters/iniSimExperimentB.csv");
    let set = parse_conditions("iniSimExperimentB.csv", &text, &WorldParams::default()).unwrap();
    assert_eq!((set.trials.len(), set.trials[0].targets.len()), (24, 3));
}

#[test]
fn the_cz_coupling_is_its_own_term() {
    // A herder heading straight at the CZ centre with no other obstacle: only psi_C acts.
    let w = WorldParams::default();
    let pos = DVec2::new(0.0, -20.0);
    let far_ta = DVec2::new(50.0, 40.0);
    let mut p = DpmpParams::default();
    let phi = 0.1; // slightly right of the centre's bearing (0)
    let base = corral_sim::dpmp::heading_terms(pos, phi, 0.0, far_ta, std::iter::empty(), &p, &w).obstacles;
    p.k_o = 0.0; // the obstacle gain does not touch the CZ term
    assert_eq!(corral_sim::dpmp::heading_terms(pos, phi, 0.0, far_ta, std::iter::empty(), &p, &w).obstacles, base);
    p.k_cz = 0.0;
    assert_eq!(corral_sim::dpmp::heading_terms(pos, phi, 0.0, far_ta, std::iter::empty(), &p, &w).obstacles, 0.0);
    assert!(base > 0.0, "the CZ repels the heading away from it: {base}");
}

fn one_ta_world(m: &ModelParams, ta: DVec2) -> World {
    // A human herder far away who never moves: only the TA's own dynamics act. A second
    // TA far out keeps the trial going.
    let herders = vec![HerderSetup { pos: DVec2::new(50.0, 40.0), heading: 0.0, controller: Controller::Human }];
    let targets = vec![ta, DVec2::new(-40.0, -30.0)];
    World::new(TrialSetup { herders, targets, time_limit_s: 60.0, seed: 0 }, m.world.clone())
}

#[test]
fn containment_is_judged_every_tick_in_the_thesis_and_latches_in_the_improved_profile() {
    for (profile, latches) in [(Profile::Thesis, false), (Profile::Improved, true)] {
        let m = profile.params();
        let mut w = one_ta_world(&m, DVec2::new(1.0, 0.0));
        w.step();
        assert!(w.targets()[0].contained, "{profile}: a TA at rest inside the CZ is contained");
        // Something pushes it: 1 m/s inside the CZ.
        w.place_target(0, DVec2::new(1.0, 0.0), DVec2::new(0.0, 1.0));
        w.step();
        assert_eq!(w.targets()[0].contained, latches, "{profile}");
        let contained_events = |w: &mut World| w.drain_events().filter(|e| matches!(e.event, Event::Contained { .. })).count();
        assert_eq!(contained_events(&mut w), 1, "{profile}: one Contained event per stay in the CZ");
        // Out of the CZ: an escape in both.
        w.place_target(0, DVec2::new(5.0, 0.0), DVec2::new(2.0, 0.0));
        w.step();
        assert!(!w.targets()[0].contained);
        assert!(w.drain_events().any(|e| matches!(e.event, Event::Escaped { target: 0 })), "{profile}: escaped");
    }
}

#[test]
fn the_mean_trajectory_start_is_its_first_point_and_tangent() {
    let text = reference("mean-human-trajectories/MEAN_HUMAN_Trial_ID_06.csv");
    let pts = parse_mean_trajectory("m06.csv", &text).unwrap();
    assert_eq!(pts.len(), 1000);
    let (start, heading) = trajectory_start(&pts, 1.0).unwrap();
    assert!((start - DVec2::new(42.60707, -22.93904)).length() < 1e-4);
    let ahead = pts.iter().find(|p| (**p - start).length() >= 1.0).unwrap();
    let dir = DVec2::new(heading.sin(), heading.cos());
    assert!((dir - (*ahead - start).normalize()).length() < 1e-9);
    assert!(trajectory_start(&[DVec2::ZERO, DVec2::new(0.1, 0.0)], 1.0).is_none());
    let e = parse_mean_trajectory("bad.csv", ",P1xpos,P1zpos\n0,1,x\n").unwrap_err().to_string();
    assert!(e.contains("bad.csv:2:3") && e.contains("`x`"), "{e}");
    assert!(parse_mean_trajectory("bad.csv", "a,b\n1,2\n").unwrap_err().to_string().contains("missing column `P1xpos`"));
}
