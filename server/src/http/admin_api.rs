//! The admin side's data: live rooms (health, seats, RTT, a spectator token for the live
//! bird's-eye view), trials and their ticks (replay), participants, the audit log, and
//! the export bundle as a zip. Every route needs an [`AdminSession`].

use crate::http::admin::{AdminSession, audit, no_store};
use crate::http::routes::{Caller, RoomRequest, resolve};
use crate::http::state::{App, json_error as err};
use crate::files::export::{Format, export};
use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::io::Write;
use std::sync::Arc;

/// `GET /api/admin/rooms`: every room's health, with its spectator token.
pub async fn rooms(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let mut rooms: Vec<serde_json::Value> = app
        .rooms
        .lock()
        .unwrap()
        .values()
        .map(|h| {
            let mut v = serde_json::to_value(h.health.lock().unwrap().view()).unwrap_or_default();
            v["spectator_token"] = serde_json::json!(app.spectator_token(h.id));
            v
        })
        .collect();
    rooms.sort_by_key(|v| -v["room_id"].as_i64().unwrap_or(0));
    no_store(Json(rooms).into_response())
}

/// `POST /api/admin/rooms`: opens a room (same body as `POST /api/rooms`).
pub async fn open_room(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    body: Result<Json<RoomRequest>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => return err(StatusCode::BAD_REQUEST, format!("bad room request: {}", e.body_text())),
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
    #[allow(clippy::type_complexity)] // one row of the query
    let rows: Vec<(i64, i64, i64, String, i64, String, Option<f64>, Option<i64>, String)> = sqlx::query_as(
        "SELECT id, room_id, trial_index, condition_source, condition_trial_id, outcome, duration_s, ticks, agents FROM trials ORDER BY id DESC LIMIT 500",
    )
    .fetch_all(&app.pool)
    .await
    .unwrap_or_default();
    let v: Vec<serde_json::Value> = rows
        .into_iter()
        .map(|(id, room, idx, src, cond, outcome, dur, ticks, agents)| {
            serde_json::json!({ "trial_id": id, "room_id": room, "trial_index": idx, "condition_source": src, "condition_trial_id": cond,
                "outcome": outcome, "duration_s": dur, "ticks": ticks, "herders": crate::files::export::herder_kinds(&agents) })
        })
        .collect();
    no_store(Json(v).into_response())
}

/// `GET /api/admin/trials/{id}`: the whole trial for the replay: every tick's herders and
/// targets, and its events.
pub async fn trial(State(app): State<Arc<App>>, _admin: AdminSession, Path(id): Path<i64>) -> Response {
    let meta: Option<(i64, String, i64, String, Option<f64>, String)> = sqlx::query_as(
        "SELECT room_id, condition_source, condition_trial_id, outcome, duration_s, agents FROM trials WHERE id = ?",
    )
    .bind(id)
    .fetch_optional(&app.pool)
    .await
    .unwrap_or(None);
    let Some((room, src, cond, outcome, dur, agents)) = meta else { return err(StatusCode::NOT_FOUND, format!("no trial {id}")) };
    let ticks: Vec<(i64, String, String)> =
        sqlx::query_as("SELECT tick, herders, targets FROM ticks WHERE trial_id = ? ORDER BY tick")
            .bind(id)
            .fetch_all(&app.pool)
            .await
            .unwrap_or_default();
    let events: Vec<(Option<i64>, String, String)> =
        sqlx::query_as("SELECT tick, kind, data FROM events WHERE trial_id = ? ORDER BY id")
            .bind(id)
            .fetch_all(&app.pool)
            .await
            .unwrap_or_default();
    // The tick rows are JSON already: splice them in without re-parsing.
    let mut body = format!(
        "{{\"trial_id\":{id},\"room_id\":{room},\"condition_source\":{},\"condition_trial_id\":{cond},\"outcome\":{},\"duration_s\":{},\"herders\":{},\"dt\":0.02,\"ticks\":[",
        serde_json::json!(src),
        serde_json::json!(outcome),
        serde_json::json!(dur),
        serde_json::json!(crate::files::export::herder_kinds(&agents))
    );
    for (i, (t, h, g)) in ticks.iter().enumerate() {
        if i > 0 {
            body.push(',');
        }
        body.push_str(&format!("[{t},{h},{g}]"));
    }
    body.push_str("],\"events\":");
    let ev: Vec<serde_json::Value> = events
        .into_iter()
        .map(|(t, k, d)| serde_json::json!({ "tick": t, "kind": k, "data": serde_json::from_str::<serde_json::Value>(&d).unwrap_or_default() }))
        .collect();
    body.push_str(&serde_json::to_string(&ev).unwrap_or_else(|_| "[]".into()));
    body.push('}');
    no_store(([(header::CONTENT_TYPE, "application/json")], body).into_response())
}

/// `GET /api/admin/participants`: status, consent and answers, their ending and code, the
/// room they last played in, and their study condition (session, AA condition, swap).
pub async fn participants(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    use sqlx::Row;
    let rows = match sqlx::query(
        "SELECT p.id, p.flow, p.entry, p.prolific_pid, p.step, p.consent_at, p.demographics, p.outcome, p.completion_code, p.created_at, \
         p.ended_at, p.language, p.corral_study, p.session_index, p.assignment, \
         COALESCE(p.room_id, (SELECT MAX(s.room_id) FROM seats s WHERE s.participant_id = p.id)) AS room \
         FROM participants p ORDER BY p.id DESC LIMIT 1000",
    )
    .fetch_all(&app.pool)
    .await
    {
        Ok(r) => r,
        Err(e) => return err(StatusCode::INTERNAL_SERVER_ERROR, format!("database: {e}")),
    };
    // AA condition names, per study (each study file parsed once).
    let mut names: std::collections::HashMap<i64, Vec<String>> = std::collections::HashMap::new();
    let mut v = Vec::with_capacity(rows.len());
    for r in rows {
        let study: Option<i64> = r.try_get("corral_study").unwrap_or(None);
        if let Some(id) = study
            && !names.contains_key(&id)
        {
            let conditions = crate::http::participants::load_study(&app, id)
                .await
                .map(|s| s.aa_conditions.iter().map(|c| c.name.clone()).collect())
                .unwrap_or_default();
            names.insert(id, conditions);
        }
        let assignment: Option<serde_json::Value> =
            r.try_get::<Option<String>, _>("assignment").ok().flatten().and_then(|a| serde_json::from_str(&a).ok());
        let condition = assignment.as_ref().map(|a| {
            let aa = a["aa_condition"]
                .as_u64()
                .and_then(|i| study.and_then(|s| names.get(&s)).and_then(|n| n.get(i as usize)).cloned());
            serde_json::json!({ "session": a["session"], "aa_condition": aa, "swap": a["swap"] })
        });
        let get = |c: &str| r.try_get::<Option<String>, _>(c).ok().flatten();
        v.push(serde_json::json!({
            "participant_id": r.try_get::<i64, _>("id").unwrap_or_default(), "flow": get("flow"), "entry": get("entry"),
            "prolific_pid": get("prolific_pid"), "step": get("step"), "consent_at": get("consent_at"),
            "demographics": get("demographics").and_then(|d| serde_json::from_str::<serde_json::Value>(&d).ok()),
            "outcome": get("outcome"), "completion_code": get("completion_code"), "created_at": get("created_at"),
            "ended_at": get("ended_at"), "language": get("language"), "study_id": study,
            "room_id": r.try_get::<Option<i64>, _>("room").unwrap_or(None), "condition": condition,
        }));
    }
    no_store(Json(v).into_response())
}

/// `GET /api/admin/audit`.
pub async fn audit_log(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows: Vec<(i64, Option<i64>, String, String, String)> =
        sqlx::query_as("SELECT id, admin_id, at, action, detail FROM audit_log ORDER BY id DESC LIMIT 500")
            .fetch_all(&app.pool)
            .await
            .unwrap_or_default();
    let v: Vec<serde_json::Value> = rows
        .into_iter()
        .map(|(id, admin, at, action, detail)| serde_json::json!({ "id": id, "admin_id": admin, "at": at, "action": action, "detail": serde_json::from_str::<serde_json::Value>(&detail).unwrap_or_default() }))
        .collect();
    no_store(Json(v).into_response())
}

/// The shipped learned policies with their cards (what `onnx:NAME` runs), for choosing
/// AA conditions.
pub async fn models(_admin: AdminSession) -> Response {
    let v: Vec<serde_json::Value> = crate::core::policies::shipped()
        .filter_map(|name| crate::core::policies::Policy::resolve(&format!("onnx:{name}")).ok())
        .filter_map(|p| match p {
            crate::core::policies::Policy::Onnx(ref m) => Some(serde_json::json!({
                "policy": p.name(), "sha256": m.sha256, "decision_us": { "p50": m.latency_us.0, "p99": m.latency_us.1 },
                "card": m.model.card(),
            })),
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
        Err(e) => return err(StatusCode::INTERNAL_SERVER_ERROR, format!("export failed: {e:#}")),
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
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NewStudy {
    /// One of the shipped designs (`human-aa.toml`, ...).
    pub file: Option<String>,
    /// Or a study file's text (TOML).
    pub toml: Option<String>,
}

/// `POST /api/admin/studies`.
pub async fn create_study(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    body: Result<Json<NewStudy>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let Ok(Json(req)) = body else {
        return err(StatusCode::BAD_REQUEST, "send {\"file\": \"human-aa.toml\"} or {\"toml\": \"...\"}");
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
    let id = sqlx::query("INSERT INTO studies (name, source, file, seed, created_at, created_by) VALUES (?, ?, ?, ?, ?, ?)")
        .bind(&study.name)
        .bind(&source)
        .bind(&text)
        .bind(study.seed as i64)
        .bind(crate::db::store::now_iso())
        .bind(admin.admin_id)
        .execute(&app.pool)
        .await
        .map(|r| r.last_insert_rowid());
    let Ok(id) = id else { return err(StatusCode::INTERNAL_SERVER_ERROR, "could not store the study") };
    audit(
        &app.pool,
        Some(admin.admin_id),
        "study_created",
        serde_json::json!({ "study_id": id, "source": source, "name": study.name }),
    )
    .await;
    (StatusCode::CREATED, Json(serde_json::json!({ "study_id": id, "name": study.name, "link": format!("/join?study={id}") })))
        .into_response()
}

/// `GET /api/admin/studies`.
pub async fn studies(State(app): State<Arc<App>>, _admin: AdminSession) -> Response {
    let rows: Vec<(i64, String, String, String, i64)> = sqlx::query_as(
        "SELECT s.id, s.name, s.source, s.created_at, (SELECT COUNT(*) FROM participants p WHERE p.corral_study = s.id) FROM studies s ORDER BY s.id DESC",
    )
    .fetch_all(&app.pool)
    .await
    .unwrap_or_default();
    let v: Vec<serde_json::Value> = rows
        .into_iter()
        .map(|(id, name, source, at, n)| serde_json::json!({ "study_id": id, "name": name, "source": source, "created_at": at, "participants": n, "link": format!("/join?study={id}") }))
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
    let given: Vec<(i64, i64, String, String)> = sqlx::query_as(
        "SELECT id, session_index, step, assignment FROM participants WHERE corral_study = ? AND session_index IS NOT NULL ORDER BY session_index",
    )
    .bind(id)
    .fetch_all(&app.pool)
    .await
    .unwrap_or_default();
    let next = given.len() as u32;
    let slots: Vec<(i64, f64, f64, i64, String)> =
        sqlx::query_as("SELECT id, starts_at, ends_at, capacity, link_token FROM slots WHERE study_id = ? ORDER BY starts_at")
            .bind(id)
            .fetch_all(&app.pool)
            .await
            .unwrap_or_default();
    no_store(
        Json(serde_json::json!({
            "study_id": id,
            "design": s,
            "assignments": given.iter().map(|(p, k, step, a)| serde_json::json!({ "participant_id": p, "session": k, "step": step,
                "assignment": serde_json::from_str::<serde_json::Value>(a).unwrap_or_default() })).collect::<Vec<_>>(),
            "upcoming": (next..next + 6).map(|k| s.assignment(k)).collect::<Vec<_>>(),
            "slots": slots.iter().map(|(sid, st, en, cap, tok)| serde_json::json!({ "slot_id": sid, "starts_at": st, "ends_at": en, "capacity": cap, "link": format!("/join?slot={tok}") })).collect::<Vec<_>>(),
            "link": format!("/join?study={id}"),
        }))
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
            Json(pages.into_iter().map(|(name, v)| serde_json::json!({ "page": name, "view": v })).collect::<Vec<_>>())
                .into_response(),
        ),
        Err(e) => e,
    }
}

/// A new slot.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NewSlot {
    /// Start, unix seconds (default: now).
    pub starts_at: Option<f64>,
    /// Length, s.
    pub duration_s: f64,
    /// Participants it takes.
    pub capacity: u32,
}

/// `POST /api/admin/studies/{id}/slots`.
pub async fn create_slot(
    State(app): State<Arc<App>>,
    admin: AdminSession,
    Path(id): Path<i64>,
    body: Result<Json<NewSlot>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let Ok(Json(req)) = body else { return err(StatusCode::BAD_REQUEST, "send {\"duration_s\": ..., \"capacity\": ...}") };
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
    let r = sqlx::query(
        "INSERT INTO slots (study_id, starts_at, ends_at, capacity, link_token, created_at) VALUES (?, ?, ?, ?, ?, ?)",
    )
    .bind(id)
    .bind(starts)
    .bind(starts + req.duration_s)
    .bind(req.capacity as i64)
    .bind(&token)
    .bind(crate::db::store::now_iso())
    .execute(&app.pool)
    .await;
    let Ok(r) = r else { return err(StatusCode::INTERNAL_SERVER_ERROR, "could not store the slot") };
    let slot = r.last_insert_rowid();
    audit(
        &app.pool,
        Some(admin.admin_id),
        "slot_created",
        serde_json::json!({ "study_id": id, "slot_id": slot, "capacity": req.capacity }),
    )
    .await;
    (StatusCode::CREATED, Json(serde_json::json!({ "slot_id": slot, "link": format!("/join?slot={token}") }))).into_response()
}
