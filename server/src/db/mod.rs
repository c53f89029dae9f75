//! SQLite: every SQL statement of the server, the rows it reads and writes, migrations,
//! crash recovery and the batched tick writer.
//!
//! May import: [`crate::core`], sqlx, tokio (the writer task). Not axum, nor the layers
//! above.

/// The database handle the layers above pass around (so they need not name sqlx).
pub type Pool = sqlx::SqlitePool;

/// Begins a transaction that reads before it writes, holding SQLite's write lock from its
/// first statement (`BEGIN IMMEDIATE`). A deferred transaction that reads first and then
/// writes, while another connection (the tick writer, `corral import`) has committed in
/// between, fails at once with "database is locked" (SQLITE_BUSY_SNAPSHOT: the busy
/// timeout cannot help it); an immediate one waits its turn under the busy timeout.
pub async fn begin_write(pool: &Pool) -> sqlx::Result<sqlx::Transaction<'static, sqlx::Sqlite>> {
    pool.begin_with("BEGIN IMMEDIATE").await
}

pub mod admin;
pub mod backup;
pub mod disk;
pub mod export;
pub mod import;
pub mod lab;
pub mod participants;
pub mod prune;
pub mod rooms;
pub mod store;
pub mod studies;
