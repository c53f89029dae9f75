//! HTTP routes: rooms API, WebSocket endpoint, metrics, the demo page, the web client.

use crate::app::App;
use crate::conditions;
use crate::room::{RoomSpec, SeatKind};
use crate::trials::parse_trial_list;
use axum::extract::{Path, State, WebSocketUpgrade};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use corral_sim::{WorldParams, parse_conditions};
use serde::Deserialize;
use std::sync::Arc;

/// A request to open a room without a study (demos, tests, load runs).
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct RoomRequest {
    /// `solo`, `aa`, `human-human`, `human-aa` or `aa-aa`.
    pub kind: String,
    /// AA policy: one for every AA seat, or a comma-separated list (default `sca`).
    pub policy: Option<String>,
    /// An embedded condition file (`iniExperimentC`, ...); the default depends on `kind`.
    pub conditions: Option<String>,
    /// Or a whole condition file in the original format.
    pub conditions_csv: Option<String>,
    /// Trials to run, by `trial_id`: `1,4-6` (default: all).
    pub trials: Option<String>,
    /// Overrides the files' time limit, s.
    pub time_limit_s: Option<f64>,
    /// Countdown before each trial, s (default 3).
    pub countdown_s: Option<f64>,
    /// Break between trials, s (default 3).
    pub inter_trial_s: Option<f64>,
    /// Grace window for an empty human seat, s (default: the server's).
    pub grace_s: Option<f64>,
    /// Seed of the first trial (default 0).
    pub seed: Option<u64>,
    /// Start over after the last trial (default false).
    pub repeat: Option<bool>,
    /// A longer break after every this many trials (default: none).
    pub break_every: Option<u32>,
    /// Its length, s (default 30).
    pub break_s: Option<f64>,
}

fn in_range(name: &str, v: Option<f64>, default: f64, lo: f64, hi: f64) -> Result<f64, String> {
    let v = v.unwrap_or(default);
    if !(v.is_finite() && v >= lo && v <= hi) {
        return Err(format!("{name} must be between {lo} and {hi}"));
    }
    Ok(v)
}

/// Validates a room request into a spec. Errors say what to change.
pub fn resolve(req: RoomRequest, default_grace_s: f64) -> Result<RoomSpec, String> {
    let (n_aa_default, seats_kind, default_file): (usize, &[bool], &str) = match req.kind.as_str() {
        "solo" => (0, &[true], "iniExperimentA"),
        "aa" => (1, &[false], "iniExperimentA"),
        "human-human" => (0, &[true, true], "iniExperimentC"),
        "human-aa" => (1, &[true, false], "iniExperimentC-HumanAA-HumanPlayer1"),
        "aa-aa" => (2, &[false, false], "iniExperimentC"),
        other => return Err(format!("unknown room kind `{other}`: expected solo, aa, human-human, human-aa or aa-aa")),
    };
    let params = WorldParams::default();
    let conditions = match (&req.conditions_csv, &req.conditions) {
        (Some(_), Some(_)) => return Err("give conditions or conditions_csv, not both".into()),
        (Some(csv), None) => parse_conditions("conditions.csv", csv, &params).map_err(|e| e.to_string())?,
        (None, name) => {
            let name = name.as_deref().unwrap_or(default_file);
            conditions::embedded(name, &params).ok_or_else(|| {
                let known: Vec<&str> = conditions::EMBEDDED.iter().map(|(n, _)| *n).collect();
                format!("unknown condition file `{name}`; embedded: {}", known.join(", "))
            })?
        }
    };
    let trials = match &req.trials {
        Some(t) => parse_trial_list(t)?,
        None => conditions.trials.iter().map(|t| t.trial_id).collect(),
    };
    if trials.len() > 1000 {
        return Err("at most 1000 trials per room".into());
    }
    for id in &trials {
        let t = conditions.trial(*id).ok_or_else(|| format!("{} has no trial {id}", conditions.source))?;
        if t.herders.len() != seats_kind.len() {
            return Err(format!(
                "trial {id} of {} has {} herder slots but a {} room has {}",
                conditions.source,
                t.herders.len(),
                req.kind,
                seats_kind.len()
            ));
        }
    }
    let names: Vec<String> = req.policy.as_deref().unwrap_or("sca").split(',').map(|s| s.trim().to_string()).collect();
    if names.len() != 1 && names.len() != n_aa_default {
        return Err(format!("policy lists {} policies but the room has {n_aa_default} AA seats", names.len()));
    }
    let mut aa_i = 0;
    let mut seats = Vec::new();
    for &human in seats_kind {
        if human {
            seats.push(SeatKind::Human);
        } else {
            let name = &names[if names.len() == 1 { 0 } else { aa_i }];
            let policy = crate::policies::Policy::resolve(name)?;
            seats.push(SeatKind::Artificial { policy });
            aa_i += 1;
        }
    }
    Ok(RoomSpec {
        kind: req.kind.clone(),
        conditions_source: conditions.source.clone(),
        conditions,
        trials,
        seats,
        time_limit_s: req.time_limit_s.map(|t| in_range("time_limit_s", Some(t), 60.0, 0.02, 3600.0)).transpose()?,
        countdown_s: in_range("countdown_s", req.countdown_s, 3.0, 0.0, 60.0)?,
        inter_trial_s: in_range("inter_trial_s", req.inter_trial_s, 3.0, 0.0, 600.0)?,
        grace_s: in_range("grace_s", req.grace_s, default_grace_s, 0.02, 3600.0)?,
        seed: req.seed.unwrap_or(0),
        repeat: req.repeat.unwrap_or(false),
        break_every: req.break_every.unwrap_or(0),
        break_s: in_range("break_s", req.break_s, 30.0, 0.0, 1800.0)?,
        study_id: None,
    })
}

/// The demo room: two SCA AAs herding iniExperimentC, over and over.
pub fn demo_spec(grace_s: f64) -> RoomSpec {
    resolve(
        RoomRequest { kind: "aa-aa".into(), repeat: Some(true), time_limit_s: Some(120.0), ..Default::default() },
        grace_s,
    )
    .expect("the demo spec is valid")
}

/// Every route.
pub fn router(app: Arc<App>) -> Router {
    let mut r = Router::new()
        .route("/api/rooms", post(create_room).get(list_rooms))
        .route("/api/rooms/{id}", get(room_detail))
        .route("/ws", get(ws))
        .route("/metrics", get(metrics))
        .route("/demo", get(demo_page))
        .route("/healthz", get(|| async { "ok" }))
        .route("/join", get(crate::participants::join))
        .route("/api/participants/{token}", get(crate::participants::get).post(crate::participants::post))
        .route("/api/admin/login", post(crate::admin::login))
        .route("/api/admin/logout", post(crate::admin::logout))
        .route("/api/admin/me", get(crate::admin::me))
        .route("/api/admin/rooms", get(crate::admin_api::rooms).post(crate::admin_api::open_room))
        .route("/api/admin/trials", get(crate::admin_api::trials))
        .route("/api/admin/trials/{id}", get(crate::admin_api::trial))
        .route("/api/admin/participants", get(crate::admin_api::participants))
        .route("/api/admin/audit", get(crate::admin_api::audit_log))
        .route("/api/admin/models", get(crate::admin_api::models))
        .route("/api/admin/export", get(crate::admin_api::export_zip))
        .route("/api/admin/studies", get(crate::admin_api::studies).post(crate::admin_api::create_study))
        .route("/api/admin/studies/{id}", get(crate::admin_api::study))
        .route("/api/admin/studies/{id}/slots", post(crate::admin_api::create_slot));
    let web = app.config.web_dir.clone().filter(|d| d.join("index.html").is_file());
    match web {
        Some(dir) => {
            r = r.fallback_service(tower_http::services::ServeDir::new(&dir).fallback(tower_http::services::ServeFile::new(dir.join("index.html"))));
        }
        None => r = r.route("/", get(demo_page)),
    }
    r.with_state(app)
}

fn bad_request(msg: String) -> Response {
    crate::app::json_error(StatusCode::BAD_REQUEST, msg)
}

/// The open room API is for demos, bots and load runs; a study deployment closes it.
fn open_rooms_allowed(app: &App) -> Result<(), Response> {
    if app.config.open_rooms {
        Ok(())
    } else {
        Err((StatusCode::FORBIDDEN, Json(serde_json::json!({ "error": "rooms are opened by admins here (POST /api/admin/rooms)" }))).into_response())
    }
}

async fn create_room(State(app): State<Arc<App>>, body: Result<Json<RoomRequest>, axum::extract::rejection::JsonRejection>) -> Response {
    if let Err(e) = open_rooms_allowed(&app) {
        return e;
    }
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => return bad_request(format!("bad room request: {}", e.body_text())),
    };
    match resolve(req, app.config.grace_s) {
        Ok(spec) => (StatusCode::CREATED, Json(app.open_room(spec))).into_response(),
        Err(e) => bad_request(e),
    }
}

async fn list_rooms(State(app): State<Arc<App>>) -> Response {
    if let Err(e) = open_rooms_allowed(&app) {
        return e;
    }
    let rooms: Vec<_> = app.rooms.lock().unwrap().values().map(|h| h.health.lock().unwrap().view()).collect();
    Json(rooms).into_response()
}

async fn room_detail(State(app): State<Arc<App>>, Path(id): Path<i64>) -> Response {
    if let Err(e) = open_rooms_allowed(&app) {
        return e;
    }
    let view = match app.rooms.lock().unwrap().get(&id) {
        Some(h) => h.health.lock().unwrap().view(),
        None => return (StatusCode::NOT_FOUND, Json(serde_json::json!({ "error": format!("no room {id}") }))).into_response(),
    };
    // What the log holds for each trial, next to what was stepped.
    let logged: Vec<(i64, i64, Option<i64>, Option<i64>)> = sqlx::query_as(
        "SELECT t.id, COUNT(k.tick), MIN(k.tick), MAX(k.tick) FROM trials t LEFT JOIN ticks k ON k.trial_id = t.id WHERE t.room_id = ? GROUP BY t.id ORDER BY t.id",
    )
    .bind(id)
    .fetch_all(&app.pool)
    .await
    .unwrap_or_default();
    let logged: Vec<_> = logged
        .into_iter()
        .map(|(trial_id, rows, min, max)| serde_json::json!({ "trial_id": trial_id, "tick_rows": rows, "min_tick": min, "max_tick": max }))
        .collect();
    let mut v = serde_json::to_value(view).unwrap_or_default();
    v["logged"] = serde_json::Value::Array(logged);
    v["writer_backlog"] = serde_json::json!(app.metrics.writer_backlog.get());
    Json(v).into_response()
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    ([(header::CONTENT_TYPE, "application/openmetrics-text; version=1.0.0; charset=utf-8")], app.metrics.render()).into_response()
}

async fn ws(State(app): State<Arc<App>>, upgrade: WebSocketUpgrade) -> Response {
    // Frames above 4 KiB are refused by the handler with a policy-violation close; the
    // transport limit only bounds memory.
    // Small buffers: client frames are tiny, and a 128 KiB default read buffer is zeroed
    // on every read (it was a third of the server's CPU at 200 connections).
    upgrade
        .max_message_size(64 * 1024)
        .max_frame_size(64 * 1024)
        .read_buffer_size(4096)
        .write_buffer_size(0)
        .on_upgrade(move |socket| crate::ws::connection(socket, app))
}

async fn demo_page(State(app): State<Arc<App>>) -> Html<String> {
    let token = app.demo_token.lock().unwrap().clone().unwrap_or_default();
    Html(include_str!("demo.html").replace("__DEMO_TOKEN__", &token))
}
