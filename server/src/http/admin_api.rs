//! The admin side's data: live rooms (health, seats, RTT, a spectator token for the live
//! bird's-eye view), trials and their ticks (replay), participants, the audit log, and
//! the export bundle as a zip. Every route needs an [`AdminSession`].

use crate::core::rooms::{Caller, RoomRequest, resolve};
use crate::files::export::{Format, export};
use crate::http::admin::{AdminSession, audit};
use crate::http::request::no_store;
use crate::http::state::{App, json_error as err};
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use corral_protocol::http as api;
use serde::Deserialize;
use std::io::Write;
use std::sync::Arc;

/// `GET /api/admin/rooms`: every room's health, with its spectator token, and what it is:
/// its study and block, its conditions, and who holds each seat (the participant's
/// pseudonymous id, or the AA policy).
pub async fn rooms(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    // Study names (a handful of rows; no tick or log table is read).
    let names = match crate::db::lab::study_names(&app.pool).await {
        Ok(n) => n,
        Err(e) => return e.into_response(),
    };
    let mut rooms: Vec<api::AdminRoom> = app
        .rooms
        .lock()
        .unwrap()
        .values()
        .map(|h| {
            let s = &h.spec;
            let seat_labels = s
                .seats
                .iter()
                .enumerate()
                .map(|(i, seat)| match seat {
                    crate::core::rooms::SeatKind::Human => match s.participants.get(i).copied().flatten() {
                        Some(p) => format!("participant {p}"),
                        None => "human".into(),
                    },
                    crate::core::rooms::SeatKind::Artificial { policy } => format!("AA {}", policy.name()),
                })
                .collect();
            api::AdminRoom {
                health: h.health.lock().unwrap().view(),
                spectator_token: app.spectator_token(h.id),
                purpose: s.purpose.clone(),
                study: s.study_id.map(|id| names.get(&id).cloned().unwrap_or_else(|| format!("study {id}"))),
                block: s.block.as_ref().map(|b| format!("{} ({})", b.name, b.kind)),
                conditions: s.conditions_source.clone(),
                seat_labels,
            }
        })
        .collect();
    rooms.sort_by_key(|r| -r.health.room_id);
    no_store(Json(rooms).into_response())
}

/// The live room `id`, or the answer to give: 404 (no such room) or 409 (it has finished).
fn live_room(app: &App, id: i64) -> Result<crate::runtime::room::RoomHandle, Response> {
    let rooms = app.rooms.lock().unwrap();
    let Some(h) = rooms.get(&id) else { return Err(err(StatusCode::NOT_FOUND, format!("no room {id}"))) };
    if h.health.lock().unwrap().finished {
        return Err(err(StatusCode::CONFLICT, format!("room {id} has finished")));
    }
    Ok(h.clone())
}

/// A short line of plain text from an admin: trimmed, 1 to `max` characters, no control
/// characters.
fn admin_line(what: &str, s: &str, max: usize) -> Result<String, Response> {
    let t = s.trim();
    if t.is_empty() || t.chars().count() > max || t.chars().any(char::is_control) {
        return Err(err(StatusCode::BAD_REQUEST, format!("{what}: 1 to {max} characters of plain text on one line")));
    }
    Ok(t.to_string())
}

/// `POST /api/admin/rooms/{id}/end` `{"reason": "..."}`: ends a live room now. Its running
/// trial is interrupted (`admin_ended`), the reason is logged (`admin_ended` event, audit
/// log), and its participants' pages go on to their study's `interrupted` ending.
pub async fn end_room(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    Path(id): Path<i64>,
    body: Result<Json<api::EndRoom>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => {
            return err(crate::http::request::rejection_status(&e), format!("send {{\"reason\": \"...\"}}: {}", e.body_text()));
        }
    };
    let reason = match admin_line("reason", &req.reason, 200) {
        Ok(r) => r,
        Err(e) => return e,
    };
    let audited = serde_json::json!({ "room_id": id, "reason": reason });
    command_room(&app, &admin, id, crate::runtime::room::RoomCmd::End { reason }, "room_ended", audited).await
}

/// Sends an admin's command to live room `id` and audits it: 202, or 404 / 409 when the
/// room is not live (any more).
async fn command_room(
    app: &App,
    admin: &AdminSession,
    id: i64,
    cmd: crate::runtime::room::RoomCmd,
    kind: &str,
    audited: serde_json::Value,
) -> Response {
    let room = match live_room(app, id) {
        Ok(r) => r,
        Err(e) => return e,
    };
    if room.cmds.send(cmd).await.is_err() {
        return err(StatusCode::CONFLICT, format!("room {id} has finished"));
    }
    audit(&app.pool, Some(admin.admin_id), kind, audited).await;
    StatusCode::ACCEPTED.into_response()
}

/// `POST /api/admin/rooms/{id}/message` `{"text": "..."}`: shows a short message to
/// everyone in a live room (a notice over the game) and logs it (`admin_message`).
pub async fn message_room(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    Path(id): Path<i64>,
    body: Result<Json<api::RoomMessage>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => {
            return err(crate::http::request::rejection_status(&e), format!("send {{\"text\": \"...\"}}: {}", e.body_text()));
        }
    };
    let text = match admin_line("text", &req.text, corral_protocol::MAX_NOTICE_CHARS) {
        Ok(t) => t,
        Err(e) => return e,
    };
    let audited = serde_json::json!({ "room_id": id, "text": text });
    command_room(&app, &admin, id, crate::runtime::room::RoomCmd::Message { text }, "room_message", audited).await
}

/// `POST /api/admin/rooms`: opens a room (same body as `POST /api/rooms`).
pub async fn open_room(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    body: Result<Json<RoomRequest>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => return err(crate::http::request::rejection_status(&e), format!("bad room request: {}", e.body_text())),
    };
    let detail = serde_json::to_value(&req).unwrap_or_default();
    // An admin may name a model file: it is read (once) on a blocking thread.
    let defaults = app.room_defaults();
    let resolved = tokio::task::spawn_blocking(move || resolve(req, defaults, Caller::Trusted))
        .await
        .unwrap_or_else(|e| Err(format!("resolving the room failed: {e}")));
    match resolved {
        Ok(spec) => {
            let opened = match app.open_room(spec) {
                Ok(o) => o,
                Err(full) => return full.response(),
            };
            audit(
                &app.pool,
                Some(admin.admin_id),
                "room_opened",
                serde_json::json!({ "room_id": opened.room_id, "request": detail }),
            )
            .await;
            (StatusCode::CREATED, Json(opened)).into_response()
        }
        Err(e) => err(StatusCode::BAD_REQUEST, e),
    }
}

/// `GET /api/admin/trials`.
pub async fn trials(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows = match crate::db::lab::trials(&app.pool).await {
        Ok(rows) => rows,
        Err(e) => return e.into_response(),
    };
    let v: Vec<api::TrialSummary> = rows
        .into_iter()
        .map(|t| api::TrialSummary {
            trial_id: t.id,
            room_id: t.room_id,
            trial_index: t.trial_index,
            condition_source: t.condition_source,
            condition_trial_id: t.condition_trial_id,
            outcome: t.outcome,
            duration_s: t.duration_s,
            ticks: t.ticks,
            herders: crate::files::export::herder_kinds(&t.agents),
        })
        .collect();
    no_store(Json(v).into_response())
}

/// `GET /api/admin/status`: the database's size and growth, the disk's free space, and
/// whether it is under `--min-free-disk` (sampled every 10 s).
pub async fn status(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let s = app.disk.lock().unwrap().clone();
    no_store(Json(s).into_response())
}

/// `GET /api/admin/trials/{id}`: the whole trial for the replay: every tick's herders and
/// targets, and its events.
pub async fn trial(State(app): State<Arc<App>>, _admin: AdminSession, Path(id): Path<i64>) -> Response {
    let (meta, ticks, events) = match crate::db::lab::replay(&app.pool, id).await {
        Ok(Some(found)) => found,
        Ok(None) => return err(StatusCode::NOT_FOUND, format!("no trial {id}")),
        Err(e) => return e.into_response(),
    };
    let rows = ticks.into_iter().map(|t| api::ReplayTick(t.tick as i64, t.herders, t.targets)).collect();
    let field = crate::runtime::room::field_info();
    let replay = api::TrialReplay {
        trial_id: id,
        room_id: meta.room_id,
        condition_source: meta.condition_source,
        condition_trial_id: meta.condition_trial_id,
        outcome: meta.outcome,
        duration_s: meta.duration_s,
        herders: crate::files::export::herder_kinds(&meta.agents),
        dt: field.dt,
        field,
        ticks: rows,
        events: events
            .into_iter()
            .map(|e| api::ReplayEvent {
                tick: e.tick,
                kind: e.kind,
                data: serde_json::from_str::<serde_json::Value>(&e.data).unwrap_or_default(),
            })
            .collect(),
    };
    no_store(Json(replay).into_response())
}

/// `GET /api/admin/participants`: status, consent and answers, their ending and code, the
/// room they last played in, and their study condition (session, AA condition, swap).
pub async fn participants(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows = match crate::db::lab::participants(&app.pool).await {
        Ok(rows) => rows,
        Err(e) => return e.into_response(),
    };
    let attention: std::collections::HashMap<i64, api::ParticipantAttention> =
        match crate::db::lab::participant_attention(&app.pool).await {
            Ok(rows) => rows
                .into_iter()
                .map(|(id, trials, flagged, hidden_s, flags)| {
                    let mut flags: Vec<String> =
                        flags.unwrap_or_default().split(',').filter(|f| !f.is_empty()).map(str::to_string).collect();
                    flags.sort();
                    flags.dedup();
                    (id, api::ParticipantAttention { trials: trials as u32, flagged: flagged as u32, flags, hidden_s })
                })
                .collect(),
            Err(e) => return e.into_response(),
        };
    // AA condition names, per study (each study file parsed once).
    let mut names: std::collections::HashMap<i64, Vec<String>> = std::collections::HashMap::new();
    let mut v = Vec::with_capacity(rows.len());
    for r in rows {
        let study = r.corral_study;
        if let Some(id) = study
            && !names.contains_key(&id)
        {
            let conditions = crate::http::participants::load_study(&app, id)
                .await
                .map(|s| s.aa_conditions.iter().map(|c| c.name.clone()).collect())
                .unwrap_or_default();
            names.insert(id, conditions);
        }
        let assignment: Option<api::Assignment> = r.assignment.as_deref().and_then(|a| serde_json::from_str(a).ok());
        let condition = assignment.map(|a| api::ParticipantCondition {
            session: a.session,
            aa_condition: a.aa_condition.and_then(|i| study.and_then(|s| names.get(&s)).and_then(|n| n.get(i)).cloned()),
            swap: a.swap,
        });
        v.push(api::ParticipantRow {
            participant_id: r.id,
            flow: r.flow,
            entry: r.entry,
            prolific_pid: r.prolific_pid,
            step: r.step,
            consent_at: r.consent_at,
            demographics: r.demographics.as_deref().and_then(|d| serde_json::from_str(d).ok()),
            outcome: r.outcome,
            completion_code: r.completion_code,
            created_at: r.created_at,
            ended_at: r.ended_at,
            language: r.language,
            study_id: study,
            room_id: r.room,
            condition,
            attention: attention.get(&r.id).cloned(),
        });
    }
    no_store(Json(v).into_response())
}

/// `GET /api/admin/audit`.
pub async fn audit_log(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows = match crate::db::lab::audit_log(&app.pool).await {
        Ok(rows) => rows,
        Err(e) => return e.into_response(),
    };
    let v: Vec<api::AuditEntry> = rows
        .into_iter()
        .map(|a| api::AuditEntry {
            id: a.id,
            admin_id: a.admin_id,
            at: a.at,
            action: a.action,
            detail: serde_json::from_str::<serde_json::Value>(&a.detail).unwrap_or_default(),
        })
        .collect();
    no_store(Json(v).into_response())
}

/// The shipped learned policies with their cards (what `onnx:NAME` runs), for choosing
/// AA conditions.
pub async fn models(_admin: AdminSession) -> Response {
    let v: Vec<api::ModelView> = crate::core::policies::shipped()
        .filter_map(|name| crate::core::policies::Policy::resolve(&format!("onnx:{name}")).ok())
        .filter_map(|p| match p {
            crate::core::policies::Policy::Onnx(ref m) => {
                let card = m.model.card();
                Some(api::ModelView {
                    policy: p.name(),
                    sha256: m.sha256.clone(),
                    decision_us: api::DecisionTimes { p50: m.latency_us.0, p99: m.latency_us.1 },
                    decision_period_s: m.model.decision_period_s(),
                    summary: api::ModelSummary::of(&card.training, &card.evaluation),
                    card: serde_json::to_value(card).unwrap_or_default(),
                })
            }
            crate::core::policies::Policy::Heuristic(_) | crate::core::policies::Policy::Plan(_) => None,
        })
        .collect();
    no_store(Json(v).into_response())
}

/// Query of the export route.
#[derive(Deserialize)]
pub struct ExportQuery {
    /// `tidy`, `unity` or `jsonl`.
    pub format: Option<String>,
    /// Only this room.
    pub room: Option<i64>,
    /// Only this study.
    pub study: Option<i64>,
}

/// `GET /api/admin/export?format=tidy|unity|jsonl[&room=ID]`: the bundle as a zip.
pub async fn export_zip(State(app): State<Arc<App>>, admin: AdminSession, Query(q): Query<ExportQuery>) -> Response {
    let format = match q.format.as_deref().unwrap_or("tidy") {
        "tidy" => Format::Tidy,
        "unity" => Format::Unity,
        "jsonl" => Format::Jsonl,
        "parquet" => Format::Parquet,
        other => return err(StatusCode::BAD_REQUEST, format!("unknown format `{other}`: tidy, parquet, unity or jsonl")),
    };
    let Ok(dir) = tempfile::tempdir() else { return err(StatusCode::INTERNAL_SERVER_ERROR, "no temporary folder") };
    let rooms: Vec<i64> = q.room.into_iter().collect();
    let report = match export(&app.pool, &rooms, q.study, format, dir.path()).await {
        Ok(r) => r,
        // No such study or room, or a bad time: the caller's; a file that could not be
        // encoded: ours.
        Err(e @ crate::Error::Format { .. }) => return err(StatusCode::INTERNAL_SERVER_ERROR, format!("export failed: {e}")),
        Err(e) => return err(e.status(), format!("export failed: {e}")),
    };
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut buf);
        let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        for f in &report.files {
            let Ok(bytes) = std::fs::read(dir.path().join(f)) else {
                return err(StatusCode::INTERNAL_SERVER_ERROR, format!("export failed: cannot read back {f}"));
            };
            if zip.start_file(f.as_str(), opts).is_err() || zip.write_all(&bytes).is_err() {
                return err(StatusCode::INTERNAL_SERVER_ERROR, "zip failed");
            }
        }
        if zip.finish().is_err() {
            return err(StatusCode::INTERNAL_SERVER_ERROR, "zip failed");
        }
    }
    audit(
        &app.pool,
        Some(admin.admin_id),
        "export",
        serde_json::json!({ "format": q.format, "room": q.room, "study": q.study, "trials": report.trials }),
    )
    .await;
    let name = format!("corral-export-{}.zip", q.format.as_deref().unwrap_or("tidy"));
    no_store(
        (
            [
                (header::CONTENT_TYPE, "application/zip".to_string()),
                (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\"")),
            ],
            buf.into_inner(),
        )
            .into_response(),
    )
}

/// A new study: a shipped design by file name, or a whole study file.
pub use corral_protocol::http::NewStudy;

/// `POST /api/admin/studies`.
pub async fn create_study(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    body: Result<Json<NewStudy>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(req)) => req,
        Err(e) => {
            let msg = format!("send {{\"file\": \"human-aa.toml\"}} or {{\"toml\": \"...\"}}: {}", e.body_text());
            return err(crate::http::request::rejection_status(&e), msg);
        }
    };
    let (source, text) = match (req.file, req.toml) {
        (Some(f), None) => match crate::core::studies::SHIPPED.iter().find(|(n, _)| *n == f) {
            Some((n, t)) => (n.to_string(), t.to_string()),
            None => {
                let names: Vec<&str> = crate::core::studies::SHIPPED.iter().map(|(n, _)| *n).collect();
                return err(StatusCode::BAD_REQUEST, format!("no shipped study `{f}`; shipped: {}", names.join(", ")));
            }
        },
        (None, Some(t)) => ("study.toml".to_string(), t),
        _ => return err(StatusCode::BAD_REQUEST, "give file or toml, not both"),
    };
    // A study may name model files: parsed (and they read, once) on a blocking thread.
    let parsed = {
        let (source, text) = (source.clone(), text.clone());
        tokio::task::spawn_blocking(move || crate::core::studies::StudyFile::parse(&source, &text))
            .await
            .unwrap_or_else(|e| Err(format!("parsing failed: {e}")))
    };
    let study = match parsed {
        Ok(s) => s,
        Err(e) => return err(StatusCode::BAD_REQUEST, e),
    };
    let id = match crate::db::lab::create_study(&app.pool, &study.name, &source, &text, study.seed, admin.admin_id).await {
        Ok(id) => id,
        Err(e) => return e.into_response(),
    };
    audit(
        &app.pool,
        Some(admin.admin_id),
        "study_created",
        serde_json::json!({ "study_id": id, "source": source, "name": study.name }),
    )
    .await;
    (StatusCode::CREATED, Json(api::StudyCreated { study_id: id, name: study.name, link: format!("/join?study={id}") }))
        .into_response()
}

/// `GET /api/admin/studies`.
pub async fn studies(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows = match crate::db::lab::studies(&app.pool).await {
        Ok(rows) => rows,
        Err(e) => return e.into_response(),
    };
    let v: Vec<api::StudySummary> = rows
        .into_iter()
        .map(|s| api::StudySummary {
            link: format!("/join?study={}", s.id),
            study_id: s.id,
            name: s.name,
            source: s.source,
            created_at: s.created_at,
            participants: s.participants,
        })
        .collect();
    no_store(Json(v).into_response())
}

/// `GET /api/admin/studies/{id}`: the design, the assignments given (and the next
/// ones), the slots with their links.
pub async fn study(State(app): State<Arc<App>>, _admin: AdminSession, Path(id): Path<i64>) -> Response {
    let s = match crate::http::participants::load_study(&app, id).await {
        Ok(s) => s,
        Err(e) => return e,
    };
    let (given, slots) = match crate::db::lab::study_sessions(&app.pool, id).await {
        Ok(found) => found,
        Err(e) => return e.into_response(),
    };
    let next = given.len() as u32;
    no_store(
        Json(api::StudyDetail {
            study_id: id,
            design: serde_json::to_value(&s).unwrap_or_default(),
            aa_conditions: s.aa_conditions.clone(),
            assignments: given
                .into_iter()
                .map(|g| api::GivenAssignment {
                    participant_id: g.id,
                    session: g.session_index,
                    step: g.step,
                    assignment: serde_json::from_str(&g.assignment).ok(),
                })
                .collect(),
            upcoming: (next..next + 6).map(|k| s.assignment(k)).collect(),
            slots: slots
                .into_iter()
                .map(|t| api::SlotView {
                    slot_id: t.id,
                    starts_at: t.starts_at,
                    ends_at: t.ends_at,
                    capacity: t.capacity,
                    link: format!("/join?slot={}", t.link_token),
                })
                .collect(),
            link: format!("/join?study={id}"),
        })
        .into_response(),
    )
}

/// Query of the preview route.
#[derive(Deserialize)]
pub struct PreviewQuery {
    /// One of the study's languages (default: its first).
    pub lang: Option<String>,
}

/// `GET /api/admin/studies/{id}/preview[?lang=fr]`: every page of the study as its
/// participants see it (texts rendered, questions, codes, redirects), in order.
pub async fn study_preview(
    State(app): State<Arc<App>>,
    _admin: AdminSession,
    Path(id): Path<i64>,
    Query(q): Query<PreviewQuery>,
) -> Response {
    match crate::http::participants::preview(&app, id, q.lang.as_deref()).await {
        Ok(pages) => no_store(
            Json(pages.into_iter().map(|(page, view)| api::PreviewPage { page, view }).collect::<Vec<_>>()).into_response(),
        ),
        Err(e) => e,
    }
}

/// A new slot.
pub use corral_protocol::http::NewSlot;

/// `POST /api/admin/studies/{id}/slots`.
pub async fn create_slot(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    Path(id): Path<i64>,
    body: Result<Json<NewSlot>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(req)) => req,
        Err(e) => {
            let msg = format!("send {{\"duration_s\": ..., \"capacity\": ...}}: {}", e.body_text());
            return err(crate::http::request::rejection_status(&e), msg);
        }
    };
    if let Err(e) = crate::http::participants::load_study(&app, id).await {
        return e;
    }
    if !(req.duration_s > 0.0 && req.duration_s <= 30.0 * 86400.0) || req.capacity == 0 || req.capacity > 10_000 {
        return err(StatusCode::BAD_REQUEST, "duration_s must be in (0, 30 days] and capacity in 1..=10000");
    }
    let starts = req.starts_at.unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
    });
    let token = crate::http::state::new_token();
    let slot = match crate::db::lab::create_slot(&app.pool, id, starts, starts + req.duration_s, req.capacity, &token).await {
        Ok(slot) => slot,
        Err(e) => return e.into_response(),
    };
    audit(
        &app.pool,
        Some(admin.admin_id),
        "slot_created",
        serde_json::json!({ "study_id": id, "slot_id": slot, "capacity": req.capacity }),
    )
    .await;
    (StatusCode::CREATED, Json(api::SlotCreated { slot_id: slot, link: format!("/join?slot={token}") })).into_response()
}
