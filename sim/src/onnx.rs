//! A learned target-selection policy (SPEC §6) as a [`TargetSelector`], run by tract.
//!
//! [`OnnxModel::load`] takes the model's bytes and its card (the caller reads the files:
//! `sim` does no I/O) and refuses, with a message saying what to fix, a card in another
//! format or layout, a card whose SHA-256 is not the model's, and a network whose input
//! or output shape does not fit the layout. The loaded plan is shared (`Arc`) by every
//! selector built from it.
//!
//! Inference is a fixed-size MLP, so its time is bounded by the model itself; the server
//! times it at load and refuses a model too slow for the tick. If a run still fails (or
//! returns non-finite logits), the selector keeps its last decision and records the
//! error for [`TargetSelector::take_error`]; the tick goes on.

use crate::card::{CARD_FORMAT, ModelCard};
use crate::observation::{self, LAYOUT_VERSION, N_ACTIONS, OBS_DIM, action_target, masked_argmax, v2};
use crate::selection::{Scene, TargetSelector};
use sha2::{Digest, Sha256};
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// Why a model was refused.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The card is not valid JSON of the card format.
    #[error("model card: {0}")]
    Card(String),
    /// The card's SHA-256 is not the model file's.
    #[error(
        "model card says sha256 {card} but the model file's is {file}: the card describes another model (re-export both together)"
    )]
    Hash { card: String, file: String },
    /// The observation layout or action count does not match this build.
    #[error(
        "model was trained on observation layout {0}; this build encodes {LAYOUT_VERSION} ({OBS_DIM} features) and corral-obs-v2 (88 features), both with {N_ACTIONS} actions"
    )]
    Layout(String),
    /// The network's input or output shape is wrong.
    #[error("model shape: {0}")]
    Shape(String),
    /// tract could not read or optimise the network.
    #[error("model: {0}")]
    Onnx(String),
}

type Plan = Arc<TypedSimplePlan>;

/// Which observation layout a model reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// `corral-obs-v1`: decides at every 0.25 s decision tick.
    V1,
    /// `corral-obs-v2`: decides at events ([`v2::EventClock`]), keeps its target between.
    V2,
}

const _: () = assert!(v2::OBS_DIM == 88, "the Layout error message names 88 features");

impl Layout {
    /// The layout a card's version names, if this build knows it.
    pub fn from_version(version: &str) -> Option<Self> {
        match version {
            LAYOUT_VERSION => Some(Self::V1),
            v2::LAYOUT_VERSION => Some(Self::V2),
            _ => None,
        }
    }

    /// Features of one observation.
    pub fn dim(self) -> usize {
        match self {
            Self::V1 => OBS_DIM,
            Self::V2 => v2::OBS_DIM,
        }
    }
}

/// A loaded, checked policy network.
pub struct OnnxModel {
    plan: Plan,
    card: ModelCard,
    layout: Layout,
    decision_period_s: Option<f64>,
}

impl OnnxModel {
    /// Parses and checks `card_json`, checks `bytes` against it and builds the plan.
    pub fn load(bytes: &[u8], card_json: &str) -> Result<Arc<Self>, ModelError> {
        let card: ModelCard = serde_json::from_str(card_json).map_err(|e| ModelError::Card(e.to_string()))?;
        if card.format != CARD_FORMAT {
            return Err(ModelError::Card(format!("format `{}`, expected `{CARD_FORMAT}`", card.format)));
        }
        let file = hex::encode(Sha256::digest(bytes));
        if !card.sha256.eq_ignore_ascii_case(&file) {
            return Err(ModelError::Hash { card: card.sha256.clone(), file });
        }
        let obs = &card.observation;
        let layout =
            Layout::from_version(&obs.version).filter(|l| l.dim() == obs.dim && obs.actions.len() == N_ACTIONS).ok_or_else(
                || ModelError::Layout(format!("{} ({} features, {} actions)", obs.version, obs.dim, obs.actions.len())),
            )?;
        let decision_period_s = match (layout, obs.decision_period_s) {
            (Layout::V1, None) => None,
            (Layout::V1, Some(_)) => {
                return Err(ModelError::Card(format!(
                    "decision_period_s applies to {} only; a {LAYOUT_VERSION} model decides at every decision tick",
                    v2::LAYOUT_VERSION
                )));
            }
            (Layout::V2, p) => Some(v2::check_period(p.unwrap_or(v2::DECISION_PERIOD_S)).map_err(ModelError::Card)?),
        };
        let dim = layout.dim();
        let onnx_err = |e: TractError| ModelError::Onnx(format!("{e:#}"));
        let model = tract_onnx::onnx().model_for_read(&mut std::io::Cursor::new(bytes)).map_err(onnx_err)?;
        // The declared input: rank 2, features last; the batch axis may be a symbol, which
        // tract keeps (each decision runs with batch 1). An undeclared input gets [1, dim].
        let declared = model.input_fact(0).map_err(onnx_err)?.clone();
        let model = match declared.shape.concretize() {
            Some(shape) => {
                let last = shape.last().and_then(|d| d.to_i64().ok());
                if shape.len() != 2 || last != Some(dim as i64) {
                    return Err(ModelError::Shape(format!("input is {shape:?}; the layout needs [batch, {dim}]")));
                }
                model.with_input_fact(0, declared.with_datum_type(f32::datum_type())).map_err(onnx_err)?
            }
            None => model.with_input_fact(0, f32::fact([1, dim]).into()).map_err(onnx_err)?,
        };
        let model =
            model.into_optimized().map_err(|e| ModelError::Shape(format!("cannot run with input [batch, {dim}]: {e:#}")))?;
        let out = model.output_fact(0).map_err(onnx_err)?;
        let dims: Vec<Option<i64>> = out.shape.iter().map(|d| d.to_i64().ok()).collect();
        if out.datum_type != f32::datum_type() || dims.len() != 2 || dims[1] != Some(N_ACTIONS as i64) {
            return Err(ModelError::Shape(format!(
                "output is {:?} {:?}; the policy must return float32 logits [batch, {N_ACTIONS}]",
                out.datum_type, out.shape
            )));
        }
        let plan = model.into_runnable().map_err(onnx_err)?;
        Ok(Arc::new(Self { plan, card, layout, decision_period_s }))
    }

    /// A v2 model's "keep or switch" period, s (its card's, else
    /// [`v2::DECISION_PERIOD_S`]); `None` for a v1 model.
    pub fn decision_period_s(&self) -> Option<f64> {
        self.decision_period_s
    }

    /// The card it was loaded with.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The observation layout it reads.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Features of one observation ([`Layout::dim`]).
    pub fn obs_dim(&self) -> usize {
        self.layout.dim()
    }

    /// The logits for one observation (of [`OnnxModel::obs_dim`] features).
    pub fn logits(&self, obs: &[f32]) -> Result<[f32; N_ACTIONS], String> {
        if obs.len() != self.obs_dim() {
            return Err(format!("observation of {} features; the model reads {}", obs.len(), self.obs_dim()));
        }
        let input = tract_ndarray::Array2::from_shape_vec((1, obs.len()), obs.to_vec()).map_err(|e| e.to_string())?;
        let out = self.plan.run(tvec!(Tensor::from(input).into()));
        clear_upper_state();
        let out = out.map_err(|e| format!("{e:#}"))?;
        let view = out[0].to_plain_array_view::<f32>().map_err(|e| format!("{e:#}"))?;
        let mut logits = [0f32; N_ACTIONS];
        for (l, v) in logits.iter_mut().zip(view.iter()) {
            *l = *v;
        }
        if logits.iter().any(|v| !v.is_finite()) {
            return Err(format!("non-finite logits {logits:?}"));
        }
        Ok(logits)
    }

    /// The policy's action for one observation and mask (deterministic: masked argmax).
    pub fn act(&self, obs: &[f32], mask: &observation::ActionMask) -> Result<usize, String> {
        Ok(masked_argmax(&self.logits(obs)?, mask))
    }
}

/// Clears the upper halves of the vector registers after tract's kernels: left dirty,
/// they slow every later SSE instruction of the thread (the simulation's own code) and of
/// the threads it starts, which inherit the state (a room's `plan` thread ran its
/// rollouts 20 times slower beside learned-model rooms).
fn clear_upper_state() {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx")]
        fn zeroupper() {
            std::arch::x86_64::_mm256_zeroupper();
        }
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU has AVX (checked just above).
            unsafe { zeroupper() }
        }
    }
}

/// A [`TargetSelector`] backed by an [`OnnxModel`].
pub struct OnnxSelector {
    model: Arc<OnnxModel>,
    /// Shown in provenance and logs: `onnx:<name>@<sha256 prefix>`.
    name: String,
    /// Field half width, m: the observation's position scale.
    half_width: f64,
    /// The last failure not yet taken by the world.
    error: Option<String>,
    /// v2: when to decide.
    clock: v2::EventClock,
    /// Inferences run ([`TargetSelector::inferences`]).
    inferences: u64,
}

impl OnnxSelector {
    /// A selector for a field of half width `half_width`; refused when the model was
    /// trained on another field size (its positions would be scaled differently).
    pub fn new(model: Arc<OnnxModel>, half_width: f64) -> Result<Self, ModelError> {
        Self::with_dt(model, half_width, crate::params::WorldParams::default().dt)
    }

    /// [`OnnxSelector::new`] for a world ticking every `dt` s (a v2 model's clock, checking
    /// every [`OnnxModel::decision_period_s`]).
    pub fn with_dt(model: Arc<OnnxModel>, half_width: f64, dt: f64) -> Result<Self, ModelError> {
        let scale = model.card.observation.position_scale;
        if (scale - half_width).abs() > 1e-9 {
            return Err(ModelError::Layout(format!(
                "{} for a field of half width {scale} m, but this field's is {half_width} m",
                model.card.observation.version
            )));
        }
        let name = format!("onnx:{}@{}", model.card.name, &model.card.sha256[..12.min(model.card.sha256.len())]);
        let clock = v2::EventClock::with_period(dt, model.decision_period_s.unwrap_or(v2::DECISION_PERIOD_S));
        Ok(Self { model, name, half_width, error: None, clock, inferences: 0 })
    }
}

impl TargetSelector for OnnxSelector {
    fn guarded(&self) -> bool {
        true
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        let result = match self.model.layout {
            Layout::V1 => {
                let obs = observation::encode(scene, current, self.half_width);
                self.inferences += 1;
                self.model.act(&obs, &observation::mask(scene)).map(action_target)
            }
            Layout::V2 => {
                // Between events a v2 policy keeps its target (no inference).
                let Some(reason) = self.clock.check(scene, current) else {
                    return current;
                };
                let (obs, slots) = v2::encode(scene, current, reason, self.half_width);
                self.inferences += 1;
                self.model.act(&obs, &v2::mask(scene, &slots)).map(|a| v2::action_target(a, &slots))
            }
        };
        match result {
            Ok(target) => target,
            Err(e) => {
                self.error = Some(e);
                current
            }
        }
    }

    fn take_error(&mut self) -> Option<String> {
        self.error.take()
    }

    fn inferences(&self) -> Option<u64> {
        Some(self.inferences)
    }
}
