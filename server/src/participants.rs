//! The participant flow: entry (link or Prolific), consent, demographics, instructions,
//! a controls check, practice, the lobby (pairing, with a timeout and a fallback),
//! trials with breaks, debrief, completion code. The server is the source of truth: each
//! step is validated here and stored in SQLite, so a reload (or a server restart)
//! resumes where the participant was. A participant reaches only their own record, by
//! their own token.

use crate::api::{RoomRequest, resolve};
use crate::app::{App, new_token, token_hash};
use crate::store::now_iso;
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect, Response};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The steps, in order.
pub const STEPS: [&str; 9] = ["consent", "demographics", "instructions", "controls", "practice", "lobby", "trials", "debrief", "done"];

/// What a participant goes through (the study design of the flow).
#[derive(Clone, Debug, Serialize)]
pub struct FlowConfig {
    /// Name stored with each participant.
    pub name: String,
    /// Shown on the consent page.
    pub consent_text: String,
    /// The practice room (solo).
    pub practice: RoomRequest,
    /// The paired room; `kind` is set to `human-human` when a partner is found.
    pub trials: RoomRequest,
    /// How long the lobby waits for a partner, s.
    pub lobby_timeout_s: f64,
    /// What happens then: `aa` (play with an artificial partner) or `end`.
    pub lobby_fallback: String,
    /// Completion codes by outcome.
    pub codes: CompletionCodes,
    /// Where to send the participant at the end (`{code}` is replaced), e.g. Prolific's.
    pub redirect: Option<String>,
}

/// Distinct completion codes per outcome.
#[derive(Clone, Debug, Serialize)]
pub struct CompletionCodes {
    pub completed: String,
    pub no_partner: String,
    pub interrupted: String,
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
            consent_text: "You will herd virtual cows into a red zone, alone and then with a partner (a person or an artificial herder). \
                It takes about 10 minutes. We record your movements in the game and the answers you give; nothing that identifies you. \
                You may stop at any time."
                .into(),
            practice: room("solo", "iniExperimentA", "1-2"),
            trials: RoomRequest { break_every: Some(2), break_s: Some(10.0), ..room("human-aa", "iniExperimentC-HumanAA-HumanPlayer1", "7-9") },
            lobby_timeout_s: 60.0,
            lobby_fallback: "aa".into(),
            codes: CompletionCodes { completed: "CORRAL-DONE".into(), no_partner: "CORRAL-NOPARTNER".into(), interrupted: "CORRAL-INTERRUPTED".into() },
            redirect: None,
        }
    }
}

fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

fn err(status: StatusCode, msg: impl Into<String>) -> Response {
    (status, Json(serde_json::json!({ "error": msg.into() }))).into_response()
}

#[derive(sqlx::FromRow, Debug, Clone)]
struct Row {
    id: i64,
    step: String,
    room_id: Option<i64>,
    seat_token: Option<String>,
    lobby_since: Option<f64>,
    outcome: Option<String>,
    completion_code: Option<String>,
}

/// What the client is told of its participant.
#[derive(Serialize)]
struct View {
    step: String,
    steps: &'static [&'static str],
    consent_text: Option<String>,
    /// The seat token of the practice or trials room.
    seat_token: Option<String>,
    lobby_waited_s: Option<f64>,
    lobby_timeout_s: f64,
    outcome: Option<String>,
    completion_code: Option<String>,
    redirect: Option<String>,
}

async fn load(app: &App, token: &str) -> Result<Row, Response> {
    sqlx::query_as::<_, Row>(
        "SELECT id, step, room_id, seat_token, lobby_since, outcome, completion_code FROM participants WHERE token_hash = ?",
    )
    .bind(token_hash(token))
    .fetch_optional(&app.pool)
    .await
    .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?
    .ok_or_else(|| err(StatusCode::NOT_FOUND, "unknown participant link; check the address you were given"))
}

async fn set_step(app: &App, id: i64, step: &str) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET step = ?, updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    Ok(())
}

fn expect_step(row: &Row, step: &str) -> Result<(), Response> {
    if row.step != step {
        return Err(err(StatusCode::CONFLICT, format!("this is not the current step: you are at `{}`", row.step)));
    }
    Ok(())
}

/// Opens a room for `req` and returns (room id, the human seat tokens in order).
fn open(app: &App, req: RoomRequest) -> Result<(i64, Vec<String>), Response> {
    let spec = resolve(req, app.config.grace_s).map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("flow room: {e}")))?;
    let opened = app.open_room(spec);
    Ok((opened.room_id, opened.seats.into_iter().filter_map(|s| s.token).collect()))
}

async fn assign_room(app: &App, id: i64, step: &str, room_id: i64, seat: &str) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET step = ?, room_id = ?, seat_token = ?, lobby_since = NULL, updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(room_id)
        .bind(seat)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    Ok(())
}

async fn finish(app: &App, id: i64, outcome: &str) -> Result<(), Response> {
    let f = &app.flow;
    let code = match outcome {
        "completed" => &f.codes.completed,
        "no_partner" => &f.codes.no_partner,
        _ => &f.codes.interrupted,
    };
    sqlx::query("UPDATE participants SET step = 'debrief', outcome = ?, completion_code = ?, room_id = NULL, seat_token = NULL, updated_at = ? WHERE id = ?")
        .bind(outcome)
        .bind(code)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    Ok(())
}

/// Advances what the server itself decides: a finished practice or trials room, the
/// lobby's pairing and timeout.
async fn advance(app: &App, row: &mut Row) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET last_seen = ? WHERE id = ?").bind(unix_s()).bind(row.id).execute(&app.pool).await.ok();
    if let ("practice" | "trials", Some(room_id)) = (row.step.as_str(), row.room_id) {
        let end = app.rooms.lock().unwrap().get(&room_id).map(|h| {
            let h = h.health.lock().unwrap();
            (h.finished, h.end_reason.clone())
        });
        match end {
            Some((true, reason)) => {
                let done = reason.as_deref() == Some("all_trials_done");
                if row.step == "practice" && done {
                    sqlx::query("UPDATE participants SET step = 'lobby', room_id = NULL, seat_token = NULL, updated_at = ? WHERE id = ?")
                        .bind(now_iso())
                        .bind(row.id)
                        .execute(&app.pool)
                        .await
                        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
                } else {
                    finish(app, row.id, if done { "completed" } else { "interrupted" }).await?;
                }
            }
            // The room is gone (a server restart): the session cannot go on.
            None => finish(app, row.id, "interrupted").await?,
            _ => {}
        }
    }
    if row.step == "lobby" {
        pair(app, row).await?;
    }
    *row = reload(app, row.id).await?;
    Ok(())
}

async fn reload(app: &App, id: i64) -> Result<Row, Response> {
    sqlx::query_as::<_, Row>("SELECT id, step, room_id, seat_token, lobby_since, outcome, completion_code FROM participants WHERE id = ?")
        .bind(id)
        .fetch_one(&app.pool)
        .await
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))
}

/// Pairs arrivals in the lobby; after the timeout, the flow's fallback.
async fn pair(app: &App, row: &Row) -> Result<(), Response> {
    let _lobby = app.lobby.lock().await;
    let row = reload(app, row.id).await?;
    if row.step != "lobby" {
        return Ok(());
    }
    let now = unix_s();
    let since = match row.lobby_since {
        Some(s) => s,
        None => {
            sqlx::query("UPDATE participants SET lobby_since = ? WHERE id = ?").bind(now).bind(row.id).execute(&app.pool).await.ok();
            now
        }
    };
    // Someone else waiting, and still here (seen in the last 5 s)?
    let other: Option<(i64,)> = sqlx::query_as(
        "SELECT id FROM participants WHERE flow = ? AND step = 'lobby' AND id != ? AND last_seen > ? ORDER BY lobby_since LIMIT 1",
    )
    .bind(&app.flow.name)
    .bind(row.id)
    .bind(now - 5.0)
    .fetch_optional(&app.pool)
    .await
    .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    if let Some((other,)) = other {
        let mut req = app.flow.trials.clone();
        req.kind = "human-human".into();
        if req.conditions.as_deref().is_some_and(|c| c.contains("HumanAA")) {
            req.conditions = Some("iniExperimentC".into());
        }
        let (room, seats) = open(app, req)?;
        // The one who waited longer is player 1.
        assign_room(app, other, "trials", room, &seats[0]).await?;
        assign_room(app, row.id, "trials", room, &seats[1]).await?;
    } else if now - since >= app.flow.lobby_timeout_s {
        if app.flow.lobby_fallback == "aa" {
            let mut req = app.flow.trials.clone();
            req.kind = "human-aa".into();
            let (room, seats) = open(app, req)?;
            assign_room(app, row.id, "trials", room, &seats[0]).await?;
        } else {
            finish(app, row.id, "no_partner").await?;
        }
    }
    Ok(())
}

fn view(app: &App, row: &Row) -> View {
    View {
        step: row.step.clone(),
        steps: &STEPS,
        consent_text: (row.step == "consent").then(|| app.flow.consent_text.clone()),
        seat_token: row.seat_token.clone(),
        lobby_waited_s: row.lobby_since.filter(|_| row.step == "lobby").map(|s| unix_s() - s),
        lobby_timeout_s: app.flow.lobby_timeout_s,
        outcome: row.outcome.clone(),
        completion_code: if row.step == "done" { row.completion_code.clone() } else { None },
        redirect: match (&app.flow.redirect, &row.completion_code) {
            (Some(r), Some(c)) if row.step == "done" => Some(r.replace("{code}", c)),
            _ => None,
        },
    }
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
    Json(view(&app, &row)).into_response()
}

/// A step's answer.
#[derive(Deserialize, Debug)]
#[serde(tag = "step", rename_all = "snake_case", deny_unknown_fields)]
pub enum StepAnswer {
    Consent { agree: bool },
    Demographics { age: u32, gender: String, handedness: String, gaming: String },
    Instructions,
    Controls { keys: Vec<String>, mouse_moved: bool },
    Debrief { comments: Option<String> },
}

/// `POST /api/participants/{token}`: answers the current step.
pub async fn post(State(app): State<Arc<App>>, Path(token): Path<String>, body: Result<Json<StepAnswer>, axum::extract::rejection::JsonRejection>) -> Response {
    let Json(answer) = match body {
        Ok(b) => b,
        Err(e) => return err(StatusCode::BAD_REQUEST, format!("bad answer: {}", e.body_text())),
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
    Json(view(&app, &row)).into_response()
}

async fn answer_step(app: &App, row: &Row, answer: StepAnswer) -> Result<(), Response> {
    let now = now_iso();
    match answer {
        StepAnswer::Consent { agree } => {
            expect_step(row, "consent")?;
            if !agree {
                return Err(err(StatusCode::BAD_REQUEST, "taking part needs your consent; close this page if you do not wish to continue"));
            }
            sqlx::query("UPDATE participants SET consent_at = ? WHERE id = ?").bind(&now).bind(row.id).execute(&app.pool).await.ok();
            set_step(app, row.id, "demographics").await
        }
        StepAnswer::Demographics { age, gender, handedness, gaming } => {
            expect_step(row, "demographics")?;
            let one_of = |v: &str, name: &str, allowed: &[&str]| {
                if allowed.contains(&v) { Ok(()) } else { Err(err(StatusCode::BAD_REQUEST, format!("{name} must be one of {}", allowed.join(", ")))) }
            };
            if !(18..=100).contains(&age) {
                return Err(err(StatusCode::BAD_REQUEST, "age must be between 18 and 100"));
            }
            one_of(&gender, "gender", &["female", "male", "non-binary", "other", "prefer not to say"])?;
            one_of(&handedness, "handedness", &["left", "right", "ambidextrous"])?;
            one_of(&gaming, "gaming", &["never", "less than monthly", "monthly", "weekly", "daily"])?;
            let d = serde_json::json!({ "age": age, "gender": gender, "handedness": handedness, "gaming": gaming });
            sqlx::query("UPDATE participants SET demographics = ? WHERE id = ?").bind(d.to_string()).bind(row.id).execute(&app.pool).await.ok();
            set_step(app, row.id, "instructions").await
        }
        StepAnswer::Instructions => {
            expect_step(row, "instructions")?;
            set_step(app, row.id, "controls").await
        }
        StepAnswer::Controls { keys, mouse_moved } => {
            expect_step(row, "controls")?;
            let missing: Vec<&str> = ["w", "a", "s", "d"].into_iter().filter(|k| !keys.iter().any(|x| x.eq_ignore_ascii_case(k))).collect();
            if !missing.is_empty() || !mouse_moved {
                return Err(err(StatusCode::BAD_REQUEST, format!("controls check not passed: keys missing {missing:?}, mouse moved: {mouse_moved}")));
            }
            sqlx::query("UPDATE participants SET controls_ok_at = ? WHERE id = ?").bind(&now).bind(row.id).execute(&app.pool).await.ok();
            let (room, seats) = open(app, app.flow.practice.clone())?;
            assign_room(app, row.id, "practice", room, &seats[0]).await
        }
        StepAnswer::Debrief { comments } => {
            expect_step(row, "debrief")?;
            let comments = comments.map(|c| c.chars().take(4000).collect::<String>());
            sqlx::query("UPDATE participants SET comments = ? WHERE id = ?").bind(comments).bind(row.id).execute(&app.pool).await.ok();
            set_step(app, row.id, "done").await
        }
    }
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
}

/// The participant a link token or Prolific ID names, created on first arrival.
pub async fn enter(app: &App, entry: &Entry) -> Result<String, Response> {
    let valid = |s: &Option<String>| s.as_deref().is_none_or(|v| !v.is_empty() && v.len() <= 64 && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'));
    if !valid(&entry.prolific_pid) || !valid(&entry.study_id) || !valid(&entry.session_id) {
        return Err(err(StatusCode::BAD_REQUEST, "PROLIFIC_PID, STUDY_ID and SESSION_ID must be short alphanumeric ids"));
    }
    let token = new_token();
    let now = now_iso();
    let entry_kind = if entry.prolific_pid.is_some() { "prolific" } else { "link" };
    if let Some(pid) = &entry.prolific_pid {
        // The same Prolific participant coming back gets a fresh link to the same record.
        let existing: Option<(i64,)> = sqlx::query_as("SELECT id FROM participants WHERE flow = ? AND prolific_pid = ? AND study_id IS ?")
            .bind(&app.flow.name)
            .bind(pid)
            .bind(&entry.study_id)
            .fetch_optional(&app.pool)
            .await
            .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
        if let Some((id,)) = existing {
            sqlx::query("UPDATE participants SET token_hash = ?, updated_at = ? WHERE id = ?").bind(token_hash(&token)).bind(&now).bind(id).execute(&app.pool).await.ok();
            return Ok(token);
        }
    }
    sqlx::query(
        "INSERT INTO participants (token_hash, flow, entry, prolific_pid, study_id, session_id, step, created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?, 'consent', ?, ?)",
    )
    .bind(token_hash(&token))
    .bind(&app.flow.name)
    .bind(entry_kind)
    .bind(&entry.prolific_pid)
    .bind(&entry.study_id)
    .bind(&entry.session_id)
    .bind(&now)
    .bind(&now)
    .execute(&app.pool)
    .await
    .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    Ok(token)
}

/// `GET /join[?PROLIFIC_PID=..&STUDY_ID=..&SESSION_ID=..]`: a new (or returning Prolific)
/// participant; redirects to their personal link `/p/{token}`.
pub async fn join(State(app): State<Arc<App>>, Query(entry): Query<Entry>) -> Response {
    match enter(&app, &entry).await {
        Ok(token) => Redirect::to(&format!("/p/{token}")).into_response(),
        Err(e) => e,
    }
}
