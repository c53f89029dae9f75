//! Netcode end to end over real WebSockets: one input per tick with exact acks, resumed
//! input sequences, silent and stale connections, pauses that keep what was left.

use crate::common;

use common::{Client, ONE_PLAYER_ONE_TA, TWO_PLAYER_ONE_TA, TestServer, token};
use corral_protocol::{ClientMsg, ErrorCode, Phase, ServerMsg};
use serde_json::json;
use std::time::{Duration, Instant};

const EAST: f64 = std::f64::consts::FRAC_PI_2;

async fn running(c: &mut Client) -> (u64, f64) {
    c.until(10.0, |m| match m {
        ServerMsg::Snapshot { phase: Phase::Running, tick, herders, .. } => Some((*tick, herders[0].x)),
        _ => None,
    })
    .await
}

async fn input(c: &mut Client, seq: u32, keys: u8, yaw: f64) {
    c.seq = seq;
    c.send(&ClientMsg::Input { seq, keys, yaw }).await;
}

/// A burst of inputs (a slow frame) is applied one per tick, each acked at the tick that
/// applied it: the position at ack k is exactly k ticks of motion. When the queue runs
/// dry the last input is repeated (a starvation, counted) and the ack stays. Each tick's
/// lead says how long before its beat the input it applied arrived: the burst's inputs
/// arrived together, so each lead is one tick (20 ms) longer than the one before; a
/// starved tick has none.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_of_inputs_is_applied_one_per_tick_with_exact_acks() {
    let mut s = TestServer::start().await;
    let room = s.open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1 })).await;
    let id = room["room_id"].as_i64().unwrap();
    let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (_, x0) = running(&mut c).await;
    // (Eight: a longer burst would run past the queue's bound and be partly skipped.)
    for seq in 1..=8 {
        input(&mut c, seq, 1, EAST).await;
    }
    let mut seen = Vec::new();
    let mut last_tick = 0;
    while seen.len() < 12 {
        if let Some(ServerMsg::Snapshot { tick, acks, herders, queued, leads_us, .. }) = c.next_msg().await {
            if acks[0] == 0 {
                continue;
            }
            assert!(last_tick == 0 || tick == last_tick + 1, "consecutive ticks");
            last_tick = tick;
            seen.push((acks[0], herders[0].x - x0, queued[0], leads_us[0]));
        }
    }
    for (k, (ack, dx, queued, lead)) in seen.iter().enumerate() {
        let ticks = k as f64 + 1.0;
        assert!((dx - 0.1 * ticks).abs() < 1e-9, "tick {k}: moved {dx} m, expected {}", 0.1 * ticks);
        if k < 8 {
            assert_eq!(*ack as usize, k + 1, "the ack names the input applied at that tick: {seen:?}");
            // After the first tick the whole burst has arrived: the rest wait their turn.
            assert!(k == 0 || *queued as usize == 7 - k, "queued {queued} after tick {k}");
            assert!(k > 0 || (-10_000..20_000).contains(lead), "the first arrived within a tick of its beat: {seen:?}");
            // (The first can arrive a tick before the rest, as `queued` says.)
            if k > 1 {
                let step = lead - seen[k - 1].3;
                assert!((15_000..=25_000).contains(&step), "a tick longer than the one before: {seen:?}");
            }
        } else {
            // Starved: the last input is repeated, standing in for the next (late) one.
            assert_eq!(*ack as usize, k + 1, "starved: the repeat stands in for input {}: {seen:?}", k + 1);
            assert_eq!(*lead, corral_protocol::NO_LEAD, "a starved tick applied nothing new: {seen:?}");
        }
    }
    let health: serde_json::Value = reqwest::get(s.http(&format!("/api/rooms/{id}"))).await.unwrap().json().await.unwrap();
    assert!(health["seats"][0]["input_starved"].as_u64().unwrap() >= 4, "{health}");
    assert_eq!(health["seats"][0]["input_skipped"], 0);
    assert!(health["seats"][0]["input_lead_ms"].is_null(), "the latest tick was starved: {health}");
    let m = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    let starved: f64 = m
        .lines()
        .find(|l| l.starts_with("corral_input_starved_ticks_total"))
        .and_then(|l| l.split(' ').nth(1))
        .unwrap()
        .parse()
        .unwrap();
    assert!(starved >= 4.0, "{m}");
    drop(c);
    s.shutdown().await;
}

/// Inputs sent in the countdown's last round trip (as the web client sends them) wait in
/// the room's queue — a countdown does not step — and the trial's first step applies the
/// first of them: the herder walks from tick 1, not a round trip into the trial.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inputs_from_the_countdown_are_applied_from_the_first_step() {
    let mut s = TestServer::start().await;
    let room = s.open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 1 })).await;
    let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let left = c
        .until(10.0, |m| match m {
            ServerMsg::Snapshot { phase: Phase::Countdown, phase_left_s: Some(l), .. } if *l < 0.5 => Some(*l),
            _ => None,
        })
        .await;
    for seq in 1..=3 {
        input(&mut c, seq, 1, EAST).await;
    }
    // The countdown's snapshots say the inputs wait, unacknowledged and unapplied.
    let (x_start, queued) = c
        .until(10.0, |m| match m {
            ServerMsg::Snapshot { phase: Phase::Countdown, queued, herders, .. } if queued[0] == 3 => {
                Some((herders[0].x, queued[0]))
            }
            _ => None,
        })
        .await;
    assert_eq!(queued, 3, "queued in the countdown ({left} s left)");
    let mut ticks = Vec::new();
    while ticks.len() < 5 {
        if let Some(ServerMsg::Snapshot { phase: Phase::Running, tick, acks, herders, .. }) = c.next_msg().await {
            ticks.push((tick, acks[0], herders[0].x - x_start));
        }
    }
    assert_eq!(ticks[0].0, 0, "{ticks:?}");
    for &(tick, ack, dx) in &ticks {
        // Tick 0 is the start (nothing stepped); tick k applied input k (past the three, a
        // repeat standing in for it): 0.1 m a tick east from the first step.
        let want = tick as f64 * 0.1;
        assert!((dx - want).abs() < 1e-9, "tick {tick}: moved {dx} m, expected {want}: {ticks:?}");
        assert_eq!(ack as u64, tick, "tick {tick} applied input {tick}: {ticks:?}");
    }
    drop(c);
    s.shutdown().await;
}

/// A reload in the middle of a trial: the new page is told where the seat's input
/// sequence stands, and its first inputs move the herder in the next ticks.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reload_mid_trial_continues_the_sequence_and_the_herder_moves() {
    let mut s = TestServer::start().await;
    let room =
        s.open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 10 })).await;
    let (mut a, w) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    assert!(matches!(w, ServerMsg::Welcome { next_seq: 1, resumed: false, .. }), "{w:?}");
    running(&mut a).await;
    // (Under the 200 messages a second a client may send.)
    for seq in 1..=120 {
        input(&mut a, seq, 0, EAST).await;
    }
    a.until(10.0, |m| matches!(m, ServerMsg::Snapshot { acks, .. } if acks[0] == 120).then_some(())).await;
    a.ws.close(None).await.unwrap();
    drop(a);
    // The reloaded page.
    let (mut b, w) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let ServerMsg::Welcome { resumed: true, next_seq, .. } = w else { panic!("{w:?}") };
    assert_eq!(next_seq, 121);
    b.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, .. }).then_some(())).await;
    let (t0, x0) = running(&mut b).await;
    for k in 0..8 {
        input(&mut b, next_seq + k, 1, EAST).await;
    }
    let (t1, x1) = b
        .until(3.0, |m| match m {
            ServerMsg::Snapshot { tick, acks, herders, .. } if acks[0] == next_seq + 7 => Some((*tick, herders[0].x)),
            _ => None,
        })
        .await;
    assert!((x1 - x0 - 0.8).abs() < 1e-9, "8 inputs, 8 ticks of 0.1 m: moved {}", x1 - x0);
    assert!(t1 - t0 <= 15, "moved within the next ticks: {t0} -> {t1}");
    // An input from before the reload's sequence is dropped.
    input(&mut b, 5, 4, EAST).await;
    let x2 = b
        .until(2.0, |m| match m {
            ServerMsg::Snapshot { tick, herders, .. } if *tick > t1 + 30 => Some(herders[0].x),
            _ => None,
        })
        .await;
    assert!(x2 >= x1, "an old seq did not steer");
    drop(b);
    s.shutdown().await;
}

/// A connection that goes silent (no pong, no input, not reading) loses its seat within
/// the deadline, and the room pauses for it as for a disconnect.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_connection_loses_its_seat_and_the_room_pauses() {
    let mut s = TestServer::start_with(|c| c.limits.pong_timeout_s = 1.5).await;
    let room = s
        .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 20 }))
        .await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (mut b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    running(&mut a).await;
    running(&mut b).await;
    // b stops: it neither reads nor answers pings (a dead network, a frozen page).
    let silent_from = Instant::now();
    let waiting = a
        .until(6.0, |m| match m {
            ServerMsg::PhaseChanged { phase: Phase::Paused, waiting_for, reason, .. } => {
                assert_eq!(reason.as_deref(), Some("seat_disconnected"));
                Some(waiting_for.clone())
            }
            _ => None,
        })
        .await;
    let took = silent_from.elapsed();
    assert_eq!(waiting, vec![1]);
    assert!(took < Duration::from_secs_f64(1.5 + 1.5), "released within the deadline (+ one ping period): {took:?}");
    assert!(took >= Duration::from_secs_f64(0.4), "not long before it: {took:?}");
    // The seat is free for the participant's next connection.
    let (_b2, w) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    assert!(matches!(w, ServerMsg::Welcome { resumed: true, .. }), "{w:?}");
    drop(b);
    s.shutdown().await;
    let m = s.pool().await;
    let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM events WHERE kind = 'paused'").fetch_one(&m).await.unwrap();
    assert_eq!(n, 1);
}

/// A newer connection with the seat's token replaces a stale one (the old one is closed
/// with 4001); while the old one is alive, the newer one is refused with `retry`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reconnect_after_a_stale_connection_gets_the_seat() {
    let mut s = TestServer::start_with(|c| {
        c.limits.stale_after_s = 0.6;
        c.limits.pong_timeout_s = 60.0;
    })
    .await;
    let room = s
        .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 20 }))
        .await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (mut b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    running(&mut a).await;
    input(&mut b, 1, 0, 0.0).await;
    // Alive: refused, but told to try again.
    let (mut early, first) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    assert!(matches!(first, ServerMsg::Error { code: ErrorCode::TokenInUse, fatal: true, retry: true, .. }), "{first:?}");
    early.until_closed().await;
    // b goes silent; its replacement takes the seat.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let (mut b2, w) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    let ServerMsg::Welcome { herder: Some(1), resumed: true, next_seq, .. } = w else { panic!("{w:?}") };
    assert_eq!(next_seq, 2);
    let (code, _) = b.until_closed().await;
    assert_eq!(code.map(u16::from), Some(4001), "the stale connection is closed as replaced");
    // The room runs on with the new connection steering.
    let (_, x0) = b2
        .until(5.0, |m| match m {
            ServerMsg::Snapshot { phase: Phase::Running, herders, .. } => Some(((), herders[1].x)),
            _ => None,
        })
        .await;
    for k in 0..10 {
        input(&mut b2, next_seq + k, 1, EAST).await;
    }
    let x1 = b2
        .until(3.0, |m| match m {
            ServerMsg::Snapshot { acks, herders, .. } if acks[1] == next_seq + 9 => Some(herders[1].x),
            _ => None,
        })
        .await;
    assert!(x1 > x0 + 0.5, "the new connection steers: {x0} -> {x1}");
    let d: serde_json::Value =
        reqwest::get(s.http(&format!("/api/rooms/{}", room["room_id"]))).await.unwrap().json().await.unwrap();
    assert_eq!(d["seats"][1]["connected"], true, "{d}");
    drop((a, b2));
    s.shutdown().await;
}

/// A disconnect during the countdown pauses; the return resumes the countdown with what
/// was left of it (not the grace window).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_disconnect_during_the_countdown_resumes_what_was_left() {
    let mut s = TestServer::start().await;
    let room =
        s.open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 4, "grace_s": 20 })).await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    let left_at_drop = a
        .until(5.0, |m| match m {
            ServerMsg::Snapshot { phase: Phase::Countdown, phase_left_s: Some(l), .. } if *l < 3.0 => Some(*l),
            _ => None,
        })
        .await;
    drop(b);
    let grace = a
        .until(3.0, |m| match m {
            ServerMsg::PhaseChanged { phase: Phase::Paused, seconds_left, .. } => *seconds_left,
            _ => None,
        })
        .await;
    assert!((grace - 20.0).abs() < 0.05);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_b2, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    let left = a
        .until(3.0, |m| match m {
            ServerMsg::PhaseChanged { phase: Phase::Countdown, reason: Some(r), seconds_left, .. } if r == "resumed" => {
                *seconds_left
            }
            _ => None,
        })
        .await;
    assert!(left <= left_at_drop && left > left_at_drop - 0.3, "resumed with {left} s, {left_at_drop} s were left");
    drop(a);
    s.shutdown().await;
}

/// Two bots in a human-human room through the harness (150 ms round trip, σ 14 ms each
/// way) with the browser's netcode at 20 frames a second, measured from each trial's first
/// running frame: the own herder is (almost) never corrected, the partner (almost) never
/// drawn frozen, and every tick is logged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bots_through_the_harness_at_150_ms_are_not_corrected_and_see_the_partner_move() {
    let mut s = TestServer::start().await;
    let args = corral_server::cli::bot::BotArgs {
        url: format!("ws://{}", s.addr),
        rooms: 1,
        // From the first running frame (the start-up's few starved ticks included) over 20 s.
        duration: 20.0,
        kind: "human-human".into(),
        conditions: None,
        trials: None,
        fps: 20.0,
        link: corral_server::cli::netem::Conditions { delay_ms: 75.0, jitter_ms: 14.0, stall_prob: 0.0, stall_ms: 200.0 },
        settle: 0.0,
        policies: Vec::new(),
        admin: None,
    };
    let r = corral_server::cli::bot::measure(args, false).await.unwrap();
    assert!((140.0..260.0).contains(&r.rtt_p50_ms), "the harness adds the round trip: {r:?}");
    assert!(r.frames_measured > 500, "{r:?}");
    assert!(r.frames_corrected_over_1cm_pct < 1.0, "{r:?}");
    assert!(r.partner_frozen_pct < 1.0, "{r:?}");
    assert_eq!((r.missing_tick_rows, r.connection_errors), (0, 0), "{r:?}");
    s.shutdown().await;
}
