//! The simulator's integration tests, one module per area, in one test binary (one link
//! instead of twelve). The learned-policy modules need the `onnx` feature.

mod conditions;
mod controller;
mod herder;
mod humanlike;
#[cfg(feature = "onnx")]
mod learned;
#[cfg(feature = "onnx")]
mod learned_v2;
mod offline;
mod physics;
mod plan;
mod profiles;
mod reference;
mod walls;
mod watchdog;
