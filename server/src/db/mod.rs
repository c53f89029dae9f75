//! SQLite: every SQL statement of the server, the rows it reads and writes, migrations,
//! crash recovery and the batched tick writer.
//!
//! May import: [`crate::core`], sqlx, tokio (the writer task). Not axum, nor the layers
//! above.

pub mod admin;
pub mod store;
pub mod studies;
