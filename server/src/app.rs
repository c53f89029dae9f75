//! The server process: `serve` wires the store, rooms, HTTP routes and WebSockets, and
//! shuts down gracefully (trials interrupted and logged, the writer flushed).

use crate::metrics::Metrics;
use crate::room::{self, RoomEnv, RoomHandle, RoomSpec};
use crate::store::{self, Store, StoreCmd, now_iso};
use anyhow::Context;
use sha2::Digest;
use std::collections::HashMap;
use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::AtomicI64;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinSet;

/// How `corral serve` runs.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// The SQLite file.
    pub db: PathBuf,
    /// Default grace window for an empty human seat, s.
    pub grace_s: f64,
    /// The built web client (served at `/` when it has an `index.html`).
    pub web_dir: Option<PathBuf>,
    /// Open an AA+AA demo room at start-up, watchable at `/demo`.
    pub demo_room: bool,
    /// Store writer batch interval (at most this much is lost in a crash).
    pub batch_interval: Duration,
    /// What participants entering by `/join` go through.
    pub flow: crate::participants::FlowConfig,
    /// Anyone may open rooms and read their health (`/api/rooms`: demos, bots, load
    /// runs). Off for a study deployment: then only admins can.
    pub open_rooms: bool,
    /// Make sure the demo study exists (`studies/demo.toml`) and send a bare `/join` to it.
    pub demo_study: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            db: PathBuf::from("corral.db"),
            grace_s: 30.0,
            web_dir: None,
            demo_room: false,
            batch_interval: Duration::from_millis(250),
            flow: crate::participants::FlowConfig::demo(),
            open_rooms: true,
            demo_study: false,
        }
    }
}

/// What a token opens.
#[derive(Clone, Debug)]
pub struct TokenEntry {
    /// The room.
    pub room_id: i64,
    /// The herder slot, or None for a spectator token.
    pub herder: Option<u32>,
    /// A client holds this seat now.
    pub connected: bool,
}

/// Shared state of every handler.
pub struct App {
    /// Server configuration.
    pub config: ServeConfig,
    /// The store writer.
    pub store: Store,
    /// The pool (reads: room detail, exports).
    pub pool: sqlx::SqlitePool,
    /// Metrics.
    pub metrics: Arc<Metrics>,
    /// Rooms by id (finished ones stay, for their health).
    pub rooms: Mutex<HashMap<i64, RoomHandle>>,
    /// Tokens -> seats.
    pub tokens: Mutex<HashMap<String, TokenEntry>>,
    /// Next free room id.
    pub next_room_id: AtomicI64,
    /// Shared with rooms.
    pub room_env: RoomEnv,
    /// The demo room's spectator token.
    pub demo_token: Mutex<Option<String>>,
    /// Room tasks, awaited at shutdown.
    pub room_tasks: Mutex<JoinSet<()>>,
    /// Flips on shutdown.
    pub shutdown: watch::Receiver<bool>,
    /// The participant flow.
    pub flow: crate::participants::FlowConfig,
    /// Serialises lobby pairing.
    pub lobby: tokio::sync::Mutex<()>,
    /// Failed admin logins.
    pub login_limiter: Mutex<crate::admin::LoginLimiter>,
    /// The study a bare `/join` enters (the demo study), if any.
    pub demo_study: Mutex<Option<i64>>,
}

/// Seconds since the Unix epoch (wall clock: deadlines of sessions, slots, the lobby).
pub fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// A JSON error answer: `{"error": msg}` with `status`.
pub fn json_error(status: axum::http::StatusCode, msg: impl Into<String>) -> axum::response::Response {
    use axum::response::IntoResponse;
    (status, axum::Json(serde_json::json!({ "error": msg.into() }))).into_response()
}

/// A database failure as a 500 answer.
pub fn db_error(e: sqlx::Error) -> axum::response::Response {
    json_error(axum::http::StatusCode::INTERNAL_SERVER_ERROR, format!("database: {e}"))
}

/// A fresh random token (128 bits, hex).
pub fn new_token() -> String {
    hex::encode(rand::random::<[u8; 16]>())
}

/// SHA-256 of a token (what the database keeps).
pub fn token_hash(token: &str) -> String {
    hex::encode(sha2::Sha256::digest(token.as_bytes()))
}

/// A room as opened: its id and the tokens of its seats.
#[derive(Clone, Debug, serde::Serialize)]
pub struct OpenedRoom {
    pub room_id: i64,
    pub kind: String,
    pub seats: Vec<OpenedSeat>,
    pub spectator_token: String,
    pub ws_path: &'static str,
}

/// A seat of an opened room.
#[derive(Clone, Debug, serde::Serialize)]
pub struct OpenedSeat {
    pub herder: u32,
    pub kind: &'static str,
    pub token: Option<String>,
    pub policy: Option<String>,
}

impl App {
    /// Opens a room: logs it, starts its task, hands out its tokens.
    pub fn open_room(&self, spec: RoomSpec) -> OpenedRoom {
        let id = self.next_room_id.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let mut seats = Vec::new();
        let mut rows = Vec::new();
        let mut tokens = self.tokens.lock().unwrap();
        for (i, s) in spec.seats.iter().enumerate() {
            match s {
                room::SeatKind::Human => {
                    let t = new_token();
                    rows.push((i as u32, "human".to_string(), Some(token_hash(&t)), None));
                    tokens.insert(t.clone(), TokenEntry { room_id: id, herder: Some(i as u32), connected: false });
                    seats.push(OpenedSeat { herder: i as u32, kind: "human", token: Some(t), policy: None });
                }
                room::SeatKind::Artificial { policy } => {
                    rows.push((i as u32, "artificial".to_string(), None, Some(policy.name())));
                    seats.push(OpenedSeat { herder: i as u32, kind: "artificial", token: None, policy: Some(policy.name()) });
                }
            }
        }
        let spectator = new_token();
        tokens.insert(spectator.clone(), TokenEntry { room_id: id, herder: None, connected: false });
        drop(tokens);
        self.store.send(StoreCmd::Room {
            id,
            kind: spec.kind.clone(),
            study_id: spec.study_id,
            spec: serde_json::to_value(&spec).unwrap_or_default(),
            seats: rows,
            at: now_iso(),
        });
        let kind = spec.kind.clone();
        let (handle, task) = room::spawn(id, spec, self.room_env.clone());
        self.rooms.lock().unwrap().insert(id, handle);
        self.room_tasks.lock().unwrap().spawn(async move {
            let _ = task.await;
        });
        OpenedRoom { room_id: id, kind, seats, spectator_token: spectator, ws_path: "/ws" }
    }
}

/// The demo study's id, creating it from `studies/demo.toml` on first start.
async fn ensure_demo_study(pool: &sqlx::SqlitePool) -> anyhow::Result<i64> {
    let existing: Option<(i64,)> = sqlx::query_as("SELECT id FROM studies WHERE source = 'demo.toml' ORDER BY id LIMIT 1").fetch_optional(pool).await?;
    if let Some((id,)) = existing {
        return Ok(id);
    }
    let (name, text) = crate::studies::SHIPPED[0];
    let study = crate::studies::StudyFile::parse(name, text).map_err(anyhow::Error::msg)?;
    let r = sqlx::query("INSERT INTO studies (name, source, file, seed, created_at) VALUES (?, ?, ?, ?, ?)")
        .bind(&study.name)
        .bind(name)
        .bind(text)
        .bind(study.seed as i64)
        .bind(now_iso())
        .execute(pool)
        .await?;
    Ok(r.last_insert_rowid())
}

/// The rooms' runtime; shut down without blocking however `serve` ends (a runtime may
/// not be dropped normally inside another one).
struct RoomRuntime(Option<tokio::runtime::Runtime>);

impl RoomRuntime {
    fn handle(&self) -> tokio::runtime::Handle {
        self.0.as_ref().expect("room runtime").handle().clone()
    }
}

impl Drop for RoomRuntime {
    fn drop(&mut self) {
        if let Some(rt) = self.0.take() {
            rt.shutdown_background();
        }
    }
}

/// Runs the server on `listener` until `shutdown` resolves.
pub async fn serve(listener: TcpListener, config: ServeConfig, shutdown: impl Future<Output = ()> + Send + 'static) -> anyhow::Result<()> {
    let pool = store::open(&config.db).await.with_context(|| format!("cannot open database {}", config.db.display()))?;
    let interrupted = store::recover(&pool).await?;
    if !interrupted.is_empty() {
        tracing::warn!("marked {} trial(s) left running by an earlier crash as interrupted: {interrupted:?}", interrupted.len());
    }
    let metrics = Arc::new(Metrics::new());
    let (store, writer) = store::start_writer(pool.clone(), metrics.clone(), config.batch_interval);
    let (stop_tx, stop_rx) = watch::channel(false);
    let clock = crate::clock::Clock::start();
    let room_runtime = RoomRuntime(Some(
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("corral-room")
            .on_thread_start(crate::clock::raise_priority)
            .enable_time()
            .build()
            .context("cannot start the room runtime")?,
    ));
    let room_env = RoomEnv {
        store: store.clone(),
        metrics: metrics.clone(),
        next_trial_id: Arc::new(AtomicI64::new(store::next_id(&pool, "trials").await?)),
        shutdown: stop_rx.clone(),
        clock: clock.clone(),
        runtime: room_runtime.handle(),
    };
    let app = Arc::new(App {
        next_room_id: AtomicI64::new(store::next_id(&pool, "rooms").await?),
        config: config.clone(),
        store: store.clone(),
        pool,
        metrics,
        rooms: Mutex::new(HashMap::new()),
        tokens: Mutex::new(HashMap::new()),
        room_env,
        demo_token: Mutex::new(None),
        room_tasks: Mutex::new(JoinSet::new()),
        shutdown: stop_rx,
        flow: config.flow.clone(),
        lobby: tokio::sync::Mutex::new(()),
        login_limiter: Mutex::new(Default::default()),
        demo_study: Mutex::new(None),
    });
    if config.demo_study {
        *app.demo_study.lock().unwrap() = Some(ensure_demo_study(&app.pool).await?);
    }
    if config.demo_room {
        let spec = crate::api::demo_spec(config.grace_s);
        let opened = app.open_room(spec);
        *app.demo_token.lock().unwrap() = Some(opened.spectator_token);
    }
    let router = crate::api::router(app.clone());
    tracing::info!("listening on http://{}", listener.local_addr()?);
    // Snapshots are small and latency-bound: no Nagle delay on any connection.
    let listener = axum::serve::ListenerExt::tap_io(listener, |tcp: &mut tokio::net::TcpStream| {
        let _ = tcp.set_nodelay(true);
    });
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            shutdown.await;
            let _ = stop_tx.send(true);
        })
        .await?;
    // Rooms interrupt their trials and log it; then everything queued is committed.
    let mut tasks = std::mem::take(&mut *app.room_tasks.lock().unwrap());
    let _ = tokio::time::timeout(Duration::from_secs(5), async { while tasks.join_next().await.is_some() {} }).await;
    store.flush().await;
    clock.stop();
    drop(room_runtime);
    drop(store);
    drop(app);
    let _ = tokio::time::timeout(Duration::from_secs(5), writer).await;
    Ok(())
}
