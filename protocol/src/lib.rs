//! `corral-protocol`: every message that crosses a Corral WebSocket.
//!
//! # Layout
//! - [`ClientMsg`]: participant (or bot) -> server. The first must be [`ClientMsg::Hello`].
//! - [`ServerMsg`]: server -> client. Room-wide messages (snapshots, phases) are
//!   serialised once and the same bytes go to every client of the room.
//! - [`PROTOCOL_VERSION`]: `major.minor`; a client with another major version is refused.
//! - [`typescript`]: the TypeScript bindings, generated from these types (ts-rs) into
//!   `web-client/src/protocol/index.ts`; a test fails when that file is stale.
//! - [`http`]: the JSON of the HTTP API the web client reads and sends (participant view,
//!   room health, the admin's lists, the replay, refusals); its TypeScript is
//!   [`http::typescript`], in `web-client/src/protocol/http.ts`, checked the same way.
//!
//! - [`snapshot`]: the binary frame of [`ServerMsg::Snapshot`], sent 50 times a second.
//!
//! Wire format: JSON text frames, `{"type": "...", ...}`, snake_case, except the
//! snapshot, which goes as a binary frame ([`snapshot`]; 2.0 on). Positions in metres
//! on the plane (x, y), angles in radians (Unity yaw: from +y, clockwise), times in s
//! unless a field name says `_ms`.

use serde::{Deserialize, Serialize};
use ts_rs::TS;

pub mod http;
pub mod snapshot;

/// Version of this protocol, `major.minor`. Bump the major on any breaking change.
pub const PROTOCOL_VERSION: &str = "3.1";

/// The longest admin message to a room, characters.
pub const MAX_NOTICE_CHARS: usize = 280;

/// `Snapshot.leads_us` of a seat whose tick applied no new input.
pub const NO_LEAD: i32 = i32::MIN;

/// Largest text frame a client may send, bytes; larger closes the connection (1008).
pub const MAX_CLIENT_FRAME_BYTES: usize = 4096;

/// Client messages per second beyond which a connection is throttled, then closed.
pub const MAX_CLIENT_MESSAGES_PER_S: u32 = 200;

/// WebSocket close code for policy violations (oversized frame, flood, bad token).
pub const CLOSE_POLICY_VIOLATION: u16 = 1008;

/// Held movement keys, bit flags: W = 1, A = 2, S = 4, D = 8.
pub type Keys = u8;

/// Client -> server.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientMsg {
    /// First message: protocol version and the seat's (or spectator's) token.
    Hello {
        /// The client's [`PROTOCOL_VERSION`].
        version: String,
        /// The participant, bot or spectator token the room handed out.
        token: String,
    },
    /// The held keys and body yaw for one tick: the room queues a seat's inputs and
    /// applies exactly one per tick, in `seq` order (see `Snapshot::acks`).
    Input {
        /// Increasing per seat for the room's life (a new connection starts at
        /// `Welcome::next_seq`); echoed back in `Snapshot::acks` when applied.
        seq: u32,
        /// Held keys ([`Keys`]).
        keys: Keys,
        /// Body yaw, radians.
        yaw: f64,
    },
    /// Answer to [`ServerMsg::Ping`].
    Pong {
        /// The ping's `server_time_ms`, echoed.
        server_time_ms: f64,
        /// The client's clock when it answered, ms since the Unix epoch.
        client_time_ms: f64,
    },
    /// The page was hidden (another tab, a minimised window) or shown again: logged as a
    /// `tab_hidden` / `tab_visible` event, and with a block's `pause_when_hidden` a hidden
    /// seat pauses the room as an empty one does (2.1 on).
    Visibility {
        /// `document.visibilityState == "hidden"`.
        hidden: bool,
    },
    /// What the page saw of the participant's attention during trial `trial_index`, sent
    /// once after its `TrialEnd` (2.1 on); stored with the trial and seat.
    Attention {
        /// The trial it is about (the `TrialEnd` just received).
        trial_index: u32,
        /// The measures.
        report: AttentionReport,
    },
}

/// A participant's attention during one trial, as their page measured it from the trial's
/// first running frame to its end (a page reloaded mid-trial reports what it saw since:
/// `observed_s`). Durations in s unless a name says `_ms`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct AttentionReport {
    /// How long the page watched the trial run (pauses included), s.
    pub observed_s: f64,
    /// Time with the tab hidden, s.
    pub hidden_s: f64,
    /// Times the tab was hidden.
    pub hidden_count: u32,
    /// Time with the window not focused (another window, the address bar), s.
    pub blur_s: f64,
    /// Times the window lost focus.
    pub blur_count: u32,
    /// Times the pointer lock (mouse look) was lost while the trial ran.
    pub pointer_lock_lost: u32,
    /// The longest stretch without any key or mouse input, s.
    pub longest_idle_s: f64,
    /// Frames drawn.
    pub frames: u32,
    /// Median frame rate, frames/s.
    pub fps_median: f64,
    /// 5th percentile of the frame rate (its slowest 5 % of frames), frames/s.
    pub fps_p5: f64,
    /// The longest frame, ms.
    pub longest_frame_ms: f64,
    /// The keyboard layout the movement keys were read on (`qwerty`, `azerty`, ... or
    /// `unknown`).
    pub keyboard_layout: String,
}

/// How a herder slot is driven.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "lowercase")]
pub enum HerderKind {
    /// A participant (or a bot standing in for one).
    Human,
    /// An artificial herder run by the server.
    Artificial,
}

/// A room's phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for every human seat to connect.
    Lobby,
    /// Counting down to the start of a trial.
    Countdown,
    /// The trial runs.
    Running,
    /// A human seat is empty: nothing moves until it comes back or the grace window ends.
    Paused,
    /// Between trials.
    InterTrial,
    /// No more trials (done, or ended early: see `Finished::reason`).
    Finished,
}

/// The static description of the field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct FieldInfo {
    /// Half width: x in [-half_width, half_width], m.
    pub half_width: f64,
    /// Half depth: y in [-half_depth, half_depth], m.
    pub half_depth: f64,
    /// Containment zone radius (centred at the origin), m.
    pub cz_radius: f64,
    /// Simulation step, s (0.02).
    pub dt: f64,
    /// Human walking speed, m/s (for client-side prediction).
    pub human_speed: f64,
    /// Herder body radius (walls clamp herders this far inside), m.
    pub herder_radius: f64,
}

/// A herder in a snapshot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct HerderState {
    /// Position x, m.
    pub x: f64,
    /// Position y, m.
    pub y: f64,
    /// Heading (yaw), radians.
    pub heading: f64,
    /// Velocity x, m/s.
    pub vx: f64,
    /// Velocity y, m/s.
    pub vy: f64,
}

/// A target agent in a snapshot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct TargetState {
    /// Position x, m.
    pub x: f64,
    /// Position y, m.
    pub y: f64,
    /// Velocity x, m/s.
    pub vx: f64,
    /// Velocity y, m/s.
    pub vy: f64,
    /// Contained in the CZ.
    pub contained: bool,
}

/// One herder slot of a trial, as the clients are told at its start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct HerderSlot {
    /// Human or artificial.
    pub kind: HerderKind,
    /// The AA's policy (`sca`, `onnx:...`); absent for humans, and in study rooms (the
    /// AA is the participant's blinded condition).
    pub policy: Option<String>,
}

/// How a trial ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "lowercase")]
pub enum TrialOutcome {
    /// Every TA contained.
    Contained,
    /// The time limit came first.
    Timeout,
    /// A participant did not come back within the grace window, or the server stopped.
    Interrupted,
}

/// Server -> client.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    /// Answer to a good `Hello`.
    Welcome {
        /// The server's [`PROTOCOL_VERSION`].
        version: String,
        /// The room joined.
        #[ts(type = "number")]
        room_id: i64,
        /// The herder slot this client drives; absent for spectators.
        herder: Option<u32>,
        /// Trials in the room's run.
        n_trials: u32,
        /// The field.
        field: FieldInfo,
        /// True when this token had been connected before (a reconnect).
        resumed: bool,
        /// The `seq` this connection's first input must carry (at least): the seat's input
        /// sequence continues across reconnects and reloads. 1 for a new seat.
        next_seq: u32,
    },
    /// A trial is about to start (sent with the countdown).
    TrialStart {
        /// 0-based index in the room's run.
        trial_index: u32,
        /// Trials in the run.
        n_trials: u32,
        /// The condition row's `trial_id`.
        condition_trial_id: u32,
        /// Herder slots.
        herders: Vec<HerderSlot>,
        /// Number of TAs.
        n_targets: u32,
        /// Time limit, s.
        time_limit_s: f64,
        /// Countdown before the first tick, s.
        countdown_s: f64,
        /// Mark the cows out of view at the edge of the screen (the study's block option;
        /// false: the thesis' view, nothing marked).
        #[serde(default)]
        cow_markers: bool,
        /// Draw far cows larger, so each stays at least 1/30 of the view's height (up to 3x
        /// its size): the study's block option, default true; false: every cow at its true
        /// size, as the thesis.
        #[serde(default)]
        readable_cows: bool,
    },
    /// The state after a tick, 50 times a second (also during countdown and pauses).
    Snapshot {
        /// World tick of the current trial (0 before its first step).
        #[ts(type = "number")]
        tick: u64,
        /// The room's phase.
        phase: Phase,
        /// Index of the current trial.
        trial_index: u32,
        /// Per herder slot: the `seq` of the input applied at this tick (0 = none yet this
        /// trial). When a seat's queue ran empty the room repeated that input, and the ack
        /// stays: replaying the inputs after the ack on this state is exactly what the room
        /// will do.
        acks: Vec<u32>,
        /// Per herder slot: inputs waiting in the room's queue after this tick.
        queued: Vec<u32>,
        /// Per herder slot: how long before this tick's beat the input it applied reached
        /// the room, in microseconds (negative: just after the beat, still in time), or
        /// [`NO_LEAD`] when the tick applied no new input (the queue was empty: a
        /// starvation, or no input yet this trial). A client steers its input clock's
        /// phase by it, so its inputs arrive just in time (3.0 on).
        leads_us: Vec<i32>,
        /// Herders, by slot.
        herders: Vec<HerderState>,
        /// TAs.
        targets: Vec<TargetState>,
        /// Seconds left of the countdown, pause grace window, or inter-trial break.
        phase_left_s: Option<f64>,
    },
    /// The room's phase changed (with the reason for pauses and early ends).
    PhaseChanged {
        /// The new phase.
        phase: Phase,
        /// Why (`seat_disconnected`, `grace_expired`, `all_trials_done`, ...).
        reason: Option<String>,
        /// Herder slots whose participant is away (pauses).
        waiting_for: Vec<u32>,
        /// Seconds until the phase ends on its own (countdown, break, grace window).
        seconds_left: Option<f64>,
    },
    /// A trial ended.
    TrialEnd {
        /// Index of the trial.
        trial_index: u32,
        /// How it ended.
        outcome: TrialOutcome,
        /// Simulated duration, s.
        duration_s: f64,
    },
    /// A message from the researchers (an admin's, to everyone in the room; shown for a
    /// few seconds and logged as an `admin_message` event).
    Notice {
        /// What they say (at most [`MAX_NOTICE_CHARS`] characters, plain text).
        text: String,
    },
    /// Clock probe: answer with `Pong`.
    Ping {
        /// The server's clock, ms since the Unix epoch.
        server_time_ms: f64,
        /// The last round trip the server measured for this client, ms.
        last_rtt_ms: Option<f64>,
    },
    /// Something the client sent was refused. The connection lives on unless `fatal`.
    Error {
        /// Stable machine-readable code.
        code: ErrorCode,
        /// What was wrong, for people.
        message: String,
        /// The server closes the connection after this message.
        fatal: bool,
        /// The refusal may pass: a client should try again later (its seat is held by
        /// another connection that is still alive). False when the seat is gone for good.
        #[serde(default)]
        retry: bool,
    },
}

/// Why a client message was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Not JSON, or not a message of this protocol.
    Malformed,
    /// A `type` this protocol does not have.
    UnknownType,
    /// Another major protocol version.
    VersionMismatch,
    /// The first message was not `Hello`, or `Hello` came twice.
    NotHello,
    /// No such token.
    UnknownToken,
    /// The token is connected elsewhere, or its room has finished.
    TokenInUse,
    /// A spectator sent input.
    NotASeat,
    /// More than [`MAX_CLIENT_MESSAGES_PER_S`] messages a second.
    RateLimited,
    /// A frame over [`MAX_CLIENT_FRAME_BYTES`].
    FrameTooLarge,
}

/// Why a text frame could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not JSON or missing fields.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A `type` we do not know.
    #[error("unknown message type `{0}`")]
    UnknownType(String),
}

impl DecodeError {
    /// The matching [`ErrorCode`].
    pub fn code(&self) -> ErrorCode {
        match self {
            Self::Malformed(_) => ErrorCode::Malformed,
            Self::UnknownType(_) => ErrorCode::UnknownType,
        }
    }
}

const CLIENT_TYPES: [&str; 5] = ["hello", "input", "pong", "visibility", "attention"];

impl ClientMsg {
    /// Decodes a client text frame.
    pub fn decode(text: &str) -> Result<Self, DecodeError> {
        serde_json::from_str(text).map_err(|e| {
            // Tell an unknown `type` apart from a broken message.
            match serde_json::from_str::<serde_json::Value>(text) {
                Ok(v) => match v.get("type").and_then(|t| t.as_str()) {
                    Some(t) if !CLIENT_TYPES.contains(&t) => DecodeError::UnknownType(t.to_string()),
                    _ => DecodeError::Malformed(e.to_string()),
                },
                Err(_) => DecodeError::Malformed(e.to_string()),
            }
        })
    }

    /// Encodes for the wire.
    pub fn encode(&self) -> String {
        serde_json::to_string(self).expect("client messages always serialise")
    }
}

impl ServerMsg {
    /// Encodes for the wire.
    pub fn encode(&self) -> String {
        serde_json::to_string(self).expect("server messages always serialise")
    }

    /// Decodes a server text frame (clients, bots, tests).
    pub fn decode(text: &str) -> Result<Self, DecodeError> {
        serde_json::from_str(text).map_err(|e| DecodeError::Malformed(e.to_string()))
    }

    /// Encodes for the wire as a binary frame: a `Snapshot` ([`snapshot`] has the
    /// layout); `None` for every other message, which goes as JSON text ([`Self::encode`]).
    pub fn encode_binary(&self) -> Option<Vec<u8>> {
        snapshot::encode(self)
    }

    /// Decodes a server binary frame (a snapshot).
    pub fn decode_binary(bytes: &[u8]) -> Result<Self, DecodeError> {
        snapshot::decode(bytes)
    }
}

/// Whether a client's `version` is compatible (same major).
pub fn compatible(version: &str) -> bool {
    let major = |v: &str| v.split('.').next().map(str::to_string);
    major(version).is_some() && major(version) == major(PROTOCOL_VERSION)
}

/// The TypeScript bindings of every wire type, one module.
pub fn typescript() -> String {
    let mut out = String::from(
        "// Generated from the `corral-protocol` crate by ts-rs. Do not edit by hand:\n\
         // run `UPDATE_TS=1 cargo test -p corral-protocol --release` after changing the Rust types.\n\n",
    );
    out.push_str(&format!("export const PROTOCOL_VERSION = \"{PROTOCOL_VERSION}\";\n"));
    out.push_str(&format!("export const MAX_CLIENT_FRAME_BYTES = {MAX_CLIENT_FRAME_BYTES};\n"));
    out.push_str(&format!(
        "/** `Snapshot.leads_us` of a seat whose tick applied no new input. */\nexport const NO_LEAD = {NO_LEAD};\n"
    ));
    out.push_str(&format!("export const MAX_CLIENT_MESSAGES_PER_S = {MAX_CLIENT_MESSAGES_PER_S};\n"));
    out.push_str(&format!("export const MAX_NOTICE_CHARS = {MAX_NOTICE_CHARS};\n"));
    out.push_str("/** Held movement keys, bit flags: W = 1, A = 2, S = 4, D = 8. */\nexport type Keys = number;\n\n");
    for decl in [
        ClientMsg::decl(),
        AttentionReport::decl(),
        HerderKind::decl(),
        Phase::decl(),
        FieldInfo::decl(),
        HerderState::decl(),
        TargetState::decl(),
        HerderSlot::decl(),
        TrialOutcome::decl(),
        ServerMsg::decl(),
        ErrorCode::decl(),
    ] {
        out.push_str("export ");
        out.push_str(&decl);
        out.push_str("\n\n");
    }
    out.push_str(&snapshot::typescript());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let m = ClientMsg::Input { seq: 7, keys: 1 | 8, yaw: 0.5 };
        assert_eq!(m.encode(), r#"{"type":"input","seq":7,"keys":9,"yaw":0.5}"#);
        assert_eq!(ClientMsg::decode(&m.encode()).unwrap(), m);
        let h = ClientMsg::decode(r#"{"type":"hello","version":"1.0","token":"abc"}"#).unwrap();
        assert_eq!(h, ClientMsg::Hello { version: "1.0".into(), token: "abc".into() });
        let a = ClientMsg::Attention {
            trial_index: 3,
            report: AttentionReport {
                observed_s: 30.0,
                hidden_s: 5.2,
                hidden_count: 1,
                keyboard_layout: "azerty".into(),
                ..Default::default()
            },
        };
        assert_eq!(ClientMsg::decode(&a.encode()).unwrap(), a);
        assert_eq!(ClientMsg::decode(r#"{"type":"visibility","hidden":true}"#).unwrap(), ClientMsg::Visibility { hidden: true });
        // A report with a field the protocol does not have is refused whole.
        let extra = a.encode().replace("\"frames\"", "\"keystrokes\":[1],\"frames\"");
        assert!(matches!(ClientMsg::decode(&extra), Err(DecodeError::Malformed(_))), "{extra}");
    }

    #[test]
    fn bad_input_is_classified() {
        assert!(matches!(ClientMsg::decode("{not json"), Err(DecodeError::Malformed(_))));
        assert!(matches!(ClientMsg::decode(r#"{"type":"input","seq":"x"}"#), Err(DecodeError::Malformed(_))));
        assert!(matches!(ClientMsg::decode(r#"{"type":"teleport"}"#), Err(DecodeError::UnknownType(t)) if t == "teleport"));
        assert!(matches!(ClientMsg::decode(r#"[1,2]"#), Err(DecodeError::Malformed(_))));
    }

    #[test]
    fn versions() {
        assert!(compatible("3.0") && compatible("3.7"));
        assert!(!compatible("2.1") && !compatible("4.0") && !compatible("") && !compatible("0.9"));
    }

    /// `web-client/src/protocol/{file}` must be `want` (written first under `UPDATE_TS`).
    fn check_fresh(file: &str, want: &str) {
        let path = format!("{}/../web-client/src/protocol/{file}", env!("CARGO_MANIFEST_DIR"));
        if std::env::var_os("UPDATE_TS").is_some() {
            std::fs::create_dir_all(std::path::Path::new(&path).parent().unwrap()).unwrap();
            std::fs::write(&path, want).unwrap();
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            have == want,
            "web-client/src/protocol/{file} is stale: run `UPDATE_TS=1 cargo test -p corral-protocol --release`"
        );
    }

    /// The committed TypeScript must be what the Rust types generate.
    #[test]
    fn typescript_bindings_are_fresh() {
        check_fresh("index.ts", &typescript());
    }

    /// Golden binary snapshots with their JSON, for the web client's decoder test
    /// (`web-client/src/snapshot.test.ts`).
    #[test]
    fn snapshot_golden_file_is_fresh() {
        let cases: Vec<serde_json::Value> = snapshot::tests_samples()
            .iter()
            .map(|m| {
                let hex: String = m.encode_binary().unwrap().iter().map(|b| format!("{b:02x}")).collect();
                serde_json::json!({ "hex": hex, "msg": m })
            })
            .collect();
        check_fresh("snapshot.golden.json", &(serde_json::to_string_pretty(&cases).unwrap() + "\n"));
    }

    /// The HTTP API's too.
    #[test]
    fn http_typescript_bindings_are_fresh() {
        check_fresh("http.ts", &http::typescript());
    }
}
