//! SQLite: every SQL statement of the server, the rows it reads and writes, migrations,
//! crash recovery and the batched tick writer.
//!
//! May import: [`crate::core`], sqlx, tokio (the writer task). Not axum, nor the layers
//! above.

/// The database handle the layers above pass around (so they need not name sqlx).
pub type Pool = sqlx::SqlitePool;

pub mod admin;
pub mod export;
pub mod import;
pub mod lab;
pub mod participants;
pub mod rooms;
pub mod store;
pub mod studies;
