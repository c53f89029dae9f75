//! The game server end to end: real server, real WebSockets, real SQLite.

use crate::common;

use common::{Client, ONE_PLAYER_ONE_TA, TWO_PLAYER_ONE_TA, TestServer, token};
use corral_protocol::{ErrorCode, Phase, ServerMsg, TrialOutcome};
use corral_server::cli::bot::BotController;
use futures_util::SinkExt;
use serde_json::json;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

/// Drives a seat with the bot controller until the trial ends; returns the outcome.
async fn herd(mut c: Client, herder: usize) -> (TrialOutcome, f64) {
    let mut ctrl = BotController::new();
    loop {
        match c.next_msg().await.expect("connection closed") {
            ServerMsg::Snapshot { tick, phase: Phase::Running, herders, targets, .. } => {
                let (k, yaw) = ctrl.control(tick, &herders, &targets, herder);
                c.input(k, yaw).await;
            }
            ServerMsg::TrialEnd { outcome, duration_s, .. } => return (outcome, duration_s),
            _ => {}
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bot_pair_completes_a_trial_and_every_tick_is_logged() {
    let mut s = TestServer::start().await;
    let room = s
        .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "trials": "1", "countdown_s": 0.5, "time_limit_s": 90 }))
        .await;
    let (a, wa) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (b, wb) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    assert!(matches!(wa, ServerMsg::Welcome { herder: Some(0), resumed: false, .. }), "{wa:?}");
    assert!(matches!(wb, ServerMsg::Welcome { herder: Some(1), .. }), "{wb:?}");
    let (ra, rb) = tokio::join!(herd(a, 0), herd(b, 1));
    assert_eq!(ra.0, TrialOutcome::Contained);
    assert_eq!(ra, rb, "both clients see the same end");
    s.shutdown().await;

    let pool = s.pool().await;
    let (id, outcome, ticks, duration, agents): (i64, String, i64, f64, String) =
        sqlx::query_as("SELECT id, outcome, ticks, duration_s, agents FROM trials").fetch_one(&pool).await.unwrap();
    assert_eq!(outcome, "contained");
    assert!((duration - ra.1).abs() < 1e-9);
    assert_eq!(ticks, (duration / 0.02).round() as i64);
    assert!(agents.contains("\"human\""));
    // Exactly one row per tick 0..=ticks: no gaps, no duplicates.
    let (n, min, max, distinct) = crate::common::tick_span(&pool, id).await;
    assert_eq!((n, min, max, distinct), (ticks + 1, 0, ticks, ticks + 1));
    // Keys were logged for the humans, and the TA ended contained.
    let last = corral_server::db::store::trial_ticks(&pool, id).await.unwrap().pop().unwrap();
    assert_eq!(last.tick as i64, ticks);
    assert!(last.herders[0].5.is_some(), "keys logged for a human: {:?}", last.herders);
    assert!(last.targets[0].4, "the TA ended contained");
    let events: Vec<(String,)> =
        sqlx::query_as("SELECT kind FROM events WHERE trial_id = ? ORDER BY id").bind(id).fetch_all(&pool).await.unwrap();
    let kinds: Vec<&str> = events.iter().map(|e| e.0.as_str()).collect();
    for k in ["trial_started", "engagement_started", "contained", "trial_ended"] {
        assert!(kinds.contains(&k), "no {k} event in {kinds:?}");
    }
    let (samples,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM client_samples").fetch_one(&pool).await.unwrap();
    assert!(samples >= 2, "RTT samples are logged");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_move_the_herder_the_right_way_and_inputs_are_acknowledged() {
    let mut s = TestServer::start().await;
    let room = s.open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1 })).await;
    let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    c.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, .. }).then_some(())).await;
    // Facing +x (yaw 90 deg), W: +x at 5 m/s.
    let seq = c.input(1, std::f64::consts::FRAC_PI_2).await;
    let (t0, x0) = c
        .until(2.0, |m| match m {
            ServerMsg::Snapshot { tick, acks, herders, .. } if acks[0] == seq => Some((*tick, herders[0].x)),
            _ => None,
        })
        .await;
    let (t1, x1, y1) = c
        .until(5.0, |m| match m {
            ServerMsg::Snapshot { tick, herders, .. } if *tick >= t0 + 50 => Some((*tick, herders[0].x, herders[0].y)),
            _ => None,
        })
        .await;
    let dx = x1 - x0;
    let expected = 5.0 * (t1 - t0) as f64 * 0.02;
    assert!((dx - expected).abs() < 0.11, "moved {dx} m in {} ticks, expected {expected}", t1 - t0);
    assert!((y1 + 20.0).abs() < 1e-9, "no sideways drift");
    // S moves back.
    let seq = c.input(4, std::f64::consts::FRAC_PI_2).await;
    c.until(2.0, |m| matches!(m, ServerMsg::Snapshot { acks, .. } if acks[0] == seq).then_some(())).await;
    let v = c.until(2.0, |m| match m {
        ServerMsg::Snapshot { herders, .. } => Some(herders[0].vx),
        _ => None,
    });
    assert!((v.await + 5.0).abs() < 1e-9);
    s.shutdown().await;
    // The log agrees: keys W then S, the herder moved +x.
    let pool = s.pool().await;
    let keys: Vec<u64> =
        crate::common::all_ticks(&pool).await.iter().map(|t| t.herders[0].5.expect("a human's keys") as u64).collect();
    assert!(keys.contains(&1) && keys.contains(&4));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnect_inside_the_window_resumes() {
    let mut s = TestServer::start().await;
    let room = s
        .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 5 }))
        .await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (mut b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    a.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, tick, .. } if *tick > 10).then_some(())).await;
    b.ws.close(None).await.unwrap();
    drop(b);
    let (waiting, left) = a
        .until(3.0, |m| match m {
            ServerMsg::PhaseChanged { phase: Phase::Paused, waiting_for, seconds_left, reason } => {
                assert_eq!(reason.as_deref(), Some("seat_disconnected"));
                Some((waiting_for.clone(), seconds_left.unwrap()))
            }
            _ => None,
        })
        .await;
    assert_eq!(waiting, vec![1]);
    assert!((left - 5.0).abs() < 0.05);
    // Nothing moves while paused.
    let frozen = a.until(2.0, |m| match m {
        ServerMsg::Snapshot { phase: Phase::Paused, tick, phase_left_s, .. } => Some((*tick, phase_left_s.unwrap())),
        _ => None,
    });
    let (t_paused, _) = frozen.await;
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let (b2, w) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    assert!(matches!(w, ServerMsg::Welcome { herder: Some(1), resumed: true, .. }), "{w:?}");
    a.until(3.0, |m| {
        matches!(m, ServerMsg::PhaseChanged { phase: Phase::Running, reason: Some(r), .. } if r == "resumed").then_some(())
    })
    .await;
    let t_resumed = a.until(2.0, |m| match m {
        ServerMsg::Snapshot { phase: Phase::Running, tick, .. } => Some(*tick),
        _ => None,
    });
    let t_resumed = t_resumed.await;
    assert!(t_resumed <= t_paused + 2, "the world did not step while paused: {t_paused} -> {t_resumed}");
    drop(b2);
    drop(a);
    s.shutdown().await;
    let pool = s.pool().await;
    let kinds: Vec<(String,)> = sqlx::query_as(
        "SELECT kind FROM events WHERE kind IN ('seat_disconnected','paused','seat_reconnected','resumed') ORDER BY id",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    let kinds: Vec<&str> = kinds.iter().map(|k| k.0.as_str()).collect();
    assert_eq!(&kinds[..4], ["seat_disconnected", "paused", "seat_reconnected", "resumed"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn outside_the_window_the_trial_is_interrupted() {
    let mut s = TestServer::start().await;
    let room = s
        .open_room(json!({ "kind": "human-human", "conditions_csv": TWO_PLAYER_ONE_TA, "countdown_s": 0.1, "grace_s": 0.5 }))
        .await;
    let (mut a, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
    let (b, _) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    a.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, tick, .. } if *tick > 5).then_some(())).await;
    drop(b);
    let outcome = a.until(3.0, |m| match m {
        ServerMsg::TrialEnd { outcome, .. } => Some(*outcome),
        _ => None,
    });
    assert_eq!(outcome.await, TrialOutcome::Interrupted);
    a.until(2.0, |m| {
        matches!(m, ServerMsg::PhaseChanged { phase: Phase::Finished, reason: Some(r), .. } if r == "grace_expired").then_some(())
    })
    .await;
    // The seat cannot come back to a finished room.
    let (mut late, first) = Client::join(&s.ws_url(), &token(&room, 1)).await;
    assert!(matches!(first, ServerMsg::Error { code: ErrorCode::TokenInUse, fatal: true, .. }), "{first:?}");
    assert_eq!(late.until_closed().await.0, Some(CloseCode::Policy));
    s.shutdown().await;
    let pool = s.pool().await;
    let (outcome, reason, ticks): (String, String, i64) =
        sqlx::query_as("SELECT outcome, end_reason, ticks FROM trials").fetch_one(&pool).await.unwrap();
    assert_eq!((outcome.as_str(), reason.as_str()), ("interrupted", "grace_expired"));
    let n = crate::common::all_ticks(&pool).await.len() as i64;
    assert_eq!(n, ticks + 1, "the ticks before the disconnect are all kept");
}

async fn tick_now(c: &mut Client) -> (u64, f64) {
    c.until(3.0, |m| match m {
        ServerMsg::Snapshot { tick, phase: Phase::Running, herders, .. } => Some((*tick, herders[0].x)),
        _ => None,
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_answers_and_the_room_keeps_ticking() {
    let mut s = TestServer::start().await;
    let room = s.open_room(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1 })).await;
    let url = s.ws_url();
    let (mut p, _) = Client::join(&url, &token(&room, 0)).await;
    let (t0, x0) = tick_now(&mut p).await;
    let expect_error = |code: ErrorCode| {
        move |m: &ServerMsg| match m {
            ServerMsg::Error { code: c, fatal, .. } if *c == code => Some(*fatal),
            _ => None,
        }
    };
    // Malformed JSON, an unknown type, a wrong field type, a binary frame, a second hello.
    p.send_raw("{not json").await;
    assert!(!p.until(2.0, expect_error(ErrorCode::Malformed)).await);
    p.send_raw(r#"{"type":"teleport","x":0}"#).await;
    assert!(!p.until(2.0, expect_error(ErrorCode::UnknownType)).await);
    p.send_raw(r#"{"type":"input","seq":"many","keys":1,"yaw":0}"#).await;
    assert!(!p.until(2.0, expect_error(ErrorCode::Malformed)).await);
    p.ws.send(tokio_tungstenite::tungstenite::Message::Binary(vec![1, 2, 3].into())).await.unwrap();
    assert!(!p.until(2.0, expect_error(ErrorCode::Malformed)).await);
    p.send_raw(&corral_protocol::ClientMsg::Hello { version: "1.0".into(), token: "x".into() }.encode()).await;
    assert!(!p.until(2.0, expect_error(ErrorCode::NotHello)).await);
    // None of it moved the herder, and the connection lives on.
    let (t1, x1) = tick_now(&mut p).await;
    assert!(t1 > t0);
    assert_eq!(x1, x0);

    // Unknown token, wrong version, reused token: refused and closed with 1008.
    let (mut c, first) = Client::join(&url, "0123456789abcdef").await;
    assert!(matches!(first, ServerMsg::Error { code: ErrorCode::UnknownToken, fatal: true, .. }), "{first:?}");
    assert_eq!(c.until_closed().await.0, Some(CloseCode::Policy));
    let mut c = Client::connect(&url).await;
    c.send(&corral_protocol::ClientMsg::Hello { version: "1.1".into(), token: token(&room, 0) }).await;
    assert!(matches!(c.next_msg().await, Some(ServerMsg::Error { code: ErrorCode::VersionMismatch, fatal: true, .. })));
    let (mut c, first) = Client::join(&url, &token(&room, 0)).await;
    assert!(matches!(first, ServerMsg::Error { code: ErrorCode::TokenInUse, fatal: true, .. }), "{first:?}");
    assert_eq!(c.until_closed().await.0, Some(CloseCode::Policy));

    // A spectator cannot steer; an oversized frame closes its connection with 1008.
    let spectator = room["spectator_token"].as_str().unwrap();
    let (mut w, first) = Client::join(&url, spectator).await;
    assert!(matches!(first, ServerMsg::Welcome { herder: None, .. }));
    w.input(1, 0.0).await;
    assert!(!w.until(2.0, expect_error(ErrorCode::NotASeat)).await);
    w.send_raw(&format!(r#"{{"type":"pong","server_time_ms":0,"client_time_ms":0,"pad":"{}"}}"#, "x".repeat(5000))).await;
    let (code, msgs) = w.until_closed().await;
    assert_eq!(code, Some(CloseCode::Policy));
    assert!(msgs.iter().any(|m| matches!(m, ServerMsg::Error { code: ErrorCode::FrameTooLarge, fatal: true, .. })));

    // A flood is throttled, then closed with 1008.
    let (mut f, _) = Client::join(&url, spectator).await;
    for _ in 0..1000 {
        f.send_raw(r#"{"type":"pong","server_time_ms":0,"client_time_ms":0}"#).await;
    }
    let (code, msgs) = f.until_closed().await;
    assert_eq!(code, Some(CloseCode::Policy));
    assert!(
        msgs.iter().any(|m| matches!(m, ServerMsg::Error { code: ErrorCode::RateLimited, fatal: false, .. })),
        "throttled first"
    );
    assert!(msgs.iter().any(|m| matches!(m, ServerMsg::Error { code: ErrorCode::RateLimited, fatal: true, .. })), "then closed");

    // Through all of it the participant's room kept ticking at 50 Hz.
    let (t2, _) = tick_now(&mut p).await;
    let (t3, _) = p
        .until(3.0, |m| match m {
            ServerMsg::Snapshot { tick, .. } if *tick >= t2 + 50 => Some((*tick, ())),
            _ => None,
        })
        .await;
    assert!(t3 - t2 >= 50, "the room still steps");
    let metrics = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    let errors: f64 = metrics
        .lines()
        .find(|l| l.starts_with("corral_client_errors_total"))
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(errors >= 10.0, "{errors}");
    drop(p);
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn room_requests_are_validated() {
    let mut s = TestServer::start().await;
    let post = |body: serde_json::Value| {
        let url = s.http("/api/rooms");
        async move {
            let r = reqwest::Client::new().post(url).json(&body).send().await.unwrap();
            (r.status().as_u16(), r.json::<serde_json::Value>().await.unwrap()["error"].as_str().unwrap_or("").to_string())
        }
    };
    let (code, e) = post(json!({ "kind": "party" })).await;
    assert_eq!(code, 400);
    assert!(e.contains("unknown room kind `party`"), "{e}");
    let (_, e) = post(json!({ "kind": "solo", "conditions": "iniExperimentC" })).await;
    assert!(e.contains("has 2 herder slots but a solo room has 1"), "{e}");
    let (_, e) = post(json!({ "kind": "human-aa", "policy": "best" })).await;
    assert!(e.contains("unknown policy `best`"), "{e}");
    let (_, e) = post(json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA.replace("30,20\n", "1,1\n") })).await;
    assert!(
        e.contains("conditions.csv:2:11 (column `t1_x`): target 1 starts at (1.00, 1.00), inside the containment zone"),
        "{e}"
    );
    let (_, e) = post(json!({ "kind": "solo", "trials": "99" })).await;
    assert!(e.contains("has no trial 99"), "{e}");
    let (_, e) = post(json!({ "kind": "solo", "countdown_s": -1 })).await;
    assert!(e.contains("countdown_s must be between"), "{e}");
    let (code, e) = post(json!({ "kind": "solo", "colour": "red" })).await;
    assert_eq!(code, 400);
    assert!(e.contains("unknown field `colour`"), "{e}");
    // None of these opened a room.
    let rooms: Vec<serde_json::Value> = reqwest::get(s.http("/api/rooms")).await.unwrap().json().await.unwrap();
    assert!(rooms.is_empty());
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_health_and_graceful_shutdown() {
    // The demo room logged (`--log-demo`), so that the shutdown is seen to finish two rooms'
    // trials (the default, a demo room that logs no trial: `the_demo_room_logs_no_trials_unless_asked`).
    let mut s = TestServer::start_with(|c| {
        c.demo_room = true;
        c.log_demo = true;
    })
    .await;
    let room = s.open_room(json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0 })).await;
    let id = room["room_id"].as_i64().unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
    let m = reqwest::get(s.http("/metrics")).await.unwrap().text().await.unwrap();
    for name in [
        "corral_tick_lateness_seconds_bucket",
        "corral_rooms 2",
        "corral_clients",
        "corral_writer_backlog",
        "corral_tick_rows_written_total",
    ] {
        assert!(m.contains(name), "no {name} in /metrics:\n{m}");
    }
    let d: serde_json::Value = reqwest::get(s.http(&format!("/api/rooms/{id}"))).await.unwrap().json().await.unwrap();
    assert_eq!(d["phase"], "running");
    assert!(d["lateness"]["ticks"].as_u64().unwrap() >= 60);
    // Reported (performance itself is measured by load runs, not here).
    assert!(d["lateness"]["p99_ms"].as_f64().unwrap() >= 0.0);
    assert!(d["lateness"]["max_ms"].as_f64().unwrap() >= d["lateness"]["p99_ms"].as_f64().unwrap() - 0.05);
    let demo = reqwest::get(s.http("/demo")).await.unwrap().text().await.unwrap();
    assert!(demo.contains("Corral — live demo room") && !demo.contains("__DEMO_TOKEN__"));
    // Graceful shutdown: the open trials are interrupted, every tick stepped is written.
    s.shutdown().await;
    let pool = s.pool().await;
    let rows: Vec<(i64, i64, String, String, i64)> =
        sqlx::query_as("SELECT id, room_id, outcome, end_reason, ticks FROM trials ORDER BY id").fetch_all(&pool).await.unwrap();
    assert_eq!(rows.len(), 2, "the demo room's trial and ours");
    for (trial, room_id, outcome, reason, ticks) in rows {
        assert_eq!((outcome.as_str(), reason.as_str()), ("interrupted", "server_shutdown"));
        let (n, ..) = crate::common::tick_span(&pool, trial).await;
        if room_id == id {
            assert!(ticks > 50);
            assert_eq!(n, ticks + 1, "every tick stepped before the shutdown is written");
        } else {
            // The demo room was still counting down (3 s): nothing stepped, nothing logged.
            assert_eq!((n, ticks), (0, 0));
        }
    }
}

/// A learned co-herder in a server room: the model is loaded once, decides inside the
/// tick, and every trial records which model (SHA-256) played.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_onnx_policy_plays_in_a_room_and_is_recorded_with_its_hash() {
    use sha2::Digest;
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/hs-drl.onnx");
    let sha = hex::encode(sha2::Sha256::digest(std::fs::read(model).unwrap()));
    let mut s = TestServer::start().await;
    // Model files are named by admins only (anonymous callers get shipped models).
    let (cookie, csrf) = common::admin_login(&s).await;
    let admin_post = |body: serde_json::Value| {
        let url = s.http("/api/admin/rooms");
        let (cookie, csrf) = (cookie.clone(), csrf.clone());
        async move {
            let r = reqwest::Client::new()
                .post(url)
                .header("cookie", cookie)
                .header("x-csrf-token", csrf)
                .json(&body)
                .send()
                .await
                .unwrap();
            (r.status().as_u16(), r.json::<serde_json::Value>().await.unwrap())
        }
    };
    let post = |body: serde_json::Value| {
        let url = s.http("/api/rooms");
        async move {
            let r = reqwest::Client::new().post(url).json(&body).send().await.unwrap();
            (r.status().as_u16(), r.json::<serde_json::Value>().await.unwrap())
        }
    };
    let (code, e) = post(json!({ "kind": "aa-aa", "policy": "onnx:/no/such/model.onnx" })).await;
    assert_eq!(code, 403);
    assert!(e["error"].as_str().unwrap().contains("model files are named by an admin"), "{e}");
    // Refusals first: none of them opens a room.
    let post = admin_post;
    let (code, e) = post(json!({ "kind": "aa-aa", "policy": "onnx:/no/such/model.onnx" })).await;
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("model /no/such/model.onnx: No such file"), "{e}");
    let (_, e) = post(json!({ "kind": "aa-aa", "policy": "onnx:hs-drI" })).await;
    assert!(e["error"].as_str().unwrap().contains("(shipped models: hs-drl, sp-drl)"), "{e}");
    let wrong = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim/tests/fixtures/wrong-input.onnx");
    let (code, e) = post(json!({ "kind": "aa-aa", "policy": format!("onnx:{wrong}") })).await;
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("the layout needs [batch, 45]"), "{e}");
    // A model that answers NaN is refused when it is named (timed on test observations).
    let nan = concat!(env!("CARGO_MANIFEST_DIR"), "/../sim/tests/fixtures/nan-logits.onnx");
    let (code, e) = post(json!({ "kind": "aa-aa", "policy": format!("onnx:{nan}") })).await;
    assert_eq!(code, 400);
    assert!(e["error"].as_str().unwrap().contains("non-finite logits"), "{e}");

    let anonymous = |body: serde_json::Value| {
        let url = s.http("/api/rooms");
        async move {
            let r = reqwest::Client::new().post(url).json(&body).send().await.unwrap();
            (r.status().as_u16(), r.json::<serde_json::Value>().await.unwrap())
        }
    };
    // A shipped model is anyone's to name.
    let (code, room) = anonymous(json!({
        "kind": "aa-aa", "conditions": "iniExperimentC", "trials": "1", "countdown_s": 0, "time_limit_s": 3,
        "policy": "onnx:hs-drl,sca",
    }))
    .await;
    assert_eq!(code, 201, "{room}");
    let (mut c, _) = Client::join(&s.ws_url(), room["spectator_token"].as_str().unwrap()).await;
    loop {
        if let ServerMsg::TrialEnd { outcome, .. } = c.next_msg().await.expect("connection closed") {
            assert_eq!(outcome, TrialOutcome::Timeout);
            break;
        }
    }
    s.shutdown().await;
    let pool = s.pool().await;
    let (id, agents): (i64, String) = sqlx::query_as("SELECT id, agents FROM trials").fetch_one(&pool).await.unwrap();
    let agents: serde_json::Value = serde_json::from_str(&agents).unwrap();
    assert_eq!(agents[0]["model_sha256"], sha.as_str(), "{agents}");
    assert_eq!(agents[0]["model_name"], "hs-drl");
    // The card's keep-or-switch period (not covered by the file's hash) is recorded too.
    assert_eq!(agents[0]["decision_period_s"], 1.0, "{agents}");
    assert_eq!(agents[1]["policy"], "sca");
    let changes: Vec<(String,)> = sqlx::query_as("SELECT data FROM events WHERE trial_id = ? AND kind = 'target_changed'")
        .bind(id)
        .fetch_all(&pool)
        .await
        .unwrap();
    assert!(changes.iter().any(|(d,)| d.contains("\"herder\":0")), "the model chose a target: {changes:?}");
    let (failed,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM events WHERE kind = 'selector_failed'").fetch_one(&pool).await.unwrap();
    assert_eq!(failed, 0);
}

/// The always-on demo room logs its room row and room-level events only (no trial, tick
/// or trial event: left running it would fill a disk), unless `--log-demo`; its trials run
/// all the same. Both servers side by side, past the demo's 3 s countdown.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_room_logs_no_trials_unless_asked() {
    let (mut quiet, mut logged) = tokio::join!(
        TestServer::start_with(|c| c.demo_room = true),
        TestServer::start_with(|c| {
            c.demo_room = true;
            c.log_demo = true;
        })
    );
    tokio::time::sleep(std::time::Duration::from_millis(4500)).await;
    tokio::join!(quiet.shutdown(), logged.shutdown());
    for (s, want_trials) in [(&quiet, false), (&logged, true)] {
        let pool = s.pool().await;
        let (room,): (i64,) = sqlx::query_as("SELECT id FROM rooms WHERE purpose = 'demo'").fetch_one(&pool).await.unwrap();
        let count = |sql: &'static str| {
            let pool = pool.clone();
            async move { sqlx::query_as::<_, (i64,)>(sql).bind(room).fetch_one(&pool).await.unwrap().0 }
        };
        let trials = count("SELECT COUNT(*) FROM trials WHERE room_id = ?").await;
        let ticks =
            count("SELECT COALESCE(SUM(k.n_ticks), 0) FROM tick_chunks k JOIN trials t ON t.id = k.trial_id WHERE t.room_id = ?")
                .await;
        let trial_events = count("SELECT COUNT(*) FROM events WHERE room_id = ? AND trial_id IS NOT NULL").await;
        let room_events = count("SELECT COUNT(*) FROM events WHERE room_id = ? AND trial_id IS NULL").await;
        let (ended,): (Option<String>,) =
            sqlx::query_as("SELECT end_reason FROM rooms WHERE id = ?").bind(room).fetch_one(&pool).await.unwrap();
        assert!(ended.is_some(), "the room's end is recorded either way");
        assert!(room_events >= 1, "room-level events are kept: {room_events}");
        if want_trials {
            assert!(
                trials >= 1 && ticks >= 50 && trial_events >= 1,
                "--log-demo: {trials} trials, {ticks} ticks, {trial_events} events"
            );
        } else {
            assert_eq!((trials, ticks, trial_events), (0, 0, 0), "the demo room logs no trial");
        }
    }
}

/// Room health reads counters kept as the log is written, never the log: with a
/// 1,000,000-tick trial in the room's log, `GET /api/rooms/{id}` still answers in
/// milliseconds (median of 20 calls under 5 ms; the worst printed).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn room_health_costs_the_same_with_a_million_ticks_logged() {
    use corral_server::db::store::{HerderRow, TargetRow, TickRecord, insert_ticks};
    let mut s = TestServer::start().await;
    let room = s.open_room(json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 600 })).await;
    let id = room["room_id"].as_i64().unwrap();
    // A million ticks of one more trial of this room, written as the writer writes them.
    let pool = corral_server::db::store::open(&s.db).await.unwrap();
    let trial = 900_000_000i64;
    // The room's row is written by the store writer's next batch.
    for _ in 0..100 {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM rooms WHERE id = ?").bind(id).fetch_one(&pool).await.unwrap();
        if n == 1 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    sqlx::query(
        "INSERT INTO trials (id, room_id, trial_index, condition_source, condition_trial_id, seed, time_limit_s, agents, params, started_at) \
         VALUES (?, ?, 99, 'x', 1, 0, 60, '[]', '{}', 'now')",
    )
    .bind(trial)
    .bind(id)
    .execute(&pool)
    .await
    .unwrap();
    for batch in 0..100u64 {
        let ticks: Vec<TickRecord> = (batch * 10_000..(batch + 1) * 10_000)
            .map(|k| {
                let f = k as f64 * 0.001;
                TickRecord {
                    trial_id: trial,
                    tick: k,
                    herders: vec![
                        HerderRow(f.sin(), f.cos(), f, 1.0, 2.0, Some(1), None),
                        HerderRow(-f.sin(), 3.0, 0.0, 0.0, 0.0, None, Some(1)),
                    ],
                    targets: vec![
                        TargetRow(1.0, f.cos(), 0.1, 0.0, false),
                        TargetRow(2.0, 2.0, 0.0, 0.0, true),
                        TargetRow(f, 0.0, 1.0, 0.0, false),
                    ],
                    time_s: None,
                }
            })
            .collect();
        let mut tx = corral_server::db::begin_write(&pool).await.unwrap();
        insert_ticks(&mut tx, &ticks.iter().collect::<Vec<_>>()).await.unwrap();
        tx.commit().await.unwrap();
    }
    let http = reqwest::Client::new();
    let mut took = Vec::new();
    for _ in 0..20 {
        let t = std::time::Instant::now();
        let v: serde_json::Value = http.get(s.http(&format!("/api/rooms/{id}"))).send().await.unwrap().json().await.unwrap();
        took.push(t.elapsed().as_secs_f64() * 1e3);
        let big = v["logged"].as_array().unwrap().iter().find(|t| t["trial_id"] == trial).cloned().unwrap();
        assert_eq!((big["tick_rows"].as_i64(), big["max_tick"].as_i64()), (Some(1_000_000), Some(999_999)), "{big}");
    }
    took.sort_by(f64::total_cmp);
    eprintln!("room health with a 1,000,000-tick log: median {:.2} ms, max {:.2} ms", took[10], took[19]);
    assert!(took[10] < 5.0, "median {:.2} ms: {took:?}", took[10]);
    pool.close().await;
    s.shutdown().await;
}

/// A room's `cow_markers` (a study block's option; off by default: the thesis showed
/// nothing of what was out of view) reaches the participant's `trial_start`, and every
/// trial records what its screens showed (`params.display`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cow_markers_reach_the_page_and_are_recorded_with_the_trial() {
    let mut s = TestServer::start().await;
    for markers in [Some(true), None] {
        let mut body = json!({ "kind": "solo", "conditions_csv": ONE_PLAYER_ONE_TA, "countdown_s": 0.1 });
        if let Some(m) = markers {
            body["cow_markers"] = json!(m);
        }
        let room = s.open_room(body).await;
        let (mut c, _) = Client::join(&s.ws_url(), &token(&room, 0)).await;
        let shown = c
            .until(5.0, |m| match m {
                ServerMsg::TrialStart { cow_markers, .. } => Some(*cow_markers),
                _ => None,
            })
            .await;
        assert_eq!(shown, markers.unwrap_or(false));
        c.until(5.0, |m| matches!(m, ServerMsg::Snapshot { phase: Phase::Running, .. }).then_some(())).await;
    }
    s.shutdown().await;
    let pool = s.pool().await;
    let rows: Vec<(String,)> = sqlx::query_as("SELECT params FROM trials ORDER BY id").fetch_all(&pool).await.unwrap();
    let recorded: Vec<Option<bool>> = rows
        .iter()
        .map(|(p,)| serde_json::from_str::<serde_json::Value>(p).unwrap()["display"]["cow_markers"].as_bool())
        .collect();
    assert_eq!(recorded, [Some(true), Some(false)]);
}
