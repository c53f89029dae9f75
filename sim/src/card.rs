//! A learned policy's card: the JSON file shipped beside each ONNX model (DESIGN,
//! `models/`). It says what the network expects (the observation layout), what its
//! outputs mean, how it was trained and how it scored, and carries the model's SHA-256
//! so a card never describes another file.

use crate::observation::ObservationLayout;
use serde::{Deserialize, Serialize};

/// Name of the card format.
pub const CARD_FORMAT: &str = "corral-policy-card-v1";

/// The card of one ONNX target-selection policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// [`CARD_FORMAT`].
    pub format: String,
    /// Short name (`hs-drl`, `sp-drl`, ...).
    pub name: String,
    /// How it was trained: `sp` (self-play) or `hs` (beside a heuristic AA).
    pub mode: String,
    /// What the network's input holds.
    pub observation: ObservationLayout,
    /// Name of the ONNX input (float32 `[batch, dim]`).
    pub input: String,
    /// Name of the ONNX output (float32 `[batch, actions]`: unnormalised logits).
    pub output: String,
    /// ONNX opset the exporter was pinned to.
    pub opset: u32,
    /// SHA-256 of the ONNX file, lowercase hex.
    pub sha256: String,
    /// Training configuration and summary (algorithm, steps, seed, reward, wall time,
    /// learning curve), as the trainer wrote it.
    #[serde(default)]
    pub training: serde_json::Value,
    /// Evaluation results (success rate, median completion, agreement with SCA).
    #[serde(default)]
    pub evaluation: serde_json::Value,
}

/// The card path for a model path: `models/hs-drl.onnx` -> `models/hs-drl.card.json`.
pub fn card_path(model: &str) -> String {
    let stem = model.strip_suffix(".onnx").unwrap_or(model);
    format!("{stem}.card.json")
}

#[cfg(test)]
mod tests {
    #[test]
    fn card_sits_beside_the_model() {
        assert_eq!(super::card_path("models/hs-drl.onnx"), "models/hs-drl.card.json");
        assert_eq!(super::card_path("m"), "m.card.json");
    }
}
