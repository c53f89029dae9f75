//! The participant flow's records: participants (their step, answers, room and partner),
//! their extra links, and what the flow reads of studies, slots, rooms, seats and events.
//! Each step's write is one statement guarded by the step it leaves (`AND step = ?`:
//! false when another tab moved first); what must happen together is one transaction.

use crate::Result;
use crate::db::store::now_iso;
use sqlx::{SqliteConnection, SqlitePool};

/// One participant as the flow sees them.
#[derive(sqlx::FromRow, Debug, Clone)]
pub struct Participant {
    pub id: i64,
    pub step: String,
    pub room_id: Option<i64>,
    /// Unix seconds they entered the lobby.
    pub lobby_since: Option<f64>,
    pub outcome: Option<String>,
    pub completion_code: Option<String>,
    pub corral_study: Option<i64>,
    pub slot_id: Option<i64>,
    /// Their session's assignment, JSON (given at consent).
    pub assignment: Option<String>,
    pub block_index: i64,
    pub partner_id: Option<i64>,
    /// `link` or `prolific`: a study's redirect is for Prolific participants only.
    pub entry: String,
    pub language: Option<String>,
}

const COLUMNS: &str = "id, step, room_id, lobby_since, outcome, completion_code, corral_study, slot_id, assignment, block_index, partner_id, entry, language";

/// A stored study file: where it came from and its text.
#[derive(sqlx::FromRow, Debug)]
pub struct StudyText {
    pub source: String,
    pub file: String,
}

/// The study file stored as `id`.
pub async fn study_text(pool: &SqlitePool, id: i64) -> Result<Option<StudyText>> {
    Ok(sqlx::query_as("SELECT source, file FROM studies WHERE id = ?").bind(id).fetch_optional(pool).await?)
}

/// Who made a study: `None` if there is no study `id`, `Some(None)` for one no admin made
/// (the demo study).
pub async fn study_creator(pool: &SqlitePool, id: i64) -> Result<Option<Option<i64>>> {
    let r: Option<(Option<i64>,)> =
        sqlx::query_as("SELECT created_by FROM studies WHERE id = ?").bind(id).fetch_optional(pool).await?;
    Ok(r.map(|(c,)| c))
}

/// The participant whose own token, or one of whose extra links, hashes to `token_hash`.
pub async fn by_token(pool: &SqlitePool, token_hash: &str) -> Result<Option<Participant>> {
    Ok(sqlx::query_as(&format!(
        "SELECT {COLUMNS} FROM participants WHERE token_hash = ? OR id = (SELECT participant_id FROM participant_links WHERE token_hash = ?)"
    ))
    .bind(token_hash)
    .bind(token_hash)
    .fetch_optional(pool)
    .await?)
}

/// Participant `id`.
pub async fn by_id(pool: &SqlitePool, id: i64) -> Result<Participant> {
    Ok(sqlx::query_as(&format!("SELECT {COLUMNS} FROM participants WHERE id = ?")).bind(id).fetch_one(pool).await?)
}

/// The Prolific participant `prolific_pid` of Prolific study `study_id` in `flow`, if
/// they came before.
pub async fn returning(pool: &SqlitePool, flow: &str, prolific_pid: &str, study_id: Option<&str>) -> Result<Option<i64>> {
    let r: Option<(i64,)> = sqlx::query_as("SELECT id FROM participants WHERE flow = ? AND prolific_pid = ? AND study_id IS ?")
        .bind(flow)
        .bind(prolific_pid)
        .bind(study_id)
        .fetch_optional(pool)
        .await?;
    Ok(r.map(|(id,)| id))
}

/// Another link (its token's hash) to participant `id`'s record.
pub async fn add_link(pool: &SqlitePool, token_hash: &str, id: i64) -> Result<()> {
    sqlx::query("INSERT INTO participant_links (token_hash, participant_id, created_at) VALUES (?, ?, ?)")
        .bind(token_hash)
        .bind(id)
        .bind(now_iso())
        .execute(pool)
        .await?;
    Ok(())
}

/// A participant on arrival (at `consent`; the session number and assignment come at
/// consent).
#[derive(Debug)]
pub struct NewParticipant<'a> {
    pub token_hash: &'a str,
    pub flow: &'a str,
    /// `link` or `prolific`.
    pub entry: &'a str,
    pub prolific_pid: Option<&'a str>,
    pub study_id: Option<&'a str>,
    pub session_id: Option<&'a str>,
    pub corral_study: Option<i64>,
    pub slot_id: Option<i64>,
    pub language: &'a str,
}

/// Records an arrival.
pub async fn create(pool: &SqlitePool, p: &NewParticipant<'_>) -> Result<()> {
    let now = now_iso();
    sqlx::query(
        "INSERT INTO participants (token_hash, flow, entry, prolific_pid, study_id, session_id, step, created_at, updated_at, corral_study, slot_id, language) VALUES (?, ?, ?, ?, ?, ?, 'consent', ?, ?, ?, ?, ?)",
    )
    .bind(p.token_hash)
    .bind(p.flow)
    .bind(p.entry)
    .bind(p.prolific_pid)
    .bind(p.study_id)
    .bind(p.session_id)
    .bind(&now)
    .bind(&now)
    .bind(p.corral_study)
    .bind(p.slot_id)
    .bind(p.language)
    .execute(pool)
    .await?;
    Ok(())
}

/// The participant holding seat `herder` of room `room` (if a participant does) was seen
/// at `at` (Unix seconds): traffic on a seat's WebSocket counts as presence.
pub async fn seen_on_seat(pool: &SqlitePool, room: i64, herder: u32, at: f64) -> Result<()> {
    sqlx::query(
        "UPDATE participants SET last_seen = MAX(COALESCE(last_seen, 0), ?1) \
         WHERE id = (SELECT participant_id FROM seats WHERE room_id = ?2 AND herder = ?3)",
    )
    .bind(at)
    .bind(room)
    .bind(herder)
    .execute(pool)
    .await?;
    Ok(())
}

/// A participant was seen (`at`, Unix seconds): the lobby pairs only those still here.
pub async fn seen(pool: &SqlitePool, id: i64, at: f64) -> Result<()> {
    sqlx::query("UPDATE participants SET last_seen = ? WHERE id = ?").bind(at).bind(id).execute(pool).await?;
    Ok(())
}

/// Another of the study's languages.
pub async fn set_language(pool: &SqlitePool, id: i64, language: &str) -> Result<()> {
    sqlx::query("UPDATE participants SET language = ?, updated_at = ? WHERE id = ?")
        .bind(language)
        .bind(now_iso())
        .bind(id)
        .execute(pool)
        .await?;
    Ok(())
}

/// "I do not agree" at `consent`: done, `declined`, with its code. False if not at consent.
pub async fn decline(pool: &SqlitePool, id: i64, code: Option<&str>) -> Result<bool> {
    let now = now_iso();
    let r = sqlx::query(
        "UPDATE participants SET step = 'done', outcome = 'declined', completion_code = ?, ended_at = ?, updated_at = ? WHERE id = ? AND step = 'consent'",
    )
    .bind(code)
    .bind(&now)
    .bind(&now)
    .bind(id)
    .execute(pool)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// The next session number of `study` (0 for its first).
pub async fn next_session_index(pool: &SqlitePool, study: i64) -> Result<i64> {
    let (k,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(session_index) + 1, 0) FROM participants WHERE corral_study = ?")
        .bind(study)
        .fetch_one(pool)
        .await?;
    Ok(k)
}

/// "I agree": what consent records with the next step.
#[derive(Debug)]
pub struct Consent<'a> {
    /// The study's session number (kept if one was given before).
    pub session_index: Option<i64>,
    /// The session's assignment, JSON (kept if one was given before).
    pub assignment: Option<&'a str>,
    /// Unix seconds.
    pub last_seen: f64,
    /// The questionnaire or the instructions.
    pub next: &'a str,
}

/// "I agree" at `consent`, in one statement. False if not at consent.
pub async fn consent(pool: &SqlitePool, id: i64, c: &Consent<'_>) -> Result<bool> {
    let now = now_iso();
    let r = sqlx::query(
        "UPDATE participants SET consent_at = ?, session_index = COALESCE(session_index, ?), assignment = COALESCE(assignment, ?), last_seen = ?, step = ?, updated_at = ? WHERE id = ? AND step = 'consent'",
    )
    .bind(&now)
    .bind(c.session_index)
    .bind(c.assignment)
    .bind(c.last_seen)
    .bind(c.next)
    .bind(&now)
    .bind(id)
    .execute(pool)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// The questionnaire's answers (JSON) at `demographics`; the instructions next. False if
/// not at the questionnaire.
pub async fn save_demographics(pool: &SqlitePool, id: i64, answers: &str) -> Result<bool> {
    let r = sqlx::query(
        "UPDATE participants SET demographics = ?, step = 'instructions', updated_at = ? WHERE id = ? AND step = 'demographics'",
    )
    .bind(answers)
    .bind(now_iso())
    .bind(id)
    .execute(pool)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// The instructions read; the controls check next. False if not at the instructions.
pub async fn read_instructions(pool: &SqlitePool, id: i64) -> Result<bool> {
    let r = sqlx::query("UPDATE participants SET step = 'controls', updated_at = ? WHERE id = ? AND step = 'instructions'")
        .bind(now_iso())
        .bind(id)
        .execute(pool)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// The controls check passed: the lobby next, or, with `practice`, the seat in the first
/// practice room; one transaction. False (nothing written) if not at the controls check.
pub async fn pass_controls(pool: &SqlitePool, id: i64, practice: Option<&Seat<'_>>) -> Result<bool> {
    let now = now_iso();
    let mut tx = pool.begin().await?;
    let r = sqlx::query(
        "UPDATE participants SET controls_ok_at = ?, step = 'lobby', block_index = 0, updated_at = ? WHERE id = ? AND step = 'controls'",
    )
    .bind(&now)
    .bind(&now)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    if r.rows_affected() != 1 {
        return Ok(false);
    }
    if let Some(seat) = practice {
        assign_seat(&mut tx, seat).await?;
    }
    tx.commit().await?;
    Ok(true)
}

/// The last page's comments at `debrief`; done next. False if not at the debrief.
pub async fn save_comments(pool: &SqlitePool, id: i64, comments: Option<&str>) -> Result<bool> {
    let r = sqlx::query("UPDATE participants SET comments = ?, step = 'done', updated_at = ? WHERE id = ? AND step = 'debrief'")
        .bind(comments)
        .bind(now_iso())
        .bind(id)
        .execute(pool)
        .await?;
    Ok(r.rows_affected() == 1)
}

/// A participant's seat in a room.
#[derive(Debug)]
pub struct Seat<'a> {
    pub participant: i64,
    /// `practice` or `trials`.
    pub step: &'a str,
    pub block: usize,
    pub room_id: i64,
    /// The hash of their seat token in that room.
    pub seat_token_hash: String,
    /// Their partner, when the pair is made (else the one they have is kept).
    pub partner: Option<i64>,
}

async fn assign_seat(conn: &mut SqliteConnection, s: &Seat<'_>) -> Result<()> {
    sqlx::query("UPDATE participants SET step = ?, block_index = ?, room_id = ?, seat_token_hash = ?, lobby_since = NULL, partner_id = COALESCE(?, partner_id), updated_at = ? WHERE id = ?")
        .bind(s.step)
        .bind(s.block as i64)
        .bind(s.room_id)
        .bind(&s.seat_token_hash)
        .bind(s.partner)
        .bind(now_iso())
        .bind(s.participant)
        .execute(conn)
        .await?;
    Ok(())
}

/// The seats (one, or both of a pair) in one transaction: a pair is seated whole or not
/// at all.
pub async fn take_seats(pool: &SqlitePool, seats: &[Seat<'_>]) -> Result<()> {
    let mut tx = pool.begin().await?;
    for s in seats {
        assign_seat(&mut tx, s).await?;
    }
    tx.commit().await?;
    Ok(())
}

/// The solo blocks are done: the lobby next, out of any room.
pub async fn to_lobby(pool: &SqlitePool, id: i64) -> Result<()> {
    sqlx::query("UPDATE participants SET step = 'lobby', block_index = 0, room_id = NULL, seat_token_hash = NULL, updated_at = ? WHERE id = ?")
        .bind(now_iso())
        .bind(id)
        .execute(pool)
        .await?;
    Ok(())
}

/// When the participant started waiting in the lobby (Unix seconds).
pub async fn enter_lobby(pool: &SqlitePool, id: i64, at: f64) -> Result<()> {
    sqlx::query("UPDATE participants SET lobby_since = ? WHERE id = ?").bind(at).bind(id).execute(pool).await?;
    Ok(())
}

/// Who else waits longest in the lobby of the same study and slot, seen after `seen_after`
/// (Unix seconds).
pub async fn waiting_partner(
    pool: &SqlitePool,
    id: i64,
    seen_after: f64,
    study: Option<i64>,
    slot: Option<i64>,
) -> Result<Option<i64>> {
    let r: Option<(i64,)> = sqlx::query_as(
        "SELECT id FROM participants WHERE step = 'lobby' AND id != ? AND last_seen > ? AND corral_study IS ? AND slot_id IS ? ORDER BY lobby_since LIMIT 1",
    )
    .bind(id)
    .bind(seen_after)
    .bind(study)
    .bind(slot)
    .fetch_optional(pool)
    .await?;
    Ok(r.map(|(id,)| id))
}

/// The session ends with `outcome` and its `code`: the debrief next, out of any room.
pub async fn finish(pool: &SqlitePool, id: i64, outcome: &str, code: Option<&str>) -> Result<()> {
    let now = now_iso();
    sqlx::query("UPDATE participants SET step = 'debrief', outcome = ?, completion_code = ?, ended_at = ?, room_id = NULL, seat_token_hash = NULL, updated_at = ? WHERE id = ?")
        .bind(outcome)
        .bind(code)
        .bind(&now)
        .bind(&now)
        .bind(id)
        .execute(pool)
        .await?;
    Ok(())
}

/// A logged room's end: `None` while it runs (or if there is no such room), else its
/// end reason.
pub async fn room_end_reason(pool: &SqlitePool, room_id: i64) -> Result<Option<Option<String>>> {
    let r: Option<(Option<String>,)> = sqlx::query_as("SELECT end_reason FROM rooms WHERE id = ? AND ended_at IS NOT NULL")
        .bind(room_id)
        .fetch_optional(pool)
        .await?;
    Ok(r.map(|(reason,)| reason))
}

/// The herder participant `participant` had in room `room_id`, as logged.
pub async fn seat_herder(pool: &SqlitePool, room_id: i64, participant: i64) -> Result<Option<i64>> {
    let r: Option<(i64,)> = sqlx::query_as("SELECT herder FROM seats WHERE room_id = ? AND participant_id = ?")
        .bind(room_id)
        .bind(participant)
        .fetch_optional(pool)
        .await?;
    Ok(r.map(|(h,)| h))
}

/// A logged seat event: its kind and its data (JSON with the `herder`).
#[derive(sqlx::FromRow, Debug)]
pub struct SeatEvent {
    pub kind: String,
    pub data: String,
}

/// A room's seat events (connected, reconnected, disconnected), in order.
pub async fn seat_events(pool: &SqlitePool, room_id: i64) -> Result<Vec<SeatEvent>> {
    Ok(sqlx::query_as(
        "SELECT kind, data FROM events WHERE room_id = ? AND kind IN ('seat_connected', 'seat_reconnected', 'seat_disconnected') ORDER BY id",
    )
    .bind(room_id)
    .fetch_all(pool)
    .await?)
}

/// The herder slots of a room that an AA took over when their participant was lost for
/// good (`on_partner_lost`: its `partner_replaced` events).
pub async fn replaced_herders(pool: &SqlitePool, room_id: i64) -> Result<Vec<i64>> {
    let rows: Vec<(Option<i64>,)> = sqlx::query_as(
        "SELECT json_extract(data, '$.herder') FROM events WHERE room_id = ? AND kind = 'partner_replaced' ORDER BY id",
    )
    .bind(room_id)
    .fetch_all(pool)
    .await?;
    Ok(rows.into_iter().filter_map(|(h,)| h).collect())
}

/// How many of a room's seats are for people.
pub async fn human_seats(pool: &SqlitePool, room_id: i64) -> Result<i64> {
    let (n,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM seats WHERE room_id = ? AND kind = 'human'").bind(room_id).fetch_one(pool).await?;
    Ok(n)
}

/// A slot link's slot and study.
#[derive(sqlx::FromRow, Debug)]
pub struct SlotLink {
    pub id: i64,
    pub study_id: i64,
}

/// The slot whose link token is `link`.
pub async fn slot_by_link(pool: &SqlitePool, link: &str) -> Result<Option<SlotLink>> {
    Ok(sqlx::query_as("SELECT id, study_id FROM slots WHERE link_token = ?").bind(link).fetch_optional(pool).await?)
}

/// When a slot is open (Unix seconds) and how many places it has.
#[derive(sqlx::FromRow, Debug)]
pub struct SlotTimes {
    pub starts_at: f64,
    pub ends_at: f64,
    pub capacity: i64,
}

/// Slot `id`'s times and capacity.
pub async fn slot(pool: &SqlitePool, id: i64) -> Result<Option<SlotTimes>> {
    Ok(sqlx::query_as("SELECT starts_at, ends_at, capacity FROM slots WHERE id = ?").bind(id).fetch_optional(pool).await?)
}

/// Participants holding a place in `slot`: consented, and finished, or seen after
/// `seen_after` (Unix seconds: an HTTP call, or WebSocket traffic on their seat), or
/// holding a seat of a room still open (a block in play); `except` is not counted.
pub async fn places_taken(pool: &SqlitePool, slot: i64, except: i64, seen_after: f64) -> Result<i64> {
    let (n,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM participants p WHERE slot_id = ? AND id != ? AND consent_at IS NOT NULL AND (outcome IS NOT NULL OR last_seen > ? \
         OR EXISTS (SELECT 1 FROM seats s JOIN rooms r ON r.id = s.room_id WHERE s.participant_id = p.id AND r.ended_at IS NULL))",
    )
    .bind(slot)
    .bind(except)
    .bind(seen_after)
    .fetch_one(pool)
    .await?;
    Ok(n)
}
