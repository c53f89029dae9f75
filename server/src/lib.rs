//! `corral-server`: everything with I/O — the `corral` binary's subcommands.
//!
//! # Layers
//! Each folder is a layer and may import only the layers below it (and `corral_sim`,
//! `corral_protocol`), and inside a folder the files import each other one way only (no
//! circles; `http`'s order is in its module doc); `tests/tests/it/layers.rs` fails when one
//! does not:
//!
//! ```text
//! cli ──► http ──► runtime ──► db ──► core ──► sim, protocol
//!            └───► files ──────┘
//! ```
//!
//! - [`core`]: the rules, pure of sockets and databases: room kinds and requests → specs,
//!   policies by name, study files and assignments, participant-facing content, bounds,
//!   metric definitions. No tokio, sqlx or axum.
//! - [`db`]: SQLite — every SQL statement, the rows it reads and writes, migrations,
//!   crash recovery and the batched tick writer.
//! - [`runtime`]: what runs: the 50 Hz clock, room tasks, seat input queues, health.
//! - [`files`]: the log as files — export formats, codebook, tables, plots, import.
//! - [`http`]: the one route table, app state, handlers, the WebSocket connection.
//! - [`cli`]: the `corral` subcommands; `serve` is the composition root.
//! - [`error`]: the crate's one error type (with its HTTP response).

pub mod cli;
pub mod core;
pub mod db;
pub mod error;
pub mod files;
pub mod http;
pub mod runtime;

pub use error::{Error, Result};
