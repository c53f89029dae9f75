//! `corral-server`: everything with I/O — the `corral` binary's subcommands.
//!
//! # Layout
//! - [`admin`], [`admin_api`]: admin accounts, login, CSRF, audit; live rooms, trials, replay,
//!   participants, export zip.
//! - [`app`]: `serve` — wires store, rooms, routes; graceful shutdown.
//! - [`api`]: HTTP routes (rooms API, `/ws`, `/metrics`, demo page, web client).
//! - [`ws`]: one WebSocket connection: hello/token, inputs, pings, bad-client defences.
//! - [`clock`]: the shared 50 Hz beat (one high-resolution timer thread).
//! - [`room`]: a room task: the 50 Hz tick, trial lifecycle, pause/resume, logging.
//! - [`inputs`]: a seat's input queue: one input per tick, starvations and skips.
//! - [`health`]: per-room tick lateness, seats, RTT, input queues.
//! - [`store`]: SQLite (WAL, migrations, crash recovery) and the batched writer.
//! - [`metrics`]: Prometheus metrics.
//! - [`netcode`]: the browser's prediction and interpolation in Rust (for the bot).
//! - [`netem`]: `corral netem` — a TCP proxy adding delay, in-order jitter and stalls.
//! - [`participants`]: the participant flow (entry, consent, demographics, ..., completion).
//! - [`content`]: what participants read and answer (texts, questionnaire, endings, languages).
//! - [`bot`]: `corral bot` — headless DPMP participants over real WebSockets.
//! - [`simulate`], [`plot`], [`trials`]: `corral simulate` (headless trials, CSV, SVG).
//! - [`policies`]: AA policies by name: heuristics and ONNX models (loaded once, timed).
//! - [`export`], [`import`], [`unity`]: the log as files (tidy CSV, Unity layout, JSON lines,
//!   summary, events, participants, codebook) and original recordings back in.
//! - [`web`]: the web client embedded at build time (`build.rs`).
//! - [`conditions`]: the original condition files, embedded.
//! - [`limits`]: bounds, caps and per-address rate limits (`docs/security.md`).

pub mod admin;
pub mod admin_api;
pub mod api;
pub mod app;
pub mod bot;
pub mod clock;
pub mod codebook;
pub mod conditions;
pub mod content;
pub mod export;
pub mod health;
pub mod import;
pub mod inputs;
pub mod limits;
pub mod metrics;
pub mod netcode;
pub mod netem;
pub mod participants;
pub mod plot;
pub mod policies;
pub mod room;
pub mod simulate;
pub mod store;
pub mod studies;
pub mod table;
pub mod trials;
pub mod unity;
pub mod web;
pub mod ws;
