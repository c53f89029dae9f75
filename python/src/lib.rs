//! `corral._corral`: the Python face of `corral-sim`. Thin: numpy in and out, every
//! rule lives in `sim` (`env`, `observation`, `onnx`, `headless`), so Python trains and
//! evaluates against exactly the simulator the server runs.

use corral_sim::card::card_path;
use corral_sim::env::{EnvConfig, Mode, VecEnv as SimVecEnv};
use corral_sim::event_env::{EventEnv, Teacher, TimeReward};
use corral_sim::headless::{Slot, humanlike_slot, run_trial, world_of_slots};
use corral_sim::humanlike::{HumanLikeParams, Rule};
use corral_sim::observation::v2;
use corral_sim::observation::{self, N_ACTIONS, OBS_DIM, ObservationLayout};
use corral_sim::offline::{self, OfflineParams, OfflinePolicy, ScoredTrial, TrialRecord};
#[cfg(feature = "onnx")]
use corral_sim::onnx::{OnnxModel, OnnxSelector};
use corral_sim::plan::{PlanParams, Planner};
use corral_sim::{Controller, HerderSetup, TrialSetup, World};
use corral_sim::{
    DpmpParams, Heuristic, ModelParams, Outcome, PolicyKind, Profile, RewardParams, Scene, SelectionParams, TargetSelector,
    TrialCondition, WorldParams, parse_conditions,
};
#[cfg(not(feature = "onnx"))]
use lean::{OnnxModel, OnnxSelector};
use numpy::ndarray::Array3;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

/// Observations and action masks, one row per agent.
type ObsAndMasks<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<bool>>);

fn err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The shipped condition files by their short names (`A`, `B`, `C`), `random:N[:SEED]`, or a path.
fn load_conditions(spec: &str, world: &WorldParams) -> PyResult<Vec<TrialCondition>> {
    let (name, text) = match spec {
        "A" | "B" | "C" => {
            let (name, text) = corral_sim::shipped::condition_text(&format!("iniExperiment{spec}")).expect("shipped");
            (name, text.to_string())
        }
        random if random.starts_with("random:") => {
            // random:N[:SEED]: fresh two-herder starts (training and validation episodes).
            let mut parts = random.split(':').skip(1);
            let n: usize =
                parts.next().and_then(|n| n.parse().ok()).ok_or_else(|| err(format!("`{random}`: expected random:N[:SEED]")))?;
            let seed: u64 =
                parts.next().map_or(Ok(0), |s| s.parse()).map_err(|_| err(format!("`{random}`: SEED must be an integer")))?;
            return Ok(corral_sim::conditions::random_two_herder_rows(n, seed, 300.0).trials);
        }
        path => (path, std::fs::read_to_string(path).map_err(|e| err(format!("{path}: {e}")))?),
    };
    Ok(parse_conditions(name, &text, world).map_err(err)?.trials)
}

/// Whether this build runs ONNX models (the crate's `onnx` feature: tract). On in the
/// workspace build (`scripts/test`, `cargo build`); off in `pip install ./python`, whose
/// build tract would make several minutes longer (`MATURIN_PEP517_ARGS="--features onnx"`
/// turns it on there).
const HAS_ONNX: bool = cfg!(feature = "onnx");

/// What a build without ONNX says when a model is named.
#[cfg(not(feature = "onnx"))]
fn load_model(path: &str) -> PyResult<Arc<OnnxModel>> {
    Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
        "{path}: this build of corral runs no ONNX models (its extension was built without the `onnx` \
         feature, as `pip install ./python` builds it); reinstall with \
         MATURIN_PEP517_ARGS=\"--features onnx\" pip install './python[train]'"
    )))
}

/// A build without ONNX: no model can be loaded ([`load_model`] refuses), so no value of
/// these types exists and their methods are never called.
#[cfg(not(feature = "onnx"))]
mod lean {
    use corral_sim::observation::N_ACTIONS;
    use corral_sim::{Scene, TargetSelector};
    use std::sync::Arc;

    pub enum OnnxModel {}

    impl OnnxModel {
        pub fn obs_dim(&self) -> usize {
            match *self {}
        }
        pub fn logits(&self, _: &[f32]) -> Result<[f32; N_ACTIONS], String> {
            match *self {}
        }
        pub fn act(&self, _: &[f32], _: &corral_sim::observation::ActionMask) -> Result<usize, String> {
            match *self {}
        }
        pub fn decision_period_s(&self) -> Option<f64> {
            match *self {}
        }
        pub fn card(&self) -> &corral_sim::card::ModelCard {
            match *self {}
        }
    }

    pub enum OnnxSelector {}

    impl OnnxSelector {
        pub fn with_dt(model: Arc<OnnxModel>, _: f64, _: f64) -> Result<Self, String> {
            match *model {}
        }
    }

    impl TargetSelector for OnnxSelector {
        fn name(&self) -> String {
            match *self {}
        }
        fn choose(&mut self, _: &Scene, _: Option<usize>) -> Option<usize> {
            match *self {}
        }
    }
}

#[cfg(feature = "onnx")]
fn load_model(path: &str) -> PyResult<Arc<OnnxModel>> {
    let bytes = std::fs::read(path).map_err(|e| err(format!("{path}: {e}")))?;
    let card = card_path(path);
    let card_json = std::fs::read_to_string(&card).map_err(|e| err(format!("{card}: {e} (every model needs its card)")))?;
    OnnxModel::load(&bytes, &card_json).map_err(|e| err(format!("{path}: {e}")))
}

/// Many herding worlds stepped in one call; one step = one 0.25 s decision.
///
/// `mode`: "sp" (both herders learned, 2 agents per world) or "hs" (one learned herder
/// beside `partner`, 1 agent per world: a heuristic, or "humanlike", the human-like
/// herder). `conditions`: "A", "B", "C" (the shipped condition files) or paths; episodes
/// start from rows drawn uniformly.
#[pyclass(unsendable, module = "corral._corral")]
struct VecEnv {
    inner: SimVecEnv,
    config: EnvConfig,
    n_worlds: usize,
}

#[pymethods]
impl VecEnv {
    #[new]
    /// `profile`: the model's rules ("improved", which the shipped models were trained
    /// under, or "thesis").
    #[pyo3(signature = (mode, n_worlds, conditions = vec!["C".to_string()], seed = 0, time_limit_s = 300.0, partner = "sca", profile = "improved"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        mode: &str,
        n_worlds: usize,
        conditions: Vec<String>,
        seed: u64,
        time_limit_s: f64,
        partner: &str,
        profile: &str,
    ) -> PyResult<Self> {
        let model = profile.parse::<Profile>().map_err(err)?.params();
        let world = model.world.clone();
        let mode = match mode {
            "sp" => Mode::SelfPlay,
            "hs" if partner == "humanlike" => Mode::HumanLike,
            "hs" => Mode::HumanSensitive { partner: partner.parse::<PolicyKind>().map_err(err)? },
            other => return Err(err(format!("unknown mode `{other}`: expected sp or hs"))),
        };
        let mut rows = Vec::new();
        for c in &conditions {
            rows.extend(load_conditions(c, &world)?);
        }
        let config = EnvConfig {
            mode,
            conditions: rows,
            time_limit_s,
            seed,
            world,
            dpmp: model.dpmp,
            selection: model.selection,
            reward: RewardParams::default(),
        };
        let inner = SimVecEnv::new(config.clone(), n_worlds).map_err(err)?;
        Ok(Self { inner, config, n_worlds })
    }

    /// Rows of every array (worlds x agents per world).
    #[getter]
    fn n_agents(&self) -> usize {
        self.inner.n_agents()
    }

    #[getter]
    fn n_worlds(&self) -> usize {
        self.inner.n_worlds()
    }

    #[getter]
    fn agents_per_world(&self) -> usize {
        self.inner.agents_per_world()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    #[getter]
    fn n_actions(&self) -> usize {
        N_ACTIONS
    }

    /// Restarts every world (a new seed gives new episode draws).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<ObsAndMasks<'py>> {
        // A new seed, or the next in a fixed sequence: never the same episodes twice.
        self.config.seed = seed.unwrap_or_else(|| self.config.seed.wrapping_add(0x9E37_79B9_7F4A_7C15));
        self.inner = SimVecEnv::new(self.config.clone(), self.n_worlds).map_err(err)?;
        self.observe(py)
    }

    /// Current observations `(n_agents, obs_dim)` and action masks `(n_agents, n_actions)`.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<ObsAndMasks<'py>> {
        let (obs, masks) = self.inner.observe_all();
        Ok((rows(py, &obs), rows(py, &masks)))
    }

    /// Applies `actions` (int, one per agent) and runs to the next decision. Returns
    /// `(obs, masks, rewards, terminated, truncated, final_obs, episodes)`: finished
    /// worlds restart at once; `final_obs` holds their last observation (zeros elsewhere)
    /// and `episodes` one dict per ended episode.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray2<bool>>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyList>,
    )> {
        let actions: Vec<usize> = actions
            .as_array()
            .iter()
            .map(|&a| usize::try_from(a).map_err(|_| err(format!("action {a} out of range 0..{N_ACTIONS}"))))
            .collect::<PyResult<_>>()?;
        let out = py.detach(|| self.inner.step(&actions)).map_err(err)?;
        let finals: Vec<[f32; OBS_DIM]> = out.final_obs.iter().map(|o| o.unwrap_or([0.0; OBS_DIM])).collect();
        let episodes = PyList::empty(py);
        for e in &out.episodes {
            let d = PyDict::new(py);
            d.set_item("world", e.world)?;
            d.set_item("contained", e.contained)?;
            d.set_item("duration_s", e.duration_s)?;
            d.set_item("steps", e.steps)?;
            d.set_item("return", e.ret)?;
            episodes.append(d)?;
        }
        Ok((
            rows(py, &out.obs),
            rows(py, &out.masks),
            Array1::from(out.rewards).into_pyarray(py),
            Array1::from(out.terminated).into_pyarray(py),
            Array1::from(out.truncated).into_pyarray(py),
            rows(py, &finals),
            episodes,
        ))
    }

    /// What SCA would choose for every agent now, as actions.
    fn reference_actions<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let a: Vec<i64> = self.inner.reference_actions().into_iter().map(|a| a as i64).collect();
        Array1::from(a).into_pyarray(py)
    }

    /// Whether each agent's next action will be used (false while it pauses).
    fn decision_due<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        Array1::from(self.inner.decision_due()).into_pyarray(py)
    }
}

fn rows<'py, T: numpy::Element + Copy, const N: usize>(py: Python<'py>, v: &[[T; N]]) -> Bound<'py, PyArray2<T>> {
    let flat: Vec<T> = v.iter().flat_map(|r| r.iter().copied()).collect();
    Array2::from_shape_vec((v.len(), N), flat).expect("rows of N").into_pyarray(py)
}

/// An ONNX policy run by tract, exactly as the server runs it (the model's card must
/// sit beside it: `x.onnx` -> `x.card.json`).
#[pyclass(module = "corral._corral")]
struct OnnxPolicy {
    model: Arc<OnnxModel>,
}

#[pymethods]
impl OnnxPolicy {
    #[new]
    fn new(path: &str) -> PyResult<Self> {
        Ok(Self { model: load_model(path)? })
    }

    /// Logits `(n, n_actions)` for observations `(n, obs_dim)`, one run per row.
    fn logits<'py>(&self, py: Python<'py>, obs: PyReadonlyArray2<'py, f32>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let obs = observations(&obs, self.model.obs_dim())?;
        let out = py.detach(|| obs.iter().map(|o| self.model.logits(o)).collect::<Result<Vec<_>, _>>()).map_err(err)?;
        Ok(rows(py, &out))
    }

    /// Masked-argmax actions `(n,)` for observations and masks.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        masks: PyReadonlyArray2<'py, bool>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let obs = observations(&obs, self.model.obs_dim())?;
        let m = masks.as_array();
        if m.shape() != [obs.len(), N_ACTIONS] {
            return Err(err(format!("masks must be ({}, {N_ACTIONS}), got {:?}", obs.len(), m.shape())));
        }
        let masks: Vec<[bool; N_ACTIONS]> = m.rows().into_iter().map(|r| std::array::from_fn(|i| r[i])).collect();
        let out = py
            .detach(|| obs.iter().zip(&masks).map(|(o, m)| self.model.act(o, m).map(|a| a as i64)).collect::<Result<Vec<_>, _>>())
            .map_err(err)?;
        Ok(Array1::from(out).into_pyarray(py))
    }

    /// A v2 model's keep-or-switch period, s (its card's, else 2); `None` for a v1 model.
    #[getter]
    fn decision_period_s(&self) -> Option<f64> {
        self.model.decision_period_s()
    }

    /// The model's card, as a dict.
    fn card<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(self.model.card()).map_err(err)?;
        py.import("json")?.call_method1("loads", (json,))
    }
}

fn observations(obs: &PyReadonlyArray2<'_, f32>, dim: usize) -> PyResult<Vec<Vec<f32>>> {
    let a = obs.as_array();
    if a.shape()[1] != dim {
        return Err(err(format!("observations must be (n, {dim}) for this model's layout, got {:?}", a.shape())));
    }
    Ok(a.rows().into_iter().map(|r| r.to_vec()).collect())
}

/// A selector that counts how often its choices equal SCA's on the same scene.
/// Also counts at decision events only (the v2 clock's events: no target, an escape, the
/// periodic check, at the slot's model's period or else 2 s), where a choice can matter;
/// `tally` is (agree, all, agree at events, events).
struct Agreement {
    inner: Box<dyn TargetSelector>,
    sca: Heuristic,
    clock: v2::EventClock,
    tally: Arc<Mutex<[u64; 4]>>,
}

impl TargetSelector for Agreement {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        let event = self.clock.check(scene, current).is_some();
        let mine = self.inner.choose(scene, current);
        let sca = self.sca.choose(scene, current);
        let mut t = self.tally.lock().expect("tally");
        t[0] += u64::from(mine == sca);
        t[1] += 1;
        if event {
            t[2] += u64::from(mine == sca);
            t[3] += 1;
        }
        mine
    }
    fn take_error(&mut self) -> Option<String> {
        self.inner.take_error()
    }
}

/// A herder slot's policy as `run_trials` and `play_trials` name it: a heuristic ("sca",
/// "scd", "sa", "sd", "dcz"), "plan", "onnx:PATH" (the model loaded and checked once), or
/// the human-like herder, "humanlike" (its rule drawn per trial and slot from table 5.1)
/// or "humanlike:RULE" (one rule: "sca", "other" or an offline policy's name).
enum SlotPolicy {
    Heuristic(PolicyKind),
    Plan,
    Onnx(Arc<OnnxModel>),
    HumanLike(HumanLikeParams),
}

fn slot_policies(policies: &[String]) -> PyResult<Vec<SlotPolicy>> {
    policies
        .iter()
        .map(|p| {
            if p == "humanlike" {
                return Ok(SlotPolicy::HumanLike(HumanLikeParams::default()));
            }
            if let Some(rule) = p.strip_prefix("humanlike:") {
                let rule = rule.parse::<Rule>().map_err(err)?;
                return Ok(SlotPolicy::HumanLike(HumanLikeParams::default().with_rule(rule)));
            }
            Ok(match p.strip_prefix("onnx:") {
                Some(path) => SlotPolicy::Onnx(load_model(path)?),
                None if p == "plan" => SlotPolicy::Plan,
                None => SlotPolicy::Heuristic(p.parse::<PolicyKind>().map_err(err)?),
            })
        })
        .collect()
}

impl SlotPolicy {
    /// The period of the "keep or switch" check agreement at events is counted at: a v2
    /// model's own, else [`v2::DECISION_PERIOD_S`].
    fn decision_period_s(&self) -> f64 {
        match self {
            Self::Onnx(m) => m.decision_period_s(),
            _ => None,
        }
        .unwrap_or(v2::DECISION_PERIOD_S)
    }

    /// A fresh slot for one trial under `model`'s rules: herder slot `index` of `cond`, in
    /// a run seeded with `seed` (the human-like herder's rule and noise come from them).
    fn slot(&self, model: &ModelParams, cond: &TrialCondition, index: usize, seed: u64) -> PyResult<Slot> {
        Ok(Slot::from(match self {
            Self::Onnx(m) => Box::new(OnnxSelector::with_dt(m.clone(), model.world.half_width, model.world.dt).map_err(err)?)
                as Box<dyn TargetSelector>,
            Self::Plan => Box::new(Planner::new(model.clone(), PlanParams::default())),
            Self::Heuristic(kind) => Box::new(Heuristic::new(*kind, &model.selection)),
            Self::HumanLike(params) => return humanlike_slot(params, cond, index, model, seed).map_err(err),
        }))
    }
}

/// Runs every row of `conditions` once with `policies[i]` in herder slot i ("sca",
/// "scd", "sa", "sd", "dcz", "plan", "onnx:PATH" or "humanlike[:RULE]") and returns one dict per trial: outcome,
/// duration, and per slot the share of decisions that agreed with SCA.
#[pyfunction]
#[pyo3(signature = (policies, conditions = "C", time_limit_s = 300.0, seed = 0, profile = "improved"))]
fn run_trials<'py>(
    py: Python<'py>,
    policies: Vec<String>,
    conditions: &str,
    time_limit_s: f64,
    seed: u64,
    profile: &str,
) -> PyResult<Bound<'py, PyList>> {
    let model = profile.parse::<Profile>().map_err(err)?.params();
    let world = model.world.clone();
    let rows = load_conditions(conditions, &world)?;
    let selection = model.selection.clone();
    let slots = slot_policies(&policies)?;
    let out = PyList::empty(py);
    for cond in rows.iter().filter(|c| c.herders.len() == policies.len()) {
        let mut tallies = Vec::new();
        let mut built: Vec<Slot> = Vec::new();
        for (i, slot) in slots.iter().enumerate() {
            let Slot { selector: inner, dpmp } = slot.slot(&model, cond, i, seed)?;
            let tally = Arc::new(Mutex::new([0; 4]));
            tallies.push(tally.clone());
            let selector: Box<dyn TargetSelector> = Box::new(Agreement {
                inner,
                sca: Heuristic::new(PolicyKind::Sca, &selection),
                clock: v2::EventClock::with_period(world.dt, slot.decision_period_s()),
                tally,
            });
            built.push(Slot { selector, dpmp });
        }
        let w = world_of_slots(cond, built, &model, time_limit_s, seed);
        let s = py.detach(|| run_trial(cond.trial_id, w, |_| {}));
        let d = PyDict::new(py);
        d.set_item("trial_id", s.trial_id)?;
        d.set_item("contained", s.outcome == Outcome::Contained)?;
        d.set_item("duration_s", s.duration_s)?;
        d.set_item("policies", s.policies)?;
        let share = |a: u64, n: u64| if n == 0 { f64::NAN } else { a as f64 / n as f64 };
        let agree: Vec<f64> = tallies.iter().map(|t| t.lock().map(|t| share(t[0], t[1])).expect("tally")).collect();
        let at_events: Vec<f64> = tallies.iter().map(|t| t.lock().map(|t| share(t[2], t[3])).expect("tally")).collect();
        let events: Vec<u64> = tallies.iter().map(|t| t.lock().map(|t| t[3]).expect("tally")).collect();
        d.set_item("sca_agreement", agree)?;
        d.set_item("sca_agreement_events", at_events)?;
        d.set_item("decision_events", events)?;
        d.set_item("selection_order", s.selection_order)?;
        out.append(d)?;
    }
    Ok(out)
}

/// The longest trial `play_trials` runs, s: it keeps every tick (a bound on time and memory).
const PLAY_MAX_S: f64 = 3600.0;

/// Plays rows of `conditions` ("A", "B", "C" or a path) with `policies[i]` in herder slot i
/// (the names of `run_trials`: "sca", ..., "plan", "onnx:PATH", "humanlike[:RULE]"), under `profile`'s rules,
/// each trial to containment or `time_limit_s` (at most 3600 s). `trial_ids`: the rows to
/// play (one or several; an id that is not in the file, or whose row has another number of
/// herder slots, is an error), None: every row with `len(policies)` slots. Returns one dict
/// per trial: `trial_id`, `outcome` ("contained" / "timeout"), `contained`, `duration_s`,
/// `ticks`, `policies` (the selectors' names), `selection_order`, `path_length_m`, and every
/// tick from the start state on: `time` (ticks+1,), `herders` (ticks+1, H, 2; slot h's
/// path is `herders[:, h]`), `targets` (ticks+1, T, 2), `target_contained` (ticks+1, T).
#[pyfunction]
#[pyo3(signature = (policies, conditions = "C", trial_ids = None, time_limit_s = 300.0, seed = 0, profile = "improved"))]
fn play_trials<'py>(
    py: Python<'py>,
    policies: Vec<String>,
    conditions: &str,
    trial_ids: Option<Vec<u32>>,
    time_limit_s: f64,
    seed: u64,
    profile: &str,
) -> PyResult<Bound<'py, PyList>> {
    if !(time_limit_s > 0.0 && time_limit_s <= PLAY_MAX_S) {
        return Err(err(format!("time_limit_s must be in (0, {PLAY_MAX_S}] s, got {time_limit_s}")));
    }
    let model = profile.parse::<Profile>().map_err(err)?.params();
    let rows = load_conditions(conditions, &model.world)?;
    let chosen: Vec<&TrialCondition> = match &trial_ids {
        None => rows.iter().filter(|c| c.herders.len() == policies.len()).collect(),
        Some(ids) => ids
            .iter()
            .map(|id| {
                let c = rows.iter().find(|c| c.trial_id == *id).ok_or_else(|| err(format!("{conditions}: no trial {id}")))?;
                if c.herders.len() != policies.len() {
                    return Err(err(format!(
                        "{conditions}: trial {id} has {} herder slots, {} policies given",
                        c.herders.len(),
                        policies.len()
                    )));
                }
                Ok(c)
            })
            .collect::<PyResult<_>>()?,
    };
    let slots = slot_policies(&policies)?;
    let out = PyList::empty(py);
    for cond in chosen {
        let built = slots.iter().enumerate().map(|(i, s)| s.slot(&model, cond, i, seed)).collect::<PyResult<Vec<_>>>()?;
        let w = world_of_slots(cond, built, &model, time_limit_s, seed);
        let (n_h, n_t) = (cond.herders.len(), cond.targets.len());
        let (mut time, mut herders, mut targets, mut contained) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let s = py.detach(|| {
            run_trial(cond.trial_id, w, |w| {
                time.push(w.time());
                for h in w.herders() {
                    herders.extend([h.pos.x, h.pos.y]);
                }
                for t in w.targets() {
                    targets.extend([t.pos.x, t.pos.y]);
                    contained.push(t.contained);
                }
            })
        });
        let n = time.len();
        let d = PyDict::new(py);
        d.set_item("trial_id", s.trial_id)?;
        d.set_item("outcome", if s.outcome == Outcome::Contained { "contained" } else { "timeout" })?;
        d.set_item("contained", s.outcome == Outcome::Contained)?;
        d.set_item("duration_s", s.duration_s)?;
        d.set_item("ticks", s.ticks)?;
        d.set_item("policies", s.policies)?;
        d.set_item("selection_order", s.selection_order)?;
        d.set_item("path_length_m", s.path_length_m)?;
        d.set_item("time", Array1::from(time).into_pyarray(py))?;
        d.set_item("herders", Array3::from_shape_vec((n, n_h, 2), herders).expect("n x H x 2").into_pyarray(py))?;
        d.set_item("targets", Array3::from_shape_vec((n, n_t, 2), targets).expect("n x T x 2").into_pyarray(py))?;
        d.set_item("target_contained", Array2::from_shape_vec((n, n_t), contained).expect("n x T").into_pyarray(py))?;
        out.append(d)?;
    }
    Ok(out)
}

/// `period_s` if a v2 model may check "keep or switch" that often (0.25 to 30 s), else a
/// ValueError saying so: the bounds the server applies to a card.
#[pyfunction]
fn check_decision_period(period_s: f64) -> PyResult<f64> {
    v2::check_period(period_s).map_err(err)
}

/// An observation layout this build encodes, as a dict (written into every card):
/// `corral-obs-v1` (the default) or `corral-obs-v2`.
#[pyfunction]
#[pyo3(signature = (version = observation::LAYOUT_VERSION))]
fn layout<'py>(py: Python<'py>, version: &str) -> PyResult<Bound<'py, PyAny>> {
    let hw = WorldParams::default().half_width;
    let l = match version {
        observation::LAYOUT_VERSION => ObservationLayout::current(hw),
        v2::LAYOUT_VERSION => v2::layout(hw),
        other => {
            return Err(err(format!(
                "unknown layout `{other}`: expected {} or {}",
                observation::LAYOUT_VERSION,
                v2::LAYOUT_VERSION
            )));
        }
    };
    let json = serde_json::to_string(&l).map_err(err)?;
    py.import("json")?.call_method1("loads", (json,))
}

/// The v2 training environment (`corral-obs-v2`, decisions at events): `sim::event_env`.
///
/// `step(actions)` returns a dict of numpy arrays — `obs`, `masks`, `deciding` (whose
/// action the next step uses), `rewards`, `dt_s` (simulated seconds covered: discount
/// with `gamma ** dt_s`), `terminated`, `truncated`, `final_obs` — and `episodes`.
/// `teacher_actions("plan" | "sca")` labels the deciding rows (DAgger).
#[pyclass(unsendable, module = "corral._corral")]
struct EventVecEnv {
    inner: EventEnv,
    config: EnvConfig,
    reward: TimeReward,
    n_worlds: usize,
}

#[pymethods]
impl EventVecEnv {
    #[new]
    #[pyo3(signature = (mode, n_worlds, conditions = vec!["C".to_string()], seed = 0, time_limit_s = 300.0, partner = "sca", profile = "improved", per_second = -1.0 / 60.0, contained = 0.1, escaped = -0.2, decision_period_s = v2::DECISION_PERIOD_S))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        mode: &str,
        n_worlds: usize,
        conditions: Vec<String>,
        seed: u64,
        time_limit_s: f64,
        partner: &str,
        profile: &str,
        per_second: f64,
        contained: f64,
        escaped: f64,
        decision_period_s: f64,
    ) -> PyResult<Self> {
        let model = profile.parse::<Profile>().map_err(err)?.params();
        let world = model.world.clone();
        let mode = match mode {
            "sp" => Mode::SelfPlay,
            "hs" if partner == "humanlike" => Mode::HumanLike,
            "hs" => Mode::HumanSensitive { partner: partner.parse::<PolicyKind>().map_err(err)? },
            other => return Err(err(format!("unknown mode `{other}`: expected sp or hs"))),
        };
        let mut rows = Vec::new();
        for c in &conditions {
            rows.extend(load_conditions(c, &world)?);
        }
        let config = EnvConfig {
            mode,
            conditions: rows,
            time_limit_s,
            seed,
            world,
            dpmp: model.dpmp,
            selection: model.selection,
            reward: RewardParams::default(),
        };
        let reward = TimeReward { per_second, contained, escaped };
        let inner = EventEnv::with_period(config.clone(), reward.clone(), n_worlds, decision_period_s).map_err(err)?;
        Ok(Self { inner, config, reward, n_worlds })
    }

    /// The learned herders' "keep or switch" period, s (write it into the card).
    #[getter]
    fn decision_period_s(&self) -> f64 {
        self.inner.decision_period_s()
    }

    #[getter]
    fn n_agents(&self) -> usize {
        self.inner.n_agents()
    }

    #[getter]
    fn agents_per_world(&self) -> usize {
        self.inner.agents_per_world()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        v2::OBS_DIM
    }

    /// Restarts every world (a new seed gives new episode draws).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<Bound<'py, PyDict>> {
        self.config.seed = seed.unwrap_or_else(|| self.config.seed.wrapping_add(0x9E37_79B9_7F4A_7C15));
        let plan = self.inner.teacher_plan().clone();
        let period = self.inner.decision_period_s();
        self.inner = EventEnv::with_period(self.config.clone(), self.reward.clone(), self.n_worlds, period).map_err(err)?;
        self.inner.set_teacher_plan(plan);
        self.observe(py)
    }

    /// The teacher `plan`'s settings, as JSON (`PlanParams`; `others_yield` is the mode's).
    #[getter]
    fn get_teacher_plan(&self) -> PyResult<String> {
        serde_json::to_string(self.inner.teacher_plan()).map_err(err)
    }

    /// Sets the teacher `plan`'s settings from JSON (fields left out keep their defaults;
    /// an unknown field is refused), e.g. `{"samples": 4, "rollout_noise": 0.5}`.
    #[setter]
    fn set_teacher_plan(&mut self, json: &str) -> PyResult<()> {
        let params: PlanParams = serde_json::from_str(json).map_err(|e| err(format!("teacher_plan: {e}")))?;
        if params.samples == 0 || params.samples > 64 || !(0.0..=10.0).contains(&params.rollout_noise) {
            return Err(err("teacher_plan: samples must be 1..=64 and rollout_noise 0..=10"));
        }
        self.inner.set_teacher_plan(params);
        Ok(())
    }

    /// `obs`, `masks`, `deciding` of every row.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (obs, masks, deciding) = self.inner.observe_all();
        let d = PyDict::new(py);
        d.set_item("obs", rows(py, &obs))?;
        d.set_item("masks", rows(py, &masks))?;
        d.set_item("deciding", Array1::from(deciding).into_pyarray(py))?;
        Ok(d)
    }

    /// Applies the deciding rows' actions and runs to the next decision (see the class).
    fn step<'py>(&mut self, py: Python<'py>, actions: PyReadonlyArray1<'py, i64>) -> PyResult<Bound<'py, PyDict>> {
        let actions: Vec<usize> = actions
            .as_array()
            .iter()
            .map(|&a| usize::try_from(a).map_err(|_| err(format!("action {a} out of range 0..{N_ACTIONS}"))))
            .collect::<PyResult<_>>()?;
        let out = py.detach(|| self.inner.step(&actions)).map_err(err)?;
        let finals: Vec<[f32; v2::OBS_DIM]> = out.final_obs.iter().map(|o| o.unwrap_or([0.0; v2::OBS_DIM])).collect();
        let episodes = PyList::empty(py);
        for e in &out.episodes {
            let d = PyDict::new(py);
            d.set_item("world", e.world)?;
            d.set_item("contained", e.contained)?;
            d.set_item("duration_s", e.duration_s)?;
            d.set_item("steps", e.steps)?;
            d.set_item("return", e.ret)?;
            episodes.append(d)?;
        }
        let d = PyDict::new(py);
        d.set_item("obs", rows(py, &out.obs))?;
        d.set_item("masks", rows(py, &out.masks))?;
        d.set_item("deciding", Array1::from(out.deciding).into_pyarray(py))?;
        d.set_item("rewards", Array1::from(out.rewards).into_pyarray(py))?;
        d.set_item("dt_s", Array1::from(out.dt_s).into_pyarray(py))?;
        d.set_item("terminated", Array1::from(out.terminated).into_pyarray(py))?;
        d.set_item("truncated", Array1::from(out.truncated).into_pyarray(py))?;
        d.set_item("final_obs", rows(py, &finals))?;
        d.set_item("episodes", episodes)?;
        Ok(d)
    }

    /// The teacher's ("plan" or "sca") choice for every deciding row, as actions (0 for
    /// rows not deciding), on the scene each row sees.
    fn teacher_actions<'py>(&mut self, py: Python<'py>, teacher: &str) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let t = parse_teacher(teacher)?;
        let a: Vec<i64> = py.detach(|| self.inner.teacher_actions(t)).into_iter().map(|a| a as i64).collect();
        Ok(Array1::from(a).into_pyarray(py))
    }

    /// `teacher_actions`, and what every action costs by the teacher, s (float32, rows x
    /// actions): for "plan" each TA's rollout cost (`Planner::plan_with_costs`), for
    /// "sca" 0 for its choice and 1 otherwise; `inf` where the mask forbids and on rows
    /// not deciding. One set of rollouts gives both.
    #[allow(clippy::type_complexity)]
    fn teacher_labels<'py>(
        &mut self,
        py: Python<'py>,
        teacher: &str,
    ) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f32>>)> {
        let t = parse_teacher(teacher)?;
        let (a, c) = py.detach(|| self.inner.teacher_labels(t));
        let a: Vec<i64> = a.into_iter().map(|a| a as i64).collect();
        let rows = c.len();
        let c = Array2::from_shape_vec((rows, N_ACTIONS), c.into_iter().flatten().collect()).map_err(err)?;
        Ok((Array1::from(a).into_pyarray(py), c.into_pyarray(py)))
    }
}

fn parse_teacher(name: &str) -> PyResult<Teacher> {
    match name {
        "plan" => Ok(Teacher::Plan),
        "sca" => Ok(Teacher::Sca),
        other => Err(err(format!("unknown teacher `{other}`: expected plan or sca"))),
    }
}

// ---- Offline analysis (`corral.analysis`): the 36 policies, DTW, single-herder runs ----

fn offline_params(engagement_radius: f64, collinear_deg: f64, cz_radius: f64) -> OfflineParams {
    OfflineParams { engagement_radius, collinear_deg, cz_radius }
}

/// A trial record from `herders (ticks, H, 2)`, `targets (ticks, T, 2)` and optionally
/// `contained (ticks, T)`.
fn trial_record(
    herders: &PyReadonlyArray3<'_, f64>,
    targets: &PyReadonlyArray3<'_, f64>,
    contained: Option<&PyReadonlyArray2<'_, bool>>,
) -> PyResult<TrialRecord> {
    let (h, t) = (herders.as_array(), targets.as_array());
    if h.shape()[2] != 2 || t.shape()[2] != 2 || h.shape()[0] != t.shape()[0] {
        return Err(err(format!(
            "herders (ticks, H, 2) and targets (ticks, T, 2) expected, got {:?} and {:?}",
            h.shape(),
            t.shape()
        )));
    }
    let hv: Vec<f64> = h.iter().copied().collect();
    let tv: Vec<f64> = t.iter().copied().collect();
    let cv: Vec<bool> = match contained {
        Some(c) => {
            let c = c.as_array();
            if c.shape() != [t.shape()[0], t.shape()[1]] {
                return Err(err(format!("contained must be (ticks, T) = {:?}, got {:?}", &t.shape()[..2], c.shape())));
            }
            c.iter().copied().collect()
        }
        None => Vec::new(),
    };
    TrialRecord::from_xy(h.shape()[1], t.shape()[1], &hv, &tv, cv).map_err(err)
}

/// The 36 offline policies (SPEC §5.2) in canonical order, one dict each: `name`, `label`
/// (table 5.1's wording), `timing`, `extremum`, `measure`, `collinear`.
#[pyfunction]
fn offline_policies<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
    let out = PyList::empty(py);
    for p in OfflinePolicy::all() {
        let d = PyDict::new(py);
        d.set_item("name", p.name())?;
        d.set_item("label", p.label())?;
        d.set_item("timing", format!("{:?}", p.timing).to_lowercase())?;
        d.set_item("extremum", format!("{:?}", p.extremum).to_lowercase())?;
        d.set_item("measure", format!("{:?}", p.measure).to_lowercase())?;
        d.set_item("collinear", p.collinear)?;
        out.append(d)?;
    }
    Ok(out)
}

/// Herder `herder`'s engagement order: TAs in the order it first came within
/// `engagement_radius` of them.
#[pyfunction]
#[pyo3(signature = (herders, targets, herder = 0, engagement_radius = 10.0))]
fn engagement_order(
    herders: PyReadonlyArray3<'_, f64>,
    targets: PyReadonlyArray3<'_, f64>,
    herder: usize,
    engagement_radius: f64,
) -> PyResult<Vec<usize>> {
    let r = trial_record(&herders, &targets, None)?;
    if herder >= r.n_herders() {
        return Err(err(format!("herder {herder} out of range ({} herders)", r.n_herders())));
    }
    Ok(r.engagement_order(herder, engagement_radius))
}

/// Every offline policy's predicted order for herder `herder` of one trial: `{name: [TA, ...]}`.
#[pyfunction]
#[pyo3(signature = (herders, targets, contained = None, herder = 0, engagement_radius = 10.0, collinear_deg = 18.9, cz_radius = 4.0))]
#[allow(clippy::too_many_arguments)]
fn predict_orders<'py>(
    py: Python<'py>,
    herders: PyReadonlyArray3<'py, f64>,
    targets: PyReadonlyArray3<'py, f64>,
    contained: Option<PyReadonlyArray2<'py, bool>>,
    herder: usize,
    engagement_radius: f64,
    collinear_deg: f64,
    cz_radius: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let r = trial_record(&herders, &targets, contained.as_ref())?;
    if herder >= r.n_herders() {
        return Err(err(format!("herder {herder} out of range ({} herders)", r.n_herders())));
    }
    let params = offline_params(engagement_radius, collinear_deg, cz_radius);
    let d = PyDict::new(py);
    for p in OfflinePolicy::all() {
        d.set_item(p.name(), offline::predict(p, &r, herder, &params))?;
    }
    Ok(d)
}

/// Scores the 36 policies over `trials`, each a tuple `(herders, targets, contained or None,
/// herder, observed order or None)` (None: the record's engagement order). Returns
/// `{"trials": n, "other": n, "policies": [{name, label, non_exclusive, exclusive}, ...]}`
/// ranked as table 5.1, and `"predictions"`: per trial `{name: order}` and `"observed"`.
#[pyfunction]
#[pyo3(signature = (trials, engagement_radius = 10.0, collinear_deg = 18.9, cz_radius = 4.0))]
#[allow(clippy::type_complexity)]
fn score_offline<'py>(
    py: Python<'py>,
    trials: Vec<(
        PyReadonlyArray3<'py, f64>,
        PyReadonlyArray3<'py, f64>,
        Option<PyReadonlyArray2<'py, bool>>,
        usize,
        Option<Vec<usize>>,
    )>,
    engagement_radius: f64,
    collinear_deg: f64,
    cz_radius: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let params = offline_params(engagement_radius, collinear_deg, cz_radius);
    let mut records = Vec::with_capacity(trials.len());
    for (h, t, c, herder, _) in &trials {
        let r = trial_record(h, t, c.as_ref())?;
        if *herder >= r.n_herders() {
            return Err(err(format!("herder {herder} out of range ({} herders)", r.n_herders())));
        }
        records.push(r);
    }
    let policies = OfflinePolicy::all();
    let wanted: Vec<(usize, Option<Vec<usize>>)> = trials.iter().map(|t| (t.3, t.4.clone())).collect();
    let (scores, predictions, observed) = py.detach(|| {
        let scored: Vec<ScoredTrial> =
            records.iter().zip(wanted).map(|(r, (herder, observed))| ScoredTrial { record: r, herder, observed }).collect();
        let predictions = offline::predict_all(&policies, &scored, &params);
        let observed: Vec<Vec<usize>> = scored
            .iter()
            .map(|t| t.observed.clone().unwrap_or_else(|| t.record.engagement_order(t.herder, params.engagement_radius)))
            .collect();
        (offline::score_predictions(&policies, &predictions, &observed), predictions, observed)
    });
    let out = PyDict::new(py);
    out.set_item("trials", scores.trials)?;
    out.set_item("other", scores.other)?;
    let ranked = PyList::empty(py);
    for s in &scores.policies {
        let d = PyDict::new(py);
        d.set_item("name", s.policy.name())?;
        d.set_item("label", s.policy.label())?;
        d.set_item("non_exclusive", s.non_exclusive)?;
        d.set_item("exclusive", s.exclusive)?;
        ranked.append(d)?;
    }
    out.set_item("policies", ranked)?;
    let preds = PyList::empty(py);
    for per_trial in &predictions {
        let d = PyDict::new(py);
        for (p, order) in policies.iter().zip(per_trial) {
            d.set_item(p.name(), order.clone())?;
        }
        preds.append(d)?;
    }
    out.set_item("predictions", preds)?;
    out.set_item("observed", observed)?;
    Ok(out)
}

/// DTW between `a (n, d)` and `b (m, d)`: the sum of Euclidean distances along the optimal
/// alignment (appendix A.4, the `similaritymeasures.dtw` convention).
#[pyfunction]
fn dtw(py: Python<'_>, a: PyReadonlyArray2<'_, f64>, b: PyReadonlyArray2<'_, f64>) -> PyResult<f64> {
    let (a, b) = (a.as_array(), b.as_array());
    if a.shape()[1] != b.shape()[1] || a.shape()[1] == 0 {
        return Err(err(format!("a (n, d) and b (m, d) with the same d > 0 expected, got {:?} and {:?}", a.shape(), b.shape())));
    }
    let dim = a.shape()[1];
    let fa: Vec<f64> = a.iter().copied().collect();
    let fb: Vec<f64> = b.iter().copied().collect();
    Ok(py.detach(|| offline::dtw_flat(&fa, &fb, dim)))
}

/// Distance of each point of `points (n, 2)` to the polyline `path (m, 2)` (see
/// `corral_sim::offline::distance_to_polyline`).
#[pyfunction]
fn distance_to_path<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    path: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (p, q) = (points.as_array(), path.as_array());
    if p.shape()[1] != 2 || q.shape()[1] != 2 {
        return Err(err(format!("points (n, 2) and path (m, 2) expected, got {:?} and {:?}", p.shape(), q.shape())));
    }
    let pv: Vec<f64> = p.iter().copied().collect();
    let qv: Vec<f64> = q.iter().copied().collect();
    let d = py.detach(|| offline::distance_to_polyline_xy(&pv, &qv));
    Ok(Array1::from(d).into_pyarray(py))
}

/// `params` (as JSON) with the fields of the dict `overrides` replaced (unknown names are an error).
fn with_overrides(
    py: Python<'_>,
    mut params: serde_json::Value,
    overrides: Option<&Bound<'_, PyAny>>,
    what: &str,
) -> PyResult<serde_json::Value> {
    let Some(o) = overrides else { return Ok(params) };
    let json: String = py.import("json")?.call_method1("dumps", (o,))?.extract()?;
    let o: serde_json::Value = serde_json::from_str(&json).map_err(err)?;
    let (Some(base), Some(o)) = (params.as_object_mut(), o.as_object()) else {
        return Err(err(format!("{what} overrides must be a dict")));
    };
    for (k, val) in o {
        if !base.contains_key(k) {
            return Err(err(format!(
                "unknown {what} parameter `{k}` (known: {})",
                base.keys().cloned().collect::<Vec<_>>().join(", ")
            )));
        }
        base.insert(k.clone(), val.clone());
    }
    Ok(params)
}

/// Runs one trial of `conditions` (as in `VecEnv`: "A", "B", "C" or a path) row
/// `trial_id` with an AA (policy `policy`) in the first herder slot only, with the DPMP
/// parameters `dpmp` (a dict of overrides of the defaults — the row's own parameters are
/// ignored), from `start` (x, y) and `heading_deg` (Unity yaw) when given, else the row's.
/// Returns `{"herder": (ticks+1, 2), "targets": (ticks+1, T, 2), "contained": (ticks+1, T),
/// "outcome", "duration_s", "path_length_m", "dpmp"}`: every tick from the start state on.
#[pyfunction]
#[pyo3(signature = (conditions, trial_id, dpmp = None, start = None, heading_deg = None, time_limit_s = None, policy = "sca", selection = None, seed = 0))]
#[allow(clippy::too_many_arguments)]
fn simulate_herder<'py>(
    py: Python<'py>,
    conditions: &str,
    trial_id: u32,
    dpmp: Option<Bound<'py, PyAny>>,
    start: Option<(f64, f64)>,
    heading_deg: Option<f64>,
    time_limit_s: Option<f64>,
    policy: &str,
    selection: Option<Bound<'py, PyAny>>,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let world = WorldParams::default();
    let rows = load_conditions(conditions, &world)?;
    let cond = rows.iter().find(|c| c.trial_id == trial_id).ok_or_else(|| err(format!("{conditions}: no trial {trial_id}")))?;
    let first = cond.herders.first().ok_or_else(|| err(format!("{conditions}: trial {trial_id} has no herder slot")))?;
    let dpmp: DpmpParams = serde_json::from_value(with_overrides(
        py,
        serde_json::to_value(DpmpParams::default()).map_err(err)?,
        dpmp.as_ref(),
        "dpmp",
    )?)
    .map_err(err)?;
    let selection: SelectionParams = serde_json::from_value(with_overrides(
        py,
        serde_json::to_value(SelectionParams::default()).map_err(err)?,
        selection.as_ref(),
        "selection",
    )?)
    .map_err(err)?;
    let kind: PolicyKind = policy.parse().map_err(err)?;
    let mut pos = first.pos;
    if let Some((x, y)) = start {
        (pos.x, pos.y) = (x, y);
    }
    let heading = heading_deg.map_or(first.heading, f64::to_radians);
    let setup = TrialSetup {
        herders: vec![HerderSetup {
            pos,
            heading,
            controller: Controller::Artificial {
                dpmp: dpmp.clone(),
                selection: selection.clone(),
                selector: Box::new(Heuristic::new(kind, &selection)),
            },
        }],
        targets: cond.targets.clone(),
        time_limit_s: time_limit_s.unwrap_or(cond.trial_length_s),
        seed,
    };
    let n_t = cond.targets.len();
    let (herder, targets, contained, outcome, duration, path) = py.detach(|| {
        let mut w = World::new(setup, world);
        let (mut herder, mut targets, mut contained) = (Vec::new(), Vec::new(), Vec::new());
        let mut record = |w: &World| {
            let h = w.herders()[0].pos;
            herder.extend([h.x, h.y]);
            for t in w.targets() {
                targets.extend([t.pos.x, t.pos.y]);
                contained.push(t.contained);
            }
        };
        record(&w);
        let outcome = loop {
            let out = w.step();
            record(&w);
            if let Some(o) = out {
                break o;
            }
        };
        (herder, targets, contained, outcome, w.time(), w.path_lengths()[0])
    });
    let n = herder.len() / 2;
    let d = PyDict::new(py);
    d.set_item("herder", Array2::from_shape_vec((n, 2), herder).expect("n x 2").into_pyarray(py))?;
    d.set_item("targets", Array3::from_shape_vec((n, n_t, 2), targets).expect("n x T x 2").into_pyarray(py))?;
    d.set_item("contained", Array2::from_shape_vec((n, n_t), contained).expect("n x T").into_pyarray(py))?;
    d.set_item("outcome", if outcome == Outcome::Contained { "contained" } else { "timeout" })?;
    d.set_item("duration_s", duration)?;
    d.set_item("path_length_m", path)?;
    d.set_item("dpmp", py.import("json")?.call_method1("loads", (serde_json::to_string(&dpmp).map_err(err)?,))?)?;
    Ok(d)
}

/// `{file name: text}` of every condition file the simulator ships (`corral_sim::shipped`,
/// from the thesis' `reference-data/conditions/`), as compiled in: `corral.analysis.refdata`
/// reads the reference data from here, so it is there wherever the package is installed.
#[pyfunction]
fn shipped_condition_files() -> BTreeMap<&'static str, &'static str> {
    corral_sim::shipped::CONDITION_FILES.into_iter().collect()
}

/// `{iniExperimentA trial id: text}` of the shipped mean human trajectories
/// (`MEAN_HUMAN_Trial_ID_NN.csv`: index, P1xpos, P1zpos), as compiled in.
#[pyfunction]
fn shipped_mean_trajectories() -> BTreeMap<u32, &'static str> {
    corral_sim::shipped::MEAN_TRAJECTORY_TRIALS
        .into_iter()
        .map(|id| (id, corral_sim::shipped::mean_trajectory(id).expect("every listed trial has its mean trajectory")))
        .collect()
}

#[pymodule]
fn _corral(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<VecEnv>()?;
    m.add_class::<EventVecEnv>()?;
    m.add_class::<OnnxPolicy>()?;
    m.add_function(wrap_pyfunction!(run_trials, m)?)?;
    m.add_function(wrap_pyfunction!(play_trials, m)?)?;
    m.add_function(wrap_pyfunction!(layout, m)?)?;
    m.add_function(wrap_pyfunction!(check_decision_period, m)?)?;
    m.add_function(wrap_pyfunction!(offline_policies, m)?)?;
    m.add_function(wrap_pyfunction!(engagement_order, m)?)?;
    m.add_function(wrap_pyfunction!(predict_orders, m)?)?;
    m.add_function(wrap_pyfunction!(score_offline, m)?)?;
    m.add_function(wrap_pyfunction!(dtw, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_herder, m)?)?;
    m.add_function(wrap_pyfunction!(distance_to_path, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_condition_files, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_mean_trajectories, m)?)?;
    m.add("HAS_ONNX", HAS_ONNX)?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("N_ACTIONS", N_ACTIONS)?;
    m.add("CARD_FORMAT", corral_sim::card::CARD_FORMAT)?;
    m.add("LAYOUT_VERSION", observation::LAYOUT_VERSION)?;
    m.add("LAYOUT_VERSION_V2", v2::LAYOUT_VERSION)?;
    m.add("OBS_DIM_V2", v2::OBS_DIM)?;
    m.add("DECISION_PERIOD_S", v2::DECISION_PERIOD_S)?;
    Ok(())
}
