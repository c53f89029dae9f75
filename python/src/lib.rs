//! `corral._corral`: the Python face of `corral-sim`. Thin: numpy in and out, every
//! rule lives in `sim` (`env`, `observation`, `onnx`, `headless`), so Python trains and
//! evaluates against exactly the simulator the server runs.

use corral_sim::card::card_path;
use corral_sim::env::{EnvConfig, Mode, VecEnv as SimVecEnv};
use corral_sim::headless::{artificial_world, run_trial};
use corral_sim::observation::{self, N_ACTIONS, OBS_DIM, ObservationLayout};
use corral_sim::onnx::{OnnxModel, OnnxSelector};
use corral_sim::{
    DpmpParams, Heuristic, Outcome, PolicyKind, RewardParams, Scene, SelectionParams, TargetSelector, TrialCondition,
    WorldParams, parse_conditions,
};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::{Arc, Mutex};

fn err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The shipped condition files by their short names (`A`, `B`, `C`), `random:N[:SEED]`, or a path.
fn load_conditions(spec: &str, world: &WorldParams) -> PyResult<Vec<TrialCondition>> {
    let (name, text) = match spec {
        "A" => ("iniExperimentA.csv", include_str!("../../reference-data/conditions/iniExperimentA.csv").to_string()),
        "B" => ("iniExperimentB.csv", include_str!("../../reference-data/conditions/iniExperimentB.csv").to_string()),
        "C" => ("iniExperimentC.csv", include_str!("../../reference-data/conditions/iniExperimentC.csv").to_string()),
        random if random.starts_with("random:") => {
            // random:N[:SEED]: fresh two-herder starts (training and validation episodes).
            let mut parts = random.split(':').skip(1);
            let n: usize = parts.next().and_then(|n| n.parse().ok()).ok_or_else(|| err(format!("`{random}`: expected random:N[:SEED]")))?;
            let seed: u64 = parts.next().map_or(Ok(0), |s| s.parse()).map_err(|_| err(format!("`{random}`: SEED must be an integer")))?;
            return Ok(corral_sim::conditions::random_two_herder_rows(n, seed, 300.0).trials);
        }
        path => (path, std::fs::read_to_string(path).map_err(|e| err(format!("{path}: {e}")))?),
    };
    Ok(parse_conditions(name, &text, world).map_err(err)?.trials)
}

fn load_model(path: &str) -> PyResult<Arc<OnnxModel>> {
    let bytes = std::fs::read(path).map_err(|e| err(format!("{path}: {e}")))?;
    let card = card_path(path);
    let card_json = std::fs::read_to_string(&card).map_err(|e| err(format!("{card}: {e} (every model needs its card)")))?;
    OnnxModel::load(&bytes, &card_json).map_err(|e| err(format!("{path}: {e}")))
}

/// Many herding worlds stepped in one call; one step = one 0.25 s decision.
///
/// `mode`: "sp" (both herders learned, 2 agents per world) or "hs" (one learned herder
/// beside `partner`, 1 agent per world). `conditions`: "A", "B", "C" (the shipped
/// condition files) or paths; episodes start from rows drawn uniformly.
#[pyclass(unsendable, module = "corral._corral")]
struct VecEnv {
    inner: SimVecEnv,
    config: EnvConfig,
    n_worlds: usize,
}

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (mode, n_worlds, conditions = vec!["C".to_string()], seed = 0, time_limit_s = 300.0, partner = "sca"))]
    fn new(mode: &str, n_worlds: usize, conditions: Vec<String>, seed: u64, time_limit_s: f64, partner: &str) -> PyResult<Self> {
        let world = WorldParams::default();
        let mode = match mode {
            "sp" => Mode::SelfPlay,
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
            dpmp: DpmpParams::default(),
            selection: SelectionParams::default(),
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
    fn reset<'py>(&mut self, py: Python<'py>, seed: Option<u64>) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<bool>>)> {
        // A new seed, or the next in a fixed sequence: never the same episodes twice.
        self.config.seed = seed.unwrap_or_else(|| self.config.seed.wrapping_add(0x9E37_79B9_7F4A_7C15));
        self.inner = SimVecEnv::new(self.config.clone(), self.n_worlds).map_err(err)?;
        self.observe(py)
    }

    /// Current observations `(n_agents, obs_dim)` and action masks `(n_agents, n_actions)`.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<bool>>)> {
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
        let obs = observations(&obs)?;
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
        let obs = observations(&obs)?;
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

    /// The model's card, as a dict.
    fn card<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(self.model.card()).map_err(err)?;
        py.import("json")?.call_method1("loads", (json,))
    }
}

fn observations(obs: &PyReadonlyArray2<'_, f32>) -> PyResult<Vec<[f32; OBS_DIM]>> {
    let a = obs.as_array();
    if a.shape()[1] != OBS_DIM {
        return Err(err(format!("observations must be (n, {OBS_DIM}), got {:?}", a.shape())));
    }
    Ok(a.rows().into_iter().map(|r| std::array::from_fn(|i| r[i])).collect())
}

/// A selector that counts how often its choices equal SCA's on the same scene.
struct Agreement {
    inner: Box<dyn TargetSelector>,
    sca: Heuristic,
    tally: Arc<Mutex<(u64, u64)>>,
}

impl TargetSelector for Agreement {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        let mine = self.inner.choose(scene, current);
        let sca = self.sca.choose(scene, current);
        let mut t = self.tally.lock().expect("tally");
        t.0 += u64::from(mine == sca);
        t.1 += 1;
        mine
    }
    fn take_error(&mut self) -> Option<String> {
        self.inner.take_error()
    }
}

/// Runs every row of `conditions` once with `policies[i]` in herder slot i ("sca",
/// "scd", "sa", "sd", "dcz" or "onnx:PATH") and returns one dict per trial: outcome,
/// duration, and per slot the share of decisions that agreed with SCA.
#[pyfunction]
#[pyo3(signature = (policies, conditions = "C", time_limit_s = 300.0, seed = 0))]
fn run_trials<'py>(py: Python<'py>, policies: Vec<String>, conditions: &str, time_limit_s: f64, seed: u64) -> PyResult<Bound<'py, PyList>> {
    let world = WorldParams::default();
    let rows = load_conditions(conditions, &world)?;
    let selection = SelectionParams::default();
    let mut models = Vec::new();
    for p in &policies {
        models.push(match p.strip_prefix("onnx:") {
            Some(path) => Some(load_model(path)?),
            None => {
                p.parse::<PolicyKind>().map_err(err)?;
                None
            }
        });
    }
    let out = PyList::empty(py);
    for cond in rows.iter().filter(|c| c.herders.len() == policies.len()) {
        let mut tallies = Vec::new();
        let mut selectors: Vec<Box<dyn TargetSelector>> = Vec::new();
        for (p, m) in policies.iter().zip(&models) {
            let inner: Box<dyn TargetSelector> = match m {
                Some(m) => Box::new(OnnxSelector::new(m.clone(), world.half_width).map_err(err)?),
                None => Box::new(Heuristic::new(p.parse().map_err(err)?, &selection)),
            };
            let tally = Arc::new(Mutex::new((0, 0)));
            tallies.push(tally.clone());
            selectors.push(Box::new(Agreement { inner, sca: Heuristic::new(PolicyKind::Sca, &selection), tally }));
        }
        let w = artificial_world(cond, selectors, &DpmpParams::default(), &selection, &world, time_limit_s, seed);
        let s = py.detach(|| run_trial(cond.trial_id, w, |_| {}));
        let d = PyDict::new(py);
        d.set_item("trial_id", s.trial_id)?;
        d.set_item("contained", s.outcome == Outcome::Contained)?;
        d.set_item("duration_s", s.duration_s)?;
        d.set_item("policies", s.policies)?;
        let agree: Vec<f64> = tallies
            .iter()
            .map(|t| {
                let t = t.lock().expect("tally");
                if t.1 == 0 { f64::NAN } else { t.0 as f64 / t.1 as f64 }
            })
            .collect();
        d.set_item("sca_agreement", agree)?;
        out.append(d)?;
    }
    Ok(out)
}

/// The observation layout this build encodes, as a dict (written into every card).
#[pyfunction]
fn layout<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
    let json = serde_json::to_string(&ObservationLayout::current(WorldParams::default().half_width)).map_err(err)?;
    py.import("json")?.call_method1("loads", (json,))
}

#[pymodule]
fn _corral(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<VecEnv>()?;
    m.add_class::<OnnxPolicy>()?;
    m.add_function(wrap_pyfunction!(run_trials, m)?)?;
    m.add_function(wrap_pyfunction!(layout, m)?)?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("N_ACTIONS", N_ACTIONS)?;
    m.add("CARD_FORMAT", corral_sim::card::CARD_FORMAT)?;
    m.add("LAYOUT_VERSION", observation::LAYOUT_VERSION)?;
    Ok(())
}
