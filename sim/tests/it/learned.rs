//! The learned co-herders (SPEC §6): the shipped ONNX models load, play the thesis'
//! iniExperimentC as their cards say, and broken models are refused with clear errors.

use corral_sim::card::{ModelCard, card_path};
use corral_sim::headless::{artificial_world, run_trial};
use corral_sim::onnx::{ModelError, OnnxModel, OnnxSelector};
use corral_sim::{Event, Heuristic, Outcome, PolicyKind, Profile, TargetSelector, parse_conditions};
use std::path::Path;
use std::sync::Arc;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn read(rel: &str) -> (Vec<u8>, String) {
    let path = format!("{ROOT}/{rel}");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let card = std::fs::read_to_string(card_path(&path)).unwrap_or_else(|e| panic!("card of {path}: {e}"));
    (bytes, card)
}

fn model(rel: &str) -> Arc<OnnxModel> {
    let (bytes, card) = read(rel);
    OnnxModel::load(&bytes, &card).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// A selector per slot: `None` = SCA, `Some(m)` = the model. Under the profile the
/// shipped models were trained and evaluated with (their cards say `improved`).
fn run_c(slots: &[Option<&Arc<OnnxModel>>]) -> Vec<(bool, f64)> {
    let model = Profile::Improved.params();
    let world = model.world.clone();
    let text = std::fs::read_to_string(format!("{ROOT}/reference-data/conditions/iniExperimentC.csv")).unwrap();
    let set = parse_conditions("iniExperimentC.csv", &text, &world).unwrap();
    let sel = model.selection.clone();
    set.trials
        .iter()
        .map(|cond| {
            let selectors: Vec<Box<dyn TargetSelector>> = slots
                .iter()
                .map(|m| match m {
                    Some(m) => Box::new(OnnxSelector::new((*m).clone(), world.half_width).unwrap()) as Box<dyn TargetSelector>,
                    None => Box::new(Heuristic::new(PolicyKind::Sca, &sel)),
                })
                .collect();
            let w = artificial_world(cond, selectors, &model, 300.0, 0);
            let s = run_trial(cond.trial_id, w, |_| {});
            (s.outcome == Outcome::Contained, s.duration_s)
        })
        .collect()
}

fn success(runs: &[(bool, f64)]) -> f64 {
    runs.iter().filter(|r| r.0).count() as f64 / runs.len() as f64
}

fn median_completion(runs: &[(bool, f64)]) -> f64 {
    let mut d: Vec<f64> = runs.iter().map(|r| if r.0 { r.1 } else { 300.0 }).collect();
    d.sort_by(f64::total_cmp);
    let n = d.len();
    if n % 2 == 1 { d[n / 2] } else { (d[n / 2 - 1] + d[n / 2]) / 2.0 }
}

#[test]
fn hs_drl_beside_sca_contains_every_ta_in_90_percent_of_experiment_c() {
    let hs = model("models/hs-drl.onnx");
    let mut runs = run_c(&[Some(&hs), None]);
    runs.extend(run_c(&[None, Some(&hs)]));
    let rate = success(&runs);
    eprintln!("HS-DRL + SCA on iniExperimentC: success {rate:.3}, median {:.2} s", median_completion(&runs));
    assert!(rate >= 0.9, "HS-DRL beside SCA contained every TA in {rate:.3} of the trials (goal 0.9)");
}

/// The cards' evaluation numbers are what this simulator gives (python/corral/evaluate.py
/// wrote them through the same Rust path): a model that regressed (or a simulator change
/// that moved it) fails here until it is re-evaluated.
#[test]
fn both_shipped_models_score_what_their_cards_say() {
    for name in ["hs-drl", "sp-drl"] {
        let m = model(&format!("models/{name}.onnx"));
        let eval = &m.card().evaluation;
        let mut with_sca = run_c(&[Some(&m), None]);
        with_sca.extend(run_c(&[None, Some(&m)]));
        let with_self = run_c(&[Some(&m), Some(&m)]);
        for (key, runs) in [("partner_sca", &with_sca), ("partner_self", &with_self)] {
            let card_rate = eval[key]["success_rate"].as_f64().unwrap_or_else(|| panic!("{name}: card lacks {key}"));
            let card_median = eval[key]["median_completion_s"].as_f64().unwrap();
            eprintln!("{name} {key}: success {:.4} median {:.2} s", success(runs), median_completion(runs));
            assert!((success(runs) - card_rate).abs() < 1e-3, "{name} {key}: card says {card_rate}, got {}", success(runs));
            assert!((median_completion(runs) - card_median).abs() < 0.02, "{name} {key}: card says {card_median} s");
        }
        assert_eq!(m.card().name, name);
        assert_eq!(m.card().observation.dim, m.obs_dim(), "{name}: the card's layout is the network's");
    }
}

fn refused(bytes: &[u8], card: &str) -> ModelError {
    match OnnxModel::load(bytes, card) {
        Ok(_) => panic!("a broken model was accepted"),
        Err(e) => e,
    }
}

#[test]
fn broken_models_and_cards_are_refused_with_what_to_fix() {
    let (bytes, card_json) = read("models/hs-drl.onnx");
    let card: ModelCard = serde_json::from_str(&card_json).unwrap();

    let mut other = card.clone();
    other.sha256 = "0".repeat(64);
    let e = refused(&bytes, &serde_json::to_string(&other).unwrap());
    assert!(matches!(e, ModelError::Hash { .. }) && e.to_string().contains("another model"), "{e}");

    let mut layout = card.clone();
    layout.observation.version = "corral-obs-v0".into();
    let e = refused(&bytes, &serde_json::to_string(&layout).unwrap());
    assert!(matches!(e, ModelError::Layout(_)) && e.to_string().contains("corral-obs-v0"), "{e}");

    let e = refused(&bytes, "{ not json");
    assert!(matches!(e, ModelError::Card(_)), "{e}");

    let garbage = b"this is not an onnx file".to_vec();
    let mut c = card.clone();
    c.sha256 = sha256_hex(&garbage);
    let e = refused(&garbage, &serde_json::to_string(&c).unwrap());
    assert!(matches!(e, ModelError::Onnx(_)), "{e}");

    let (b, c) = read("sim/tests/fixtures/wrong-input.onnx");
    let e = refused(&b, &c);
    assert!(matches!(e, ModelError::Shape(_)) && e.to_string().contains("45"), "{e}");
    let (b, c) = read("sim/tests/fixtures/wrong-output.onnx");
    let e = refused(&b, &c);
    assert!(matches!(e, ModelError::Shape(_)) && e.to_string().contains("logits"), "{e}");

    // Trained on another field size: refused when the selector is made.
    let m = model("models/hs-drl.onnx");
    assert!(OnnxSelector::new(m, 30.0).is_err());
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}

/// A model that fails mid-trial (NaN logits whenever its herder is left of the CZ) keeps
/// its last decision, the world reports the failure, and the trial goes on.
#[test]
fn a_failing_model_keeps_its_last_decision_and_the_tick_goes_on() {
    let (b, c) = read("sim/tests/fixtures/nan-logits.onnx");
    let m = OnnxModel::load(&b, &c).unwrap();
    let model = Profile::Thesis.params();
    let world = model.world.clone();
    let text = std::fs::read_to_string(format!("{ROOT}/reference-data/conditions/iniExperimentC.csv")).unwrap();
    let set = parse_conditions("iniExperimentC.csv", &text, &world).unwrap();
    let sel = model.selection.clone();
    // A row where slot 0 starts left of the CZ (x < 0): its every decision fails.
    let cond = set.trials.iter().find(|c| c.herders[0].pos.x < 0.0).expect("a row with slot 0 at x < 0");
    let selectors: Vec<Box<dyn TargetSelector>> =
        vec![Box::new(OnnxSelector::new(m, world.half_width).unwrap()), Box::new(Heuristic::new(PolicyKind::Sca, &sel))];
    let mut w = artificial_world(cond, selectors, &model, 20.0, 0);
    for _ in 0..100 {
        w.step();
    }
    let failures: Vec<_> = w.drain_selector_errors().collect();
    assert!(failures.len() >= 7, "8 decisions in 2 s, all failing: {failures:?}");
    assert!(failures.iter().all(|(_, h, m)| *h == 0 && m.contains("non-finite")), "{failures:?}");
    let events: Vec<_> = w.drain_events().collect();
    assert!(events.iter().any(|e| e.event == Event::SelectorFailed { herder: 0 }));
    assert_eq!(w.current_target(0), None, "kept its last decision (none)");
    assert_eq!(w.tick(), 100, "the tick went on");
    assert!(Path::new(ROOT).exists());
}

/// The shipped models are the `corral-obs-v2` ones (issue 16) and hold what replaced the
/// v1 models: HS-DRL beside SCA 48/48 and SP-DRL beside itself 24/24, each with a median
/// under the v1 model's (61.90 s and 69.82 s on this simulator); HS-DRL beside SCA also
/// under an SCA pair's and under the network distilled from 32 students that it replaced
/// (the ensemble of six on-policy fine-tunes: 57.28 s with the 2 s keep-or-switch check,
/// 56.86 s with the 1 s check its card now names; that network 57.70 s, the
/// regret-distilled one before it 58.91 s; SCA + SCA 59.62 s) and within the 57 s;
/// SP-DRL beside itself within the 60 s (57.88 s, the 2 s check).
#[test]
fn the_shipped_models_are_v2_and_beat_the_v1_models_they_replaced() {
    let hs = model("models/hs-drl.onnx");
    let sp = model("models/sp-drl.onnx");
    for m in [&hs, &sp] {
        assert_eq!(m.layout(), corral_sim::onnx::Layout::V2, "{}", m.card().name);
    }
    assert_eq!((hs.decision_period_s(), sp.decision_period_s()), (Some(1.0), Some(2.0)), "the periods the cards name");
    let mut with_sca = run_c(&[Some(&hs), None]);
    with_sca.extend(run_c(&[None, Some(&hs)]));
    let sp_self = run_c(&[Some(&sp), Some(&sp)]);
    eprintln!(
        "hs-drl + SCA: {:.3}, median {:.2} s; sp-drl + sp-drl: {:.3}, median {:.2} s",
        success(&with_sca),
        median_completion(&with_sca),
        success(&sp_self),
        median_completion(&sp_self)
    );
    let sca_pair = run_c(&[None, None]);
    assert_eq!(success(&with_sca), 1.0);
    assert!(median_completion(&with_sca) < 61.90);
    assert!(
        median_completion(&with_sca) < median_completion(&sca_pair),
        "HS-DRL + SCA {:.2} s, SCA + SCA {:.2} s",
        median_completion(&with_sca),
        median_completion(&sca_pair)
    );
    assert!(
        median_completion(&with_sca) < 57.70,
        "HS-DRL + SCA {:.2} s: no better than the distilled network it replaced",
        median_completion(&with_sca)
    );
    assert!(median_completion(&with_sca) <= 57.0, "HS-DRL + SCA {:.2} s (issue 16: at most 57 s)", median_completion(&with_sca));
    assert_eq!(success(&sp_self), 1.0);
    assert!(median_completion(&sp_self) < 69.82);
    assert!(median_completion(&sp_self) <= 60.0, "SP-DRL + SP-DRL {:.2} s (issue 16: at most 60 s)", median_completion(&sp_self));
}
