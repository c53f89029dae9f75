//! `corral-sim`: the herding world of the thesis, pure and deterministic.
//!
//! # Layout
//! - [`params`]: every number of the model (`WorldParams`, `DpmpParams`, `SelectionParams`),
//!   the named rule sets (`Profile`: thesis, improved) and their precedence (`ModelParams`).
//! - [`geom`]: angles in the Unity convention (from +y, clockwise), wrapping, bearings.
//! - [`world`]: `World` — field, target agents (eq. 3.1), herders, trial rules, events.
//! - [`dpmp`]: the artificial herder's heading dynamics (eq. 6.1) and stopping rule.
//! - [`controller`]: `AaController` — the artificial herder's decision clock and DPMP
//!   step, run by `World` for every AA and by `corral bot` from the protocol's snapshots.
//! - [`selection`]: the `TargetSelector` trait and the heuristics SCA, SCD, SA, SD, DCZ.
//! - [`conditions`]: the original condition files, with located errors.
//! - [`headless`]: run a trial with AAs in every slot and summarise it.
//! - [`humanlike`]: the human-like herder (table 5.1's choice mix, a reaction delay,
//!   heading noise), a stand-in for the thesis' participants.
//! - [`plan`]: the planning selector `plan` (rollouts of every candidate on a copy of the field).
//! - [`card`]: the JSON card shipped beside each ONNX model.
//! - [`observation`]: what a learned policy sees (layout `corral-obs-v1`) and may do.
//! - [`env`]: the vectorised training environment (one step = one 0.25 s decision).
//! - `onnx` (feature `onnx`): a learned policy as a `TargetSelector`, run by tract.
//!
//! No I/O, no clock, no async: the same setup and seed give the same bits.

pub mod card;
pub mod conditions;
pub mod controller;
pub mod dpmp;
pub mod env;
pub mod event_env;
pub mod geom;
pub mod headless;
pub mod humanlike;
pub mod observation;
pub mod offline;
#[cfg(feature = "onnx")]
pub mod onnx;
pub mod params;
pub mod plan;
pub mod selection;
pub mod shipped;
pub mod world;

pub use conditions::{ConditionError, ConditionSet, TrialCondition, parse_conditions};
pub use controller::{AaController, DecisionClock, Steer};
pub use params::{
    DpmpParams, ModelParams, ParamError, Profile, RewardParams, SelectionParams, TICK_HZ, TICK_MS, TICK_S, TICK_US, WorldParams,
};
pub use selection::{Heuristic, PolicyKind, Scene, TargetSelector};
pub use world::{
    Controller, Event, Herder, HerderKind, HerderSetup, HumanInput, Outcome, TargetAgent, TimedEvent, TrialSetup, World,
};
