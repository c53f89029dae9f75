//! The condition-file loader: every shipped file loads; broken files get located errors.

use corral_sim::conditions::{ConditionErrorKind, parse_ta_conditions};
use corral_sim::{ConditionError, DpmpParams, WorldParams, parse_conditions};

fn load(name: &str) -> corral_sim::ConditionSet {
    let path = format!("{}/../reference-data/conditions/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    parse_conditions(name, &text, &WorldParams::default()).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn shipped_files_load() {
    let a = load("iniExperimentA.csv");
    assert_eq!(a.trials.len(), 20);
    assert!(a.trials.iter().all(|t| t.herders.len() == 1 && t.targets.len() == 1 && t.dpmp.is_none()));
    let t1 = a.trial(1).unwrap();
    assert!((t1.herders[0].pos.x - 7.427021386758014).abs() < 1e-12);
    assert!((t1.herders[0].pos.y - 13.585992129053949).abs() < 1e-12, "Unity z -> plane y");
    assert!((t1.herders[0].heading - 165.10716773804103f64.to_radians()).abs() < 1e-12);
    assert_eq!(t1.trial_length_s, 60.0);
    assert_eq!(t1.line, 2);

    let b = load("iniExperimentB.csv");
    assert_eq!(b.trials.len(), 24);
    assert!(b.trials.iter().all(|t| t.targets.len() == 3));

    let c = load("iniExperimentC.csv");
    assert_eq!(c.trials.len(), 24);
    assert!(c.trials.iter().all(|t| t.herders.len() == 2 && (3..=5).contains(&t.targets.len())));
    let ta = parse_ta_conditions(
        "trialTAConditions.csv",
        &std::fs::read_to_string(format!("{}/../reference-data/conditions/trialTAConditions.csv", env!("CARGO_MANIFEST_DIR")))
            .unwrap(),
    )
    .unwrap();
    for (id, n) in ta {
        assert_eq!(c.trial(id).unwrap().targets.len(), n, "trial {id}");
    }
}

#[test]
fn human_aa_files_have_the_aa_slot_and_its_parameters() {
    for (name, human_slot) in [("iniExperimentC-HumanAA-HumanPlayer1.csv", 1), ("iniExperimentC-HumanAA-HumanPlayer2.csv", 2)] {
        let set = load(name);
        let c = load("iniExperimentC.csv");
        assert_eq!(set.trials.len(), 24);
        for t in &set.trials {
            assert_eq!(t.herders.len(), 2);
            let human = t.herders.iter().find(|h| h.player).unwrap();
            let aa = t.herders.iter().find(|h| !h.player).unwrap();
            assert_eq!(human.slot, 1, "{name}: the player columns are p1");
            assert_eq!(aa.slot, 2);
            // Same trials as iniExperimentC, with the player positions swapped in Player2.
            let orig = c.trial(t.trial_id).unwrap();
            let orig_human = &orig.herders[human_slot - 1];
            assert!((human.pos - orig_human.pos).length() < 1e-6, "{name} trial {}", t.trial_id);
            assert_eq!(t.targets.len(), orig.targets.len());
            // Compact rows (3 or 4 targets) are read positionally: the values are the SPEC's.
            let d = t.dpmp.as_ref().unwrap_or_else(|| panic!("{name} trial {} has no DPMP block", t.trial_id));
            assert_eq!(*d, DpmpParams::default(), "{name} trial {}", t.trial_id);
        }
    }
}

const GOOD: &str =
    "trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z,t2_x,t2_z
1,NA,60,1,0,2,0,10,10,0,20,-10,-30,5
";

fn err(text: &str) -> ConditionError {
    parse_conditions("bad.csv", text, &WorldParams::default()).unwrap_err()
}

#[test]
fn good_minimal_file() {
    let s = parse_conditions("good.csv", GOOD, &WorldParams::default()).unwrap();
    assert_eq!(s.trials[0].targets.len(), 2);
}

#[test]
fn missing_column() {
    let e = err(&GOOD.replace("p1_z", "p1_y"));
    assert_eq!(e.kind, ConditionErrorKind::MissingColumn("p1_z".into()));
    assert_eq!(e.to_string(), "bad.csv:1: missing column `p1_z`");
}

#[test]
fn not_a_number() {
    let e = err(&GOOD.replace("20,-10", "20,abc"));
    assert_eq!((e.line, e.column, e.column_name.as_deref()), (2, Some(12), Some("t1_z")));
    assert_eq!(e.to_string(), "bad.csv:2:12 (column `t1_z`): `abc` in `t1_z` is not a number");
    let e = err(&GOOD.replace("1,NA,60,1,0,2", "1,NA,60,1,0,two"));
    assert!(e.to_string().contains("`two` in `num_targets` is not a whole number"), "{e}");
}

#[test]
fn missing_value() {
    let e = err(&GOOD.replace(",-30,5\n", ",-30\n"));
    assert_eq!(e.kind, ConditionErrorKind::MissingValue("t2_z".into()));
    assert_eq!((e.line, e.column), (2, Some(14)));
}

#[test]
fn target_inside_cz() {
    let e = err(&GOOD.replace("-30,5", "1.5,-2"));
    assert!(matches!(e.kind, ConditionErrorKind::TargetInsideCz { target: 2, .. }), "{e}");
    assert!(
        e.to_string().starts_with("bad.csv:2:13 (column `t2_x`): target 2 starts at (1.50, -2.00), inside the containment zone"),
        "{e}"
    );
}

#[test]
fn outside_field() {
    let e = err(&GOOD.replace("1,0,2,0,10,10", "1,0,2,0,10,50"));
    assert!(e.to_string().contains("herder p1 starts at (10.00, 50.00), outside the field"), "{e}");
    let e = err(&GOOD.replace("20,-10", "61,-10"));
    assert!(e.to_string().contains("(column `t1_x`): target t1 starts at (61.00, -10.00), outside the field"), "{e}");
}

#[test]
fn more_targets_than_slots() {
    let e = err(&GOOD.replace("1,NA,60,1,0,2", "1,NA,60,1,0,3"));
    assert_eq!(e.kind, ConditionErrorKind::TooMany { what: "targets", count: 3, slots: 2 });
    assert_eq!(e.to_string(), "bad.csv:2:6 (column `num_targets`): 3 targets but the header has slots for 2");
    let e = err(&GOOD.replace("1,NA,60,1,0,2", "1,NA,60,2,0,2"));
    assert!(e.to_string().contains("2 players but the header has slots for 1"), "{e}");
}

#[test]
fn errors_name_the_right_line() {
    let text = format!("{GOOD}2,NA,60,1,0,2,0,10,10,0,20,-10,-30,5\n3,NA,60,1,0,2,0,10,10,0,20,-10,x,5\n");
    assert_eq!(err(&text).line, 4);
}

#[test]
fn empty_and_nonsense() {
    assert_eq!(err(GOOD.lines().next().unwrap()).kind, ConditionErrorKind::Empty);
    assert!(err(&GOOD.replace(",60,", ",-5,")).to_string().contains("trial_length must be positive"));
    assert!(err(&GOOD.replace("1,NA,60,1,0,2", "1,NA,60,0,0,2")).to_string().contains("at least one herder"));
}
