//! The original condition files the server offers by name: those shipped in `sim`
//! ([`corral_sim::shipped`]), so the server runs anywhere.

use corral_sim::{ConditionSet, WorldParams};

/// `(name, text)` of every shipped condition file.
pub const EMBEDDED: [(&str, &str); 5] = corral_sim::shipped::CONDITION_FILES;

/// The iniExperimentA trials that have a mean human trajectory (ch. 4's training set).
pub const MEAN_TRAJECTORY_TRIALS: [u32; 12] = corral_sim::shipped::MEAN_TRAJECTORY_TRIALS;

/// The mean human trajectory of iniExperimentA trial `id`.
pub fn mean_trajectory(id: u32) -> Option<&'static str> {
    corral_sim::shipped::mean_trajectory(id)
}

/// An embedded condition file by name (with or without `.csv`).
pub fn embedded(name: &str, params: &WorldParams) -> Option<ConditionSet> {
    corral_sim::shipped::conditions(name, params)
}
