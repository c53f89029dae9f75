//! The participant flow: entry (link or Prolific), consent, demographics, instructions,
//! a controls check, practice, the lobby (pairing, with a timeout and a fallback),
//! trials with breaks, debrief, completion code. The server is the source of truth: each
//! step is validated here and stored in SQLite, so a reload (or a server restart)
//! resumes where the participant was. A participant reaches only their own record, by
//! their own token.

use crate::api::{RoomRequest, resolve};
use crate::app::{App, db_error, json_error as err, new_token, token_hash, unix_s};
use crate::store::now_iso;
use crate::studies::{Assignment, StudyFile};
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

/// What one participant goes through: the server's demo flow, or their study and
/// session assignment.
#[derive(Clone, Debug)]
struct Plan {
    consent_text: String,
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
    codes: CompletionCodes,
    redirect: Option<String>,
    /// Player 1 and 2 swapped.
    swap: bool,
}

fn block_room(s: &StudyFile, kind: &str, conditions: &str, ids: &[u32], time_limit_s: Option<f64>) -> RoomRequest {
    RoomRequest {
        kind: kind.into(),
        conditions: Some(conditions.into()),
        trials: Some(ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")),
        time_limit_s,
        countdown_s: Some(s.countdown_s),
        inter_trial_s: Some(s.inter_trial_s),
        break_every: Some(s.break_every),
        break_s: Some(s.break_s),
        ..RoomRequest::default()
    }
}

impl Plan {
    fn from_demo(f: &FlowConfig) -> Self {
        Plan {
            consent_text: f.consent_text.clone(),
            solo: vec![f.practice.clone()],
            paired: vec![f.trials.clone()],
            partner: "human".into(),
            aa_policy: f.trials.policy.clone().unwrap_or_else(|| "sca".into()),
            lobby_timeout_s: f.lobby_timeout_s,
            lobby_fallback: f.lobby_fallback.clone(),
            codes: f.codes.clone(),
            redirect: f.redirect.clone(),
            swap: false,
        }
    }

    fn from_study(s: &StudyFile, a: &Assignment) -> Self {
        let mut solo = Vec::new();
        let mut paired = Vec::new();
        for (b, (file, ids)) in s.blocks.iter().zip(&a.blocks) {
            let r = block_room(s, if b.mode == "solo" { "solo" } else { "human-human" }, file, ids, b.time_limit_s);
            if b.mode == "solo" { solo.push(r) } else { paired.push(r) }
        }
        Plan {
            consent_text: s.consent.clone(),
            solo,
            paired,
            partner: s.partner.clone(),
            aa_policy: a.aa_condition.and_then(|i| s.aa_conditions.get(i)).map_or_else(|| "sca".into(), |c| c.policy.clone()),
            lobby_timeout_s: s.lobby_timeout_s,
            lobby_fallback: s.lobby_fallback.clone(),
            codes: CompletionCodes { completed: s.completion_codes.completed.clone(), no_partner: s.completion_codes.no_partner.clone(), interrupted: s.completion_codes.interrupted.clone() },
            redirect: s.redirect.clone(),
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
    seat_token: Option<String>,
    lobby_since: Option<f64>,
    outcome: Option<String>,
    completion_code: Option<String>,
    corral_study: Option<i64>,
    slot_id: Option<i64>,
    assignment: Option<String>,
    block_index: i64,
    partner_id: Option<i64>,
}

const ROW_COLUMNS: &str = "id, step, room_id, seat_token, lobby_since, outcome, completion_code, corral_study, slot_id, assignment, block_index, partner_id";

/// The participant's plan: their study's, or the demo flow.
async fn plan(app: &App, row: &Row) -> Result<Plan, Response> {
    let (Some(study), Some(a)) = (row.corral_study, &row.assignment) else { return Ok(Plan::from_demo(&app.flow)) };
    let s = load_study(app, study).await?;
    let a: Assignment = serde_json::from_str(a).map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("stored assignment: {e}")))?;
    Ok(Plan::from_study(&s, &a))
}

/// A stored study, parsed.
pub async fn load_study(app: &App, id: i64) -> Result<StudyFile, Response> {
    let row: Option<(String, String)> = sqlx::query_as("SELECT source, file FROM studies WHERE id = ?").bind(id).fetch_optional(&app.pool).await.unwrap_or(None);
    let (source, file) = row.ok_or_else(|| err(StatusCode::NOT_FOUND, format!("no study {id}")))?;
    StudyFile::parse(&source, &file).map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e))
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
    sqlx::query_as::<_, Row>(&format!("SELECT {ROW_COLUMNS} FROM participants WHERE token_hash = ?"))
    .bind(token_hash(token))
    .fetch_optional(&app.pool)
    .await
    .map_err(db_error)?
    .ok_or_else(|| err(StatusCode::NOT_FOUND, "unknown participant link; check the address you were given"))
}

async fn set_step(app: &App, id: i64, step: &str) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET step = ?, updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(db_error)?;
    Ok(())
}

fn expect_step(row: &Row, step: &str) -> Result<(), Response> {
    if row.step != step {
        return Err(err(StatusCode::CONFLICT, format!("this is not the current step: you are at `{}`", row.step)));
    }
    Ok(())
}

/// Opens a room for `req` and returns (room id, the human seat tokens in order).
fn open(app: &App, req: RoomRequest, study: Option<i64>) -> Result<(i64, Vec<String>), Response> {
    let mut spec = resolve(req, app.config.grace_s).map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("flow room: {e}")))?;
    spec.study_id = study;
    let opened = app.open_room(spec);
    Ok((opened.room_id, opened.seats.into_iter().filter_map(|s| s.token).collect()))
}

async fn assign_room(app: &App, id: i64, step: &str, block: usize, room_id: i64, seat: &str) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET step = ?, block_index = ?, room_id = ?, seat_token = ?, lobby_since = NULL, updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(block as i64)
        .bind(room_id)
        .bind(seat)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(db_error)?;
    Ok(())
}

async fn finish(app: &App, id: i64, plan: &Plan, outcome: &str) -> Result<(), Response> {
    let code = match outcome {
        "completed" => &plan.codes.completed,
        "no_partner" => &plan.codes.no_partner,
        _ => &plan.codes.interrupted,
    };
    sqlx::query("UPDATE participants SET step = 'debrief', outcome = ?, completion_code = ?, room_id = NULL, seat_token = NULL, updated_at = ? WHERE id = ?")
        .bind(outcome)
        .bind(code)
        .bind(now_iso())
        .bind(id)
        .execute(&app.pool)
        .await
        .map_err(db_error)?;
    Ok(())
}

/// Advances what the server itself decides: a finished room (next block, the lobby,
/// or the debrief), the lobby's pairing and timeout.
async fn advance(app: &App, row: &mut Row) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET last_seen = ? WHERE id = ?").bind(unix_s()).bind(row.id).execute(&app.pool).await.ok();
    let plan = plan(app, row).await?;
    if let ("practice" | "trials", Some(room_id)) = (row.step.as_str(), row.room_id) {
        let end = app.rooms.lock().unwrap().get(&room_id).map(|h| {
            let h = h.health.lock().unwrap();
            (h.finished, h.end_reason.clone())
        });
        match end {
            Some((true, reason)) if reason.as_deref() == Some("all_trials_done") => next_block(app, row, &plan).await?,
            Some((true, _)) => finish(app, row.id, &plan, "interrupted").await?,
            // The room is gone (a server restart): the session cannot go on.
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
            let (room, seats) = open(app, req.clone(), fresh.corral_study)?;
            return assign_room(app, row.id, "practice", next, room, &seats[0]).await;
        }
        if plan.paired.is_empty() {
            return finish(app, row.id, plan, "completed").await;
        }
        sqlx::query("UPDATE participants SET step = 'lobby', block_index = 0, room_id = NULL, seat_token = NULL, updated_at = ? WHERE id = ?")
            .bind(now_iso())
            .bind(row.id)
            .execute(&app.pool)
            .await
            .map_err(db_error)?;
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
    let (room, seats) = open(app, req, fresh.corral_study)?;
    match fresh.partner_id {
        None => assign_room(app, row.id, "trials", next, room, &seats[0]).await,
        Some(p) => {
            // Seats keep the pair's order: player 1 is `first`.
            let first: (i64,) = sqlx::query_as("SELECT MIN(id) FROM participants WHERE id IN (?, ?)").bind(row.id).bind(p).fetch_one(&app.pool).await.unwrap_or((row.id,));
            let (one, two) = if first.0 == row.id { (row.id, p) } else { (p, row.id) };
            let (one, two) = if plan.swap { (two, one) } else { (one, two) };
            assign_room(app, one, "trials", next, room, &seats[0]).await?;
            assign_room(app, two, "trials", next, room, &seats[1]).await
        }
    }
}

async fn reload(app: &App, id: i64) -> Result<Row, Response> {
    sqlx::query_as::<_, Row>(&format!("SELECT {ROW_COLUMNS} FROM participants WHERE id = ?"))
        .bind(id)
        .fetch_one(&app.pool)
        .await
        .map_err(db_error)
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
            sqlx::query("UPDATE participants SET lobby_since = ? WHERE id = ?").bind(now).bind(row.id).execute(&app.pool).await.ok();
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
        .map_err(db_error)?
    };
    if let Some((other,)) = other {
        // The one who waited longer leads: their assignment sets the pair's orders and swap.
        let lead = reload(app, other).await?;
        let lead_plan = self::plan(app, &lead).await?;
        let req = lead_plan.paired_room(0, false).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
        let (room, seats) = open(app, req, row.corral_study)?;
        let (one, two) = if lead_plan.swap { (row.id, other) } else { (other, row.id) };
        assign_room(app, one, "trials", 0, room, &seats[0]).await?;
        assign_room(app, two, "trials", 0, room, &seats[1]).await?;
        for (a, b) in [(other, row.id), (row.id, other)] {
            sqlx::query("UPDATE participants SET partner_id = ? WHERE id = ?").bind(b).bind(a).execute(&app.pool).await.ok();
        }
    } else if with_aa_now || now - since >= plan.lobby_timeout_s {
        if with_aa_now || plan.lobby_fallback == "aa" {
            let req = plan.paired_room(0, true).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
            let (room, seats) = open(app, req, row.corral_study)?;
            assign_room(app, row.id, "trials", 0, room, &seats[0]).await?;
        } else {
            finish(app, row.id, plan, "no_partner").await?;
        }
    }
    Ok(())
}

fn view(plan: &Plan, row: &Row) -> View {
    View {
        step: row.step.clone(),
        steps: &STEPS,
        consent_text: (row.step == "consent").then(|| plan.consent_text.clone()),
        seat_token: row.seat_token.clone(),
        lobby_waited_s: row.lobby_since.filter(|_| row.step == "lobby").map(|s| unix_s() - s),
        lobby_timeout_s: plan.lobby_timeout_s,
        outcome: row.outcome.clone(),
        completion_code: if row.step == "done" { row.completion_code.clone() } else { None },
        redirect: match (&plan.redirect, &row.completion_code) {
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
    match plan(&app, &row).await {
        Ok(p) => Json(view(&p, &row)).into_response(),
        Err(e) => e,
    }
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
    match plan(&app, &row).await {
        Ok(p) => Json(view(&p, &row)).into_response(),
        Err(e) => e,
    }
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
            let plan = plan(app, row).await?;
            match plan.solo.first() {
                Some(req) => {
                    let (room, seats) = open(app, req.clone(), row.corral_study)?;
                    assign_room(app, row.id, "practice", 0, room, &seats[0]).await
                }
                None => set_step(app, row.id, "lobby").await,
            }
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
    /// A study link: `/join?study=ID`.
    pub study: Option<i64>,
    /// A slot link: `/join?slot=TOKEN`.
    pub slot: Option<String>,
}

/// Which study and slot an arrival belongs to; refuses closed or full slots.
async fn study_of(app: &App, entry: &Entry) -> Result<(Option<i64>, Option<i64>), Response> {
    if let Some(slot) = &entry.slot {
        let row: Option<(i64, i64, f64, f64, i64)> = sqlx::query_as("SELECT id, study_id, starts_at, ends_at, capacity FROM slots WHERE link_token = ?")
            .bind(slot)
            .fetch_optional(&app.pool)
            .await
            .unwrap_or(None);
        let (id, study, starts, ends, capacity) = row.ok_or_else(|| err(StatusCode::NOT_FOUND, "unknown slot link; check the address you were given"))?;
        let now = unix_s();
        if now < starts {
            return Err(err(StatusCode::FORBIDDEN, format!("this session opens in {} minutes", ((starts - now) / 60.0).ceil())));
        }
        if now > ends {
            return Err(err(StatusCode::FORBIDDEN, "this session has closed"));
        }
        let (taken,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM participants WHERE slot_id = ?").bind(id).fetch_one(&app.pool).await.unwrap_or((0,));
        if taken >= capacity {
            return Err(err(StatusCode::FORBIDDEN, "this session is full"));
        }
        return Ok((Some(study), Some(id)));
    }
    if let Some(study) = entry.study {
        load_study(app, study).await?;
        return Ok((Some(study), None));
    }
    // A bare /join: the demo study, when the server runs one; else the built-in flow.
    Ok((*app.demo_study.lock().unwrap(), None))
}

/// The participant a link token or Prolific ID names, created on first arrival.
pub async fn enter(app: &App, entry: &Entry) -> Result<String, Response> {
    let valid = |s: &Option<String>| s.as_deref().is_none_or(|v| !v.is_empty() && v.len() <= 64 && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'));
    if !valid(&entry.prolific_pid) || !valid(&entry.study_id) || !valid(&entry.session_id) {
        return Err(err(StatusCode::BAD_REQUEST, "PROLIFIC_PID, STUDY_ID and SESSION_ID must be short alphanumeric ids"));
    }
    let (study, slot) = study_of(app, entry).await?;
    let token = new_token();
    let now = now_iso();
    let entry_kind = if entry.prolific_pid.is_some() { "prolific" } else { "link" };
    let flow = study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}"));
    if let Some(pid) = &entry.prolific_pid {
        // The same Prolific participant coming back gets a fresh link to the same record.
        let existing: Option<(i64,)> = sqlx::query_as("SELECT id FROM participants WHERE flow = ? AND prolific_pid = ? AND study_id IS ?")
            .bind(&flow)
            .bind(pid)
            .bind(&entry.study_id)
            .fetch_optional(&app.pool)
            .await
            .map_err(db_error)?;
        if let Some((id,)) = existing {
            sqlx::query("UPDATE participants SET token_hash = ?, updated_at = ? WHERE id = ?").bind(token_hash(&token)).bind(&now).bind(id).execute(&app.pool).await.ok();
            return Ok(token);
        }
    }
    // A study's sessions are numbered in arrival order; each gets its stored assignment.
    let _guard = app.lobby.lock().await;
    let (session, assignment) = match study {
        Some(id) => {
            let s = load_study(app, id).await?;
            let (k,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(session_index) + 1, 0) FROM participants WHERE corral_study = ?")
                .bind(id)
                .fetch_one(&app.pool)
                .await
                .map_err(db_error)?;
            (Some(k), Some(serde_json::to_string(&s.assignment(k as u32)).unwrap_or_default()))
        }
        None => (None, None),
    };
    sqlx::query(
        "INSERT INTO participants (token_hash, flow, entry, prolific_pid, study_id, session_id, step, created_at, updated_at, corral_study, slot_id, session_index, assignment) VALUES (?, ?, ?, ?, ?, ?, 'consent', ?, ?, ?, ?, ?, ?)",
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
    .bind(session)
    .bind(assignment)
    .execute(&app.pool)
    .await
    .map_err(db_error)?;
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
