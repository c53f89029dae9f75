//! `corral bot`: headless participants in real WebSocket connections. Each opens (or
//! joins) a room, and herds with the DPMP model + SCA as its controller, over the wire:
//! it sees only snapshots and sends only keys and yaw, like a browser — and runs the
//! browser's netcode (`netcode.rs`: the input clock from a frame loop at `--fps`,
//! prediction, adaptive interpolation), optionally through an in-process `netem` link.
//! Prints per-room tick lateness (from the server), RTT, messages/s, missing tick rows
//! and CPU, and what a participant would have seen: own-herder corrections, partner
//! frozen frames and the longest freeze, input-to-server delay, starvations and skips;
//! and, for rooms with artificial herders (`--policy`, in turn), each AA's decision time
//! as the server measured it, with the rooms' lateness by policy.

use crate::cli::netcode;
use clap::Args;
use corral_protocol::{self as proto, ClientMsg, Phase, ServerMsg};
use corral_sim::world::{HerderKind, keys};
use corral_sim::{
    AaController, DpmpParams, Herder, Heuristic, PolicyKind, Scene, SelectionParams, TICK_HZ, TICK_MS, TICK_S, TargetAgent,
    TargetSelector, WorldParams,
};
use futures_util::{SinkExt, StreamExt};
use glam::DVec2;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

/// Arguments of `corral bot`.
#[derive(Args, Debug, Clone)]
pub struct BotArgs {
    /// The server's WebSocket base, e.g. ws://127.0.0.1:8080
    #[arg(long)]
    pub url: String,
    /// Rooms to open.
    #[arg(long, default_value_t = 1)]
    pub rooms: usize,
    /// How long to herd, s.
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Room kind (`human-human` = two bots per room, `solo`, `human-aa`).
    #[arg(long, default_value = "human-human")]
    pub kind: String,
    /// Condition file (embedded name) for the rooms.
    #[arg(long)]
    pub conditions: Option<String>,
    /// Trials, `1,4-6`.
    #[arg(long)]
    pub trials: Option<String>,
    /// Frames per second of the simulated browser (inputs are sent from its frame loop).
    #[arg(long, default_value_t = 60.0)]
    pub fps: f64,
    /// The bots' link to the server (an in-process `corral netem` when not clean).
    #[command(flatten)]
    pub link: crate::cli::netem::Conditions,
    /// Seconds of each trial's start left out of the netcode figures (default 0: from the
    /// first running frame, as the participant meets it).
    #[arg(long, default_value_t = 0.0)]
    pub settle: f64,
    /// The AA policy of the rooms' artificial seats (`--kind human-aa`); repeated, the
    /// rooms take them in turn (`--policy sca --policy onnx:hs-drl --policy plan`), and
    /// the summary compares them (`by_policy`).
    #[arg(long = "policy")]
    pub policies: Vec<String>,
    /// Open the rooms as this admin (`POST /api/admin/rooms`; the password is read from
    /// stdin or a prompt, as `corral admin create-user` reads it): needed for `plan`.
    #[arg(long)]
    pub admin: Option<String>,
}

/// The bot's herding controller: the server's AA controller
/// ([`corral_sim::AaController`]: SCA decisions on the same 12.5-tick clock, the same
/// pause after a contained target, the same DPMP step) run from the snapshots; it walks
/// (W) unless the stopping rule holds and faces the controller's heading.
pub struct BotController {
    selector: Heuristic,
    ctl: AaController,
    world: WorldParams,
    phi: f64,
    last_tick: Option<u64>,
}

impl Default for BotController {
    fn default() -> Self {
        Self::new()
    }
}

impl BotController {
    /// A controller for a new trial.
    pub fn new() -> Self {
        let sel = SelectionParams::default();
        let world = WorldParams::default();
        Self {
            selector: Heuristic::new(PolicyKind::Sca, &sel),
            ctl: AaController::new(DpmpParams::default(), &sel, world.dt),
            world,
            phi: 0.0,
            last_tick: None,
        }
    }

    /// The AA controller it runs (decision clock, heading rate, target).
    pub fn controller(&self) -> &AaController {
        &self.ctl
    }

    /// Keys and yaw for herder `me` after this snapshot.
    pub fn control(&mut self, tick: u64, herders: &[proto::HerderState], targets: &[proto::TargetState], me: usize) -> (u8, f64) {
        let hs: Vec<Herder> = herders
            .iter()
            .map(|h| Herder {
                kind: HerderKind::Human,
                pos: DVec2::new(h.x, h.y),
                heading: h.heading,
                vel: DVec2::new(h.vx, h.vy),
            })
            .collect();
        let ts: Vec<TargetAgent> = targets
            .iter()
            .map(|t| TargetAgent {
                pos: DVec2::new(t.x, t.y),
                vel: DVec2::new(t.vx, t.vy),
                contained: t.contained,
                settling: false,
            })
            .collect();
        // The ticks since the last snapshot (snapshots can be skipped): one controller
        // step each, on this snapshot's state.
        let steps = match self.last_tick {
            None => {
                self.phi = hs[me].heading;
                1
            }
            Some(l) => tick.saturating_sub(l).clamp(1, TICK_HZ as u64),
        };
        self.last_tick = Some(tick);
        // Table 6.1 step 3, then step 4, as the server's AAs.
        if let Some(t) = self.ctl.target()
            && ts.get(t).is_none_or(|t| t.contained)
        {
            self.ctl.release(tick);
        }
        if self.ctl.decision_due(tick) {
            let scene =
                Scene { herders: &hs, targets: &ts, me, tick, cz_radius: self.world.cz_radius, chasing: &[], controllers: &[] };
            let choice = self.selector.choose(&scene, self.ctl.target()).filter(|&t| t < ts.len() && !ts[t].contained);
            self.ctl.decided(tick, choice);
        }
        let positions: Vec<DVec2> = hs.iter().map(|h| h.pos).collect();
        let mut walking = false;
        for _ in 0..steps {
            let s = self.ctl.step(me, self.phi, &positions, &ts, &self.world);
            self.phi = s.heading;
            walking = s.walking;
        }
        (if walking { keys::W } else { 0 }, self.phi)
    }
}

#[derive(Default)]
struct Counters {
    messages: AtomicU64,
    snapshots: AtomicU64,
    inputs: AtomicU64,
    errors: AtomicU64,
}

/// What one bot connection saw.
#[derive(Debug, Default, Clone)]
struct ConnReport {
    rtt_ms: Vec<f64>,
    trials_ended: u32,
    error: Option<String>,
    /// Per drawn frame while running: the own-herder correction, m.
    corrections: Vec<f64>,
    /// Per drawn frame while running with a moving partner: drawn frozen or not.
    partner_frames: u64,
    partner_frozen: u64,
    /// Longest run of frozen partner frames, ms.
    longest_freeze_ms: f64,
    /// Input sent -> applied by the room (ack seen minus half the round trip), ms.
    input_delay_ms: Vec<f64>,
}

/// The browser's netcode state of one connection.
struct Client {
    predictor: Option<netcode::Predictor>,
    input_clock: netcode::InputClock,
    buffer: netcode::SnapshotBuffer,
    tick_clock: netcode::TickClock,
    delay: netcode::AdaptiveDelay,
    running_since: Option<Instant>,
    last_partner: Option<(f64, f64)>,
    freeze_started: Option<f64>,
    frame_correction: f64,
    last_frame_ms: f64,
    sent: std::collections::VecDeque<(u32, f64)>,
    last_ack: u32,
}

impl Client {
    fn new() -> Self {
        Self {
            predictor: None,
            input_clock: Default::default(),
            buffer: Default::default(),
            tick_clock: Default::default(),
            delay: Default::default(),
            running_since: None,
            last_partner: None,
            freeze_started: None,
            frame_correction: 0.0,
            last_frame_ms: 0.0,
            sent: Default::default(),
            last_ack: 0,
        }
    }
}

async fn run_bot(ws_url: String, token: String, until: Instant, counters: Arc<Counters>, fps: f64, settle: f64) -> ConnReport {
    let mut report = ConnReport::default();
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default().read_buffer_size(8192).write_buffer_size(0);
    let (mut ws, _) = match tokio_tungstenite::connect_async_with_config(&ws_url, Some(config), true).await {
        Ok(x) => x,
        Err(e) => {
            report.error = Some(format!("connect: {e}"));
            return report;
        }
    };
    let hello = ClientMsg::Hello { version: proto::PROTOCOL_VERSION.into(), token }.encode();
    if ws.send(Message::Text(hello.into())).await.is_err() {
        report.error = Some("send hello failed".into());
        return report;
    }
    let mut me: Option<usize> = None;
    let mut ctrl = BotController::new();
    let mut seq = 0u32;
    let mut steer = (0u8, 0.0f64);
    let mut running = false;
    let mut n_herders = 0usize;
    let mut c = Client::new();
    let t0 = Instant::now();
    let now_ms = || t0.elapsed().as_secs_f64() * 1e3;
    let mut frames = tokio::time::interval(Duration::from_secs_f64(1.0 / fps.clamp(1.0, 240.0)));
    frames.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_rtt = 0.0;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let msg = tokio::select! {
            m = tokio::time::timeout(left, ws.next()) => m,
            _ = frames.tick() => {
                // A frame: the inputs due (a burst after a slow frame), then the drawing.
                let now = now_ms();
                let n = c.input_clock.due(now);
                if let (Some(_), true, Some(p)) = (me, running, c.predictor.as_mut()) {
                    for _ in 0..n {
                        seq += 1;
                        let input = ClientMsg::Input { seq, keys: steer.0, yaw: steer.1 }.encode();
                        if ws.send(Message::Text(input.into())).await.is_err() {
                            break;
                        }
                        p.apply_local(netcode::PendingInput { seq, keys: steer.0, yaw: steer.1 });
                        c.input_clock.sent(seq);
                        c.sent.push_back((seq, now));
                        counters.inputs.fetch_add(1, Ordering::Relaxed);
                    }
                }
                draw_frame(&mut c, &mut report, me, n_herders, running, now, settle);
                continue;
            }
        };
        let msg = match msg {
            Err(_) => break,
            Ok(None) => break,
            Ok(Some(Err(e))) => {
                report.error = Some(e.to_string());
                break;
            }
            Ok(Some(Ok(m))) => m,
        };
        let decoded = match &msg {
            Message::Text(text) => ServerMsg::decode(text),
            Message::Binary(b) => ServerMsg::decode_binary(b),
            _ => continue,
        };
        counters.messages.fetch_add(1, Ordering::Relaxed);
        match decoded {
            Ok(ServerMsg::Welcome { herder, field, next_seq, .. }) => {
                me = herder.map(|h| h as usize);
                seq = next_seq.saturating_sub(1);
                c.predictor = Some(netcode::Predictor::new(field));
                c.input_clock.reset();
            }
            Ok(ServerMsg::TrialStart { herders, .. }) => {
                ctrl = BotController::new();
                n_herders = herders.len();
                // As the browser does: a new world, and the countdown teaches the clock
                // again; the interpolation delay keeps what it learnt of the link.
                c.buffer.clear();
                c.tick_clock.reset();
                c.input_clock.reset();
                if let Some(p) = c.predictor.as_mut() {
                    p.reset();
                }
            }
            Ok(ServerMsg::TrialEnd { .. }) => report.trials_ended += 1,
            Ok(ServerMsg::Snapshot { tick, phase, herders, targets, acks, leads_us, phase_left_s, .. }) => {
                counters.snapshots.fetch_add(1, Ordering::Relaxed);
                let now = now_ms();
                let was_running = running;
                running = phase == Phase::Running;
                if running && !was_running {
                    c.running_since = Some(Instant::now());
                    c.input_clock.reset();
                } else if !running {
                    c.running_since = None;
                }
                n_herders = herders.len();
                let values: Vec<f64> = herders.iter().flat_map(|h| [h.x, h.y, h.vx, h.vy]).collect();
                let at = netcode::timeline_tick(phase, tick, phase_left_s);
                c.buffer.push(at.unwrap_or(tick as i64), values);
                if let Some(at) = at {
                    let late = c.tick_clock.observe(at, now);
                    c.delay.observe(late, now);
                }
                if let Some(me) = me {
                    if let Some(p) = c.predictor.as_mut() {
                        let lead = leads_us.get(me).copied().unwrap_or(0);
                        let ahead = p.reconcile((herders[me].x, herders[me].y), acks[me], lead);
                        if ahead > 0 {
                            // The room repeated our last input for ticks not sent yet: skip them.
                            seq = seq.max(acks[me]);
                            c.input_clock.skip(ahead);
                        }
                        c.frame_correction = c.frame_correction.max(p.last_error);
                    }
                    if running {
                        steer = ctrl.control(tick, &herders, &targets, me);
                        if let Some(&lead) = leads_us.get(me) {
                            c.input_clock.observe_lead(acks[me], lead, now);
                        }
                        let ack = acks[me];
                        if ack != c.last_ack {
                            while let Some(&(s, at)) = c.sent.front() {
                                if s > ack {
                                    break;
                                }
                                c.sent.pop_front();
                                if s == ack && settled(&c, settle) {
                                    report.input_delay_ms.push(now - at - last_rtt / 2.0);
                                }
                            }
                            c.last_ack = ack;
                        }
                    }
                }
            }
            Ok(ServerMsg::Ping { server_time_ms, last_rtt_ms }) => {
                if let Some(r) = last_rtt_ms {
                    report.rtt_ms.push(r);
                    last_rtt = r;
                }
                let now = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs_f64() * 1e3)
                    .unwrap_or(0.0);
                let pong = ClientMsg::Pong { server_time_ms, client_time_ms: now }.encode();
                let _ = ws.send(Message::Text(pong.into())).await;
            }
            Ok(ServerMsg::Error { message, fatal, .. }) => {
                counters.errors.fetch_add(1, Ordering::Relaxed);
                if fatal {
                    report.error = Some(message);
                    break;
                }
            }
            Ok(_) => {}
            Err(e) => report.error = Some(format!("undecodable server message: {e}")),
        }
    }
    let _ = ws.close(None).await;
    report
}

fn settled(c: &Client, settle: f64) -> bool {
    c.running_since.is_some_and(|t| t.elapsed().as_secs_f64() >= settle)
}

/// One drawn frame: the own-herder correction since the last frame, and whether the
/// partner (the first other herder) was drawn where it was in the frame before while it
/// was moving at the moment drawn (its interpolated speed there, or the newest
/// snapshot's when the buffer ran dry): a partner that stood then (before its first
/// step) is not frozen, as in the web client.
fn draw_frame(c: &mut Client, r: &mut ConnReport, me: Option<usize>, n_herders: usize, running: bool, now: f64, settle: f64) {
    let elapsed = (now - c.last_frame_ms) / TICK_MS;
    c.last_frame_ms = now;
    let delay = c.delay.advance(elapsed);
    let drawn =
        c.tick_clock.now(now).and_then(|t| c.buffer.sample_at(t - delay, netcode::EXTRAPOLATION_TICKS, TICK_S)).and_then(|v| {
            let other = (0..n_herders).find(|h| Some(*h) != me)?;
            Some(((*v.get(4 * other)?, *v.get(4 * other + 1)?), v.get(4 * other + 2)?.hypot(*v.get(4 * other + 3)?) > 0.01))
        });
    let measured = running && settled(c, settle);
    if measured {
        if me.is_some() {
            r.corrections.push(c.frame_correction);
        }
        if let Some((p, true)) = drawn {
            r.partner_frames += 1;
            if c.last_partner == Some(p) {
                r.partner_frozen += 1;
                let start = *c.freeze_started.get_or_insert(now);
                r.longest_freeze_ms = r.longest_freeze_ms.max(now - start);
            } else {
                c.freeze_started = None;
            }
        }
    } else {
        c.freeze_started = None;
    }
    c.frame_correction = 0.0;
    c.last_partner = drawn.map(|(p, _)| p);
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// An artificial seat's decision times in a room's line.
#[derive(Debug, Serialize)]
struct AaLine {
    herder: u32,
    #[serde(flatten)]
    times: proto::http::DecisionHealth,
}

/// One room's line of the report.
#[derive(Debug, Serialize)]
struct RoomLine {
    room_id: i64,
    /// The AA policy the room was opened with (`--policy`).
    #[serde(skip_serializing_if = "Option::is_none")]
    policy: Option<String>,
    /// Its artificial seats' decision times (the server's health).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    decisions: Vec<AaLine>,
    trials_ended: u32,
    lateness_p50_ms: f64,
    lateness_p99_ms: f64,
    lateness_max_ms: f64,
    ticks: u64,
    tick_rows: i64,
    missing_tick_rows: i64,
}

/// The closing summary (the last line `corral bot` prints).
#[derive(Debug, Serialize)]
pub struct Summary {
    pub summary: bool,
    pub rooms: usize,
    pub connections: usize,
    pub duration_s: f64,
    pub messages_per_s: f64,
    pub inputs_per_s: f64,
    pub rtt_p50_ms: f64,
    pub rtt_p99_ms: f64,
    pub lateness_p99_ms_worst_room: f64,
    pub lateness_max_ms: f64,
    pub missing_tick_rows: i64,
    pub connection_errors: usize,
    pub server_cpu_seconds_per_room_second: Option<f64>,
    /// Frame rate of the simulated browsers.
    pub fps: f64,
    /// The bots' link.
    pub link: crate::cli::netem::Conditions,
    /// Drawn frames measured (running, after the settling time), all bots.
    pub frames_measured: usize,
    /// Own-herder correction per drawn frame while running, cm.
    pub correction_p50_cm: f64,
    pub correction_p99_cm: f64,
    pub correction_max_cm: f64,
    /// Share of drawn frames with an own-herder correction over 1 cm, %.
    pub frames_corrected_over_1cm_pct: f64,
    /// Share of drawn frames with the partner moving in which it was drawn frozen, %.
    pub partner_frozen_pct: f64,
    /// Longest run of frozen partner frames, ms.
    pub longest_freeze_ms: f64,
    /// Input sent -> applied (the ack's arrival minus half the round trip), ms.
    pub input_delay_p50_ms: f64,
    pub input_delay_p99_ms: f64,
    /// Starved ticks and skipped inputs over every seat (room health).
    pub input_starved_ticks: u64,
    pub input_skipped: u64,
    /// Rooms with artificial seats, by AA policy (`--policy`): decision times and lateness.
    pub by_policy: Vec<PolicyLine>,
}

/// The rooms of one AA policy in the summary: decision times of their artificial seats
/// (median of the rooms' medians, the worst room's p99 and max) and the rooms' tick
/// lateness (the same way), so policies compare within one run.
#[derive(Debug, Serialize)]
pub struct PolicyLine {
    pub policy: String,
    pub rooms: usize,
    /// `choose` calls at decision ticks, and those that did the policy's work (timed).
    pub calls: u64,
    pub decisions: u64,
    pub decision_p50_us: f64,
    pub decision_p99_us: f64,
    pub decision_max_us: f64,
    /// `plan`: plans finished, their duration off the tick, and deadlines missed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plans: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_p50_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_p99_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan_max_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plans_missed: Option<u64>,
    pub lateness_p50_ms: f64,
    pub lateness_p99_ms: f64,
    pub lateness_max_ms: f64,
}

/// The summary's lines by policy, from the rooms' lines.
fn by_policy(lines: &[RoomLine]) -> Vec<PolicyLine> {
    let mut names: Vec<&str> = Vec::new();
    for l in lines.iter().filter(|l| !l.decisions.is_empty()) {
        let name = l.policy.as_deref().unwrap_or("sca");
        if !names.contains(&name) {
            names.push(name);
        }
    }
    let median = |mut v: Vec<f64>| quantile(&mut v, 0.5);
    let worst = |v: Vec<f64>| v.into_iter().fold(f64::NAN, f64::max);
    names
        .into_iter()
        .map(|name| {
            let rooms: Vec<&RoomLine> =
                lines.iter().filter(|l| !l.decisions.is_empty() && l.policy.as_deref().unwrap_or("sca") == name).collect();
            let aas: Vec<&proto::http::DecisionHealth> =
                rooms.iter().flat_map(|l| l.decisions.iter().map(|a| &a.times)).collect();
            let plans: Vec<&proto::http::PlanHealth> = aas.iter().filter_map(|a| a.plan.as_ref()).collect();
            let of_plans = |f: fn(&proto::http::PlanHealth) -> f64| {
                (!plans.is_empty()).then(|| plans.iter().map(|p| f(p)).collect::<Vec<_>>())
            };
            PolicyLine {
                policy: name.to_string(),
                rooms: rooms.len(),
                calls: aas.iter().map(|a| a.calls).sum(),
                decisions: aas.iter().map(|a| a.decisions).sum(),
                decision_p50_us: median(aas.iter().map(|a| a.p50_us).collect()),
                decision_p99_us: worst(aas.iter().map(|a| a.p99_us).collect()),
                decision_max_us: worst(aas.iter().map(|a| a.max_us).collect()),
                plans: (!plans.is_empty()).then(|| plans.iter().map(|p| p.plans).sum()),
                plan_p50_ms: of_plans(|p| p.p50_ms).map(median),
                plan_p99_ms: of_plans(|p| p.p99_ms).map(worst),
                plan_max_ms: of_plans(|p| p.max_ms).map(worst),
                plans_missed: (!plans.is_empty()).then(|| plans.iter().map(|p| p.missed).sum()),
                lateness_p50_ms: median(rooms.iter().map(|l| l.lateness_p50_ms).collect()),
                lateness_p99_ms: worst(rooms.iter().map(|l| l.lateness_p99_ms).collect()),
                lateness_max_ms: worst(rooms.iter().map(|l| l.lateness_max_ms).collect()),
            }
        })
        .collect()
}

/// Logs in as admin `name`: the session cookie and its CSRF token.
async fn admin_login(http: &reqwest::Client, base: &str, name: &str) -> anyhow::Result<(String, String)> {
    let password = crate::cli::admin::read_password()?;
    let resp = http
        .post(format!("{base}/api/admin/login"))
        .json(&serde_json::json!({ "name": name, "password": password }))
        .send()
        .await?;
    let status = resp.status();
    let cookie =
        resp.headers().get("set-cookie").and_then(|v| v.to_str().ok()).and_then(|v| v.split(';').next()).map(str::to_string);
    let body: serde_json::Value = resp.json().await?;
    match (status.is_success(), cookie, body["csrf"].as_str()) {
        (true, Some(cookie), Some(csrf)) => Ok((cookie, csrf.to_string())),
        _ => anyhow::bail!("admin login refused: {}", body["error"]),
    }
}

fn http_base(ws_url: &str) -> String {
    let base = ws_url.trim_end_matches('/').trim_end_matches("/ws");
    base.replacen("ws://", "http://", 1).replacen("wss://", "https://", 1)
}

async fn server_cpu(http: &reqwest::Client, base: &str) -> Option<f64> {
    let text = http.get(format!("{base}/metrics")).send().await.ok()?.text().await.ok()?;
    text.lines().find(|l| l.starts_with("corral_process_cpu_seconds "))?.split_whitespace().nth(1)?.parse().ok()
}

/// Runs `corral bot`: one JSON line per room, then the summary.
pub async fn run(args: BotArgs) -> anyhow::Result<()> {
    let summary = measure(args, true).await?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// Runs the bots and returns the summary (`print`: the per-room lines and a progress bar).
pub async fn measure(args: BotArgs, print: bool) -> anyhow::Result<Summary> {
    let base = http_base(&args.url);
    let mut ws_url = format!("{}/ws", args.url.trim_end_matches('/').trim_end_matches("/ws"));
    if !args.link.is_clean() {
        // The bots reach the server through an in-process link with these conditions.
        let host = ws_url.trim_start_matches("ws://").split('/').next().unwrap_or_default().to_string();
        let upstream = tokio::net::lookup_host(&host).await?.next().ok_or_else(|| anyhow::anyhow!("cannot resolve {host}"))?;
        let proxy = crate::cli::netem::spawn("127.0.0.1:0", upstream, args.link, 1).await?;
        ws_url = format!("ws://{proxy}/ws");
    }
    let http = reqwest::Client::new();
    let admin = match &args.admin {
        Some(name) => Some(admin_login(&http, &base, name).await?),
        None => None,
    };
    let mut rooms = Vec::new();
    let mut policies = Vec::new();
    for i in 0..args.rooms {
        let mut req = serde_json::json!({ "kind": args.kind, "repeat": true, "countdown_s": 1.0, "inter_trial_s": 1.0 });
        let policy = (!args.policies.is_empty()).then(|| args.policies[i % args.policies.len()].clone());
        if let Some(p) = &policy {
            req["policy"] = p.clone().into();
        }
        policies.push(policy);
        if let Some(c) = &args.conditions {
            req["conditions"] = c.clone().into();
        }
        if let Some(t) = &args.trials {
            req["trials"] = t.clone().into();
        }
        let resp = match &admin {
            Some((cookie, csrf)) => {
                http.post(format!("{base}/api/admin/rooms")).header("cookie", cookie).header("x-csrf-token", csrf)
            }
            None => http.post(format!("{base}/api/rooms")),
        }
        .json(&req)
        .send()
        .await?;
        let status = resp.status();
        let body: serde_json::Value = resp.json().await?;
        if !status.is_success() {
            anyhow::bail!("the server refused to open a room: {}", body["error"]);
        }
        rooms.push(body);
    }
    let cpu_before = server_cpu(&http, &base).await;
    let started = Instant::now();
    let until = started + Duration::from_secs_f64(args.duration);
    let counters = Arc::new(Counters::default());
    let mut tasks = Vec::new();
    for room in &rooms {
        let id = room["room_id"].as_i64().unwrap_or_default();
        for seat in room["seats"].as_array().into_iter().flatten() {
            if let Some(token) = seat["token"].as_str() {
                let fut = run_bot(ws_url.clone(), token.to_string(), until, counters.clone(), args.fps, args.settle);
                tasks.push((id, tokio::spawn(fut)));
            }
        }
    }
    let bar = if print { ProgressBar::new(args.duration.ceil() as u64) } else { ProgressBar::hidden() };
    bar.set_style(ProgressStyle::with_template("{bar:40} {pos}/{len} s  {msg}")?);
    while Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(500)).await;
        let el = started.elapsed().as_secs_f64();
        bar.set_position(el as u64);
        bar.set_message(format!("{} conns, {:.0} msg/s in", tasks.len(), counters.messages.load(Ordering::Relaxed) as f64 / el));
    }
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let cpu_after = server_cpu(&http, &base).await;
    let n_conn = tasks.len();
    let mut reports: Vec<(i64, ConnReport)> = Vec::new();
    for (id, t) in tasks {
        reports.push((id, t.await.unwrap_or_default()));
    }
    // Let the writer commit the last batch before counting rows.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let mut lines = Vec::new();
    let (mut starved, mut skipped) = (0u64, 0u64);
    let mut all_rtt: Vec<f64> = reports.iter().flat_map(|(_, r)| r.rtt_ms.iter().copied()).collect();
    for (room, policy) in rooms.iter().zip(&policies) {
        let id = room["room_id"].as_i64().unwrap_or_default();
        let d: serde_json::Value = http.get(format!("{base}/api/rooms/{id}")).send().await?.json().await?;
        let ended: std::collections::HashMap<i64, u64> = d["trials"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|t| (t["trial_id"].as_i64().unwrap_or(0), t["ticks"].as_u64().unwrap_or(0)))
            .collect();
        let mut rows = 0;
        let mut missing = 0;
        for l in d["logged"].as_array().into_iter().flatten() {
            let (n, max) = (l["tick_rows"].as_i64().unwrap_or(0), l["max_tick"].as_i64());
            rows += n;
            // An ended trial must hold ticks 0..=ticks; a running one 0..=max, no gaps.
            let expected = match ended.get(&l["trial_id"].as_i64().unwrap_or(-1)) {
                Some(&ticks) => ticks as i64 + 1,
                None => max.map_or(0, |m| m + 1),
            };
            missing += expected - n;
        }
        let mut decisions = Vec::new();
        for seat in d["seats"].as_array().into_iter().flatten() {
            starved += seat["input_starved"].as_u64().unwrap_or(0);
            skipped += seat["input_skipped"].as_u64().unwrap_or(0);
            if let Some(times) = seat.get("decisions").and_then(|t| serde_json::from_value(t.clone()).ok()) {
                decisions.push(AaLine { herder: seat["herder"].as_u64().unwrap_or(0) as u32, times });
            }
        }
        let lat = &d["lateness"];
        let line = RoomLine {
            room_id: id,
            policy: policy.clone(),
            decisions,
            trials_ended: ended.len() as u32,
            lateness_p50_ms: lat["p50_ms"].as_f64().unwrap_or(f64::NAN),
            lateness_p99_ms: lat["p99_ms"].as_f64().unwrap_or(f64::NAN),
            lateness_max_ms: lat["max_ms"].as_f64().unwrap_or(f64::NAN),
            ticks: lat["ticks"].as_u64().unwrap_or(0),
            tick_rows: rows,
            missing_tick_rows: missing,
        };
        if print {
            println!("{}", serde_json::to_string(&line)?);
        }
        lines.push(line);
    }
    let errors: Vec<&String> = reports.iter().filter_map(|(_, r)| r.error.as_ref()).collect();
    for e in errors.iter().take(5) {
        eprintln!("bot connection error: {e}");
    }
    let mut corrections: Vec<f64> = reports.iter().flat_map(|(_, r)| r.corrections.iter().copied()).collect();
    let over = corrections.iter().filter(|c| **c > 0.01).count() as f64 / corrections.len().max(1) as f64;
    let (pf, pn) = reports.iter().fold((0, 0), |(f, n), (_, r)| (f + r.partner_frozen, n + r.partner_frames));
    let mut delays: Vec<f64> = reports.iter().flat_map(|(_, r)| r.input_delay_ms.iter().copied()).collect();
    let summary = Summary {
        summary: true,
        rooms: rooms.len(),
        connections: n_conn,
        duration_s: wall,
        messages_per_s: counters.messages.load(Ordering::Relaxed) as f64 / wall,
        inputs_per_s: counters.inputs.load(Ordering::Relaxed) as f64 / wall,
        rtt_p50_ms: quantile(&mut all_rtt, 0.5),
        rtt_p99_ms: quantile(&mut all_rtt, 0.99),
        lateness_p99_ms_worst_room: lines.iter().map(|l| l.lateness_p99_ms).fold(0.0, f64::max),
        lateness_max_ms: lines.iter().map(|l| l.lateness_max_ms).fold(0.0, f64::max),
        missing_tick_rows: lines.iter().map(|l| l.missing_tick_rows).sum(),
        connection_errors: errors.len(),
        server_cpu_seconds_per_room_second: match (cpu_before, cpu_after) {
            (Some(a), Some(b)) if !rooms.is_empty() => Some((b - a) / wall / rooms.len() as f64),
            _ => None,
        },
        fps: args.fps,
        link: args.link,
        frames_measured: corrections.len(),
        correction_p50_cm: quantile(&mut corrections, 0.5) * 100.0,
        correction_p99_cm: quantile(&mut corrections, 0.99) * 100.0,
        correction_max_cm: corrections.iter().copied().fold(0.0, f64::max) * 100.0,
        frames_corrected_over_1cm_pct: over * 100.0,
        partner_frozen_pct: pf as f64 / pn.max(1) as f64 * 100.0,
        longest_freeze_ms: reports.iter().map(|(_, r)| r.longest_freeze_ms).fold(0.0, f64::max),
        input_delay_p50_ms: quantile(&mut delays, 0.5),
        input_delay_p99_ms: quantile(&mut delays, 0.99),
        input_starved_ticks: starved,
        input_skipped: skipped,
        by_policy: by_policy(&lines),
    };
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_sim::{Controller, HerderSetup, HumanInput, TrialSetup, World};

    fn states(w: &World) -> (Vec<proto::HerderState>, Vec<proto::TargetState>) {
        let h = w
            .herders()
            .iter()
            .map(|h| proto::HerderState { x: h.pos.x, y: h.pos.y, heading: h.heading, vx: h.vel.x, vy: h.vel.y })
            .collect();
        let t = w
            .targets()
            .iter()
            .map(|t| proto::TargetState { x: t.pos.x, y: t.pos.y, vx: t.vel.x, vy: t.vel.y, contained: t.contained })
            .collect();
        (h, t)
    }

    /// A bot driving a human slot of a real world from its states, as over the wire:
    /// it decides on the server AAs' 12.5-tick clock, pauses 1 s after a contained target,
    /// and herds both TAs in.
    #[test]
    fn the_bot_decides_on_the_aa_clock_and_herds() {
        let setup = TrialSetup {
            herders: vec![HerderSetup { pos: DVec2::new(-25.0, 10.0), heading: 0.0, controller: Controller::Human }],
            targets: vec![DVec2::new(-15.0, 12.0), DVec2::new(18.0, -10.0)],
            time_limit_s: 240.0,
            seed: 0,
        };
        let mut w = World::new(setup, WorldParams::default());
        let mut bot = BotController::new();
        let (mut decisions, mut releases) = (Vec::new(), Vec::new());
        let mut walked = 0;
        while w.outcome().is_none() {
            let tick = w.tick();
            let (hs, ts) = states(&w);
            let (before, held) = (bot.controller().clock().next_tick(), bot.controller().target());
            let (keys, yaw) = bot.control(tick, &hs, &ts, 0);
            let after = bot.controller().clock().next_tick();
            if held.is_some() && bot.controller().target().is_none() && after == tick + 50 {
                releases.push(tick);
            } else if after != before {
                decisions.push(tick);
            }
            walked += usize::from(keys == keys::W);
            w.set_input(0, HumanInput { keys, yaw });
            w.step();
        }
        assert_eq!(w.outcome(), Some(corral_sim::Outcome::Contained), "the bot herds both TAs in");
        assert_eq!(decisions[..8], [0, 13, 25, 38, 50, 63, 75, 88], "every 12.5 ticks from the start");
        assert_eq!(releases.len(), 1, "one release (the first TA contained; the second ends the trial)");
        let r = releases[0];
        let next = decisions.iter().find(|&&d| d > r).copied();
        assert_eq!(next, Some(r + 50), "the first decision after a release is 1 s later");
        assert!(walked > 500, "it walks ({walked} ticks)");
    }

    /// Snapshots can be skipped: a late one still gets the decision, and the clock keeps
    /// its beat.
    #[test]
    fn skipped_snapshots_keep_the_beat() {
        let h = proto::HerderState { x: -25.0, y: 10.0, heading: 0.0, vx: 0.0, vy: 0.0 };
        let t = proto::TargetState { x: -15.0, y: 12.0, vx: 0.0, vy: 0.0, contained: false };
        let mut bot = BotController::new();
        bot.control(0, std::slice::from_ref(&h), std::slice::from_ref(&t), 0);
        assert_eq!(bot.controller().target(), Some(0));
        assert_eq!(bot.controller().clock().next_tick(), 13);
        bot.control(30, std::slice::from_ref(&h), std::slice::from_ref(&t), 0);
        assert_eq!(bot.controller().clock().next_tick(), 38);
    }
}
