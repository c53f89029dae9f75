//! One WebSocket connection: `Hello` and token check, then inputs in, room messages out,
//! clock probes, and the defences against bad clients (malformed or oversized frames,
//! floods, wrong tokens). Nothing a client sends can panic or stall its room: inputs go
//! through a bounded queue with `try_send`.
//!
//! Sessions: a connection the server hears nothing from (no pong, no input) for
//! `pong_timeout_s` is closed, which releases its seat and pauses the room like any
//! disconnect; a newer connection with a seat's token takes the seat over from one that
//! has been silent for `stale_after_s` (a live one keeps it: `token_in_use`, `retry`).

use crate::http::state::App;
use crate::runtime::room::RoomCmd;
use crate::db::store::{StoreCmd, now_iso};
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use corral_protocol::{self as proto, ClientMsg, ErrorCode, ServerMsg};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::{Notify, broadcast, oneshot};

/// Close code for a connection whose seat a newer connection took over (the client does
/// not reconnect: another window or connection holds the seat now).
pub const CLOSE_REPLACED: u16 = 4001;

/// Close code for a connection silent past the pong deadline.
pub const CLOSE_SILENT: u16 = 4002;

/// Connection ids, unique for the process.
static NEXT_CONN: AtomicU64 = AtomicU64::new(1);

/// Milliseconds since the process's first call (a monotonic clock for `last_heard`).
fn mono_ms() -> u64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_millis() as u64
}

/// The connection that holds a seat, as its token entry keeps it.
#[derive(Clone, Debug)]
pub struct SeatHolder {
    /// Its connection id (the room ignores inputs and leaves of any other).
    pub conn: u64,
    /// When it was last heard from ([`mono_ms`]).
    pub last_heard: Arc<AtomicU64>,
    /// Wakes it to close when a newer connection takes the seat.
    pub kick: Arc<Notify>,
}

fn unix_ms() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64() * 1e3).unwrap_or(0.0)
}

fn error(code: ErrorCode, message: impl Into<String>, fatal: bool) -> Message {
    Message::Text(ServerMsg::Error { code, message: message.into(), fatal, retry: false }.encode().into())
}

/// Sends a close frame and finishes the closing handshake: what the peer still sends
/// is read and dropped (up to 1 s), so the close frame is not lost to a TCP reset.
async fn close(socket: &mut WebSocket, code: u16, reason: &'static str) {
    // Bounded: a client that reads nothing cannot hold the close (and its task) open.
    let sent = tokio::time::timeout(
        Duration::from_secs(1),
        socket.send(Message::Close(Some(CloseFrame { code, reason: Utf8Bytes::from_static(reason) }))),
    )
    .await;
    if !matches!(sent, Ok(Ok(()))) {
        return;
    }
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        while let Some(Ok(m)) = socket.recv().await {
            if matches!(m, Message::Close(_)) {
                break;
            }
        }
    })
    .await;
}

/// Sends one message; a client that has not taken it within 5 s (it reads nothing, its
/// buffers are full) is dropped rather than holding the connection's task.
async fn send(socket: &mut WebSocket, m: Message) -> bool {
    matches!(tokio::time::timeout(Duration::from_secs(5), socket.send(m)).await, Ok(Ok(())))
}

/// Counts messages per one-second window: over the limit they are dropped (throttled);
/// a second window over the limit in a row, or twice the limit in one, closes.
struct RateLimit {
    window: Instant,
    count: u32,
    over_last_window: bool,
    warned: bool,
}

enum Rate {
    Ok,
    Throttled { warn: bool },
    Close,
}

impl RateLimit {
    fn new() -> Self {
        Self { window: Instant::now(), count: 0, over_last_window: false, warned: false }
    }
    fn hit(&mut self) -> Rate {
        let now = Instant::now();
        if now.duration_since(self.window) >= Duration::from_secs(1) {
            self.over_last_window = self.count > proto::MAX_CLIENT_MESSAGES_PER_S;
            self.window = now;
            self.count = 0;
            self.warned = false;
        }
        self.count += 1;
        let limit = proto::MAX_CLIENT_MESSAGES_PER_S;
        if self.count <= limit {
            return Rate::Ok;
        }
        if self.over_last_window || self.count > 2 * limit {
            return Rate::Close;
        }
        let warn = !self.warned;
        self.warned = true;
        Rate::Throttled { warn }
    }
}

/// What the connection is, once authenticated.
struct Seat {
    room_id: i64,
    herder: Option<u32>,
    /// SHA-256 of the token (None: the public demo view).
    token_hash: Option<String>,
    /// This connection's id.
    conn: u64,
    /// When it was last heard from (shared with the token entry for seats).
    heard: Arc<AtomicU64>,
    /// Notified when a newer connection took the seat.
    kick: Arc<Notify>,
}

impl Seat {
    fn new(room_id: i64, herder: Option<u32>, token_hash: Option<String>) -> Self {
        Self {
            room_id,
            herder,
            token_hash,
            conn: NEXT_CONN.fetch_add(1, Ordering::Relaxed),
            heard: Arc::new(AtomicU64::new(mono_ms())),
            kick: Arc::new(Notify::new()),
        }
    }
}

/// Serves one WebSocket until it closes.
pub async fn connection(mut socket: WebSocket, app: Arc<App>) {
    app.metrics.clients.inc();
    let mut rate = RateLimit::new();
    let seat = authenticate(&mut socket, &app, &mut rate).await;
    if let Some(seat) = seat {
        run_seat(&mut socket, &app, &seat, &mut rate).await;
        if let Some(h) = app.rooms.lock().unwrap().get(&seat.room_id) {
            let _ = h.cmds.try_send(RoomCmd::Leave { herder: seat.herder, conn: seat.conn });
        }
        match &seat.token_hash {
            Some(hash) => {
                if let Some(t) = app.tokens.lock().unwrap().get_mut(hash) {
                    if seat.herder.is_some() {
                        // Unless a newer connection took the seat over.
                        if t.holder.as_ref().is_none_or(|h| h.conn == seat.conn) {
                            t.connected = false;
                            t.holder = None;
                        }
                    } else {
                        t.viewers = t.viewers.saturating_sub(1);
                    }
                }
            }
            None => {
                app.demo_viewers.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            }
        }
    }
    app.metrics.clients.dec();
}

/// Reads a text frame, applying the size and rate rules. `None` = closed.
enum Frame {
    Text(String),
    Skip,
    Closed,
}

async fn read_frame(socket: &mut WebSocket, app: &App, rate: &mut RateLimit, msg: Option<Result<Message, axum::Error>>) -> Frame {
    let Some(Ok(msg)) = msg else { return Frame::Closed };
    if matches!(msg, Message::Close(_)) {
        return Frame::Closed;
    }
    // Every frame a client sends counts against the rate limit: text, binary, ping, pong.
    match rate.hit() {
        Rate::Ok => {}
        Rate::Throttled { warn } => {
            app.metrics.client_errors.inc();
            if warn {
                let msg =
                    format!("more than {} messages per second: messages are being dropped", proto::MAX_CLIENT_MESSAGES_PER_S);
                let _ = send(socket, error(ErrorCode::RateLimited, msg, false)).await;
            }
            return Frame::Skip;
        }
        Rate::Close => {
            app.metrics.client_errors.inc();
            let _ = send(socket, error(ErrorCode::RateLimited, "message flood: closing the connection", true)).await;
            close(socket, proto::CLOSE_POLICY_VIOLATION, "message flood").await;
            return Frame::Closed;
        }
    }
    let len = match &msg {
        Message::Text(t) => t.len(),
        Message::Binary(b) => b.len(),
        _ => 0,
    };
    if len > proto::MAX_CLIENT_FRAME_BYTES {
        app.metrics.client_errors.inc();
        let msg = format!("frame of {len} bytes; the limit is {}", proto::MAX_CLIENT_FRAME_BYTES);
        let _ = send(socket, error(ErrorCode::FrameTooLarge, msg, true)).await;
        close(socket, proto::CLOSE_POLICY_VIOLATION, "frame too large").await;
        return Frame::Closed;
    }
    match msg {
        Message::Text(t) => Frame::Text(t.to_string()),
        Message::Binary(_) => {
            app.metrics.client_errors.inc();
            let _ =
                send(socket, error(ErrorCode::Malformed, "binary frames are not part of the protocol; send JSON text", false))
                    .await;
            Frame::Skip
        }
        _ => Frame::Skip,
    }
}

async fn authenticate(socket: &mut WebSocket, app: &Arc<App>, rate: &mut RateLimit) -> Option<Seat> {
    let deadline = tokio::time::sleep(Duration::from_secs(10));
    tokio::pin!(deadline);
    loop {
        let msg = tokio::select! {
            m = socket.recv() => m,
            _ = &mut deadline => {
                let _ = send(socket, error(ErrorCode::NotHello, "no hello within 10 s", true)).await;
                close(socket, proto::CLOSE_POLICY_VIOLATION, "no hello").await;
                return None;
            }
        };
        let text = match read_frame(socket, app, rate, msg).await {
            Frame::Text(t) => t,
            Frame::Skip => continue,
            Frame::Closed => return None,
        };
        let (version, token) = match ClientMsg::decode(&text) {
            Ok(ClientMsg::Hello { version, token }) => (version, token),
            Ok(_) => {
                app.metrics.client_errors.inc();
                let _ = send(socket, error(ErrorCode::NotHello, "the first message must be hello", false)).await;
                continue;
            }
            Err(e) => {
                app.metrics.client_errors.inc();
                let _ = send(socket, error(e.code(), e.to_string(), false)).await;
                continue;
            }
        };
        if !proto::compatible(&version) {
            app.metrics.client_errors.inc();
            let msg = format!(
                "client protocol {version}, server {}: reload the page to get the current client",
                proto::PROTOCOL_VERSION
            );
            let _ = send(socket, error(ErrorCode::VersionMismatch, msg, true)).await;
            close(socket, proto::CLOSE_POLICY_VIOLATION, "protocol version mismatch").await;
            return None;
        }
        // Whether a refusal may pass (the seat is held by a live connection).
        let mut retry = false;
        let finished = |room_id: i64| app.rooms.lock().unwrap().get(&room_id).is_none_or(|h| h.health.lock().unwrap().finished);
        let limits = &app.config.limits;
        let admitted: Result<Seat, (ErrorCode, String)> = if token == crate::http::state::DEMO_VIEW_TOKEN {
            // The public, read-only view of the demo room, capped in viewers.
            let demo = *app.demo_room.lock().unwrap();
            match demo {
                None => Err((ErrorCode::UnknownToken, "this server runs no demo room".to_string())),
                Some(room_id) if finished(room_id) => Err((ErrorCode::TokenInUse, "this room has finished".to_string())),
                Some(room_id) => {
                    let n = app.demo_viewers.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if n >= limits.demo_viewers {
                        app.demo_viewers.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
                        Err((
                            ErrorCode::TokenInUse,
                            format!("the demo room has {} viewers, its limit; try again later", limits.demo_viewers),
                        ))
                    } else {
                        Ok(Seat::new(room_id, None, None))
                    }
                }
            }
        } else {
            let hash = crate::http::state::token_hash(&token);
            let mut tokens = app.tokens.lock().unwrap();
            let stale_ms = (limits.stale_after_s * 1e3) as u64;
            match tokens.get_mut(&hash) {
                None => Err((ErrorCode::UnknownToken, "unknown token".to_string())),
                Some(entry) if finished(entry.room_id) => Err((ErrorCode::TokenInUse, "this room has finished".to_string())),
                Some(entry) if entry.herder.is_some() => {
                    let stale = entry
                        .holder
                        .as_ref()
                        .is_none_or(|h| mono_ms().saturating_sub(h.last_heard.load(Ordering::Relaxed)) > stale_ms);
                    if entry.connected && !stale {
                        retry = true;
                        Err((ErrorCode::TokenInUse, "this seat is already connected elsewhere".to_string()))
                    } else {
                        if entry.connected {
                            // The seat's connection has gone silent (a dead network, a
                            // page that stopped): this newer one takes the seat over.
                            if let Some(old) = &entry.holder {
                                old.kick.notify_one();
                            }
                            app.metrics.seats_replaced.inc();
                        }
                        entry.connected = true;
                        let seat = Seat::new(entry.room_id, entry.herder, Some(hash));
                        entry.holder =
                            Some(SeatHolder { conn: seat.conn, last_heard: seat.heard.clone(), kick: seat.kick.clone() });
                        Ok(seat)
                    }
                }
                Some(entry) => {
                    if entry.viewers >= limits.spectators_per_token {
                        Err((
                            ErrorCode::TokenInUse,
                            format!("this spectator token has {} connections, its limit", limits.spectators_per_token),
                        ))
                    } else {
                        entry.viewers += 1;
                        Ok(Seat::new(entry.room_id, None, Some(hash)))
                    }
                }
            }
        };
        match admitted {
            Ok(seat) => return Some(seat),
            Err((code, msg)) => {
                app.metrics.client_errors.inc();
                let refusal = ServerMsg::Error { code, message: msg, fatal: true, retry };
                let _ = send(socket, Message::Text(refusal.encode().into())).await;
                close(socket, proto::CLOSE_POLICY_VIOLATION, "token refused").await;
                return None;
            }
        }
    }
}

async fn run_seat(socket: &mut WebSocket, app: &Arc<App>, seat: &Seat, rate: &mut RateLimit) {
    let Some(room) = app.rooms.lock().unwrap().get(&seat.room_id).cloned() else { return };
    // Subscribe before joining so nothing between the welcome and the first read is lost.
    let mut out = room.out.subscribe();
    let (tx, rx) = oneshot::channel();
    if room.cmds.send(RoomCmd::Join { herder: seat.herder, conn: seat.conn, reply: tx }).await.is_err() {
        return;
    }
    let Ok(joined) = rx.await else { return };
    if !send(socket, Message::Text(joined.welcome.into())).await {
        return;
    }
    for m in joined.catch_up {
        if !send(socket, Message::Text(m)).await {
            return;
        }
    }
    let mut ping = tokio::time::interval(Duration::from_secs(1));
    let mut last_rtt: Option<f64> = None;
    let mut shutdown = app.shutdown.clone();
    let mut done = room.done.clone();
    let finished_already = *done.borrow_and_update();
    let silent_ms = (app.config.limits.pong_timeout_s * 1e3) as u64;
    seat.heard.store(mono_ms(), Ordering::Relaxed);
    loop {
        tokio::select! {
            // A newer connection took this seat over.
            _ = seat.kick.notified() => {
                let _ = tokio::time::timeout(
                    Duration::from_millis(200),
                    socket.send(Message::Close(Some(CloseFrame { code: CLOSE_REPLACED, reason: Utf8Bytes::from_static("replaced by a newer connection") }))),
                ).await;
                return;
            },
            // The room finished (the flag turned, or the room task is gone): what it said
            // last was broadcast before, so send what is queued and close.
            _ = async { if !finished_already { let _ = done.changed().await; } } => {
                while let Ok(bytes) = out.try_recv() {
                    if !send(socket, Message::Text(bytes)).await { return }
                }
                close(socket, 1000, "room finished").await;
                return;
            },
            m = out.recv() => match m {
                Ok(bytes) => if !send(socket, Message::Text(bytes)).await { return },
                // A slow client skips snapshots rather than slowing the room.
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => {
                    close(socket, 1000, "room closed").await;
                    return;
                }
            },
            _ = ping.tick() => {
                // Nothing heard (no pong to the last pings, no input): the client is dead
                // or deaf. Cut it without a closing handshake (it would not answer).
                if mono_ms().saturating_sub(seat.heard.load(Ordering::Relaxed)) > silent_ms {
                    app.metrics.silent_closed.inc();
                    let _ = tokio::time::timeout(
                        Duration::from_millis(200),
                        socket.send(Message::Close(Some(CloseFrame { code: CLOSE_SILENT, reason: Utf8Bytes::from_static("no pong within the deadline") }))),
                    ).await;
                    return;
                }
                let msg = ServerMsg::Ping { server_time_ms: unix_ms(), last_rtt_ms: last_rtt };
                if !send(socket, Message::Text(msg.encode().into())).await { return }
            },
            _ = shutdown.changed() => {
                close(socket, 1001, "server shutting down").await;
                return;
            },
            m = socket.recv() => {
                seat.heard.store(mono_ms(), Ordering::Relaxed);
                let text = match read_frame(socket, app, rate, m).await {
                    Frame::Text(t) => t,
                    Frame::Skip => continue,
                    Frame::Closed => return,
                };
                match ClientMsg::decode(&text) {
                    Ok(ClientMsg::Input { seq, keys, yaw }) => match seat.herder {
                        Some(herder) => {
                            if !yaw.is_finite() {
                                app.metrics.client_errors.inc();
                                let _ = send(socket, error(ErrorCode::Malformed, "yaw must be a finite number", false)).await;
                            } else if room.cmds.try_send(RoomCmd::Input { herder, conn: seat.conn, seq, keys, yaw }).is_err() {
                                app.metrics.client_errors.inc();
                            }
                        }
                        None => {
                            app.metrics.client_errors.inc();
                            let _ = send(socket, error(ErrorCode::NotASeat, "spectators cannot send input", false)).await;
                        }
                    },
                    Ok(ClientMsg::Pong { server_time_ms, client_time_ms }) => {
                        let now = unix_ms();
                        let rtt = now - server_time_ms;
                        if rtt.is_finite() && (0.0..60_000.0).contains(&rtt) && client_time_ms.is_finite() {
                            let offset = client_time_ms - (server_time_ms + rtt / 2.0);
                            last_rtt = Some(rtt);
                            if let Some(h) = seat.herder {
                                room.health.lock().unwrap().sample(h as usize, rtt, offset);
                            }
                            app.store.send(StoreCmd::ClientSample { room_id: seat.room_id, herder: seat.herder, rtt_ms: rtt, offset_ms: offset, at: now_iso() });
                        }
                    }
                    Ok(ClientMsg::Hello { .. }) => {
                        app.metrics.client_errors.inc();
                        let _ = send(socket, error(ErrorCode::NotHello, "already said hello", false)).await;
                    }
                    Err(e) => {
                        app.metrics.client_errors.inc();
                        let _ = send(socket, error(e.code(), e.to_string(), false)).await;
                    }
                }
            }
        }
    }
}
