//! One WebSocket connection: `Hello` and token check, then inputs in, room messages out,
//! clock probes, and the defences against bad clients (malformed or oversized frames,
//! floods, wrong tokens). Nothing a client sends can panic or stall its room: inputs go
//! through a bounded queue with `try_send`.
//!
//! Sessions: a connection the server hears nothing from (no pong, no input) for
//! `pong_timeout_s` is closed, which releases its seat and pauses the room like any
//! disconnect; a newer connection with a seat's token takes the seat over from one that
//! has been silent for `stale_after_s` (a live one keeps it: `token_in_use`, `retry`).
//!
//! The connection is generic over its socket (anything that is a `Sink` and a `Stream`
//! of [`Message`]s, as in axum's testing-websockets example): the route hands it axum's
//! [`axum::extract::ws::WebSocket`], the unit tests below a pair of channels.

use crate::db::store::{StoreCmd, now_iso};
use crate::http::state::{App, SeatHolder};
use crate::runtime::room::RoomCmd;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes};
use corral_protocol::{self as proto, ClientMsg, ErrorCode, ServerMsg};
use futures_util::{Sink, SinkExt, Stream, StreamExt};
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

fn unix_ms() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64() * 1e3).unwrap_or(0.0)
}

fn error(code: ErrorCode, message: impl Into<String>, fatal: bool) -> Message {
    Message::Text(ServerMsg::Error { code, message: message.into(), fatal, retry: false }.encode().into())
}

/// Sends a close frame and finishes the closing handshake: what the peer still sends
/// is read and dropped (up to 1 s), so the close frame is not lost to a TCP reset.
async fn close<S: Socket<E>, E>(socket: &mut S, code: u16, reason: &'static str) {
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
        while let Some(Ok(m)) = socket.next().await {
            if matches!(m, Message::Close(_)) {
                break;
            }
        }
    })
    .await;
}

/// Sends one message; a client that has not taken it within 5 s (it reads nothing, its
/// buffers are full) is dropped rather than holding the connection's task.
async fn send<S: Socket<E>, E>(socket: &mut S, m: Message) -> bool {
    matches!(tokio::time::timeout(Duration::from_secs(5), socket.send(m)).await, Ok(Ok(())))
}

/// Counts messages per one-second window: over the limit they are dropped (throttled);
/// a second window over the limit in a row, or twice the limit in one, closes. Windows
/// run on tokio's clock (the monotonic clock, which tests may pause).
struct RateLimit {
    window: tokio::time::Instant,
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
        Self { window: tokio::time::Instant::now(), count: 0, over_last_window: false, warned: false }
    }
    fn hit(&mut self) -> Rate {
        let now = tokio::time::Instant::now();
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

/// What a connection runs on: a sink of the frames it sends and a stream of those it
/// reads (axum's `WebSocket`, or channels in tests). `E` is the stream's error type; a
/// read error ends the connection like a close.
pub trait Socket<E>: Sink<Message> + Stream<Item = Result<Message, E>> + Unpin {}

impl<T, E> Socket<E> for T where T: Sink<Message> + Stream<Item = Result<Message, E>> + Unpin {}

/// A room's pre-encoded broadcast frame as a message: a JSON text (it starts with `{`,
/// from [`ServerMsg::encode`]) or a binary snapshot ([`proto::snapshot`]). The bytes are
/// shared, not copied (a clone is a reference count); the check that a text is UTF-8 only
/// reads it. It cannot fail for what rooms send; were it to, the text is sent repaired
/// rather than not at all.
fn broadcast_frame(bytes: bytes::Bytes) -> Message {
    if bytes.first() != Some(&b'{') {
        return Message::Binary(bytes);
    }
    match Utf8Bytes::try_from(bytes.clone()) {
        Ok(text) => Message::Text(text),
        Err(e) => {
            tracing::error!("a room broadcast frame is not UTF-8: {e}");
            Message::Text(String::from_utf8_lossy(&bytes).into_owned().into())
        }
    }
}

/// Serves one WebSocket until it closes.
pub async fn connection<S: Socket<E>, E>(mut socket: S, app: Arc<App>) {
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

async fn read_frame<S: Socket<E>, E>(socket: &mut S, app: &App, rate: &mut RateLimit, msg: Option<Result<Message, E>>) -> Frame {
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

async fn authenticate<S: Socket<E>, E>(socket: &mut S, app: &Arc<App>, rate: &mut RateLimit) -> Option<Seat> {
    let deadline = tokio::time::sleep(Duration::from_secs(10));
    tokio::pin!(deadline);
    loop {
        let msg = tokio::select! {
            m = socket.next() => m,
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

async fn run_seat<S: Socket<E>, E>(socket: &mut S, app: &Arc<App>, seat: &Seat, rate: &mut RateLimit) {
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
        if !send(socket, broadcast_frame(m)).await {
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
    // A participant's seat that is heard from keeps their place (`participants.last_seen`),
    // refreshed a few times per --participant-timeout (at most every 30 s).
    let presence = (room.spec.purpose == "study" || room.spec.purpose == "demo-flow").then(|| {
        let every = (app.config.limits.participant_timeout_s * 1e3 / 4.0).clamp(500.0, 30_000.0) as u64;
        (every, seat.herder)
    });
    let mut presence_at = 0u64;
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
                    if !send(socket, broadcast_frame(bytes)).await { return }
                }
                close(socket, 1000, "room finished").await;
                return;
            },
            m = out.recv() => match m {
                Ok(bytes) => if !send(socket, broadcast_frame(bytes)).await { return },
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
                if let Some((every, Some(herder))) = presence {
                    let now = mono_ms();
                    if now.saturating_sub(presence_at) >= every {
                        presence_at = now;
                        let (pool, room_id) = (app.pool.clone(), seat.room_id);
                        tokio::spawn(async move {
                            if let Err(e) = crate::db::participants::seen_on_seat(&pool, room_id, herder, unix_ms() / 1e3).await {
                                tracing::warn!("room {room_id} seat {herder}: presence not recorded: {e}");
                            }
                        });
                    }
                }
                let msg = ServerMsg::Ping { server_time_ms: unix_ms(), last_rtt_ms: last_rtt };
                if !send(socket, Message::Text(msg.encode().into())).await { return }
            },
            _ = shutdown.changed() => {
                close(socket, 1001, "server shutting down").await;
                return;
            },
            m = socket.next() => {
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
                            } else if room.cmds.try_send(RoomCmd::Input { herder, conn: seat.conn, seq, keys, yaw, at: Instant::now() }).is_err() {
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
                    Ok(ClientMsg::Visibility { hidden }) => {
                        // A spectator's tab is nobody's business.
                        if let Some(herder) = seat.herder
                            && room.cmds.try_send(RoomCmd::Visibility { herder, conn: seat.conn, hidden }).is_err()
                        {
                            app.metrics.client_errors.inc();
                        }
                    }
                    Ok(ClientMsg::Attention { trial_index, report }) => {
                        let checked = match seat.herder {
                            None => Err("spectators have no attention to report".to_string()),
                            Some(herder) => match crate::core::attention::check(&report) {
                                Err(e) => Err(e),
                                Ok(()) => {
                                    let (tx, rx) = oneshot::channel();
                                    let cmd = RoomCmd::Attention { herder, conn: seat.conn, trial_index, report: Box::new(report), reply: tx };
                                    if room.cmds.try_send(cmd).is_err() {
                                        Err("the room is busy; send it again".to_string())
                                    } else {
                                        // The room answers within a tick.
                                        match tokio::time::timeout(Duration::from_secs(1), rx).await {
                                            Ok(Ok(r)) => r,
                                            _ => Err("the room did not answer".to_string()),
                                        }
                                    }
                                }
                            },
                        };
                        if let Err(e) = checked {
                            app.metrics.client_errors.inc();
                            let _ = send(socket, error(ErrorCode::Malformed, format!("attention report refused: {e}"), false)).await;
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

/// The connection over channels (as in axum's testing-websockets example), against a real
/// [`App`]: a SQLite file, the store writer, the 50 Hz clock and real room tasks.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::metrics::Metrics;
    use crate::core::rooms::{Caller, RoomRequest, resolve};
    use crate::db::store::{self, IdAllocator, IdTable};
    use crate::http::state::{App, ServeConfig};
    use crate::runtime::clock::Clock;
    use crate::runtime::room::RoomEnv;
    use std::convert::Infallible;
    use std::pin::Pin;
    use std::task::{Context, Poll};
    use tokio::sync::{mpsc, watch};

    const LIMIT: u32 = proto::MAX_CLIENT_MESSAGES_PER_S;

    /// The server's end of a connection: frames it sends go to the test, frames the
    /// test sends come out of the stream; the test dropping its sender is the peer going.
    struct Pipe {
        out: mpsc::UnboundedSender<Message>,
        inc: mpsc::UnboundedReceiver<Message>,
    }

    impl Sink<Message> for Pipe {
        type Error = mpsc::error::SendError<Message>;
        fn poll_ready(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
        fn start_send(self: Pin<&mut Self>, m: Message) -> Result<(), Self::Error> {
            self.out.send(m)
        }
        fn poll_flush(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
        fn poll_close(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
    }

    impl Stream for Pipe {
        type Item = Result<Message, Infallible>;
        fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
            self.inc.poll_recv(cx).map(|m| m.map(Ok))
        }
    }

    /// An [`App`] as `serve` wires it (rooms tick on the test's runtime).
    struct Harness {
        app: Arc<App>,
        /// Held: dropping it would read as the server shutting down.
        _stop: watch::Sender<bool>,
        _dir: tempfile::TempDir,
    }

    impl Drop for Harness {
        fn drop(&mut self) {
            self.app.room_env.clock.stop();
        }
    }

    async fn harness() -> Harness {
        let dir = tempfile::tempdir().unwrap();
        let config = ServeConfig { db: dir.path().join("corral.db"), ..ServeConfig::default() };
        let pool = store::open(&config.db).await.unwrap();
        let metrics = Arc::new(Metrics::new());
        let (store, _writer) = store::start_writer(pool.clone(), metrics.clone(), config.batch_interval);
        let (stop, shutdown) = watch::channel(false);
        let room_env = RoomEnv {
            store: store.clone(),
            metrics: metrics.clone(),
            trial_ids: IdAllocator::new(pool.clone(), IdTable::Trials, 1000).await.unwrap(),
            shutdown: shutdown.clone(),
            clock: Clock::start(),
            runtime: tokio::runtime::Handle::current(),
        };
        let app = App::new(config, pool, room_env).await.unwrap();
        Harness { app, _stop: stop, _dir: dir }
    }

    /// Opens a solo room (one human seat, no countdown); returns its seat token.
    fn solo_room(app: &App) -> String {
        let req = RoomRequest { kind: "solo".into(), countdown_s: Some(0.0), ..Default::default() };
        let spec = resolve(req, app.room_defaults(), Caller::Trusted).unwrap();
        let opened = app.open_room(spec).unwrap();
        opened.seats[0].token.clone().unwrap()
    }

    /// The token table as (hash, room, herder, connected, held, viewers), sorted.
    fn tokens(app: &App) -> Vec<(String, i64, Option<u32>, bool, bool, u32)> {
        let mut v: Vec<_> = app
            .tokens
            .lock()
            .unwrap()
            .iter()
            .map(|(k, e)| (k.clone(), e.room_id, e.herder, e.connected, e.holder.is_some(), e.viewers))
            .collect();
        v.sort();
        v
    }

    /// The test's end of a connection.
    struct Client {
        tx: mpsc::UnboundedSender<Message>,
        rx: mpsc::UnboundedReceiver<Message>,
        task: tokio::task::JoinHandle<()>,
    }

    fn connect(app: &Arc<App>) -> Client {
        let (tx, inc) = mpsc::unbounded_channel();
        let (out, rx) = mpsc::unbounded_channel();
        let task = tokio::spawn(connection(Pipe { out, inc }, app.clone()));
        Client { tx, rx, task }
    }

    fn is_broadcast(m: &ServerMsg) -> bool {
        matches!(
            m,
            ServerMsg::Snapshot { .. }
                | ServerMsg::PhaseChanged { .. }
                | ServerMsg::TrialStart { .. }
                | ServerMsg::TrialEnd { .. }
                | ServerMsg::Ping { .. }
        )
    }

    impl Client {
        fn send(&self, m: Message) {
            self.tx.send(m).expect("the connection still reads");
        }
        fn say(&self, m: &ClientMsg) {
            self.send(Message::Text(m.encode().into()));
        }
        fn hello(&self, token: &str) {
            self.say(&ClientMsg::Hello { version: proto::PROTOCOL_VERSION.into(), token: token.into() });
        }
        fn ping_frame(&self) {
            self.send(Message::Ping(bytes::Bytes::from_static(b"p")));
        }
        fn pong_msg(&self) {
            self.say(&ClientMsg::Pong { server_time_ms: 0.0, client_time_ms: 0.0 });
        }

        /// The next frame the server sent (None: it dropped its end).
        async fn frame(&mut self) -> Option<Message> {
            tokio::time::timeout(Duration::from_secs(30), self.rx.recv()).await.expect("the server said nothing for 30 s")
        }

        /// The next frame, which must be a server message.
        async fn msg(&mut self) -> ServerMsg {
            match self.frame().await {
                Some(Message::Text(t)) => ServerMsg::decode(&t).unwrap(),
                Some(Message::Binary(b)) => ServerMsg::decode_binary(&b).unwrap(),
                other => panic!("expected a server message, got {other:?}"),
            }
        }

        /// The next message that is not a room broadcast or a clock probe.
        async fn reply(&mut self) -> ServerMsg {
            loop {
                let m = self.msg().await;
                if !is_broadcast(&m) {
                    return m;
                }
            }
        }

        /// The next reply, which must be an error: (code, fatal).
        async fn error(&mut self) -> (ErrorCode, bool) {
            match self.reply().await {
                ServerMsg::Error { code, fatal, .. } => (code, fatal),
                other => panic!("expected an error, got {other:?}"),
            }
        }

        /// The next frame must be a close with `code` and `reason`; answers it and waits
        /// for the connection to end, with nothing sent after the close.
        async fn closed(mut self, code: u16, reason: &str) {
            match self.frame().await {
                Some(Message::Close(Some(f))) => assert_eq!((f.code, f.reason.as_str()), (code, reason)),
                other => panic!("expected a close ({code} {reason}), got {other:?}"),
            }
            // The closing handshake (the server drains what it still reads until then).
            self.send(Message::Close(None));
            tokio::time::timeout(Duration::from_secs(5), &mut self.task).await.expect("the connection ends").unwrap();
            assert!(self.rx.recv().await.is_none(), "nothing after the close");
        }
    }

    /// No hello: `not_hello` (fatal) and a 1008 close, 10 s after the connection opened,
    /// whatever else came before.
    #[tokio::test]
    async fn no_hello_is_closed_at_the_deadline() {
        let h = harness().await;
        tokio::time::pause();
        let start = tokio::time::Instant::now();
        let mut c = connect(&h.app);
        tokio::time::sleep(Duration::from_secs(5)).await;
        // Something else first is refused and does not restart the deadline.
        c.pong_msg();
        assert_eq!(c.error().await, (ErrorCode::NotHello, false));
        // (Tokio's timers round up to the millisecond.)
        let answered = start.elapsed();
        assert!(answered < Duration::from_millis(5_100), "answered after {answered:?}");
        assert_eq!(c.error().await, (ErrorCode::NotHello, true));
        let waited = start.elapsed();
        assert!(waited >= Duration::from_secs(10) && waited < Duration::from_millis(10_100), "closed after {waited:?}");
        c.closed(proto::CLOSE_POLICY_VIOLATION, "no hello").await;
        assert_eq!(h.app.metrics.clients.get(), 0);
    }

    /// A wrong token: `unknown_token` (fatal, no retry) and a 1008 close; no seat, token
    /// entry or viewer count changes, and the seat still admits its own token.
    #[tokio::test]
    async fn a_wrong_token_is_refused_and_changes_nothing() {
        let h = harness().await;
        let token = solo_room(&h.app);
        let before = tokens(&h.app);
        let errors = h.app.metrics.client_errors.get();
        let mut c = connect(&h.app);
        c.hello("0123456789abcdef0123456789abcdef");
        match c.msg().await {
            ServerMsg::Error { code, fatal, retry, message } => {
                assert_eq!((code, fatal, retry), (ErrorCode::UnknownToken, true, false));
                assert_eq!(message, "unknown token");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        c.closed(proto::CLOSE_POLICY_VIOLATION, "token refused").await;
        assert_eq!(tokens(&h.app), before);
        assert_eq!(h.app.metrics.client_errors.get(), errors + 1);
        assert_eq!(h.app.metrics.clients.get(), 0);
        assert_eq!(h.app.demo_viewers.load(Ordering::SeqCst), 0);
        let room = h.app.rooms.lock().unwrap().values().next().unwrap().clone();
        assert_eq!(room.health.lock().unwrap().seats[0].joins, 0);

        let mut c = connect(&h.app);
        c.hello(&token);
        assert!(matches!(c.msg().await, ServerMsg::Welcome { herder: Some(0), resumed: false, next_seq: 1, .. }));
        assert_eq!(h.app.metrics.client_errors.get(), errors + 1);
    }

    /// Bad frames: broken JSON, unknown types and binary frames are refused (`malformed`,
    /// `unknown_type`; not fatal) and the connection lives on, before and after hello; a
    /// frame over the protocol's 4 KiB is `frame_too_large` (fatal) and a 1008 close.
    #[tokio::test]
    async fn bad_frames_are_refused_and_oversized_ones_close() {
        let h = harness().await;
        let token = solo_room(&h.app);
        let mut c = connect(&h.app);
        c.send(Message::Text("not json".into()));
        assert_eq!(c.error().await, (ErrorCode::Malformed, false));
        c.send(Message::Text(r#"{"type":"dance"}"#.into()));
        assert_eq!(c.error().await, (ErrorCode::UnknownType, false));
        c.send(Message::Binary(bytes::Bytes::from_static(b"\x01\x02\x03")));
        assert_eq!(c.error().await, (ErrorCode::Malformed, false));
        // Exactly the limit is not too large (only broken).
        c.send(Message::Text(" ".repeat(proto::MAX_CLIENT_FRAME_BYTES).into()));
        assert_eq!(c.error().await, (ErrorCode::Malformed, false));
        c.hello(&token);
        assert!(matches!(c.msg().await, ServerMsg::Welcome { herder: Some(0), .. }));

        c.send(Message::Text("{\"type\":\"input\"".into()));
        assert_eq!(c.error().await, (ErrorCode::Malformed, false));
        c.hello(&token);
        assert_eq!(c.error().await, (ErrorCode::NotHello, false));
        c.send(Message::Binary(vec![0; 16].into()));
        assert_eq!(c.error().await, (ErrorCode::Malformed, false));
        c.send(Message::Text("x".repeat(proto::MAX_CLIENT_FRAME_BYTES + 1).into()));
        assert_eq!(c.error().await, (ErrorCode::FrameTooLarge, true));
        c.closed(proto::CLOSE_POLICY_VIOLATION, "frame too large").await;
        // The seat is free again.
        let hash = crate::http::state::token_hash(&token);
        let entry = h.app.tokens.lock().unwrap()[&hash].clone();
        assert!(!entry.connected && entry.holder.is_none());
    }

    /// The message rate: up to the limit a second passes (every frame counts, pings
    /// too); over it, one `rate_limited` warning and the excess dropped; twice the limit
    /// in a second closes (`rate_limited`, fatal, 1008 "message flood").
    #[tokio::test]
    async fn a_flood_is_throttled_then_closed() {
        let h = harness().await;
        tokio::time::pause();
        let mut c = connect(&h.app);
        // A window at the limit: all read (the last one answered).
        for _ in 0..LIMIT - 1 {
            c.ping_frame();
        }
        c.pong_msg();
        assert_eq!(c.error().await, (ErrorCode::NotHello, false));
        tokio::time::advance(Duration::from_secs(1)).await;
        // The next window: at the limit still read; over it one warning, then dropped.
        for _ in 0..LIMIT - 1 {
            c.ping_frame();
        }
        c.pong_msg();
        assert_eq!(c.error().await, (ErrorCode::NotHello, false));
        c.ping_frame();
        assert_eq!(c.error().await, (ErrorCode::RateLimited, false));
        c.pong_msg(); // dropped: no answer
        for _ in 0..LIMIT - 2 {
            c.ping_frame();
        }
        // The frame after twice the limit closes.
        c.ping_frame();
        assert_eq!(c.error().await, (ErrorCode::RateLimited, true));
        c.closed(proto::CLOSE_POLICY_VIOLATION, "message flood").await;
    }

    /// A second window in a row over the limit closes at its first frame over it.
    #[tokio::test]
    async fn two_windows_over_the_limit_close() {
        let h = harness().await;
        tokio::time::pause();
        let mut c = connect(&h.app);
        for _ in 0..LIMIT {
            c.ping_frame();
        }
        c.pong_msg();
        assert_eq!(c.error().await, (ErrorCode::RateLimited, false));
        tokio::time::advance(Duration::from_secs(1)).await;
        for _ in 0..LIMIT - 1 {
            c.ping_frame();
        }
        c.pong_msg();
        assert_eq!(c.error().await, (ErrorCode::NotHello, false));
        c.ping_frame();
        assert_eq!(c.error().await, (ErrorCode::RateLimited, true));
        c.closed(proto::CLOSE_POLICY_VIOLATION, "message flood").await;
    }

    /// The normal path: hello, welcome, inputs applied one per tick and acknowledged in
    /// the snapshots, clock probes answered (the round trip comes back in the next ping
    /// and in the seat's health); the peer going away frees the seat.
    #[tokio::test]
    async fn hello_welcome_inputs_acked() {
        let h = harness().await;
        let token = solo_room(&h.app);
        let mut c = connect(&h.app);
        c.hello(&token);
        let room_id = match c.msg().await {
            ServerMsg::Welcome { herder: Some(0), resumed: false, next_seq: 1, version, room_id, .. } => {
                assert_eq!(version, proto::PROTOCOL_VERSION);
                room_id
            }
            other => panic!("expected a welcome, got {other:?}"),
        };
        let room = h.app.rooms.lock().unwrap()[&room_id].clone();
        for seq in 1..=5 {
            c.say(&ClientMsg::Input { seq, keys: 1, yaw: 0.5 });
        }
        let mut last_ack = 0;
        let mut pinged = None;
        let mut rtt = None;
        while last_ack < 5 || rtt.is_none() {
            match c.msg().await {
                ServerMsg::Snapshot { acks, .. } => {
                    assert!(acks[0] >= last_ack, "acks go up: {last_ack} then {}", acks[0]);
                    last_ack = acks[0];
                }
                ServerMsg::Ping { server_time_ms, last_rtt_ms } => {
                    if pinged.is_some() {
                        rtt = last_rtt_ms;
                    } else {
                        assert_eq!(last_rtt_ms, None);
                        pinged = Some(server_time_ms);
                        c.say(&ClientMsg::Pong { server_time_ms, client_time_ms: unix_ms() });
                    }
                }
                ServerMsg::Error { code, message, .. } => panic!("refused: {code:?} {message}"),
                _ => {}
            }
        }
        // Five applied; then, with nothing more sent, repeats stand in for a stall's worth.
        let presumed = crate::runtime::inputs::PRESUMED_TICKS_MAX;
        assert!((5..=5 + presumed).contains(&last_ack), "ack {last_ack}");
        assert!(rtt.is_some_and(|r| (0.0..60_000.0).contains(&r)));
        assert_eq!(room.health.lock().unwrap().seats[0].rtt_ms, rtt);
        assert_eq!(h.app.metrics.client_errors.get(), 0);
        let hash = crate::http::state::token_hash(&token);
        assert!(h.app.tokens.lock().unwrap()[&hash].connected);

        drop(c.tx);
        tokio::time::timeout(Duration::from_secs(5), c.task).await.expect("the connection ends").unwrap();
        let entry = h.app.tokens.lock().unwrap()[&hash].clone();
        assert!(!entry.connected && entry.holder.is_none());
        assert_eq!(h.app.metrics.clients.get(), 0);
    }
}
