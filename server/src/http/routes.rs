//! HTTP routes: rooms API, WebSocket endpoint, metrics, the demo page, the web client.

use crate::core::limits::Peer;
use crate::core::rooms::{Caller, RoomRequest, resolve};
use crate::http::request::{peer, rejection_status, too_many};
use crate::http::state::App;
use axum::Extension;
use axum::extract::{Path, State, WebSocketUpgrade};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use std::sync::Arc;

/// Every route. Bodies are bounded: 64 KiB, 2 MiB for the admin's.
pub fn router(app: Arc<App>) -> Router {
    use crate::core::limits::{MAX_ADMIN_BODY_BYTES, MAX_BODY_BYTES};
    use axum::extract::DefaultBodyLimit;
    let admin = Router::new()
        .route("/api/admin/login", post(crate::http::admin::login))
        .route("/api/admin/logout", post(crate::http::admin::logout))
        .route("/api/admin/me", get(crate::http::admin::me))
        .route("/api/admin/status", get(crate::http::admin_api::status))
        .route("/api/admin/rooms", get(crate::http::admin_api::rooms).post(crate::http::admin_api::open_room))
        .route("/api/admin/rooms/{id}/end", post(crate::http::admin_api::end_room))
        .route("/api/admin/rooms/{id}/message", post(crate::http::admin_api::message_room))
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
    // Over-long bodies are refused first, on every route (the fallback's too).
    r.layer(axum::middleware::from_fn(crate::http::request::bound_body)).with_state(app)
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
            Json(corral_protocol::http::ApiError::new("rooms are opened by admins here (POST /api/admin/rooms)")),
        )
            .into_response())
    }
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
        p.split(',')
            .map(str::trim)
            .any(|n| n.strip_prefix("onnx:").is_some_and(|m| !crate::core::policies::shipped().any(|s| s == m)))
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
    let rooms: Vec<_> = app.rooms.lock().unwrap().values().map(anonymous_view).collect();
    Json(rooms).into_response()
}

/// A room's health as an anonymous caller sees it. A participant's room (a study's, or the
/// demo flow's) comes without its AA seats' decision times: `plan`'s plans or a model's
/// inference times would tell which policy, the between-subjects condition, the AA plays.
/// Admins see them (`GET /api/admin/rooms`).
fn anonymous_view(h: &crate::runtime::room::RoomHandle) -> corral_protocol::http::RoomHealthView {
    let mut view = h.health.lock().unwrap().view();
    if matches!(h.spec.purpose.as_str(), "study" | "demo-flow") {
        view.seats.iter_mut().for_each(|s| s.decisions = None);
    }
    view
}

async fn room_detail(State(app): State<Arc<App>>, Path(id): Path<i64>) -> Response {
    if let Err(e) = open_rooms_allowed(&app) {
        return e;
    }
    let view = match app.rooms.lock().unwrap().get(&id) {
        Some(h) => anonymous_view(h),
        None => {
            return (StatusCode::NOT_FOUND, Json(corral_protocol::http::ApiError::new(format!("no room {id}")))).into_response();
        }
    };
    // What the log holds for each trial, next to what was stepped.
    let logged = match crate::db::rooms::logged_trials(&app.pool, id).await {
        Ok(rows) => rows,
        Err(e) => return e.into_response(),
    };
    let logged = logged
        .into_iter()
        .map(|t| corral_protocol::http::LoggedTrial {
            trial_id: t.trial_id,
            tick_rows: t.tick_rows,
            min_tick: t.min_tick,
            max_tick: t.max_tick,
        })
        .collect();
    Json(corral_protocol::http::RoomDetail { health: view, logged, writer_backlog: app.metrics.writer_backlog.get() })
        .into_response()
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
    let Ok(place) = app.websockets.clone().try_acquire_owned() else {
        app.metrics.client_errors.inc();
        return too_many(5, format!("the server holds {} connections, its most; try again", crate::core::limits::MAX_WEBSOCKETS));
    };
    upgrade
        .max_message_size(crate::core::limits::MAX_WS_TRANSPORT_BYTES)
        .max_frame_size(crate::core::limits::MAX_WS_TRANSPORT_BYTES)
        .read_buffer_size(4096)
        .write_buffer_size(0)
        .on_upgrade(move |socket| async move {
            // The connection keeps its place in its address's count while it lives.
            let _slot = slot;
            let _place = place;
            crate::http::ws::connection(socket, app).await
        })
}

/// The public demo view: a read-only view of the demo room, named by the public token
/// [`crate::http::state::DEMO_VIEW_TOKEN`] and capped in viewers; the room's own spectator token
/// is never printed.
async fn demo_page() -> Html<String> {
    Html(include_str!("demo.html").replace("__DEMO_TOKEN__", crate::http::state::DEMO_VIEW_TOKEN))
}
