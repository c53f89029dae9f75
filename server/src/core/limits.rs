//! Bounds on what a client may ask for, and the per-address rate limiters. Every limit
//! is listed, with its default, flag and what a client gets, in `docs/security.md`.

use std::collections::{HashMap, VecDeque};
use std::hash::Hash;
use std::net::{IpAddr, SocketAddr};
use std::time::{Duration, Instant};

/// Trials one room may run.
pub const MAX_TRIALS_PER_ROOM: usize = 1000;
/// Characters of a trial list (`1,4-6`).
pub const MAX_TRIAL_LIST_CHARS: usize = 4096;
/// Bytes of a condition file sent with a room request.
pub const MAX_CONDITIONS_CSV_BYTES: usize = 256 * 1024;
/// Trials (rows) of a condition file sent with a room request.
pub const MAX_CONDITION_ROWS: usize = 1000;
/// Cows (TAs) of one trial of a condition file sent with a room request (the shipped files
/// have at most 5).
pub const MAX_TARGETS_PER_TRIAL: usize = 64;
/// Characters of a room kind, condition name or policy list.
pub const MAX_NAME_CHARS: usize = 256;
/// Body of any request but the admin's.
pub const MAX_BODY_BYTES: usize = 64 * 1024;
/// Body of an admin request (study files, condition files).
pub const MAX_ADMIN_BODY_BYTES: usize = 2 * 1024 * 1024;
/// An ONNX model file (the shipped ones are a few hundred KiB).
pub const MAX_MODEL_BYTES: u64 = 64 * 1024 * 1024;
/// A model card.
pub const MAX_CARD_BYTES: u64 = 1024 * 1024;
/// Characters of an admin login name.
pub const MAX_ADMIN_NAME_CHARS: usize = 64;
/// Characters of an admin password.
pub const MAX_PASSWORD_CHARS: usize = 1024;
/// Transport limit of a WebSocket message and frame: four times the protocol's 4 KiB, so
/// that an oversized frame still gets the protocol's `frame_too_large` answer, and a
/// half-sent frame holds at most this much; beyond it the transport closes the
/// connection (1009) as soon as the frame's header names its length.
pub const MAX_WS_TRANSPORT_BYTES: usize = 4 * corral_protocol::MAX_CLIENT_FRAME_BYTES;
/// WebSockets open at once, server-wide (participants, spectators, demo viewers); one
/// more gets 429. With [`MAX_WS_TRANSPORT_BYTES`] and the 4 KiB read buffer this is the
/// budget of bytes that unfinished frames can hold: 4096 x 20 KiB = 80 MiB at the very
/// most, whatever the number of addresses.
pub const MAX_WEBSOCKETS: usize = 4096;
/// Concurrent argon2 verifications (each takes ~19 MiB and tens of ms of a core; on a
/// two-core machine two at once starved the rooms' threads: p99 lateness 25 ms).
pub const ARGON2_CONCURRENCY: usize = 1;

/// The tunable limits of `corral serve` (flags in `main.rs`).
#[derive(Clone, Debug)]
pub struct Limits {
    /// Rooms open at once, all kinds (participants' rooms included).
    pub max_rooms: usize,
    /// Rooms open at once through the anonymous `POST /api/rooms`.
    pub max_anonymous_rooms: usize,
    /// Anonymous rooms one address may open per minute.
    pub rooms_per_minute: u32,
    /// `/join` arrivals one address may make per minute.
    pub joins_per_minute: u32,
    /// Connections one spectator token may hold at once.
    pub spectators_per_token: u32,
    /// Viewers of the public demo view at once.
    pub demo_viewers: u32,
    /// A room nobody is connected to (a lobby nobody joins, an unwatched room) ends
    /// after this long, s.
    pub room_idle_s: f64,
    /// A finished room (its health, its tokens) is kept this long, s.
    pub finished_room_keep_s: f64,
    /// A client must send a request's headers within this long, s (idle keep-alive
    /// connections are closed after it too).
    pub header_read_timeout_s: f64,
    /// At shutdown, connections are given this long to finish, s; then they are cut.
    pub shutdown_deadline_s: f64,
    /// A participant who consented and has not been seen for this long no longer holds
    /// a place in their slot, s.
    pub participant_timeout_s: f64,
    /// Failed admin logins per (address, name) in the window.
    pub login_failures_per_name: usize,
    /// Failed admin logins per address, any name, in the window.
    pub login_failures_per_address: usize,
    /// Open connections (HTTP and WebSocket) from one address.
    pub connections_per_address: usize,
    /// A WebSocket the server has heard nothing from (no pong, no input) for this long
    /// is closed, s: a dead or deaf client releases its seat (the room pauses).
    pub pong_timeout_s: f64,
    /// A seat's connection silent for this long may be replaced by a newer connection
    /// with the same token, s (a live one keeps the seat: `token_in_use`, retry).
    pub stale_after_s: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_rooms: 500,
            max_anonymous_rooms: 20,
            rooms_per_minute: 10,
            joins_per_minute: 30,
            spectators_per_token: 8,
            demo_viewers: 64,
            room_idle_s: 300.0,
            finished_room_keep_s: 300.0,
            header_read_timeout_s: 10.0,
            shutdown_deadline_s: 10.0,
            participant_timeout_s: 1800.0,
            login_failures_per_name: 5,
            login_failures_per_address: 20,
            connections_per_address: 128,
            pong_timeout_s: 10.0,
            stale_after_s: 3.0,
        }
    }
}

/// Open connections per address.
pub type ConnCounts = std::sync::Arc<std::sync::Mutex<HashMap<IpAddr, usize>>>;

/// One connection's place in its address's count, given back when dropped (the HTTP
/// connection ends, or the WebSocket it became closes).
pub struct ConnSlot {
    counts: ConnCounts,
    key: IpAddr,
}

impl ConnSlot {
    /// A place for one more connection from `key`, if it has fewer than `limit`.
    pub fn take(counts: &ConnCounts, key: IpAddr, limit: usize) -> Option<Self> {
        let mut c = counts.lock().unwrap();
        let n = c.entry(key).or_insert(0);
        if *n >= limit {
            return None;
        }
        *n += 1;
        Some(Self { counts: counts.clone(), key })
    }
}

impl Drop for ConnSlot {
    fn drop(&mut self) {
        let mut c = self.counts.lock().unwrap();
        if let Some(n) = c.get_mut(&self.key) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                c.remove(&self.key);
            }
        }
    }
}

/// The address a request came from (set by the accept loop for every connection).
#[derive(Clone, Copy, Debug)]
pub struct Peer(pub SocketAddr);

impl Peer {
    /// The address key of the rate limits: the IP, with IPv6 grouped by /64 (one
    /// host's usual allocation).
    pub fn key(&self) -> IpAddr {
        match self.0.ip() {
            IpAddr::V6(v6) => {
                let s = v6.segments();
                IpAddr::V6(std::net::Ipv6Addr::new(s[0], s[1], s[2], s[3], 0, 0, 0, 0))
            }
            v4 => v4,
        }
    }
}

/// At most 64 characters of something a client sent, for an error message (the bound on
/// what a refusal echoes).
pub fn shown(s: &str) -> String {
    if s.chars().count() <= 64 { s.to_string() } else { format!("{}…", s.chars().take(64).collect::<String>()) }
}

/// A sliding-window counter per key: at most `limit` events in `window`. Checking and
/// recording are one step ([`Window::try_take`]), so concurrent callers cannot exceed it.
pub struct Window<K> {
    events: HashMap<K, VecDeque<Instant>>,
    window: Duration,
}

impl<K: Hash + Eq + Clone> Window<K> {
    /// An empty counter over `window`.
    pub fn new(window: Duration) -> Self {
        Self { events: HashMap::new(), window }
    }

    fn prune(&mut self, now: Instant) {
        // Bounded memory: forget keys whose events are all outside the window.
        if self.events.len() > 4096 {
            let w = self.window;
            self.events.retain(|_, v| v.back().is_some_and(|t| now.duration_since(*t) < w));
        }
    }

    /// Events of `key` inside the window.
    pub fn count(&mut self, key: &K) -> usize {
        let now = Instant::now();
        let w = self.window;
        match self.events.get_mut(key) {
            Some(v) => {
                while v.front().is_some_and(|t| now.duration_since(*t) >= w) {
                    v.pop_front();
                }
                v.len()
            }
            None => 0,
        }
    }

    /// Records an event of `key` if fewer than `limit` are inside the window; false
    /// (nothing recorded) otherwise.
    pub fn try_take(&mut self, key: &K, limit: usize) -> bool {
        let now = Instant::now();
        self.prune(now);
        if self.count(key) >= limit {
            return false;
        }
        self.events.entry(key.clone()).or_default().push_back(now);
        true
    }

    /// Takes back the latest event of `key` (an attempt that turned out fine).
    pub fn give_back(&mut self, key: &K) {
        if let Some(v) = self.events.get_mut(key) {
            v.pop_back();
        }
    }

    /// Seconds until `key` has room for one more event.
    pub fn retry_after_s(&mut self, key: &K) -> u64 {
        let now = Instant::now();
        self.events
            .get(key)
            .and_then(|v| v.front())
            .map_or(1, |t| (self.window.saturating_sub(now.duration_since(*t))).as_secs().max(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_counts_and_forgets() {
        let mut w = Window::new(Duration::from_millis(50));
        assert!(w.try_take(&1, 2));
        assert!(w.try_take(&1, 2));
        assert!(!w.try_take(&1, 2));
        assert!(w.try_take(&2, 2), "another key has its own budget");
        w.give_back(&1);
        assert!(w.try_take(&1, 2));
        std::thread::sleep(Duration::from_millis(60));
        assert!(w.try_take(&1, 2));
    }

    #[test]
    fn ipv6_addresses_share_their_64() {
        let a: SocketAddr = "[2001:db8:1:2:3:4:5:6]:1".parse().unwrap();
        let b: SocketAddr = "[2001:db8:1:2:ffff::1]:2".parse().unwrap();
        assert_eq!(Peer(a).key(), Peer(b).key());
        let c: SocketAddr = "10.0.0.1:5".parse().unwrap();
        assert_eq!(Peer(c).key(), "10.0.0.1".parse::<IpAddr>().unwrap());
    }
}
