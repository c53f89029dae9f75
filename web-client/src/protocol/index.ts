// Generated from the `corral-protocol` crate by ts-rs. Do not edit by hand:
// run `UPDATE_TS=1 cargo test -p corral-protocol --release` after changing the Rust types.

export const PROTOCOL_VERSION = "3.1";
export const MAX_CLIENT_FRAME_BYTES = 4096;
/** `Snapshot.leads_us` of a seat whose tick applied no new input. */
export const NO_LEAD = -2147483648;
export const MAX_CLIENT_MESSAGES_PER_S = 200;
export const MAX_NOTICE_CHARS = 280;
/** Held movement keys, bit flags: W = 1, A = 2, S = 4, D = 8. */
export type Keys = number;

export type ClientMsg = { "type": "hello", 
/**
 * The client's [`PROTOCOL_VERSION`].
 */
version: string, 
/**
 * The participant, bot or spectator token the room handed out.
 */
token: string, } | { "type": "input", 
/**
 * Increasing per seat for the room's life (a new connection starts at
 * `Welcome::next_seq`); echoed back in `Snapshot::acks` when applied.
 */
seq: number, 
/**
 * Held keys ([`Keys`]).
 */
keys: number, 
/**
 * Body yaw, radians.
 */
yaw: number, } | { "type": "pong", 
/**
 * The ping's `server_time_ms`, echoed.
 */
server_time_ms: number, 
/**
 * The client's clock when it answered, ms since the Unix epoch.
 */
client_time_ms: number, } | { "type": "visibility", 
/**
 * `document.visibilityState == "hidden"`.
 */
hidden: boolean, } | { "type": "attention", 
/**
 * The trial it is about (the `TrialEnd` just received).
 */
trial_index: number, 
/**
 * The measures.
 */
report: AttentionReport, };

export type AttentionReport = { 
/**
 * How long the page watched the trial run (pauses included), s.
 */
observed_s: number, 
/**
 * Time with the tab hidden, s.
 */
hidden_s: number, 
/**
 * Times the tab was hidden.
 */
hidden_count: number, 
/**
 * Time with the window not focused (another window, the address bar), s.
 */
blur_s: number, 
/**
 * Times the window lost focus.
 */
blur_count: number, 
/**
 * Times the pointer lock (mouse look) was lost while the trial ran.
 */
pointer_lock_lost: number, 
/**
 * The longest stretch without any key or mouse input, s.
 */
longest_idle_s: number, 
/**
 * Frames drawn.
 */
frames: number, 
/**
 * Median frame rate, frames/s.
 */
fps_median: number, 
/**
 * 5th percentile of the frame rate (its slowest 5 % of frames), frames/s.
 */
fps_p5: number, 
/**
 * The longest frame, ms.
 */
longest_frame_ms: number, 
/**
 * The keyboard layout the movement keys were read on (`qwerty`, `azerty`, ... or
 * `unknown`).
 */
keyboard_layout: string, };

export type HerderKind = "human" | "artificial";

export type Phase = "lobby" | "countdown" | "running" | "paused" | "inter_trial" | "finished";

export type FieldInfo = { 
/**
 * Half width: x in [-half_width, half_width], m.
 */
half_width: number, 
/**
 * Half depth: y in [-half_depth, half_depth], m.
 */
half_depth: number, 
/**
 * Containment zone radius (centred at the origin), m.
 */
cz_radius: number, 
/**
 * Simulation step, s (0.02).
 */
dt: number, 
/**
 * Human walking speed, m/s (for client-side prediction).
 */
human_speed: number, 
/**
 * Herder body radius (walls clamp herders this far inside), m.
 */
herder_radius: number, };

export type HerderState = { 
/**
 * Position x, m.
 */
x: number, 
/**
 * Position y, m.
 */
y: number, 
/**
 * Heading (yaw), radians.
 */
heading: number, 
/**
 * Velocity x, m/s.
 */
vx: number, 
/**
 * Velocity y, m/s.
 */
vy: number, };

export type TargetState = { 
/**
 * Position x, m.
 */
x: number, 
/**
 * Position y, m.
 */
y: number, 
/**
 * Velocity x, m/s.
 */
vx: number, 
/**
 * Velocity y, m/s.
 */
vy: number, 
/**
 * Contained in the CZ.
 */
contained: boolean, };

export type HerderSlot = { 
/**
 * Human or artificial.
 */
kind: HerderKind, 
/**
 * The AA's policy (`sca`, `onnx:...`); absent for humans, and in study rooms (the
 * AA is the participant's blinded condition).
 */
policy: string | null, };

export type TrialOutcome = "contained" | "timeout" | "interrupted";

export type ServerMsg = { "type": "welcome", 
/**
 * The server's [`PROTOCOL_VERSION`].
 */
version: string, 
/**
 * The room joined.
 */
room_id: number, 
/**
 * The herder slot this client drives; absent for spectators.
 */
herder: number | null, 
/**
 * Trials in the room's run.
 */
n_trials: number, 
/**
 * The field.
 */
field: FieldInfo, 
/**
 * True when this token had been connected before (a reconnect).
 */
resumed: boolean, 
/**
 * The `seq` this connection's first input must carry (at least): the seat's input
 * sequence continues across reconnects and reloads. 1 for a new seat.
 */
next_seq: number, } | { "type": "trial_start", 
/**
 * 0-based index in the room's run.
 */
trial_index: number, 
/**
 * Trials in the run.
 */
n_trials: number, 
/**
 * The condition row's `trial_id`.
 */
condition_trial_id: number, 
/**
 * Herder slots.
 */
herders: Array<HerderSlot>, 
/**
 * Number of TAs.
 */
n_targets: number, 
/**
 * Time limit, s.
 */
time_limit_s: number, 
/**
 * Countdown before the first tick, s.
 */
countdown_s: number, 
/**
 * Mark the cows out of view at the edge of the screen (the study's block option;
 * false: the thesis' view, nothing marked).
 */
cow_markers: boolean, 
/**
 * Draw far cows larger, so each stays at least 1/30 of the view's height (up to 3x
 * its size): the study's block option, default true; false: every cow at its true
 * size, as the thesis.
 */
readable_cows: boolean, } | { "type": "snapshot", 
/**
 * World tick of the current trial (0 before its first step).
 */
tick: number, 
/**
 * The room's phase.
 */
phase: Phase, 
/**
 * Index of the current trial.
 */
trial_index: number, 
/**
 * Per herder slot: the `seq` of the input applied at this tick (0 = none yet this
 * trial). When a seat's queue ran empty the room repeated that input, and the ack
 * stays: replaying the inputs after the ack on this state is exactly what the room
 * will do.
 */
acks: Array<number>, 
/**
 * Per herder slot: inputs waiting in the room's queue after this tick.
 */
queued: Array<number>, 
/**
 * Per herder slot: how long before this tick's beat the input it applied reached
 * the room, in microseconds (negative: just after the beat, still in time), or
 * [`NO_LEAD`] when the tick applied no new input (the queue was empty: a
 * starvation, or no input yet this trial). A client steers its input clock's
 * phase by it, so its inputs arrive just in time (3.0 on).
 */
leads_us: Array<number>, 
/**
 * Herders, by slot.
 */
herders: Array<HerderState>, 
/**
 * TAs.
 */
targets: Array<TargetState>, 
/**
 * Seconds left of the countdown, pause grace window, or inter-trial break.
 */
phase_left_s: number | null, } | { "type": "phase_changed", 
/**
 * The new phase.
 */
phase: Phase, 
/**
 * Why (`seat_disconnected`, `grace_expired`, `all_trials_done`, ...).
 */
reason: string | null, 
/**
 * Herder slots whose participant is away (pauses).
 */
waiting_for: Array<number>, 
/**
 * Seconds until the phase ends on its own (countdown, break, grace window).
 */
seconds_left: number | null, } | { "type": "trial_end", 
/**
 * Index of the trial.
 */
trial_index: number, 
/**
 * How it ended.
 */
outcome: TrialOutcome, 
/**
 * Simulated duration, s.
 */
duration_s: number, } | { "type": "notice", 
/**
 * What they say (at most [`MAX_NOTICE_CHARS`] characters, plain text).
 */
text: string, } | { "type": "ping", 
/**
 * The server's clock, ms since the Unix epoch.
 */
server_time_ms: number, 
/**
 * The last round trip the server measured for this client, ms.
 */
last_rtt_ms: number | null, } | { "type": "error", 
/**
 * Stable machine-readable code.
 */
code: ErrorCode, 
/**
 * What was wrong, for people.
 */
message: string, 
/**
 * The server closes the connection after this message.
 */
fatal: boolean, 
/**
 * The refusal may pass: a client should try again later (its seat is held by
 * another connection that is still alive). False when the seat is gone for good.
 */
retry: boolean, };

export type ErrorCode = "malformed" | "unknown_type" | "version_mismatch" | "not_hello" | "unknown_token" | "token_in_use" | "not_a_seat" | "rate_limited" | "frame_too_large";

/** The first byte of a binary snapshot frame (JSON text frames start with `{`). */
export const SNAPSHOT_FRAME = 1;
const SNAPSHOT_PHASES: Phase[] = ["lobby", "countdown", "running", "paused", "inter_trial", "finished"];

/** Decodes a binary `snapshot` frame (see the layout in `protocol/src/snapshot.rs`). */
export function decodeSnapshot(buf: ArrayBuffer): ServerMsg & { type: "snapshot" } {
  const d = new DataView(buf);
  if (d.byteLength < 28 || d.getUint8(0) !== SNAPSHOT_FRAME) throw new Error("not a snapshot frame");
  const phase = SNAPSHOT_PHASES[d.getUint8(1)];
  const seats = d.getUint8(2), nHerders = d.getUint8(3), nTargets = d.getUint8(4);
  if (phase === undefined || d.byteLength !== 28 + seats * 12 + nHerders * 40 + nTargets * 33) {
    throw new Error("malformed snapshot frame");
  }
  const f = (at: number) => d.getFloat64(at, true);
  const acks: number[] = [], queued: number[] = [], leads_us: number[] = [];
  let at = 28;
  for (let i = 0; i < seats; i++, at += 12) {
    acks.push(d.getUint32(at, true));
    queued.push(d.getUint32(at + 4, true));
    leads_us.push(d.getInt32(at + 8, true));
  }
  const herders: HerderState[] = [];
  for (let i = 0; i < nHerders; i++, at += 40) {
    herders.push({ x: f(at), y: f(at + 8), heading: f(at + 16), vx: f(at + 24), vy: f(at + 32) });
  }
  const targets: TargetState[] = [];
  for (let i = 0; i < nTargets; i++, at += 33) {
    targets.push({ x: f(at), y: f(at + 8), vx: f(at + 16), vy: f(at + 24), contained: d.getUint8(at + 32) !== 0 });
  }
  return {
    type: "snapshot",
    tick: f(8),
    phase,
    trial_index: d.getUint32(24, true),
    acks,
    queued,
    leads_us,
    herders,
    targets,
    phase_left_s: d.getUint8(5) ? f(16) : null,
  };
}

/** Decodes any server frame: JSON text, or a binary snapshot. */
export function decodeServerFrame(data: string | ArrayBuffer): ServerMsg {
  return typeof data === "string" ? (JSON.parse(data) as ServerMsg) : decodeSnapshot(data);
}
