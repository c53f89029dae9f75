//! The participant flow: entry (link or Prolific), consent, demographics, instructions,
//! a controls check, practice, the lobby (pairing, with a timeout and a fallback),
//! trials with breaks, debrief, completion code. The server is the source of truth: each
//! step is validated here and stored in SQLite, so a reload (or a server restart)
//! resumes where the participant was. A participant reaches only their own record, by
//! their own token.

use crate::http::routes::{Caller, RoomRequest, resolve};
use crate::http::state::{App, Opener, json_error as err, new_token, token_hash, unix_s};
use crate::core::content::{Codes, Content, ContentFile, Design, human_page};
use crate::db::store::now_iso;
use crate::core::studies::{Assignment, StudyFile};
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect, Response};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The steps, in order.
pub const STEPS: [&str; 9] =
    ["consent", "demographics", "instructions", "controls", "practice", "lobby", "trials", "debrief", "done"];

/// What a participant goes through (the study design of the flow).
#[derive(Clone, Debug, Serialize)]
pub struct FlowConfig {
    /// Name stored with each participant.
    pub name: String,
    /// What participants read and answer (texts, questions, codes, contact); what it
    /// leaves out has the built-in defaults.
    pub content: ContentFile,
    /// The practice room (solo).
    pub practice: RoomRequest,
    /// The paired room; `kind` is set to `human-human` when a partner is found.
    pub trials: RoomRequest,
    /// How long the lobby waits for a partner, s.
    pub lobby_timeout_s: f64,
    /// What happens then: `aa` (play with an artificial partner) or `end`.
    pub lobby_fallback: String,
    /// Where to send Prolific participants at the end (`{code}` is replaced); wins over
    /// `content.redirect`.
    pub redirect: Option<String>,
}

impl FlowConfig {
    /// The flow of `corral serve` without a study: a short practice alone, then three
    /// paired trials of iniExperimentC (an SCA partner if nobody comes within 60 s).
    pub fn demo() -> Self {
        let room = |kind: &str, conditions: &str, trials: &str| RoomRequest {
            kind: kind.into(),
            conditions: Some(conditions.into()),
            trials: Some(trials.into()),
            countdown_s: Some(3.0),
            inter_trial_s: Some(4.0),
            ..RoomRequest::default()
        };
        Self {
            name: "demo".into(),
            content: ContentFile {
                default_questions: true,
                minutes: Some(10),
                codes: Codes {
                    completed: Some("CORRAL-DONE".into()),
                    no_partner: Some("CORRAL-NOPARTNER".into()),
                    interrupted: Some("CORRAL-INTERRUPTED".into()),
                    ..Codes::default()
                },
                ..ContentFile::default()
            },
            practice: room("solo", "iniExperimentA", "1-2"),
            trials: RoomRequest {
                break_every: Some(2),
                break_s: Some(10.0),
                ..room("human-aa", "iniExperimentC-HumanAA-HumanPlayer1", "7-9")
            },
            lobby_timeout_s: 60.0,
            lobby_fallback: "aa".into(),
            redirect: None,
        }
    }
}

/// What one participant goes through: the server's demo flow, or their study and
/// session assignment.
#[derive(Clone, Debug)]
struct Plan {
    /// Texts, questions, codes and redirects, defaults filled in.
    content: Content,
    /// One room per solo block, in order.
    solo: Vec<RoomRequest>,
    /// One room per paired block, in order (the kind is set when the partner is known).
    paired: Vec<RoomRequest>,
    /// `human` (the lobby pairs arrivals) or `aa`.
    partner: String,
    /// The session's AA policy (its between-subjects condition).
    aa_policy: String,
    lobby_timeout_s: f64,
    lobby_fallback: String,
    /// Player 1 and 2 swapped.
    swap: bool,
}

fn block_room(s: &StudyFile, index: usize, kind: &str, conditions: &str, ids: &[u32]) -> RoomRequest {
    let b = &s.blocks[index];
    RoomRequest {
        block: Some(crate::runtime::room::BlockInfo { index: index as u32, name: b.name.clone(), kind: b.kind.clone() }),
        kind: kind.into(),
        conditions: Some(conditions.into()),
        trials: Some(ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")),
        time_limit_s: b.time_limit_s,
        countdown_s: Some(s.countdown_s),
        inter_trial_s: Some(s.inter_trial_s),
        break_every: Some(s.break_every),
        break_s: Some(s.break_s),
        profile: s.profile.clone(),
        parameters: (!s.parameters.is_empty()).then(|| s.parameters.clone()),
        ..RoomRequest::default()
    }
}

impl Plan {
    fn from_demo(f: &FlowConfig) -> Self {
        let mut content = f.content.clone();
        if f.redirect.is_some() {
            content.redirect = f.redirect.clone();
        }
        let design = Design::Human { aa_fallback: f.lobby_fallback == "aa" };
        let minutes = content.minutes.unwrap_or(10);
        Plan {
            content: content.resolve(design, minutes, f.lobby_timeout_s),
            solo: vec![RoomRequest {
                block: Some(crate::runtime::room::BlockInfo { index: 0, name: "practice".into(), kind: "practice".into() }),
                ..f.practice.clone()
            }],
            paired: vec![RoomRequest {
                block: Some(crate::runtime::room::BlockInfo { index: 1, name: "trials".into(), kind: "test".into() }),
                ..f.trials.clone()
            }],
            partner: "human".into(),
            aa_policy: f.trials.policy.clone().unwrap_or_else(|| "sca".into()),
            lobby_timeout_s: f.lobby_timeout_s,
            lobby_fallback: f.lobby_fallback.clone(),
            swap: false,
        }
    }

    fn from_study(s: &StudyFile, a: &Assignment) -> Self {
        let mut solo = Vec::new();
        let mut paired = Vec::new();
        for (i, (b, (file, ids))) in s.blocks.iter().zip(&a.blocks).enumerate() {
            let r = block_room(s, i, if b.mode == "solo" { "solo" } else { "human-human" }, file, ids);
            if b.mode == "solo" { solo.push(r) } else { paired.push(r) }
        }
        Plan {
            content: s.content(),
            solo,
            paired,
            partner: s.partner.clone(),
            aa_policy: a.aa_condition.and_then(|i| s.aa_conditions.get(i)).map_or_else(|| "sca".into(), |c| c.policy.clone()),
            lobby_timeout_s: s.lobby_timeout_s,
            lobby_fallback: s.lobby_fallback.clone(),
            swap: a.swap,
        }
    }

    /// Paired block `i` as a room: with a person, or with the session's AA.
    fn paired_room(&self, i: usize, with_aa: bool) -> Option<RoomRequest> {
        let mut r = self.paired.get(i)?.clone();
        let file = r.conditions.clone().unwrap_or_default();
        if with_aa {
            r.kind = "human-aa".into();
            r.policy = Some(self.aa_policy.clone());
            if !file.contains("HumanAA") && file.starts_with("iniExperimentC") {
                r.conditions = Some(format!("iniExperimentC-HumanAA-HumanPlayer{}", if self.swap { 2 } else { 1 }));
            }
        } else {
            r.kind = "human-human".into();
            r.policy = None;
            if file.contains("HumanAA") {
                r.conditions = Some("iniExperimentC".into());
            }
        }
        Some(r)
    }
}

#[derive(sqlx::FromRow, Debug, Clone)]
struct Row {
    id: i64,
    step: String,
    room_id: Option<i64>,
    lobby_since: Option<f64>,
    outcome: Option<String>,
    completion_code: Option<String>,
    corral_study: Option<i64>,
    slot_id: Option<i64>,
    assignment: Option<String>,
    block_index: i64,
    partner_id: Option<i64>,
    /// `link` or `prolific`: a study's redirect is for Prolific participants only.
    entry: String,
    language: Option<String>,
}

const ROW_COLUMNS: &str = "id, step, room_id, lobby_since, outcome, completion_code, corral_study, slot_id, assignment, block_index, partner_id, entry, language";

/// A refusal the participant's page explains: `{"error": what, "code": which}` (the
/// page, or [`join`] for a browser, says it in plain words from `code`).
fn refuse(status: StatusCode, code: &str, msg: impl Into<String>) -> Response {
    (status, Json(serde_json::json!({ "error": msg.into(), "code": code }))).into_response()
}

/// A failed write or read: the participant is asked to try again (nothing was skipped).
fn try_again(e: sqlx::Error) -> Response {
    tracing::warn!("participant flow: database: {e}");
    refuse(StatusCode::SERVICE_UNAVAILABLE, "try_again", format!("database: {e}; nothing was saved, try again"))
}

fn unknown_slot() -> Response {
    refuse(StatusCode::NOT_FOUND, "slot_unknown", "unknown slot link; check the address you were given")
}

fn unknown_link() -> Response {
    refuse(StatusCode::NOT_FOUND, "unknown_link", "unknown participant link; check the address you were given")
}

/// The participant's plan: their study's, or the demo flow.
async fn plan(app: &App, row: &Row) -> Result<Plan, Response> {
    let Some(study) = row.corral_study else { return Ok(Plan::from_demo(&app.flow)) };
    let s = load_study(app, study).await?;
    // Before consent a study participant has no assignment yet (it is given at consent):
    // the plan is only read for the study's consent text then.
    let a: Assignment = match &row.assignment {
        Some(a) => {
            serde_json::from_str(a).map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("stored assignment: {e}")))?
        }
        None => s.assignment(0),
    };
    Ok(Plan::from_study(&s, &a))
}

/// A stored study, parsed (on a blocking thread: it may name a model file, read once).
pub async fn load_study(app: &App, id: i64) -> Result<StudyFile, Response> {
    let row: Option<(String, String)> = sqlx::query_as("SELECT source, file FROM studies WHERE id = ?")
        .bind(id)
        .fetch_optional(&app.pool)
        .await
        .map_err(try_again)?;
    let (source, file) = row.ok_or_else(|| refuse(StatusCode::NOT_FOUND, "study_unknown", format!("no study {id}")))?;
    tokio::task::spawn_blocking(move || StudyFile::parse(&source, &file))
        .await
        .unwrap_or_else(|e| Err(format!("parsing the study failed: {e}")))
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e))
}

/// What the client is told of its participant: where they are, and what the page says
/// (in their language, Markdown rendered).
#[derive(Serialize)]
pub struct View {
    pub step: String,
    /// The steps this participant goes through, in order.
    pub steps: Vec<&'static str>,
    pub language: String,
    pub languages: Vec<String>,
    /// The pages' words (buttons, headings, the HUD).
    pub strings: std::collections::BTreeMap<String, String>,
    /// The step's text, rendered (consent, questionnaire intro, instructions, lobby, debrief).
    pub html: Option<String>,
    /// The consent text as written (Markdown).
    pub consent_text: Option<String>,
    /// The questionnaire (its step only).
    pub questions: Option<Vec<serde_json::Value>>,
    /// During practice and trials: the break text, rendered.
    pub break_html: Option<String>,
    /// At the debrief and the end: what ended the session, rendered.
    pub ending_html: Option<String>,
    /// Whom to contact, a sentence.
    pub contact: String,
    /// The seat token of the practice or trials room.
    pub seat_token: Option<String>,
    pub lobby_waited_s: Option<f64>,
    pub lobby_timeout_s: f64,
    pub outcome: Option<String>,
    pub completion_code: Option<String>,
    /// Prolific participants only.
    pub redirect: Option<String>,
}

async fn load(app: &App, token: &str) -> Result<Row, Response> {
    if token.len() > 64 {
        return Err(unknown_link());
    }
    let hash = token_hash(token);
    sqlx::query_as::<_, Row>(&format!(
        "SELECT {ROW_COLUMNS} FROM participants WHERE token_hash = ? OR id = (SELECT participant_id FROM participant_links WHERE token_hash = ?)"
    ))
    .bind(&hash)
    .bind(&hash)
    .fetch_optional(&app.pool)
    .await
    .map_err(try_again)?
    .ok_or_else(unknown_link)
}

fn stale(step: &str) -> Response {
    (
        StatusCode::CONFLICT,
        Json(serde_json::json!({ "error": format!("this is not the current step: you are at `{step}`"), "code": "stale_step", "step": step })),
    )
        .into_response()
}

fn expect_step(row: &Row, step: &str) -> Result<(), Response> {
    if row.step != step {
        return Err(stale(&row.step));
    }
    Ok(())
}

/// A step's write: its answer and the next step in one statement, only from `from` (a
/// second tab or a double click that comes late moves nothing and is told so).
async fn moved(app: &App, id: i64, from: &str, r: Result<sqlx::sqlite::SqliteQueryResult, sqlx::Error>) -> Result<(), Response> {
    match r {
        Ok(r) if r.rows_affected() == 1 => Ok(()),
        Ok(_) => Err(stale(&reload(app, id).await.map(|r| r.step).unwrap_or_else(|_| from.to_string()))),
        Err(e) => Err(try_again(e)),
    }
}

/// Opens a room for `req` whose human seats belong to `owners` (in seat order); returns
/// its id. The seat tokens are derived ([`App::seat_token`]): nothing stores them.
async fn open(app: &App, req: RoomRequest, study: Option<i64>, owners: &[i64]) -> Result<i64, Response> {
    let defaults = app.room_defaults();
    // The server's own flow or an admin's study: trusted, and so resolved on a blocking
    // thread (a study may name a model file).
    let mut spec = tokio::task::spawn_blocking(move || resolve(req, defaults, Caller::Trusted))
        .await
        .unwrap_or_else(|e| Err(e.to_string()))
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("flow room: {e}")))?;
    spec.study_id = study;
    spec.purpose = if study.is_some() { "study" } else { "demo-flow" }.into();
    let opened = app.open_room_as(spec, Opener::Participants(owners.to_vec())).map_err(|f| f.response())?;
    Ok(opened.room_id)
}

async fn assign_room(app: &App, id: i64, step: &str, block: usize, room_id: i64) -> Result<(), Response> {
    let mut tx = app.pool.begin().await.map_err(try_again)?;
    assign_seat(app, &mut tx, id, step, block, room_id, None).await.map_err(try_again)?;
    tx.commit().await.map_err(try_again)
}

/// One participant's seat in a room (and their partner, when the pair is made), in the
/// caller's transaction.
async fn assign_seat(
    app: &App,
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    id: i64,
    step: &str,
    block: usize,
    room_id: i64,
    partner: Option<i64>,
) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE participants SET step = ?, block_index = ?, room_id = ?, seat_token_hash = ?, lobby_since = NULL, partner_id = COALESCE(?, partner_id), updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(block as i64)
        .bind(room_id)
        .bind(token_hash(&app.seat_token(id, room_id)))
        .bind(partner)
        .bind(now_iso())
        .bind(id)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// Ends the session with `outcome` (one of [`crate::core::content::ENDINGS`]) and its code;
/// the debrief comes next.
async fn finish(app: &App, id: i64, plan: &Plan, outcome: &str) -> Result<(), Response> {
    let code = plan.content.codes.of(outcome);
    let now = now_iso();
    sqlx::query("UPDATE participants SET step = 'debrief', outcome = ?, completion_code = ?, ended_at = ?, room_id = NULL, seat_token_hash = NULL, updated_at = ? WHERE id = ?")
        .bind(outcome)
        .bind(code)
        .bind(&now)
        .bind(&now)
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(try_again)?;
    Ok(())
}

/// Why a room that ended early ended, for this participant: the server stopped
/// (`interrupted`), their partner did not come back (`partner_lost`), or they did not
/// (`disconnected`).
async fn early_end(app: &App, participant: i64, room_id: i64, reason: Option<&str>) -> Result<&'static str, Response> {
    if !matches!(reason, Some("grace_expired" | "lobby_timeout" | "abandoned")) {
        return Ok("interrupted");
    }
    // Who was away at the end: the room's seats as it finished (its health stops with
    // it; the sockets it closes afterwards do not count), else the logged seat events (a
    // room forgotten since).
    let mine = token_hash(&app.seat_token(participant, room_id));
    let herder = app.tokens.lock().unwrap().get(&mine).and_then(|t| t.herder);
    let held = herder.and_then(|h| {
        let rooms = app.rooms.lock().unwrap();
        let health = rooms.get(&room_id)?.health.lock().unwrap();
        health.seats.get(h as usize).map(|s| s.connected)
    });
    let me_connected = match held {
        Some(c) => c,
        None => {
            let herder: Option<(i64,)> = sqlx::query_as("SELECT herder FROM seats WHERE room_id = ? AND participant_id = ?")
                .bind(room_id)
                .bind(participant)
                .fetch_optional(&app.pool)
                .await
                .map_err(try_again)?;
            let Some((h,)) = herder else { return Ok("interrupted") };
            let events: Vec<(String, String)> = sqlx::query_as(
                "SELECT kind, data FROM events WHERE room_id = ? AND kind IN ('seat_connected', 'seat_reconnected', 'seat_disconnected') ORDER BY id",
            )
            .bind(room_id)
            .fetch_all(&app.pool)
            .await
            .map_err(try_again)?;
            let mut connected = false;
            for (kind, data) in events {
                let v: serde_json::Value = serde_json::from_str(&data).unwrap_or_default();
                if v["herder"].as_i64() == Some(h) {
                    connected = kind != "seat_disconnected";
                }
            }
            connected
        }
    };
    let humans: (i64,) = sqlx::query_as("SELECT COUNT(*) FROM seats WHERE room_id = ? AND kind = 'human'")
        .bind(room_id)
        .fetch_one(&app.pool)
        .await
        .map_err(try_again)?;
    Ok(if me_connected && humans.0 > 1 { "partner_lost" } else { "disconnected" })
}

/// Advances what the server itself decides: a finished room (next block, the lobby,
/// or the debrief), the lobby's pairing and timeout.
async fn advance(app: &App, row: &mut Row) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET last_seen = ? WHERE id = ?")
        .bind(unix_s())
        .bind(row.id)
        .execute(&app.pool)
        .await
        .map_err(try_again)?;
    let plan = plan(app, row).await?;
    if let ("practice" | "trials", Some(room_id)) = (row.step.as_str(), row.room_id) {
        let end = app.rooms.lock().unwrap().get(&room_id).map(|h| {
            let h = h.health.lock().unwrap();
            (h.finished, h.end_reason.clone())
        });
        // A room finished a while ago is no longer held in memory: its end is in the log.
        let end = match end {
            Some(e) => Some(e),
            None => {
                let logged: Option<(Option<String>,)> =
                    sqlx::query_as("SELECT end_reason FROM rooms WHERE id = ? AND ended_at IS NOT NULL")
                        .bind(room_id)
                        .fetch_optional(&app.pool)
                        .await
                        .map_err(try_again)?;
                logged.map(|(r,)| (true, r))
            }
        };
        match end {
            Some((true, reason)) if reason.as_deref() == Some("all_trials_done") => next_block(app, row, &plan).await?,
            Some((true, reason)) => {
                let outcome = early_end(app, row.id, room_id, reason.as_deref()).await?;
                finish(app, row.id, &plan, outcome).await?;
                // The partner who left is recorded now too (they may never come back).
                if outcome == "partner_lost"
                    && let Some(p) = row.partner_id
                {
                    let partner = reload(app, p).await?;
                    if partner.room_id == Some(room_id) && partner.outcome.is_none() {
                        let theirs = early_end(app, p, room_id, reason.as_deref()).await?;
                        finish(app, p, &plan, theirs).await?;
                    }
                }
            }
            // The room is gone without an end (a server restart): the session cannot go on.
            None => finish(app, row.id, &plan, "interrupted").await?,
            _ => {}
        }
    }
    *row = reload(app, row.id).await?;
    if row.step == "lobby" {
        pair(app, row, &plan).await?;
    }
    *row = reload(app, row.id).await?;
    Ok(())
}

/// The current room is done: the next block of the same kind, or the next step.
async fn next_block(app: &App, row: &Row, plan: &Plan) -> Result<(), Response> {
    let _guard = app.lobby.lock().await;
    let fresh = reload(app, row.id).await?;
    if fresh.room_id != row.room_id {
        return Ok(()); // the partner already moved us on
    }
    let next = fresh.block_index as usize + 1;
    if fresh.step == "practice" {
        if let Some(req) = plan.solo.get(next) {
            let room = open(app, req.clone(), fresh.corral_study, &[row.id]).await?;
            return assign_room(app, row.id, "practice", next, room).await;
        }
        if plan.paired.is_empty() {
            return finish(app, row.id, plan, "completed").await;
        }
        sqlx::query("UPDATE participants SET step = 'lobby', block_index = 0, room_id = NULL, seat_token_hash = NULL, updated_at = ? WHERE id = ?")
            .bind(now_iso())
            .bind(row.id)
            .execute(&app.pool)
            .await
            .map_err(try_again)?;
        return Ok(());
    }
    // Paired: the next block for both of a human pair at once, or with the AA again.
    let with_aa = fresh.partner_id.is_none();
    let Some(req) = plan.paired_room(next, with_aa) else {
        finish(app, row.id, plan, "completed").await?;
        if let Some(p) = fresh.partner_id {
            finish(app, p, plan, "completed").await?;
        }
        return Ok(());
    };
    match fresh.partner_id {
        None => {
            let room = open(app, req, fresh.corral_study, &[row.id]).await?;
            assign_room(app, row.id, "trials", next, room).await
        }
        Some(p) => {
            // Seats keep the pair's order: player 1 is `first`.
            let first: (i64,) = sqlx::query_as("SELECT MIN(id) FROM participants WHERE id IN (?, ?)")
                .bind(row.id)
                .bind(p)
                .fetch_one(&app.pool)
                .await
                .map_err(try_again)?;
            let (one, two) = if first.0 == row.id { (row.id, p) } else { (p, row.id) };
            let (one, two) = if plan.swap { (two, one) } else { (one, two) };
            let room = open(app, req, fresh.corral_study, &[one, two]).await?;
            let mut tx = app.pool.begin().await.map_err(try_again)?;
            assign_seat(app, &mut tx, one, "trials", next, room, None).await.map_err(try_again)?;
            assign_seat(app, &mut tx, two, "trials", next, room, None).await.map_err(try_again)?;
            tx.commit().await.map_err(try_again)
        }
    }
}

async fn reload(app: &App, id: i64) -> Result<Row, Response> {
    sqlx::query_as::<_, Row>(&format!("SELECT {ROW_COLUMNS} FROM participants WHERE id = ?"))
        .bind(id)
        .fetch_one(&app.pool)
        .await
        .map_err(try_again)
}

/// Pairs arrivals in the lobby (same study and slot); after the timeout, the fallback.
async fn pair(app: &App, row: &Row, plan: &Plan) -> Result<(), Response> {
    let _lobby = app.lobby.lock().await;
    let row = reload(app, row.id).await?;
    if row.step != "lobby" {
        return Ok(());
    }
    let now = unix_s();
    let since = match row.lobby_since {
        Some(s) => s,
        None => {
            sqlx::query("UPDATE participants SET lobby_since = ? WHERE id = ?")
                .bind(now)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .map_err(try_again)?;
            now
        }
    };
    let with_aa_now = plan.partner == "aa";
    // Someone else waiting in the same study and slot, and still here (seen in 5 s)?
    let other: Option<(i64,)> = if with_aa_now {
        None
    } else {
        sqlx::query_as(
            "SELECT id FROM participants WHERE step = 'lobby' AND id != ? AND last_seen > ? AND corral_study IS ? AND slot_id IS ? ORDER BY lobby_since LIMIT 1",
        )
        .bind(row.id)
        .bind(now - 5.0)
        .bind(row.corral_study)
        .bind(row.slot_id)
        .fetch_optional(&app.pool)
        .await
        .map_err(try_again)?
    };
    if let Some((other,)) = other {
        // The one who waited longer leads: their assignment sets the pair's orders and swap.
        let lead = reload(app, other).await?;
        let lead_plan = self::plan(app, &lead).await?;
        let req = lead_plan.paired_room(0, false).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
        let (one, two) = if lead_plan.swap { (row.id, other) } else { (other, row.id) };
        let room = open(app, req, row.corral_study, &[one, two]).await?;
        // Both seats and both partners in one transaction: a pair is made whole or not at all.
        let mut tx = app.pool.begin().await.map_err(try_again)?;
        assign_seat(app, &mut tx, one, "trials", 0, room, Some(two)).await.map_err(try_again)?;
        assign_seat(app, &mut tx, two, "trials", 0, room, Some(one)).await.map_err(try_again)?;
        tx.commit().await.map_err(try_again)?;
    } else if with_aa_now || now - since >= plan.lobby_timeout_s {
        if with_aa_now || plan.lobby_fallback == "aa" {
            let req = plan.paired_room(0, true).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
            let room = open(app, req, row.corral_study, &[row.id]).await?;
            assign_room(app, row.id, "trials", 0, room).await?;
        } else {
            finish(app, row.id, plan, "no_partner").await?;
        }
    }
    Ok(())
}

impl Plan {
    /// The steps this participant goes through, in order.
    fn steps(&self) -> Vec<&'static str> {
        STEPS
            .iter()
            .copied()
            .filter(|s| match *s {
                "demographics" => !self.content.questions.is_empty(),
                "practice" => !self.solo.is_empty(),
                "lobby" | "trials" => !self.paired.is_empty(),
                _ => true,
            })
            .collect()
    }
}

fn view(app: &App, plan: &Plan, row: &Row) -> View {
    let c = &plan.content;
    let lang = c.language(row.language.as_deref()).to_string();
    let step = row.step.as_str();
    let page = match step {
        "consent" => Some("consent"),
        "demographics" => Some("questions"),
        "instructions" => Some("instructions"),
        "lobby" => Some("lobby"),
        "debrief" => Some("debrief"),
        _ => None,
    };
    let ending = row.outcome.as_deref().filter(|_| matches!(step, "debrief" | "done"));
    // A study's redirect (Prolific's completion page) is for Prolific participants: a lab
    // link's participant sees the code and stays.
    let redirect = match ending {
        Some(e) if step == "done" && row.entry == "prolific" => {
            c.redirects.get(e).map(|r| r.replace("{code}", row.completion_code.as_deref().unwrap_or("")))
        }
        _ => None,
    };
    View {
        step: row.step.clone(),
        steps: plan.steps(),
        languages: c.languages.clone(),
        strings: c.strings_in(&lang),
        html: page.map(|k| c.html(k, &lang)),
        consent_text: (step == "consent").then(|| c.text("consent", &lang)),
        questions: (step == "demographics").then(|| c.questions_view(&lang)),
        break_html: matches!(step, "practice" | "trials").then(|| c.html("break", &lang)),
        ending_html: ending.map(|e| c.html(e, &lang)),
        contact: c.contact_line(&lang),
        seat_token: row.room_id.filter(|_| matches!(step, "practice" | "trials")).map(|room| app.seat_token(row.id, room)),
        lobby_waited_s: row.lobby_since.filter(|_| step == "lobby").map(|s| unix_s() - s),
        lobby_timeout_s: plan.lobby_timeout_s,
        outcome: row.outcome.clone(),
        completion_code: if step == "done" { row.completion_code.clone() } else { None },
        redirect,
        language: lang,
    }
}

/// Every page of a study as its participants see it in `lang` (the admin's preview): each
/// step, the debrief after each ending that can happen, and the last page.
pub async fn preview(app: &App, study: i64, lang: Option<&str>) -> Result<Vec<(String, View)>, Response> {
    let s = load_study(app, study).await?;
    let plan = Plan::from_study(&s, &s.assignment(0));
    let c = &plan.content;
    let lang = c.language(lang).to_string();
    let row = |step: &str, outcome: Option<&str>| Row {
        id: 0,
        step: step.into(),
        room_id: None,
        lobby_since: Some(unix_s()),
        outcome: outcome.map(str::to_string),
        completion_code: outcome.and_then(|o| c.codes.of(o)).map(str::to_string),
        corral_study: Some(study),
        slot_id: None,
        assignment: None,
        block_index: 0,
        partner_id: None,
        entry: "prolific".into(),
        language: Some(lang.clone()),
    };
    let mut endings = vec!["completed"];
    if !plan.paired.is_empty() && plan.partner == "human" {
        if plan.lobby_fallback == "end" {
            endings.push("no_partner");
        }
        endings.push("partner_lost");
    }
    endings.extend(["disconnected", "interrupted"]);
    let mut pages = Vec::new();
    for step in plan.steps() {
        match step {
            "debrief" => {
                for e in &endings {
                    pages.push((format!("debrief ({e})"), view(app, &plan, &row(step, Some(e)))));
                }
            }
            "done" => {
                for e in ["completed", "declined"] {
                    pages.push((format!("done ({e})"), view(app, &plan, &row(step, Some(e)))));
                }
            }
            "practice" => pages.push(("break".into(), view(app, &plan, &row(step, None)))),
            "trials" => {}
            _ => pages.push((step.to_string(), view(app, &plan, &row(step, None)))),
        }
    }
    Ok(pages)
}

/// `GET /api/participants/{token}`: where the participant is (advancing what the
/// server decides).
pub async fn get(State(app): State<Arc<App>>, Path(token): Path<String>) -> Response {
    let mut row = match load(&app, &token).await {
        Ok(r) => r,
        Err(e) => return e,
    };
    if let Err(e) = advance(&app, &mut row).await {
        return e;
    }
    match plan(&app, &row).await {
        Ok(p) => Json(view(&app, &p, &row)).into_response(),
        Err(e) => e,
    }
}

/// A step's answer (but the questionnaire's: `{"step": "demographics", "<question id>": answer, ...}`).
#[derive(Deserialize, Debug)]
#[serde(tag = "step", rename_all = "snake_case", deny_unknown_fields)]
pub enum StepAnswer {
    /// `agree: false` is "I do not agree": the session ends (`declined`).
    Consent {
        agree: bool,
    },
    Instructions,
    /// `keys`: the movement keys pressed, by position (`KeyW` or `w`: where W is on QWERTY).
    Controls {
        keys: Vec<String>,
        mouse_moved: bool,
    },
    Debrief {
        comments: Option<String>,
    },
    /// Another of the study's languages, at any step.
    Language {
        language: String,
    },
}

/// What a participant sent.
#[derive(Debug)]
pub enum Answer {
    Step(StepAnswer),
    /// The questionnaire's answers by question id.
    Questions(serde_json::Map<String, serde_json::Value>),
}

/// Reads an answer: the questionnaire's keys are its question ids, every other step's
/// fields are fixed.
pub fn parse_answer(v: serde_json::Value) -> Result<Answer, String> {
    if v.get("step").and_then(serde_json::Value::as_str) == Some("demographics") {
        let mut m = v.as_object().cloned().unwrap_or_default();
        m.remove("step");
        return Ok(Answer::Questions(m));
    }
    serde_json::from_value::<StepAnswer>(v).map(Answer::Step).map_err(|e| e.to_string())
}

/// `POST /api/participants/{token}`: answers the current step. The answer and the step
/// it advances are one write; a failed write answers 503 `try_again` and changes nothing.
pub async fn post(
    State(app): State<Arc<App>>,
    Path(token): Path<String>,
    body: Result<Json<serde_json::Value>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let answer = match body
        .map_err(|e| (crate::http::routes::rejection_status(&e), e.body_text()))
        .and_then(|Json(v)| parse_answer(v).map_err(|e| (StatusCode::BAD_REQUEST, e)))
    {
        Ok(a) => a,
        Err((status, e)) => return refuse(status, "bad_answer", format!("bad answer: {e}")),
    };
    let mut row = match load(&app, &token).await {
        Ok(r) => r,
        Err(e) => return e,
    };
    if let Err(e) = answer_step(&app, &row, answer).await {
        return e;
    }
    if let Err(e) = advance(&app, &mut row).await {
        return e;
    }
    match plan(&app, &row).await {
        Ok(p) => Json(view(&app, &p, &row)).into_response(),
        Err(e) => e,
    }
}

async fn answer_step(app: &App, row: &Row, answer: Answer) -> Result<(), Response> {
    let now = now_iso();
    let plan = plan(app, row).await?;
    let bad = |e: String| refuse(StatusCode::BAD_REQUEST, "bad_answer", e);
    match answer {
        Answer::Step(StepAnswer::Language { language }) => {
            if !plan.content.languages.contains(&language) {
                return Err(bad(format!("language must be one of {}", plan.content.languages.join(", "))));
            }
            sqlx::query("UPDATE participants SET language = ?, updated_at = ? WHERE id = ?")
                .bind(&language)
                .bind(&now)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .map_err(try_again)?;
            Ok(())
        }
        Answer::Step(StepAnswer::Consent { agree: false }) => {
            expect_step(row, "consent")?;
            // "I do not agree": nothing taken (no place, no assignment), the ending recorded.
            let r = sqlx::query(
                "UPDATE participants SET step = 'done', outcome = 'declined', completion_code = ?, ended_at = ?, updated_at = ? WHERE id = ? AND step = 'consent'",
            )
            .bind(plan.content.codes.of("declined"))
            .bind(&now)
            .bind(&now)
            .bind(row.id)
            .execute(&app.pool)
            .await;
            moved(app, row.id, "consent", r).await
        }
        Answer::Step(StepAnswer::Consent { agree: true }) => {
            expect_step(row, "consent")?;
            consent(app, row, &plan).await
        }
        Answer::Questions(answers) => {
            expect_step(row, "demographics")?;
            let d = plan.content.check_answers(&answers).map_err(bad)?;
            let r = sqlx::query(
                "UPDATE participants SET demographics = ?, step = 'instructions', updated_at = ? WHERE id = ? AND step = 'demographics'",
            )
            .bind(d.to_string())
            .bind(&now)
            .bind(row.id)
            .execute(&app.pool)
            .await;
            moved(app, row.id, "demographics", r).await
        }
        Answer::Step(StepAnswer::Instructions) => {
            expect_step(row, "instructions")?;
            let r =
                sqlx::query("UPDATE participants SET step = 'controls', updated_at = ? WHERE id = ? AND step = 'instructions'")
                    .bind(&now)
                    .bind(row.id)
                    .execute(&app.pool)
                    .await;
            moved(app, row.id, "instructions", r).await
        }
        Answer::Step(StepAnswer::Controls { keys, mouse_moved }) => {
            expect_step(row, "controls")?;
            // Keys by position: `KeyW` (what the browser calls W's place) or its QWERTY letter.
            let pressed: Vec<String> = keys.iter().map(|k| k.strip_prefix("Key").unwrap_or(k).to_ascii_lowercase()).collect();
            let missing: Vec<&str> = ["w", "a", "s", "d"].into_iter().filter(|k| !pressed.iter().any(|x| x == k)).collect();
            if !missing.is_empty() || !mouse_moved {
                return Err(refuse(
                    StatusCode::BAD_REQUEST,
                    "controls",
                    format!("controls check not passed: keys missing {missing:?}, mouse moved: {mouse_moved}"),
                ));
            }
            // Under the lobby lock: a double click opens one practice room, not two.
            let _guard = app.lobby.lock().await;
            expect_step(&reload(app, row.id).await?, "controls")?;
            let room = match plan.solo.first() {
                Some(req) => Some(open(app, req.clone(), row.corral_study, &[row.id]).await?),
                None => None,
            };
            let mut tx = app.pool.begin().await.map_err(try_again)?;
            let r = sqlx::query(
                "UPDATE participants SET controls_ok_at = ?, step = 'lobby', block_index = 0, updated_at = ? WHERE id = ? AND step = 'controls'",
            )
            .bind(&now)
            .bind(&now)
            .bind(row.id)
            .execute(&mut *tx)
            .await
            .map_err(try_again)?;
            if r.rows_affected() != 1 {
                return Err(stale(&reload(app, row.id).await?.step));
            }
            if let Some(room) = room {
                assign_seat(app, &mut tx, row.id, "practice", 0, room, None).await.map_err(try_again)?;
            }
            tx.commit().await.map_err(try_again)
        }
        Answer::Step(StepAnswer::Debrief { comments }) => {
            expect_step(row, "debrief")?;
            let comments = comments.map(|c| c.chars().take(4000).collect::<String>());
            let r = sqlx::query(
                "UPDATE participants SET comments = ?, step = 'done', updated_at = ? WHERE id = ? AND step = 'debrief'",
            )
            .bind(comments)
            .bind(&now)
            .bind(row.id)
            .execute(&app.pool)
            .await;
            moved(app, row.id, "debrief", r).await
        }
    }
}

/// "I agree": the place in the slot and the study's assignment are taken now, not at
/// the page load (a link opened and left takes nothing), in the same write as the
/// consent and the next step. Under the lobby lock, so two consents cannot take the last
/// place or the same session number.
async fn consent(app: &App, row: &Row, plan: &Plan) -> Result<(), Response> {
    let _guard = app.lobby.lock().await;
    if let Some(slot) = row.slot_id {
        check_slot(app, slot, row.id).await?;
    }
    let fresh = reload(app, row.id).await?;
    expect_step(&fresh, "consent")?;
    let (k, assignment) = match (fresh.corral_study, &fresh.assignment) {
        (Some(study), None) => {
            let s = load_study(app, study).await?;
            let (k,): (i64,) =
                sqlx::query_as("SELECT COALESCE(MAX(session_index) + 1, 0) FROM participants WHERE corral_study = ?")
                    .bind(study)
                    .fetch_one(&app.pool)
                    .await
                    .map_err(try_again)?;
            let a = serde_json::to_string(&s.assignment(k as u32))
                .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("assignment: {e}")))?;
            (Some(k), Some(a))
        }
        _ => (None, None),
    };
    let next = if plan.content.questions.is_empty() { "instructions" } else { "demographics" };
    let now = now_iso();
    let r = sqlx::query(
        "UPDATE participants SET consent_at = ?, session_index = COALESCE(session_index, ?), assignment = COALESCE(assignment, ?), last_seen = ?, step = ?, updated_at = ? WHERE id = ? AND step = 'consent'",
    )
    .bind(&now)
    .bind(k)
    .bind(assignment)
    .bind(unix_s())
    .bind(next)
    .bind(&now)
    .bind(row.id)
    .execute(&app.pool)
    .await;
    moved(app, row.id, "consent", r).await
}

/// Entry query: Prolific's parameters, when present.
#[derive(Deserialize, Debug, Default)]
pub struct Entry {
    #[serde(rename = "PROLIFIC_PID")]
    pub prolific_pid: Option<String>,
    #[serde(rename = "STUDY_ID")]
    pub study_id: Option<String>,
    #[serde(rename = "SESSION_ID")]
    pub session_id: Option<String>,
    /// A study link: `/join?study=ID`.
    pub study: Option<i64>,
    /// A slot link: `/join?slot=TOKEN`.
    pub slot: Option<String>,
    /// One of the study's languages (else the browser's best match).
    pub lang: Option<String>,
}

/// Participants holding a place in `slot`: consented, and finished or seen within the
/// participant timeout (`except` is not counted).
async fn places_taken(app: &App, slot: i64, except: i64) -> Result<i64, Response> {
    let since = unix_s() - app.config.limits.participant_timeout_s;
    let (n,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM participants WHERE slot_id = ? AND id != ? AND consent_at IS NOT NULL AND (outcome IS NOT NULL OR last_seen > ?)",
    )
    .bind(slot)
    .bind(except)
    .bind(since)
    .fetch_one(&app.pool)
    .await
    .map_err(try_again)?;
    Ok(n)
}

/// A slot by id: open now and not full (counting places taken, not page loads).
async fn check_slot(app: &App, slot: i64, except: i64) -> Result<(), Response> {
    let row: Option<(f64, f64, i64)> = sqlx::query_as("SELECT starts_at, ends_at, capacity FROM slots WHERE id = ?")
        .bind(slot)
        .fetch_optional(&app.pool)
        .await
        .map_err(try_again)?;
    let (starts, ends, capacity) = row.ok_or_else(unknown_slot)?;
    let now = unix_s();
    if now < starts {
        let minutes = ((starts - now) / 60.0).ceil();
        return Err((
            StatusCode::FORBIDDEN,
            Json(serde_json::json!({ "error": format!("this session opens in {minutes} minutes"), "code": "slot_not_open", "minutes": minutes })),
        )
            .into_response());
    }
    if now > ends {
        return Err(refuse(StatusCode::FORBIDDEN, "slot_closed", "this session has closed"));
    }
    if places_taken(app, slot, except).await? >= capacity {
        return Err(refuse(StatusCode::FORBIDDEN, "slot_full", "this session is full"));
    }
    Ok(())
}

/// Which study and slot an arrival belongs to; refuses unknown, closed or full slots and,
/// on a closed server (`--closed-rooms`), anything but an admin's study.
async fn study_of(app: &App, entry: &Entry) -> Result<(Option<i64>, Option<i64>), Response> {
    let closed = !app.config.open_rooms;
    let refuse_closed =
        || refuse(StatusCode::FORBIDDEN, "study_only", "this server runs studies only: use the link your study gave you");
    if let Some(slot) = &entry.slot {
        if slot.len() > 64 {
            return Err(unknown_slot());
        }
        let row: Option<(i64, i64)> = sqlx::query_as("SELECT id, study_id FROM slots WHERE link_token = ?")
            .bind(slot)
            .fetch_optional(&app.pool)
            .await
            .map_err(try_again)?;
        let (id, study) = row.ok_or_else(unknown_slot)?;
        check_slot(app, id, -1).await?;
        return Ok((Some(study), Some(id)));
    }
    if let Some(study) = entry.study {
        let made_by_admin: Option<(Option<i64>,)> = sqlx::query_as("SELECT created_by FROM studies WHERE id = ?")
            .bind(study)
            .fetch_optional(&app.pool)
            .await
            .map_err(try_again)?;
        match made_by_admin {
            None => return Err(refuse(StatusCode::NOT_FOUND, "study_unknown", format!("no study {study}"))),
            Some((None,)) if closed => return Err(refuse_closed()),
            Some(_) => return Ok((Some(study), None)),
        }
    }
    if closed {
        return Err(refuse_closed());
    }
    // A bare /join: the demo study, when the server runs one; else the built-in flow.
    Ok((*app.demo_study.lock().unwrap(), None))
}

/// The participant a Prolific ID names (same study), if they came before.
async fn returning(app: &App, flow: &str, entry: &Entry) -> Result<Option<i64>, Response> {
    let Some(pid) = &entry.prolific_pid else { return Ok(None) };
    let existing: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM participants WHERE flow = ? AND prolific_pid = ? AND study_id IS ?")
            .bind(flow)
            .bind(pid)
            .bind(&entry.study_id)
            .fetch_optional(&app.pool)
            .await
            .map_err(try_again)?;
    Ok(existing.map(|(id,)| id))
}

/// The study (by link) an entry names without touching a slot's capacity.
async fn flow_name_of(app: &App, entry: &Entry) -> Result<String, Response> {
    let study = match (&entry.slot, entry.study) {
        (Some(slot), _) => {
            let r: Option<(i64,)> = sqlx::query_as("SELECT study_id FROM slots WHERE link_token = ?")
                .bind(slot)
                .fetch_optional(&app.pool)
                .await
                .map_err(try_again)?;
            r.map(|(s,)| s)
        }
        (None, Some(s)) => Some(s),
        (None, None) => *app.demo_study.lock().unwrap(),
    };
    Ok(study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}")))
}

/// The participant a link token or Prolific ID names, created on first arrival. A
/// returning Prolific participant gets a new link to their own record (earlier links
/// keep working, in every tab), even when the slot has filled since.
pub async fn enter(app: &App, entry: &Entry) -> Result<String, Response> {
    let valid = |s: &Option<String>| {
        s.as_deref().is_none_or(|v| {
            !v.is_empty() && v.len() <= 64 && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        })
    };
    if !valid(&entry.prolific_pid) || !valid(&entry.study_id) || !valid(&entry.session_id) {
        return Err(refuse(
            StatusCode::BAD_REQUEST,
            "bad_ids",
            "PROLIFIC_PID, STUDY_ID and SESSION_ID must be short alphanumeric ids",
        ));
    }
    let token = new_token();
    let now = now_iso();
    if entry.prolific_pid.is_some() {
        let flow = flow_name_of(app, entry).await?;
        if let Some(id) = returning(app, &flow, entry).await? {
            sqlx::query("INSERT INTO participant_links (token_hash, participant_id, created_at) VALUES (?, ?, ?)")
                .bind(token_hash(&token))
                .bind(id)
                .bind(&now)
                .execute(&app.pool)
                .await
                .map_err(try_again)?;
            return Ok(token);
        }
    }
    let (study, slot) = study_of(app, entry).await?;
    let entry_kind = if entry.prolific_pid.is_some() { "prolific" } else { "link" };
    let flow = study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}"));
    let language = content_of(app, study).await.pick_language(entry.lang.as_deref());
    // A study's session number and assignment are given at consent (`consent`).
    sqlx::query(
        "INSERT INTO participants (token_hash, flow, entry, prolific_pid, study_id, session_id, step, created_at, updated_at, corral_study, slot_id, language) VALUES (?, ?, ?, ?, ?, ?, 'consent', ?, ?, ?, ?, ?)",
    )
    .bind(token_hash(&token))
    .bind(&flow)
    .bind(entry_kind)
    .bind(&entry.prolific_pid)
    .bind(&entry.study_id)
    .bind(&entry.session_id)
    .bind(&now)
    .bind(&now)
    .bind(study)
    .bind(slot)
    .bind(language)
    .execute(&app.pool)
    .await
    .map_err(try_again)?;
    Ok(token)
}

/// The participant-facing content of a study (or of the built-in flow).
async fn content_of(app: &App, study: Option<i64>) -> Content {
    if let Some(id) = study {
        match load_study(app, id).await {
            Ok(s) => return s.content(),
            Err(_) => tracing::warn!("study {id} could not be read for its texts"),
        }
    }
    Plan::from_demo(&app.flow).content
}

/// The study an entry names (by its slot or its id), if any.
async fn study_named(app: &App, entry: &Entry) -> Option<i64> {
    match (&entry.slot, entry.study) {
        (Some(slot), _) => sqlx::query_as::<_, (i64,)>("SELECT study_id FROM slots WHERE link_token = ?")
            .bind(slot)
            .fetch_optional(&app.pool)
            .await
            .ok()
            .flatten()
            .map(|(s,)| s),
        (None, Some(s)) => Some(s),
        (None, None) => *app.demo_study.lock().unwrap(),
    }
}

/// A refusal of `/join` as a page for a browser: what happened, what to do and whom to
/// contact (the study's contact, in the participant's language), never JSON.
async fn refusal_page(app: &App, entry: &Entry, refused: Response) -> Response {
    let status = refused.status();
    let retry_after = refused.headers().get(axum::http::header::RETRY_AFTER).and_then(|v| v.to_str().ok()).map(str::to_string);
    let body = axum::body::to_bytes(refused.into_body(), 64 * 1024).await.unwrap_or_default();
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap_or_default();
    let code = if status == StatusCode::TOO_MANY_REQUESTS { "too_many" } else { v["code"].as_str().unwrap_or("error") };
    let study = if code == "study_unknown" { None } else { study_named(app, entry).await };
    let content = content_of(app, study).await;
    let lang = content.pick_language(entry.lang.as_deref());
    let (title, text) = match code {
        "slot_full" => ("full_title", "full_text"),
        "slot_not_open" => ("not_open_title", "not_open_text"),
        "slot_closed" => ("closed_title", "closed_text"),
        "slot_unknown" | "broken_link" => ("broken_title", "broken_text"),
        "study_unknown" => ("unknown_study_title", "unknown_study_text"),
        "study_only" => ("study_only_title", "study_only_text"),
        "bad_ids" => ("refused_title", "bad_ids_text"),
        "too_many" => ("refused_title", "too_many_text"),
        _ => ("error_title", "error_text"),
    };
    let text = content
        .string(text, &lang)
        .replace("{minutes}", &v["minutes"].as_f64().map_or_else(String::new, |m| m.to_string()))
        .replace("{seconds}", retry_after.as_deref().unwrap_or("60"));
    human_page(status, &content.string(title, &lang), &text, &content.contact_line(&lang), &lang)
}

/// The cookie that brings a browser back to its own record when it opens the same link
/// again (another tab, a lost personal link).
pub const JOIN_COOKIE: &str = "corral_join";

/// The record a browser's join cookie names, if it belongs to what `entry` names (the
/// same study and slot, or the same bare flow).
async fn same_link(app: &App, entry: &Entry, token: &str) -> Option<String> {
    let row = load(app, token).await.ok()?;
    let slot = match &entry.slot {
        Some(link) => {
            let r: Option<(i64,)> =
                sqlx::query_as("SELECT id FROM slots WHERE link_token = ?").bind(link).fetch_optional(&app.pool).await.ok()?;
            Some(r?.0)
        }
        None => None,
    };
    let study = match (&entry.slot, entry.study) {
        (Some(_), _) => row.corral_study,
        (None, Some(s)) => Some(s),
        (None, None) => *app.demo_study.lock().unwrap(),
    };
    // A finished record is not resumed: the next person at a shared lab computer starts afresh.
    (row.slot_id == slot && row.corral_study == study && entry.prolific_pid.is_none() && row.step != "done")
        .then(|| token.to_string())
}

/// `GET /join[?PROLIFIC_PID=..&STUDY_ID=..&SESSION_ID=..]`: a new (or returning)
/// participant; redirects to their personal link `/p/{token}`. A browser that opens the
/// same link again comes back to its own record (a cookie on `/join`); a returning
/// Prolific participant is recognised by their ids. Rate-limited per address.
pub async fn join(
    State(app): State<Arc<App>>,
    peer: Option<axum::Extension<crate::core::limits::Peer>>,
    jar: axum_extra::extract::cookie::CookieJar,
    headers: axum::http::HeaderMap,
    query: Result<Query<Entry>, axum::extract::rejection::QueryRejection>,
) -> Response {
    let addr = crate::http::routes::peer(&peer);
    // A browser gets pages; a script (no `text/html` in Accept) gets JSON.
    let browser = headers.get(axum::http::header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|a| a.contains("text/html"));
    // A link cut or mangled on the way (`?study=1x`): not a bare error line.
    let mut entry = match query {
        Ok(Query(e)) => e,
        Err(e) => {
            let refused = refuse(StatusCode::BAD_REQUEST, "broken_link", format!("this link is not whole: {}", e.body_text()));
            return if browser { refusal_page(&app, &Entry::default(), refused).await } else { refused };
        }
    };
    if entry.lang.is_none() {
        entry.lang =
            headers.get(axum::http::header::ACCEPT_LANGUAGE).and_then(|v| v.to_str().ok()).map(|s| s.chars().take(200).collect());
    }
    {
        let limit = app.config.limits.joins_per_minute as usize;
        let refused = {
            let mut rl = app.join_limiter.lock().unwrap();
            if rl.try_take(&addr, limit) {
                None
            } else {
                let after = rl.retry_after_s(&addr);
                Some(crate::http::routes::too_many(
                    after,
                    format!("at most {limit} arrivals a minute from one address; try again in {after} s"),
                ))
            }
        };
        if let Some(r) = refused {
            return if browser { refusal_page(&app, &entry, r).await } else { r };
        }
    }
    if let Some(c) = jar.get(JOIN_COOKIE)
        && let Some(token) = same_link(&app, &entry, c.value()).await
    {
        return Redirect::to(&format!("/p/{token}")).into_response();
    }
    match enter(&app, &entry).await {
        Ok(token) => {
            let cookie = axum_extra::extract::cookie::Cookie::build((JOIN_COOKIE, token.clone()))
                .http_only(true)
                .same_site(axum_extra::extract::cookie::SameSite::Lax)
                .secure(crate::http::admin::secure_cookies(&app))
                .path("/join")
                .max_age(time::Duration::hours(6))
                .build();
            (jar.add(cookie), Redirect::to(&format!("/p/{token}"))).into_response()
        }
        Err(e) if browser => refusal_page(&app, &entry, e).await,
        Err(e) => e,
    }
}
