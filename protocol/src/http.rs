//! The JSON of Corral's HTTP API that the web client reads and sends: the participant's
//! view of their flow, rooms and their health, the admin's lists (studies, slots,
//! participants, trials, models, the audit log), the replay, and every refusal. The
//! server builds these structs (never `json!`); the browser's types are generated from
//! them ([`typescript`], into `web-client/src/protocol/http.ts`; a test fails when that
//! file is stale), exactly like the WebSocket messages of the crate root.
//!
//! Ids are SQLite integers (`i64`, a TypeScript `number`); times are unix seconds (`f64`)
//! or RFC 3339 strings where a name says `_at` and the type is a string.

use crate::{FieldInfo, HerderKind, Phase};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use ts_rs::TS;

/// Free JSON (a model card, an event's data, a study file as parsed): `JsonValue` in
/// TypeScript.
pub type Json = serde_json::Value;

// ----- refusals -----

/// Every refusal of the HTTP API: `{"error": "what was wrong, for people"}`, with a
/// stable `code` where a page explains it in the participant's words.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ApiError {
    /// What was wrong, for people (admins, scripts).
    pub error: String,
    /// Which refusal it is (the participant flow's refusals).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub code: Option<RefusalCode>,
    /// `stale_step`: the step the participant is at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub step: Option<String>,
    /// `slot_not_open`: minutes until the slot opens.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub minutes: Option<f64>,
}

impl ApiError {
    /// A refusal without a code.
    pub fn new(error: impl Into<String>) -> Self {
        Self { error: error.into(), code: None, step: None, minutes: None }
    }

    /// A refusal with its code.
    pub fn coded(code: RefusalCode, error: impl Into<String>) -> Self {
        Self { code: Some(code), ..Self::new(error) }
    }
}

/// Which refusal it is: the server's error kinds (`bad_request` ... `internal`), and the
/// participant flow's own refusals, each of which its pages explain in plain words.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "snake_case")]
pub enum RefusalCode {
    /// The request or file is malformed or out of bounds (400).
    BadRequest,
    /// No such thing (404).
    NotFound,
    /// It exists but is in another state (409).
    Conflict,
    /// Not allowed for this caller (403).
    Forbidden,
    /// Over a rate or capacity limit (429, with `Retry-After`).
    TooMany,
    /// A failure on the server's side (500).
    Internal,
    /// No participant has this link.
    UnknownLink,
    /// No slot has this link.
    SlotUnknown,
    /// No such study.
    StudyUnknown,
    /// A `/join` address that is not one (`?study=1x`).
    BrokenLink,
    /// The slot's places are taken.
    SlotFull,
    /// The slot is over.
    SlotClosed,
    /// The slot opens later (`minutes`).
    SlotNotOpen,
    /// This server takes participants of a study only.
    StudyOnly,
    /// The answer is not the step's, or not valid.
    BadAnswer,
    /// The controls check was not passed (a movement key or the mouse missing).
    Controls,
    /// Prolific ids that are not short alphanumeric ids.
    BadIds,
    /// The answer is for another step than the current one (`step`).
    StaleStep,
    /// The database failed: nothing was saved, try again.
    TryAgain,
}

// ----- rooms -----

/// A room as opened (`POST /api/rooms`, `POST /api/admin/rooms`): its id and the tokens
/// of its seats.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct OpenedRoom {
    /// The room.
    #[ts(type = "number")]
    pub room_id: i64,
    /// Its kind (`solo`, `human-aa`, ...).
    pub kind: String,
    /// Its seats, by herder slot.
    pub seats: Vec<OpenedSeat>,
    /// A token to watch it (`Hello` as a spectator).
    pub spectator_token: String,
    /// Where the WebSocket is (`/ws`).
    pub ws_path: String,
}

/// A seat of an opened room.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct OpenedSeat {
    /// Herder slot.
    pub herder: u32,
    /// Human or artificial.
    pub kind: HerderKind,
    /// The seat's token (human seats).
    pub token: Option<String>,
    /// The AA's policy (artificial seats).
    pub policy: Option<String>,
}

/// One seat of a room's health.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct SeatHealth {
    /// Herder slot.
    pub herder: u32,
    /// Human or artificial.
    pub kind: HerderKind,
    /// A client holds it now.
    pub connected: bool,
    /// Times a client joined it (more than 1 = reconnects).
    pub joins: u32,
    /// Latest round trip, ms.
    pub rtt_ms: Option<f64>,
    /// Latest clock offset (client - server), ms.
    pub offset_ms: Option<f64>,
    /// Ticks that found the seat's input queue empty (the last input was repeated).
    #[ts(type = "number")]
    pub input_starved: u64,
    /// Inputs dropped unapplied (the queue ran past its bound).
    #[ts(type = "number")]
    pub input_skipped: u64,
    /// Inputs queued after the latest tick.
    pub input_queue: usize,
    /// How long before its tick's beat the input applied at the latest tick arrived, ms
    /// (null: that tick applied none). The client keeps it a few ms above 0.
    pub input_lead_ms: Option<f64>,
    /// An artificial seat's decision times, measured in the server (absent for humans).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub decisions: Option<DecisionHealth>,
}

/// How long an artificial herder takes to decide, timed in the server around its target
/// selector over the room's life (every trial): the world asks it at every 0.25 s
/// decision tick, inside the room's tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct DecisionHealth {
    /// Calls at decision ticks.
    #[ts(type = "number")]
    pub calls: u64,
    /// Calls that did the policy's work, the ones timed below: every call of a heuristic
    /// and of `plan` (its on-tick work: a poll for the plan's answer or a plan's start),
    /// a learned policy's inferences only (a `corral-obs-v2` model keeps its target
    /// without one between its decision events).
    #[ts(type = "number")]
    pub decisions: u64,
    /// Their median, µs (upper edge of its bucket, each at most 3 % wide).
    pub p50_us: f64,
    /// Their 99th percentile, µs (the same bound).
    pub p99_us: f64,
    /// The slowest, µs.
    pub max_us: f64,
    /// `plan`: its plans, run off the tick on a thread of their own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[ts(optional)]
    pub plan: Option<PlanHealth>,
}

/// `plan`'s plans, each timed on its own thread.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct PlanHealth {
    /// Plans finished (in time or not).
    #[ts(type = "number")]
    pub plans: u64,
    /// Their median, ms.
    pub p50_ms: f64,
    /// Their 99th percentile, ms.
    pub p99_ms: f64,
    /// The longest, ms.
    pub max_ms: f64,
    /// Plans whose answer missed the 1 s deadline (dropped; the herder kept its target).
    #[ts(type = "number")]
    pub missed: u64,
}

/// A trial a room has run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct TrialHealth {
    /// Trial id.
    #[ts(type = "number")]
    pub trial_id: i64,
    /// Outcome.
    pub outcome: String,
    /// Ticks stepped.
    #[ts(type = "number")]
    pub ticks: u64,
}

/// Tick lateness, ms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct Lateness {
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile (an upper bound: the edge of its 50 µs bucket).
    pub p99_ms: f64,
    /// Worst.
    pub max_ms: f64,
    /// Ticks measured.
    #[ts(type = "number")]
    pub ticks: u64,
}

/// A room's health (`GET /api/rooms`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct RoomHealthView {
    /// The room.
    #[ts(type = "number")]
    pub room_id: i64,
    /// Its kind.
    pub kind: String,
    /// Its phase.
    pub phase: Phase,
    /// The current trial (0-based).
    pub trial_index: u32,
    /// Trials in its run.
    pub n_trials: u32,
    /// It has finished.
    pub finished: bool,
    /// Why it finished (`all_trials_done`, `grace_expired`, `server_shutdown`).
    pub end_reason: Option<String>,
    /// Tick lateness.
    pub lateness: Lateness,
    /// Seats, by herder slot.
    pub seats: Vec<SeatHealth>,
    /// Trials run.
    pub trials: Vec<TrialHealth>,
}

/// What the log holds of one of a room's trials.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct LoggedTrial {
    /// Trial id.
    #[ts(type = "number")]
    pub trial_id: i64,
    /// Tick rows written.
    #[ts(type = "number")]
    pub tick_rows: i64,
    /// First tick written.
    #[ts(type = "number | null")]
    pub min_tick: Option<i64>,
    /// Last tick written.
    #[ts(type = "number | null")]
    pub max_tick: Option<i64>,
}

/// `GET /api/rooms/{id}`: a room's health, what its log holds, and the writer's backlog.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct RoomDetail {
    /// The health.
    #[serde(flatten)]
    #[ts(flatten)]
    pub health: RoomHealthView,
    /// Per trial, what the log holds.
    pub logged: Vec<LoggedTrial>,
    /// Store commands waiting for the writer (the `corral_writer_backlog` gauge).
    #[ts(type = "number")]
    pub writer_backlog: i64,
}

/// `GET /api/admin/rooms`: a room's health with its spectator token (the live view).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct AdminRoom {
    /// The health.
    #[serde(flatten)]
    #[ts(flatten)]
    pub health: RoomHealthView,
    /// The token to watch it with.
    pub spectator_token: String,
    /// What the room is for: `study`, `demo-flow`, `demo`, `admin`, `public`.
    pub purpose: String,
    /// The study it runs for (participant rooms): its name.
    pub study: Option<String>,
    /// The study block it runs: `name (kind)`.
    pub block: Option<String>,
    /// The condition file it runs.
    pub conditions: String,
    /// Per herder slot: the participant who holds it (pseudonymous id; study rooms), or
    /// the AA policy.
    pub seat_labels: Vec<String>,
}

/// `POST /api/admin/rooms/{id}/end`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct EndRoom {
    /// Why (1 to 200 characters; logged with the `admin_ended` event and the audit log).
    pub reason: String,
}

/// `POST /api/admin/rooms/{id}/message`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct RoomMessage {
    /// What the participants read (1 to 280 characters, plain text).
    pub text: String,
}

// ----- the participant flow -----

/// One fact of the consent page (`Study`: the title, `Ethics approval`: the reference, ...).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ConsentFact {
    pub label: String,
    pub value: String,
}

/// What the instructions say of the session's trials, and what their picture shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct TrialsPlan {
    /// Trials in all the session's blocks.
    pub trials: u32,
    /// The longest a trial may take, s.
    pub longest_s: f64,
    /// Some trials are played with a partner (the picture shows one).
    pub paired: bool,
    /// The field, as the game draws it.
    pub field: FieldInfo,
}

/// What the participant's page is told (`GET`/`POST /api/participants/{token}`): where
/// they are and what the page says, in their language, Markdown rendered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct FlowView {
    /// The current step (`consent`, `demographics`, `instructions`, `controls`, `lobby`,
    /// `practice`, `trials`, `debrief`, `done`).
    pub step: String,
    /// The steps this participant goes through, in order.
    pub steps: Vec<String>,
    /// The participant's language.
    pub language: String,
    /// The study's languages.
    pub languages: Vec<String>,
    /// The pages' words (buttons, headings, the HUD).
    pub strings: BTreeMap<String, String>,
    /// The step's text, rendered (consent, questionnaire intro, instructions, lobby, debrief).
    pub html: Option<String>,
    /// The consent text as written (Markdown).
    pub consent_text: Option<String>,
    /// The questionnaire (its step only).
    pub questions: Option<Vec<QuestionView>>,
    /// During practice and trials: the break text, rendered.
    pub break_html: Option<String>,
    /// At the debrief and the end: what ended the session, rendered.
    pub ending_html: Option<String>,
    /// Whom to contact, a sentence.
    pub contact: String,
    /// The seat token of the practice or trials room.
    pub seat_token: Option<String>,
    /// Seconds waited in the lobby so far.
    pub lobby_waited_s: Option<f64>,
    /// The lobby's time limit, s.
    pub lobby_timeout_s: f64,
    /// How the session ended (`completed`, `declined`, `no_partner`, ...).
    pub outcome: Option<String>,
    /// The completion code to show.
    pub completion_code: Option<String>,
    /// Where to go at the end (Prolific participants only).
    pub redirect: Option<String>,
    /// The consent page's facts (the study's title, lab, ethics approval, contact), as
    /// (label, value) in the participant's language; empty elsewhere.
    #[serde(default)]
    pub consent_facts: Vec<ConsentFact>,
    /// The instructions page's outline of the trials to come and the scene to picture.
    #[serde(default)]
    pub trials_plan: Option<TrialsPlan>,
}

/// A question's kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, TS)]
#[serde(rename_all = "snake_case")]
pub enum QuestionKind {
    /// A number (bounds, whole or not).
    Number,
    /// One of the options.
    Choice,
    /// Free text (bounded).
    Text,
}

impl QuestionKind {
    /// From a study file's `type` (`number`, `choice`, `text`).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "number" => Some(Self::Number),
            "choice" => Some(Self::Choice),
            "text" => Some(Self::Text),
            _ => None,
        }
    }
}

/// A questionnaire item as the page renders it, in the participant's language.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct QuestionView {
    /// Its key in the answers.
    pub id: String,
    /// Its kind.
    #[serde(rename = "type")]
    pub kind: QuestionKind,
    /// The question.
    pub label: String,
    /// A line under it.
    pub help: Option<String>,
    /// `choice`: the options.
    pub options: Vec<ChoiceView>,
    /// `number`: lower bound.
    pub min: Option<f64>,
    /// `number`: upper bound.
    pub max: Option<f64>,
    /// `number`: whole numbers only.
    pub integer: bool,
    /// `text`: longest answer, characters.
    pub max_length: usize,
    /// Must be answered.
    pub required: bool,
    /// Offers "prefer not to say".
    pub prefer_not_to_say: bool,
}

/// An option of a `choice` question.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ChoiceView {
    /// What is stored.
    pub value: String,
    /// What is shown.
    pub label: String,
}

/// A step's answer (`POST /api/participants/{token}`), but the questionnaire's (its keys
/// are its question ids: [`typescript`]'s `QuestionnaireAnswer`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(tag = "step", rename_all = "snake_case", deny_unknown_fields)]
pub enum StepAnswer {
    /// `agree: false` is "I do not agree": the session ends (`declined`).
    Consent {
        /// Agrees.
        agree: bool,
    },
    /// The instructions were read.
    Instructions,
    /// `keys`: the movement keys pressed, by position (`KeyW` or `w`: where W is on QWERTY).
    Controls {
        /// The keys pressed.
        keys: Vec<String>,
        /// The mouse moved.
        mouse_moved: bool,
    },
    /// The last page's comments.
    Debrief {
        /// Free text (bounded by the server).
        comments: Option<String>,
    },
    /// Another of the study's languages, at any step.
    Language {
        /// One of `FlowView::languages`.
        language: String,
    },
}

// ----- the admin side -----

/// `POST /api/admin/login`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct LoginRequest {
    /// Account name.
    pub name: String,
    /// Password.
    pub password: String,
}

/// `GET /api/admin/me` and a good login: who is logged in, and the CSRF token to send
/// with changes (`X-CSRF-Token`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct AdminMe {
    /// Account name.
    pub name: String,
    /// The session's CSRF token.
    pub csrf: String,
}

/// `GET /api/admin/status`: the database and its disk, as the admin page shows them
/// (sampled every 10 s; the same numbers as `/metrics`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ServerStatus {
    /// The database file and its WAL, bytes.
    #[ts(type = "number")]
    pub db_bytes: u64,
    /// Free space on the database's disk (for this user), bytes; None where unknown.
    #[ts(type = "number | null")]
    pub disk_free_bytes: Option<u64>,
    /// Growth of the database over the last hour (since start in the first hour), bytes
    /// per hour; None in the first minute.
    pub db_growth_bytes_per_hour: Option<f64>,
    /// Free space under which the server warns (`--min-free-disk`), bytes.
    #[ts(type = "number")]
    pub min_free_disk_bytes: u64,
    /// Free space is under the threshold: the admin page says so in red.
    pub disk_low: bool,
}

/// `POST /api/admin/logout`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct LoggedOut {
    /// Always true.
    pub ok: bool,
}

/// `POST /api/admin/studies`: a shipped design by file name, or a whole study file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct NewStudy {
    /// One of the shipped designs (`human-aa.toml`, ...).
    #[serde(default)]
    pub file: Option<String>,
    /// Or a study file's text (TOML).
    #[serde(default)]
    pub toml: Option<String>,
}

/// A study, created.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct StudyCreated {
    /// Its id.
    #[ts(type = "number")]
    pub study_id: i64,
    /// Its name.
    pub name: String,
    /// Its link (`/join?study=ID`).
    pub link: String,
}

/// `GET /api/admin/studies`: one study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct StudySummary {
    /// Its id.
    #[ts(type = "number")]
    pub study_id: i64,
    /// Its name.
    pub name: String,
    /// The file it came from (`human-aa.toml`, `study.toml`).
    pub source: String,
    /// When it was created (RFC 3339).
    pub created_at: String,
    /// Participants so far.
    #[ts(type = "number")]
    pub participants: i64,
    /// Its link (`/join?study=ID`).
    pub link: String,
}

/// An AA condition of a study: a name and a policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct AaCondition {
    /// Its name (what the admin and the data call it; participants never see it).
    pub name: String,
    /// The AA's policy (`sca`, `onnx:hs-drl`, ...).
    pub policy: String,
}

/// One session's assignment, stored and shown.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct Assignment {
    /// 0-based session number within the study.
    pub session: u32,
    /// The AA condition (index into `aa_conditions`), when there are any.
    pub aa_condition: Option<usize>,
    /// Player 1 and 2 swapped (the `{player}` files and the pair's seats).
    pub swap: bool,
    /// Per block: (condition file, trial ids in the order they are run).
    pub blocks: Vec<(String, Vec<u32>)>,
}

/// An assignment given to a participant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct GivenAssignment {
    /// The participant.
    #[ts(type = "number")]
    pub participant_id: i64,
    /// Their session number.
    #[ts(type = "number")]
    pub session: i64,
    /// Their step now.
    pub step: String,
    /// What they were given (null if the stored row is unreadable).
    pub assignment: Option<Assignment>,
}

/// A slot of a study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct SlotView {
    /// Its id.
    #[ts(type = "number")]
    pub slot_id: i64,
    /// Opens, unix s.
    pub starts_at: f64,
    /// Closes, unix s.
    pub ends_at: f64,
    /// Participants it takes.
    #[ts(type = "number")]
    pub capacity: i64,
    /// Its link (`/join?slot=TOKEN`).
    pub link: String,
}

/// `GET /api/admin/studies/{id}`: the design, the assignments given and the next ones,
/// the slots with their links.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct StudyDetail {
    /// Its id.
    #[ts(type = "number")]
    pub study_id: i64,
    /// The study file as parsed (every field of it).
    pub design: Json,
    /// Its AA conditions (what `Assignment::aa_condition` indexes).
    pub aa_conditions: Vec<AaCondition>,
    /// The assignments given, by session.
    pub assignments: Vec<GivenAssignment>,
    /// The next six sessions' assignments.
    pub upcoming: Vec<Assignment>,
    /// Its slots, by start.
    pub slots: Vec<SlotView>,
    /// Its link.
    pub link: String,
}

/// `POST /api/admin/studies/{id}/slots`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
#[serde(deny_unknown_fields)]
pub struct NewSlot {
    /// Start, unix seconds (default: now).
    #[serde(default)]
    #[ts(optional)]
    pub starts_at: Option<f64>,
    /// Length, s.
    pub duration_s: f64,
    /// Participants it takes.
    pub capacity: u32,
}

/// A slot, created.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct SlotCreated {
    /// Its id.
    #[ts(type = "number")]
    pub slot_id: i64,
    /// Its link.
    pub link: String,
}

/// `GET /api/admin/studies/{id}/preview`: one page of the study as its participants see it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct PreviewPage {
    /// Which page (`consent`, `debrief (completed)`, ...).
    pub page: String,
    /// What the participant's page is told there.
    pub view: FlowView,
}

/// A participant's study condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ParticipantCondition {
    /// Their session number.
    pub session: u32,
    /// Their AA condition's name.
    pub aa_condition: Option<String>,
    /// Players swapped.
    pub swap: bool,
}

/// A participant's attention over their trials (the reports their page sent; the flags
/// are the study's `[attention]` thresholds they went over).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ParticipantAttention {
    /// Trials with a report.
    pub trials: u32,
    /// Of them, trials with a flag.
    pub flagged: u32,
    /// Every flag seen, once each (`hidden`, `blur`, `idle`, `pointer_lock`, `fps`).
    pub flags: Vec<String>,
    /// Time with the tab hidden, all trials together, s.
    pub hidden_s: f64,
}

/// `GET /api/admin/participants`: one participant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ParticipantRow {
    /// Their id.
    #[ts(type = "number")]
    pub participant_id: i64,
    /// `study` or `demo`.
    pub flow: Option<String>,
    /// `link` or `prolific`.
    pub entry: Option<String>,
    /// Their Prolific id.
    pub prolific_pid: Option<String>,
    /// Their step now.
    pub step: Option<String>,
    /// When they consented (RFC 3339).
    pub consent_at: Option<String>,
    /// Their questionnaire answers, by question id.
    pub demographics: Option<BTreeMap<String, Json>>,
    /// How the session ended.
    pub outcome: Option<String>,
    /// Their completion code.
    pub completion_code: Option<String>,
    /// When they came (RFC 3339).
    pub created_at: Option<String>,
    /// When they finished (RFC 3339).
    pub ended_at: Option<String>,
    /// Their language.
    pub language: Option<String>,
    /// Their study.
    #[ts(type = "number | null")]
    pub study_id: Option<i64>,
    /// The room they last played in.
    #[ts(type = "number | null")]
    pub room_id: Option<i64>,
    /// Their study condition.
    pub condition: Option<ParticipantCondition>,
    /// Their attention reports, summed (None before their first).
    pub attention: Option<ParticipantAttention>,
}

/// `GET /api/admin/trials`: one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct TrialSummary {
    /// Its id.
    #[ts(type = "number")]
    pub trial_id: i64,
    /// Its room.
    #[ts(type = "number")]
    pub room_id: i64,
    /// Its index in the room's run.
    #[ts(type = "number")]
    pub trial_index: i64,
    /// The condition file.
    pub condition_source: String,
    /// The condition row's `trial_id`.
    #[ts(type = "number")]
    pub condition_trial_id: i64,
    /// `running`, `contained`, `timeout`, `interrupted`.
    pub outcome: String,
    /// Simulated duration, s.
    pub duration_s: Option<f64>,
    /// Ticks stepped.
    #[ts(type = "number | null")]
    pub ticks: Option<i64>,
    /// Each herder's kind (`human`, `artificial`).
    pub herders: Vec<String>,
}

/// A herder in a logged tick: x, y, heading, vx, vy, keys (humans), target (AAs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ReplayHerder(pub f64, pub f64, pub f64, pub f64, pub f64, pub Option<u8>, pub Option<u8>);

/// A TA in a logged tick: x, y, vx, vy, contained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ReplayTarget(pub f64, pub f64, pub f64, pub f64, pub bool);

/// One logged tick of a replay: `[tick, herders, targets]`, at the log's precision
/// (1 mm, 0.001 rad, 1 mm/s).
#[derive(Debug, Serialize, Deserialize, TS)]
pub struct ReplayTick(
    /// World tick.
    #[ts(type = "number")]
    pub i64,
    /// Herders, as logged.
    pub Vec<ReplayHerder>,
    /// TAs, as logged.
    pub Vec<ReplayTarget>,
);

/// An event of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ReplayEvent {
    /// The tick it happened at (none: between ticks).
    #[ts(type = "number | null")]
    pub tick: Option<i64>,
    /// Its kind (`contained`, `target_changed`, ...).
    pub kind: String,
    /// Its data.
    pub data: Json,
}

/// `GET /api/admin/trials/{id}`: the whole trial for the replay.
#[derive(Debug, Serialize, Deserialize, TS)]
pub struct TrialReplay {
    /// Its id.
    #[ts(type = "number")]
    pub trial_id: i64,
    /// Its room.
    #[ts(type = "number")]
    pub room_id: i64,
    /// The condition file.
    pub condition_source: String,
    /// The condition row's `trial_id`.
    #[ts(type = "number")]
    pub condition_trial_id: i64,
    /// Its outcome.
    pub outcome: String,
    /// Simulated duration, s.
    pub duration_s: Option<f64>,
    /// Each herder's kind.
    pub herders: Vec<String>,
    /// Simulation step, s (a tick's length).
    pub dt: f64,
    /// The field it was played on.
    pub field: FieldInfo,
    /// Every logged tick, in order.
    pub ticks: Vec<ReplayTick>,
    /// Its events, in order.
    pub events: Vec<ReplayEvent>,
}

/// `GET /api/admin/audit`: one entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct AuditEntry {
    /// Its id.
    #[ts(type = "number")]
    pub id: i64,
    /// Who (none: the server or an anonymous caller).
    #[ts(type = "number | null")]
    pub admin_id: Option<i64>,
    /// When (RFC 3339).
    pub at: String,
    /// What (`login`, `study_created`, ...).
    pub action: String,
    /// Its details.
    pub detail: Json,
}

/// A learned policy's decision time, µs (measured at load).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct DecisionTimes {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// How a policy scored beside a partner (its card's `evaluation.partner_*`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, TS)]
pub struct Evaluation {
    /// Trials run.
    pub trials: Option<u32>,
    /// Share of trials with every TA contained.
    pub success_rate: Option<f64>,
    /// Median completion time, s.
    pub median_completion_s: Option<f64>,
    /// Share of decisions the SCA heuristic would have made too.
    pub sca_agreement: Option<f64>,
}

impl Evaluation {
    fn of(v: &Json) -> Option<Self> {
        v.is_object().then(|| Self {
            trials: v["trials"].as_u64().and_then(|n| u32::try_from(n).ok()),
            success_rate: v["success_rate"].as_f64(),
            median_completion_s: v["median_completion_s"].as_f64(),
            sca_agreement: v["sca_agreement"].as_f64(),
        })
    }
}

/// What the admin's table shows of a model card (its free `training` and `evaluation`
/// JSON, read once here).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, TS)]
pub struct ModelSummary {
    /// How it was trained (`training.mode`).
    pub training_mode: Option<String>,
    /// Training steps (`training.steps`).
    #[ts(type = "number | null")]
    pub training_steps: Option<u64>,
    /// Beside the SCA heuristic AA.
    pub partner_sca: Option<Evaluation>,
    /// Beside itself.
    pub partner_self: Option<Evaluation>,
}

impl ModelSummary {
    /// From a card's `training` and `evaluation`.
    pub fn of(training: &Json, evaluation: &Json) -> Self {
        Self {
            training_mode: training["mode"].as_str().map(str::to_string),
            training_steps: training["steps"].as_u64(),
            partner_sca: Evaluation::of(&evaluation["partner_sca"]),
            partner_self: Evaluation::of(&evaluation["partner_self"]),
        }
    }
}

/// `GET /api/admin/models`: a shipped learned policy (what `onnx:NAME` runs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, TS)]
pub struct ModelView {
    /// `onnx:NAME`.
    pub policy: String,
    /// SHA-256 of the ONNX file.
    pub sha256: String,
    /// Decision time, measured at load.
    pub decision_us: DecisionTimes,
    /// A `corral-obs-v2` model's keep-or-switch period between events, s (its card's);
    /// `null` for a v1 model, which decides at every 0.25 s decision tick.
    pub decision_period_s: Option<f64>,
    /// The model card, whole.
    pub card: Json,
    /// What the admin's table shows of it.
    pub summary: ModelSummary,
}

/// The TypeScript bindings of every HTTP type, one module (`web-client/src/protocol/http.ts`).
pub fn typescript() -> String {
    let mut out = String::from(
        "// Generated from the `corral-protocol` crate (src/http.rs) by ts-rs. Do not edit by hand:\n\
         // run `UPDATE_TS=1 cargo test -p corral-protocol --release` after changing the Rust types.\n\n\
         import type { FieldInfo, HerderKind, Phase } from \"./index\";\n\n",
    );
    for decl in [
        serde_json::Value::decl(),
        ApiError::decl(),
        RefusalCode::decl(),
        OpenedRoom::decl(),
        OpenedSeat::decl(),
        SeatHealth::decl(),
        DecisionHealth::decl(),
        PlanHealth::decl(),
        TrialHealth::decl(),
        Lateness::decl(),
        RoomHealthView::decl(),
        LoggedTrial::decl(),
        RoomDetail::decl(),
        AdminRoom::decl(),
        FlowView::decl(),
        ConsentFact::decl(),
        TrialsPlan::decl(),
        QuestionKind::decl(),
        QuestionView::decl(),
        ChoiceView::decl(),
        StepAnswer::decl(),
        LoginRequest::decl(),
        AdminMe::decl(),
        LoggedOut::decl(),
        ServerStatus::decl(),
        NewStudy::decl(),
        StudyCreated::decl(),
        StudySummary::decl(),
        AaCondition::decl(),
        Assignment::decl(),
        GivenAssignment::decl(),
        SlotView::decl(),
        StudyDetail::decl(),
        NewSlot::decl(),
        EndRoom::decl(),
        RoomMessage::decl(),
        SlotCreated::decl(),
        PreviewPage::decl(),
        ParticipantCondition::decl(),
        ParticipantAttention::decl(),
        ParticipantRow::decl(),
        TrialSummary::decl(),
        ReplayHerder::decl(),
        ReplayTarget::decl(),
        ReplayTick::decl(),
        ReplayEvent::decl(),
        TrialReplay::decl(),
        AuditEntry::decl(),
        DecisionTimes::decl(),
        Evaluation::decl(),
        ModelSummary::decl(),
        ModelView::decl(),
    ] {
        out.push_str("export ");
        out.push_str(&decl);
        out.push_str("\n\n");
    }
    out.push_str(
        "/** The questionnaire's answer: `{step: \"demographics\"}` and the answers by question id\n \
         * (numbers, or strings: an option's value, text, \"prefer not to say\"). */\n\
         export type QuestionnaireAnswer = { step: \"demographics\" } & { [id: string]: string | number };\n\n\
         /** Anything `POST /api/participants/{token}` takes. */\n\
         export type FlowAnswer = StepAnswer | QuestionnaireAnswer;\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_keep_their_wire_form() {
        let e = ApiError::new("no room 7");
        assert_eq!(serde_json::to_string(&e).unwrap(), r#"{"error":"no room 7"}"#);
        let e = ApiError { step: Some("consent".into()), ..ApiError::coded(RefusalCode::StaleStep, "not now") };
        assert_eq!(serde_json::to_string(&e).unwrap(), r#"{"error":"not now","code":"stale_step","step":"consent"}"#);
        assert_eq!(
            serde_json::from_str::<ApiError>(r#"{"error":"x","code":"slot_not_open","minutes":3.0}"#).unwrap().minutes,
            Some(3.0)
        );
    }

    #[test]
    fn replay_ticks_are_arrays() {
        let t = ReplayTick(
            12,
            vec![ReplayHerder(1.5, 2.0, 0.1, 0.0, 0.0, Some(9), None)],
            vec![ReplayTarget(3.0, 4.0, 0.0, 0.0, true)],
        );
        assert_eq!(serde_json::to_string(&t).unwrap(), "[12,[[1.5,2.0,0.1,0.0,0.0,9,null]],[[3.0,4.0,0.0,0.0,true]]]");
        let back: ReplayTick = serde_json::from_str("[12,[[1.5,2,0.1,0,0,9,null]],[[3,4,0,0,true]]]").unwrap();
        assert_eq!(back.1[0], ReplayHerder(1.5, 2.0, 0.1, 0.0, 0.0, Some(9), None));
    }

    #[test]
    fn step_answers_are_closed() {
        let a: StepAnswer = serde_json::from_str(r#"{"step":"controls","keys":["KeyW"],"mouse_moved":true}"#).unwrap();
        assert_eq!(a, StepAnswer::Controls { keys: vec!["KeyW".into()], mouse_moved: true });
        assert!(serde_json::from_str::<StepAnswer>(r#"{"step":"consent","agree":true,"x":1}"#).is_err());
        assert!(serde_json::from_str::<StepAnswer>(r#"{"step":"teleport"}"#).is_err());
    }

    #[test]
    fn model_summaries_read_the_card() {
        let training = serde_json::json!({ "mode": "beside the SCA heuristic AA", "steps": 6000640 });
        let evaluation = serde_json::json!({ "partner_sca": { "trials": 48, "success_rate": 1.0, "median_completion_s": 61.9, "sca_agreement": 0.9194 } });
        let s = ModelSummary::of(&training, &evaluation);
        assert_eq!(s.training_steps, Some(6000640));
        assert_eq!(s.partner_sca.unwrap().median_completion_s, Some(61.9));
        assert_eq!(s.partner_self, None);
        assert_eq!(ModelSummary::of(&Json::Null, &Json::Null), ModelSummary::default());
    }

    #[test]
    fn question_kinds() {
        assert_eq!(QuestionKind::parse("choice"), Some(QuestionKind::Choice));
        assert_eq!(QuestionKind::parse("slider"), None);
        assert_eq!(serde_json::to_string(&QuestionKind::Number).unwrap(), r#""number""#);
    }
}
