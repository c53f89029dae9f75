//! `corral prune`: deletes what no study owns — the demo room's logged trials
//! (`--log-demo`) or the anonymous API's rooms (`public`) — and never a study's room, an
//! admin's, an import, or a room still open.
//!
//! One transaction per trial and one per room (each `BEGIN IMMEDIATE`, short), so a
//! running server's tick writer waits milliseconds, not the whole prune. Freed pages are
//! reused by later writes; `vacuum` also shrinks the file (`VACUUM`: it holds the write
//! lock while it runs, so with the server stopped or in a quiet hour).

use crate::Result;
use crate::db::Pool;

/// Which rooms a prune deletes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PruneKind {
    /// The always-on demo room's (`purpose = 'demo'`).
    Demo,
    /// The anonymous room API's (`purpose = 'public'`).
    Anonymous,
}

impl PruneKind {
    fn purpose(self) -> &'static str {
        match self {
            PruneKind::Demo => "demo",
            PruneKind::Anonymous => "public",
        }
    }
}

/// What a prune deleted (or, in a dry run, would delete).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PruneReport {
    pub rooms: u64,
    pub trials: u64,
    pub ticks: u64,
    pub events: u64,
    pub client_samples: u64,
    /// Free pages in the file afterwards × page size: space later writes reuse (0 after
    /// `vacuum`, which gives it back to the file system).
    pub free_bytes: u64,
    /// The file's size in pages × page size afterwards.
    pub file_bytes: u64,
    pub dry_run: bool,
}

/// The rooms a prune of `kind` takes: ended, no study's, created before `before`
/// (RFC 3339, compared as text like every timestamp of the log) if given.
const ROOMS: &str = "SELECT id FROM rooms WHERE purpose = ?1 AND study_id IS NULL AND ended_at IS NOT NULL \
                     AND (?2 IS NULL OR created_at < ?2) ORDER BY id";

/// Deletes (or counts, with `dry_run`) the rooms of `kind` and everything logged of them.
/// `progress(rooms done, rooms)` after each room.
pub async fn prune(
    pool: &Pool,
    kind: PruneKind,
    before: Option<&str>,
    dry_run: bool,
    vacuum: bool,
    mut progress: impl FnMut(u64, u64),
) -> Result<PruneReport> {
    let rooms: Vec<(i64,)> = sqlx::query_as(ROOMS).bind(kind.purpose()).bind(before).fetch_all(pool).await?;
    let mut r = PruneReport { dry_run, ..Default::default() };
    let total = rooms.len() as u64;
    for (done, (room,)) in rooms.into_iter().enumerate() {
        let trials: Vec<(i64, i64)> = sqlx::query_as(
            "SELECT t.id, COALESCE((SELECT tick_rows FROM trial_log l WHERE l.trial_id = t.id), 0) FROM trials t WHERE t.room_id = ?",
        )
        .bind(room)
        .fetch_all(pool)
        .await?;
        for (trial, ticks) in trials {
            r.trials += 1;
            r.ticks += ticks as u64;
            if dry_run {
                let (n,): (i64,) =
                    sqlx::query_as("SELECT COUNT(*) FROM events WHERE trial_id = ?").bind(trial).fetch_one(pool).await?;
                r.events += n as u64;
                continue;
            }
            let mut tx = crate::db::begin_write(pool).await?;
            sqlx::query("DELETE FROM tick_chunks WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?;
            sqlx::query("DELETE FROM trial_log WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?;
            sqlx::query("DELETE FROM trial_attention WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?;
            r.events += sqlx::query("DELETE FROM events WHERE trial_id = ?").bind(trial).execute(&mut *tx).await?.rows_affected();
            sqlx::query("DELETE FROM trials WHERE id = ?").bind(trial).execute(&mut *tx).await?;
            tx.commit().await?;
        }
        if dry_run {
            let (e,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM events WHERE room_id = ? AND trial_id IS NULL")
                .bind(room)
                .fetch_one(pool)
                .await?;
            let (c,): (i64,) =
                sqlx::query_as("SELECT COUNT(*) FROM client_samples WHERE room_id = ?").bind(room).fetch_one(pool).await?;
            r.events += e as u64;
            r.client_samples += c as u64;
        } else {
            let mut tx = crate::db::begin_write(pool).await?;
            r.events += sqlx::query("DELETE FROM events WHERE room_id = ?").bind(room).execute(&mut *tx).await?.rows_affected();
            r.client_samples +=
                sqlx::query("DELETE FROM client_samples WHERE room_id = ?").bind(room).execute(&mut *tx).await?.rows_affected();
            sqlx::query("DELETE FROM seats WHERE room_id = ?").bind(room).execute(&mut *tx).await?;
            sqlx::query("DELETE FROM rooms WHERE id = ?").bind(room).execute(&mut *tx).await?;
            tx.commit().await?;
        }
        r.rooms += 1;
        progress(done as u64 + 1, total);
    }
    if vacuum && !dry_run {
        sqlx::query("VACUUM").execute(pool).await?;
    }
    let (pages, free, size): (i64, i64, i64) = sqlx::query_as(
        "SELECT (SELECT page_count FROM pragma_page_count), (SELECT freelist_count FROM pragma_freelist_count), (SELECT page_size FROM pragma_page_size)",
    )
    .fetch_one(pool)
    .await?;
    r.free_bytes = (free * size) as u64;
    r.file_bytes = (pages * size) as u64;
    Ok(r)
}
