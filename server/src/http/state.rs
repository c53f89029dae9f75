//! The app state every handler shares: configuration, the room registry (open rooms,
//! seat tokens and the connections holding them, the demo room), limiters (the admin
//! login's among them), and the store. `cli::serve` builds it. The bottom of `http/`:
//! names no other file of it.

use crate::core::flow::FlowConfig;
use crate::core::metrics::Metrics;
use crate::core::rooms::{RoomSpec, SeatKind};
use crate::db::store::{SeatRow, Store, StoreCmd, now_iso};
use crate::runtime::room::{self, RoomEnv, RoomHandle};
use sha2::Digest;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{Notify, watch};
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
    /// Log the demo room's trials too (off: its room row only).
    pub log_demo: bool,
    /// Scheduled online backups (`--backup-dir`), if any.
    pub backup: Option<BackupSchedule>,
    /// Free disk under which the log and the admin page warn (`--min-free-disk`), bytes.
    pub min_free_disk_bytes: u64,
    /// Store writer batch interval (at most this much is lost in a crash).
    pub batch_interval: Duration,
    /// What participants entering by `/join` go through.
    pub flow: FlowConfig,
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

/// `corral serve --backup-dir DIR --backup-every 6h --backup-keep N`.
#[derive(Clone, Debug)]
pub struct BackupSchedule {
    /// Where the copies go.
    pub dir: PathBuf,
    /// How often (the first one this long after start-up).
    pub every: Duration,
    /// How many are kept (the oldest go first).
    pub keep: usize,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            db: PathBuf::from("corral.db"),
            grace_s: 30.0,
            web_dir: None,
            embedded_web: false,
            demo_room: false,
            log_demo: false,
            backup: None,
            min_free_disk_bytes: 1 << 30,
            batch_interval: Duration::from_millis(250),
            flow: FlowConfig::demo(),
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
    pub holder: Option<SeatHolder>,
    /// Connections holding this spectator token now.
    pub viewers: u32,
}

/// The connection that holds a seat, as its token entry keeps it (`ws.rs` makes and
/// reads it).
#[derive(Clone, Debug)]
pub struct SeatHolder {
    /// Its connection id (the room ignores inputs and leaves of any other).
    pub conn: u64,
    /// When it was last heard from (ms of the connection's monotonic clock, `ws::mono_ms`).
    pub last_heard: Arc<AtomicU64>,
    /// Wakes it to close when a newer connection takes the seat.
    pub kick: Arc<Notify>,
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
    pub pool: crate::db::Pool,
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
    pub flow: FlowConfig,
    /// Serialises lobby pairing.
    pub lobby: tokio::sync::Mutex<()>,
    /// Failed admin logins.
    pub login_limiter: Mutex<LoginLimiter>,
    /// The study a bare `/join` enters (the demo study), if any.
    pub demo_study: Mutex<Option<i64>>,
    /// Places for open WebSockets ([`crate::core::limits::MAX_WEBSOCKETS`]).
    pub websockets: Arc<tokio::sync::Semaphore>,
    /// The database's size and its disk's free space, as last sampled (`cli/serve.rs`).
    pub disk: Mutex<corral_protocol::http::ServerStatus>,
}

/// Failed logins allowed per (address, account name) in [`LOGIN_WINDOW`] (the default of
/// `Limits::login_failures_per_name`).
pub const LOGIN_FAILURES: usize = 5;
/// Window of the login rate limit.
pub const LOGIN_WINDOW: Duration = Duration::from_secs(300);

/// Login attempts in flight or failed, per (address, name) and per address. An attempt
/// is recorded when it is admitted, in the same step as the check (so concurrent
/// guesses cannot exceed the budget), and given back when it succeeds. The budget is
/// the caller's own address: a stranger elsewhere cannot lock an admin out.
pub struct LoginLimiter {
    per_name: crate::core::limits::Window<(std::net::IpAddr, String)>,
    per_address: crate::core::limits::Window<std::net::IpAddr>,
}

impl Default for LoginLimiter {
    fn default() -> Self {
        Self {
            per_name: crate::core::limits::Window::new(LOGIN_WINDOW),
            per_address: crate::core::limits::Window::new(LOGIN_WINDOW),
        }
    }
}

impl LoginLimiter {
    /// Admits an attempt (recording it) or says why not.
    pub fn admit(
        &mut self,
        addr: std::net::IpAddr,
        name: &str,
        limits: &crate::core::limits::Limits,
    ) -> Result<(), &'static str> {
        let key = (addr, name.to_string());
        if self.per_name.count(&key) >= limits.login_failures_per_name {
            return Err("too many failed logins for this name; wait five minutes");
        }
        if !self.per_address.try_take(&addr, limits.login_failures_per_address) {
            return Err("too many failed logins from this address; wait five minutes");
        }
        if !self.per_name.try_take(&key, limits.login_failures_per_name) {
            self.per_address.give_back(&addr);
            return Err("too many failed logins for this name; wait five minutes");
        }
        Ok(())
    }
    /// The admitted attempt succeeded: it does not count.
    pub fn succeeded(&mut self, addr: std::net::IpAddr, name: &str) {
        self.per_name.give_back(&(addr, name.to_string()));
        self.per_address.give_back(&addr);
    }
}

/// Seconds since the Unix epoch (wall clock: deadlines of sessions, slots, the lobby).
pub fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// A JSON error answer: `{"error": msg}` with `status`.
pub fn json_error(status: axum::http::StatusCode, msg: impl Into<String>) -> axum::response::Response {
    use axum::response::IntoResponse;
    (status, axum::Json(corral_protocol::http::ApiError::new(msg))).into_response()
}

/// A fresh random token (128 bits, hex).
pub fn new_token() -> String {
    hex::encode(rand::random::<[u8; 16]>())
}

/// SHA-256 of a token (what the database keeps).
pub fn token_hash(token: &str) -> String {
    hex::encode(sha2::Sha256::digest(token.as_bytes()))
}

/// A room as opened: its id and the tokens of its seats (what `POST /api/rooms` answers).
pub use corral_protocol::http::{OpenedRoom, OpenedSeat};

impl App {
    /// The state of a server on `pool`, its rooms running in `room_env` (whose
    /// `shutdown` they all watch); no room open yet.
    pub async fn new(config: ServeConfig, pool: crate::db::Pool, room_env: RoomEnv) -> crate::Result<Arc<Self>> {
        let disk = corral_protocol::http::ServerStatus {
            db_bytes: crate::db::disk::db_bytes(&config.db),
            disk_free_bytes: crate::db::disk::free_bytes(&config.db),
            db_growth_bytes_per_hour: None,
            min_free_disk_bytes: config.min_free_disk_bytes,
            disk_low: false,
        };
        Ok(Arc::new(App {
            room_ids: crate::db::store::IdAllocator::new(pool.clone(), crate::db::store::IdTable::Rooms, 1000).await?,
            flow: config.flow.clone(),
            config,
            store: room_env.store.clone(),
            pool,
            metrics: room_env.metrics.clone(),
            rooms: Mutex::new(HashMap::new()),
            tokens: Mutex::new(HashMap::new()),
            anonymous_rooms: Mutex::new(Default::default()),
            token_key: rand::random(),
            room_limiter: Mutex::new(crate::core::limits::Window::new(Duration::from_secs(60))),
            join_limiter: Mutex::new(crate::core::limits::Window::new(Duration::from_secs(60))),
            argon2: tokio::sync::Semaphore::new(crate::core::limits::ARGON2_CONCURRENCY),
            demo_room: Mutex::new(None),
            demo_viewers: Default::default(),
            shutdown: room_env.shutdown.clone(),
            room_env,
            room_tasks: Mutex::new(JoinSet::new()),
            lobby: tokio::sync::Mutex::new(()),
            login_limiter: Mutex::new(Default::default()),
            demo_study: Mutex::new(None),
            websockets: Arc::new(tokio::sync::Semaphore::new(crate::core::limits::MAX_WEBSOCKETS)),
            disk: Mutex::new(disk),
        }))
    }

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
    pub fn room_defaults(&self) -> crate::core::rooms::RoomDefaults {
        crate::core::rooms::RoomDefaults { grace_s: self.config.grace_s, idle_s: self.config.limits.room_idle_s }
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
                SeatKind::Human => {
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
                    seats.push(OpenedSeat {
                        herder: i as u32,
                        kind: corral_protocol::HerderKind::Human,
                        token: Some(t),
                        policy: None,
                    });
                }
                SeatKind::Artificial { policy } => {
                    rows.push(SeatRow {
                        herder: i as u32,
                        kind: "artificial".into(),
                        token_hash: None,
                        policy: Some(policy.name()),
                        participant_id: None,
                    });
                    seats.push(OpenedSeat {
                        herder: i as u32,
                        kind: corral_protocol::HerderKind::Artificial,
                        token: None,
                        policy: Some(policy.name()),
                    });
                }
            }
        }
        let spectator = self.spectator_token(id);
        tokens
            .insert(token_hash(&spectator), TokenEntry { room_id: id, herder: None, connected: false, holder: None, viewers: 0 });
        drop(tokens);
        let mut spec = spec;
        spec.participants = rows.iter().map(|r| r.participant_id).collect();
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
        Ok(OpenedRoom { room_id: id, kind, seats, spectator_token: spectator, ws_path: "/ws".into() })
    }

    /// Forgets rooms finished more than `finished_room_keep_s` ago, with their tokens.
    pub fn prune(&self, finished_since: &mut HashMap<i64, std::time::Instant>) {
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
