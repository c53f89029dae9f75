//! The participant flow: entry (link or Prolific), consent, demographics, instructions,
//! a controls check, practice, the lobby (pairing, with a timeout and a fallback),
//! trials with breaks, debrief, completion code. The server is the source of truth: each
//! step is validated here and stored in SQLite, so a reload (or a server restart)
//! resumes where the participant was. A participant reaches only their own record, by
//! their own token.

use crate::api::{Caller, RoomRequest, resolve};
use crate::app::{App, Opener, db_error, json_error as err, new_token, token_hash, unix_s};
use crate::store::now_iso;
use crate::studies::{Assignment, StudyFile};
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
        profile: s.profile.clone(),
        parameters: (!s.parameters.is_empty()).then(|| s.parameters.clone()),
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
            codes: CompletionCodes {
                completed: s.completion_codes.completed.clone(),
                no_partner: s.completion_codes.no_partner.clone(),
                interrupted: s.completion_codes.interrupted.clone(),
            },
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
    lobby_since: Option<f64>,
    outcome: Option<String>,
    completion_code: Option<String>,
    corral_study: Option<i64>,
    slot_id: Option<i64>,
    assignment: Option<String>,
    block_index: i64,
    partner_id: Option<i64>,
}

const ROW_COLUMNS: &str =
    "id, step, room_id, lobby_since, outcome, completion_code, corral_study, slot_id, assignment, block_index, partner_id";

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
    let row: Option<(String, String)> =
        sqlx::query_as("SELECT source, file FROM studies WHERE id = ?").bind(id).fetch_optional(&app.pool).await.unwrap_or(None);
    let (source, file) = row.ok_or_else(|| err(StatusCode::NOT_FOUND, format!("no study {id}")))?;
    tokio::task::spawn_blocking(move || StudyFile::parse(&source, &file))
        .await
        .unwrap_or_else(|e| Err(format!("parsing the study failed: {e}")))
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e))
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
    if token.len() > 64 {
        return Err(err(StatusCode::NOT_FOUND, "unknown participant link; check the address you were given"));
    }
    let hash = token_hash(token);
    sqlx::query_as::<_, Row>(&format!(
        "SELECT {ROW_COLUMNS} FROM participants WHERE token_hash = ? OR id = (SELECT participant_id FROM participant_links WHERE token_hash = ?)"
    ))
    .bind(&hash)
    .bind(&hash)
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
    let opened = app.open_room_as(spec, Opener::Participants(owners.to_vec())).map_err(|f| f.response())?;
    Ok(opened.room_id)
}

async fn assign_room(app: &App, id: i64, step: &str, block: usize, room_id: i64) -> Result<(), Response> {
    sqlx::query("UPDATE participants SET step = ?, block_index = ?, room_id = ?, seat_token_hash = ?, lobby_since = NULL, updated_at = ? WHERE id = ?")
        .bind(step)
        .bind(block as i64)
        .bind(room_id)
        .bind(token_hash(&app.seat_token(id, room_id)))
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
    sqlx::query("UPDATE participants SET step = 'debrief', outcome = ?, completion_code = ?, room_id = NULL, seat_token_hash = NULL, updated_at = ? WHERE id = ?")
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
        // A room finished a while ago is no longer held in memory: its end is in the log.
        let end = match end {
            Some(e) => Some(e),
            None => {
                let logged: Option<(Option<String>,)> =
                    sqlx::query_as("SELECT end_reason FROM rooms WHERE id = ? AND ended_at IS NOT NULL")
                        .bind(room_id)
                        .fetch_optional(&app.pool)
                        .await
                        .map_err(db_error)?;
                logged.map(|(r,)| (true, r))
            }
        };
        match end {
            Some((true, reason)) if reason.as_deref() == Some("all_trials_done") => next_block(app, row, &plan).await?,
            Some((true, _)) => finish(app, row.id, &plan, "interrupted").await?,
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
                .unwrap_or((row.id,));
            let (one, two) = if first.0 == row.id { (row.id, p) } else { (p, row.id) };
            let (one, two) = if plan.swap { (two, one) } else { (one, two) };
            let room = open(app, req, fresh.corral_study, &[one, two]).await?;
            assign_room(app, one, "trials", next, room).await?;
            assign_room(app, two, "trials", next, room).await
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
            sqlx::query("UPDATE participants SET lobby_since = ? WHERE id = ?")
                .bind(now)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .ok();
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
        let (one, two) = if lead_plan.swap { (row.id, other) } else { (other, row.id) };
        let room = open(app, req, row.corral_study, &[one, two]).await?;
        assign_room(app, one, "trials", 0, room).await?;
        assign_room(app, two, "trials", 0, room).await?;
        for (a, b) in [(other, row.id), (row.id, other)] {
            sqlx::query("UPDATE participants SET partner_id = ? WHERE id = ?").bind(b).bind(a).execute(&app.pool).await.ok();
        }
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

fn view(app: &App, plan: &Plan, row: &Row) -> View {
    View {
        step: row.step.clone(),
        steps: &STEPS,
        consent_text: (row.step == "consent").then(|| plan.consent_text.clone()),
        seat_token: row
            .room_id
            .filter(|_| matches!(row.step.as_str(), "practice" | "trials"))
            .map(|room| app.seat_token(row.id, room)),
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
        Ok(p) => Json(view(&app, &p, &row)).into_response(),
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
pub async fn post(
    State(app): State<Arc<App>>,
    Path(token): Path<String>,
    body: Result<Json<StepAnswer>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let Json(answer) = match body {
        Ok(b) => b,
        Err(e) => return err(crate::api::rejection_status(&e), format!("bad answer: {}", e.body_text())),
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

async fn answer_step(app: &App, row: &Row, answer: StepAnswer) -> Result<(), Response> {
    let now = now_iso();
    match answer {
        StepAnswer::Consent { agree } => {
            expect_step(row, "consent")?;
            if !agree {
                return Err(err(
                    StatusCode::BAD_REQUEST,
                    "taking part needs your consent; close this page if you do not wish to continue",
                ));
            }
            // The place in the slot and the study's assignment are taken now, not at the
            // page load: a link opened and left takes nothing.
            take_place(app, row).await?;
            sqlx::query("UPDATE participants SET consent_at = ? WHERE id = ?")
                .bind(&now)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .ok();
            set_step(app, row.id, "demographics").await
        }
        StepAnswer::Demographics { age, gender, handedness, gaming } => {
            expect_step(row, "demographics")?;
            let one_of = |v: &str, name: &str, allowed: &[&str]| {
                if allowed.contains(&v) {
                    Ok(())
                } else {
                    Err(err(StatusCode::BAD_REQUEST, format!("{name} must be one of {}", allowed.join(", "))))
                }
            };
            if !(18..=100).contains(&age) {
                return Err(err(StatusCode::BAD_REQUEST, "age must be between 18 and 100"));
            }
            one_of(&gender, "gender", &["female", "male", "non-binary", "other", "prefer not to say"])?;
            one_of(&handedness, "handedness", &["left", "right", "ambidextrous"])?;
            one_of(&gaming, "gaming", &["never", "less than monthly", "monthly", "weekly", "daily"])?;
            let d = serde_json::json!({ "age": age, "gender": gender, "handedness": handedness, "gaming": gaming });
            sqlx::query("UPDATE participants SET demographics = ? WHERE id = ?")
                .bind(d.to_string())
                .bind(row.id)
                .execute(&app.pool)
                .await
                .ok();
            set_step(app, row.id, "instructions").await
        }
        StepAnswer::Instructions => {
            expect_step(row, "instructions")?;
            set_step(app, row.id, "controls").await
        }
        StepAnswer::Controls { keys, mouse_moved } => {
            expect_step(row, "controls")?;
            let missing: Vec<&str> =
                ["w", "a", "s", "d"].into_iter().filter(|k| !keys.iter().any(|x| x.eq_ignore_ascii_case(k))).collect();
            if !missing.is_empty() || !mouse_moved {
                return Err(err(
                    StatusCode::BAD_REQUEST,
                    format!("controls check not passed: keys missing {missing:?}, mouse moved: {mouse_moved}"),
                ));
            }
            sqlx::query("UPDATE participants SET controls_ok_at = ? WHERE id = ?")
                .bind(&now)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .ok();
            let plan = plan(app, row).await?;
            match plan.solo.first() {
                Some(req) => {
                    let room = open(app, req.clone(), row.corral_study, &[row.id]).await?;
                    assign_room(app, row.id, "practice", 0, room).await
                }
                None => set_step(app, row.id, "lobby").await,
            }
        }
        StepAnswer::Debrief { comments } => {
            expect_step(row, "debrief")?;
            let comments = comments.map(|c| c.chars().take(4000).collect::<String>());
            sqlx::query("UPDATE participants SET comments = ? WHERE id = ?")
                .bind(comments)
                .bind(row.id)
                .execute(&app.pool)
                .await
                .ok();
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
    .map_err(db_error)?;
    Ok(n)
}

/// A slot by id: open now and not full (counting places taken, not page loads).
async fn check_slot(app: &App, slot: i64, except: i64) -> Result<(), Response> {
    let row: Option<(f64, f64, i64)> = sqlx::query_as("SELECT starts_at, ends_at, capacity FROM slots WHERE id = ?")
        .bind(slot)
        .fetch_optional(&app.pool)
        .await
        .map_err(db_error)?;
    let (starts, ends, capacity) =
        row.ok_or_else(|| err(StatusCode::NOT_FOUND, "unknown slot link; check the address you were given"))?;
    let now = unix_s();
    if now < starts {
        return Err(err(StatusCode::FORBIDDEN, format!("this session opens in {} minutes", ((starts - now) / 60.0).ceil())));
    }
    if now > ends {
        return Err(err(StatusCode::FORBIDDEN, "this session has closed"));
    }
    if places_taken(app, slot, except).await? >= capacity {
        return Err(err(StatusCode::FORBIDDEN, "this session is full"));
    }
    Ok(())
}

/// At consent: the slot still has a place, and the study's next assignment is given
/// (once: a participant who has one keeps it). Under the lobby lock, so two consents
/// cannot take the last place or the same session number.
async fn take_place(app: &App, row: &Row) -> Result<(), Response> {
    let _guard = app.lobby.lock().await;
    if let Some(slot) = row.slot_id {
        check_slot(app, slot, row.id).await?;
    }
    let Some(study) = row.corral_study else { return Ok(()) };
    let fresh = reload(app, row.id).await?;
    if fresh.assignment.is_some() {
        return Ok(());
    }
    let s = load_study(app, study).await?;
    let (k,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(session_index) + 1, 0) FROM participants WHERE corral_study = ?")
        .bind(study)
        .fetch_one(&app.pool)
        .await
        .map_err(db_error)?;
    let assignment = serde_json::to_string(&s.assignment(k as u32)).unwrap_or_default();
    sqlx::query("UPDATE participants SET session_index = ?, assignment = ?, last_seen = ? WHERE id = ?")
        .bind(k)
        .bind(assignment)
        .bind(unix_s())
        .bind(row.id)
        .execute(&app.pool)
        .await
        .map_err(db_error)?;
    Ok(())
}

/// Which study and slot an arrival belongs to; refuses unknown, closed or full slots and,
/// on a closed server (`--closed-rooms`), anything but an admin's study.
async fn study_of(app: &App, entry: &Entry) -> Result<(Option<i64>, Option<i64>), Response> {
    let closed = !app.config.open_rooms;
    let refuse_closed = || err(StatusCode::FORBIDDEN, "this server runs studies only: use the link your study gave you");
    if let Some(slot) = &entry.slot {
        if slot.len() > 64 {
            return Err(err(StatusCode::NOT_FOUND, "unknown slot link; check the address you were given"));
        }
        let row: Option<(i64, i64)> = sqlx::query_as("SELECT id, study_id FROM slots WHERE link_token = ?")
            .bind(slot)
            .fetch_optional(&app.pool)
            .await
            .map_err(db_error)?;
        let (id, study) = row.ok_or_else(|| err(StatusCode::NOT_FOUND, "unknown slot link; check the address you were given"))?;
        check_slot(app, id, -1).await?;
        return Ok((Some(study), Some(id)));
    }
    if let Some(study) = entry.study {
        let made_by_admin: Option<(Option<i64>,)> = sqlx::query_as("SELECT created_by FROM studies WHERE id = ?")
            .bind(study)
            .fetch_optional(&app.pool)
            .await
            .map_err(db_error)?;
        match made_by_admin {
            None => return Err(err(StatusCode::NOT_FOUND, format!("no study {study}"))),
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
            .map_err(db_error)?;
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
                .map_err(db_error)?;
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
        return Err(err(StatusCode::BAD_REQUEST, "PROLIFIC_PID, STUDY_ID and SESSION_ID must be short alphanumeric ids"));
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
                .map_err(db_error)?;
            return Ok(token);
        }
    }
    let (study, slot) = study_of(app, entry).await?;
    let entry_kind = if entry.prolific_pid.is_some() { "prolific" } else { "link" };
    let flow = study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}"));
    // A study's session number and assignment are given at consent (`take_place`).
    sqlx::query(
        "INSERT INTO participants (token_hash, flow, entry, prolific_pid, study_id, session_id, step, created_at, updated_at, corral_study, slot_id) VALUES (?, ?, ?, ?, ?, ?, 'consent', ?, ?, ?, ?)",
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
    .execute(&app.pool)
    .await
    .map_err(db_error)?;
    Ok(token)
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
    peer: Option<axum::Extension<crate::limits::Peer>>,
    jar: axum_extra::extract::cookie::CookieJar,
    Query(entry): Query<Entry>,
) -> Response {
    let addr = crate::api::peer(&peer);
    {
        let limit = app.config.limits.joins_per_minute as usize;
        let mut rl = app.join_limiter.lock().unwrap();
        if !rl.try_take(&addr, limit) {
            let after = rl.retry_after_s(&addr);
            return crate::api::too_many(
                after,
                format!("at most {limit} arrivals a minute from one address; try again in {after} s"),
            );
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
                .secure(crate::admin::secure_cookies(&app))
                .path("/join")
                .max_age(time::Duration::hours(6))
                .build();
            (jar.add(cookie), Redirect::to(&format!("/p/{token}"))).into_response()
        }
        Err(e) => e,
    }
}
