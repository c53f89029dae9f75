//! AA policies as rooms, studies and `corral simulate` name them: a heuristic (`sca`,
//! `scd`, `sa`, `sd`, `dcz`), a shipped learned model (`onnx:hs-drl`, `onnx:sp-drl`,
//! embedded in the binary from `models/`), or any ONNX file (`onnx:PATH`, its card at
//! `PATH` with `.onnx` -> `.card.json`).
//!
//! Models are loaded once per file content (keyed by SHA-256) and shared by every room.
//! Loading checks the card and shapes (in `sim`) and then times the model here: a model
//! whose 99th-percentile decision (in the best of a few timing rounds: a busy machine
//! only adds time) takes longer than [`MAX_DECISION_US`] is refused, so a decision
//! inside the tick stays bounded (a decision falls every 12.5 ticks; the tick is 20 ms).

use corral_sim::card::card_path;
use corral_sim::observation::N_ACTIONS;
use corral_sim::onnx::{OnnxModel, OnnxSelector};
use corral_sim::{Heuristic, PolicyKind, SelectionParams, TargetSelector, WorldParams};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, LazyLock, Mutex};
use std::time::Instant;

/// Slowest acceptable decision (99th percentile at load), µs.
pub const MAX_DECISION_US: f64 = 2_000.0;

/// A loaded ONNX policy and where it came from.
pub struct LoadedModel {
    /// The path it was named by.
    pub path: String,
    /// SHA-256 of the file (provenance of every trial it plays).
    pub sha256: String,
    /// The network.
    pub model: Arc<OnnxModel>,
    /// Decision time at load: median and 99th percentile, µs.
    pub latency_us: (f64, f64),
}

/// An AA policy, resolved (a model is loaded and checked).
#[derive(Clone)]
pub enum Policy {
    /// One of the five heuristics.
    Heuristic(PolicyKind),
    /// A learned target selector.
    Onnx(Arc<LoadedModel>),
    /// The planning co-herder (`sim::plan`), run off the tick in rooms.
    Plan(corral_sim::plan::PlanParams),
}

/// The models shipped in `models/`, embedded: (name, model, card).
const SHIPPED: &[(&str, &[u8], &str)] = &[
    ("hs-drl", include_bytes!("../../../models/hs-drl.onnx"), include_str!("../../../models/hs-drl.card.json")),
    ("sp-drl", include_bytes!("../../../models/sp-drl.onnx"), include_str!("../../../models/sp-drl.card.json")),
];

/// Loads and times the shipped models (call from a blocking thread, at start-up): a
/// request that names one then costs a map lookup, never a load on an I/O thread.
pub fn preload_shipped() {
    for name in shipped() {
        if let Err(e) = Policy::resolve(&format!("onnx:{name}")) {
            tracing::warn!("shipped model {name}: {e}");
        }
    }
}

/// Names of the shipped models.
pub fn shipped() -> impl Iterator<Item = &'static str> {
    SHIPPED.iter().map(|s| s.0)
}

static MODELS: LazyLock<Mutex<HashMap<String, Arc<LoadedModel>>>> = LazyLock::new(Default::default);
/// Model files already loaded, by the path they were named by: a file is read once per
/// process (rooms and studies name it again and again; a changed file is picked up at
/// the next start, and every trial records the SHA-256 of what played).
static BY_PATH: LazyLock<Mutex<HashMap<String, Arc<LoadedModel>>>> = LazyLock::new(Default::default);

/// Reads a file named for a model: a regular file (not a device, FIFO or socket: opened
/// without blocking and checked), of at most `max` bytes.
fn read_bounded(path: &str, max: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(std::io::Error::other("not a regular file"));
    }
    if meta.len() > max {
        return Err(std::io::Error::other(format!("{} bytes, over the limit of {max}", meta.len())));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max {
        return Err(std::io::Error::other(format!("over the limit of {max} bytes")));
    }
    Ok(bytes)
}

impl Policy {
    /// Parses `sca`... or `onnx:PATH`, loading and checking the model.
    pub fn resolve(spec: &str) -> Result<Self, String> {
        let spec = spec.trim();
        if spec == "plan" {
            return Ok(Policy::Plan(corral_sim::plan::PlanParams::default()));
        }
        match spec.strip_prefix("onnx:") {
            Some(path) => {
                let m = load(path)?;
                // The server's field: a model trained on another size is refused now, not mid-trial.
                OnnxSelector::new(m.model.clone(), WorldParams::default().half_width)
                    .map_err(|e| format!("model {path}: {e}"))?;
                Ok(Policy::Onnx(m))
            }
            None => spec.parse::<PolicyKind>().map(Policy::Heuristic).map_err(|e| format!("{e}, or onnx:PATH")),
        }
    }

    /// What an anonymous request may name: a heuristic or a shipped model. Never reads a
    /// file, and a refusal says nothing about the file system.
    pub fn resolve_shipped(spec: &str) -> Result<Self, String> {
        let spec = spec.trim();
        match spec.strip_prefix("onnx:") {
            Some(name) if SHIPPED.iter().any(|s| s.0 == name) => Self::resolve(spec),
            Some(_) => Err(format!(
                "only the shipped models ({}) can be named here; model files are named by an admin (POST /api/admin/rooms) or on the command line",
                shipped().map(|n| format!("onnx:{n}")).collect::<Vec<_>>().join(", ")
            )),
            None => spec
                .parse::<PolicyKind>()
                .map(Policy::Heuristic)
                .map_err(|e| format!("{}, or a shipped model", crate::core::limits::shown(&e.to_string()))),
        }
    }

    /// The name used in logs, provenance and the protocol (`sca`, `onnx:models/hs-drl.onnx`).
    pub fn name(&self) -> String {
        match self {
            Policy::Heuristic(k) => k.as_str().to_string(),
            Policy::Onnx(m) => format!("onnx:{}", m.path),
            Policy::Plan(_) => "plan".into(),
        }
    }

    /// A fresh selector for one trial on the server's field (the thesis profile with
    /// these selection parameters; see [`Policy::selector_for`]).
    pub fn selector(&self, selection: &SelectionParams) -> Box<dyn TargetSelector> {
        self.selector_for(&corral_sim::ModelParams { selection: selection.clone(), ..Default::default() })
    }

    /// A fresh selector for one trial run under `model` (a planner's rollouts follow the
    /// trial's own rules).
    pub fn selector_for(&self, model: &corral_sim::ModelParams) -> Box<dyn TargetSelector> {
        let selection = &model.selection;
        match self {
            Policy::Plan(p) => Box::new(OffTickPlanner::new(model.clone(), p.clone())),
            Policy::Heuristic(k) => Box::new(Heuristic::new(*k, selection)),
            Policy::Onnx(m) => Box::new(
                OnnxSelector::new(m.model.clone(), WorldParams::default().half_width).expect("field size checked in resolve"),
            ),
        }
    }

    /// [`Policy::selector_for`], each decision timed into `stats` (a room's seat; `plan`
    /// also times its plans on their thread and counts the missed ones there).
    pub fn timed_selector_for(
        &self,
        model: &corral_sim::ModelParams,
        stats: &crate::core::decisions::SharedStats,
    ) -> Box<dyn TargetSelector> {
        let inner = match self {
            Policy::Plan(p) => Box::new(OffTickPlanner::new(model.clone(), p.clone()).timed(stats.clone())),
            _ => self.selector_for(model),
        };
        Box::new(crate::core::decisions::Timed::new(inner, stats.clone()))
    }

    /// What a trial row records about this policy.
    pub fn provenance(&self) -> serde_json::Value {
        match self {
            Policy::Heuristic(k) => serde_json::json!({ "policy": k.as_str() }),
            Policy::Plan(p) => serde_json::json!({ "policy": "plan", "plan": p }),
            Policy::Onnx(m) => {
                let card = m.model.card();
                let mut p = serde_json::json!({
                    "policy": self.name(), "model_name": card.name, "model_sha256": m.sha256,
                    "model_mode": card.mode, "observation_layout": card.observation.version,
                });
                // Part of the model though not of its file's hash: how often a v2 model
                // checks "keep or switch".
                if let Some(period) = m.model.decision_period_s() {
                    p["decision_period_s"] = period.into();
                }
                p
            }
        }
    }
}

impl fmt::Debug for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl PartialEq for Policy {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (Policy::Heuristic(a), Policy::Heuristic(b)) => a == b,
            (Policy::Onnx(a), Policy::Onnx(b)) => a.sha256 == b.sha256,
            (Policy::Plan(a), Policy::Plan(b)) => a == b,
            _ => false,
        }
    }
}

impl serde::Serialize for Policy {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

/// Loads (or reuses) the model at `path` with its card; every refusal says why.
fn load(path: &str) -> Result<Arc<LoadedModel>, String> {
    if path.is_empty() {
        let names: Vec<&str> = shipped().collect();
        return Err(format!("onnx: needs a shipped model ({}) or a path, e.g. onnx:models/hs-drl.onnx", names.join(", ")));
    }
    let shipped = SHIPPED.iter().find(|s| s.0 == path);
    if let Some(m) = BY_PATH.lock().expect("models").get(path) {
        return Ok(m.clone());
    }
    let bytes = match shipped {
        Some(s) => s.1.to_vec(),
        None => read_bounded(path, crate::core::limits::MAX_MODEL_BYTES).map_err(|e| {
            let hint = if path.contains('/') || path.ends_with(".onnx") {
                String::new()
            } else {
                format!(" (shipped models: {})", self::shipped().collect::<Vec<_>>().join(", "))
            };
            format!("model {path}: {e}{hint}")
        })?,
    };
    let sha256 = hex::encode(Sha256::digest(&bytes));
    let key = format!("{path}\0{sha256}");
    if let Some(m) = MODELS.lock().expect("models").get(&key) {
        BY_PATH.lock().expect("models").insert(path.to_string(), m.clone());
        return Ok(m.clone());
    }
    let card_json = match shipped {
        Some(s) => s.2.to_string(),
        None => {
            let card = card_path(path);
            let bytes = read_bounded(&card, crate::core::limits::MAX_CARD_BYTES)
                .map_err(|e| format!("model card {card}: {e} (every model ships with its card)"))?;
            String::from_utf8(bytes).map_err(|_| format!("model card {card} is not UTF-8"))?
        }
    };
    let model = OnnxModel::load(&bytes, &card_json).map_err(|e| format!("model {path}: {e}"))?;
    let latency_us = time_decisions(&model)?;
    if latency_us.1 > MAX_DECISION_US {
        return Err(format!(
            "model {path}: a decision takes {:.0} µs (p99) here, over the {MAX_DECISION_US:.0} µs a tick can spare",
            latency_us.1
        ));
    }
    tracing::info!(path, sha256, p50_us = latency_us.0, p99_us = latency_us.1, "loaded ONNX policy");
    let loaded = Arc::new(LoadedModel { path: path.to_string(), sha256, model, latency_us });
    MODELS.lock().expect("models").insert(key, loaded.clone());
    BY_PATH.lock().expect("models").insert(path.to_string(), loaded.clone());
    Ok(loaded)
}

/// Times 200 decisions on varied observations: (median, p99) in µs.
fn time_decisions(model: &OnnxModel) -> Result<(f64, f64), String> {
    // As many features as the model's layout has (v1: 45, v2: 88).
    let mask = [true; N_ACTIONS];
    timed_rounds(model.obs_dim(), |obs| {
        model.act(obs, &mask).map(|_| ()).map_err(|e| format!("model refused a test observation: {e}"))
    })
}

/// Rounds of timing at most; a round's p99 under the bound ends it.
const TIMING_ROUNDS: usize = 5;

/// Calls per observation; its time is the fastest of them.
const TIMING_REPEATS: usize = 3;

/// Times `act` on 200 varied observations of `dim` features (each observation's time the
/// fastest of [`TIMING_REPEATS`] calls), up to [`TIMING_ROUNDS`] times: (median, p99) in
/// µs of the round with the lowest p99, the first one under [`MAX_DECISION_US`] ending it.
/// Another process taking the core only ever adds time (a busy machine at start-up once
/// put a 14 µs model's p99 at 3 ms and refused a shipped model), so the model's own cost
/// is the fastest call and the best round: a preemption would have to hit every call of
/// one observation, in enough observations of every round. A model slow in every call is
/// slow.
fn timed_rounds(dim: usize, mut act: impl FnMut(&[f32]) -> Result<(), String>) -> Result<(f64, f64), String> {
    let mut obs = vec![0f32; dim];
    let mut best: Option<(f64, f64)> = None;
    for _ in 0..TIMING_ROUNDS {
        let mut times = Vec::with_capacity(200);
        for i in 0..200 {
            for (j, o) in obs.iter_mut().enumerate() {
                *o = (((i * 31 + j * 17) % 200) as f32 / 100.0) - 1.0;
            }
            let mut fastest = f64::INFINITY;
            for _ in 0..TIMING_REPEATS {
                let t = Instant::now();
                act(&obs)?;
                fastest = fastest.min(t.elapsed().as_secs_f64() * 1e6);
            }
            times.push(fastest);
        }
        times.sort_by(f64::total_cmp);
        let round = (times[100], times[197]);
        if best.is_none_or(|b| round.1 < b.1) {
            best = Some(round);
        }
        if round.1 <= MAX_DECISION_US {
            break;
        }
        // A fresh time slice for the next round.
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    Ok(best.expect("at least one round"))
}

/// Where a plan's answer arrives: the planner back, and its decision.
type PlanAnswer = std::sync::mpsc::Receiver<(corral_sim::plan::Planner, Option<usize>)>;

/// `plan` in a room: the planner runs off the tick, on a thread of its own, from a copy
/// of the scene (the world's full state: controllers included). Until its answer arrives
/// the herder goes on as the last plan said (keeps its target, or follows SCA), so a tick
/// never waits for a rollout; an answer later than [`PLAN_DEADLINE`] is dropped (and
/// reported as a selector failure) and the next plan starts from the newer state.
pub struct OffTickPlanner {
    model: corral_sim::ModelParams,
    params: corral_sim::plan::PlanParams,
    planner: Option<corral_sim::plan::Planner>,
    pending: Option<(PlanAnswer, Instant)>,
    error: Option<String>,
    /// Where each plan's duration (timed on its thread) and each missed deadline go.
    stats: Option<crate::core::decisions::SharedStats>,
    /// While a plan is in flight: whether the last plan follows SCA
    /// (`PlanParams::follow_sca`), and SCA to ask then.
    following_sca: bool,
    sca: Heuristic,
}

/// Drops the calling thread to ordinary scheduling (`SCHED_OTHER`, nice at least 0). A
/// plan's thread is started from a tick thread and would inherit its real-time priority
/// (`runtime::clock::raise_priority`): rollouts of tens of ms at that priority share the
/// cores round-robin with the tick threads and made every room's ticks late (measured:
/// tick lateness p99 78 ms beside `plan` rooms, 0.4–3 ms without; docs/netcode.md).
pub fn normal_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: these calls change only the calling thread's scheduling attributes.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        *libc::__errno_location() = 0;
        let nice = libc::getpriority(libc::PRIO_PROCESS, tid);
        if nice < 0 && *libc::__errno_location() == 0 {
            libc::setpriority(libc::PRIO_PROCESS, tid, 0);
        }
    }
}

/// The longest a room waits for a plan before it gives up on it.
pub const PLAN_DEADLINE: std::time::Duration = std::time::Duration::from_secs(1);

impl OffTickPlanner {
    /// A planner for one trial under `model`.
    pub fn new(model: corral_sim::ModelParams, params: corral_sim::plan::PlanParams) -> Self {
        Self {
            planner: Some(corral_sim::plan::Planner::new(model.clone(), params.clone())),
            sca: Heuristic::new(PolicyKind::Sca, &model.selection),
            model,
            params,
            pending: None,
            error: None,
            stats: None,
            following_sca: false,
        }
    }

    /// The same, timing each plan on its thread into `stats` and counting there the
    /// plans that missed the deadline.
    pub fn timed(mut self, stats: crate::core::decisions::SharedStats) -> Self {
        self.stats = Some(stats);
        self
    }
}

impl TargetSelector for OffTickPlanner {
    fn guarded(&self) -> bool {
        true
    }

    fn name(&self) -> String {
        "plan".into()
    }

    fn choose(&mut self, scene: &corral_sim::Scene, current: Option<usize>) -> Option<usize> {
        if let Some((rx, started)) = &self.pending {
            match rx.try_recv() {
                Ok((planner, choice)) => {
                    self.following_sca = planner.follows_sca();
                    self.planner = Some(planner);
                    self.pending = None;
                    // The world has moved on since: an answer that is now contained is no answer.
                    return choice.filter(|&t| scene.targets.get(t).is_some_and(|ta| !ta.contained)).or(current);
                }
                Err(std::sync::mpsc::TryRecvError::Empty) if started.elapsed() < PLAN_DEADLINE => {
                    return if self.following_sca { self.sca.choose(scene, current) } else { current };
                }
                Err(_) => {
                    self.pending = None;
                    if let Some(s) = &self.stats {
                        s.lock().expect("decision stats").plan_missed();
                    }
                    self.error =
                        Some(format!("plan gave no answer within {} ms; kept the last decision", PLAN_DEADLINE.as_millis()));
                    // The planner went with the thread; a fresh one with the same settings.
                    let mut planner = corral_sim::plan::Planner::new(self.model.clone(), self.params.clone());
                    planner.set_follows_sca(self.following_sca);
                    self.planner = Some(planner);
                    return if self.following_sca { self.sca.choose(scene, current) } else { current };
                }
            }
        }
        let Some(mut planner) = self.planner.take() else {
            return current;
        };
        if !planner.due(scene.tick, current) {
            let choice = planner.between(scene, current);
            self.planner = Some(planner);
            return choice;
        }
        planner.mark(scene.tick);
        let (herders, targets, chasing, controllers) =
            (scene.herders.to_vec(), scene.targets.to_vec(), scene.chasing.to_vec(), scene.controllers.to_vec());
        let (me, tick, cz_radius) = (scene.me, scene.tick, scene.cz_radius);
        let (tx, rx) = std::sync::mpsc::channel();
        let stats = self.stats.clone();
        let spawned = std::thread::Builder::new().name("plan".into()).spawn(move || {
            normal_priority();
            let scene = corral_sim::Scene {
                herders: &herders,
                targets: &targets,
                me,
                tick,
                cz_radius,
                chasing: &chasing,
                controllers: &controllers,
            };
            let started = Instant::now();
            let choice = planner.plan(&scene, current);
            if let Some(s) = &stats {
                s.lock().expect("decision stats").record_plan(started.elapsed());
            }
            let _ = tx.send((planner, choice));
        });
        match spawned {
            Ok(_) => self.pending = Some((rx, Instant::now())),
            Err(e) => self.error = Some(format!("plan could not start a thread: {e}")),
        }
        current
    }

    fn take_error(&mut self) -> Option<String> {
        self.error.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_sim::headless::artificial_world;

    /// Spins for `us` microseconds (a decision that slow).
    fn spin(us: u64) {
        let t = Instant::now();
        while t.elapsed() < std::time::Duration::from_micros(us) {}
    }

    #[test]
    fn a_round_slowed_by_another_process_is_retimed_and_a_slow_model_still_refused() {
        // Slow calls in the first round only (as when another process took the core):
        // four observations slow in every call put the first round's p99 over the bound;
        // the next round's is the model's own.
        let per_round = 200 * TIMING_REPEATS;
        let mut calls = 0;
        let (p50, p99) = timed_rounds(4, |_| {
            calls += 1;
            if calls <= 4 * TIMING_REPEATS {
                spin(2_500);
            }
            Ok(())
        })
        .unwrap();
        assert!(p99 < MAX_DECISION_US && p50 < MAX_DECISION_US, "{p50} / {p99}");
        assert_eq!(calls, 2 * per_round, "stops at the first round under the bound");
        // One slow call of an observation (a preemption) is not its time.
        let mut calls = 0;
        let (_, p99) = timed_rounds(4, |_| {
            calls += 1;
            if calls % TIMING_REPEATS == 0 {
                spin(2_500);
            }
            Ok(())
        })
        .unwrap();
        assert!(p99 < MAX_DECISION_US, "{p99}");
        assert_eq!(calls, per_round);
        // Slow in every call of a few observations of every round: still over the bound.
        let mut calls = 0;
        let (_, p99) = timed_rounds(4, |_| {
            calls += 1;
            if calls % per_round < 4 * TIMING_REPEATS {
                spin(2_500);
            }
            Ok(())
        })
        .unwrap();
        assert!(p99 > MAX_DECISION_US, "{p99}");
        assert_eq!(calls, per_round * TIMING_ROUNDS);
        // A refusal of the model's own is passed on.
        assert!(timed_rounds(4, |_| Err("no".into())).is_err());
    }

    /// `plan` in a room: every tick returns at once (the rollouts run on their own
    /// thread), the herder acts on the plans when they arrive, and the trial finishes.
    #[test]
    fn plan_runs_off_the_tick() {
        let model = corral_sim::Profile::Thesis.params();
        let set = crate::core::conditions::embedded("iniExperimentC", &model.world).unwrap();
        let cond = set.trial(3).unwrap();
        let plan = Policy::resolve("plan").unwrap();
        assert_eq!(plan.name(), "plan");
        assert_eq!(plan.provenance()["plan"]["replan_s"], 2.0);
        assert_eq!(plan.provenance()["plan"]["follow_sca"], true);
        let sel = vec![plan.selector_for(&model), Policy::Heuristic(PolicyKind::Sca).selector_for(&model)];
        let mut w = artificial_world(cond, sel, &model, 300.0, 0);
        let (mut slowest, mut engaged, mut failed) = (std::time::Duration::ZERO, false, 0);
        let outcome = loop {
            let t = Instant::now();
            let out = w.step();
            slowest = slowest.max(t.elapsed());
            for e in w.drain_events() {
                match e.event {
                    corral_sim::Event::EngagementStarted { herder: 0, .. } => engaged = true,
                    corral_sim::Event::SelectorFailed { .. } => failed += 1,
                    _ => {}
                }
            }
            if let Some(o) = out {
                break o;
            }
            // A room's pace, sped up: 0.3 ms of wall time per tick for the planner's thread.
            std::thread::sleep(std::time::Duration::from_micros(300));
        };
        assert_eq!(outcome, corral_sim::Outcome::Contained);
        assert_eq!(w.selector_name(0).as_deref(), Some("plan"));
        assert!(engaged, "the planning herder engaged no TA");
        assert_eq!(failed, 0, "a plan missed its deadline");
        // A tick with a plan in flight costs a channel poll, one with a new plan a thread start.
        assert!(slowest < std::time::Duration::from_millis(10), "a tick took {slowest:?}");
        // Anonymous callers may not name it (its rollouts cost CPU).
        assert!(Policy::resolve_shipped("plan").is_err());
    }

    /// A plan's thread leaves the tick thread's real-time priority behind (where this
    /// machine lets a thread take it at all, as `corral serve`'s tick threads do).
    #[cfg(target_os = "linux")]
    #[test]
    fn plan_threads_run_at_ordinary_priority() {
        std::thread::spawn(|| {
            let param = libc::sched_param { sched_priority: 10 };
            // SAFETY: the calling thread's own scheduling.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_RR, &param) } != 0 {
                eprintln!("no permission for SCHED_RR here: nothing to check");
                return;
            }
            // What a plan's thread would inherit, then what it runs at.
            let inherited = std::thread::spawn(|| unsafe { libc::sched_getscheduler(0) }).join().unwrap();
            assert_eq!(inherited, libc::SCHED_RR, "threads inherit the tick thread's policy");
            let (policy, nice) = std::thread::spawn(|| {
                normal_priority();
                let tid = unsafe { libc::syscall(libc::SYS_gettid) } as libc::id_t;
                unsafe { (libc::sched_getscheduler(0), libc::getpriority(libc::PRIO_PROCESS, tid)) }
            })
            .join()
            .unwrap();
            assert_eq!(policy, libc::SCHED_OTHER);
            assert!(nice >= 0, "nice {nice}");
        })
        .join()
        .unwrap();
    }
}
