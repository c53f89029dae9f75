//! `corral-sim`: the herding world of the thesis, pure and deterministic.
//!
//! # Layout
//! - [`params`]: every number of the model (`WorldParams`, `DpmpParams`, `SelectionParams`).
//! - [`geom`]: angles in the Unity convention (from +y, clockwise), wrapping, bearings.
//! - [`world`]: `World` — field, target agents (eq. 3.1), herders, trial rules, events.
//! - [`dpmp`]: the artificial herder's heading dynamics (eq. 6.1) and stopping rule.
//! - [`selection`]: the `TargetSelector` trait and the heuristics SCA, SCD, SA, SD, DCZ.
//! - [`conditions`]: the original condition files, with located errors.
//! - [`headless`]: run a trial with AAs in every slot and summarise it.
//!
//! No I/O, no clock, no async: the same setup and seed give the same bits.

pub mod conditions;
pub mod dpmp;
pub mod geom;
pub mod headless;
pub mod params;
pub mod selection;
pub mod world;

pub use conditions::{ConditionError, ConditionSet, TrialCondition, parse_conditions};
pub use params::{DpmpParams, SelectionParams, WorldParams};
pub use selection::{Heuristic, PolicyKind, Scene, TargetSelector};
pub use world::{Controller, Event, Herder, HerderKind, HerderSetup, HumanInput, Outcome, TargetAgent, TimedEvent, TrialSetup, World};
