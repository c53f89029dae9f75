//! The rules, pure of sockets and databases: what a room request means, what a study file
//! says and who is assigned what, the texts participants read, policies by name, bounds.
//!
//! May import: `corral_sim`, `corral_protocol`, std and plain data crates. Never tokio,
//! sqlx or axum (`tests/tests/it/layers.rs`), nor any other layer of this crate.

pub mod attention;
pub mod conditions;
pub mod content;
pub mod decisions;
pub mod flow;
pub mod limits;
pub mod metrics;
pub mod phase;
pub mod policies;
pub mod rooms;
pub mod studies;
pub mod trials;
