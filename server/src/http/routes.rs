//! HTTP routes: rooms API, WebSocket endpoint, metrics, the demo page, the web client.

use crate::http::state::App;
use crate::core::conditions;
use crate::core::limits::Peer;
use crate::runtime::room::{RoomSpec, SeatKind};
use crate::core::trials::parse_trial_list_max;
use axum::Extension;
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
    /// The model's rules: `thesis` (default) or `improved`.
    pub profile: Option<String>,
    /// Parameter overrides `{"dpmp.k_g": 40, "selection.release_settling": true}`; they
    /// win over a condition file's own DPMP columns.
    pub parameters: Option<std::collections::BTreeMap<String, serde_json::Value>>,
    /// The study block a participant room runs: set by the flow, never from a request body.
    #[serde(skip)]
    pub block: Option<crate::runtime::room::BlockInfo>,
}

fn in_range(name: &str, v: Option<f64>, default: f64, lo: f64, hi: f64) -> Result<f64, String> {
    let v = v.unwrap_or(default);
    if !(v.is_finite() && v >= lo && v <= hi) {
        return Err(format!("{name} must be between {lo} and {hi}"));
    }
    Ok(v)
}

/// Who asks for a room, and so what it may name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Caller {
    /// The anonymous `POST /api/rooms`: shipped condition files, heuristics and shipped
    /// models only.
    Anonymous,
    /// The anonymous API on a lab server (`--custom-rooms`): condition files sent with
    /// the request too. Never a model file.
    AnonymousCustom,
    /// An admin, a study, the server's own flow or demo: anything, model files included
    /// (which may read a file: call from a blocking thread).
    Trusted,
}

/// The server-wide defaults a room request is resolved with.
#[derive(Clone, Copy, Debug)]
pub struct RoomDefaults {
    /// Grace window for an empty human seat, s.
    pub grace_s: f64,
    /// A lobby nobody joins (and, for anonymous rooms, a room nobody watches) ends after
    /// this long, s.
    pub idle_s: f64,
}

/// At most 64 characters of something a client sent, for an error message.
pub fn shown(s: &str) -> String {
    if s.chars().count() <= 64 { s.to_string() } else { format!("{}…", s.chars().take(64).collect::<String>()) }
}

/// Validates a room request into a spec. Errors say what to change. Every list and
/// file is bounded before it is expanded or parsed.
pub fn resolve(req: RoomRequest, defaults: RoomDefaults, caller: Caller) -> Result<RoomSpec, String> {
    use crate::core::limits::*;
    let (n_aa_default, seats_kind, default_file): (usize, &[bool], &str) = match req.kind.as_str() {
        "solo" => (0, &[true], "iniExperimentA"),
        "aa" => (1, &[false], "iniExperimentA"),
        "human-human" => (0, &[true, true], "iniExperimentC"),
        "human-aa" => (1, &[true, false], "iniExperimentC-HumanAA-HumanPlayer1"),
        "aa-aa" => (2, &[false, false], "iniExperimentC"),
        other => return Err(format!("unknown room kind `{}`: expected solo, aa, human-human, human-aa or aa-aa", shown(other))),
    };
    let params = WorldParams::default();
    let conditions = match (&req.conditions_csv, &req.conditions) {
        (Some(_), Some(_)) => return Err("give conditions or conditions_csv, not both".into()),
        (Some(_), None) if caller == Caller::Anonymous => {
            return Err(
                "conditions_csv is for admins here (POST /api/admin/rooms); name a shipped condition file with `conditions`"
                    .into(),
            );
        }
        (Some(csv), None) => {
            if csv.len() > MAX_CONDITIONS_CSV_BYTES {
                return Err(format!("conditions_csv has {} bytes; the limit is {MAX_CONDITIONS_CSV_BYTES}", csv.len()));
            }
            let rows = csv.lines().filter(|l| !l.trim().is_empty()).count().saturating_sub(1);
            if rows > MAX_CONDITION_ROWS {
                return Err(format!("conditions_csv has {rows} trials; the limit is {MAX_CONDITION_ROWS}"));
            }
            let c = parse_conditions("conditions.csv", csv, &params).map_err(|e| e.to_string())?;
            if let Some(t) = c.trials.iter().find(|t| t.targets.len() > MAX_TARGETS_PER_TRIAL) {
                return Err(format!(
                    "trial {} of conditions.csv has {} targets; the limit is {MAX_TARGETS_PER_TRIAL}",
                    t.trial_id,
                    t.targets.len()
                ));
            }
            c
        }
        (None, name) => {
            let name = name.as_deref().unwrap_or(default_file);
            conditions::embedded(name, &params).ok_or_else(|| {
                let known: Vec<&str> = conditions::EMBEDDED.iter().map(|(n, _)| *n).collect();
                format!("unknown condition file `{}`; embedded: {}", shown(name), known.join(", "))
            })?
        }
    };
    let trials = match &req.trials {
        Some(t) => parse_trial_list_max(t, MAX_TRIALS_PER_ROOM)?,
        None => conditions.trials.iter().map(|t| t.trial_id).take(MAX_TRIALS_PER_ROOM).collect(),
    };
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
    let policy = req.policy.as_deref().unwrap_or("sca");
    if policy.len() > MAX_NAME_CHARS {
        return Err(format!("policy has {} characters; the limit is {MAX_NAME_CHARS}", policy.len()));
    }
    let names: Vec<String> = policy.split(',').map(|s| s.trim().to_string()).collect();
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
            let policy = match caller {
                Caller::Trusted => crate::core::policies::Policy::resolve(name)?,
                Caller::Anonymous | Caller::AnonymousCustom => crate::core::policies::Policy::resolve_shipped(name)?,
            };
            seats.push(SeatKind::Artificial { policy });
            aa_i += 1;
        }
    }
    let mut model = match &req.profile {
        Some(p) => p.parse::<corral_sim::Profile>().map_err(|e| e.to_string())?,
        None => corral_sim::Profile::Thesis,
    }
    .params();
    if let Some(params) = &req.parameters {
        if params.len() > 64 {
            return Err(format!("parameters has {} entries; the limit is 64", params.len()));
        }
        for (k, v) in params {
            model.set(k, v.clone()).map_err(|e| format!("parameters: {e}"))?;
        }
    }
    Ok(RoomSpec {
        model,
        kind: req.kind.clone(),
        conditions_source: conditions.source.clone(),
        conditions,
        trials,
        seats,
        time_limit_s: req.time_limit_s.map(|t| in_range("time_limit_s", Some(t), 60.0, 0.02, 3600.0)).transpose()?,
        countdown_s: in_range("countdown_s", req.countdown_s, 3.0, 0.0, 60.0)?,
        inter_trial_s: in_range("inter_trial_s", req.inter_trial_s, 3.0, 0.0, 600.0)?,
        grace_s: in_range("grace_s", req.grace_s, defaults.grace_s, 0.02, 3600.0)?,
        seed: req.seed.unwrap_or(0),
        repeat: req.repeat.unwrap_or(false),
        break_every: req.break_every.unwrap_or(0),
        break_s: in_range("break_s", req.break_s, 30.0, 0.0, 1800.0)?,
        study_id: None,
        block: req.block.clone(),
        // An admin's or the server's own room, or one opened through the public API; the
        // demo room and the participant flow say what theirs are for.
        purpose: if caller == Caller::Trusted { "admin" } else { "public" }.into(),
        lobby_timeout_s: defaults.idle_s,
        unwatched_end_s: (caller != Caller::Trusted).then_some(defaults.idle_s),
    })
}

/// The demo room: two SCA AAs herding iniExperimentC, over and over (never ended for
/// want of watchers).
pub fn demo_spec(defaults: RoomDefaults) -> RoomSpec {
    resolve(
        RoomRequest { kind: "aa-aa".into(), repeat: Some(true), time_limit_s: Some(120.0), ..Default::default() },
        defaults,
        Caller::Trusted,
    )
    .map(|spec| RoomSpec { purpose: "demo".into(), ..spec })
    .expect("the demo spec is valid")
}

/// Every route. Bodies are bounded: 64 KiB, 2 MiB for the admin's.
pub fn router(app: Arc<App>) -> Router {
    use crate::core::limits::{MAX_ADMIN_BODY_BYTES, MAX_BODY_BYTES};
    use axum::extract::DefaultBodyLimit;
    let admin = Router::new()
        .route("/api/admin/login", post(crate::http::admin::login))
        .route("/api/admin/logout", post(crate::http::admin::logout))
        .route("/api/admin/me", get(crate::http::admin::me))
        .route("/api/admin/rooms", get(crate::http::admin_api::rooms).post(crate::http::admin_api::open_room))
        .route("/api/admin/trials", get(crate::http::admin_api::trials))
        .route("/api/admin/trials/{id}", get(crate::http::admin_api::trial))
        .route("/api/admin/participants", get(crate::http::admin_api::participants))
        .route("/api/admin/audit", get(crate::http::admin_api::audit_log))
        .route("/api/admin/models", get(crate::http::admin_api::models))
        .route("/api/admin/export", get(crate::http::admin_api::export_zip))
        .route("/api/admin/studies", get(crate::http::admin_api::studies).post(crate::http::admin_api::create_study))
        .route("/api/admin/studies/{id}", get(crate::http::admin_api::study))
        .route("/api/admin/studies/{id}/preview", get(crate::http::admin_api::study_preview))
        .route("/api/admin/studies/{id}/slots", post(crate::http::admin_api::create_slot))
        .layer(DefaultBodyLimit::max(MAX_ADMIN_BODY_BYTES));
    let mut r = Router::new()
        .route("/api/rooms", post(create_room).get(list_rooms))
        .route("/api/rooms/{id}", get(room_detail))
        .route("/ws", get(ws))
        .route("/metrics", get(metrics))
        .route("/demo", get(demo_page))
        .route("/healthz", get(|| async { "ok" }))
        .route("/join", get(crate::http::participants::join))
        .route("/api/participants/{token}", get(crate::http::participants::get).post(crate::http::participants::post))
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .merge(admin);
    let web = app.config.web_dir.clone().filter(|d| d.join("index.html").is_file());
    match web {
        Some(dir) => {
            r = r.fallback_service(
                tower_http::services::ServeDir::new(&dir).fallback(tower_http::services::ServeFile::new(dir.join("index.html"))),
            );
        }
        // The client built into the binary (`corral serve` from any directory).
        None if app.config.embedded_web && crate::http::web::embedded() => r = r.fallback(crate::http::web::serve),
        None => r = r.route("/", get(demo_page)),
    }
    r.with_state(app)
}

fn bad_request(msg: String) -> Response {
    crate::http::state::json_error(StatusCode::BAD_REQUEST, msg)
}

/// The open room API is for demos, bots and load runs; a study deployment closes it.
fn open_rooms_allowed(app: &App) -> Result<(), Response> {
    if app.config.open_rooms {
        Ok(())
    } else {
        Err((
            StatusCode::FORBIDDEN,
            Json(serde_json::json!({ "error": "rooms are opened by admins here (POST /api/admin/rooms)" })),
        )
            .into_response())
    }
}

/// The address of a request's connection (0.0.0.0 where the server was not started by
/// [`crate::http::state::serve`]).
pub fn peer(p: &Option<Extension<Peer>>) -> std::net::IpAddr {
    p.as_ref().map_or(std::net::IpAddr::from([0, 0, 0, 0]), |Extension(p)| p.key())
}

/// 413 for a body over its limit, else 400 (a body that is not the request).
pub fn rejection_status(e: &axum::extract::rejection::JsonRejection) -> StatusCode {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE { StatusCode::PAYLOAD_TOO_LARGE } else { StatusCode::BAD_REQUEST }
}

/// A 429 with `Retry-After`.
pub fn too_many(retry_after_s: u64, msg: impl Into<String>) -> Response {
    let mut r = crate::http::state::json_error(StatusCode::TOO_MANY_REQUESTS, msg);
    if let Ok(v) = header::HeaderValue::from_str(&retry_after_s.to_string()) {
        r.headers_mut().insert(header::RETRY_AFTER, v);
    }
    r
}

async fn create_room(
    State(app): State<Arc<App>>,
    p: Option<Extension<Peer>>,
    body: Result<Json<RoomRequest>, axum::extract::rejection::JsonRejection>,
) -> Response {
    if let Err(e) = open_rooms_allowed(&app) {
        return e;
    }
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => return crate::http::state::json_error(rejection_status(&e), format!("bad room request: {}", e.body_text())),
    };
    // What only an admin may name: a condition file here (unless `--custom-rooms`), and a
    // model file anywhere. Refused before anything is parsed or read.
    if req.conditions_csv.is_some() && !app.config.custom_rooms {
        return crate::http::state::json_error(
            StatusCode::FORBIDDEN,
            "condition files (conditions_csv) are sent by admins here (POST /api/admin/rooms); name a shipped one with `conditions`",
        );
    }
    let names_a_file = req.policy.as_deref().is_some_and(|p| {
        p.split(',').map(str::trim).any(|n| n.strip_prefix("onnx:").is_some_and(|m| !crate::core::policies::shipped().any(|s| s == m)))
    });
    if names_a_file {
        let shipped: Vec<String> = crate::core::policies::shipped().map(|n| format!("onnx:{n}")).collect();
        return crate::http::state::json_error(
            StatusCode::FORBIDDEN,
            format!(
                "model files are named by an admin (POST /api/admin/rooms) or on the command line; anonymous rooms may use sca, scd, sa, sd, dcz, {}",
                shipped.join(", ")
            ),
        );
    }
    let caller = if app.config.custom_rooms { Caller::AnonymousCustom } else { Caller::Anonymous };
    let spec = match resolve(req, app.room_defaults(), caller) {
        Ok(spec) => spec,
        Err(e) => return bad_request(e),
    };
    let limits = &app.config.limits;
    let open = app.open_anonymous_rooms();
    if open >= limits.max_anonymous_rooms {
        return too_many(
            10,
            format!("{open} anonymous rooms are open, the limit is {}; try again later", limits.max_anonymous_rooms),
        );
    }
    let addr = peer(&p);
    {
        let mut rl = app.room_limiter.lock().unwrap();
        if !rl.try_take(&addr, limits.rooms_per_minute as usize) {
            let after = rl.retry_after_s(&addr);
            return too_many(
                after,
                format!("at most {} rooms a minute from one address; try again in {after} s", limits.rooms_per_minute),
            );
        }
    }
    match app.open_room_as(spec, crate::http::state::Opener::Anonymous) {
        Ok(opened) => (StatusCode::CREATED, Json(opened)).into_response(),
        Err(full) => full.response(),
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

async fn ws(
    State(app): State<Arc<App>>,
    slot: Option<Extension<Arc<crate::core::limits::ConnSlot>>>,
    upgrade: WebSocketUpgrade,
) -> Response {
    // The transport limit is well above the protocol's 4 KiB, so that an oversized frame
    // gets the protocol's `frame_too_large` error (and a 1008 close) from the handler;
    // the transport limit only bounds memory.
    // Small buffers: client frames are tiny, and a 128 KiB default read buffer is zeroed
    // on every read (it was a third of the server's CPU at 200 connections).
    upgrade
        .max_message_size(crate::core::limits::MAX_WS_TRANSPORT_BYTES)
        .max_frame_size(crate::core::limits::MAX_WS_TRANSPORT_BYTES)
        .read_buffer_size(4096)
        .write_buffer_size(0)
        .on_upgrade(move |socket| async move {
            // The connection keeps its place in its address's count while it lives.
            let _slot = slot;
            crate::http::ws::connection(socket, app).await
        })
}

/// The public demo view: a read-only view of the demo room, named by the public token
/// [`crate::http::state::DEMO_VIEW_TOKEN`] and capped in viewers; the room's own spectator token
/// is never printed.
async fn demo_page() -> Html<String> {
    Html(include_str!("demo.html").replace("__DEMO_TOKEN__", crate::http::state::DEMO_VIEW_TOKEN))
}
