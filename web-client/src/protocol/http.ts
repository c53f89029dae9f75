// Generated from the `corral-protocol` crate (src/http.rs) by ts-rs. Do not edit by hand:
// run `UPDATE_TS=1 cargo test -p corral-protocol --release` after changing the Rust types.

import type { FieldInfo, HerderKind, Phase } from "./index";

export type JsonValue = number | string | boolean | Array<JsonValue> | { [key in string]?: JsonValue } | null;

export type ApiError = { 
/**
 * What was wrong, for people (admins, scripts).
 */
error: string, 
/**
 * Which refusal it is (the participant flow's refusals).
 */
code?: RefusalCode, 
/**
 * `stale_step`: the step the participant is at.
 */
step?: string, 
/**
 * `slot_not_open`: minutes until the slot opens.
 */
minutes?: number, };

export type RefusalCode = "bad_request" | "not_found" | "conflict" | "forbidden" | "too_many" | "internal" | "unknown_link" | "slot_unknown" | "study_unknown" | "broken_link" | "slot_full" | "slot_closed" | "slot_not_open" | "study_only" | "bad_answer" | "controls" | "bad_ids" | "stale_step" | "try_again";

export type OpenedRoom = { 
/**
 * The room.
 */
room_id: number, 
/**
 * Its kind (`solo`, `human-aa`, ...).
 */
kind: string, 
/**
 * Its seats, by herder slot.
 */
seats: Array<OpenedSeat>, 
/**
 * A token to watch it (`Hello` as a spectator).
 */
spectator_token: string, 
/**
 * Where the WebSocket is (`/ws`).
 */
ws_path: string, };

export type OpenedSeat = { 
/**
 * Herder slot.
 */
herder: number, 
/**
 * Human or artificial.
 */
kind: HerderKind, 
/**
 * The seat's token (human seats).
 */
token: string | null, 
/**
 * The AA's policy (artificial seats).
 */
policy: string | null, };

export type SeatHealth = { 
/**
 * Herder slot.
 */
herder: number, 
/**
 * Human or artificial.
 */
kind: HerderKind, 
/**
 * A client holds it now.
 */
connected: boolean, 
/**
 * Times a client joined it (more than 1 = reconnects).
 */
joins: number, 
/**
 * Latest round trip, ms.
 */
rtt_ms: number | null, 
/**
 * Latest clock offset (client - server), ms.
 */
offset_ms: number | null, 
/**
 * Ticks that found the seat's input queue empty (the last input was repeated).
 */
input_starved: number, 
/**
 * Inputs dropped unapplied (the queue ran past its bound).
 */
input_skipped: number, 
/**
 * Inputs queued after the latest tick.
 */
input_queue: number, 
/**
 * How long before its tick's beat the input applied at the latest tick arrived, ms
 * (null: that tick applied none). The client keeps it a few ms above 0.
 */
input_lead_ms: number | null, 
/**
 * An artificial seat's decision times, measured in the server (absent for humans).
 */
decisions?: DecisionHealth, };

export type DecisionHealth = { 
/**
 * Calls at decision ticks.
 */
calls: number, 
/**
 * Calls that did the policy's work, the ones timed below: every call of a heuristic
 * and of `plan` (its on-tick work: a poll for the plan's answer or a plan's start),
 * a learned policy's inferences only (a `corral-obs-v2` model keeps its target
 * without one between its decision events).
 */
decisions: number, 
/**
 * Their median, µs (upper edge of its bucket, each at most 3 % wide).
 */
p50_us: number, 
/**
 * Their 99th percentile, µs (the same bound).
 */
p99_us: number, 
/**
 * The slowest, µs.
 */
max_us: number, 
/**
 * `plan`: its plans, run off the tick on a thread of their own.
 */
plan?: PlanHealth, };

export type PlanHealth = { 
/**
 * Plans finished (in time or not).
 */
plans: number, 
/**
 * Their median, ms.
 */
p50_ms: number, 
/**
 * Their 99th percentile, ms.
 */
p99_ms: number, 
/**
 * The longest, ms.
 */
max_ms: number, 
/**
 * Plans whose answer missed the 1 s deadline (dropped; the herder kept its target).
 */
missed: number, };

export type TrialHealth = { 
/**
 * Trial id.
 */
trial_id: number, 
/**
 * Outcome.
 */
outcome: string, 
/**
 * Ticks stepped.
 */
ticks: number, };

export type Lateness = { 
/**
 * Median.
 */
p50_ms: number, 
/**
 * 99th percentile (an upper bound: the edge of its 50 µs bucket).
 */
p99_ms: number, 
/**
 * Worst.
 */
max_ms: number, 
/**
 * Ticks measured.
 */
ticks: number, };

export type RoomHealthView = { 
/**
 * The room.
 */
room_id: number, 
/**
 * Its kind.
 */
kind: string, 
/**
 * Its phase.
 */
phase: Phase, 
/**
 * The current trial (0-based).
 */
trial_index: number, 
/**
 * Trials in its run.
 */
n_trials: number, 
/**
 * It has finished.
 */
finished: boolean, 
/**
 * Why it finished (`all_trials_done`, `grace_expired`, `server_shutdown`).
 */
end_reason: string | null, 
/**
 * Tick lateness.
 */
lateness: Lateness, 
/**
 * Seats, by herder slot.
 */
seats: Array<SeatHealth>, 
/**
 * Trials run.
 */
trials: Array<TrialHealth>, };

export type LoggedTrial = { 
/**
 * Trial id.
 */
trial_id: number, 
/**
 * Tick rows written.
 */
tick_rows: number, 
/**
 * First tick written.
 */
min_tick: number | null, 
/**
 * Last tick written.
 */
max_tick: number | null, };

export type RoomDetail = { 
/**
 * Per trial, what the log holds.
 */
logged: Array<LoggedTrial>, 
/**
 * Store commands waiting for the writer (the `corral_writer_backlog` gauge).
 */
writer_backlog: number, 
/**
 * The room.
 */
room_id: number, 
/**
 * Its kind.
 */
kind: string, 
/**
 * Its phase.
 */
phase: Phase, 
/**
 * The current trial (0-based).
 */
trial_index: number, 
/**
 * Trials in its run.
 */
n_trials: number, 
/**
 * It has finished.
 */
finished: boolean, 
/**
 * Why it finished (`all_trials_done`, `grace_expired`, `server_shutdown`).
 */
end_reason: string | null, 
/**
 * Tick lateness.
 */
lateness: Lateness, 
/**
 * Seats, by herder slot.
 */
seats: Array<SeatHealth>, 
/**
 * Trials run.
 */
trials: Array<TrialHealth>, };

export type AdminRoom = { 
/**
 * The token to watch it with.
 */
spectator_token: string, 
/**
 * What the room is for: `study`, `demo-flow`, `demo`, `admin`, `public`.
 */
purpose: string, 
/**
 * The study it runs for (participant rooms): its name.
 */
study: string | null, 
/**
 * The study block it runs: `name (kind)`.
 */
block: string | null, 
/**
 * The condition file it runs.
 */
conditions: string, 
/**
 * Per herder slot: the participant who holds it (pseudonymous id; study rooms), or
 * the AA policy.
 */
seat_labels: Array<string>, 
/**
 * The room.
 */
room_id: number, 
/**
 * Its kind.
 */
kind: string, 
/**
 * Its phase.
 */
phase: Phase, 
/**
 * The current trial (0-based).
 */
trial_index: number, 
/**
 * Trials in its run.
 */
n_trials: number, 
/**
 * It has finished.
 */
finished: boolean, 
/**
 * Why it finished (`all_trials_done`, `grace_expired`, `server_shutdown`).
 */
end_reason: string | null, 
/**
 * Tick lateness.
 */
lateness: Lateness, 
/**
 * Seats, by herder slot.
 */
seats: Array<SeatHealth>, 
/**
 * Trials run.
 */
trials: Array<TrialHealth>, };

export type FlowView = { 
/**
 * The current step (`consent`, `demographics`, `instructions`, `controls`, `lobby`,
 * `practice`, `trials`, `debrief`, `done`).
 */
step: string, 
/**
 * The steps this participant goes through, in order.
 */
steps: Array<string>, 
/**
 * The participant's language.
 */
language: string, 
/**
 * The study's languages.
 */
languages: Array<string>, 
/**
 * The pages' words (buttons, headings, the HUD).
 */
strings: { [key in string]?: string }, 
/**
 * The step's text, rendered (consent, questionnaire intro, instructions, lobby, debrief).
 */
html: string | null, 
/**
 * The consent text as written (Markdown).
 */
consent_text: string | null, 
/**
 * The questionnaire (its step only).
 */
questions: Array<QuestionView> | null, 
/**
 * During practice and trials: the break text, rendered.
 */
break_html: string | null, 
/**
 * At the debrief and the end: what ended the session, rendered.
 */
ending_html: string | null, 
/**
 * Whom to contact, a sentence.
 */
contact: string, 
/**
 * The seat token of the practice or trials room.
 */
seat_token: string | null, 
/**
 * Seconds waited in the lobby so far.
 */
lobby_waited_s: number | null, 
/**
 * The lobby's time limit, s.
 */
lobby_timeout_s: number, 
/**
 * How the session ended (`completed`, `declined`, `no_partner`, ...).
 */
outcome: string | null, 
/**
 * The completion code to show.
 */
completion_code: string | null, 
/**
 * Where to go at the end (Prolific participants only).
 */
redirect: string | null, 
/**
 * The consent page's facts (the study's title, lab, ethics approval, contact), as
 * (label, value) in the participant's language; empty elsewhere.
 */
consent_facts: Array<ConsentFact>, 
/**
 * The instructions page's outline of the trials to come and the scene to picture.
 */
trials_plan: TrialsPlan | null, };

export type ConsentFact = { label: string, value: string, };

export type TrialsPlan = { 
/**
 * Trials in all the session's blocks.
 */
trials: number, 
/**
 * The longest a trial may take, s.
 */
longest_s: number, 
/**
 * Some trials are played with a partner (the picture shows one).
 */
paired: boolean, 
/**
 * The field, as the game draws it.
 */
field: FieldInfo, };

export type QuestionKind = "number" | "choice" | "text";

export type QuestionView = { 
/**
 * Its key in the answers.
 */
id: string, 
/**
 * Its kind.
 */
type: QuestionKind, 
/**
 * The question.
 */
label: string, 
/**
 * A line under it.
 */
help: string | null, 
/**
 * `choice`: the options.
 */
options: Array<ChoiceView>, 
/**
 * `number`: lower bound.
 */
min: number | null, 
/**
 * `number`: upper bound.
 */
max: number | null, 
/**
 * `number`: whole numbers only.
 */
integer: boolean, 
/**
 * `text`: longest answer, characters.
 */
max_length: number, 
/**
 * Must be answered.
 */
required: boolean, 
/**
 * Offers "prefer not to say".
 */
prefer_not_to_say: boolean, };

export type ChoiceView = { 
/**
 * What is stored.
 */
value: string, 
/**
 * What is shown.
 */
label: string, };

export type StepAnswer = { "step": "consent", 
/**
 * Agrees.
 */
agree: boolean, } | { "step": "instructions" } | { "step": "controls", 
/**
 * The keys pressed.
 */
keys: Array<string>, 
/**
 * The mouse moved.
 */
mouse_moved: boolean, } | { "step": "debrief", 
/**
 * Free text (bounded by the server).
 */
comments: string | null, } | { "step": "language", 
/**
 * One of `FlowView::languages`.
 */
language: string, };

export type LoginRequest = { 
/**
 * Account name.
 */
name: string, 
/**
 * Password.
 */
password: string, };

export type AdminMe = { 
/**
 * Account name.
 */
name: string, 
/**
 * The session's CSRF token.
 */
csrf: string, };

export type LoggedOut = { 
/**
 * Always true.
 */
ok: boolean, };

export type ServerStatus = { 
/**
 * The database file and its WAL, bytes.
 */
db_bytes: number, 
/**
 * Free space on the database's disk (for this user), bytes; None where unknown.
 */
disk_free_bytes: number | null, 
/**
 * Growth of the database over the last hour (since start in the first hour), bytes
 * per hour; None in the first minute.
 */
db_growth_bytes_per_hour: number | null, 
/**
 * Free space under which the server warns (`--min-free-disk`), bytes.
 */
min_free_disk_bytes: number, 
/**
 * Free space is under the threshold: the admin page says so in red.
 */
disk_low: boolean, };

export type NewStudy = { 
/**
 * One of the shipped designs (`human-aa.toml`, ...).
 */
file: string | null, 
/**
 * Or a study file's text (TOML).
 */
toml: string | null, };

export type StudyCreated = { 
/**
 * Its id.
 */
study_id: number, 
/**
 * Its name.
 */
name: string, 
/**
 * Its link (`/join?study=ID`).
 */
link: string, };

export type StudySummary = { 
/**
 * Its id.
 */
study_id: number, 
/**
 * Its name.
 */
name: string, 
/**
 * The file it came from (`human-aa.toml`, `study.toml`).
 */
source: string, 
/**
 * When it was created (RFC 3339).
 */
created_at: string, 
/**
 * Participants so far.
 */
participants: number, 
/**
 * Its link (`/join?study=ID`).
 */
link: string, };

export type AaCondition = { 
/**
 * Its name (what the admin and the data call it; participants never see it).
 */
name: string, 
/**
 * The AA's policy (`sca`, `onnx:hs-drl`, ...).
 */
policy: string, };

export type Assignment = { 
/**
 * 0-based session number within the study.
 */
session: number, 
/**
 * The AA condition (index into `aa_conditions`), when there are any.
 */
aa_condition: number | null, 
/**
 * Player 1 and 2 swapped (the `{player}` files and the pair's seats).
 */
swap: boolean, 
/**
 * Per block: (condition file, trial ids in the order they are run).
 */
blocks: Array<[string, Array<number>]>, };

export type GivenAssignment = { 
/**
 * The participant.
 */
participant_id: number, 
/**
 * Their session number.
 */
session: number, 
/**
 * Their step now.
 */
step: string, 
/**
 * What they were given (null if the stored row is unreadable).
 */
assignment: Assignment | null, };

export type SlotView = { 
/**
 * Its id.
 */
slot_id: number, 
/**
 * Opens, unix s.
 */
starts_at: number, 
/**
 * Closes, unix s.
 */
ends_at: number, 
/**
 * Participants it takes.
 */
capacity: number, 
/**
 * Its link (`/join?slot=TOKEN`).
 */
link: string, };

export type StudyDetail = { 
/**
 * Its id.
 */
study_id: number, 
/**
 * The study file as parsed (every field of it).
 */
design: JsonValue, 
/**
 * Its AA conditions (what `Assignment::aa_condition` indexes).
 */
aa_conditions: Array<AaCondition>, 
/**
 * The assignments given, by session.
 */
assignments: Array<GivenAssignment>, 
/**
 * The next six sessions' assignments.
 */
upcoming: Array<Assignment>, 
/**
 * Its slots, by start.
 */
slots: Array<SlotView>, 
/**
 * Its link.
 */
link: string, };

export type NewSlot = { 
/**
 * Start, unix seconds (default: now).
 */
starts_at?: number, 
/**
 * Length, s.
 */
duration_s: number, 
/**
 * Participants it takes.
 */
capacity: number, };

export type EndRoom = { 
/**
 * Why (1 to 200 characters; logged with the `admin_ended` event and the audit log).
 */
reason: string, };

export type RoomMessage = { 
/**
 * What the participants read (1 to 280 characters, plain text).
 */
text: string, };

export type SlotCreated = { 
/**
 * Its id.
 */
slot_id: number, 
/**
 * Its link.
 */
link: string, };

export type PreviewPage = { 
/**
 * Which page (`consent`, `debrief (completed)`, ...).
 */
page: string, 
/**
 * What the participant's page is told there.
 */
view: FlowView, };

export type ParticipantCondition = { 
/**
 * Their session number.
 */
session: number, 
/**
 * Their AA condition's name.
 */
aa_condition: string | null, 
/**
 * Players swapped.
 */
swap: boolean, };

export type ParticipantAttention = { 
/**
 * Trials with a report.
 */
trials: number, 
/**
 * Of them, trials with a flag.
 */
flagged: number, 
/**
 * Every flag seen, once each (`hidden`, `blur`, `idle`, `pointer_lock`, `fps`).
 */
flags: Array<string>, 
/**
 * Time with the tab hidden, all trials together, s.
 */
hidden_s: number, };

export type ParticipantRow = { 
/**
 * Their id.
 */
participant_id: number, 
/**
 * `study` or `demo`.
 */
flow: string | null, 
/**
 * `link` or `prolific`.
 */
entry: string | null, 
/**
 * Their Prolific id.
 */
prolific_pid: string | null, 
/**
 * Their step now.
 */
step: string | null, 
/**
 * When they consented (RFC 3339).
 */
consent_at: string | null, 
/**
 * Their questionnaire answers, by question id.
 */
demographics: { [key in string]?: JsonValue } | null, 
/**
 * How the session ended.
 */
outcome: string | null, 
/**
 * Their completion code.
 */
completion_code: string | null, 
/**
 * When they came (RFC 3339).
 */
created_at: string | null, 
/**
 * When they finished (RFC 3339).
 */
ended_at: string | null, 
/**
 * Their language.
 */
language: string | null, 
/**
 * Their study.
 */
study_id: number | null, 
/**
 * The room they last played in.
 */
room_id: number | null, 
/**
 * Their study condition.
 */
condition: ParticipantCondition | null, 
/**
 * Their attention reports, summed (None before their first).
 */
attention: ParticipantAttention | null, };

export type TrialSummary = { 
/**
 * Its id.
 */
trial_id: number, 
/**
 * Its room.
 */
room_id: number, 
/**
 * Its index in the room's run.
 */
trial_index: number, 
/**
 * The condition file.
 */
condition_source: string, 
/**
 * The condition row's `trial_id`.
 */
condition_trial_id: number, 
/**
 * `running`, `contained`, `timeout`, `interrupted`.
 */
outcome: string, 
/**
 * Simulated duration, s.
 */
duration_s: number | null, 
/**
 * Ticks stepped.
 */
ticks: number | null, 
/**
 * Each herder's kind (`human`, `artificial`).
 */
herders: Array<string>, };

export type ReplayHerder = [number, number, number, number, number, number | null, number | null];

export type ReplayTarget = [number, number, number, number, boolean];

export type ReplayTick = [number, Array<ReplayHerder>, Array<ReplayTarget>];

export type ReplayEvent = { 
/**
 * The tick it happened at (none: between ticks).
 */
tick: number | null, 
/**
 * Its kind (`contained`, `target_changed`, ...).
 */
kind: string, 
/**
 * Its data.
 */
data: JsonValue, };

export type TrialReplay = { 
/**
 * Its id.
 */
trial_id: number, 
/**
 * Its room.
 */
room_id: number, 
/**
 * The condition file.
 */
condition_source: string, 
/**
 * The condition row's `trial_id`.
 */
condition_trial_id: number, 
/**
 * Its outcome.
 */
outcome: string, 
/**
 * Simulated duration, s.
 */
duration_s: number | null, 
/**
 * Each herder's kind.
 */
herders: Array<string>, 
/**
 * Simulation step, s (a tick's length).
 */
dt: number, 
/**
 * The field it was played on.
 */
field: FieldInfo, 
/**
 * Every logged tick, in order.
 */
ticks: Array<ReplayTick>, 
/**
 * Its events, in order.
 */
events: Array<ReplayEvent>, };

export type AuditEntry = { 
/**
 * Its id.
 */
id: number, 
/**
 * Who (none: the server or an anonymous caller).
 */
admin_id: number | null, 
/**
 * When (RFC 3339).
 */
at: string, 
/**
 * What (`login`, `study_created`, ...).
 */
action: string, 
/**
 * Its details.
 */
detail: JsonValue, };

export type DecisionTimes = { 
/**
 * Median.
 */
p50: number, 
/**
 * 99th percentile.
 */
p99: number, };

export type Evaluation = { 
/**
 * Trials run.
 */
trials: number | null, 
/**
 * Share of trials with every TA contained.
 */
success_rate: number | null, 
/**
 * Median completion time, s.
 */
median_completion_s: number | null, 
/**
 * Share of decisions the SCA heuristic would have made too.
 */
sca_agreement: number | null, };

export type ModelSummary = { 
/**
 * How it was trained (`training.mode`).
 */
training_mode: string | null, 
/**
 * Training steps (`training.steps`).
 */
training_steps: number | null, 
/**
 * Beside the SCA heuristic AA.
 */
partner_sca: Evaluation | null, 
/**
 * Beside itself.
 */
partner_self: Evaluation | null, };

export type ModelView = { 
/**
 * `onnx:NAME`.
 */
policy: string, 
/**
 * SHA-256 of the ONNX file.
 */
sha256: string, 
/**
 * Decision time, measured at load.
 */
decision_us: DecisionTimes, 
/**
 * A `corral-obs-v2` model's keep-or-switch period between events, s (its card's);
 * `null` for a v1 model, which decides at every 0.25 s decision tick.
 */
decision_period_s: number | null, 
/**
 * The model card, whole.
 */
card: JsonValue, 
/**
 * What the admin's table shows of it.
 */
summary: ModelSummary, };

/** The questionnaire's answer: `{step: "demographics"}` and the answers by question id
 * (numbers, or strings: an option's value, text, "prefer not to say"). */
export type QuestionnaireAnswer = { step: "demographics" } & { [id: string]: string | number };

/** Anything `POST /api/participants/{token}` takes. */
export type FlowAnswer = StepAnswer | QuestionnaireAnswer;
