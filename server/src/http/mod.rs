//! The web side: the one route table ([`routes`]), the app state shared by handlers
//! ([`state`]), admin login and API, the participant flow's pages, the WebSocket
//! connection ([`ws`]) and the embedded web client.
//!
//! May import: [`crate::runtime`], [`crate::files`], [`crate::db`], [`crate::core`], axum.
//! Not `cli`.
//!
//! # Order of the files
//! The files of `http/` name each other one way only (`tests/tests/it/layers.rs` fails on a
//! circle): the route table on top, the handlers in the middle, what they share below.
//!
//! ```text
//! routes ──► admin_api ──► admin, participants ──► request ──► state
//!    └─────► ws, web ─────────────────────────────────────────┘
//!                                                          error (names none)
//! ```
//!
//! - [`routes`]: the route table and the anonymous rooms API; names every handler.
//! - [`admin_api`] (the admin's data) names [`admin`] (its session, the audit log) and
//!   [`participants`] (a study as the flow loads and previews it).
//! - [`admin`], [`participants`], [`ws`], [`web`]: handlers; none names another.
//! - [`request`]: what handlers share about a request and its answer (the caller's
//!   address, 429s, body rejections, cookies, `no-store`).
//! - [`state`]: [`state::App`] and what it holds (config, rooms, tokens and their seat
//!   holders, limiters); names no other file. [`error`]: [`crate::Error`] as a response; names none
//!   either.

pub mod admin;
pub mod admin_api;
pub mod error;
pub mod participants;
pub mod request;
pub mod routes;
pub mod state;
pub mod web;
pub mod ws;
