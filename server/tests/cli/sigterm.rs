//! SIGTERM with hostile clients attached (a socket that sent one byte of a request, a
//! WebSocket that never reads): the real binary still exits within its shutdown
//! deadline, with the open trial interrupted and every tick stepped written.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_finishes_within_the_deadline_whatever_clients_do() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("corral.db");
    // A long header timeout, so that it is the shutdown deadline that cuts the slow client.
    let mut child = Command::new(env!("CARGO_BIN_EXE_corral"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--no-demo",
            "--web",
            "no-such-dir",
            "--header-timeout",
            "120",
            "--shutdown-deadline",
            "2",
            "--db",
        ])
        .arg(&db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let addr = line.split("http://").nth(1).unwrap().split_whitespace().next().unwrap().to_string();
    let room: serde_json::Value = reqwest::Client::new()
        .post(format!("http://{addr}/api/rooms"))
        .json(&serde_json::json!({ "kind": "aa-aa", "trials": "3", "countdown_s": 0, "time_limit_s": 300 }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    // A deaf spectator: says hello, then never reads.
    let (mut deaf, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws")).await.unwrap();
    use futures_util::SinkExt;
    let hello = corral_protocol::ClientMsg::Hello {
        version: corral_protocol::PROTOCOL_VERSION.into(),
        token: room["spectator_token"].as_str().unwrap().into(),
    };
    deaf.send(tokio_tungstenite::tungstenite::Message::Text(hello.encode().into())).await.unwrap();
    // Slow clients: one byte of a request, and a request whose body never comes.
    let mut one = std::net::TcpStream::connect(&addr).unwrap();
    one.write_all(b"G").unwrap();
    let mut half = std::net::TcpStream::connect(&addr).unwrap();
    half.write_all(b"POST /api/rooms HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{")
        .unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let t = Instant::now();
    // SAFETY: signalling our own child process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t.elapsed() < Duration::from_secs(15), "no exit within 15 s of SIGTERM");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let took = t.elapsed();
    eprintln!("exit {status} {took:?} after SIGTERM, with slow and deaf clients attached");
    assert!(status.success());
    assert!(took < Duration::from_secs(8), "{took:?}");
    drop((one, half, deaf));
    let pool = sqlx::SqlitePool::connect_with(sqlx::sqlite::SqliteConnectOptions::new().filename(&db)).await.unwrap();
    let (id, outcome, reason, ticks): (i64, String, String, i64) =
        sqlx::query_as("SELECT id, outcome, end_reason, ticks FROM trials").fetch_one(&pool).await.unwrap();
    assert_eq!((outcome.as_str(), reason.as_str()), ("interrupted", "server_shutdown"));
    let (n, _, max, _) = crate::tick_span(&pool, id).await;
    assert!(ticks > 50);
    assert_eq!((n, max), (ticks + 1, ticks), "every tick stepped is written");
}
