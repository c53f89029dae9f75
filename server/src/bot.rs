//! `corral bot`: headless participants in real WebSocket connections. Each opens (or
//! joins) a room, and herds with the DPMP model + SCA as its controller, over the wire:
//! it sees only snapshots and sends only keys and yaw, like a browser. Prints per-room
//! tick lateness (from the server), RTT, messages/s, missing tick rows and CPU.

use clap::Args;
use corral_protocol::{self as proto, ClientMsg, Phase, ServerMsg};
use corral_sim::dpmp::{heading_terms, predicted_rest_point};
use corral_sim::geom::wrap;
use corral_sim::world::{HerderKind, keys};
use corral_sim::{DpmpParams, Herder, Heuristic, PolicyKind, Scene, SelectionParams, TargetAgent, TargetSelector, WorldParams};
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
}

/// The bot's own herding controller: SCA decisions every 0.25 s and DPMP heading
/// dynamics integrated at the snapshot rate; walks (W) unless the stopping rule holds.
pub struct BotController {
    selector: Heuristic,
    dpmp: DpmpParams,
    world: WorldParams,
    phi: f64,
    rate: f64,
    target: Option<usize>,
    next_decision: u64,
    resume: u64,
    started: bool,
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
        Self {
            selector: Heuristic::new(PolicyKind::Sca, &sel),
            dpmp: DpmpParams::default(),
            world: WorldParams::default(),
            phi: 0.0,
            rate: 0.0,
            target: None,
            next_decision: 0,
            resume: 0,
            started: false,
            last_tick: None,
        }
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
        if !self.started {
            self.phi = hs[me].heading;
            self.started = true;
        }
        // Integrate over the ticks since the last snapshot (snapshots can be skipped).
        let steps = self.last_tick.map_or(1, |l| tick.saturating_sub(l).clamp(1, 50));
        self.last_tick = Some(tick);
        if let Some(t) = self.target
            && ts.get(t).is_none_or(|t| t.contained)
        {
            self.target = None;
            self.resume = tick + 50;
        }
        if tick >= self.next_decision && tick >= self.resume {
            let scene = Scene { herders: &hs, targets: &ts, me, tick, cz_radius: self.world.cz_radius, chasing: &[] };
            self.target = self.selector.choose(&scene, self.target).filter(|&t| t < ts.len());
            self.next_decision = tick + 12;
        }
        let Some(t) = self.target else { return (0, self.phi) };
        let pos = hs[me].pos;
        let dt = self.world.dt;
        for _ in 0..steps {
            let obstacles = ts
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != t)
                .map(|(_, x)| x.pos)
                .chain(hs.iter().enumerate().filter(|(i, _)| *i != me).map(|(_, h)| h.pos));
            let terms = heading_terms(pos, self.phi, self.rate, ts[t].pos, obstacles, &self.dpmp, &self.world);
            self.rate += terms.sum() * dt;
            self.phi = wrap(self.phi + self.rate * dt);
        }
        let positions: Vec<DVec2> = hs.iter().map(|h| h.pos).collect();
        let rest = predicted_rest_point(ts[t].pos, ts[t].vel, &positions, &self.world);
        let stop = rest.length() <= self.world.cz_radius - self.dpmp.stop_margin;
        (if stop { 0 } else { keys::W }, self.phi)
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
}

async fn run_bot(ws_url: String, token: String, until: Instant, counters: Arc<Counters>) -> ConnReport {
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
    loop {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        let msg = match tokio::time::timeout(left, ws.next()).await {
            Err(_) => break,
            Ok(None) => break,
            Ok(Some(Err(e))) => {
                report.error = Some(e.to_string());
                break;
            }
            Ok(Some(Ok(m))) => m,
        };
        let Message::Text(text) = msg else { continue };
        counters.messages.fetch_add(1, Ordering::Relaxed);
        match ServerMsg::decode(&text) {
            Ok(ServerMsg::Welcome { herder, .. }) => me = herder.map(|h| h as usize),
            Ok(ServerMsg::TrialStart { .. }) => ctrl = BotController::new(),
            Ok(ServerMsg::TrialEnd { .. }) => report.trials_ended += 1,
            Ok(ServerMsg::Snapshot { tick, phase, herders, targets, .. }) => {
                counters.snapshots.fetch_add(1, Ordering::Relaxed);
                if let (Some(me), Phase::Running) = (me, phase) {
                    let (k, yaw) = ctrl.control(tick, &herders, &targets, me);
                    seq += 1;
                    let input = ClientMsg::Input { seq, keys: k, yaw }.encode();
                    if ws.send(Message::Text(input.into())).await.is_err() {
                        break;
                    }
                    counters.inputs.fetch_add(1, Ordering::Relaxed);
                }
            }
            Ok(ServerMsg::Ping { server_time_ms, last_rtt_ms }) => {
                if let Some(r) = last_rtt_ms {
                    report.rtt_ms.push(r);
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

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// One room's line of the report.
#[derive(Debug, Serialize)]
struct RoomLine {
    room_id: i64,
    trials_ended: u32,
    lateness_p50_ms: f64,
    lateness_p99_ms: f64,
    lateness_max_ms: f64,
    ticks: u64,
    tick_rows: i64,
    missing_tick_rows: i64,
}

/// The closing summary.
#[derive(Debug, Serialize)]
struct Summary {
    summary: bool,
    rooms: usize,
    connections: usize,
    duration_s: f64,
    messages_per_s: f64,
    inputs_per_s: f64,
    rtt_p50_ms: f64,
    rtt_p99_ms: f64,
    lateness_p99_ms_worst_room: f64,
    lateness_max_ms: f64,
    missing_tick_rows: i64,
    connection_errors: usize,
    server_cpu_seconds_per_room_second: Option<f64>,
}

fn http_base(ws_url: &str) -> String {
    let base = ws_url.trim_end_matches('/').trim_end_matches("/ws");
    base.replacen("ws://", "http://", 1).replacen("wss://", "https://", 1)
}

async fn server_cpu(http: &reqwest::Client, base: &str) -> Option<f64> {
    let text = http.get(format!("{base}/metrics")).send().await.ok()?.text().await.ok()?;
    text.lines().find(|l| l.starts_with("corral_process_cpu_seconds "))?.split_whitespace().nth(1)?.parse().ok()
}

/// Runs `corral bot`.
pub async fn run(args: BotArgs) -> anyhow::Result<()> {
    let base = http_base(&args.url);
    let ws_url = format!("{}/ws", args.url.trim_end_matches('/').trim_end_matches("/ws"));
    let http = reqwest::Client::new();
    let mut rooms = Vec::new();
    for _ in 0..args.rooms {
        let mut req = serde_json::json!({ "kind": args.kind, "repeat": true, "countdown_s": 1.0, "inter_trial_s": 1.0 });
        if let Some(c) = &args.conditions {
            req["conditions"] = c.clone().into();
        }
        if let Some(t) = &args.trials {
            req["trials"] = t.clone().into();
        }
        let resp = http.post(format!("{base}/api/rooms")).json(&req).send().await?;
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
                let fut = run_bot(ws_url.clone(), token.to_string(), until, counters.clone());
                tasks.push((id, tokio::spawn(fut)));
            }
        }
    }
    let bar = ProgressBar::new(args.duration.ceil() as u64);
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
    let mut all_rtt: Vec<f64> = reports.iter().flat_map(|(_, r)| r.rtt_ms.iter().copied()).collect();
    for room in &rooms {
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
        let lat = &d["lateness"];
        let line = RoomLine {
            room_id: id,
            trials_ended: ended.len() as u32,
            lateness_p50_ms: lat["p50_ms"].as_f64().unwrap_or(f64::NAN),
            lateness_p99_ms: lat["p99_ms"].as_f64().unwrap_or(f64::NAN),
            lateness_max_ms: lat["max_ms"].as_f64().unwrap_or(f64::NAN),
            ticks: lat["ticks"].as_u64().unwrap_or(0),
            tick_rows: rows,
            missing_tick_rows: missing,
        };
        println!("{}", serde_json::to_string(&line)?);
        lines.push(line);
    }
    let errors: Vec<&String> = reports.iter().filter_map(|(_, r)| r.error.as_ref()).collect();
    for e in errors.iter().take(5) {
        eprintln!("bot connection error: {e}");
    }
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
    };
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
