//! The reads of `corral export` (and of the admin export): trials with their room, tick
//! rows in chunks, events, seat holders, participants, study files. Rows are
//! [`sqlx::FromRow`] structs; the tick layout is [`crate::db::store::TickRecord`].

use crate::Result;
use crate::db::Pool;
use crate::db::store::TickRecord;

/// A trial row with its room, as exported.
#[derive(sqlx::FromRow, Debug, Clone)]
pub struct TrialInfo {
    pub id: i64,
    pub room_id: i64,
    pub trial_index: i64,
    pub condition_source: String,
    pub condition_trial_id: i64,
    pub seed: i64,
    pub time_limit_s: Option<f64>,
    pub agents: String,
    pub outcome: String,
    pub end_reason: Option<String>,
    pub started_at: String,
    pub ended_at: Option<String>,
    pub duration_s: Option<f64>,
    pub ticks: Option<i64>,
    /// The model's parameters as the room recorded them (`profile`, `world`, `overrides`).
    pub params: String,
    pub room_kind: String,
    pub purpose: String,
    pub study_id: Option<i64>,
    pub block_index: Option<i64>,
    pub block_name: Option<String>,
    pub block_kind: Option<String>,
}

impl TrialInfo {
    /// Finished as the task defines it: contained or timed out (imports: not_contained).
    pub fn finished(&self) -> bool {
        matches!(self.outcome.as_str(), "contained" | "timeout" | "not_contained")
    }
}

/// An event row.
#[derive(sqlx::FromRow, Debug, Clone)]
pub struct EventRow {
    pub id: i64,
    pub room_id: i64,
    pub trial_id: Option<i64>,
    pub tick: Option<i64>,
    pub at: String,
    pub kind: String,
    /// JSON.
    pub data: String,
}

/// A seat's attention report for a trial (`trial_attention`).
#[derive(sqlx::FromRow, Debug, Clone, PartialEq)]
pub struct AttentionRow {
    pub trial_id: i64,
    pub herder: i64,
    pub observed_s: f64,
    pub hidden_s: f64,
    pub hidden_count: i64,
    pub blur_s: f64,
    pub blur_count: i64,
    pub pointer_lock_lost: i64,
    pub longest_idle_s: f64,
    pub frames: i64,
    pub fps_median: f64,
    pub fps_p5: f64,
    pub longest_frame_ms: f64,
    pub keyboard_layout: String,
    pub flags: String,
    pub received_at: String,
}

/// Every attention report, by trial and seat, handed to `f` one at a time.
pub async fn for_each_attention(pool: &Pool, mut f: impl FnMut(AttentionRow) -> Result<()>) -> Result<()> {
    use futures_util::TryStreamExt;
    let mut rows = sqlx::query_as::<_, AttentionRow>(
        "SELECT trial_id, herder, observed_s, hidden_s, hidden_count, blur_s, blur_count, pointer_lock_lost, longest_idle_s, \
         frames, fps_median, fps_p5, longest_frame_ms, keyboard_layout, flags, received_at FROM trial_attention ORDER BY trial_id, herder",
    )
    .fetch(pool);
    while let Some(r) = rows.try_next().await? {
        f(r)?;
    }
    Ok(())
}

/// A seat some participant held.
#[derive(sqlx::FromRow, Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeatHolder {
    pub room_id: i64,
    pub herder: i64,
    pub participant_id: i64,
}

/// A participant row, as exported.
#[derive(sqlx::FromRow, Debug, Clone)]
pub struct ParticipantRow {
    pub id: i64,
    pub corral_study: Option<i64>,
    pub slot_id: Option<i64>,
    pub session_index: Option<i64>,
    /// JSON: `session`, `aa_condition`, `swap`.
    pub assignment: Option<String>,
    pub entry: String,
    pub prolific_pid: Option<String>,
    pub study_id: Option<String>,
    pub session_id: Option<String>,
    pub step: String,
    pub consent_at: Option<String>,
    /// JSON.
    pub demographics: Option<String>,
    pub outcome: Option<String>,
    pub completion_code: Option<String>,
    pub comments: Option<String>,
    pub language: Option<String>,
    pub created_at: String,
    pub ended_at: Option<String>,
}

/// Whether study `id` exists.
pub async fn study_exists(pool: &Pool, id: i64) -> Result<bool> {
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM studies WHERE id = ?").bind(id).fetch_one(pool).await?;
    Ok(n > 0)
}

/// Whether room `id` exists.
pub async fn room_exists(pool: &Pool, id: i64) -> Result<bool> {
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM rooms WHERE id = ?").bind(id).fetch_one(pool).await?;
    Ok(n > 0)
}

/// Every trial with its room, in id order.
pub async fn trials(pool: &Pool) -> Result<Vec<TrialInfo>> {
    Ok(sqlx::query_as(
        "SELECT t.id, t.room_id, t.trial_index, t.condition_source, t.condition_trial_id, t.seed, t.time_limit_s, t.agents, t.outcome, \
         t.end_reason, t.started_at, t.ended_at, t.duration_s, t.ticks, t.params, r.kind AS room_kind, r.purpose, r.study_id, \
         r.block_index, r.block_name, r.block_kind FROM trials t JOIN rooms r ON r.id = t.room_id ORDER BY t.id",
    )
    .fetch_all(pool)
    .await?)
}

/// Up to `limit` ticks of `trial` after tick `after`, in order (empty: no more), as the
/// store reads them ([`crate::db::store::read_ticks`]).
pub async fn tick_chunk(pool: &Pool, trial: i64, after: i64, limit: i64) -> Result<Vec<TickRecord>> {
    crate::db::store::read_ticks(pool, trial, after, limit.max(0) as usize).await
}

/// Every event in id order, handed to `f` one at a time (streamed: the events table may
/// be large).
pub async fn for_each_event(pool: &Pool, mut f: impl FnMut(EventRow) -> Result<()>) -> Result<()> {
    use futures_util::TryStreamExt;
    let mut events =
        sqlx::query_as::<_, EventRow>("SELECT id, room_id, trial_id, tick, at, kind, data FROM events ORDER BY id").fetch(pool);
    while let Some(e) = events.try_next().await? {
        f(e)?;
    }
    Ok(())
}

/// Every seat a participant held, by room and herder.
pub async fn seat_holders(pool: &Pool) -> Result<Vec<SeatHolder>> {
    Ok(sqlx::query_as(
        "SELECT room_id, herder, participant_id FROM seats WHERE participant_id IS NOT NULL ORDER BY room_id, herder",
    )
    .fetch_all(pool)
    .await?)
}

/// Every participant, in id order.
pub async fn participants(pool: &Pool) -> Result<Vec<ParticipantRow>> {
    Ok(sqlx::query_as(
        "SELECT id, corral_study, slot_id, session_index, assignment, entry, prolific_pid, study_id, session_id, step, consent_at, \
         demographics, outcome, completion_code, comments, language, created_at, ended_at FROM participants ORDER BY id",
    )
    .fetch_all(pool)
    .await?)
}

/// The study file (TOML) of study `id`, if there is one.
pub async fn study_file(pool: &Pool, id: i64) -> Result<Option<String>> {
    let file: Option<(String,)> = sqlx::query_as("SELECT file FROM studies WHERE id = ?").bind(id).fetch_optional(pool).await?;
    Ok(file.map(|(f,)| f))
}
