//! kill -9 mid-trial, restart on the same database: it opens cleanly, the trial is marked
//! interrupted, at most the last writer batch of ticks is missing, and nothing else.

use corral_protocol::{ClientMsg, PROTOCOL_VERSION, Phase, ServerMsg};
use futures_util::{SinkExt, StreamExt};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

fn start(db: &Path) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_corral"))
        .args(["serve", "--addr", "127.0.0.1:0", "--no-demo", "--web", "no-such-dir", "--db"])
        .arg(db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let addr = line.split("http://").nth(1).unwrap().split_whitespace().next().unwrap().to_string();
    (child, addr)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_trial_then_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("corral.db");
    let (mut server, addr) = start(&db);
    let http = reqwest::Client::new();
    let room: serde_json::Value = http
        .post(format!("http://{addr}/api/rooms"))
        .json(&serde_json::json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 300 }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await.unwrap();
    let hello = ClientMsg::Hello { version: PROTOCOL_VERSION.into(), token: room["spectator_token"].as_str().unwrap().into() };
    ws.send(Message::Text(hello.encode().into())).await.unwrap();
    // Watch ~3 s of the trial, then kill the server the moment a snapshot arrives.
    let watch_until = Instant::now() + Duration::from_secs(3);
    let mut last_seen = 0;
    while let Some(Ok(m)) = ws.next().await {
        if let Message::Binary(b) = m
            && let Ok(ServerMsg::Snapshot { tick, phase: Phase::Running, .. }) = ServerMsg::decode_binary(&b)
        {
            last_seen = tick;
            if Instant::now() >= watch_until {
                server.kill().unwrap(); // SIGKILL
                break;
            }
        }
    }
    server.wait().unwrap();
    assert!(last_seen > 100, "the trial ran: {last_seen}");

    // Restart on the same file.
    let (mut server, addr) = start(&db);
    assert_eq!(http.get(format!("http://{addr}/healthz")).send().await.unwrap().text().await.unwrap(), "ok");
    let pool = sqlx::SqlitePool::connect_with(sqlx::sqlite::SqliteConnectOptions::new().filename(&db)).await.unwrap();
    let (id, outcome, reason, ticks, duration): (i64, String, String, i64, Option<f64>) =
        sqlx::query_as("SELECT id, outcome, end_reason, ticks, duration_s FROM trials").fetch_one(&pool).await.unwrap();
    assert_eq!((outcome.as_str(), reason.as_str()), ("interrupted", "server_crash"));
    let duration = duration.expect("a crash-interrupted trial has its duration, from its last logged tick");
    assert!((duration - ticks as f64 * 0.02).abs() < 1e-9, "{duration} s for {ticks} ticks");
    let (n, min, max, _) = crate::tick_span(&pool, id).await;
    assert_eq!((min, n), (0, max + 1), "what survived is a gap-free prefix");
    assert_eq!(ticks, max, "the trial row records the last tick the log holds");
    // Lost: at most one writer batch (250 ms = 12.5 ticks) plus the transaction in flight.
    let lost = last_seen as i64 - max;
    assert!((0..=15).contains(&lost), "{lost} ticks lost (last seen {last_seen}, last logged {max})");
    let (events,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM events WHERE trial_id = ? AND kind = 'trial_interrupted' AND data LIKE '%server_crash%'",
    )
    .bind(id)
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(events, 1);
    let (open_rooms,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM rooms WHERE ended_at IS NULL").fetch_one(&pool).await.unwrap();
    assert_eq!(open_rooms, 0);
    // And the restarted server works: new rooms get fresh ids and tick.
    let r: serde_json::Value = http
        .post(format!("http://{addr}/api/rooms"))
        .json(&serde_json::json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0 }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(r["room_id"].as_i64().unwrap() > room["room_id"].as_i64().unwrap());
    tokio::time::sleep(Duration::from_millis(700)).await;
    let n2 = crate::all_ticks(&pool).await.iter().filter(|t| t.trial_id > id).count();
    assert!(n2 > 5, "the new trial is logged");
    server.kill().unwrap();
    server.wait().unwrap();
}
