//! The web side: the one route table ([`routes`]), the app state shared by handlers
//! ([`state`]), admin login and API, the participant flow's pages, the WebSocket
//! connection ([`ws`]) and the embedded web client.
//!
//! May import: [`crate::runtime`], [`crate::files`], [`crate::db`], [`crate::core`], axum.
//! Not `cli`.

pub mod admin;
pub mod admin_api;
pub mod error;
pub mod participants;
pub mod routes;
pub mod state;
pub mod web;
pub mod ws;
