//! The server process: `serve` wires the store, rooms, HTTP routes and WebSockets, and
//! shuts down gracefully (trials interrupted and logged, the writer flushed).

use crate::core::metrics::Metrics;
use crate::runtime::room::{self, RoomEnv, RoomHandle, RoomSpec};
use crate::db::store::{self, SeatRow, Store, StoreCmd, now_iso};
use anyhow::Context;
use sha2::Digest;
use std::collections::HashMap;
use std::future::Future;
use std::path::PathBuf;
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
    /// Without such a folder, serve the client embedded in the binary (`web.rs`).
    pub embedded_web: bool,
    /// Open an AA+AA demo room at start-up, watchable at `/demo`.
    pub demo_room: bool,
    /// Store writer batch interval (at most this much is lost in a crash).
    pub batch_interval: Duration,
    /// What participants entering by `/join` go through.
    pub flow: crate::http::participants::FlowConfig,
    /// Anyone may open rooms and read their health (`/api/rooms`: demos, bots, load
    /// runs). Off for a study deployment: then only admins can.
    pub open_rooms: bool,
    /// Make sure the demo study exists (`studies/demo.toml`) and send a bare `/join` to it.
    pub demo_study: bool,
    /// The anonymous room API may also take condition files (`conditions_csv`): a lab
    /// network, tests, the e2e run. Off: shipped condition files only.
    pub custom_rooms: bool,
    /// Bounds, caps and rate limits.
    pub limits: crate::core::limits::Limits,
    /// Where clients reach the server (`https://...` marks cookies `Secure`).
    pub public_url: Option<String>,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            db: PathBuf::from("corral.db"),
            grace_s: 30.0,
            web_dir: None,
            embedded_web: false,
            demo_room: false,
            batch_interval: Duration::from_millis(250),
            flow: crate::http::participants::FlowConfig::demo(),
            open_rooms: true,
            demo_study: false,
            custom_rooms: false,
            limits: crate::core::limits::Limits::default(),
            public_url: None,
        }
    }
}

/// The public token of the demo room's read-only view (what `/demo` prints); the room's
/// own spectator token stays with admins.
pub const DEMO_VIEW_TOKEN: &str = "demo";

/// What a token opens (kept by the SHA-256 of the token, never the token).
#[derive(Clone, Debug)]
pub struct TokenEntry {
    /// The room.
    pub room_id: i64,
    /// The herder slot, or None for a spectator token.
    pub herder: Option<u32>,
    /// A client holds this seat now.
    pub connected: bool,
    /// Which connection holds it, when it was last heard from, and how to close it (a
    /// newer connection may take over a stale one).
    pub holder: Option<crate::http::ws::SeatHolder>,
    /// Connections holding this spectator token now.
    pub viewers: u32,
}

/// Who opens a room: what it is capped by, and how its seat tokens are made.
#[derive(Clone, Debug)]
pub enum Opener {
    /// The anonymous room API (counted against `max_anonymous_rooms`).
    Anonymous,
    /// An admin or the server itself: random seat tokens, returned once.
    Trusted,
    /// The participant flow: seat `i` belongs to participant `owners[i]`, and its token is
    /// derived (see [`App::seat_token`]) so that the database need not keep it.
    Participants(Vec<i64>),
}

/// A room could not be opened: the server is at its room limit.
#[derive(Debug)]
pub struct Full(pub usize);

impl Full {
    /// 503 with `Retry-After`.
    pub fn response(&self) -> axum::response::Response {
        let mut r = json_error(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            format!("the server runs its limit of {} rooms; try again in a minute", self.0),
        );
        r.headers_mut().insert(axum::http::header::RETRY_AFTER, axum::http::HeaderValue::from_static("60"));
        r
    }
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
    /// Rooms by id (finished ones stay `finished_room_keep_s`, for their health).
    pub rooms: Mutex<HashMap<i64, RoomHandle>>,
    /// SHA-256 of a token -> its seat.
    pub tokens: Mutex<HashMap<String, TokenEntry>>,
    /// Rooms opened through the anonymous API.
    pub anonymous_rooms: Mutex<std::collections::HashSet<i64>>,
    /// Per-process key of derived tokens (participants' seats, spectators).
    pub token_key: [u8; 32],
    /// Anonymous rooms opened, per address.
    pub room_limiter: Mutex<crate::core::limits::Window<std::net::IpAddr>>,
    /// `/join` arrivals, per address.
    pub join_limiter: Mutex<crate::core::limits::Window<std::net::IpAddr>>,
    /// argon2 verifications at once.
    pub argon2: tokio::sync::Semaphore,
    /// The demo room, watchable through [`DEMO_VIEW_TOKEN`].
    pub demo_room: Mutex<Option<i64>>,
    /// Viewers of the public demo view now.
    pub demo_viewers: std::sync::atomic::AtomicU32,
    /// Room ids (from the file's shared allocator).
    pub room_ids: Arc<crate::db::store::IdAllocator>,
    /// Shared with rooms.
    pub room_env: RoomEnv,
    /// Room tasks, awaited at shutdown.
    pub room_tasks: Mutex<JoinSet<()>>,
    /// Flips on shutdown.
    pub shutdown: watch::Receiver<bool>,
    /// The participant flow.
    pub flow: crate::http::participants::FlowConfig,
    /// Serialises lobby pairing.
    pub lobby: tokio::sync::Mutex<()>,
    /// Failed admin logins.
    pub login_limiter: Mutex<crate::http::admin::LoginLimiter>,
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
    /// Opens a room for the server itself or an admin (see [`App::open_room_as`]).
    pub fn open_room(&self, spec: RoomSpec) -> Result<OpenedRoom, Full> {
        self.open_room_as(spec, Opener::Trusted)
    }

    /// A token derived from the process key: the same inputs give the same token for
    /// as long as the process runs (its rooms do not outlive it), so neither the
    /// database nor memory keeps it.
    fn derived_token(&self, what: &str, a: i64, b: i64) -> String {
        let mut h = sha2::Sha256::new();
        h.update(self.token_key);
        h.update(what.as_bytes());
        h.update(a.to_le_bytes());
        h.update(b.to_le_bytes());
        hex::encode(&h.finalize()[..16])
    }

    /// The seat token of participant `participant` in room `room`.
    pub fn seat_token(&self, participant: i64, room: i64) -> String {
        self.derived_token("seat", participant, room)
    }

    /// The spectator token of room `room` (for admins' live view).
    pub fn spectator_token(&self, room: i64) -> String {
        self.derived_token("spectator", room, 0)
    }

    /// The server-wide room defaults.
    pub fn room_defaults(&self) -> crate::http::routes::RoomDefaults {
        crate::http::routes::RoomDefaults { grace_s: self.config.grace_s, idle_s: self.config.limits.room_idle_s }
    }

    /// Anonymous rooms not yet finished.
    pub fn open_anonymous_rooms(&self) -> usize {
        let anon = self.anonymous_rooms.lock().unwrap();
        let rooms = self.rooms.lock().unwrap();
        anon.iter().filter(|id| rooms.get(id).is_some_and(|h| !h.health.lock().unwrap().finished)).count()
    }

    /// Opens a room: logs it, starts its task, hands out its tokens (only their hashes
    /// are kept). Refused when `max_rooms` rooms are running.
    pub fn open_room_as(&self, spec: RoomSpec, opener: Opener) -> Result<OpenedRoom, Full> {
        let mut rooms_guard = self.rooms.lock().unwrap();
        let running = rooms_guard.values().filter(|h| !h.health.lock().unwrap().finished).count();
        if running >= self.config.limits.max_rooms {
            return Err(Full(self.config.limits.max_rooms));
        }
        let Some(id) = self.room_ids.take() else {
            tracing::error!("no room id available: the database refuses writes");
            return Err(Full(running));
        };
        let mut seats = Vec::new();
        let mut rows = Vec::new();
        let mut tokens = self.tokens.lock().unwrap();
        let mut human_i = 0;
        for (i, s) in spec.seats.iter().enumerate() {
            match s {
                room::SeatKind::Human => {
                    let t = match &opener {
                        Opener::Participants(owners) => self.seat_token(owners.get(human_i).copied().unwrap_or(-1), id),
                        _ => new_token(),
                    };
                    let participant_id = match &opener {
                        Opener::Participants(owners) => owners.get(human_i).copied(),
                        _ => None,
                    };
                    human_i += 1;
                    rows.push(SeatRow {
                        herder: i as u32,
                        kind: "human".into(),
                        token_hash: Some(token_hash(&t)),
                        policy: None,
                        participant_id,
                    });
                    tokens.insert(
                        token_hash(&t),
                        TokenEntry { room_id: id, herder: Some(i as u32), connected: false, holder: None, viewers: 0 },
                    );
                    seats.push(OpenedSeat { herder: i as u32, kind: "human", token: Some(t), policy: None });
                }
                room::SeatKind::Artificial { policy } => {
                    rows.push(SeatRow {
                        herder: i as u32,
                        kind: "artificial".into(),
                        token_hash: None,
                        policy: Some(policy.name()),
                        participant_id: None,
                    });
                    seats.push(OpenedSeat { herder: i as u32, kind: "artificial", token: None, policy: Some(policy.name()) });
                }
            }
        }
        let spectator = self.spectator_token(id);
        tokens
            .insert(token_hash(&spectator), TokenEntry { room_id: id, herder: None, connected: false, holder: None, viewers: 0 });
        drop(tokens);
        self.store.send(StoreCmd::Room {
            id,
            kind: spec.kind.clone(),
            study_id: spec.study_id,
            purpose: spec.purpose.clone(),
            block: spec.block.clone(),
            spec: serde_json::to_value(&spec).unwrap_or_default(),
            seats: rows,
            at: now_iso(),
        });
        let kind = spec.kind.clone();
        let (handle, task) = room::spawn(id, spec, self.room_env.clone());
        rooms_guard.insert(id, handle);
        drop(rooms_guard);
        if matches!(opener, Opener::Anonymous) {
            self.anonymous_rooms.lock().unwrap().insert(id);
        }
        self.room_tasks.lock().unwrap().spawn(async move {
            let _ = task.await;
        });
        Ok(OpenedRoom { room_id: id, kind, seats, spectator_token: spectator, ws_path: "/ws" })
    }

    /// Forgets rooms finished more than `finished_room_keep_s` ago, with their tokens.
    fn prune(&self, finished_since: &mut HashMap<i64, std::time::Instant>) {
        let keep = Duration::from_secs_f64(self.config.limits.finished_room_keep_s.max(0.0));
        let now = std::time::Instant::now();
        let mut gone = Vec::new();
        {
            let rooms = self.rooms.lock().unwrap();
            for (id, h) in rooms.iter() {
                if h.health.lock().unwrap().finished {
                    let since = *finished_since.entry(*id).or_insert(now);
                    if now.duration_since(since) >= keep {
                        gone.push(*id);
                    }
                }
            }
        }
        if gone.is_empty() {
            return;
        }
        let mut rooms = self.rooms.lock().unwrap();
        for id in &gone {
            rooms.remove(id);
            finished_since.remove(id);
        }
        drop(rooms);
        self.tokens.lock().unwrap().retain(|_, e| !gone.contains(&e.room_id));
        self.anonymous_rooms.lock().unwrap().retain(|id| !gone.contains(id));
    }
}

/// The demo study's id, creating it from `studies/demo.toml` on first start.
async fn ensure_demo_study(pool: &sqlx::SqlitePool) -> anyhow::Result<i64> {
    let existing: Option<(i64,)> =
        sqlx::query_as("SELECT id FROM studies WHERE source = 'demo.toml' ORDER BY id LIMIT 1").fetch_optional(pool).await?;
    if let Some((id,)) = existing {
        return Ok(id);
    }
    let (name, text) = crate::core::studies::SHIPPED[0];
    let study = crate::core::studies::StudyFile::parse(name, text).map_err(anyhow::Error::msg)?;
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

/// Accepts connections until `shutdown` resolves, then stops the rooms (`stop`), asks
/// every connection to finish, and cuts what is left after the shutdown deadline.
///
/// Every connection is HTTP/1 with a header-read timeout: a client that opens a socket
/// and sends nothing, or half a request, is closed after `header_read_timeout_s`
/// (idle keep-alive connections too). Upgraded WebSockets leave this loop; they close
/// themselves when the rooms stop.
async fn accept_loop(
    listener: TcpListener,
    router: axum::Router,
    limits: &crate::core::limits::Limits,
    stop: watch::Sender<bool>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let header_timeout = Duration::from_secs_f64(limits.header_read_timeout_s.max(0.1));
    let deadline = Duration::from_secs_f64(limits.shutdown_deadline_s.max(0.0));
    let (bye_tx, bye_rx) = watch::channel(false);
    let mut conns = JoinSet::new();
    let per_address: crate::core::limits::ConnCounts = Default::default();
    tokio::pin!(shutdown);
    loop {
        let (tcp, addr) = tokio::select! {
            r = listener.accept() => match r {
                Ok(c) => c,
                Err(e) => {
                    // Out of file descriptors and the like: wait a moment, go on.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
            Some(_) = conns.join_next(), if !conns.is_empty() => continue,
        };
        // Snapshots are small and latency-bound: no Nagle delay on any connection.
        let _ = tcp.set_nodelay(true);
        let peer = crate::core::limits::Peer(addr);
        // At most so many connections from one address (a WebSocket keeps its count
        // for as long as it lives); more are closed at once.
        let Some(slot) = crate::core::limits::ConnSlot::take(&per_address, peer.key(), limits.connections_per_address) else {
            drop(tcp);
            continue;
        };
        let slot = Arc::new(slot);
        let svc = tower::ServiceExt::map_request(router.clone(), move |mut req: axum::http::Request<hyper::body::Incoming>| {
            req.extensions_mut().insert(peer);
            req.extensions_mut().insert(slot.clone());
            req.map(axum::body::Body::new)
        });
        let svc = hyper_util::service::TowerToHyperService::new(svc);
        let mut bye = bye_rx.clone();
        conns.spawn(async move {
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(header_timeout)
                .serve_connection(TokioIo::new(tcp), svc)
                .with_upgrades();
            tokio::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => return,
                _ = bye.changed() => conn.as_mut().graceful_shutdown(),
            }
            let _ = conn.await;
        });
    }
    drop(listener);
    // Rooms interrupt their trials now, whatever the clients do; sockets close.
    let _ = stop.send(true);
    let _ = bye_tx.send(true);
    let n = conns.len();
    if tokio::time::timeout(deadline, async { while conns.join_next().await.is_some() {} }).await.is_err() {
        tracing::warn!("{} of {n} connection(s) still open after the {deadline:?} shutdown deadline: closed", conns.len());
        conns.abort_all();
        while conns.join_next().await.is_some() {}
    }
}

/// Runs the server on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let pool = store::open(&config.db).await.with_context(|| format!("cannot open database {}", config.db.display()))?;
    let interrupted = store::recover(&pool).await?;
    if !interrupted.is_empty() {
        tracing::warn!("marked {} trial(s) left running by an earlier crash as interrupted: {interrupted:?}", interrupted.len());
    }
    let metrics = Arc::new(Metrics::new());
    let (store, writer) = store::start_writer(pool.clone(), metrics.clone(), config.batch_interval);
    let (stop_tx, stop_rx) = watch::channel(false);
    let clock = crate::runtime::clock::Clock::start();
    let room_runtime = RoomRuntime(Some(
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("corral-room")
            .on_thread_start(crate::runtime::clock::raise_priority)
            .enable_time()
            .build()
            .context("cannot start the room runtime")?,
    ));
    let room_env = RoomEnv {
        store: store.clone(),
        metrics: metrics.clone(),
        trial_ids: store::IdAllocator::new(pool.clone(), store::IdTable::Trials, 1000).await?,
        shutdown: stop_rx.clone(),
        clock: clock.clone(),
        runtime: room_runtime.handle(),
    };
    let app = Arc::new(App {
        room_ids: store::IdAllocator::new(pool.clone(), store::IdTable::Rooms, 1000).await?,
        config: config.clone(),
        store: store.clone(),
        pool,
        metrics,
        rooms: Mutex::new(HashMap::new()),
        tokens: Mutex::new(HashMap::new()),
        anonymous_rooms: Mutex::new(Default::default()),
        token_key: rand::random(),
        room_limiter: Mutex::new(crate::core::limits::Window::new(Duration::from_secs(60))),
        join_limiter: Mutex::new(crate::core::limits::Window::new(Duration::from_secs(60))),
        argon2: tokio::sync::Semaphore::new(crate::core::limits::ARGON2_CONCURRENCY),
        demo_room: Mutex::new(None),
        demo_viewers: Default::default(),
        room_env,
        room_tasks: Mutex::new(JoinSet::new()),
        shutdown: stop_rx,
        flow: config.flow.clone(),
        lobby: tokio::sync::Mutex::new(()),
        login_limiter: Mutex::new(Default::default()),
        demo_study: Mutex::new(None),
    });
    crate::http::admin::warm_up().await;
    let _ = tokio::task::spawn_blocking(crate::core::policies::preload_shipped).await;
    if config.demo_study {
        *app.demo_study.lock().unwrap() = Some(ensure_demo_study(&app.pool).await?);
    }
    if config.demo_room {
        let mut spec = crate::http::routes::demo_spec(app.room_defaults());
        spec.unwatched_end_s = None;
        let opened = app.open_room(spec).map_err(|f| anyhow::anyhow!("no room for the demo: limit {}", f.0))?;
        *app.demo_room.lock().unwrap() = Some(opened.room_id);
    }
    let router = crate::http::routes::router(app.clone());
    tracing::info!("listening on http://{}", listener.local_addr()?);
    // The janitor: finished rooms and their tokens are forgotten after a while.
    let janitor = {
        let app = app.clone();
        let mut stop = app.shutdown.clone();
        tokio::spawn(async move {
            let mut since = HashMap::new();
            let mut every = tokio::time::interval(Duration::from_secs(1));
            loop {
                tokio::select! {
                    _ = every.tick() => app.prune(&mut since),
                    _ = stop.changed() => return,
                }
            }
        })
    };
    accept_loop(listener, router, &config.limits, stop_tx, shutdown).await;
    janitor.abort();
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
