//! The writes of `corral import`: one recording as an `imported` room with one trial, its
//! seats and tick rows, and the `imports` row that keys it by the SHA-256 of its bytes —
//! all in one transaction, so a failed file leaves nothing behind. Ids come from the
//! file's shared allocator ([`crate::db::store::reserve_ids`]), so a server may be
//! writing to the same database meanwhile.

use crate::Result;
use crate::db::Pool;
use crate::db::store::{HerderRow, IdTable, TargetRow, TickRecord, insert_ticks, now_iso, reserve_ids};

/// What importing one file did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Imported {
    /// A new trial.
    Trial { room_id: i64, trial_id: i64, ticks: usize },
    /// A header without rows: recorded (so it is not read again), no trial.
    NoRows,
    /// This file (same bytes) was imported before.
    AlreadyImported { room_id: Option<i64>, trial_id: Option<i64> },
}

/// A parsed recording, ready to be written.
#[derive(Debug, Clone)]
pub struct NewImport {
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
    /// The file's name.
    pub file_name: String,
    /// `solo`, `human-human`, `human-aa` or `aa-aa`: what the recording shows.
    pub recorded_kind: String,
    /// `human` / `artificial` per herder.
    pub kinds: Vec<String>,
    /// The condition's trial id (`trialIdentifierNN`).
    pub condition_trial_id: i64,
    /// The trial's index in its session (`trialOrderNN` − 1).
    pub trial_index: i64,
    /// `contained` or `not_contained`.
    pub outcome: String,
    /// Last row's time minus the first's, s.
    pub duration_s: f64,
    /// Per row: the herders, the targets, and the row's time (s).
    pub rows: Vec<(Vec<HerderRow>, Vec<TargetRow>, f64)>,
}

/// Writes `rec` in one transaction (nothing if a file with the same bytes is in already).
pub async fn insert(pool: &Pool, rec: NewImport) -> Result<Imported> {
    let at = now_iso();
    let mut tx = crate::db::begin_write(pool).await?;
    let seen: Option<(Option<i64>, Option<i64>)> = sqlx::query_as("SELECT room_id, trial_id FROM imports WHERE sha256 = ?")
        .bind(&rec.sha256)
        .fetch_optional(&mut *tx)
        .await?;
    if let Some((room_id, trial_id)) = seen {
        return Ok(Imported::AlreadyImported { room_id, trial_id });
    }
    let n = rec.rows.len();
    if n == 0 {
        sqlx::query(
            "INSERT INTO imports (sha256, file_name, room_id, trial_id, rows, imported_at) VALUES (?, ?, NULL, NULL, 0, ?)",
        )
        .bind(&rec.sha256)
        .bind(&rec.file_name)
        .bind(&at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        return Ok(Imported::NoRows);
    }
    let room = reserve_ids(&mut *tx, IdTable::Rooms, 1).await?;
    let trial = reserve_ids(&mut *tx, IdTable::Trials, 1).await?;
    sqlx::query(
        "INSERT INTO rooms (id, kind, purpose, spec, created_at, ended_at, end_reason) VALUES (?, 'imported', 'imported', ?, ?, ?, 'imported')",
    )
    .bind(room)
    .bind(
        serde_json::json!({ "source": rec.file_name, "sha256": rec.sha256, "recorded_kind": rec.recorded_kind }).to_string(),
    )
    .bind(&at)
    .bind(&at)
    .execute(&mut *tx)
    .await?;
    for (i, k) in rec.kinds.iter().enumerate() {
        sqlx::query("INSERT INTO seats (room_id, herder, kind) VALUES (?, ?, ?)")
            .bind(room)
            .bind(i as i64)
            .bind(k)
            .execute(&mut *tx)
            .await?;
    }
    let agents: Vec<serde_json::Value> =
        rec.kinds.iter().enumerate().map(|(i, k)| serde_json::json!({ "herder": i, "kind": k })).collect();
    sqlx::query(
        "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, outcome, end_reason, started_at, ended_at, duration_s, ticks) VALUES (?, ?, ?, ?, ?, 0, NULL, ?, '{}', ?, 'imported', ?, ?, ?, ?)",
    )
    .bind(trial)
    .bind(room)
    .bind(rec.trial_index)
    .bind(&rec.file_name)
    .bind(rec.condition_trial_id)
    .bind(serde_json::Value::Array(agents).to_string())
    .bind(&rec.outcome)
    .bind(&at)
    .bind(&at)
    .bind(rec.duration_s)
    .bind(n.saturating_sub(1) as i64)
    .execute(&mut *tx)
    .await?;
    let ticks: Vec<TickRecord> = rec
        .rows
        .into_iter()
        .enumerate()
        .map(|(tick, (herders, targets, time))| TickRecord {
            trial_id: trial,
            tick: tick as u64,
            herders,
            targets,
            time_s: Some(time),
        })
        .collect();
    insert_ticks(&mut tx, &ticks.iter().collect::<Vec<_>>()).await?;
    sqlx::query("INSERT INTO imports (sha256, file_name, room_id, trial_id, rows, imported_at) VALUES (?, ?, ?, ?, ?, ?)")
        .bind(&rec.sha256)
        .bind(&rec.file_name)
        .bind(room)
        .bind(trial)
        .bind(n as i64)
        .bind(&at)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(Imported::Trial { room_id: room, trial_id: trial, ticks: n })
}
