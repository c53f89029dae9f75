//! The end-to-end tests of the workspace, one module per area, in one test binary: each
//! file used to be a binary of its own, and each linked the whole server (eleven links and
//! eleven monomorphisations of tokio, axum and sqlx per build). `cargo nextest` still runs
//! every test in its own process.

mod common;

mod admin;
mod attention;
mod backup;
mod decisions;
mod export;
mod flow;
mod hostile;
mod http_types;
mod layers;
mod legacy;
mod netcode;
mod prune;
mod server;
mod studies;
mod study_data;
