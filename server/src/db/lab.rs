//! What the admin pages read and write: trials and their replay, participants, the
//! audit log, studies and their slots.

use crate::Result;
use crate::db::Pool;
use crate::db::store::now_iso;

/// One line of the trials list (newest first).
#[derive(Debug, sqlx::FromRow)]
pub struct TrialLine {
    pub id: i64,
    pub room_id: i64,
    pub trial_index: i64,
    pub condition_source: String,
    pub condition_trial_id: i64,
    pub outcome: String,
    pub duration_s: Option<f64>,
    pub ticks: Option<i64>,
    /// JSON: the herders' provenance.
    pub agents: String,
}

/// The latest 500 trials.
pub async fn trials(pool: &Pool) -> Result<Vec<TrialLine>> {
    Ok(sqlx::query_as(
        "SELECT id, room_id, trial_index, condition_source, condition_trial_id, outcome, duration_s, ticks, agents \
         FROM trials ORDER BY id DESC LIMIT 500",
    )
    .fetch_all(pool)
    .await?)
}

/// A trial as the replay shows it.
#[derive(Debug, sqlx::FromRow)]
pub struct TrialMeta {
    pub room_id: i64,
    pub condition_source: String,
    pub condition_trial_id: i64,
    pub outcome: String,
    pub duration_s: Option<f64>,
    pub agents: String,
}

/// One logged event (`data` is JSON).
#[derive(Debug, sqlx::FromRow)]
pub struct EventLine {
    pub tick: Option<i64>,
    pub kind: String,
    pub data: String,
}

/// Trial `id`: what it was, every tick and every event (None: no such trial).
pub async fn replay(pool: &Pool, id: i64) -> Result<Option<(TrialMeta, Vec<crate::db::store::TickRecord>, Vec<EventLine>)>> {
    // One read transaction: the three reads see the same log.
    let mut tx = pool.begin().await?;
    let meta: Option<TrialMeta> = sqlx::query_as(
        "SELECT room_id, condition_source, condition_trial_id, outcome, duration_s, agents FROM trials WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(&mut *tx)
    .await?;
    let Some(meta) = meta else { return Ok(None) };
    let ticks = crate::db::store::trial_ticks(&mut *tx, id).await?;
    let events =
        sqlx::query_as("SELECT tick, kind, data FROM events WHERE trial_id = ? ORDER BY id").bind(id).fetch_all(&mut *tx).await?;
    tx.commit().await?;
    Ok(Some((meta, ticks, events)))
}

/// One participant as the admin list shows them.
#[derive(Debug, sqlx::FromRow)]
pub struct ParticipantLine {
    pub id: i64,
    pub flow: Option<String>,
    pub entry: Option<String>,
    pub prolific_pid: Option<String>,
    pub step: Option<String>,
    pub consent_at: Option<String>,
    pub demographics: Option<String>,
    pub outcome: Option<String>,
    pub completion_code: Option<String>,
    pub created_at: Option<String>,
    pub ended_at: Option<String>,
    pub language: Option<String>,
    pub corral_study: Option<i64>,
    pub session_index: Option<i64>,
    pub assignment: Option<String>,
    /// The room they are in, or the last they played in.
    pub room: Option<i64>,
}

/// The latest 1000 participants.
pub async fn participants(pool: &Pool) -> Result<Vec<ParticipantLine>> {
    Ok(sqlx::query_as(
        "SELECT p.id, p.flow, p.entry, p.prolific_pid, p.step, p.consent_at, p.demographics, p.outcome, p.completion_code, p.created_at, \
         p.ended_at, p.language, p.corral_study, p.session_index, p.assignment, \
         COALESCE(p.room_id, (SELECT MAX(s.room_id) FROM seats s WHERE s.participant_id = p.id)) AS room \
         FROM participants p ORDER BY p.id DESC LIMIT 1000",
    )
    .fetch_all(pool)
    .await?)
}

/// A participant's attention reports, summed: (participant, trials, flagged, hidden s,
/// every flag as `a,b,a`).
pub async fn participant_attention(pool: &Pool) -> Result<Vec<(i64, i64, i64, f64, Option<String>)>> {
    Ok(sqlx::query_as(
        "SELECT s.participant_id, COUNT(*), SUM(a.flags != ''), SUM(a.hidden_s), GROUP_CONCAT(NULLIF(a.flags, ''), ',') \
         FROM trial_attention a JOIN trials t ON t.id = a.trial_id JOIN seats s ON s.room_id = t.room_id AND s.herder = a.herder \
         WHERE s.participant_id IS NOT NULL GROUP BY s.participant_id",
    )
    .fetch_all(pool)
    .await?)
}

/// One audit log entry (`detail` is JSON).
#[derive(Debug, sqlx::FromRow)]
pub struct AuditLine {
    pub id: i64,
    pub admin_id: Option<i64>,
    pub at: String,
    pub action: String,
    pub detail: String,
}

/// The latest 500 audit entries.
pub async fn audit_log(pool: &Pool) -> Result<Vec<AuditLine>> {
    Ok(sqlx::query_as("SELECT id, admin_id, at, action, detail FROM audit_log ORDER BY id DESC LIMIT 500")
        .fetch_all(pool)
        .await?)
}

/// Stores a study file an admin created; its id.
pub async fn create_study(pool: &Pool, name: &str, source: &str, file: &str, seed: u64, admin_id: i64) -> Result<i64> {
    let r = sqlx::query("INSERT INTO studies (name, source, file, seed, created_at, created_by) VALUES (?, ?, ?, ?, ?, ?)")
        .bind(name)
        .bind(source)
        .bind(file)
        .bind(seed as i64)
        .bind(now_iso())
        .bind(admin_id)
        .execute(pool)
        .await?;
    Ok(r.last_insert_rowid())
}

/// One study of the list, with how many participants entered it.
#[derive(Debug, sqlx::FromRow)]
pub struct StudyLine {
    pub id: i64,
    pub name: String,
    pub source: String,
    pub created_at: String,
    pub participants: i64,
}

/// Every study's name by id (the live monitor's room labels: a handful of rows).
pub async fn study_names(pool: &Pool) -> Result<std::collections::HashMap<i64, String>> {
    let rows: Vec<(i64, String)> = sqlx::query_as("SELECT id, name FROM studies").fetch_all(pool).await?;
    Ok(rows.into_iter().collect())
}

/// Every study, newest first.
pub async fn studies(pool: &Pool) -> Result<Vec<StudyLine>> {
    Ok(sqlx::query_as(
        "SELECT s.id, s.name, s.source, s.created_at, (SELECT COUNT(*) FROM participants p WHERE p.corral_study = s.id) AS participants \
         FROM studies s ORDER BY s.id DESC",
    )
    .fetch_all(pool)
    .await?)
}

/// An assignment given to a participant of a study.
#[derive(Debug, sqlx::FromRow)]
pub struct GivenLine {
    pub id: i64,
    pub session_index: i64,
    pub step: String,
    /// JSON.
    pub assignment: String,
}

/// A study's slot.
#[derive(Debug, sqlx::FromRow)]
pub struct SlotLine {
    pub id: i64,
    pub starts_at: f64,
    pub ends_at: f64,
    pub capacity: i64,
    pub link_token: String,
}

/// A study's given assignments (by session) and its slots (by start).
pub async fn study_sessions(pool: &Pool, study: i64) -> Result<(Vec<GivenLine>, Vec<SlotLine>)> {
    let mut tx = pool.begin().await?;
    let given = sqlx::query_as(
        "SELECT id, session_index, step, assignment FROM participants WHERE corral_study = ? AND session_index IS NOT NULL ORDER BY session_index",
    )
    .bind(study)
    .fetch_all(&mut *tx)
    .await?;
    let slots =
        sqlx::query_as("SELECT id, starts_at, ends_at, capacity, link_token FROM slots WHERE study_id = ? ORDER BY starts_at")
            .bind(study)
            .fetch_all(&mut *tx)
            .await?;
    tx.commit().await?;
    Ok((given, slots))
}

/// Stores a new slot; its id.
pub async fn create_slot(pool: &Pool, study: i64, starts_at: f64, ends_at: f64, capacity: u32, token: &str) -> Result<i64> {
    let r = sqlx::query(
        "INSERT INTO slots (study_id, starts_at, ends_at, capacity, link_token, created_at) VALUES (?, ?, ?, ?, ?, ?)",
    )
    .bind(study)
    .bind(starts_at)
    .bind(ends_at)
    .bind(capacity as i64)
    .bind(token)
    .bind(now_iso())
    .execute(pool)
    .await?;
    Ok(r.last_insert_rowid())
}
