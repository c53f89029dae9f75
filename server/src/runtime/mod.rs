//! What runs while the server serves: the shared 50 Hz clock, one task per room (ticks,
//! trial lifecycle, pause/resume, logging), each seat's input queue, and room health.
//!
//! May import: [`crate::db`], [`crate::core`], tokio. Not axum or sqlx (statements live in
//! `db`), nor `http`/`files`/`cli`.

pub mod clock;
pub mod health;
pub mod inputs;
pub mod room;
