//! The participant flow: entry (link or Prolific), consent, demographics, instructions,
//! a controls check, practice, the lobby (pairing, with a timeout and a fallback),
//! trials with breaks, debrief, completion code. The server is the source of truth: each
//! step is validated here and stored in SQLite, so a reload (or a server restart)
//! resumes where the participant was. A participant reaches only their own record, by
//! their own token.

use crate::core::content::{Content, refusal_html};
use crate::core::flow::{Accepted, Alone, Answer, Next, Plan, Refused, RoomEnd, parse_answer};
use crate::core::rooms::{Caller, RoomRequest, resolve};
use crate::core::studies::{Assignment, StudyFile};
use crate::db::participants::{self as db, Participant as Row};
use crate::http::request::{rejection_status, secure_cookies, too_many};
use crate::http::state::{App, Opener, json_error as err, new_token, token_hash, unix_s};
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use corral_protocol::http::{ApiError, ConsentFact, RefusalCode, TrialsPlan};
use serde::Deserialize;
use std::sync::Arc;

/// What a participant goes through (the study design of the flow): its rules are in
/// [`crate::core::flow`].
pub use crate::core::flow::FlowConfig;

/// A refusal the participant's page explains: `{"error": what, "code": which}` (the
/// page, or [`join`] for a browser, says it in plain words from `code`).
fn refuse(status: StatusCode, code: RefusalCode, msg: impl Into<String>) -> Response {
    (status, Json(ApiError::coded(code, msg))).into_response()
}

/// A failed write or read ([`crate::Error::Db`]: 503 `try_again`): the participant is
/// asked to try again (nothing was skipped).
fn try_again(e: crate::Error) -> Response {
    e.into_response()
}

fn unknown_slot() -> Response {
    refuse(StatusCode::NOT_FOUND, RefusalCode::SlotUnknown, "unknown slot link; check the address you were given")
}

fn unknown_link() -> Response {
    refuse(StatusCode::NOT_FOUND, RefusalCode::UnknownLink, "unknown participant link; check the address you were given")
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
    let text = db::study_text(&app.pool, id).await.map_err(try_again)?;
    let db::StudyText { source, file } =
        text.ok_or_else(|| refuse(StatusCode::NOT_FOUND, RefusalCode::StudyUnknown, format!("no study {id}")))?;
    tokio::task::spawn_blocking(move || StudyFile::parse(&source, &file))
        .await
        .unwrap_or_else(|e| Err(format!("parsing the study failed: {e}")))
        .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, e))
}

/// What the client is told of its participant: where they are, and what the page says
/// (in their language, Markdown rendered).
pub use corral_protocol::http::FlowView as View;

async fn load(app: &App, token: &str) -> Result<Row, Response> {
    if token.len() > 64 {
        return Err(unknown_link());
    }
    db::by_token(&app.pool, &token_hash(token)).await.map_err(try_again)?.ok_or_else(unknown_link)
}

fn stale(step: &str) -> Response {
    (
        StatusCode::CONFLICT,
        Json(ApiError {
            step: Some(step.to_string()),
            ..ApiError::coded(RefusalCode::StaleStep, format!("this is not the current step: you are at `{step}`"))
        }),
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
async fn moved(app: &App, id: i64, from: &str, r: crate::Result<bool>) -> Result<(), Response> {
    match r {
        Ok(true) => Ok(()),
        Ok(false) => Err(stale(&reload(app, id).await.map(|r| r.step).unwrap_or_else(|_| from.to_string()))),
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

/// Participant `id`'s seat in room `room_id` (and their partner, when the pair is made).
fn seat<'a>(app: &App, id: i64, step: &'a str, block: usize, room_id: i64, partner: Option<i64>) -> db::Seat<'a> {
    db::Seat { participant: id, step, block, room_id, seat_token_hash: token_hash(&app.seat_token(id, room_id)), partner }
}

/// Seats `id` alone in room `room_id`.
async fn assign_room(app: &App, id: i64, step: &str, block: usize, room_id: i64) -> Result<(), Response> {
    db::take_seats(&app.pool, &[seat(app, id, step, block, room_id, None)]).await.map_err(try_again)
}

/// Ends the session with `outcome` (one of [`crate::core::content::ENDINGS`]) and its code;
/// the debrief comes next.
async fn finish(app: &App, id: i64, plan: &Plan, outcome: &str) -> Result<(), Response> {
    db::finish(&app.pool, id, outcome, plan.content.codes.of(outcome)).await.map_err(try_again)
}

/// Why a room that ended early ended, for this participant: the server stopped
/// (`interrupted`), their partner did not come back (`partner_lost`), or they did not
/// (`disconnected`).
async fn early_end(app: &App, participant: i64, room_id: i64, reason: Option<&str>) -> Result<&'static str, Response> {
    if crate::core::flow::room_end(reason) != RoomEnd::Absence {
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
            let herder = db::seat_herder(&app.pool, room_id, participant).await.map_err(try_again)?;
            let Some(h) = herder else { return Ok("interrupted") };
            let events = db::seat_events(&app.pool, room_id).await.map_err(try_again)?;
            crate::core::flow::connected_at_end(h, events.iter().map(|e| (e.kind.as_str(), e.data.as_str())))
        }
    };
    let humans = db::human_seats(&app.pool, room_id).await.map_err(try_again)?;
    Ok(crate::core::flow::absence_outcome(me_connected, humans))
}

/// Advances what the server itself decides: a finished room (next block, the lobby,
/// or the debrief), the lobby's pairing and timeout.
async fn advance(app: &App, row: &mut Row) -> Result<(), Response> {
    db::seen(&app.pool, row.id, unix_s()).await.map_err(try_again)?;
    let plan = plan(app, row).await?;
    if let ("practice" | "trials", Some(room_id)) = (row.step.as_str(), row.room_id) {
        let end = app.rooms.lock().unwrap().get(&room_id).map(|h| {
            let h = h.health.lock().unwrap();
            (h.finished, h.end_reason.clone())
        });
        // A room finished a while ago is no longer held in memory: its end is in the log.
        let end = match end {
            Some(e) => Some(e),
            None => db::room_end_reason(&app.pool, room_id).await.map_err(try_again)?.map(|r| (true, r)),
        };
        match end {
            Some((true, reason)) if crate::core::flow::room_end(reason.as_deref()) == RoomEnd::Done => {
                // An AA finished the room in place of a participant who did not come back
                // (`on_partner_lost`): that participant's session ended when they were
                // lost; the one who stayed goes on, with the AA from now on.
                let replaced = db::replaced_herders(&app.pool, room_id).await.map_err(try_again)?;
                let mine = db::seat_herder(&app.pool, room_id, row.id).await.map_err(try_again)?;
                if mine.is_some_and(|h| replaced.contains(&h)) {
                    finish(app, row.id, &plan, "disconnected").await?;
                } else {
                    if !replaced.is_empty()
                        && let Some(p) = row.partner_id
                    {
                        let partner = reload(app, p).await?;
                        if partner.room_id == Some(room_id) && partner.outcome.is_none() {
                            finish(app, p, &plan, "disconnected").await?;
                        }
                    }
                    next_block(app, row, &plan).await?
                }
            }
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
    // A partner whose session has ended (lost for good, an AA in their place) plays no
    // more blocks: the rest are with the AA.
    let partner = match fresh.partner_id {
        Some(p) if reload(app, p).await?.outcome.is_none() => Some(p),
        _ => None,
    };
    let with_aa = partner.is_none();
    let replaced = fresh.partner_id.is_some() && partner.is_none() && fresh.step != "practice";
    match plan.after_room(&fresh.step, fresh.block_index as usize, with_aa) {
        Next::Solo { block, room: req } => {
            let room = open(app, req, fresh.corral_study, &[row.id]).await?;
            assign_room(app, row.id, "practice", block, room).await
        }
        Next::Lobby => db::to_lobby(&app.pool, row.id).await.map_err(try_again),
        Next::Finish(outcome) => {
            finish(app, row.id, plan, outcome).await?;
            // After the paired blocks, both of a human pair at once.
            if fresh.step != "practice"
                && let Some(p) = partner
            {
                finish(app, p, plan, outcome).await?;
            }
            Ok(())
        }
        Next::Paired { block, room: mut req } => match partner {
            None => {
                if replaced {
                    // The AA that took the lost partner's seat goes on in the next blocks.
                    req.partner_replaced = true;
                    if let Some(p) = plan.partner_lost_policy(block) {
                        req.policy = Some(p);
                    }
                }
                let room = open(app, req, fresh.corral_study, &[row.id]).await?;
                assign_room(app, row.id, "trials", block, room).await
            }
            Some(p) => {
                // Seats keep the pair's order: player 1 is the one who arrived first.
                let (one, two) = crate::core::flow::pair_seats(row.id.min(p), row.id.max(p), plan.swap);
                let room = open(app, req, fresh.corral_study, &[one, two]).await?;
                let seats = [seat(app, one, "trials", block, room, None), seat(app, two, "trials", block, room, None)];
                db::take_seats(&app.pool, &seats).await.map_err(try_again)
            }
        },
    }
}

async fn reload(app: &App, id: i64) -> Result<Row, Response> {
    db::by_id(&app.pool, id).await.map_err(try_again)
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
            db::enter_lobby(&app.pool, row.id, now).await.map_err(try_again)?;
            now
        }
    };
    // Someone else waiting in the same study and slot, and still here (seen in 5 s)?
    let other = if plan.pairs_people() {
        db::waiting_partner(&app.pool, row.id, now - 5.0, row.corral_study, row.slot_id).await.map_err(try_again)?
    } else {
        None
    };
    if let Some(other) = other {
        // The one who waited longer leads: their assignment sets the pair's orders and swap.
        let lead = reload(app, other).await?;
        let lead_plan = self::plan(app, &lead).await?;
        let req = lead_plan.paired_room(0, false).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
        let (one, two) = crate::core::flow::pair_seats(other, row.id, lead_plan.swap);
        let room = open(app, req, row.corral_study, &[one, two]).await?;
        // Both seats and both partners in one transaction: a pair is made whole or not at all.
        let seats = [seat(app, one, "trials", 0, room, Some(two)), seat(app, two, "trials", 0, room, Some(one))];
        db::take_seats(&app.pool, &seats).await.map_err(try_again)?;
        return Ok(());
    }
    match plan.alone_in_lobby(now - since) {
        Alone::Wait => {}
        Alone::WithAa => {
            let req = plan.paired_room(0, true).ok_or_else(|| err(StatusCode::INTERNAL_SERVER_ERROR, "no paired block"))?;
            let room = open(app, req, row.corral_study, &[row.id]).await?;
            assign_room(app, row.id, "trials", 0, room).await?;
        }
        Alone::NoPartner => finish(app, row.id, plan, "no_partner").await?,
    }
    Ok(())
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
        steps: plan.steps().into_iter().map(str::to_string).collect(),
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
        consent_facts: if step == "consent" {
            c.consent_details.facts(c, &lang).into_iter().map(|(label, value)| ConsentFact { label, value }).collect()
        } else {
            Vec::new()
        },
        trials_plan: (step == "instructions").then(|| trials_plan(plan)).flatten(),
        language: lang,
    }
}

/// The instructions' outline: every block's trials (a paired block's count is the same
/// whoever the partner turns out to be) and the longest time limit.
fn trials_plan(plan: &Plan) -> Option<TrialsPlan> {
    let outlines: Vec<(usize, f64)> =
        plan.solo.iter().chain(&plan.paired).map(crate::core::rooms::outline).collect::<Option<_>>()?;
    let trials = outlines.iter().map(|o| o.0).sum::<usize>() as u32;
    let longest_s = outlines.iter().map(|o| o.1).fold(0.0, f64::max);
    (trials > 0).then(|| TrialsPlan {
        trials,
        longest_s,
        paired: !plan.paired.is_empty(),
        field: crate::runtime::room::field_info(),
    })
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
    let endings = plan.endings();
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

/// `POST /api/participants/{token}`: answers the current step. The answer and the step
/// it advances are one write; a failed write answers 503 `try_again` and changes nothing.
pub async fn post(
    State(app): State<Arc<App>>,
    Path(token): Path<String>,
    body: Result<Json<serde_json::Value>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let answer = match body
        .map_err(|e| (rejection_status(&e), e.body_text()))
        .and_then(|Json(v)| parse_answer(v).map_err(|e| (StatusCode::BAD_REQUEST, e)))
    {
        Ok(a) => a,
        Err((status, e)) => return refuse(status, RefusalCode::BadAnswer, format!("bad answer: {e}")),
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
    let plan = plan(app, row).await?;
    let pool = &app.pool;
    let accepted = crate::core::flow::check_answer(&plan.content, &row.step, answer).map_err(|r| match r {
        Refused::Stale(step) => stale(&step),
        Refused::Bad(e) => refuse(StatusCode::BAD_REQUEST, RefusalCode::BadAnswer, e),
        Refused::Controls(e) => refuse(StatusCode::BAD_REQUEST, RefusalCode::Controls, e),
    })?;
    match accepted {
        Accepted::Language(language) => db::set_language(pool, row.id, &language).await.map_err(try_again),
        // "I do not agree": nothing taken (no place, no assignment), the ending recorded.
        Accepted::Declined => {
            moved(app, row.id, "consent", db::decline(pool, row.id, plan.content.codes.of("declined")).await).await
        }
        Accepted::Consented => consent(app, row, &plan).await,
        Accepted::Demographics(d) => {
            moved(app, row.id, "demographics", db::save_demographics(pool, row.id, &d.to_string()).await).await
        }
        Accepted::Instructions => moved(app, row.id, "instructions", db::read_instructions(pool, row.id).await).await,
        Accepted::Controls => {
            // Under the lobby lock: a double click opens one practice room, not two.
            let _guard = app.lobby.lock().await;
            expect_step(&reload(app, row.id).await?, "controls")?;
            let room = match plan.solo.first() {
                Some(req) => Some(open(app, req.clone(), row.corral_study, &[row.id]).await?),
                None => None,
            };
            let practice = room.map(|room| seat(app, row.id, "practice", 0, room, None));
            if !db::pass_controls(pool, row.id, practice.as_ref()).await.map_err(try_again)? {
                return Err(stale(&reload(app, row.id).await?.step));
            }
            Ok(())
        }
        Accepted::Debrief { comments } => {
            moved(app, row.id, "debrief", db::save_comments(pool, row.id, comments.as_deref()).await).await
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
            let k = db::next_session_index(&app.pool, study).await.map_err(try_again)?;
            let a = serde_json::to_string(&s.assignment(k as u32))
                .map_err(|e| err(StatusCode::INTERNAL_SERVER_ERROR, format!("assignment: {e}")))?;
            (Some(k), Some(a))
        }
        _ => (None, None),
    };
    let c = db::Consent { session_index: k, assignment: assignment.as_deref(), last_seen: unix_s(), next: plan.after_consent() };
    moved(app, row.id, "consent", db::consent(&app.pool, row.id, &c).await).await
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
    db::places_taken(&app.pool, slot, except, since).await.map_err(try_again)
}

/// A slot by id: open now and not full (counting places taken, not page loads).
async fn check_slot(app: &App, slot: i64, except: i64) -> Result<(), Response> {
    let db::SlotTimes { starts_at: starts, ends_at: ends, capacity } =
        db::slot(&app.pool, slot).await.map_err(try_again)?.ok_or_else(unknown_slot)?;
    let now = unix_s();
    if now < starts {
        let minutes = ((starts - now) / 60.0).ceil();
        return Err((
            StatusCode::FORBIDDEN,
            Json(ApiError {
                minutes: Some(minutes),
                ..ApiError::coded(RefusalCode::SlotNotOpen, format!("this session opens in {minutes} minutes"))
            }),
        )
            .into_response());
    }
    if now > ends {
        return Err(refuse(StatusCode::FORBIDDEN, RefusalCode::SlotClosed, "this session has closed"));
    }
    if places_taken(app, slot, except).await? >= capacity {
        return Err(refuse(StatusCode::FORBIDDEN, RefusalCode::SlotFull, "this session is full"));
    }
    Ok(())
}

/// Which study and slot an arrival belongs to; refuses unknown, closed or full slots and,
/// on a closed server (`--closed-rooms`), anything but an admin's study.
async fn study_of(app: &App, entry: &Entry) -> Result<(Option<i64>, Option<i64>), Response> {
    let closed = !app.config.open_rooms;
    let refuse_closed = || {
        refuse(StatusCode::FORBIDDEN, RefusalCode::StudyOnly, "this server runs studies only: use the link your study gave you")
    };
    if let Some(slot) = &entry.slot {
        if slot.len() > 64 {
            return Err(unknown_slot());
        }
        let db::SlotLink { id, study_id: study } =
            db::slot_by_link(&app.pool, slot).await.map_err(try_again)?.ok_or_else(unknown_slot)?;
        check_slot(app, id, -1).await?;
        return Ok((Some(study), Some(id)));
    }
    if let Some(study) = entry.study {
        let made_by_admin = db::study_creator(&app.pool, study).await.map_err(try_again)?;
        match made_by_admin {
            None => return Err(refuse(StatusCode::NOT_FOUND, RefusalCode::StudyUnknown, format!("no study {study}"))),
            Some(None) if closed => return Err(refuse_closed()),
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
    db::returning(&app.pool, flow, pid, entry.study_id.as_deref()).await.map_err(try_again)
}

/// The study (by link) an entry names without touching a slot's capacity.
async fn flow_name_of(app: &App, entry: &Entry) -> Result<String, Response> {
    let study = match (&entry.slot, entry.study) {
        (Some(slot), _) => db::slot_by_link(&app.pool, slot).await.map_err(try_again)?.map(|s| s.study_id),
        (None, Some(s)) => Some(s),
        (None, None) => *app.demo_study.lock().unwrap(),
    };
    Ok(study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}")))
}

/// The participant a link token or Prolific ID names, created on first arrival. A
/// returning Prolific participant gets a new link to their own record (earlier links
/// keep working, in every tab), even when the slot has filled since.
pub async fn enter(app: &App, entry: &Entry) -> Result<String, Response> {
    if let Err(e) =
        crate::core::flow::check_entry_ids([&entry.prolific_pid, &entry.study_id, &entry.session_id].map(|s| s.as_deref()))
    {
        return Err(refuse(StatusCode::BAD_REQUEST, RefusalCode::BadIds, e));
    }
    let token = new_token();
    if entry.prolific_pid.is_some() {
        let flow = flow_name_of(app, entry).await?;
        if let Some(id) = returning(app, &flow, entry).await? {
            db::add_link(&app.pool, &token_hash(&token), id).await.map_err(try_again)?;
            return Ok(token);
        }
    }
    let (study, slot) = study_of(app, entry).await?;
    let entry_kind = if entry.prolific_pid.is_some() { "prolific" } else { "link" };
    let flow = study.map_or_else(|| app.flow.name.clone(), |s| format!("study:{s}"));
    let language = content_of(app, study).await.pick_language(entry.lang.as_deref());
    // A study's session number and assignment are given at consent (`consent`).
    let new = db::NewParticipant {
        token_hash: &token_hash(&token),
        flow: &flow,
        entry: entry_kind,
        prolific_pid: entry.prolific_pid.as_deref(),
        study_id: entry.study_id.as_deref(),
        session_id: entry.session_id.as_deref(),
        corral_study: study,
        slot_id: slot,
        language: &language,
    };
    db::create(&app.pool, &new).await.map_err(try_again)?;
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
        (Some(slot), _) => match db::slot_by_link(&app.pool, slot).await {
            Ok(s) => s.map(|s| s.study_id),
            Err(e) => {
                tracing::warn!("the study of a refused slot link could not be read: {e}");
                None
            }
        },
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
    let html = refusal_html(&content.string(title, &lang), &text, &content.contact_line(&lang), &lang);
    (status, [(header::CONTENT_TYPE, "text/html; charset=utf-8"), (header::CACHE_CONTROL, "no-store")], html).into_response()
}

/// The cookie that brings a browser back to its own record when it opens the same link
/// again (another tab, a lost personal link).
pub const JOIN_COOKIE: &str = "corral_join";

/// The record a browser's join cookie names, if it belongs to what `entry` names (the
/// same study and slot, or the same bare flow).
async fn same_link(app: &App, entry: &Entry, token: &str) -> Option<String> {
    let row = load(app, token).await.ok()?;
    let slot = match &entry.slot {
        // A failed read is logged; the browser then goes on as a new arrival.
        Some(link) => match db::slot_by_link(&app.pool, link).await {
            Ok(s) => Some(s?.id),
            Err(e) => {
                tracing::warn!("a join cookie's slot could not be read: {e}");
                return None;
            }
        },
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
    let addr = crate::http::request::peer(&peer);
    // A browser gets pages; a script (no `text/html` in Accept) gets JSON.
    let browser = headers.get(axum::http::header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|a| a.contains("text/html"));
    // A link cut or mangled on the way (`?study=1x`): not a bare error line.
    let mut entry = match query {
        Ok(Query(e)) => e,
        Err(e) => {
            let refused =
                refuse(StatusCode::BAD_REQUEST, RefusalCode::BrokenLink, format!("this link is not whole: {}", e.body_text()));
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
                Some(too_many(after, format!("at most {limit} arrivals a minute from one address; try again in {after} s")))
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
                .secure(secure_cookies(&app))
                .path("/join")
                .max_age(time::Duration::hours(6))
                .build();
            (jar.add(cookie), Redirect::to(&format!("/p/{token}"))).into_response()
        }
        Err(e) if browser => refusal_page(&app, &entry, e).await,
        Err(e) => e,
    }
}
