//! `corral-obs-v2` models (issue 16): a v2 model decides in a world (the server's path,
//! `OnnxSelector` at the 0.25 s decision clock) exactly as it decided in the training
//! environment (`event_env`, decisions at events), and v1 models still load beside it.

use corral_sim::card::card_path;
use corral_sim::env::{EnvConfig, Mode};
use corral_sim::event_env::{EventEnv, TimeReward};
use corral_sim::headless::{artificial_world, run_trial};
use corral_sim::onnx::{Layout, ModelError, OnnxModel, OnnxSelector};
use corral_sim::{Heuristic, PolicyKind, Profile, RewardParams, TargetSelector, parse_conditions};
use std::sync::Arc;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn model(rel: &str) -> Arc<OnnxModel> {
    let path = format!("{ROOT}/{rel}");
    let bytes = std::fs::read(&path).unwrap();
    let card = std::fs::read_to_string(card_path(&path)).unwrap();
    OnnxModel::load(&bytes, &card).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn config(mode: Mode, seed: u64) -> EnvConfig {
    let m = Profile::Improved.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let set = parse_conditions("iniExperimentC.csv", text, &m.world).unwrap();
    EnvConfig {
        mode,
        conditions: set.trials,
        time_limit_s: 300.0,
        seed,
        world: m.world,
        dpmp: m.dpmp,
        selection: m.selection,
        reward: RewardParams::default(),
    }
}

/// Plays world 0's first episode in the env with the model's actions; returns the
/// episode (duration, decisions) and how it was set up.
fn play_env(m: &Arc<OnnxModel>, mode: Mode, seed: u64) -> (f64, u64, bool, (usize, u64, Vec<usize>)) {
    let period = m.decision_period_s().unwrap();
    let mut env = EventEnv::with_period(config(mode, seed), TimeReward::default(), 1, period).unwrap();
    let setup = env.episode_setup(0);
    let (mut obs, mut masks, mut deciding) = env.observe_all();
    loop {
        let actions: Vec<usize> =
            obs.iter().zip(&masks).zip(&deciding).map(|((o, k), &d)| if d { m.act(o, k).unwrap() } else { 0 }).collect();
        let out = env.step(&actions).unwrap();
        if let Some(e) = out.episodes.first() {
            return (e.duration_s, e.steps, e.contained, setup);
        }
        (obs, masks, deciding) = (out.obs, out.masks, out.deciding);
    }
}

/// The v2 fixture with `decision_period_s` set to `period` in its card.
fn with_period(period: serde_json::Value) -> Result<Arc<OnnxModel>, ModelError> {
    let path = format!("{ROOT}/sim/tests/fixtures/v2-policy.onnx");
    let bytes = std::fs::read(&path).unwrap();
    let mut card: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(card_path(&path)).unwrap()).unwrap();
    card["observation"]["decision_period_s"] = period;
    OnnxModel::load(&bytes, &card.to_string())
}

#[test]
fn a_v2_model_decides_in_a_world_as_in_training() {
    let m = model("sim/tests/fixtures/v2-policy.onnx");
    assert_eq!(m.layout(), Layout::V2);
    assert_eq!(m.obs_dim(), 88);
    // A card without the setting: the 2 s check it was trained with.
    assert_eq!(m.decision_period_s(), Some(2.0));
    agrees_with_training(&m);
}

/// A card's `decision_period_s` is the period the world checks at, and the training env
/// run with the same period agrees with it trial for trial; a shorter period asks the
/// model more often.
#[test]
fn a_v2_model_with_a_1_s_check_decides_in_a_world_as_in_a_1_s_training_env() {
    let m1 = with_period(serde_json::json!(1.0)).unwrap();
    assert_eq!(m1.decision_period_s(), Some(1.0));
    agrees_with_training(&m1);
    let m2 = model("sim/tests/fixtures/v2-policy.onnx");
    let hs = Mode::HumanSensitive { partner: PolicyKind::Sca };
    let decisions = |m: &Arc<OnnxModel>| (0..6).map(|seed| play_env(m, hs, seed).1).sum::<u64>();
    let (d1, d2) = (decisions(&m1), decisions(&m2));
    // Were the card's period ignored, both would play the very same episodes (d1 == d2);
    // events other than the check (no target, escapes) make it less than twice.
    assert!(d1 as f64 > 1.15 * d2 as f64, "decisions with a 1 s check {d1}, with 2 s {d2}");
}

#[test]
fn a_card_with_an_unusable_decision_period_is_refused() {
    for bad in [
        serde_json::json!(0.1),
        serde_json::json!(0.0),
        serde_json::json!(-1.0),
        serde_json::json!(31.0),
        serde_json::json!(1e300),
    ] {
        match with_period(bad.clone()) {
            Err(e @ ModelError::Card(_)) => {
                let msg = e.to_string();
                assert!(msg.contains("decision_period_s") && msg.contains("0.25 to 30 s"), "{bad}: {msg}");
            }
            Err(e) => panic!("{bad}: wrong refusal: {e}"),
            Ok(_) => panic!("{bad}: accepted"),
        }
    }
    let e = with_period(serde_json::json!("1 s")).err().expect("a string period is refused");
    assert!(matches!(e, ModelError::Card(_)), "{e}");
    for ok in [0.25, 1.0, 30.0] {
        assert_eq!(with_period(serde_json::json!(ok)).unwrap().decision_period_s(), Some(ok));
    }
    // A v1 model decides at every tick: a period in its card is refused, not ignored.
    let path = format!("{ROOT}/sim/tests/fixtures/hs-drl-v1.onnx");
    let bytes = std::fs::read(&path).unwrap();
    let mut card: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(card_path(&path)).unwrap()).unwrap();
    card["observation"]["decision_period_s"] = serde_json::json!(1.0);
    let e = OnnxModel::load(&bytes, &card.to_string()).err().expect("refused");
    assert!(matches!(e, ModelError::Card(_)) && e.to_string().contains("corral-obs-v2 only"), "{e}");
    // The training env bounds its period the same way.
    let e = EventEnv::with_period(config(Mode::SelfPlay, 0), TimeReward::default(), 1, 0.1).err().expect("refused");
    assert!(e.to_string().contains("0.25 to 30 s"), "{e}");
}

fn agrees_with_training(m: &Arc<OnnxModel>) {
    let m = m.clone();
    // The model's own decisions: the training env has no progress watchdog, so it is off
    // here (where it fires, SCA decides and the two part ways by design).
    let mut model_params = Profile::Improved.params();
    model_params.selection.watchdog_s = 0.0;
    let cfg = config(Mode::SelfPlay, 0);
    let mut compared = 0;
    for seed in 0..12 {
        for mode in [Mode::HumanSensitive { partner: PolicyKind::Sca }, Mode::SelfPlay] {
            let (duration, _, contained, (row, world_seed, learned)) = play_env(&m, mode, seed);
            let cond = &cfg.conditions[row];
            let selectors: Vec<Box<dyn TargetSelector>> = (0..2)
                .map(|h| {
                    if learned.contains(&h) {
                        Box::new(OnnxSelector::with_dt(m.clone(), model_params.world.half_width, model_params.world.dt).unwrap())
                            as Box<dyn TargetSelector>
                    } else {
                        Box::new(Heuristic::new(PolicyKind::Sca, &model_params.selection))
                    }
                })
                .collect();
            let s = run_trial(cond.trial_id, artificial_world(cond, selectors, &model_params, 300.0, world_seed), |_| {});
            assert_eq!(
                (s.duration_s, s.outcome == corral_sim::Outcome::Contained),
                (duration, contained),
                "seed {seed} {mode:?}: the world and the training env disagree"
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 24);
}

#[test]
fn v1_models_still_load_and_unknown_layouts_are_refused() {
    // The v1 HS-DRL shipped before issue 16 (kept as a fixture): it loads and plays as
    // its card says, deciding every 0.25 s.
    let v1 = model("sim/tests/fixtures/hs-drl-v1.onnx");
    assert_eq!(v1.layout(), Layout::V1);
    assert_eq!(v1.obs_dim(), 45);
    let p = Profile::Improved.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let set = parse_conditions("iniExperimentC.csv", text, &p.world).unwrap();
    let mut d: Vec<f64> = set
        .trials
        .iter()
        .flat_map(|c| {
            [0, 1].map(|slot| {
                let sel: Vec<Box<dyn TargetSelector>> = (0..2)
                    .map(|h| {
                        if h == slot {
                            Box::new(OnnxSelector::new(v1.clone(), p.world.half_width).unwrap()) as Box<dyn TargetSelector>
                        } else {
                            Box::new(Heuristic::new(PolicyKind::Sca, &p.selection))
                        }
                    })
                    .collect();
                run_trial(c.trial_id, artificial_world(c, sel, &p, 300.0, 0), |_| {}).duration_s
            })
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let median = (d[23] + d[24]) / 2.0;
    let card_median = v1.card().evaluation["partner_sca"]["median_completion_s"].as_f64().unwrap();
    assert!((median - card_median).abs() < 0.02, "v1 hs-drl beside SCA: median {median:.2} s, its card {card_median}");
    let path = format!("{ROOT}/sim/tests/fixtures/v2-policy.onnx");
    let bytes = std::fs::read(&path).unwrap();
    let card = std::fs::read_to_string(card_path(&path)).unwrap();
    let bad = card.replace("corral-obs-v2", "corral-obs-v9");
    match OnnxModel::load(&bytes, &bad) {
        Err(e @ ModelError::Layout(_)) => {
            let msg = e.to_string();
            assert!(msg.contains("corral-obs-v9") && msg.contains("corral-obs-v1") && msg.contains("corral-obs-v2"), "{msg}");
        }
        Err(e) => panic!("wrong refusal: {e}"),
        Ok(_) => panic!("an unknown layout was accepted"),
    }
    // A v2 card on a v1 network: the shapes do not fit.
    let v1_path = format!("{ROOT}/sim/tests/fixtures/hs-drl-v1.onnx");
    let v1_bytes = std::fs::read(&v1_path).unwrap();
    let mut c: serde_json::Value = serde_json::from_str(&card).unwrap();
    c["sha256"] = serde_json::Value::String(hex::encode(<sha2::Sha256 as sha2::Digest>::digest(&v1_bytes)));
    let e = OnnxModel::load(&v1_bytes, &c.to_string()).err().expect("refused");
    assert!(matches!(e, ModelError::Shape(_)) && e.to_string().contains("88"), "{e}");
}

/// Times every `choose` of a selector (µs), keeping those that did work: for a v2 model
/// the events, for `plan` the plans; for a v1 model every decision tick.
struct Timed {
    inner: Box<dyn TargetSelector>,
    times: Arc<std::sync::Mutex<Vec<f64>>>,
    clock: corral_sim::observation::v2::EventClock,
    only_events: bool,
}

impl TargetSelector for Timed {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn choose(&mut self, scene: &corral_sim::Scene, current: Option<usize>) -> Option<usize> {
        let event = self.clock.check(scene, current).is_some();
        let before = self.inner.inferences();
        let t = std::time::Instant::now();
        let c = self.inner.choose(scene, current);
        // A model counts an inference exactly at its events (what the server's timing reads).
        if let (Some(a), Some(b)) = (before, self.inner.inferences()) {
            assert_eq!(b - a, u64::from(event || !self.only_events), "inferences at tick {}", scene.tick);
        }
        if event || !self.only_events {
            self.times.lock().unwrap().push(t.elapsed().as_secs_f64() * 1e6);
        }
        c
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Decision time (p50/p99, µs) of the shipped models and of `plan` on iniExperimentC
/// beside SCA, printed for docs/training-history.md ("Decision time"); a model's decision
/// stays within what the server allows a model at load (2 ms p99).
#[test]
fn decision_times_of_the_shipped_models_and_plan() {
    let model_params = Profile::Improved.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let set = parse_conditions("iniExperimentC.csv", text, &model_params.world).unwrap();
    let hw = model_params.world.half_width;
    for name in ["hs-drl", "sp-drl", "plan"] {
        let times = Arc::new(std::sync::Mutex::new(Vec::new()));
        let m = (name != "plan").then(|| model(&format!("models/{name}.onnx")));
        let only_events = m.as_ref().is_none_or(|m| m.layout() == Layout::V2);
        for cond in set.trials.iter().take(12) {
            let inner: Box<dyn TargetSelector> = match &m {
                Some(m) => Box::new(OnnxSelector::new(m.clone(), hw).unwrap()),
                None => Box::new(corral_sim::plan::Planner::new(model_params.clone(), Default::default())),
            };
            let timed = Timed {
                inner,
                times: times.clone(),
                clock: corral_sim::observation::v2::EventClock::with_period(
                    model_params.world.dt,
                    m.as_ref().and_then(|m| m.decision_period_s()).unwrap_or(corral_sim::observation::v2::DECISION_PERIOD_S),
                ),
                only_events,
            };
            let sel: Vec<Box<dyn TargetSelector>> =
                vec![Box::new(timed), Box::new(Heuristic::new(PolicyKind::Sca, &model_params.selection))];
            run_trial(cond.trial_id, artificial_world(cond, sel, &model_params, 300.0, 0), |_| {});
        }
        let mut t = times.lock().unwrap().clone();
        let (p50, p99) = (percentile(&mut t, 0.5), percentile(&mut t, 0.99));
        eprintln!("{name}: {} timed decisions, p50 {p50:.1} µs, p99 {p99:.1} µs", t.len());
        if name != "plan" {
            assert!(p99 < 2000.0, "{name}: p99 {p99:.0} µs");
        }
    }
}

/// An inference leaves the thread's simulation code as fast as before: tract's kernels
/// leave the vector registers' upper halves dirty unless `OnnxModel` clears them, and
/// every later SSE instruction of the thread (and of the threads it starts) then runs
/// slower (in the server, `plan`'s rollouts beside learned-model rooms: 71 ms against
/// 3 ms). The fastest of five 200-tick runs of a world of two SCA herders, before and
/// after one inference on the same thread.
#[test]
fn an_inference_leaves_the_simulation_as_fast_as_before() {
    let m = model("models/hs-drl.onnx");
    let p = Profile::Thesis.params();
    let text = corral_sim::shipped::condition_text("iniExperimentC").unwrap().1;
    let set = parse_conditions("iniExperimentC.csv", text, &p.world).unwrap();
    let fastest = || {
        (0..5)
            .map(|_| {
                let sel: Vec<Box<dyn TargetSelector>> =
                    (0..2).map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &p.selection)) as Box<dyn TargetSelector>).collect();
                let mut w = artificial_world(&set.trials[0], sel, &p, 300.0, 0);
                let t = std::time::Instant::now();
                for _ in 0..200 {
                    w.step();
                }
                t.elapsed()
            })
            .min()
            .unwrap()
    };
    let before = fastest();
    let obs = vec![0.1f32; m.obs_dim()];
    m.act(&obs, &[true; corral_sim::observation::N_ACTIONS]).unwrap();
    let after = fastest();
    assert!(after < before * 2, "200 ticks took {before:?} before an inference and {after:?} after");
}
